//! Every service as its own OS process, talking real gRPC (and the VLM emulator real
//! HTTP), with `navi run` as one more process driving two episodes through them.

mod procs;
use procs::Cluster;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_episodes_with_every_service_in_its_own_process() {
    let mut cluster = Cluster::start(|_| Vec::new()).await;
    let out = cluster
        .navi_run(
            "2",
            &std::env::temp_dir()
                .join("navi-proc-test")
                .display()
                .to_string(),
        )
        .output()
        .expect("navi run");
    assert!(
        out.status.success(),
        "navi run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json on stdout");
    let episodes = report["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 2);
    for e in episodes {
        assert!(e["error"].is_null(), "episode error: {e}");
        assert!(e["actions"].as_u64().unwrap_or(0) > 20, "{e}");
        assert!(e["outcome"]["vlm_calls"].as_u64().unwrap_or(0) >= 3, "{e}");
    }
    for key in ["sr", "osr", "ne", "spl"] {
        assert!(report[key].is_number(), "{key} in {report}");
    }
    cluster.assert_all_up();
}
