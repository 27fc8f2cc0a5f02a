//! The `navi` command line: every subcommand and option, in the library so that
//! deployment checks parse the commands of compose.yaml and the Kubernetes manifests
//! with the real definitions (`Cli::try_parse_from`).

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "navi",
    version,
    about = "Navi: RGB-only zero-shot vision-and-language navigation"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// Parses `argv` (the program name first) as the binary would, without running
    /// anything; the error as clap renders it.
    pub fn try_parse_from_args(argv: &[String]) -> Result<Cli, String> {
        Cli::try_parse_from(argv).map_err(|e| e.render().to_string())
    }
}

#[derive(Subcommand)]
pub enum Command {
    /// The main job: starts every service in this process (each on its own gRPC
    /// port), runs val_unseen episodes of the built-in benchmark through them with
    /// navi-rules answering over the OpenAI protocol (the VLM emulator), and prints
    /// SR / OSR / NE / SPL.
    Demo {
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        #[command(flatten)]
        agent: AgentArgs,
    },
    /// Runs the episodes of an R2R-CE file (gzipped or not) through the in-process
    /// cluster; scenes the built-in simulator cannot build are reported per episode.
    Run {
        /// R2R-CE file to run in the in-process cluster.
        #[arg(long, conflicts_with = "environment")]
        episodes: Option<std::path::PathBuf>,
        /// Split to run on the environment (built-in: train, val_seen, val_unseen).
        #[arg(long)]
        split: Option<String>,
        /// An environment (and evaluator) that already runs, as a gRPC URL: the
        /// agent's services start in this process unless they are named too.
        #[arg(long)]
        environment: Option<String>,
        /// A reasoning service that already runs (gRPC URL).
        #[arg(long)]
        reasoning: Option<String>,
        /// A local-navigation service that already runs (gRPC URL).
        #[arg(long)]
        localnav: Option<String>,
        /// A place service that already runs (gRPC URL).
        #[arg(long)]
        place: Option<String>,
        /// A perception service that already runs (gRPC URL).
        #[arg(long)]
        perception: Option<String>,
        /// At most this many episodes, in file order.
        #[arg(long, default_value_t = 1000)]
        limit: usize,
        #[command(flatten)]
        agent: AgentArgs,
    },
    /// Runs a sweep: episodes x backbones x hop budgets as durable jobs in a store
    /// (default: SQLite under .navi/), here and in any `navi worker`; prints the
    /// per-backbone x configuration table and writes the report.
    Sweep(crate::sweep::SweepArgs),
    /// Joins a sweep as a worker (its own process) until the sweep is finished; without
    /// `--sweep`, works on every unfinished sweep of the store and waits for new ones
    /// until stopped (a long-running worker, as in a Kubernetes Deployment).
    Worker(crate::sweep::WorkerArgs),
    /// Writes a sweep's report (JSON, Markdown, self-contained HTML) from the store.
    Report(crate::sweep::ReportArgs),
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
    /// Evaluations that print figures.
    Eval {
        #[command(subcommand)]
        what: Eval,
    },
    /// The contract suite for an environment adapter: drives its Environment and
    /// Evaluator through every rule (listing and paging, reset, step counters, the
    /// BodySpec's turn and forward steps, STOP, the action limit, unknown and closed
    /// sessions, images, error details, the metrics of a scripted path), prints each
    /// rule's verdict and exits non-zero naming the rules that failed.
    Conformance {
        /// The adapter's gRPC URL (Environment and Evaluator on one address).
        #[arg(long)]
        environment: String,
        /// The split whose first episode the rules use.
        #[arg(long, default_value = "val_unseen")]
        split: String,
        #[arg(long)]
        json: bool,
    },
    /// Lists every gRPC service and method of the navi.v1 contracts.
    Services {
        #[arg(long)]
        json: bool,
    },
    /// Health check for containers: exits 0 when every address answers (gRPC health
    /// SERVING, or HTTP 200 with `--http`).
    Health(crate::health::HealthArgs),
    /// Serves the fleet missions API (REST + gRPC Missions and RobotLink) with every
    /// agent service in this process, on Postgres.
    Serve(crate::missions::ServeArgs),
    /// Tenant administration on the database.
    Tenant {
        #[command(subcommand)]
        what: crate::missions::TenantCmd,
    },
    /// Robot administration over the missions API.
    Robot {
        #[command(subcommand)]
        what: crate::missions::RobotCmd,
    },
    /// The key's robots with their connection state.
    Robots(crate::missions::Operator),
    /// Missions over the missions API: submit, watch, get, cancel, list.
    Mission {
        #[command(subcommand)]
        what: crate::missions::MissionCmd,
    },
}

/// The real R2R-CE instructions vendored in the repository (data/r2r-ce/), found
/// from any working directory.
pub const OPENNAV: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../data/r2r-ce/OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz"
);

