//! The decomposition report over the 100 real OpenNav R2R-CE instructions.
//! `cargo test -p navi-eval --test integration decompose_report:: -- --nocapture` prints it.

use std::path::PathBuf;

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/r2r-ce/OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz")
}

#[test]
fn report_over_the_real_instructions() {
    let path = data();
    if !path.exists() {
        eprintln!("skipping: {} is absent", path.display());
        return;
    }
    let r = navi_eval::decompose_report(&path).expect("report");
    println!("{}", serde_json::to_string_pretty(&r).expect("json"));
    assert_eq!(r["instructions"], 100);
    assert_eq!(r["decomposed"], 100);
    let cov = &r["coverage"];
    assert_eq!(cov["with_terminal"].as_f64(), Some(1.0));
    assert!(cov["with_entity"].as_f64().expect("f64") >= 0.95, "{cov}");
    assert!(
        cov["terminal_with_target"].as_f64().expect("f64") >= 0.85,
        "{cov}"
    );
    assert!(
        cov["clause_coverage"].as_f64().expect("f64") >= 0.95,
        "{cov}"
    );
    assert!(
        cov["sentence_coverage"].as_f64().expect("f64") >= 0.97,
        "{cov}"
    );
    assert_eq!(cov["fallbacks"], 0);
    let sg = &r["sub_goals"];
    assert!(sg["min"].as_u64().expect("u64") >= 1);
    let mean = sg["mean"].as_f64().expect("f64");
    assert!((2.0..8.0).contains(&mean), "mean {mean}");
}

#[test]
fn report_counts_what_it_reads() {
    let r = navi_eval::decompose_report_for(&[
        "Walk out of the bedroom and turn right. Stop at the wooden door.",
        "",
    ]);
    assert_eq!(r["instructions"], 2);
    assert_eq!(r["decomposed"], 1);
    assert_eq!(r["errors"].as_array().map(Vec::len), Some(1));
    assert_eq!(r["sub_goals"]["total"], 3);
}
