//! The operator's commands as processes: `navi tenant create` on the database,
//! `navi robot register`, the `navi-robot` binary on a navi-sim body, `navi robots`,
//! `navi mission submit` and `navi mission watch` against the missions service.

#[allow(dead_code)]
mod common;
mod missions_common;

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
    let (k, a) = (key.clone(), api.clone());
    let m = tokio::task::spawn_blocking(move || {
        run_json(&[
            "mission",
            "submit",
            "--robot",
            "r1",
            "walk into the hallway and stop",
            "--max-actions",
            "40",
            "--backbone",
            "emulator",
            "--idempotency-key",
            "cli-1",
            "--api",
            &a,
            "--key",
            &k,
        ])
    })
    .await
    .expect("join");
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
