//! `navi` with trace export on (NAVI_OTLP_ENDPOINT, as in compose.yaml and the
//! Kubernetes ConfigMap): the exporter is built inside the command's Tokio runtime,
//! so the command runs, and a collector that is down costs nothing but export errors.

use std::process::{Command, Stdio};

/// `navi`, with none of this process's `NAVI_*` variables.
fn navi_without_navi_env() -> Command {
    without_navi_env(Command::new(env!("CARGO_BIN_EXE_navi")))
}

/// `c` without the test's own `NAVI_*` variables (unknown ones are refused by navi).
fn without_navi_env(mut c: Command) -> Command {
    for (k, _) in std::env::vars() {
        if k.starts_with("NAVI_") {
            c.env_remove(k);
        }
    }
    c
}

#[test]
fn navi_runs_with_an_otlp_endpoint_that_is_down() {
    let closed = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("port")
        .port();
    let mut c = navi_without_navi_env();
    let out = c
        .args(["services", "--json"])
        .env("NAVI_OTLP_ENDPOINT", format!("http://127.0.0.1:{closed}"))
        .stdin(Stdio::null())
        .output()
        .expect("navi services");
    assert!(
        out.status.success(),
        "navi with NAVI_OTLP_ENDPOINT: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["services"].as_array().is_some_and(|s| !s.is_empty()));
}

#[test]
fn navi_rejects_an_unknown_navi_variable_naming_it() {
    let mut c = navi_without_navi_env();
    let out = c
        .args(["services", "--json"])
        .env("NAVI_OTLP_ENDPIONT", "http://127.0.0.1:4317")
        .stdin(Stdio::null())
        .output()
        .expect("navi services");
    assert!(!out.status.success(), "a misspelt variable must fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("NAVI_OTLP_ENDPIONT"), "{err}");
    // The test suite's own variables and the CLI's are known.
    let out = Command::new(env!("CARGO_BIN_EXE_navi"))
        .args(["services", "--json"])
        .env("NAVI_TEST_REDIS_URL", "redis://127.0.0.1:6379")
        .env("NAVI_API_KEY", "nk_x")
        .stdin(Stdio::null())
        .output()
        .expect("navi services");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn navi_run_exits_non_zero_when_an_episode_errors() {
    let dir = std::env::temp_dir().join(format!("navi-run-errors-{}", std::process::id()));
    let out = navi_without_navi_env()
        .args([
            "run",
            "--split",
            "train",
            "--limit",
            "1",
            "--backbone",
            "no-such-backbone",
        ])
        .arg("--report-dir")
        .arg(&dir)
        .stdin(Stdio::null())
        .output()
        .expect("navi run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stdout.contains("(1 errors)"), "{stdout}");
    assert!(
        !out.status.success(),
        "an errored episode must fail the run: {stdout}"
    );
    assert!(
        stderr.contains("1 of 1 episodes ended in an error"),
        "{stderr}"
    );
    // Piped, no progress line is drawn (navi_run_shows_live_progress_on_a_terminal).
    assert!(!stderr.contains("episodes/min"), "{stderr}");
    // Beside the report, one JSON line per episode, without the trace.
    let jsonl = std::fs::read_dir(&dir)
        .expect("report dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .expect("a .jsonl beside the report");
    let text = std::fs::read_to_string(&jsonl).expect("jsonl");
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert_eq!(lines.len(), 1, "{text}");
    assert_eq!(lines[0]["failure"], "error", "{text}");
    assert!(lines[0].get("trace").is_none() && lines[0]["episode_id"].is_string());
    let _ = std::fs::remove_dir_all(&dir);
}

/// What `cmd` writes when run under a pseudo-terminal (util-linux `script`), where
/// its stderr is a terminal.
fn on_a_terminal(cmd: &str) -> String {
    let out = without_navi_env(Command::new("script"))
        .args(["-qec", cmd, "/dev/null"])
        .stdin(Stdio::null())
        .output()
        .expect("script (util-linux)");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Run under a pseudo-terminal, `cmd` draws its progress line with `counts`, an ETA
/// and the success rate so far (its episodes all fail).
fn progress_drawn(cmd: &str, counts: &str) {
    let tty = on_a_terminal(cmd);
    assert!(tty.contains(counts) && tty.contains("ETA"), "{tty}");
    assert!(tty.contains("SR so far 0.0 %"), "{tty}");
}

#[test]
fn navi_run_shows_live_progress_on_a_terminal() {
    // Under a pseudo-terminal (util-linux `script`), stderr is a terminal: the
    // progress line is drawn (piped, it is not: navi_run_exits_non_zero_when_an_episode_errors).
    let dir = std::env::temp_dir().join(format!("navi-run-progress-{}", std::process::id()));
    let cmd = format!(
        "{} run --split train --limit 1 --backbone no-such-backbone --report-dir {}",
        env!("CARGO_BIN_EXE_navi"),
        dir.display()
    );
    progress_drawn(&cmd, "1/1 done, 0 running, 1 failed");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn navi_sweep_shows_the_sweeps_live_progress_on_a_terminal() {
    let dir = std::env::temp_dir().join(format!("navi-sweep-progress-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let cmd = format!(
        "{} sweep --store sqlite://{}/navi.db --backbones no-such-backbone --hops 1 --limit 2 --workers 1 --report-dir {}",
        env!("CARGO_BIN_EXE_navi"),
        dir.display(),
        dir.display()
    );
    progress_drawn(&cmd, "sweep 1: 2/2 done, 0 running, 2 failed");
    let _ = std::fs::remove_dir_all(&dir);
}

use crate::procs;

use opentelemetry_proto::tonic::collector::trace::v1::trace_service_server::{
    TraceService, TraceServiceServer,
};
use opentelemetry_proto::tonic::collector::trace::v1::{
    ExportTraceServiceRequest, ExportTraceServiceResponse,
};
use opentelemetry_proto::tonic::common::v1::any_value::Value as AnyValue;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One received span: the exporting service, its trace, its id, its parent and name.
#[derive(Debug, Clone)]
struct Received {
    service: String,
    trace: Vec<u8>,
    id: Vec<u8>,
    parent: Vec<u8>,
    name: String,
}

/// A small OTLP/gRPC trace receiver: keeps every span it is sent.
#[derive(Clone, Default)]
struct Receiver(Arc<Mutex<Vec<Received>>>);

#[tonic::async_trait]
impl TraceService for Receiver {
    async fn export(
        &self,
        request: tonic::Request<ExportTraceServiceRequest>,
    ) -> Result<tonic::Response<ExportTraceServiceResponse>, tonic::Status> {
        let mut got = self.0.lock().expect("lock");
        for rs in request.into_inner().resource_spans {
            let service = rs
                .resource
                .iter()
                .flat_map(|r| &r.attributes)
                .find(|kv| kv.key == "service.name")
                .and_then(|kv| match kv.value.as_ref()?.value.as_ref()? {
                    AnyValue::StringValue(s) => Some(s.clone()),
                    _ => None,
                })
                .unwrap_or_default();
            for span in rs.scope_spans.into_iter().flat_map(|s| s.spans) {
                got.push(Received {
                    service: service.clone(),
                    trace: span.trace_id,
                    id: span.span_id,
                    parent: span.parent_span_id,
                    name: span.name,
                });
            }
        }
        Ok(tonic::Response::new(ExportTraceServiceResponse {
            partial_success: None,
        }))
    }
}

/// The services whose spans must join the episode's trace.
const TRACED: [&str; 4] = ["navi-sim", "navi-reasoning", "navi-localnav", "navi-place"];

/// Whether `span` descends from `root` within `spans`.
fn descends(spans: &[Received], span: &Received, root: &Received) -> bool {
    let mut cur = span.clone();
    for _ in 0..64 {
        if cur.parent == root.id {
            return true;
        }
        match spans.iter().find(|s| s.id == cur.parent) {
            Some(p) => cur = p.clone(),
            None => return false,
        }
    }
    false
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_episode_is_one_trace_across_processes_and_every_service_has_metrics() {
    let receiver = Receiver::default();
    let otlp = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let otlp_port = otlp.local_addr().expect("addr").port();
    let incoming = tonic::transport::server::TcpIncoming::from(otlp);
    let server = tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(TraceServiceServer::new(receiver.clone()))
            .serve_with_incoming(incoming),
    );
    let endpoint = format!("http://127.0.0.1:{otlp_port}");
    let metrics_ports: Vec<(&str, u16)> = TRACED.iter().map(|s| (*s, procs::free_port())).collect();
    let mut cluster = procs::Cluster::start(|name| {
        let mut env = vec![
            ("NAVI_OTLP_ENDPOINT".to_string(), endpoint.clone()),
            // export every half second: the processes are killed, not shut down
            ("OTEL_BSP_SCHEDULE_DELAY".to_string(), "500".to_string()),
        ];
        if let Some((_, p)) = metrics_ports.iter().find(|(n, _)| *n == name) {
            env.push((
                format!("{}_METRICS_LISTEN", procs::prefix(name)),
                format!("127.0.0.1:{p}"),
            ));
        }
        env
    })
    .await;

    let out = cluster
        .navi_run(
            "1",
            &std::env::temp_dir()
                .join(format!("navi-telemetry-{}", std::process::id()))
                .display()
                .to_string(),
        )
        .env("NAVI_OTLP_ENDPOINT", &endpoint)
        .output()
        .expect("navi run");
    assert!(
        out.status.success(),
        "navi run: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    // The episode's root span comes from `navi`; every service's server spans must
    // join its trace, below it (context propagated through gRPC metadata).
    let deadline = Instant::now() + Duration::from_secs(30);
    let (spans, episode) = loop {
        let spans = receiver.0.lock().expect("lock").clone();
        let episode = spans
            .iter()
            .find(|s| s.service == "navi" && s.name == "episode")
            .cloned();
        if let Some(ep) = &episode {
            let joined = TRACED.iter().all(|svc| {
                spans
                    .iter()
                    .any(|s| s.service == *svc && s.trace == ep.trace && s.name == "grpc.server")
            });
            if joined {
                break (spans, ep.clone());
            }
        }
        assert!(
            Instant::now() < deadline,
            "no complete episode trace; got {} spans from {:?}",
            spans.len(),
            spans
                .iter()
                .map(|s| (&s.service, &s.name))
                .collect::<std::collections::BTreeSet<_>>()
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    };
    let in_trace: Vec<&Received> = spans.iter().filter(|s| s.trace == episode.trace).collect();
    for step in ["scan", "segment", "associate", "commit", "grpc.client"] {
        assert!(
            in_trace
                .iter()
                .any(|s| s.name == step && descends(&spans, s, &episode)),
            "no {step} span under the episode"
        );
    }
    for svc in TRACED {
        let server = in_trace
            .iter()
            .find(|s| s.service == svc && s.name == "grpc.server")
            .expect("server span");
        assert!(
            descends(&spans, server, &episode),
            "{svc}'s server span is not under the episode"
        );
    }
    // The episode is the root of its trace.
    assert!(episode.parent.is_empty(), "the episode span has a parent");

    // Metrics, scraped from every service after the episode.
    let scrape = |name: &str| {
        let (_, p) = metrics_ports
            .iter()
            .find(|(n, _)| *n == name)
            .expect("port");
        let (code, text) = procs::http_get(*p, "/metrics");
        assert_eq!(code, 200, "{name} /metrics");
        text
    };
    let sim = scrape("navi-sim");
    assert!(
        procs::metric(
            &sim,
            "navi_rpc_requests_total",
            &[r#"rpc="/navi.v1.Environment/Step""#, r#"code="Ok""#]
        ) > 20.0,
        "{sim}"
    );
    assert!(procs::metric(&sim, "navi_rpc_duration_seconds_count", &[]) > 20.0);
    let reasoning = scrape("navi-reasoning");
    assert!(
        procs::metric(
            &reasoning,
            "navi_vlm_calls_total",
            &[r#"backbone="emulator""#]
        ) >= 3.0,
        "{reasoning}"
    );
    assert!(
        procs::metric(
            &reasoning,
            "navi_vlm_tokens_total",
            &[r#"backbone="emulator""#, r#"kind="input""#]
        ) > 0.0,
        "{reasoning}"
    );
    assert!(reasoning.contains("navi_vlm_cost_usd_total"), "{reasoning}");
    let localnav = scrape("navi-localnav");
    assert!(
        procs::metric(&localnav, "navi_localnav_step_duration_seconds_count", &[]) > 0.0,
        "{localnav}"
    );
    assert!(procs::metric(&localnav, "navi_localnav_segments_total", &[]) > 0.0);
    let place = scrape("navi-place");
    // One association per arrival: the episode's own length decides how many (the
    // agent's perception runs in `navi`'s process here), at least one.
    assert!(
        procs::metric(&place, "navi_place_associations_total", &[]) >= 1.0,
        "{place}"
    );
    cluster.assert_all_up();
    server.abort();
}
