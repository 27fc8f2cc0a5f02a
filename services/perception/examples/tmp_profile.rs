use navi_perception::{NaviSeg, NaviSegOptions, Backend};
use navi_domain::RgbImage;
use std::time::Instant;
fn cpu() -> u64 { std::fs::read_to_string("/proc/thread-self/schedstat").unwrap().split_whitespace().next().unwrap().parse().unwrap() }
fn main() {
    let seg = NaviSeg::load(std::path::Path::new("assets/navi-seg"), NaviSegOptions { share: false, ..Default::default() }).unwrap();
    let imgs: Vec<RgbImage> = navi_perception::evaluation::scan_views(2026).unwrap().into_iter().map(|i| RgbImage::new(i.width, i.height, i.data).unwrap()).collect();
    let n = 30;
    let phrases = vec!["doorway".to_string(), "the kitchen counter".to_string()];
    let (mut pre, mut model, mut post, mut det) = (0u64, 0u64, 0u64, 0u64);
    for _ in 0..n {
        let c = cpu(); let input = seg.preprocess(&imgs).unwrap(); pre += cpu() - c;
        let c = cpu(); let raw = seg.run_model(input, 6).unwrap(); model += cpu() - c;
        let c = cpu();
        let plane = raw.seg_h * raw.seg_w;
        let maps: Vec<_> = (0..6).map(|b| navi_perception::segmentation::LabelMap::from_logits(&raw.seg[b*30*plane..(b+1)*30*plane], 30, raw.seg_h, raw.seg_w, 224, 224)).collect();
        post += cpu() - c;
        let c = cpu();
        for m in &maps { for cl in [4u8, 10u8] { let _ = m.instances(cl, 100).unwrap(); } }
        det += cpu() - c;
    }
    let t = Instant::now(); let c = cpu();
    for _ in 0..n { let _ = seg.detect(&imgs, &phrases, 0.0).unwrap(); }
    let full = (cpu() - c) as f64 / 1e6 / n as f64;
    println!("pre {:.2} model {:.2} upsample {:.2} instances {:.2} full detect {:.2} (wall {:.2}) ms", pre as f64/1e6/n as f64, model as f64/1e6/n as f64, post as f64/1e6/n as f64, det as f64/1e6/n as f64, full, t.elapsed().as_secs_f64()*1e3/n as f64);
}
