//! Every Navi service in one process, each on its own gRPC port (loopback, port 0),
//! started through the same `run` functions the service binaries use.

use anyhow::Context;
use navi_orchestrator::Services;
use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::evaluator_client::EvaluatorClient;
use navi_proto::v1::local_nav_client::LocalNavClient;
use navi_proto::v1::perception_client::PerceptionClient;
use navi_proto::v1::place_client::PlaceClient;
use navi_proto::v1::reasoning_client::ReasoningClient;
use std::net::SocketAddr;
use tokio::sync::oneshot;

/// What the cluster needs to know.
pub struct ClusterOptions {
    pub sim: navi_sim::SimConfig,
    /// Backbone name the demo uses: `emulator` (navi-rules answers over the OpenAI
    /// protocol) or `navi-rules` (in-process rules).
    pub emulator: navi_reasoning::emulator::EmulatorConfig,
    pub redis_url: Option<String>,
    /// Calls in flight to the emulator backbone at once (the backbone limiter's
    /// `max_concurrency`; 8 is the per-backbone default).
    pub vlm_concurrency: usize,
    /// Whether the emulator grounds its answers in this node's perception service.
    /// Off, it answers from the prompt alone (direction-only rankings), as a hosted
    /// VLM would cost this node nothing but the request: the load test uses that to
    /// measure the node's own cost.
    pub emulator_evidence: bool,
    /// The error ladder's oracle perception (evaluation-only): perception answers
    /// from the simulator's label maps of the frames it rendered, behind the same
    /// Perception contract, so the agent side is unchanged.
    pub oracle_perception: bool,
    /// navi-seg model directory of this node's perception (None: the shipped one).
    /// A directory without a model card is an error, not a cluster without perception.
    pub perception_model_dir: Option<std::path::PathBuf>,
    /// Backbones of the form `emulator+STYLE`, besides `emulator`: the emulator's
    /// model writing its (correct) answers in reply style STYLE
    /// (`navi_reasoning::emulator::StyleSpec`: `fenced`, `two_objects!`,
    /// `refusal@verify_progress`, ...), so that a sweep compares backbones that
    /// differ only in how their replies are written (issue 22). Other names are
    /// ignored here (the reasoning service refuses unknown backbones).
    pub backbones: Vec<String>,
}

/// The Redis the evaluation commands cache answers and embeddings in:
/// `NAVI_REDIS_URL` (read through the typed globals), else the local default.
pub fn redis_url() -> anyhow::Result<Option<String>> {
    let global =
        navi_service::GlobalConfig::from_source(&navi_service::EnvSource::from_process()?)?;
    Ok(Some(
        global
            .redis_url
            .unwrap_or_else(|| "redis://127.0.0.1:6379".into()),
    ))
}

/// The prefix of the emulator's reply-style backbones.
pub const STYLED_EMULATOR: &str = "emulator+";

/// The styled emulator backbones among `names`, as (name, style), each style checked.
pub fn styled_backbones(names: &[String]) -> anyhow::Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    for name in names {
        let Some(style) = name.strip_prefix(STYLED_EMULATOR) else {
            continue;
        };
        style
            .parse::<navi_reasoning::emulator::StyleSpec>()
            .map_err(|e| anyhow::anyhow!("backbone {name:?}: {e}"))?;
        if !out.iter().any(|(n, _)| n == name) {
            out.push((name.clone(), style.to_string()));
        }
    }
    Ok(out)
}

impl Default for ClusterOptions {
    /// The demo's cluster: the default simulator and emulator, no Redis, 8 VLM calls
    /// in flight, the emulator grounded in perception, model perception.
    fn default() -> Self {
        ClusterOptions {
            sim: navi_sim::SimConfig::default(),
            emulator: navi_reasoning::emulator::EmulatorConfig::default(),
            redis_url: None,
            vlm_concurrency: 8,
            emulator_evidence: true,
            oracle_perception: false,
            perception_model_dir: None,
            backbones: Vec::new(),
        }
    }
}

