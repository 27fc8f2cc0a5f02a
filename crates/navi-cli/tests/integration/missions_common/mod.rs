//! What the mission tests share: the missions service on a fresh Postgres database
//! (REST and gRPC on loopback port 0), optionally the whole agent cluster, a tenant
//! with a key, a registered robot and the reference robot on a navi-sim body.

#![allow(dead_code)]

use navi_cli::cluster::{Cluster, ClusterOptions};
use navi_missions::MissionsConfig;
use navi_missions::robot::{RobotOptions, RobotStatus};
use navi_missions::store::MissionStore;
use navi_store::{TestDatabase, test_admin_url};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::sync::{oneshot, watch};

pub struct Harness {
    pub db: Option<TestDatabase>,
    pub http: SocketAddr,
    pub grpc: SocketAddr,
    pub cluster: Option<Cluster>,
    pub store: MissionStore,
    pub client: reqwest::Client,
    stop: Option<oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

pub fn base_url(h: &Harness) -> String {
    format!("http://{}", h.http)
}

async fn listener() -> (tokio::net::TcpListener, SocketAddr) {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let a = l.local_addr().expect("addr");
    (l, a)
}

/// Agent services that are never called (tests without a robot online): lazily
/// connected channels to a closed port.
fn idle_services() -> navi_orchestrator::Services {
    let ch = navi_service::runner::connect_lazy("http://127.0.0.1:9").expect("endpoint");
    navi_orchestrator::Services {
        reasoning: navi_proto::v1::reasoning_client::ReasoningClient::new(ch.clone()),
        localnav: navi_proto::v1::local_nav_client::LocalNavClient::new(ch.clone()),
        place: navi_proto::v1::place_client::PlaceClient::new(ch),
        perception: None,
        policy: Default::default(),
    }
}

pub async fn start_cluster() -> Cluster {
    Cluster::start(ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: 5,
            max_actions: 5000,
            // The missions tests' action budgets were sized for 15 degree turns (a
            // scan of 20 turns, not 30); they test the mission plumbing, not the
            // benchmark protocol.
            turn_step_deg: 15.0,
            ..navi_sim::SimConfig::default()
        },
        ..ClusterOptions::default()
    })
    .await
    .expect("cluster")
}

/// The missions service on `db`, with the agent cluster when `cluster` is given.
pub async fn start(db: TestDatabase, cluster: Option<Cluster>, cfg: MissionsConfig) -> Harness {
    let (g, _) = listener().await;
    start_with(db, cluster, cfg, g).await
}

