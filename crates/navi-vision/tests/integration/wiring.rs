//! Proof that the native parts are really linked: ONNX Runtime loads the shipped
//! library and computes a generated model correctly; OpenCV's KLT recovers a known
//! shift; images round-trip and bad ones are refused.

use navi_domain::{EncodedImage, ImageEncoding, ImageLimits, RgbImage};
use navi_onnx_build::{Dim, ElemType, GraphBuilder};
use opencv::core::{Mat, MatTraitConst, Point2f, Size, TermCriteria, Vector};
use opencv::{imgproc, video};

#[test]
fn ort_runs_a_generated_model_exactly() {
    // y = relu(x W + b)
    let w = vec![1.0_f32, -2.0, 0.5, 3.0, -1.0, 0.25];
    let b = vec![0.5_f32, -10.0];
    let model = GraphBuilder::new("affine_relu", 17)
        .input("x", ElemType::F32, &[Dim::Symbolic("batch"), 3.into()])
        .weights_f32("w", &[3, 2], w.clone())
        .weights_f32("b", &[2], b.clone())
        .node("MatMul", &["x", "w"], &["xw"], &[])
        .node("Add", &["xw", "b"], &["pre"], &[])
        .node("Relu", &["pre"], &["y"], &[])
        .output("y", ElemType::F32, &[Dim::Symbolic("batch"), 2.into()])
        .build();
    let mut session = navi_vision::onnx::session_from_memory(&model, 1).expect("session");
    let x = vec![1.0_f32, 2.0, 3.0, -1.0, 0.0, 4.0];
    let input = ort::value::Tensor::from_array(([2usize, 3], x.clone())).expect("tensor");
    let outputs = session.run(ort::inputs!["x" => input]).expect("run");
    let (shape, y) = outputs["y"]
        .try_extract_tensor::<f32>()
        .expect("f32 output");
    assert_eq!(shape.iter().copied().collect::<Vec<i64>>(), vec![2, 2]);
    for row in 0..2 {
        for col in 0..2 {
            let mut v = b[col];
            for k in 0..3 {
                v += x[row * 3 + k] * w[k * 2 + col];
            }
            let expected = v.max(0.0);
            assert!(
                (y[row * 2 + col] - expected).abs() < 1e-5,
                "y[{row},{col}]={} expected {expected}",
                y[row * 2 + col]
            );
        }
    }
}

fn texture(w: i32, h: i32, seed: u64) -> Mat {
    let noise = navi_onnx_build::random_weights((w * h) as usize, seed, 1.0);
    let bytes: Vec<u8> = noise.iter().map(|v| ((v + 1.0) * 127.5) as u8).collect();
    let flat = Mat::from_slice(&bytes).expect("mat");
    let img = flat
        .reshape(1, h)
        .expect("reshape")
        .try_clone()
        .expect("clone");
    let mut blurred = Mat::default();
    imgproc::gaussian_blur_def(&img, &mut blurred, Size::new(5, 5), 1.5).expect("blur");
    blurred
}

#[test]
fn opencv_klt_recovers_a_synthetic_shift() {
    let big = texture(200, 200, 11);
    let (dx, dy) = (3, 2);
    let a = Mat::roi(&big, opencv::core::Rect::new(20, 20, 160, 160))
        .expect("roi")
        .try_clone()
        .expect("a");
    // b is a viewed from a camera moved by (-dx, -dy): content shifts by (+dx, +dy).
    let b = Mat::roi(&big, opencv::core::Rect::new(20 - dx, 20 - dy, 160, 160))
        .expect("roi")
        .try_clone()
        .expect("b");
    let mut corners = Vector::<Point2f>::new();
    imgproc::good_features_to_track_def(&a, &mut corners, 50, 0.01, 5.0).expect("features");
    assert!(
        corners.len() >= 20,
        "textured image has corners: {}",
        corners.len()
    );
    let mut next = Vector::<Point2f>::new();
    let mut status = Vector::<u8>::new();
    let mut err = Vector::<f32>::new();
    video::calc_optical_flow_pyr_lk(
        &a,
        &b,
        &corners,
        &mut next,
        &mut status,
        &mut err,
        Size::new(21, 21),
        3,
        TermCriteria::new(3, 30, 0.01).expect("criteria"),
        0,
        1e-4,
    )
    .expect("klt");
    let mut fx: Vec<f32> = Vec::new();
    let mut fy: Vec<f32> = Vec::new();
    for i in 0..corners.len() {
        if status.get(i).expect("status") == 1 {
            let (p, q) = (corners.get(i).expect("p"), next.get(i).expect("q"));
            fx.push(q.x - p.x);
            fy.push(q.y - p.y);
        }
    }
    fx.sort_by(f32::total_cmp);
    fy.sort_by(f32::total_cmp);
    let (mx, my) = (fx[fx.len() / 2], fy[fy.len() / 2]);
    assert!(
        (mx - dx as f32).abs() < 0.1 && (my - dy as f32).abs() < 0.1,
        "median flow ({mx}, {my})"
    );
}

fn gradient(w: u32, h: u32) -> RgbImage {
    let mut data = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            data.extend_from_slice(&[(x * 255 / w) as u8, (y * 255 / h) as u8, 128]);
        }
    }
    RgbImage::new(w, h, data).expect("image")
}

