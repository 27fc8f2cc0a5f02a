//! navi-seg model loading and its contract on tiny stand-ins: the card is read from
//! disk and checked, outputs are bound by name and shape-checked, the input is the
//! area-resized image / 255. The evaluation on rendered val_unseen views is tested in
//! crates/navi-eval/tests/integration/perception_eval.rs.

use crate::common;

use common::*;
use navi_domain::RgbImage;
use navi_perception::navi_seg::{self, ModelCard};
use navi_perception::{Backend, NaviSeg, NaviSegOptions, PerceptionConfig, PerceptionService};

#[test]
fn loads_from_a_directory_and_checks_the_card() {
    let dir = model_dir("load", &random_model(3), &card());
    let seg = NaviSeg::load(&dir, NaviSegOptions::default()).expect("loads");
    assert_eq!(seg.card().classes.len(), 30);
    assert_eq!(seg.card().room_types.len(), 12);
    assert_eq!(seg.name(), "navi-seg");
    assert_eq!(seg.classes()[4], "door");

    // The service finds it through NAVI_PERCEPTION_MODEL_DIR.
    let cfg = PerceptionConfig {
        model_dir: dir.clone(),
        ..PerceptionConfig::default()
    };
    let svc = PerceptionService::new(cfg).expect("service");
    assert_eq!(svc.registry().names(), vec!["navi-seg"]);

    let missing = std::env::temp_dir().join("navi-perception-no-such-dir");
    let err = NaviSeg::load(&missing, NaviSegOptions::default()).expect_err("missing");
    assert!(err.to_string().contains("no-such-dir"), "{err}");

    type Edit = Box<dyn Fn(&mut ModelCard)>;
    let bad_cards: Vec<(&str, Edit)> = vec![
        ("no output", Box::new(|c| c.outputs.seg = "logits".into())),
        ("no input", Box::new(|c| c.input.name = "pixels".into())),
        ("no floor", Box::new(|c| c.classes[1] = "ground".into())),
        ("duplicate", Box::new(|c| c.classes[5] = "door".into())),
        ("huge input", Box::new(|c| c.input.width = 5000)),
        ("no rooms", Box::new(|c| c.room_types.clear())),
    ];
    for (what, edit) in bad_cards {
        let mut c = card();
        edit(&mut c);
        let err =
            NaviSeg::from_parts(&random_model(3), c, NaviSegOptions::default()).expect_err(what);
        assert!(err.to_string().starts_with("model:"), "{what}: {err}");
    }
    let err = ModelCard::parse(b"{\"name\": \"navi-seg\"}").expect_err("incomplete card");
    assert!(err.to_string().contains("model card"), "{err}");
}

#[test]
fn a_card_that_disagrees_with_the_model_fails_at_inference_not_silently() {
    let mut c = card();
    c.classes.pop(); // 29 names for 30 logits
    let seg = NaviSeg::from_parts(&random_model(3), c, NaviSegOptions::default()).expect("loads");
    let img = RgbImage::new(224, 224, vec![90; 224 * 224 * 3]).expect("img");
    let err = seg.infer(&[img]).expect_err("shape mismatch");
    assert!(err.to_string().contains("seg output"), "{err}");
}

#[test]
fn input_is_the_area_resized_image_over_255_planar() {
    let seg = backend(&random_model(1));
    // 224x224 with a 2x2 checker of values: area resize to 112 averages each 2x2 block.
    let mut data = vec![0u8; 224 * 224 * 3];
    for y in 0..224 {
        for x in 0..224 {
            let v = if (x + y) % 2 == 0 { 200 } else { 100 };
            let i = (y * 224 + x) * 3;
            data[i] = v;
            data[i + 1] = (x % 256) as u8;
            data[i + 2] = 10;
        }
    }
    let img = RgbImage::new(224, 224, data).expect("img");
    let t = seg.preprocess(&[img.clone(), img]).expect("tensor");
    let plane = 112 * 112;
    assert_eq!(t.len(), 2 * 3 * plane);
    for b in 0..2 {
        let base = b * 3 * plane;
        // Red: every block holds two 200s and two 100s.
        assert!((t[base + 5 * 112 + 7] - 150.0 / 255.0).abs() < 1e-3);
        // Green: x = 14, 15 -> 14.5.
        assert!((t[base + plane + 5 * 112 + 7] - 14.5 / 255.0).abs() < 2.5e-3);
        assert!((t[base + 2 * plane] - 10.0 / 255.0).abs() < 1e-6);
    }
}

#[test]
fn the_default_model_dir_is_the_workspace_assets() {
    let d = PerceptionConfig::default().model_dir;
    assert_eq!(d, std::path::PathBuf::from(navi_seg::DEFAULT_DIR));
    let resolved = navi_seg::resolve_dir(&d);
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    if root
        .join(navi_seg::DEFAULT_DIR)
        .join(navi_seg::CARD_FILE)
        .exists()
    {
        assert!(resolved.join(navi_seg::CARD_FILE).exists());
    } else {
        assert_eq!(resolved, d);
    }
}
