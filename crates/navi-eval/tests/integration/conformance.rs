//! The environment contract suite against navi-sim (every rule passes) and against
//! an adapter with one deliberate defect each (the rule that names it fails): a
//! proxy in front of navi-sim that lies about its turn step, or hands out the same
//! page token forever.

use navi_eval::conformance::{self, Verdict};
use navi_proto::v1;
use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::environment_server::{Environment, EnvironmentServer};
use navi_proto::v1::evaluator_client::EvaluatorClient;
use navi_proto::v1::evaluator_server::{Evaluator, EvaluatorServer};
use navi_service::runner::Channel;
use tonic::{Request, Response, Status};

async fn sim() -> (String, tokio::sync::oneshot::Sender<()>) {
    let cfg = navi_sim::SimConfig {
        episodes_per_split: 3,
        max_actions: 120,
        ..navi_sim::SimConfig::default()
    };
    let listener = navi_service::runner::bind(&cfg.server).await.expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        navi_sim::run(cfg, listener, async {
            let _ = rx.await;
        })
        .await
        .expect("sim serves");
    });
    (addr, tx)
}

async fn clients(url: &str) -> (EnvironmentClient<Channel>, EvaluatorClient<Channel>) {
    let ch = navi_service::runner::connect(url).await.expect("connect");
    (EnvironmentClient::new(ch.clone()), EvaluatorClient::new(ch))
}

#[derive(Clone, Copy, PartialEq)]
enum Defect {
    /// BodySpec says 15 degree turns; the body turns 10.
    TurnStep,
    /// Every page's `next_page_token` is the token it was asked with (or "1").
    StuckPaging,
}

/// navi-sim behind a proxy with one defect.
#[derive(Clone)]
struct Broken {
    env: EnvironmentClient<Channel>,
    eval: EvaluatorClient<Channel>,
    defect: Defect,
}

#[tonic::async_trait]
impl Environment for Broken {
    async fn list_episodes(
        &self,
        req: Request<v1::ListEpisodesRequest>,
    ) -> Result<Response<v1::ListEpisodesResponse>, Status> {
        let asked = req.get_ref().page_token.clone();
        let mut r = self.env.clone().list_episodes(req.into_inner()).await?;
        if self.defect == Defect::StuckPaging && !r.get_ref().next_page_token.is_empty() {
            r.get_mut().next_page_token = if asked.is_empty() { "1".into() } else { asked };
        }
        Ok(r)
    }
    async fn reset(
        &self,
        req: Request<v1::ResetRequest>,
    ) -> Result<Response<v1::ResetResponse>, Status> {
        let mut r = self.env.clone().reset(req.into_inner()).await?;
        if self.defect == Defect::TurnStep
            && let Some(b) = r.get_mut().body.as_mut()
        {
            b.turn_step_deg = 15.0;
        }
        Ok(r)
    }
    async fn step(
        &self,
        req: Request<v1::StepRequest>,
    ) -> Result<Response<v1::StepResponse>, Status> {
        self.env.clone().step(req.into_inner()).await
    }
    async fn close(
        &self,
        req: Request<v1::CloseRequest>,
    ) -> Result<Response<v1::CloseResponse>, Status> {
        self.env.clone().close(req.into_inner()).await
    }
}

#[tonic::async_trait]
impl Evaluator for Broken {
    async fn episode_metrics(
        &self,
        req: Request<v1::EpisodeMetricsRequest>,
    ) -> Result<Response<v1::EpisodeMetricsResponse>, Status> {
        self.eval.clone().episode_metrics(req.into_inner()).await
    }
    async fn trajectory(
        &self,
        req: Request<v1::TrajectoryRequest>,
    ) -> Result<Response<v1::TrajectoryResponse>, Status> {
        self.eval.clone().trajectory(req.into_inner()).await
    }
    async fn top_down_map(
        &self,
        req: Request<v1::TopDownMapRequest>,
    ) -> Result<Response<v1::TopDownMapResponse>, Status> {
        self.eval.clone().top_down_map(req.into_inner()).await
    }
}

async fn broken(sim_url: &str, defect: Defect) -> String {
    let (env, eval) = clients(sim_url).await;
    let proxy = Broken { env, eval, defect };
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(EnvironmentServer::new(proxy.clone()))
            .add_service(EvaluatorServer::new(proxy))
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener)),
    );
    format!("http://{addr}")
}

fn verdict(report: &conformance::Report, rule: &str) -> Verdict {
    report
        .rules
        .iter()
        .find(|r| r.name == rule)
        .unwrap_or_else(|| panic!("no rule {rule} in {report:#?}"))
        .verdict
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn navi_sim_passes_every_rule() {
    let (url, _stop) = sim().await;
    let (env, eval) = clients(&url).await;
    let report = conformance::check(env, eval, "val_unseen").await;
    assert!(report.passed(), "{report:#?}");
    for rule in [
        "list.paging",
        "reset.body",
        "step.counters",
        "body.turn_step",
        "body.forward_step",
        "body.full_turn",
        "stop.ends_episode",
        "limit.ends_episode",
        "session.unknown",
        "session.closed",
        "metrics.scripted",
    ] {
        assert_eq!(
            verdict(&report, rule),
            Verdict::Passed,
            "{rule}: {report:#?}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_broken_adapter_fails_the_rule_that_names_its_defect() {
    let (url, _stop) = sim().await;
    let lying = broken(&url, Defect::TurnStep).await;
    let (env, eval) = clients(&lying).await;
    let report = conformance::check(env, eval, "val_unseen").await;
    assert!(!report.passed());
    assert_eq!(
        verdict(&report, "body.turn_step"),
        Verdict::Failed,
        "{report:#?}"
    );
    assert_eq!(verdict(&report, "list.paging"), Verdict::Passed);

    let stuck = broken(&url, Defect::StuckPaging).await;
    let (env, eval) = clients(&stuck).await;
    let report = conformance::check(env, eval, "val_unseen").await;
    assert_eq!(report.failed(), ["list.paging"], "{report:#?}");
}
