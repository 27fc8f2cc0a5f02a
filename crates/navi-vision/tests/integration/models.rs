//! GroundingDINO and SAM runners end to end through ONNX Runtime, on tiny random-weight
//! stand-ins with the official signatures (generated here into a temp dir) and a real
//! image from the repository. The stand-ins' numbers mean nothing, so detection checks
//! structure (boxes inside the image, scores above the thresholds, NMS, phrases from the
//! caption); the SAM stand-in's masks follow the box prompt, so segmentation checks
//! geometry too.

use navi_domain::{EncodedImage, ImageEncoding, ImageLimits, RgbImage};
use navi_onnx_build::stand_ins::{
    GroundingDinoSpec, SamDecoderSpec, SamEncoderSpec, grounding_dino, sam_decoder, sam_encoder,
};
use navi_vision::grounding_dino::{
    GroundedDetection, GroundingDino, GroundingDinoConfig, GroundingDinoError, PixelBox,
};
use navi_vision::sam::{Sam, SamConfig, SamError, SamPoint, SamPrompt};
use std::path::PathBuf;

/// A small uncased vocabulary in upstream's layout (specials first, ids = lines).
const VOCAB: &str = "[PAD]\n[UNK]\n[CLS]\n[SEP]\n[MASK]\n.\n?\n,\nthe\ndoor\nwooden\ngreen\nplant\n##s\nchair\ntable\nbed\nstairs\nsofa\nwindow\n";

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("navi-vision-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn write(dir: &std::path::Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("write");
    path
}

/// A rendered episode sheet shipped in docs/ (680 x 452, not square).
fn real_image() -> RgbImage {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/img/val_unseen_0-sheet.png"
    );
    let data = std::fs::read(path).expect("docs image");
    let w = u32::from_be_bytes(data[16..20].try_into().expect("ihdr"));
    let h = u32::from_be_bytes(data[20..24].try_into().expect("ihdr"));
    let img = EncodedImage {
        encoding: ImageEncoding::Png,
        width: w,
        height: h,
        data,
    };
    navi_vision::decode(&img, &ImageLimits::default()).expect("decode")
}

fn flipped(img: &RgbImage) -> RgbImage {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut data = vec![0u8; img.data.len()];
    for y in 0..h {
        for x in 0..w {
            let (s, d) = ((y * w + x) * 3, (y * w + (w - 1 - x)) * 3);
            data[d..d + 3].copy_from_slice(&img.data[s..s + 3]);
        }
    }
    RgbImage::new(img.width, img.height, data).expect("image")
}

fn load_dino(
    dir: &std::path::Path,
    spec: &GroundingDinoSpec,
    cfg: GroundingDinoConfig,
) -> GroundingDino {
    let model = write(dir, "groundingdino.onnx", &grounding_dino(spec));
    let vocab = write(dir, "vocab.txt", VOCAB.as_bytes());
    GroundingDino::from_files(&model, &vocab, cfg).expect("load grounding dino")
}

fn check_structure(
    dets: &[GroundedDetection],
    phrases: &[&str],
    img: &RgbImage,
    cfg: &GroundingDinoConfig,
) {
    assert!(dets.len() <= cfg.max_detections);
    for d in dets {
        assert!(d.bbox.is_inside(img.width, img.height), "{d:?}");
        assert!(
            d.score > cfg.box_threshold && d.score > cfg.text_threshold && d.score <= 1.0,
            "{d:?}"
        );
        assert_eq!(phrases[d.phrase_index], d.phrase, "{d:?}");
    }
    for w in dets.windows(2) {
        assert!(w[0].score >= w[1].score, "sorted by score");
    }
    for (i, a) in dets.iter().enumerate() {
        for b in &dets[i + 1..] {
            if a.phrase_index == b.phrase_index {
                assert!(a.bbox.iou(&b.bbox) <= cfg.nms_iou, "nms: {a:?} {b:?}");
            }
        }
    }
}

#[test]
fn runners_can_be_shared_between_threads() {
    fn shareable<T: Send + Sync>() {}
    shareable::<GroundingDino>();
    shareable::<Sam>();
}

