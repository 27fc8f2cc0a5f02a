//! The operator's commands as processes: `navi tenant create` on the database,
//! `navi robot register`, the `navi-robot` binary on a navi-sim body, `navi robots`,
//! `navi mission submit` and `navi mission watch` against the missions service.

#[allow(dead_code)]
use crate::common;
use crate::missions_common;

use missions_common::*;
use navi_missions::MissionsConfig;
use std::process::{Command, Stdio};
use std::time::Duration;

fn run_json(args: &[&str]) -> serde_json::Value {
    let out = common::navi(args).output().expect("navi");
    assert!(
        out.status.success(),
        "navi {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json output")
}

/// `navi mission submit` of a 40-action walk to robot r1 with the emulator backbone,
/// its JSON reply.
async fn submit_walk(api: &str, key: &str, extra: &[&str]) -> serde_json::Value {
    let args: Vec<String> = [
        "mission",
        "submit",
        "--robot",
        "r1",
        "walk into the hallway and stop",
        "--max-actions",
        "40",
        "--backbone",
        "emulator",
        "--api",
        api,
        "--key",
        key,
    ]
    .iter()
    .chain(extra)
    .map(|s| s.to_string())
    .collect();
    tokio::task::spawn_blocking(move || {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        run_json(&refs)
    })
    .await
    .expect("join")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operator_commands_drive_a_mission_with_the_navi_robot_binary() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        MissionsConfig::default(),
    )
    .await;
    let db_url = h.db.as_ref().expect("db").url();
    let api = base_url(&h);
    let t = tokio::task::spawn_blocking(move || {
        run_json(&["tenant", "create", "acme", "--database", &db_url])
    })
    .await
    .expect("join");
    let key = t["key"].as_str().expect("key").to_string();
    assert!(key.starts_with("navi_"));
    let (k, a) = (key.clone(), api.clone());
    let r = tokio::task::spawn_blocking(move || {
        run_json(&["robot", "register", "r1", "--api", &a, "--key", &k])
    })
    .await
    .expect("join");
    let robot_id = r["robot_id"].as_str().expect("id").to_string();
    let credential = r["credential"].as_str().expect("credential").to_string();
    let mut robot = Command::new(env!("CARGO_BIN_EXE_navi-robot"))
        .env_clear()
        .env("NAVI_LOG", "warn")
        .env("NAVI_ROBOT_CREDENTIAL", &credential)
        .args([
            "--orchestrator",
            &format!("http://{}", h.grpc),
            "--robot-id",
            &robot_id,
            "--environment",
            &h.environment(),
            "--episode",
            "1",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("navi-robot");
    h.wait_robot(&key, "r1", "ONLINE").await;
    let (k, a) = (key.clone(), api.clone());
    let listing = tokio::task::spawn_blocking(move || {
        common::navi(&["robots", "--api", &a, "--key", &k])
            .output()
            .expect("navi robots")
    })
    .await
    .expect("join");
    let listing = String::from_utf8_lossy(&listing.stdout).to_string();
    assert!(
        listing.contains("r1") && listing.contains("ONLINE"),
        "{listing}"
    );
    let m = submit_walk(&api, &key, &["--idempotency-key", "cli-1"]).await;
    let id = m["id"].as_str().expect("id").to_string();
    let (k, a, i) = (key.clone(), api.clone(), id.clone());
    let watched = tokio::task::spawn_blocking(move || {
        common::navi(&["mission", "watch", &i, "--api", &a, "--key", &k])
            .output()
            .expect("watch")
    })
    .await
    .expect("join");
    let text = String::from_utf8_lossy(&watched.stdout).to_string();
    let done = h.mission(&key, &id).await;
    assert!(terminal(&done), "{done}");
    assert!(
        text.lines().next().is_some_and(|l| l.contains("queued")),
        "{text}"
    );
    assert!(
        text.lines()
            .last()
            .is_some_and(|l| l.contains(done["state"].as_str().expect("s"))),
        "{text}"
    );
    // `watch` exits 0 exactly when the mission succeeded.
    assert_eq!(
        watched.status.success(),
        done["state"] == "succeeded",
        "{text}"
    );
    let _ = robot.kill();
    let _ = robot.wait();
    tokio::time::sleep(Duration::from_millis(100)).await;
    h.finish().await;
}

/// Polls `GET path` until `ok` holds of the JSON answer (about 20 s at most).
async fn poll_json(
    client: &reqwest::Client,
    url: &str,
    key: &str,
    ok: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    for _ in 0..400 {
        if let Ok(r) = client.get(url).bearer_auth(key).send().await
            && let Ok(v) = r.json::<serde_json::Value>().await
            && ok(&v)
        {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("{url} never answered as expected");
}

/// `navi serve --cluster` as its own process, on agent services that already run
/// (here the in-process cluster of the test): a mission goes from submit to its end
/// through them, and `navi serve` starts no reasoning, localnav or place of its own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navi_serve_runs_a_mission_on_separately_started_agent_services() {
    let db = fresh_db().await;
    let cluster = start_cluster().await;
    let addr = |name: &str| {
        cluster
            .addrs
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, a)| format!("http://{a}"))
            .unwrap_or_else(|| panic!("no {name} in the cluster"))
    };
    let spec = format!(
        "reasoning={},localnav={},place={}",
        addr("reasoning"),
        addr("localnav"),
        addr("place")
    );
    let free = || {
        std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("free port")
    };
    let (http, grpc) = (free(), free());
    let log = std::env::temp_dir().join(format!("navi-serve-cluster-{}.log", http.port()));
    let mut serve = common::navi(&[
        "serve",
        "--database",
        &db.url(),
        "--http",
        &http.to_string(),
        "--grpc",
        &grpc.to_string(),
        "--cluster",
        &spec,
    ])
    .stdout(Stdio::null())
    .stderr(std::fs::File::create(&log).expect("log file"))
    .spawn()
    .expect("navi serve");
    let api = format!("http://{http}");
    let db_url = db.url();
    let t = tokio::task::spawn_blocking(move || {
        run_json(&["tenant", "create", "acme", "--database", &db_url])
    })
    .await
    .expect("join");
    let key = t["key"].as_str().expect("key").to_string();
    let client = reqwest::Client::new();
    poll_json(&client, &format!("{api}/v1/robots"), &key, |v| {
        v["robots"].is_array()
    })
    .await;
    let (k, a) = (key.clone(), api.clone());
    let r = tokio::task::spawn_blocking(move || {
        run_json(&["robot", "register", "r1", "--api", &a, "--key", &k])
    })
    .await
    .expect("join");
    let mut robot = Command::new(env!("CARGO_BIN_EXE_navi-robot"))
        .env_clear()
        .env("NAVI_LOG", "warn")
        .env(
            "NAVI_ROBOT_CREDENTIAL",
            r["credential"].as_str().expect("credential"),
        )
        .args(["--orchestrator", &format!("http://{grpc}")])
        .args(["--robot-id", r["robot_id"].as_str().expect("id")])
        .args(["--environment", &addr("environment+evaluator")])
        .args(["--episode", "1"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("navi-robot");
    poll_json(&client, &format!("{api}/v1/robots"), &key, |v| {
        v["robots"]
            .as_array()
            .is_some_and(|rs| rs.iter().any(|r| r["connection"] == "ONLINE"))
    })
    .await;
    let m = submit_walk(&api, &key, &[]).await;
    let id = m["id"].as_str().expect("id").to_string();
    let done = poll_json(&client, &format!("{api}/v1/missions/{id}"), &key, terminal).await;
    // It moved: the agent services of the cluster answered the mission's calls.
    assert!(done["actions_used"].as_u64().unwrap_or(0) > 0, "{done}");
    let _ = robot.kill();
    let _ = robot.wait();
    let _ = serve.kill();
    let _ = serve.wait();
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    for own in ["reasoning:", "localnav:", "place:"] {
        assert!(
            !text.contains(own),
            "navi serve started {own} itself: {text}"
        );
    }
    drop(cluster);
}
