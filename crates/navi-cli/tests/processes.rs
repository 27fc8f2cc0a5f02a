//! Every service as its own OS process, talking real gRPC (and the VLM emulator real
//! HTTP), with `navi run` as one more process driving two episodes through them.

use std::net::TcpListener;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The workspace's binaries sit beside this test's directory (target/<profile>/).
fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let dir = exe.parent().and_then(|p| p.parent()).expect("target dir");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: run the workspace tests (`cargo test --workspace`), which build every binary",
        path.display()
    );
    path
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

/// Kills its processes when dropped, so a failing test leaves nothing behind.
struct Procs(Vec<(String, Child)>);

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn command(name: &str) -> Command {
    let mut c = Command::new(bin(name));
    // Test-only variables are not service settings: a service would refuse them.
    for (k, _) in std::env::vars() {
        if k.starts_with("NAVI_") {
            c.env_remove(k);
        }
    }
    c.env("NAVI_LOG", "warn").stdin(Stdio::null());
    c
}

async fn wait_healthy(name: &str, port: u16) {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let ok = async {
            let ch = navi_service::runner::endpoint(&format!("http://127.0.0.1:{port}"))
                .ok()?
                .connect()
                .await
                .ok()?;
            let mut h = tonic_health::pb::health_client::HealthClient::new(ch);
            let r = h
                .check(tonic_health::pb::HealthCheckRequest {
                    service: String::new(),
                })
                .await
                .ok()?;
            Some(r.into_inner().status == 1)
        }
        .await
        .unwrap_or(false);
        if ok {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "{name} did not become healthy on port {port}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_episodes_with_every_service_in_its_own_process() {
    let (emu, sim, reasoning, localnav, place) = (
        free_port(),
        free_port(),
        free_port(),
        free_port(),
        free_port(),
    );
    let mut procs = Procs(Vec::new());
    let mut spawn = |name: &str, mut c: Command| {
        let child = c
            .stdout(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        procs.0.push((name.to_string(), child));
    };
    let mut c = command("navi-vlm-emulator");
    c.args(["--listen", &format!("127.0.0.1:{emu}")]);
    spawn("navi-vlm-emulator", c);
    let mut c = command("navi-sim");
    c.arg("serve")
        .env("NAVI_SIM_LISTEN", format!("127.0.0.1:{sim}"))
        .env("NAVI_SIM_EPISODES_PER_SPLIT", "2")
        .env("NAVI_SIM_MAX_ACTIONS", "200");
    spawn("navi-sim", c);
    let mut c = command("navi-reasoning");
    c.env("NAVI_REASONING_LISTEN", format!("127.0.0.1:{reasoning}"))
        .env("NAVI_REASONING_BACKBONES", "emulator")
        .env("NAVI_BACKBONE_EMULATOR_KIND", "openai")
        .env(
            "NAVI_BACKBONE_EMULATOR_BASE_URL",
            format!("http://127.0.0.1:{emu}/v1"),
        )
        .env("NAVI_BACKBONE_EMULATOR_MODEL", "navi-vlm-emulator");
    spawn("navi-reasoning", c);
    let mut c = command("navi-localnav");
    c.env("NAVI_LOCALNAV_LISTEN", format!("127.0.0.1:{localnav}"));
    spawn("navi-localnav", c);
    let mut c = command("navi-place");
    c.env("NAVI_PLACE_LISTEN", format!("127.0.0.1:{place}"));
    spawn("navi-place", c);

    for (name, port) in [
        ("navi-sim", sim),
        ("navi-reasoning", reasoning),
        ("navi-localnav", localnav),
        ("navi-place", place),
    ] {
        wait_healthy(name, port).await;
    }
    let url = |p: u16| format!("http://127.0.0.1:{p}");
    let out = command("navi")
        .args([
            "run",
            "--split",
            "val_unseen",
            "--limit",
            "2",
            "--backbone",
            "emulator",
            "--json",
        ])
        .args([
            "--environment",
            &url(sim),
            "--reasoning",
            &url(reasoning),
            "--localnav",
            &url(localnav),
            "--place",
            &url(place),
        ])
        .args([
            "--report-dir",
            &std::env::temp_dir()
                .join("navi-proc-test")
                .display()
                .to_string(),
        ])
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
    // every service is still up: nothing crashed along the way
    for (name, c) in &mut procs.0 {
        assert!(c.try_wait().expect("try_wait").is_none(), "{name} exited");
    }
}