/// The same with gRPC on a given address (a restarted service where robots reconnect).
pub async fn start_on(
    db: TestDatabase,
    cluster: Option<Cluster>,
    cfg: MissionsConfig,
    grpc: SocketAddr,
) -> Harness {
    let mut tries = 0;
    let g = loop {
        match tokio::net::TcpListener::bind(grpc).await {
            Ok(l) => break l,
            Err(e) => {
                tries += 1;
                assert!(tries < 100, "rebinding {grpc}: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    };
    start_with(db, cluster, cfg, g).await
}

async fn start_with(
    db: TestDatabase,
    cluster: Option<Cluster>,
    cfg: MissionsConfig,
    g: tokio::net::TcpListener,
) -> Harness {
    let grpc = g.local_addr().expect("addr");
    navi_reasoning::openai::install_tls_provider();
    let services = cluster
        .as_ref()
        .map(|c| c.services.clone())
        .unwrap_or_else(idle_services);
    let (h, http) = listener().await;
    let (tx, rx) = oneshot::channel::<()>();
    let pool = db.pool.clone();
    let server = tokio::spawn(navi_missions::run(cfg, pool, services, g, h, async move {
        let _ = rx.await;
    }));
    let store = MissionStore::new(db.pool.clone());
    // No pooled connections: a request refused before its body was read (413) ends its
    // connection, and a pooled client can race that close with its next request.
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .pool_max_idle_per_host(0)
        .build()
        .expect("http client");
    // Wait until REST answers.
    for _ in 0..100 {
        if client
            .get(format!("http://{http}/openapi.json"))
            .send()
            .await
            .is_ok()
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    Harness {
        db: Some(db),
        http,
        grpc,
        cluster,
        store,
        client,
        stop: Some(tx),
        server: Some(server),
    }
}

pub async fn fresh_db() -> TestDatabase {
    TestDatabase::create(&test_admin_url())
        .await
        .expect("test database")
}

impl Harness {
    /// Stops the service (REST, gRPC, dispatcher) and returns the database and cluster.
    pub async fn stop(mut self) -> (TestDatabase, Option<Cluster>) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(s) = self.server.take() {
            let _ = tokio::time::timeout(Duration::from_secs(10), s).await;
        }
        (self.db.take().expect("db"), self.cluster.take())
    }

    pub async fn finish(self) {
        let (db, _c) = self.stop().await;
        db.drop_database().await.expect("drop test database");
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.http)
    }

    pub async fn tenant(&self, name: &str) -> String {
        navi_missions::auth::bootstrap_tenant(&self.store, name)
            .await
            .expect("tenant")
            .1
    }

    /// Registers a robot over REST; (robot id, credential).
    pub async fn register_robot(&self, key: &str, name: &str) -> (String, String) {
        let r = self
            .client
            .post(self.url("/v1/robots"))
            .bearer_auth(key)
            .json(&serde_json::json!({ "name": name }))
            .send()
            .await
            .expect("register");
        assert_eq!(r.status(), 201, "register robot");
        let v: serde_json::Value = r.json().await.expect("json");
        (
            v["robot_id"].as_str().expect("id").to_string(),
            v["credential"].as_str().expect("credential").to_string(),
        )
    }

    pub fn environment(&self) -> String {
        let c = self.cluster.as_ref().expect("cluster");
        let a = c
            .addrs
            .iter()
            .find(|(n, _)| *n == "environment+evaluator")
            .map(|(_, a)| *a)
            .expect("sim address");
        format!("http://{a}")
    }

    /// Starts navi-robot's loop on episode `episode` of the simulator.
    pub fn robot(
        &self,
        id: &str,
        credential: &str,
        episode: &str,
        tweak: impl FnOnce(&mut RobotOptions),
    ) -> Robot {
        let mut opts = RobotOptions {
            orchestrator: format!("http://{}", self.grpc),
            robot_id: id.to_string(),
            credential: credential.to_string(),
            environment: self.environment(),
            split: "val_unseen".into(),
            episode_id: episode.to_string(),
            reconnect_delay: Duration::from_millis(200),
            heartbeat_interval: Duration::from_millis(500),
            ..Default::default()
        };
        tweak(&mut opts);
        let (tx, rx) = watch::channel(RobotStatus::default());
        let (stop, stop_rx) = oneshot::channel::<()>();
        let task = tokio::spawn(navi_missions::robot::run_robot(opts, tx, async move {
            let _ = stop_rx.await;
        }));
        Robot {
            status: rx,
            stop: Some(stop),
            task,
        }
    }

    pub async fn submit(
        &self,
        key: &str,
        body: serde_json::Value,
        idem: Option<&str>,
    ) -> reqwest::Response {
        let mut r = self
            .client
            .post(self.url("/v1/missions"))
            .bearer_auth(key)
            .json(&body);
        if let Some(k) = idem {
            r = r.header("Idempotency-Key", k);
        }
        r.send().await.expect("submit")
    }

    pub async fn mission(&self, key: &str, id: &str) -> serde_json::Value {
        let r = self
            .client
            .get(self.url(&format!("/v1/missions/{id}")))
            .bearer_auth(key)
            .send()
            .await
            .expect("get");
        assert_eq!(r.status(), 200);
        r.json().await.expect("json")
    }

    /// Polls until the mission's state satisfies `pred` (at most `secs`).
    pub async fn wait_for(
        &self,
        key: &str,
        id: &str,
        secs: u64,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(secs);
        loop {
            let m = self.mission(key, id).await;
            if pred(&m) {
                return m;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "timed out waiting; mission is {m}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// Waits until the robot shows `state` in `GET /v1/robots`.
    pub async fn wait_robot(&self, key: &str, name: &str, state: &str) {
        for _ in 0..200 {
            let v: serde_json::Value = self
                .client
                .get(self.url("/v1/robots"))
                .bearer_auth(key)
                .send()
                .await
                .expect("robots")
                .json()
                .await
                .expect("json");
            let found = v["robots"]
                .as_array()
                .into_iter()
                .flatten()
                .any(|r| r["name"] == name && r["connection"] == state);
            if found {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!("robot {name} never became {state}");
    }
}

pub fn terminal(m: &serde_json::Value) -> bool {
    matches!(
        m["state"].as_str(),
        Some("succeeded" | "failed" | "cancelled")
    )
}

pub struct Robot {
    pub status: watch::Receiver<RobotStatus>,
    stop: Option<oneshot::Sender<()>>,
    pub task: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl Robot {
    pub fn now(&self) -> RobotStatus {
        self.status.borrow().clone()
    }
    /// Waits until the robot executed `n` actions (at most `secs`).
    pub async fn wait_executed(&self, n: u64, secs: u64) {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(secs);
        while self.now().executed < n {
            assert!(
                tokio::time::Instant::now() < deadline,
                "the robot executed only {:?} within {secs} s",
                self.now()
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    pub async fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        let _ = tokio::time::timeout(Duration::from_secs(5), self.task).await;
    }
}

/// Small, fast mission parameters (the emulator answers at once).
pub fn quick_params(max_actions: u32) -> serde_json::Value {
    serde_json::json!({
        "backbone": "emulator",
        "max_actions": max_actions,
        "hops": 1,
        "max_cycles": 6,
        "segment_max_steps": 30,
    })
}

/// Reads an SSE body to its end: the `data:` payloads of `mission` events.
pub async fn read_sse(mut r: reqwest::Response) -> Vec<serde_json::Value> {
    let mut buf = String::new();
    while let Some(chunk) = r.chunk().await.expect("sse chunk") {
        buf.push_str(&String::from_utf8_lossy(&chunk));
    }
    buf.split("\n\n")
        .filter_map(|block| {
            let data: Vec<&str> = block
                .lines()
                .filter_map(|l| l.strip_prefix("data:"))
                .map(str::trim)
                .collect();
            (!data.is_empty()).then(|| serde_json::from_str(&data.join("\n")).expect("event json"))
        })
        .collect()
}

/// A gRPC request with the operator key in the `authorization` metadata.
pub fn authed<T>(key: &str, msg: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut().insert(
        "authorization",
        format!("Bearer {key}").parse().expect("metadata"),
    );
    r
}