#[test]
fn grounding_dino_detects_on_a_real_image() {
    let dir = temp_dir("gdino");
    let img = real_image();
    let phrases = ["door", "green plant", "Wooden chairs", "the table"];
    let cfg = GroundingDinoConfig {
        max_detections: 1000,
        ..Default::default()
    };
    let dino = load_dino(&dir, &GroundingDinoSpec::default(), cfg.clone());
    let dets = dino.detect(&img, &phrases).expect("detect");
    assert!(
        dets.len() >= 3,
        "the stand-in finds something: {}",
        dets.len()
    );
    check_structure(&dets, &phrases, &img, &cfg);
    let used: std::collections::BTreeSet<usize> = dets.iter().map(|d| d.phrase_index).collect();
    assert!(
        used.len() >= 2,
        "more than one phrase wins somewhere: {used:?}"
    );

    // A stricter threshold keeps exactly the detections scoring above it.
    let strict_cfg = GroundingDinoConfig {
        box_threshold: 0.6,
        ..cfg.clone()
    };
    let strict = load_dino(&dir, &GroundingDinoSpec::default(), strict_cfg.clone())
        .detect(&img, &phrases)
        .expect("detect");
    let expected: Vec<&GroundedDetection> = dets.iter().filter(|d| d.score > 0.6).collect();
    assert_eq!(strict.iter().collect::<Vec<_>>(), expected);
    check_structure(&strict, &phrases, &img, &strict_cfg);

    // Without suppression there are more boxes, and the suppressed result is a subset.
    let all = load_dino(
        &dir,
        &GroundingDinoSpec::default(),
        GroundingDinoConfig {
            nms_iou: 1.0,
            ..cfg.clone()
        },
    )
    .detect(&img, &phrases)
    .expect("detect");
    assert!(
        all.len() > dets.len(),
        "nms suppressed nothing: {}",
        all.len()
    );
    assert!(dets.iter().all(|d| all.contains(d)));

    // Nothing scores above 1.
    let none = load_dino(
        &dir,
        &GroundingDinoSpec::default(),
        GroundingDinoConfig {
            box_threshold: 1.0,
            ..cfg.clone()
        },
    );
    assert!(none.detect(&img, &phrases).expect("detect").is_empty());

    // The detection bound holds.
    let capped = load_dino(
        &dir,
        &GroundingDinoSpec::default(),
        GroundingDinoConfig {
            max_detections: 2,
            ..cfg.clone()
        },
    );
    assert_eq!(
        capped.detect(&img, &phrases).expect("detect"),
        dets[..2].to_vec()
    );

    // A batch gives what single runs give, per image and in order.
    let other = flipped(&img);
    let batch = dino
        .detect_batch(&[img.clone(), other.clone()], &phrases)
        .expect("batch");
    let single_other = dino.detect(&other, &phrases).expect("detect");
    assert_eq!(batch.len(), 2);
    for (got, want) in [(&batch[0], &dets), (&batch[1], &single_other)] {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want.iter()) {
            assert_eq!(g.phrase_index, w.phrase_index);
            assert!((g.score - w.score).abs() < 1e-4);
            assert!((g.bbox.x_min - w.bbox.x_min).abs() < 1e-2);
            assert!((g.bbox.y_max - w.bbox.y_max).abs() < 1e-2);
        }
    }
    assert_ne!(dets, single_other, "the image matters");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn grounding_dino_with_fixed_input_and_small_outputs() {
    let dir = temp_dir("gdino-fixed");
    let img = real_image();
    let spec = GroundingDinoSpec {
        queries: 50,
        max_text_len: 16,
        fixed_hw: Some((480, 640)),
        seed: 5,
        ..Default::default()
    };
    let cfg = GroundingDinoConfig {
        box_threshold: 0.3,
        text_threshold: 0.3,
        ..Default::default()
    };
    let dino = load_dino(&dir, &spec, cfg.clone());
    assert_eq!(dino.input_size(img.width, img.height), (640, 480));
    let phrases = ["door", "bed"];
    let dets = dino.detect(&img, &phrases).expect("detect");
    check_structure(&dets, &phrases, &img, &cfg);
    // 17 tokens do not fit the model's 16 token slots: a clear error, not garbage.
    let many = [
        "door", "bed", "sofa", "table", "window", "stairs", "chair", "plant",
    ];
    let err = dino
        .detect(&img, &many)
        .expect_err("too many tokens for the model");
    assert!(
        matches!(&err, GroundingDinoError::BadOutput(m) if m.contains("16 token slots")),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn grounding_dino_names_the_missing_input_and_bounds_the_caption() {
    let dir = temp_dir("gdino-names");
    let spec = GroundingDinoSpec {
        image_input: "image".into(),
        ..Default::default()
    };
    let model = write(&dir, "bad.onnx", &grounding_dino(&spec));
    let vocab = write(&dir, "vocab.txt", VOCAB.as_bytes());
    let err = GroundingDino::from_files(&model, &vocab, GroundingDinoConfig::default())
        .expect_err("input name mismatch");
    match &err {
        GroundingDinoError::MissingInput { name, available } => {
            assert_eq!(name, "img");
            assert!(available.contains(&"image".to_string()));
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("\"img\""), "{err}");

    let no_dot = write(&dir, "vocab-no-dot.txt", b"[UNK]\n[CLS]\n[SEP]\ndoor\n");
    let ok_model = write(
        &dir,
        "ok.onnx",
        &grounding_dino(&GroundingDinoSpec::default()),
    );
    let err = GroundingDino::from_files(&ok_model, &no_dot, GroundingDinoConfig::default())
        .expect_err("vocabulary without the separator");
    assert!(err.to_string().contains("\".\""), "{err}");

    let dino =
        GroundingDino::from_files(&ok_model, &vocab, GroundingDinoConfig::default()).expect("load");
    let img = real_image();
    let long = vec!["wooden door"; 33];
    let err = dino.detect(&img, &long).expect_err("too many phrases");
    assert!(err.is_bad_input(), "{err}");
    let words = "door ".repeat(300);
    let err = dino
        .detect(&img, &[words.as_str()])
        .expect_err("caption too long");
    assert!(
        matches!(err, GroundingDinoError::CaptionTooLong { max: 256, .. }),
        "{err}"
    );
    let err = dino.detect_batch(&[], &["door"]).expect_err("no images");
    assert!(err.is_bad_input());
    std::fs::remove_dir_all(&dir).ok();
}

struct SamFiles {
    dir: PathBuf,
}

impl SamFiles {
    fn new(name: &str) -> Self {
        SamFiles {
            dir: temp_dir(name),
        }
    }

    fn load(
        &self,
        enc: &SamEncoderSpec,
        dec: &SamDecoderSpec,
        cfg: SamConfig,
    ) -> Result<Sam, SamError> {
        let e = write(&self.dir, "encoder.onnx", &sam_encoder(enc));
        let d = write(&self.dir, "decoder.onnx", &sam_decoder(dec));
        Sam::from_files(&e, &d, cfg)
    }
}

impl Drop for SamFiles {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.dir).ok();
    }
}

fn assert_near_box(got: PixelBox, want: PixelBox, tol: f32) {
    for (g, w) in [
        (got.x_min, want.x_min),
        (got.y_min, want.y_min),
        (got.x_max, want.x_max),
        (got.y_max, want.y_max),
    ] {
        assert!(
            (g - w).abs() <= tol,
            "mask box {got:?}, expected {want:?} within {tol} px"
        );
    }
}

#[test]
fn sam_segments_a_detection_box_on_a_real_image() {
    let files = SamFiles::new("sam");
    let img = real_image();
    let sam = files
        .load(
            &SamEncoderSpec::default(),
            &SamDecoderSpec::default(),
            SamConfig::default(),
        )
        .expect("load sam");
    assert_eq!(sam.encoder_input(), "input_image");
    let emb = sam.embed(&img).expect("embed");
    assert_eq!(emb.shape(), &[1, 256, 64, 64]);
    let bbox = PixelBox {
        x_min: 100.0,
        y_min: 80.0,
        x_max: 400.0,
        y_max: 300.0,
    };
    let m = sam.segment_box(&emb, &bbox).expect("segment");
    assert_eq!((m.mask.width, m.mask.height), (img.width, img.height));
    assert_eq!(m.mask.data.len(), (img.width * img.height) as usize);
    assert!(m.mask.data.iter().all(|v| *v <= 1));
    // The stand-in predicts IoU 0.9 for its exact-box mask (index 1), less for the
    // shrunk and grown ones.
    assert_eq!((m.mask_index, m.candidates), (1, 4));
    assert!(
        (m.iou_prediction - 0.9).abs() < 0.01,
        "{}",
        m.iou_prediction
    );
    assert_near_box(m.mask.bounding_box().expect("non-empty"), bbox, 2.0);
    let area_ratio = m.mask.area_px() as f32 / bbox.area();
    assert!((area_ratio - 1.0).abs() < 0.03, "area ratio {area_ratio}");
    let packed = m.mask.to_packed_bits();
    assert_eq!(packed.len(), (img.width * img.height).div_ceil(8) as usize);

    // When another mask is predicted best, that one is returned: grown by 12 px of the
    // 1024 frame, i.e. 12 * 680 / 1024 = 8 px of the image.
    let grown = files
        .load(
            &SamEncoderSpec::default(),
            &SamDecoderSpec {
                iou: vec![0.2, 0.3, 0.95, 0.1],
                ..Default::default()
            },
            SamConfig::default(),
        )
        .expect("load sam");
    let g = grown.segment_boxes(&img, &[bbox]).expect("segment");
    assert_eq!(g[0].mask_index, 2);
    let d = 12.0 * img.width as f32 / 1024.0;
    assert_near_box(
        g[0].mask.bounding_box().expect("non-empty"),
        PixelBox {
            x_min: bbox.x_min - d,
            y_min: bbox.y_min - d,
            x_max: bbox.x_max + d,
            y_max: bbox.y_max + d,
        },
        2.0,
    );

    // Without `low_res_masks` the decoder's own `masks` are used: the same mask.
    let no_low = files
        .load(
            &SamEncoderSpec::default(),
            &SamDecoderSpec {
                low_res_output: false,
                ..Default::default()
            },
            SamConfig::default(),
        )
        .expect("load sam");
    let n = no_low
        .segment_box(&no_low.embed(&img).expect("embed"), &bbox)
        .expect("segment");
    let differ = n
        .mask
        .data
        .iter()
        .zip(&m.mask.data)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        (differ as f32) < 0.01 * m.mask.area_px() as f32,
        "{differ} pixels differ between the two paths"
    );
}

