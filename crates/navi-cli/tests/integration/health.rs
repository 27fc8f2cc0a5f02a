//! `navi health`, the containers' health check, against real servers in this process:
//! a gRPC service (SERVING), the VLM emulator over HTTP, and addresses that do not
//! answer or answer the wrong protocol.

use std::process::{Command, Output};
use std::time::Duration;

fn navi_health(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_navi"));
    for (k, _) in std::env::vars() {
        if k.starts_with("NAVI_") {
            c.env_remove(k);
        }
    }
    c.arg("health").args(args).envs(env.iter().copied());
    c.output().expect("navi health runs")
}

/// A port nothing listens on.
fn closed_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_checks_grpc_and_http_services() {
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let grpc = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let grpc_port = grpc.local_addr().expect("addr").port();
    tokio::spawn(navi_localnav::run(
        navi_localnav::LocalNavConfig::default(),
        grpc,
        async {
            let _ = stop_rx.await;
        },
    ));
    let http = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let http_port = http.local_addr().expect("addr").port();
    let emulator = navi_reasoning::emulator::Emulator::with_evidence(
        navi_reasoning::emulator::EmulatorConfig::default(),
        std::sync::Arc::new(navi_reasoning::rules::NoEvidence),
    );
    tokio::spawn(navi_reasoning::emulator::serve(
        emulator,
        http,
        std::future::pending::<()>(),
    ));
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (g, h) = (
        format!("127.0.0.1:{grpc_port}"),
        format!("127.0.0.1:{http_port}"),
    );

    let run = |args: Vec<String>, env: Vec<(String, String)>| {
        tokio::task::spawn_blocking(move || {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let env: Vec<(&str, &str)> =
                env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
            navi_health(&args, &env)
        })
    };
    let ok = |o: &Output| o.status.success();

    // gRPC health, by address and from the service's own listen variable.
    let o = run(vec![g.clone()], vec![]).await.expect("join");
    assert!(ok(&o), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("SERVING"));
    let o = run(
        vec![],
        vec![(
            "NAVI_LOCALNAV_LISTEN".into(),
            format!("0.0.0.0:{grpc_port}"),
        )],
    )
    .await
    .expect("join");
    assert!(ok(&o), "{}", String::from_utf8_lossy(&o.stderr));
    // A named service the server does not serve is not healthy.
    let o = run(
        vec![g.clone(), "--service".into(), "navi.v1.Nope".into()],
        vec![],
    )
    .await
    .expect("join");
    assert!(!ok(&o));

    // HTTP for the emulator, by address and from NAVI_EMULATOR_LISTEN.
    let o = run(vec!["--http".into(), h.clone()], vec![])
        .await
        .expect("join");
    assert!(ok(&o), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(
        vec![],
        vec![(
            "NAVI_EMULATOR_LISTEN".into(),
            format!("0.0.0.0:{http_port}"),
        )],
    )
    .await
    .expect("join");
    assert!(ok(&o), "{}", String::from_utf8_lossy(&o.stderr));

    // Wrong protocol, nothing listening, nothing to check: unhealthy, with a reason.
    for (args, env) in [
        (
            vec![h.clone(), "--timeout-ms".into(), "2000".into()],
            vec![],
        ),
        (
            vec![
                "--http".into(),
                g.clone(),
                "--timeout-ms".into(),
                "2000".into(),
            ],
            vec![],
        ),
        (vec![format!("127.0.0.1:{}", closed_port())], vec![]),
        (vec![], vec![]),
    ] {
        let o = run(args.clone(), env).await.expect("join");
        assert!(!ok(&o), "{args:?} passed");
        assert!(!o.stderr.is_empty(), "{args:?}: no reason given");
    }

    // A stopped server is unhealthy.
    let _ = stop_tx.send(());
    tokio::time::sleep(Duration::from_millis(300)).await;
    let o = run(vec![g, "--timeout-ms".into(), "2000".into()], vec![])
        .await
        .expect("join");
    assert!(!ok(&o));
}
