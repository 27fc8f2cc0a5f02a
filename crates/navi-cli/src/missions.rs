//! `navi serve` (the missions API with the agent cluster in this process), the
//! admin commands on the database (`navi tenant create`), and the operator commands
//! over REST (`navi robot register`, `navi robots`, `navi mission submit|watch|get|
//! cancel|list`). Operator commands take the key from `--key` or `NAVI_API_KEY`.

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use std::time::Duration;

#[derive(Args)]
pub struct ServeArgs {
    /// Postgres URL (default: NAVI_DATABASE_URL).
    #[arg(long)]
    pub database: Option<String>,
    /// REST address.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: std::net::SocketAddr,
    /// gRPC address (Missions and RobotLink).
    #[arg(long, default_value = "127.0.0.1:50070")]
    pub grpc: std::net::SocketAddr,
    /// Grace period of a broken robot link, seconds.
    #[arg(long, default_value_t = 30)]
    pub grace_s: u64,
    /// Requests per second per API key.
    #[arg(long, default_value_t = 50.0)]
    pub rate_per_s: f64,
    /// Agent services that already run, `NAME=URL,...` over reasoning, localnav,
    /// place and perception (as `navi sweep --cluster`); the others start in this
    /// process. Missions move robots, so an environment is never used here.
    #[arg(long)]
    pub cluster: Option<String>,
}

#[derive(Args)]
pub struct Operator {
    /// Missions REST base URL.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub api: String,
    /// Operator API key (default: NAVI_API_KEY).
    #[arg(long, hide_env_values = true)]
    pub key: Option<String>,
}

#[derive(Subcommand)]
pub enum TenantCmd {
    /// Creates a tenant and prints its first API key (all scopes), once.
    Create {
        name: String,
        #[arg(long)]
        database: Option<String>,
    },
}

#[derive(Subcommand)]
pub enum RobotCmd {
    /// Registers a robot of the key's tenant; prints its id and credential, once.
    Register {
        name: String,
        #[command(flatten)]
        op: Operator,
    },
}

#[derive(Subcommand)]
pub enum MissionCmd {
    /// Submits a mission and prints it.
    Submit {
        #[arg(long)]
        robot: String,
        instruction: String,
        #[arg(long)]
        idempotency_key: Option<String>,
        #[arg(long)]
        max_actions: Option<u32>,
        #[arg(long)]
        backbone: Option<String>,
        #[command(flatten)]
        op: Operator,
    },
    /// Follows a mission's events (SSE) until it ends; exits non-zero unless it
    /// succeeded.
    Watch {
        id: String,
        #[command(flatten)]
        op: Operator,
    },
    Get {
        id: String,
        #[command(flatten)]
        op: Operator,
    },
    Cancel {
        id: String,
        #[command(flatten)]
        op: Operator,
    },
    List {
        #[arg(long)]
        robot: Option<String>,
        #[arg(long)]
        state: Option<String>,
        #[command(flatten)]
        op: Operator,
    },
}

fn database(arg: Option<String>, global: &navi_service::GlobalConfig) -> anyhow::Result<String> {
    arg.or_else(|| global.database_url.as_ref().map(|s| s.expose().to_string()))
        .context("a Postgres URL is needed: --database or NAVI_DATABASE_URL")
}

pub async fn serve(a: ServeArgs) -> anyhow::Result<()> {
    let env = navi_service::EnvSource::from_process()?;
    let global = navi_service::GlobalConfig::from_source(&env)?;
    let pool = navi_store::connect(&database(a.database, &global)?, 16).await?;
    let remote = match &a.cluster {
        Some(spec) => {
            let r = crate::sweep::parse_cluster(spec)?;
            anyhow::ensure!(
                r.environment.is_none(),
                "--cluster: missions move robots; name reasoning, localnav, place or perception"
            );
            r
        }
        None => crate::cluster::Remote::default(),
    };
    let cluster = crate::cluster::Cluster::start_with(
        crate::cluster::ClusterOptions {
            redis_url: global.redis_url.clone(),
            ..Default::default()
        },
        &remote,
    )
    .await?;
    for (name, addr) in &cluster.addrs {
        eprintln!("{name}: http://{addr}");
    }
    let cfg = navi_missions::MissionsConfig {
        rate_per_s: a.rate_per_s,
        ..Default::default()
    }
    .with_grace(Duration::from_secs(a.grace_s));
    let grpc = tokio::net::TcpListener::bind(a.grpc).await?;
    let http = tokio::net::TcpListener::bind(a.http).await?;
    eprintln!(
        "missions REST: http://{}  gRPC (Missions, RobotLink): http://{}",
        a.http, a.grpc
    );
    navi_missions::run(
        cfg,
        pool,
        cluster.services.clone(),
        grpc,
        http,
        navi_service::shutdown_signal(),
    )
    .await
}

pub async fn tenant(cmd: TenantCmd) -> anyhow::Result<()> {
    match cmd {
        TenantCmd::Create { name, database: db } => {
            let global =
                navi_service::GlobalConfig::from_source(&navi_service::EnvSource::from_process()?)?;
            let pool = navi_store::connect(&database(db, &global)?, 2).await?;
            navi_store::migrate(&pool).await?;
            let store = navi_missions::store::MissionStore::new(pool);
            let (id, key) = navi_missions::auth::bootstrap_tenant(&store, &name).await?;
            println!(
                "{}",
                serde_json::json!({"tenant_id": id, "name": name, "key": key,
                                   "note": "the key is shown once; only its hash is stored"})
            );
            Ok(())
        }
    }
}

struct Client {
    http: reqwest::Client,
    api: String,
    key: String,
}