#[test]
fn sam_prompts_are_checked_and_encoded() {
    let files = SamFiles::new("sam-prompt");
    let img = real_image();
    let sam = files
        .load(
            &SamEncoderSpec::default(),
            &SamDecoderSpec::default(),
            SamConfig::default(),
        )
        .expect("load sam");
    let emb = sam.embed(&img).expect("embed");
    // Box corners labelled 2 and 3 in the 1024 frame (680 x 452 -> 1024 x 681).
    let (coords, labels) = sam
        .prompt_inputs(
            &emb,
            &SamPrompt {
                points: vec![],
                bbox: Some(PixelBox {
                    x_min: 0.0,
                    y_min: 226.0,
                    x_max: 680.0,
                    y_max: 452.0,
                }),
            },
        )
        .expect("box prompt");
    assert_eq!(labels, vec![2.0, 3.0]);
    let sy = 681.0 / 452.0;
    let want = [0.0, 226.0 * sy, 1024.0, 681.0];
    for (g, w) in coords.iter().zip(want) {
        assert!((g - w).abs() < 1e-3, "{coords:?}");
    }
    // Points alone get the padding point labelled -1.
    let points = SamPrompt {
        points: vec![
            SamPoint {
                x_px: 340.0,
                y_px: 226.0,
                positive: true,
            },
            SamPoint {
                x_px: 10.0,
                y_px: 10.0,
                positive: false,
            },
        ],
        bbox: None,
    };
    let (coords, labels) = sam.prompt_inputs(&emb, &points).expect("point prompt");
    assert_eq!(labels, vec![1.0, 0.0, -1.0]);
    assert_eq!(coords.len(), 6);
    let m = sam.segment(&emb, &points).expect("segment points");
    assert_eq!((m.mask.width, m.mask.height), (img.width, img.height));

    for bad in [
        SamPrompt::default(),
        SamPrompt {
            points: vec![],
            bbox: Some(PixelBox {
                x_min: 700.0,
                y_min: 0.0,
                x_max: 900.0,
                y_max: 10.0,
            }),
        },
        SamPrompt {
            points: vec![SamPoint {
                x_px: f32::NAN,
                y_px: 1.0,
                positive: true,
            }],
            bbox: None,
        },
    ] {
        let err = sam.segment(&emb, &bad).expect_err("bad prompt");
        assert!(err.is_bad_input(), "{err}");
    }
    let many = vec![
        PixelBox {
            x_min: 0.0,
            y_min: 0.0,
            x_max: 5.0,
            y_max: 5.0
        };
        navi_vision::sam::MAX_BOXES + 1
    ];
    assert!(matches!(
        sam.segment_boxes(&img, &many),
        Err(SamError::TooManyBoxes { .. })
    ));
}