#[test]
fn images_round_trip_and_bad_ones_are_refused() {
    let limits = ImageLimits::default();
    let img = gradient(64, 48);
    let png = navi_vision::encode_png(&img).expect("png");
    assert_eq!(navi_vision::decode(&png, &limits).expect("decode"), img);
    let jpg = navi_vision::encode_jpeg(&img, 90).expect("jpeg");
    let back = navi_vision::decode(&jpg, &limits).expect("decode");
    let max_err = back
        .data
        .iter()
        .zip(&img.data)
        .map(|(a, b)| a.abs_diff(*b))
        .max()
        .unwrap_or(0);
    assert!(max_err < 24, "jpeg error {max_err}");

    let corrupt = EncodedImage {
        data: jpg.data[..jpg.data.len() / 8].to_vec(),
        ..jpg.clone()
    };
    assert!(navi_vision::decode(&corrupt, &limits).is_err());
    let garbage = EncodedImage {
        encoding: ImageEncoding::Png,
        width: 64,
        height: 48,
        data: b"not a png".to_vec(),
    };
    let err = navi_vision::decode(&garbage, &limits).expect_err("garbage");
    assert!(err.to_string().contains("cannot decode"), "{err}");
    let lying = EncodedImage {
        width: 65,
        ..png.clone()
    };
    assert!(matches!(
        navi_vision::decode(&lying, &limits),
        Err(navi_vision::VisionError::DimensionMismatch { .. })
    ));
    let zero = EncodedImage { width: 0, ..png };
    assert!(navi_vision::decode(&zero, &limits).is_err());
}

/// A JPEG of SOI, a baseline frame header claiming `width` x `height`, and EOI: what a
/// decompression bomb looks like to the header reader, in a few dozen bytes.
fn jpeg_bomb(width: u16, height: u16) -> Vec<u8> {
    let mut v = vec![0xFF, 0xD8, 0xFF, 0xC0, 0x00, 0x11, 0x08];
    v.extend_from_slice(&height.to_be_bytes());
    v.extend_from_slice(&width.to_be_bytes());
    v.extend_from_slice(&[3, 1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1]);
    v.extend_from_slice(&[0xFF, 0xD9]);
    v
}

/// A PNG of signature, IHDR claiming `width` x `height` and IEND.
fn png_bomb(width: u32, height: u32) -> Vec<u8> {
    let mut v = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    v.extend_from_slice(&13u32.to_be_bytes());
    v.extend_from_slice(b"IHDR");
    v.extend_from_slice(&width.to_be_bytes());
    v.extend_from_slice(&height.to_be_bytes());
    v.extend_from_slice(&[8, 2, 0, 0, 0, 0, 0, 0, 0]);
    v.extend_from_slice(&[0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82]);
    v
}

#[test]
fn decode_refuses_a_header_larger_than_declared_before_decoding() {
    use navi_vision::VisionError;
    let limits = ImageLimits::default();
    for (encoding, data) in [
        (ImageEncoding::Jpeg, jpeg_bomb(20000, 20000)),
        (ImageEncoding::Png, png_bomb(20000, 20000)),
    ] {
        let declared_small = EncodedImage {
            encoding,
            width: 224,
            height: 224,
            data: data.clone(),
        };
        match navi_vision::decode(&declared_small, &limits) {
            Err(VisionError::DimensionMismatch {
                actual_w: 20000,
                actual_h: 20000,
                ..
            }) => {}
            other => panic!("{encoding:?} bomb: {other:?}"),
        }
        let declared_true = EncodedImage {
            encoding,
            width: 20000,
            height: 20000,
            data,
        };
        assert!(
            matches!(
                navi_vision::decode(&declared_true, &limits),
                Err(VisionError::Image(navi_domain::ImageError::TooLarge { .. }))
            ),
            "{encoding:?} bomb declared at its true size"
        );
    }
}

#[test]
fn decode_refuses_mislabelled_truncated_and_tiny_images() {
    let limits = ImageLimits::default();
    let img = gradient(64, 48);
    let png = navi_vision::encode_png(&img).expect("png");
    let jpg = navi_vision::encode_jpeg(&img, 90).expect("jpeg");
    let cases = [
        (
            "png labelled jpeg",
            EncodedImage {
                encoding: ImageEncoding::Jpeg,
                ..png.clone()
            },
            "not Jpeg",
        ),
        (
            "jpeg labelled png",
            EncodedImage {
                encoding: ImageEncoding::Png,
                ..jpg.clone()
            },
            "not Png",
        ),
        (
            "jpeg cut in half",
            EncodedImage {
                data: jpg.data[..jpg.data.len() / 2].to_vec(),
                ..jpg.clone()
            },
            "truncated",
        ),
        (
            "png cut in half",
            EncodedImage {
                data: png.data[..png.data.len() / 2].to_vec(),
                ..png.clone()
            },
            "truncated",
        ),
        (
            "1x1",
            EncodedImage::from_rgb(RgbImage::new(1, 1, vec![0; 3]).expect("1x1")),
            "smaller than the 16x16 minimum",
        ),
    ];
    for (name, image, expected) in cases {
        let err = navi_vision::decode(&image, &limits).expect_err(name);
        assert!(err.to_string().contains(expected), "{name}: {err}");
    }
}