#[derive(Subcommand)]
pub enum Bench {
    /// Per-step latency of a motion segment (decode + track + policy + stream round
    /// trip) at 224x224 through the real LocalNav gRPC stream: `p50_ms`, `p99_ms`.
    Localnav {
        #[arg(long, default_value_t = 2000)]
        steps: usize,
        #[arg(long)]
        json: bool,
    },
    /// Latency of Detect for six 224x224 views on one core (one worker, one ONNX
    /// intra-op thread) with the shipped navi-seg model: end to end over gRPC, the
    /// backend call, and the model alone (`p50_ms`, `p95_ms`, `p99_ms`).
    Perception {
        #[arg(long, default_value_t = 200)]
        iters: usize,
        /// navi-seg model directory (default: assets/navi-seg).
        #[arg(long)]
        model_dir: Option<std::path::PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
pub enum Eval {
    /// Motion segments in the built-in simulator through the real LocalNav service:
    /// arrival rate, distance gap and lateral error.
    Localnav {
        #[arg(long, default_value_t = 200)]
        segments: usize,
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Worlds in flat colours (no texture).
        #[arg(long)]
        plain_surfaces: bool,
        #[arg(long, value_enum, default_value_t = Collisions::Slide)]
        collisions: Collisions,
        #[arg(long)]
        json: bool,
    },
    /// Place association on val_unseen revisit pairs (true revisits within 1 m at any
    /// heading, look-alike rooms, neighbours > 3 m apart): accuracy, precision,
    /// recall and F1 for SAME, and the AMBIGUOUS rate.
    Place {
        #[arg(long, default_value_t = 500)]
        pairs: usize,
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// navi-seg on rendered val_unseen views: mIoU (key `miou`) over floor, wall, door
    /// and the object classes present, per-class IoU (ceiling and void reported, not
    /// averaged), pixel accuracy and room-type accuracy.
    Perception {
        #[arg(long, default_value_t = 330)]
        images: usize,
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// navi-seg model directory (default: assets/navi-seg).
        #[arg(long)]
        model_dir: Option<std::path::PathBuf>,
        /// Render every surface in one flat colour (a style no textured training view
        /// has), as `navi run --plain-surfaces` does.
        #[arg(long)]
        plain_surfaces: bool,
        #[arg(long)]
        json: bool,
    },
    /// Return to an anchor (the paper's backtracking evaluation): walk out along the
    /// most open view, come back with the loop's backtracking; return success within
    /// `--radius-m`, return error, SAME confirmation and MatchView correspondence rates.
    Backtrack {
        #[arg(long, default_value_t = 50)]
        episodes: usize,
        /// Forward steps out (0.25 m each on the built-in simulator).
        #[arg(long, default_value_t = 12)]
        forward: u32,
        #[arg(long, default_value_t = 1.0)]
        radius_m: f64,
        /// Come back by replaying the edge only, without MatchView's correction.
        #[arg(long)]
        no_match_view: bool,
        #[command(flatten)]
        world: WorldArgs,
        #[arg(long)]
        json: bool,
    },
    /// Two runs on the same episodes (`navi run` / `navi demo` JSON reports), episode
    /// by episode: the paired SR and SPL difference (A - B) with 95 % bootstrap
    /// intervals, and the exact McNemar p-value for SR.
    Compare {
        a: std::path::PathBuf,
        b: std::path::PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// navi-rules decomposition over an R2R-CE file: sub-goal, entity, direction and
    /// coverage statistics (key `instructions`: how many were read).
    Decompose {
        /// R2R-CE episode file, gzipped or not.
        #[arg(long, default_value = OPENNAV)]
        episodes: std::path::PathBuf,
        #[arg(long)]
        json: bool,
    },
}

/// A hop budget, or `none`: the paper's "w/o anchor graph and recovery" row (no
/// visits, no association, no backtracking).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Hops {
    None,
    Budget(u32),
}

impl std::str::FromStr for Hops {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "none" => Ok(Hops::None),
            n => n
                .parse()
                .map(Hops::Budget)
                .map_err(|_| format!("{n:?} is not a hop budget (none, 0, 1, 2, ...)")),
        }
    }
}

impl std::fmt::Display for Hops {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Hops::None => write!(f, "none"),
            Hops::Budget(n) => write!(f, "{n}"),
        }
    }
}

impl Hops {
    /// The loop's (hops, graph) for this budget.
    pub fn loop_params(self) -> (u32, bool) {
        match self {
            Hops::None => (0, false),
            Hops::Budget(n) => (n, true),
        }
    }
}

/// Collisions in the built-in simulator.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Collisions {
    /// Slide along obstacles (Habitat's navmesh).
    Slide,
    /// Stop at the first contact (a robot's bumper).
    Stop,
}

/// Where perception's answers come from.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum PerceptionMode {
    /// The shipped navi-seg model.
    Model,
    /// Evaluation-only error ladder: the simulator's label maps of the frames it
    /// rendered, behind the same Perception contract.
    Oracle,
}

