//! The shared runner, started in-process on port 0: health, reflection limited to
//! what is served, and refusal of oversize messages.

use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::environment_server::{Environment, EnvironmentServer};
use navi_proto::v1::*;
use navi_service::{ErrorCode, ServerConfig, status};
use tokio_stream::StreamExt;
use tonic::{Request, Response, Status};

/// A minimal Environment that knows no sessions: enough to exercise the runner.
struct NoSessions;

#[tonic::async_trait]
impl Environment for NoSessions {
    async fn list_episodes(
        &self,
        _: Request<ListEpisodesRequest>,
    ) -> Result<Response<ListEpisodesResponse>, Status> {
        Ok(Response::new(ListEpisodesResponse::default()))
    }
    async fn reset(&self, r: Request<ResetRequest>) -> Result<Response<ResetResponse>, Status> {
        Err(status(
            ErrorCode::NotFound,
            "unknown_episode",
            format!("no episode {}", r.into_inner().episode_id),
        ))
    }
    async fn step(&self, r: Request<StepRequest>) -> Result<Response<StepResponse>, Status> {
        Err(status(
            ErrorCode::NotFound,
            "unknown_session",
            format!("no session of {} bytes", r.into_inner().session_id.len()),
        ))
    }
    async fn close(&self, _: Request<CloseRequest>) -> Result<Response<CloseResponse>, Status> {
        Ok(Response::new(CloseResponse {}))
    }
}

async fn spawn(
    cfg: ServerConfig,
) -> (
    String,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<()>,
) {
    let listener = navi_service::runner::bind(&cfg).await.expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let routes = tonic::service::Routes::new(navi_service::limit!(
        EnvironmentServer::new(NoSessions),
        cfg
    ));
    let handle = tokio::spawn(async move {
        navi_service::serve(&cfg, routes, &["navi.v1.Environment"], listener, async {
            let _ = rx.await;
        })
        .await
        .expect("serve");
    });
    (addr, tx, handle)
}

#[tokio::test]
async fn health_reflection_limits_and_shutdown() {
    let mut cfg = ServerConfig::ephemeral();
    cfg.max_message_bytes = 4096;
    let (addr, stop, handle) = spawn(cfg).await;
    let channel = tonic::transport::Endpoint::from_shared(addr)
        .expect("endpoint")
        .connect()
        .await
        .expect("connect");

    // health
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
    let resp = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "navi.v1.Environment".into(),
        })
        .await
        .expect("health check")
        .into_inner();
    assert_eq!(
        resp.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    let unknown = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "navi.v1.Place".into(),
        })
        .await
        .expect_err("not served");
    assert_eq!(unknown.code(), tonic::Code::NotFound);

    // reflection lists exactly what is served
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    let mut refl = ServerReflectionClient::new(channel.clone());
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut stream = refl
        .server_reflection_info(tokio_stream::iter(vec![req]))
        .await
        .expect("reflection")
        .into_inner();
    let first = stream.next().await.expect("one answer").expect("ok");
    let Some(MessageResponse::ListServicesResponse(list)) = first.message_response else {
        panic!("unexpected reflection answer {first:?}");
    };
    let mut names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    names.sort();
    assert_eq!(
        names,
        vec![
            "grpc.health.v1.Health".to_string(),
            "grpc.reflection.v1.ServerReflection".to_string(),
            "navi.v1.Environment".to_string()
        ]
    );

    // errors carry a machine code; oversize messages are refused with a clear status
    let mut env = EnvironmentClient::new(channel.clone());
    let small = env
        .step(StepRequest {
            session_id: "abc".into(),
            action: Action::Stop as i32,
        })
        .await
        .expect_err("unknown session");
    assert_eq!(small.code(), tonic::Code::NotFound);
    assert_eq!(
        navi_service::error::detail_of(&small).expect("detail").code,
        "unknown_session"
    );
    let big = env
        .step(StepRequest {
            session_id: "x".repeat(10_000),
            action: Action::Stop as i32,
        })
        .await
        .expect_err("oversize");
    assert!(
        matches!(
            big.code(),
            tonic::Code::OutOfRange | tonic::Code::ResourceExhausted
        ),
        "{big:?}"
    );
    assert!(big.message().contains("too large"), "{}", big.message());

    // graceful shutdown ends the server task
    stop.send(()).expect("stop");
    tokio::time::timeout(std::time::Duration::from_secs(10), handle)
        .await
        .expect("shuts down in time")
        .expect("task");
}

#[test]
fn config_file_layers_under_the_environment() {
    let dir = std::env::temp_dir().join(format!("navi-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("navi.env");
    let file_var = ("NAVI_CONFIG_FILE".to_string(), path.display().to_string());

    std::fs::write(
        &path,
        "# comment\nNAVI_SIM_LISTEN=127.0.0.1:7777\nbroken line\n",
    )
    .expect("write");
    let err = navi_service::EnvSource::layered([file_var.clone()]).expect_err("malformed file");
    assert!(err.to_string().contains("line 3"), "{err}");

    std::fs::write(
        &path,
        "NAVI_SIM_LISTEN=127.0.0.1:7777\nNAVI_SIM_MAX_MESSAGE_BYTES=4096\n",
    )
    .expect("write");
    let src = navi_service::EnvSource::layered([
        file_var,
        ("NAVI_SIM_LISTEN".to_string(), "127.0.0.1:8888".to_string()),
        ("HOME".to_string(), "/ignored".to_string()),
    ])
    .expect("valid");
    let section = src.section("SIM");
    let cfg = ServerConfig::from_section(&section, 1).expect("valid");
    section.finish().expect("all known");
    assert_eq!(
        cfg.listen.port(),
        8888,
        "the environment wins over the file"
    );
    assert_eq!(
        cfg.max_message_bytes, 4096,
        "the file fills what the environment leaves"
    );
    std::fs::remove_dir_all(&dir).ok();
}
