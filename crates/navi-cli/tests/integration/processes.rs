//! Every service as its own OS process, talking real gRPC (and the VLM emulator real
//! HTTP), with `navi run` as one more process driving two episodes through them.

use crate::procs;
use procs::Cluster;

/// Variables of every Navi program at once, as one shell that starts several of them
/// would hold: each service takes its own section and leaves the others' alone.
const SHARED: [(&str, &str); 6] = [
    ("NAVI_API_KEY", "navi_shared_shell_key"),
    ("NAVI_ROBOT_ID", "r1"),
    ("NAVI_EMULATOR_SEED", "7"),
    ("NAVI_SIM_SEED", "2026"),
    ("NAVI_LOCALNAV_IDLE_TIMEOUT_MS", "30000"),
    ("NAVI_WORKER_METRICS_LISTEN", "127.0.0.1:0"),
];

fn shared() -> Vec<(String, String)> {
    SHARED
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

fn report_of(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "navi run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json on stdout")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_episodes_with_every_service_in_its_own_process_from_one_environment() {
    let mut cluster = Cluster::start(|_| shared()).await;
    let out = cluster
        .navi_run(
            "2",
            &std::env::temp_dir()
                .join("navi-proc-test")
                .display()
                .to_string(),
        )
        .envs(shared())
        .output()
        .expect("navi run");
    let report = report_of(&out);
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
    assert!(report["summary"]["ndtw"].is_number(), "nDTW in {report}");
    cluster.assert_all_up();
}

/// An outside environment (navi-sim as its own process, listing one episode a page):
/// `navi run --environment URL` starts the agent's own services in its process, runs
/// every page's episodes, and reports the environment's Evaluator metrics.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navi_run_pages_through_an_outside_environment_with_its_own_services() {
    let port = procs::free_port();
    let mut sim = procs::command("navi-sim")
        .arg("serve")
        .env("NAVI_SIM_LISTEN", format!("127.0.0.1:{port}"))
        .env("NAVI_SIM_EPISODES_PER_SPLIT", "3")
        .env("NAVI_SIM_MAX_ACTIONS", "60")
        .env("NAVI_SIM_MAX_PAGE_SIZE", "1")
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("navi-sim");
    procs::wait_healthy("navi-sim", port).await;
    let dir = std::env::temp_dir().join("navi-outside-env-test");
    let out = procs::command("navi")
        .args(["run", "--environment", &format!("http://127.0.0.1:{port}")])
        .args(["--split", "val_unseen", "--limit", "10", "--json"])
        .args(["--concurrency", "3", "--report-dir"])
        .arg(&dir)
        .output()
        .expect("navi run");
    let report = report_of(&out);
    let episodes = report["episodes"].as_array().expect("episodes");
    let mut ids: Vec<&str> = episodes
        .iter()
        .map(|e| e["episode_id"].as_str().expect("id"))
        .collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 3, "three pages, three episodes: {report}");
    for e in episodes {
        assert!(e["error"].is_null(), "episode error: {e}");
        // The environment's own Evaluator scored it: 60 actions at most, nDTW given.
        assert!(e["actions"].as_u64().is_some_and(|a| a <= 60), "{e}");
        assert!(e["ndtw"].is_number(), "{e}");
    }
    let _ = sim.kill();
    let _ = sim.wait();
}