#[test]
fn sam_encoder_input_name_is_configurable() {
    let files = SamFiles::new("sam-names");
    let enc = SamEncoderSpec {
        input_name: "images".into(),
        ..Default::default()
    };
    let sam = files
        .load(&enc, &SamDecoderSpec::default(), SamConfig::default())
        .expect("the only input is taken by default");
    assert_eq!(sam.encoder_input(), "images");
    let named = SamConfig {
        encoder_input: Some("images".into()),
        ..Default::default()
    };
    assert!(files.load(&enc, &SamDecoderSpec::default(), named).is_ok());
    let wrong = SamConfig {
        encoder_input: Some("input_image".into()),
        ..Default::default()
    };
    let err = files
        .load(&enc, &SamDecoderSpec::default(), wrong)
        .expect_err("wrong name");
    match &err {
        SamError::MissingInput {
            model,
            name,
            available,
        } => {
            assert_eq!((*model, name.as_str()), ("encoder", "input_image"));
            assert_eq!(available, &vec!["images".to_string()]);
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("input_image"), "{err}");
    // A decoder is not an encoder: its inputs are named in the error.
    let d = write(
        &files.dir,
        "dec.onnx",
        &sam_decoder(&SamDecoderSpec::default()),
    );
    let err = Sam::from_files(&d, &d, SamConfig::default()).expect_err("decoder as encoder");
    assert!(err.to_string().contains("point_coords"), "{err}");
}