impl ClusterOptions {
    /// The default cluster on simulator `sim`, with the perception the benchmark
    /// world's flags ask for (oracle or a navi-seg model directory).
    pub fn for_world(sim: navi_sim::SimConfig, world: &crate::cli::WorldArgs) -> Self {
        ClusterOptions {
            sim,
            oracle_perception: world.oracle_perception,
            perception_model_dir: world.perception_model_dir.clone(),
            ..ClusterOptions::default()
        }
    }
}

/// Frames the oracle store keeps (about 50 KB of labels each at 224 x 224).
const ORACLE_FRAMES: usize = 2048;

/// The simulator's store of rendered frames, as perception's oracle.
struct SimOracle(std::sync::Arc<navi_sim::oracle::FrameLabelStore>);

impl navi_perception::OracleLabels for SimOracle {
    fn lookup(&self, image: &navi_domain::RgbImage) -> Option<(Vec<u8>, Option<String>)> {
        self.0
            .lookup(image.width, image.height, &image.data)
            .map(|t| (t.labels, t.room))
    }
}

pub struct Cluster {
    pub addrs: Vec<(&'static str, SocketAddr)>,
    pub env: EnvironmentClient<navi_service::runner::Channel>,
    pub eval: EvaluatorClient<navi_service::runner::Channel>,
    pub services: Services,
    /// Perception, when it runs: in-process only when the shipped navi-seg model is
    /// present (assets/navi-seg), remote when a URL is given.
    pub perception: Option<PerceptionClient<navi_service::runner::Channel>>,
    stops: Vec<oneshot::Sender<()>>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for s in self.stops.drain(..) {
            let _ = s.send(());
        }
    }
}

async fn listener() -> anyhow::Result<(tokio::net::TcpListener, SocketAddr)> {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let a = l.local_addr()?;
    Ok((l, a))
}

const MAX_MSG: usize = 64 << 20;

/// Addresses of services that already run (each its own process, or elsewhere);
/// the cluster starts in this process every service not named here.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Remote {
    pub environment: Option<String>,
    pub reasoning: Option<String>,
    pub localnav: Option<String>,
    pub place: Option<String>,
    pub perception: Option<String>,
}

impl Remote {
    /// Every agent service runs elsewhere: nothing but the environment's simulator
    /// (if that is not named either) starts here.
    pub fn is_agent_remote(&self) -> bool {
        self.reasoning.is_some() && self.localnav.is_some() && self.place.is_some()
    }
}

async fn connect_uri(uri: &str) -> anyhow::Result<navi_service::runner::Channel> {
    navi_service::runner::connect(uri)
        .await
        .with_context(|| format!("connecting to {uri}"))
}

impl Cluster {
    /// Every service in this process.
    pub async fn start(opts: ClusterOptions) -> anyhow::Result<Cluster> {
        Cluster::start_with(opts, &Remote::default()).await
    }