/// The built-in benchmark's world and protocol (the paper's by default: 0.25 m
/// forward, 10 degree turns, 500 actions, success within 3 m).
#[derive(clap::Args, Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct WorldArgs {
    /// Generator seed of the built-in benchmark (2026: the reported val_unseen).
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Turn step in degrees (the paper: 10; VLN-CE: 15).
    #[arg(long, default_value_t = 10.0)]
    pub turn_step_deg: f32,
    #[arg(long, value_enum, default_value_t = Collisions::Slide)]
    pub collisions: Collisions,
    /// Gaussian actuation noise `FORWARD_M,TURN_DEG` (standard deviations per action),
    /// e.g. `0.05,2`.
    #[arg(long, value_parser = parse_noise)]
    pub actuation_noise: Option<(f32, f32)>,
    /// Evaluation-only error ladder: perception answers from the simulator's label
    /// maps of the frames it rendered, behind the same Perception contract.
    #[arg(long)]
    pub oracle_perception: bool,
    /// Every surface in one flat colour (no texture): the agent on untextured worlds,
    /// where point tracking and place matching find few features.
    #[arg(long)]
    pub plain_surfaces: bool,
    /// navi-seg model directory for this node's perception (default: the shipped
    /// assets/navi-seg): a sweep or run over another segmentation model.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perception_model_dir: Option<std::path::PathBuf>,
}

impl Default for WorldArgs {
    fn default() -> Self {
        WorldArgs {
            seed: 2026,
            turn_step_deg: 10.0,
            collisions: Collisions::Slide,
            actuation_noise: None,
            oracle_perception: false,
            plain_surfaces: false,
            perception_model_dir: None,
        }
    }
}

fn parse_noise(s: &str) -> Result<(f32, f32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected FORWARD_M,TURN_DEG"))?;
    let f: f32 = a
        .trim()
        .parse()
        .map_err(|_| format!("{a:?} is not metres"))?;
    let t: f32 = b
        .trim()
        .parse()
        .map_err(|_| format!("{b:?} is not degrees"))?;
    if !(0.0..=1.0).contains(&f) || !(0.0..=45.0).contains(&t) {
        return Err(format!("{s:?}: forward 0..1 m, turn 0..45 deg"));
    }
    Ok((f, t))
}

impl WorldArgs {
    /// Sets the simulator's protocol and noise from these options.
    pub fn apply(&self, sim: &mut navi_sim::SimConfig) {
        sim.seed = self.seed;
        sim.turn_step_deg = self.turn_step_deg;
        sim.sliding = self.collisions == Collisions::Slide;
        sim.plain_surfaces = self.plain_surfaces;
        let (f, t) = self.actuation_noise.unwrap_or((0.0, 0.0));
        sim.actuation_forward_std_m = f;
        sim.actuation_turn_std_deg = t;
    }

    /// A short label of what differs from the default protocol (`""` if nothing).
    pub fn label(&self) -> String {
        let d = WorldArgs::default();
        let mut parts = Vec::new();
        if self.seed != d.seed {
            parts.push(format!("seed={}", self.seed));
        }
        if self.turn_step_deg != d.turn_step_deg {
            parts.push(format!("turn={}", self.turn_step_deg));
        }
        if self.collisions != d.collisions {
            parts.push("collisions=stop".to_string());
        }
        if let Some((f, t)) = self.actuation_noise {
            parts.push(format!("noise={f},{t}"));
        }
        if self.oracle_perception {
            parts.push("perception=oracle".to_string());
        }
        if self.plain_surfaces {
            parts.push("surfaces=plain".to_string());
        }
        if let Some(dir) = &self.perception_model_dir {
            parts.push(format!("seg={}", dir.display()));
        }
        parts.join(",")
    }
}

/// Agent and output options shared by `navi demo` and `navi run`.
#[derive(clap::Args)]
pub struct AgentArgs {
    /// Exploration budget (outward hops), or `none`: the paper's "w/o anchor graph
    /// and recovery" row (no visits, no association, no backtracking).
    #[arg(long, default_value = "1")]
    pub hops: Hops,
    #[command(flatten)]
    pub world: WorldArgs,
    /// Sets one loop parameter for an ablation, `KEY=JSON` (repeatable), e.g.
    /// `--loop through_steps=0`; unknown keys are an error naming the known ones.
    #[arg(long = "loop", value_name = "KEY=JSON")]
    pub loop_params: Vec<String>,
    /// `emulator` (OpenAI protocol) or `navi-rules` (in-process rules).
    #[arg(long, default_value = "emulator")]
    pub backbone: String,
    #[arg(long, default_value_t = 4)]
    pub concurrency: usize,
    /// Where the JSON report goes.
    #[arg(long, default_value = ".navi/reports")]
    pub report_dir: std::path::PathBuf,
    #[arg(long)]
    pub json: bool,
    /// Refine each pick over -30/0/+30 views, which also gives the target point.
    #[arg(long)]
    pub refine: bool,
}
