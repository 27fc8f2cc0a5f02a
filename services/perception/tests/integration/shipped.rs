//! Behaviour of the shipped navi-seg model (assets/navi-seg) on rendered val_unseen
//! views, through the service. These tests need the trained model file; when it is
//! not in the repository they say so on stderr and check nothing else.

use crate::common;

use common::*;
use navi_perception::navi_seg::{self, NaviSeg};
use navi_perception::{NaviSegOptions, Registry};
use navi_proto::v1;
use std::sync::Arc;

fn shipped() -> Option<NaviSeg> {
    let dir = navi_seg::resolve_dir(std::path::Path::new(navi_seg::DEFAULT_DIR));
    if !dir.join(navi_seg::CARD_FILE).exists() || !dir.join(navi_seg::MODEL_FILE).exists() {
        eprintln!(
            "SKIPPED: the shipped model is not at {} (navi-seg.onnx + model.json): \
             nothing was checked",
            dir.display()
        );
        return None;
    }
    Some(NaviSeg::load(&dir, NaviSegOptions::default()).expect("the shipped model loads"))
}

fn labelled_views(n: usize, seed: u64) -> Vec<navi_world::LabelledView> {
    let mut out = Vec::new();
    let mut s = 0;
    while out.len() < n {
        let world = navi_sim::benchmark::build_world(&navi_sim::benchmark::scene_id(
            navi_sim::benchmark::Split::ValUnseen,
            2026,
            s % 11,
        ))
        .expect("world");
        out.extend(
            navi_world::sample_labelled_views(
                &world,
                6,
                seed + s,
                &navi_world::RenderConfig::default(),
            )
            .expect("views"),
        );
        s += 1;
    }
    out.truncate(n);
    out
}

#[test]
fn the_card_matches_the_simulator_labels() {
    let Some(seg) = shipped() else { return };
    let c = seg.card();
    assert_eq!(c.classes, class_names());
    assert_eq!(
        c.room_types,
        ROOMS.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    );
    assert_eq!(c.outputs.seg, "seg_logits");
    assert_eq!(c.outputs.room, "room_logits");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn floor_is_found_in_the_lower_half_of_rendered_views() {
    let Some(seg) = shipped() else { return };
    let mut r = Registry::new("navi-seg");
    r.register(Arc::new(seg)).expect("register");
    let mut h = spawn_with(navi_perception::PerceptionConfig::default(), r).await;
    let views = labelled_views(12, 91);
    let (mut inter, mut union, mut lower, mut predicted) = (0usize, 0usize, 0usize, 0usize);
    for chunk in views.chunks(6) {
        let images: Vec<v1::Image> = chunk
            .iter()
            .map(|v| raw(v.width as u32, v.height as u32, v.rgb.clone()))
            .collect();
        let masks = h
            .client
            .floor_mask(v1::FloorMaskRequest { images })
            .await
            .expect("floor mask")
            .into_inner()
            .masks;
        for (v, m) in chunk.iter().zip(&masks) {
            for y in 0..v.height {
                for x in 0..v.width {
                    let truth = v.labels[y * v.width + x] == FLOOR as u8;
                    let pred = mask_get(m, x as u32, y as u32);
                    inter += (truth && pred) as usize;
                    union += (truth || pred) as usize;
                    predicted += pred as usize;
                    lower += (pred && y >= v.height / 2) as usize;
                }
            }
        }
    }
    let iou = inter as f64 / union.max(1) as f64;
    let precision = inter as f64 / predicted.max(1) as f64;
    let recall = inter as f64 / (union + inter - predicted).max(1) as f64;
    let in_lower = lower as f64 / predicted.max(1) as f64;
    eprintln!(
        "floor IoU {iou:.3}, precision {precision:.3}, recall {recall:.3}, \
         {:.1} % of predicted floor in the lower half",
        in_lower * 100.0
    );
    assert!(predicted > 0, "some floor is found");
    assert!(in_lower > 0.95, "floor below the horizon: {in_lower:.3}");
    // Most of the true floor is found; how clean the mask is (IoU) is the
    // evaluation's figure (`navi eval perception`), printed above.
    assert!(recall > 0.6, "floor recall {recall:.3}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn doorways_are_detected_where_the_simulator_drew_doors() {
    let Some(seg) = shipped() else { return };
    let mut r = Registry::new("navi-seg");
    r.register(Arc::new(seg)).expect("register");
    let mut h = spawn_with(navi_perception::PerceptionConfig::default(), r).await;
    // Views with a sizeable door (>= 3 % of the image).
    let views: Vec<_> = labelled_views(60, 17)
        .into_iter()
        .filter(|v| {
            v.labels.iter().filter(|l| **l == DOOR as u8).count() * 100 >= 3 * v.labels.len()
        })
        .take(12)
        .collect();
    assert!(views.len() >= 4, "enough views with doors: {}", views.len());
    let mut hits = 0;
    for chunk in views.chunks(6) {
        let images: Vec<v1::Image> = chunk
            .iter()
            .map(|v| raw(v.width as u32, v.height as u32, v.rgb.clone()))
            .collect();
        let resp = h
            .client
            .detect(v1::DetectRequest {
                images,
                phrases: vec!["the doorway".into()],
                backend: String::new(),
                min_score: 0.3,
            })
            .await
            .expect("detect")
            .into_inner();
        for (v, r) in chunk.iter().zip(&resp.results) {
            // A detection whose mask is mostly on true door pixels.
            let good = r.detections.iter().any(|d| {
                let m = d.mask.as_ref().expect("mask");
                let on = (0..v.labels.len())
                    .filter(|i| mask_get(m, (i % v.width) as u32, (i / v.width) as u32))
                    .filter(|i| v.labels[*i] == DOOR as u8)
                    .count();
                on * 2 > mask_count(m)
            });
            hits += good as usize;
        }
    }
    eprintln!("doors found in {hits} of {} views", views.len());
    assert!(hits * 4 >= views.len() * 3, "{hits} of {}", views.len());
}
