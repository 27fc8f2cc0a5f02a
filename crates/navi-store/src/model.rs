//! What the store holds, as plain values: sweeps and jobs, leases, the rows one cycle
//! writes, results and aggregates. No type here can hold a pose: the evaluator's
//! trajectory is kept as the opaque JSON the runner hands over.

use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};

pub type SweepId = i64;
pub type JobId = i64;

/// Size bounds every write is checked against before anything is written.
pub mod limits {
    /// One JPEG view or keyframe.
    pub const MAX_JPEG_BYTES: usize = 1 << 20;
    /// One anchor's visit descriptor.
    pub const MAX_DESCRIPTOR_BYTES: usize = 4 << 20;
    /// All the bytes (images, descriptors, snapshot) of one cycle together.
    pub const MAX_CYCLE_BYTES: usize = 64 << 20;
    pub const MAX_VIEWS_PER_VISIT: usize = 16;
    pub const MAX_KEYFRAMES_PER_EDGE: usize = 64;
    /// Anchors, visits, edges, decisions, calls, timings or sub-goals in one cycle.
    pub const MAX_ITEMS_PER_CYCLE: usize = 256;
    pub const MAX_ACTIONS_PER_CYCLE: usize = 10_000;
    /// Any one text field (rationale, description, names).
    pub const MAX_TEXT_BYTES: usize = 16 << 10;
    /// Serialised loop snapshot of one cycle.
    pub const MAX_SNAPSHOT_BYTES: usize = 1 << 20;
    /// Serialised sweep or job configuration.
    pub const MAX_CONFIG_BYTES: usize = 64 << 10;
    pub const MAX_OUTCOME_BYTES: usize = 1 << 20;
    pub const MAX_TRAJECTORY_BYTES: usize = 4 << 20;
    pub const MAX_JOBS_PER_SWEEP: usize = 100_000;
    /// Cycles one job may commit (and a resume reads back).
    pub const MAX_CYCLES_PER_JOB: u32 = 10_000;
    /// Rows one listing query returns at most; callers page with `after`.
    pub const MAX_PAGE_ROWS: u32 = 1_000;
    pub const MAX_ATTEMPTS: u32 = 100;
    /// Longest lease a claim or heartbeat may ask for.
    pub const MAX_LEASE_MS: u64 = 3_600_000;
}

/// What a sweep is: its jobs (episodes x backbones x configurations) and how often a
/// job may be tried.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepSpec {
    pub label: String,
    /// Everything a worker needs to run the sweep's jobs (environment setup, ...).
    pub config: serde_json::Value,
    pub max_attempts: u32,
    pub jobs: Vec<JobSpec>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobSpec {
    pub split: String,
    pub episode_id: String,
    pub backbone: String,
    /// Short name of the configuration ("hops=1"), unique with the rest per sweep.
    pub config_label: String,
    /// Loop parameters (hops and any other).
    pub config: serde_json::Value,
}