impl Client {
    fn new(op: &Operator, timeout: Option<Duration>) -> anyhow::Result<Client> {
        navi_reasoning::openai::install_tls_provider();
        let key = op
            .key
            .clone()
            .or_else(|| {
                navi_service::EnvSource::from_process()
                    .ok()?
                    .get("NAVI_API_KEY")
                    .map(str::to_string)
            })
            .context("an operator key is needed: --key or NAVI_API_KEY")?;
        let mut b = reqwest::Client::builder();
        if let Some(t) = timeout {
            b = b.timeout(t);
        }
        Ok(Client {
            http: b.build()?,
            api: op.api.trim_end_matches('/').to_string(),
            key,
        })
    }

    async fn send(&self, r: reqwest::RequestBuilder) -> anyhow::Result<serde_json::Value> {
        let r = r.bearer_auth(&self.key).send().await?;
        let status = r.status();
        let text = r.text().await?;
        if !status.is_success() {
            let detail = serde_json::from_str::<serde_json::Value>(&text)
                .ok()
                .and_then(|v| v["detail"].as_str().map(str::to_string))
                .unwrap_or(text);
            bail!("{status}: {detail}");
        }
        if text.is_empty() {
            return Ok(serde_json::Value::Null);
        }
        Ok(serde_json::from_str(&text)?)
    }
}

fn print(v: &serde_json::Value) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

pub async fn robot(cmd: RobotCmd) -> anyhow::Result<()> {
    match cmd {
        RobotCmd::Register { name, op } => {
            let c = Client::new(&op, Some(Duration::from_secs(30)))?;
            let v = c
                .send(
                    c.http
                        .post(format!("{}/v1/robots", c.api))
                        .json(&serde_json::json!({ "name": name })),
                )
                .await?;
            print(&v)
        }
    }
}

pub async fn robots(op: Operator) -> anyhow::Result<()> {
    let c = Client::new(&op, Some(Duration::from_secs(30)))?;
    let v = c.send(c.http.get(format!("{}/v1/robots", c.api))).await?;
    for r in v["robots"].as_array().into_iter().flatten() {
        println!(
            "{}\t{}\t{}\t{}",
            r["name"].as_str().unwrap_or(""),
            r["robot_id"].as_str().unwrap_or(""),
            r["connection"].as_str().unwrap_or(""),
            r["active_mission_id"].as_str().unwrap_or("-"),
        );
    }
    Ok(())
}

pub async fn mission(cmd: MissionCmd) -> anyhow::Result<()> {
    match cmd {
        MissionCmd::Submit {
            robot,
            instruction,
            idempotency_key,
            max_actions,
            backbone,
            op,
        } => {
            let c = Client::new(&op, Some(Duration::from_secs(30)))?;
            let mut params = serde_json::Map::new();
            if let Some(m) = max_actions {
                params.insert("max_actions".into(), m.into());
            }
            if let Some(b) = backbone {
                params.insert("backbone".into(), b.into());
            }
            let mut r = c.http.post(format!("{}/v1/missions", c.api)).json(
                &serde_json::json!({"robot": robot, "instruction": instruction, "parameters": params}),
            );
            if let Some(k) = idempotency_key {
                r = r.header("Idempotency-Key", k);
            }
            print(&c.send(r).await?)
        }
        MissionCmd::Get { id, op } => {
            let c = Client::new(&op, Some(Duration::from_secs(30)))?;
            print(
                &c.send(c.http.get(format!("{}/v1/missions/{id}", c.api)))
                    .await?,
            )
        }
        MissionCmd::Cancel { id, op } => {
            let c = Client::new(&op, Some(Duration::from_secs(30)))?;
            print(
                &c.send(c.http.post(format!("{}/v1/missions/{id}/cancel", c.api)))
                    .await?,
            )
        }
        MissionCmd::List { robot, state, op } => {
            let c = Client::new(&op, Some(Duration::from_secs(30)))?;
            let mut q = Vec::new();
            if let Some(r) = robot {
                q.push(("robot", r));
            }
            if let Some(s) = state {
                q.push(("state", s));
            }
            let url = reqwest::Url::parse_with_params(&format!("{}/v1/missions", c.api), &q)?;
            print(&c.send(c.http.get(url)).await?)
        }
        MissionCmd::Watch { id, op } => watch(&Client::new(&op, None)?, &id).await,
    }
}

async fn watch(c: &Client, id: &str) -> anyhow::Result<()> {
    let mut r = c
        .http
        .get(format!("{}/v1/missions/{id}/events", c.api))
        .bearer_auth(&c.key)
        .send()
        .await?;
    if !r.status().is_success() {
        let status = r.status();
        bail!("{status}: {}", r.text().await.unwrap_or_default());
    }
    let mut buf = String::new();
    let mut last = String::new();
    while let Some(chunk) = r.chunk().await? {
        buf.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(i) = buf.find("\n\n") {
            let block: String = buf.drain(..i + 2).collect();
            for line in block.lines() {
                if let Some(data) = line.strip_prefix("data:")
                    && let Ok(v) = serde_json::from_str::<serde_json::Value>(data.trim())
                {
                    last = v["state"].as_str().unwrap_or("").to_string();
                    println!(
                        "{:>4} {:<10} {}",
                        v["seq"],
                        last,
                        v["message"].as_str().unwrap_or("")
                    );
                }
            }
        }
    }
    match last.as_str() {
        "succeeded" => Ok(()),
        "" => bail!("the event stream ended without events"),
        other => {
            let m = c
                .send(c.http.get(format!("{}/v1/missions/{id}", c.api)))
                .await?;
            bail!(
                "mission {other}: {}",
                m["failure_reason"].as_str().unwrap_or("")
            )
        }
    }
}
