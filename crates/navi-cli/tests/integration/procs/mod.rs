#![allow(dead_code)] // each test binary uses a part of these helpers
//! Every service as its own OS process on loopback ports, for the tests that cross
//! process boundaries (real gRPC, the VLM emulator over real HTTP).

use std::net::TcpListener;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The workspace's binaries sit beside this test's directory (target/<profile>/).
pub fn bin(name: &str) -> PathBuf {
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

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

/// A binary of the workspace without the test's own `NAVI_*` variables (they are not
/// settings of the service, and a service refuses unknown ones).
pub fn command(name: &str) -> Command {
    let mut c = Command::new(bin(name));
    for (k, _) in std::env::vars() {
        if k.starts_with("NAVI_") {
            c.env_remove(k);
        }
    }
    c.env("NAVI_LOG", "warn").stdin(Stdio::null());
    c
}

pub async fn wait_healthy(name: &str, port: u16) {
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

/// The services' processes; killed when dropped, so a failing test leaves nothing.
pub struct Cluster {
    pub procs: Vec<(String, Child)>,
    /// gRPC (HTTP for the emulator) port of each service, by binary name.
    pub ports: Vec<(&'static str, u16)>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for (_, c) in &mut self.procs {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The environment-variable prefix of each service's settings.
pub fn prefix(service: &str) -> &'static str {
    match service {
        "navi-sim" => "NAVI_SIM",
        "navi-reasoning" => "NAVI_REASONING",
        "navi-localnav" => "NAVI_LOCALNAV",
        "navi-place" => "NAVI_PLACE",
        other => panic!("no settings prefix for {other}"),
    }
}

impl Cluster {
    /// Starts the emulator, navi-sim (two episodes per split, 200 actions), reasoning
    /// (backbone `emulator`), localnav and place; `extra` adds variables per service.
    /// Returns once every gRPC service reports SERVING.
    pub async fn start(extra: impl Fn(&str) -> Vec<(String, String)>) -> Cluster {
        let ports: Vec<(&'static str, u16)> = [
            "navi-vlm-emulator",
            "navi-sim",
            "navi-reasoning",
            "navi-localnav",
            "navi-place",
        ]
        .into_iter()
        .map(|n| (n, free_port()))
        .collect();
        let mut cluster = Cluster {
            procs: Vec::new(),
            ports,
        };
        let emu = cluster.port("navi-vlm-emulator");
        for (name, port) in cluster.ports.clone() {
            let mut c = command(name);
            match name {
                "navi-vlm-emulator" => {
                    c.args(["--listen", &format!("127.0.0.1:{port}")]);
                }
                "navi-sim" => {
                    c.arg("serve")
                        .env("NAVI_SIM_EPISODES_PER_SPLIT", "2")
                        .env("NAVI_SIM_MAX_ACTIONS", "200");
                }
                "navi-reasoning" => {
                    c.env("NAVI_REASONING_BACKBONES", "emulator")
                        .env("NAVI_BACKBONE_EMULATOR_KIND", "openai")
                        .env(
                            "NAVI_BACKBONE_EMULATOR_BASE_URL",
                            format!("http://127.0.0.1:{emu}/v1"),
                        )
                        .env("NAVI_BACKBONE_EMULATOR_MODEL", "navi-vlm-emulator");
                }
                _ => {}
            }
            if name != "navi-vlm-emulator" {
                c.env(
                    format!("{}_LISTEN", prefix(name)),
                    format!("127.0.0.1:{port}"),
                );
            }
            c.envs(extra(name));
            let child = c
                .stdout(Stdio::null())
                .spawn()
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            cluster.procs.push((name.to_string(), child));
        }
        for (name, port) in cluster.ports.clone() {
            if name != "navi-vlm-emulator" {
                wait_healthy(name, port).await;
            }
        }
        cluster
    }

    pub fn port(&self, name: &str) -> u16 {
        self.ports
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, p)| *p)
            .unwrap_or_else(|| panic!("no service {name}"))
    }

    pub fn url(&self, name: &str) -> String {
        format!("http://127.0.0.1:{}", self.port(name))
    }

    /// `navi run` on val_unseen through these services (`--limit` episodes).
    pub fn navi_run(&self, limit: &str, report_dir: &str) -> Command {
        let mut c = command("navi");
        c.args([
            "run",
            "--split",
            "val_unseen",
            "--limit",
            limit,
            "--backbone",
            "emulator",
            "--json",
        ])
        .args(["--environment", &self.url("navi-sim")])
        .args(["--reasoning", &self.url("navi-reasoning")])
        .args(["--localnav", &self.url("navi-localnav")])
        .args(["--place", &self.url("navi-place")])
        .args(["--report-dir", report_dir]);
        c
    }

    /// Every service still runs: nothing crashed along the way.
    pub fn assert_all_up(&mut self) {
        for (name, c) in &mut self.procs {
            assert!(c.try_wait().expect("try_wait").is_none(), "{name} exited");
        }
    }
}

/// `GET path` over plain HTTP/1.1 on loopback: the status code and the body.
pub fn http_get(port: u16, path: &str) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )
    .expect("request");
    let mut raw = String::new();
    s.read_to_string(&mut raw).expect("response");
    let (head, body) = raw.split_once("\r\n\r\n").unwrap_or((&raw, ""));
    let code = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (code, body.to_string())
}

/// The sum of every sample of `name` whose labels contain each of `labels`
/// (`key="value"` strings) in a Prometheus text exposition.
pub fn metric(text: &str, name: &str, labels: &[&str]) -> f64 {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let (series, value) = l.rsplit_once(' ')?;
            let (metric, rest) = match series.split_once('{') {
                Some((m, r)) => (m, r),
                None => (series, ""),
            };
            (metric == name && labels.iter().all(|want| rest.contains(want)))
                .then(|| value.parse::<f64>().ok())
                .flatten()
        })
        .sum()
}
