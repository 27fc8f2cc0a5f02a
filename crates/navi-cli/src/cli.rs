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
        /// Use running services instead of starting them: gRPC URLs of each.
        #[arg(long, requires_all = ["reasoning", "localnav", "place"])]
        environment: Option<String>,
        #[arg(long)]
        reasoning: Option<String>,
        #[arg(long)]
        localnav: Option<String>,
        #[arg(long)]
        place: Option<String>,
        /// Perception gRPC URL (optional).
        #[arg(long, requires = "environment")]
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

/// The real R2R-CE instructions shipped beside the repository.
pub const OPENNAV: &str = "../shared/data/r2r-ce/OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz";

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

/// Agent and output options shared by `navi demo` and `navi run`.
#[derive(clap::Args)]
pub struct AgentArgs {
    /// Exploration budget (outward hops); 0 is the paper's "no graph" ablation.
    #[arg(long, default_value_t = 1)]
    pub hops: u32,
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