    /// The services `remote` names are used where they run; every other one is
    /// started in this process (an outside environment with the agent's own
    /// services, say, or running agent services on the built-in simulator).
    pub async fn start_with(opts: ClusterOptions, remote: &Remote) -> anyhow::Result<Cluster> {
        anyhow::ensure!(
            !opts.oracle_perception
                || (remote.environment.is_none() && remote.perception.is_none()),
            "oracle perception needs the built-in simulator and this process's perception \
             (it answers from the label maps of the frames the simulator rendered)"
        );
        let mut stops = Vec::new();
        let mut addrs = Vec::new();
        macro_rules! spawn {
            ($name:expr, $fut:expr) => {{
                let (tx, rx) = oneshot::channel::<()>();
                stops.push(tx);
                let stop = async move {
                    let _ = rx.await;
                };
                let fut = $fut(stop);
                tokio::spawn(async move {
                    if let Err(e) = fut.await {
                        tracing::error!(service = $name, error = %e, "service stopped");
                    }
                });
            }};
        }

        let oracle = opts
            .oracle_perception
            .then(|| std::sync::Arc::new(navi_sim::oracle::FrameLabelStore::new(ORACLE_FRAMES)));
        let mut percfg = navi_perception::PerceptionConfig::default();
        // Another model's detections are other evidence: the emulator's model id
        // names the segmentation model (by its card's sha256), the shipped one
        // included, so cached answers of two models never mix (also when the shipped
        // model is replaced).
        if let Some(dir) = &opts.perception_model_dir {
            let card = dir.join(navi_perception::navi_seg::CARD_FILE);
            if !card.exists() {
                anyhow::bail!("--perception-model-dir: {} does not exist", card.display());
            }
            percfg.model_dir = dir.clone();
        }
        let card_path = navi_perception::navi_seg::resolve_dir(&percfg.model_dir)
            .join(navi_perception::navi_seg::CARD_FILE);
        let has_model = card_path.exists();
        let seg_tag = if has_model && remote.perception.is_none() {
            let text = std::fs::read_to_string(&card_path)
                .with_context(|| format!("reading {}", card_path.display()))?;
            let card: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{} is not JSON", card_path.display()))?;
            let sha = card["sha256"].as_str().unwrap_or("unknown");
            Some(sha.chars().take(12).collect::<String>())
        } else {
            None
        };
        // The URL perception answers on: the running one, or this process's when the
        // shipped navi-seg model is present.
        let perception_url = match &remote.perception {
            Some(url) => Some(url.clone()),
            None if has_model => {
                let (l, a) = listener().await?;
                addrs.push(("perception", a));
                percfg.server.max_message_bytes = MAX_MSG;
                let po: Option<std::sync::Arc<dyn navi_perception::OracleLabels>> = oracle
                    .clone()
                    .map(|o| std::sync::Arc::new(SimOracle(o)) as _);
                spawn!("perception", |stop| navi_perception::run_with_oracle(
                    percfg, l, stop, po
                ));
                Some(format!("http://{a}"))
            }
            None => {
                tracing::warn!(
                    model_dir = %percfg.model_dir.display(),
                    "no navi-seg model: perception not started"
                );
                None
            }
        };

        let environment = match &remote.environment {
            Some(url) => url.clone(),
            None => {
                let (l, a) = listener().await?;
                addrs.push(("environment+evaluator", a));
                let mut sim = opts.sim.clone();
                sim.server.max_message_bytes = MAX_MSG;
                let so = oracle.clone();
                spawn!("sim", |stop| navi_sim::run_with_oracle(sim, l, stop, so));
                format!("http://{a}")
            }
        };

        let reasoning = match &remote.reasoning {
            Some(url) => url.clone(),
            None => {
                // navi-rules (in the emulator and in the reasoning service) asks
                // perception for detections and scene labels; without it, it ranks by
                // direction.
                let evidence: std::sync::Arc<dyn navi_reasoning::rules::Evidence> =
                    match perception_url.as_ref().filter(|_| opts.emulator_evidence) {
                        Some(url) => std::sync::Arc::new(
                            navi_reasoning::perception::PerceptionEvidence::new(
                                navi_service::runner::connect_lazy(url)?,
                                "",
                                MAX_MSG,
                            ),
                        ),
                        None => std::sync::Arc::new(navi_reasoning::rules::NoEvidence),
                    };
                let (l, emu_addr) = listener().await?;
                addrs.push(("vlm-emulator", emu_addr));
                // Answers grounded in oracle perception are other answers: a model id
                // of their own keeps the response cache from mixing the two.
                let mut emulator = opts.emulator.clone();
                if opts.oracle_perception {
                    emulator.model = format!("{}-oracle-perception", emulator.model);
                } else if let Some(tag) = &seg_tag {
                    emulator.model = format!("{}-seg-{tag}", emulator.model);
                }
                let emu =
                    navi_reasoning::emulator::Emulator::with_evidence(emulator.clone(), evidence);
                spawn!("vlm-emulator", |stop| navi_reasoning::emulator::serve(
                    emu, l, stop
                ));

                let (l, a) = listener().await?;
                addrs.push(("reasoning", a));
                let mut rcfg = navi_reasoning::ReasoningConfig::ephemeral();
                rcfg.server.max_message_bytes = MAX_MSG;
                rcfg.redis_url = opts.redis_url.clone();
                rcfg.cache_enabled = opts.redis_url.is_some();
                rcfg.perception_url = perception_url.clone();
                let mut backbone = navi_reasoning::BackboneConfig::openai(
                    "emulator",
                    &format!("http://{emu_addr}/v1"),
                    &emulator.model,
                );
                backbone.max_concurrency = opts.vlm_concurrency.max(1);
                rcfg.backbones.push(backbone);
                for (name, style) in styled_backbones(&opts.backbones)? {
                    let mut b = navi_reasoning::BackboneConfig::openai(
                        &name,
                        &format!("http://{emu_addr}/v1"),
                        &format!("{}+{style}", emulator.model),
                    );
                    b.max_concurrency = opts.vlm_concurrency.max(1);
                    rcfg.backbones.push(b);
                }
                spawn!("reasoning", |stop| navi_reasoning::run(rcfg, l, stop));
                format!("http://{a}")
            }
        };

        let localnav = match &remote.localnav {
            Some(url) => url.clone(),
            None => {
                let (l, a) = listener().await?;
                addrs.push(("localnav", a));
                // Local navigation takes its NAVI_LOCALNAV_* knobs (the tracker's,
                // say) as the served binary does, on its own loopback port.
                let mut lcfg = navi_localnav::LocalNavConfig::from_source(
                    &navi_service::config::EnvSource::from_process()?,
                )?;
                lcfg.server = navi_service::config::ServerConfig::ephemeral();
                lcfg.server.max_message_bytes = MAX_MSG;
                spawn!("localnav", |stop| navi_localnav::run(lcfg, l, stop));
                format!("http://{a}")
            }
        };

        let place = match &remote.place {
            Some(url) => url.clone(),
            None => {
                let (l, a) = listener().await?;
                addrs.push(("place", a));
                let mut pcfg = navi_place::PlaceConfig::default();
                pcfg.server.max_message_bytes = MAX_MSG;
                pcfg.redis_url = opts.redis_url.clone();
                spawn!("place", |stop| navi_place::run(pcfg, l, stop));
                format!("http://{a}")
            }
        };

        let sim_ch = connect_uri(&environment).await?;
        // A perception of this process loads its model before it serves: connect
        // lazily (and a running one may come up after us).
        let perception = match &perception_url {
            Some(url) => Some(
                PerceptionClient::new(navi_service::runner::connect_lazy(url)?)
                    .max_decoding_message_size(MAX_MSG)
                    .max_encoding_message_size(MAX_MSG),
            ),
            None => None,
        };
        let services = Services {
            reasoning: ReasoningClient::new(connect_uri(&reasoning).await?)
                .max_decoding_message_size(MAX_MSG)
                .max_encoding_message_size(MAX_MSG),
            localnav: LocalNavClient::new(connect_uri(&localnav).await?)
                .max_decoding_message_size(MAX_MSG)
                .max_encoding_message_size(MAX_MSG),
            place: PlaceClient::new(connect_uri(&place).await?)
                .max_decoding_message_size(MAX_MSG)
                .max_encoding_message_size(MAX_MSG),
            perception: perception.clone(),
            policy: Default::default(),
        };
        Ok(Cluster {
            addrs,
            env: EnvironmentClient::new(sim_ch.clone()).max_decoding_message_size(MAX_MSG),
            eval: EvaluatorClient::new(sim_ch),
            services,
            perception,
            stops,
        })
    }
}