#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    pub id: SweepId,
    pub label: String,
    pub config: serde_json::Value,
    pub max_attempts: u32,
    pub created_at: DateTime<Utc>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Done,
    Failed,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Done => "done",
            JobStatus::Failed => "failed",
        }
    }

    pub fn parse(s: &str) -> Option<JobStatus> {
        Some(match s {
            "queued" => JobStatus::Queued,
            "running" => JobStatus::Running,
            "done" => JobStatus::Done,
            "failed" => JobStatus::Failed,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Job {
    pub id: JobId,
    pub sweep_id: SweepId,
    pub spec: JobSpec,
    pub status: JobStatus,
    pub attempts: u32,
    pub max_attempts: u32,
    pub worker: Option<String>,
    pub error: Option<String>,
}

/// The right to work on a job until it expires; every write of the job checks it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Lease {
    pub job_id: JobId,
    pub token: uuid::Uuid,
    pub worker: String,
    /// 1-based attempt this lease belongs to.
    pub attempt: u32,
}

#[derive(Debug, Clone)]
pub struct Claim {
    pub lease: Lease,
    pub job: Job,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Progress {
    pub queued: u64,
    pub running: u64,
    pub done: u64,
    pub failed: u64,
}

impl Progress {
    pub fn total(&self) -> u64 {
        self.queued + self.running + self.done + self.failed
    }
    /// Nothing is left to claim or to wait for.
    pub fn finished(&self) -> bool {
        self.queued == 0 && self.running == 0
    }
}

/// What `complete` did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Completion {
    /// The result row was written and the job is done.
    Recorded,
    /// The job already had its result; nothing was written.
    AlreadyRecorded,
}

/// The rows of one committed cycle. Actions are the lowercase action names
/// (`move_forward`, `turn_left`, `turn_right`, `stop`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CycleRow {
    pub cycle: u32,
    pub sub_goal_index: u32,
    pub actions: Vec<String>,
    pub snapshot: serde_json::Value,
    pub sub_goals: Vec<SubGoalRow>,
    pub anchors: Vec<AnchorRow>,
    pub visits: Vec<VisitRow>,
    pub edges: Vec<EdgeRow>,
    pub decisions: Vec<DecisionRow>,
    pub calls: Vec<CallRow>,
    pub timings: Vec<TimingRow>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubGoalRow {
    pub index: u32,
    pub text: String,
    pub completion: String,
    pub terminal: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnchorRow {
    pub anchor_id: String,
    pub description: String,
    /// The anchor's canonical visit descriptor (opaque bytes), which a resume needs.
    pub descriptor: Vec<u8>,
}

/// A visit (a six-view scan) and where it was placed. `kind`: `anchor` for the visit
/// that created the anchor, else the association (`same`, `new`, `ambiguous`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisitRow {
    pub anchor_id: String,
    pub kind: String,
    pub views_jpeg: Vec<Vec<u8>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeRow {
    pub from_anchor: String,
    pub to_anchor: String,
    pub actions: Vec<String>,
    pub keyframes_jpeg: Vec<Vec<u8>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRow {
    /// "select", "associate", "verify", "explore", "backtrack", "stop", ...
    pub kind: String,
    /// The outcome ("commit", "same", "view 3", ...).
    pub outcome: String,
    pub rationale: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CallRow {
    /// "decompose", "rank_views", "refine", "verify", "describe".
    pub call: String,
    pub backbone: String,
    pub model: String,
    pub prompt_version: String,
    pub latency_ms: u32,
    pub input_tokens: u32,
    pub output_tokens: u32,
    pub cost_usd: f64,
    pub cache_hit: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingRow {
    /// "select", "execute", "anchor" (scan, BuildVisit, Associate), "verify",
    /// "backtrack".
    pub phase: String,
    pub wall_ms: u32,
    /// Actions taken in the phase (per-step latency of "execute").
    pub steps: u32,
}

/// How much of each cycle `cycles` reads back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CycleDetail {
    /// cycle, sub-goal index, actions and snapshot: what a resume needs.
    Resume,
    /// Every row, views and keyframes included.
    Full,
}

/// Row counts of one job's cycle data (diagnostics and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RowCounts {
    pub cycles: u64,
    pub sub_goals: u64,
    pub anchors: u64,
    pub visits: u64,
    pub views: u64,
    pub edges: u64,
    pub keyframes: u64,
    pub decisions: u64,
    pub calls: u64,
    pub timings: u64,
}

/// A finished episode as the runner scored it. `ne_m` and `ndtw` may be NaN (not
/// measured; NULL in the database).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    pub success: bool,
    pub oracle_success: bool,
    pub ne_m: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub path_length_m: f64,
    pub actions: u32,
    pub wall_time_s: f64,
    pub vlm_calls: u32,
    pub cost_usd: f64,
    /// The loop's own account of the episode.
    pub outcome: serde_json::Value,
    pub error: Option<String>,
}

impl EpisodeMetrics {
    /// The metrics of a job that never finished.
    pub fn failed(error: impl Into<String>) -> Self {
        EpisodeMetrics {
            success: false,
            oracle_success: false,
            ne_m: f64::NAN,
            spl: 0.0,
            ndtw: f64::NAN,
            path_length_m: 0.0,
            actions: 0,
            wall_time_s: 0.0,
            vlm_calls: 0,
            cost_usd: 0.0,
            outcome: serde_json::Value::Null,
            error: Some(error.into()),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ResultRow {
    pub job: Job,
    pub attempt: u32,
    pub worker: String,
    pub metrics: EpisodeMetrics,
    pub completed_at: DateTime<Utc>,
}

/// Reasoning calls of a sweep grouped by (backbone, configuration, call, model).
#[derive(Debug, Clone, Serialize)]
pub struct CallStat {
    pub backbone: String,
    pub config_label: String,
    pub call: String,
    pub model: String,
    pub calls: u64,
    pub cache_hits: u64,
    pub input_tokens: u64,
    pub output_tokens: u64,
    pub cost_usd: f64,
    pub total_latency_ms: u64,
    pub max_latency_ms: u64,
}

/// Cycle phase timings of a sweep grouped by (backbone, configuration, phase).
#[derive(Debug, Clone, Serialize)]
pub struct TimingStat {
    pub backbone: String,
    pub config_label: String,
    pub phase: String,
    pub count: u64,
    pub total_ms: u64,
    pub max_ms: u64,
    pub steps: u64,
}
