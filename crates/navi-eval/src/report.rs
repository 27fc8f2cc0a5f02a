//! A sweep's report, from the store: per backbone x configuration metrics (SR, OSR,
//! NE, SPL, nDTW, actions, VLM calls, tokens, cost), the latency breakdown per
//! component (reasoning calls by kind, cycle phases, whole episodes) and one row per
//! episode. Rendering (Markdown, HTML) is the caller's.

use navi_store::{CallStat, Progress, ResultRow, Store, StoreError, Sweep, SweepId, TimingStat};

#[derive(Debug, Clone, serde::Serialize)]
pub struct SweepReport {
    pub sweep: Sweep,
    pub progress: Progress,
    pub table: Vec<TableRow>,
    pub latency: Vec<LatencyRow>,
    pub episodes: Vec<EpisodeRow>,
    /// Every pair of arms that differ in one factor, compared episode by episode.
    pub comparisons: Vec<crate::compare::Paired>,
}

/// Means over every episode of one backbone x configuration, an errored one counting
/// as a failure (S = 0, SPL = 0; NE its start distance where the evaluator knew
/// it); SR, OSR and SPL as fractions, each with its 95 % interval.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TableRow {
    pub backbone: String,
    pub configuration: String,
    pub episodes: usize,
    pub errors: usize,
    pub sr: f64,
    pub osr: f64,
    pub ne_m: f64,
    pub spl: f64,
    pub sr_ci: crate::stats::Interval,
    pub osr_ci: crate::stats::Interval,
    pub ne_ci: crate::stats::Interval,
    pub spl_ci: crate::stats::Interval,
    /// Failed episodes by where they were lost, every category in ladder order.
    pub failures: Vec<(crate::stats::Failure, usize)>,
    pub ndtw: f64,
    pub mean_actions: f64,
    pub vlm_calls: u64,
    pub input_tokens: u64,
    pub output_tokens: u64,
    pub cost_usd: f64,
    /// Whether calls and tokens come from recorded cycles (else from the loop's own
    /// count, without tokens).
    pub calls_recorded: bool,
    pub mean_wall_time_s: f64,
    /// What the backbone's bad replies cost.
    pub replies: ReplyCost,
}

/// What a backbone's bad replies cost over one group's episodes, from the loop's own
/// account (`EpisodeOutcome`): rounds beyond the first (repairs, larger budgets) and
/// their tokens, and the failures by code: `fallback CODE` where the loop fell back
/// (verify as uncertain, ranking by floor, decomposing again), `error CODE` where an
/// episode ended on it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplyCost {
    pub extra_rounds: u64,
    /// Extra rounds per answered call.
    pub repairs_per_call: f64,
    pub extra_input_tokens: u64,
    pub extra_output_tokens: u64,
    pub failures: Vec<(String, u64)>,
}

fn reply_cost(rows: &[&ResultRow], vlm_calls: u64) -> ReplyCost {
    let num =
        |o: &serde_json::Value, k: &str| o.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    let mut cost = ReplyCost::default();
    let mut failures: std::collections::BTreeMap<String, u64> = Default::default();
    for r in rows {
        let o = &r.metrics.outcome;
        cost.extra_rounds += num(o, "extra_rounds");
        cost.extra_input_tokens += num(o, "extra_input_tokens");
        cost.extra_output_tokens += num(o, "extra_output_tokens");
        if let Some(m) = o
            .get("reply_failures")
            .and_then(serde_json::Value::as_object)
        {
            for (code, n) in m {
                *failures.entry(format!("fallback {code}")).or_default() += n.as_u64().unwrap_or(0);
            }
        }
        if r.metrics.error.is_some() {
            let code = o
                .get("error_code")
                .and_then(serde_json::Value::as_str)
                .unwrap_or("unknown");
            *failures.entry(format!("error {code}")).or_default() += 1;
        }
    }
    cost.repairs_per_call = if vlm_calls == 0 {
        0.0
    } else {
        cost.extra_rounds as f64 / vlm_calls as f64
    };
    cost.failures = failures.into_iter().collect();
    cost
}

/// Latency of one component: `source` is `vlm` (reasoning calls, by kind), `phase`
/// (cycle phases the loop timed) or `episode` (whole episodes).
#[derive(Debug, Clone, serde::Serialize)]
pub struct LatencyRow {
    pub backbone: String,
    pub configuration: String,
    pub source: String,
    pub component: String,
    pub count: u64,
    pub mean_ms: f64,
    pub max_ms: f64,
    pub total_ms: f64,
    /// Mean per action, where the component took actions (local execution).
    pub per_step_ms: Option<f64>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct EpisodeRow {
    pub job_id: i64,
    pub split: String,
    pub episode_id: String,
    pub backbone: String,
    pub configuration: String,
    pub attempt: u32,
    pub worker: String,
    pub success: bool,
    pub oracle_success: bool,
    /// `null` when not measured.
    pub ne_m: Option<f64>,
    pub spl: f64,
    pub ndtw: f64,
    pub actions: u32,
    pub vlm_calls: u32,
    pub cost_usd: f64,
    pub wall_time_s: f64,
    pub error: Option<String>,
    /// The rung of the failure ladder (`null` for a success).
    pub failure: Option<&'static str>,
    pub path_length_m: f64,
    /// Where the episode's actions went (the loop's `spend`; `null` when errored).
    pub spend: serde_json::Value,
}

/// One JSON object per line, one line per episode: the artefact a notebook or
/// another harness reads (`results.jsonl` beside the report).
pub fn results_jsonl(report: &SweepReport) -> Result<String, serde_json::Error> {
    let mut out = String::new();
    for row in &report.episodes {
        out.push_str(&serde_json::to_string(row)?);
        out.push('\n');
    }
    Ok(out)
}

/// The paper's names for what the loop measures.
pub fn component_name(source: &str, key: &str) -> String {
    match (source, key) {
        ("vlm", "rank_views") => "Visual target selection: rank views (VLM)".into(),
        ("vlm", "refine") => "Visual target selection: refine (VLM)".into(),
        ("vlm", "verify") => "Progress verification (VLM)".into(),
        ("vlm", "decompose") => "Instruction decomposition (VLM)".into(),
        ("vlm", "describe") => "Scene description (VLM)".into(),
        ("phase", "select") => "Visual target selection".into(),
        ("phase", "execute") => "Local execution".into(),
        ("phase", "anchor") => "Anchor construction and graph update".into(),
        ("phase", "verify") => "Progress verification".into(),
        ("phase", "backtrack") => "Backtracking and visual revisitation".into(),
        (_, k) => k.to_string(),
    }
}

/// Reads everything the report needs (results page by page).
pub async fn build(store: &dyn Store, sweep: SweepId) -> Result<SweepReport, StoreError> {
    let info = store.sweep(sweep).await?;
    let progress = store.progress(sweep).await?;
    let mut results: Vec<ResultRow> = Vec::new();
    let mut after = 0;
    loop {
        let page = store
            .results(sweep, after, navi_store::limits::MAX_PAGE_ROWS)
            .await?;
        let Some(last) = page.last() else { break };
        after = last.job.id;
        results.extend(page);
    }
    let calls = store.call_stats(sweep).await?;
    let timings = store.timing_stats(sweep).await?;
    Ok(assemble(info, progress, &results, &calls, &timings))
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// An errored episode never counts as a success.
fn scored_success(r: &ResultRow) -> bool {
    r.metrics.success && r.metrics.error.is_none()
}

fn spl_of(r: &ResultRow) -> f64 {
    if r.metrics.error.is_some() {
        0.0
    } else {
        r.metrics.spl
    }
}

/// The evaluator-side facts the runner stored beside the loop's outcome.
fn evaluation_of(r: &ResultRow) -> Option<&serde_json::Value> {
    r.metrics.outcome.get("evaluation")
}

/// NE, or for an errored episode its start distance (when the evaluator knew it).
fn ne_of(r: &ResultRow) -> f64 {
    let start = evaluation_of(r)
        .and_then(|e| e.get("start_distance_m"))
        .and_then(|v| v.as_f64())
        .filter(|d| *d > 0.0);
    match (&r.metrics.error, start) {
        (Some(_), Some(d)) => d,
        _ => r.metrics.ne_m,
    }
}

/// The failure category the runner recorded; rows written before it existed are
/// classified from what the row holds (never as a success when errored).
pub fn failure_of(r: &ResultRow) -> Option<crate::stats::Failure> {
    if r.metrics.error.is_some() {
        return Some(crate::stats::Failure::Error);
    }
    match evaluation_of(r).and_then(|e| e.get("failure")) {
        Some(serde_json::Value::String(f)) => crate::stats::Failure::parse(f),
        Some(_) => None,
        None => {
            let stop = r
                .metrics
                .outcome
                .get("stop_called")
                .and_then(|v| v.as_bool())
                .unwrap_or(false);
            crate::stats::classify(&crate::stats::Scored {
                errored: false,
                success: r.metrics.success,
                oracle_success: r.metrics.oracle_success,
                stop_called: stop,
                path_length_m: r.metrics.path_length_m,
                start_distance_m: 0.0,
                success_radius_m: 0.0,
                actions: r.metrics.actions,
                max_actions: 0,
            })
        }
    }
}

/// The report from rows already read (pure; groups in order of first appearance).
pub fn assemble(
    sweep: Sweep,
    progress: Progress,
    results: &[ResultRow],
    calls: &[CallStat],
    timings: &[TimingStat],
) -> SweepReport {
    let mut groups: Vec<(String, String)> = Vec::new();
    for r in results {
        let key = (r.job.spec.backbone.clone(), r.job.spec.config_label.clone());
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    let mut table = Vec::new();
    let mut latency = Vec::new();
    for (backbone, configuration) in &groups {
        let of = |r: &&ResultRow| {
            &r.job.spec.backbone == backbone && &r.job.spec.config_label == configuration
        };
        let all: Vec<&ResultRow> = results.iter().filter(of).collect();
        let ok: Vec<&ResultRow> = all
            .iter()
            .copied()
            .filter(|r| r.metrics.error.is_none())
            .collect();
        let group_calls: Vec<&CallStat> = calls
            .iter()
            .filter(|c| &c.backbone == backbone && &c.config_label == configuration)
            .collect();
        let recorded = !group_calls.is_empty();
        let m = |f: fn(&ResultRow) -> f64| mean(all.iter().map(|r| f(r)));
        use crate::stats::{bootstrap_mean, wilson};
        let wins = all.iter().filter(|r| scored_success(r)).count();
        let near = all.iter().filter(|r| r.metrics.oracle_success).count();
        let ne: Vec<f64> = all
            .iter()
            .map(|r| ne_of(r))
            .filter(|x| x.is_finite())
            .collect();
        let spl: Vec<f64> = all.iter().map(|r| spl_of(r)).collect();
        table.push(TableRow {
            backbone: backbone.clone(),
            configuration: configuration.clone(),
            episodes: all.len(),
            errors: all.len() - ok.len(),
            sr: wilson(wins, all.len()).value,
            osr: wilson(near, all.len()).value,
            ne_m: bootstrap_mean(&ne).value,
            spl: bootstrap_mean(&spl).value,
            sr_ci: wilson(wins, all.len()),
            osr_ci: wilson(near, all.len()),
            ne_ci: bootstrap_mean(&ne),
            spl_ci: bootstrap_mean(&spl),
            failures: crate::stats::breakdown(all.iter().map(|r| failure_of(r))),
            // Over the episodes whose environment computed it (NaN: none did).
            ndtw: {
                let xs: Vec<f64> = all
                    .iter()
                    .map(|r| r.metrics.ndtw)
                    .filter(|x| !x.is_nan())
                    .collect();
                if xs.is_empty() {
                    f64::NAN
                } else {
                    mean(xs.into_iter())
                }
            },
            mean_actions: m(|r| f64::from(r.metrics.actions)),
            vlm_calls: if recorded {
                group_calls.iter().map(|c| c.calls).sum()
            } else {
                all.iter().map(|r| u64::from(r.metrics.vlm_calls)).sum()
            },
            input_tokens: group_calls.iter().map(|c| c.input_tokens).sum(),
            output_tokens: group_calls.iter().map(|c| c.output_tokens).sum(),
            cost_usd: if recorded {
                group_calls.iter().map(|c| c.cost_usd).sum()
            } else {
                all.iter().map(|r| r.metrics.cost_usd).sum()
            },
            calls_recorded: recorded,
            mean_wall_time_s: mean(all.iter().map(|r| r.metrics.wall_time_s)),
            replies: reply_cost(
                &all,
                all.iter().map(|r| u64::from(r.metrics.vlm_calls)).sum(),
            ),
        });
        // Reasoning calls by kind (models of one kind together).
        let mut kinds: Vec<&str> = Vec::new();
        for c in &group_calls {
            if !kinds.contains(&c.call.as_str()) {
                kinds.push(&c.call);
            }
        }
        for kind in kinds {
            let of_kind: Vec<&&CallStat> = group_calls.iter().filter(|c| c.call == kind).collect();
            let count: u64 = of_kind.iter().map(|c| c.calls).sum();
            let total = of_kind.iter().map(|c| c.total_latency_ms).sum::<u64>() as f64;
            latency.push(LatencyRow {
                backbone: backbone.clone(),
                configuration: configuration.clone(),
                source: "vlm".into(),
                component: component_name("vlm", kind),
                count,
                mean_ms: if count == 0 {
                    0.0
                } else {
                    total / count as f64
                },
                max_ms: of_kind.iter().map(|c| c.max_latency_ms).max().unwrap_or(0) as f64,
                total_ms: total,
                per_step_ms: None,
            });
        }
        for t in timings
            .iter()
            .filter(|t| &t.backbone == backbone && &t.config_label == configuration)
        {
            latency.push(LatencyRow {
                backbone: backbone.clone(),
                configuration: configuration.clone(),
                source: "phase".into(),
                component: component_name("phase", &t.phase),
                count: t.count,
                mean_ms: if t.count == 0 {
                    0.0
                } else {
                    t.total_ms as f64 / t.count as f64
                },
                max_ms: t.max_ms as f64,
                total_ms: t.total_ms as f64,
                per_step_ms: (t.steps > 0).then(|| t.total_ms as f64 / t.steps as f64),
            });
        }
        let walls: Vec<f64> = all.iter().map(|r| r.metrics.wall_time_s * 1e3).collect();
        let total: f64 = walls.iter().sum();
        let steps: u64 = all.iter().map(|r| u64::from(r.metrics.actions)).sum();
        latency.push(LatencyRow {
            backbone: backbone.clone(),
            configuration: configuration.clone(),
            source: "episode".into(),
            component: "Whole episode (wall time)".into(),
            count: walls.len() as u64,
            mean_ms: mean(walls.iter().copied()),
            max_ms: walls.iter().copied().fold(0.0, f64::max),
            total_ms: total,
            per_step_ms: (steps > 0).then(|| total / steps as f64),
        });
    }
    let episodes = results
        .iter()
        .map(|r| EpisodeRow {
            job_id: r.job.id,
            split: r.job.spec.split.clone(),
            episode_id: r.job.spec.episode_id.clone(),
            backbone: r.job.spec.backbone.clone(),
            configuration: r.job.spec.config_label.clone(),
            attempt: r.attempt,
            worker: r.worker.clone(),
            success: r.metrics.success,
            oracle_success: r.metrics.oracle_success,
            ne_m: r.metrics.ne_m.is_finite().then_some(r.metrics.ne_m),
            spl: r.metrics.spl,
            ndtw: r.metrics.ndtw,
            actions: r.metrics.actions,
            vlm_calls: r.metrics.vlm_calls,
            cost_usd: r.metrics.cost_usd,
            wall_time_s: r.metrics.wall_time_s,
            error: r.metrics.error.clone(),
            failure: failure_of(r).map(|f| f.name()),
            path_length_m: r.metrics.path_length_m,
            spend: r
                .metrics
                .outcome
                .get("spend")
                .cloned()
                .unwrap_or(serde_json::Value::Null),
        })
        .collect();
    let mut report = SweepReport {
        sweep,
        progress,
        table,
        latency,
        episodes,
        comparisons: Vec::new(),
    };
    report.comparisons = crate::compare::one_factor_pairs(&report);
    report
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use navi_store::{EpisodeMetrics, Job, JobSpec, JobStatus};

    pub(crate) fn result(
        id: i64,
        backbone: &str,
        hops: u32,
        success: bool,
        ne_m: f64,
    ) -> ResultRow {
        ResultRow {
            job: Job {
                id,
                sweep_id: 1,
                spec: JobSpec {
                    split: "val_unseen".into(),
                    episode_id: id.to_string(),
                    backbone: backbone.into(),
                    config_label: format!("hops={hops}"),
                    config: serde_json::json!({ "hops": hops }),
                },
                status: JobStatus::Done,
                attempts: 1,
                max_attempts: 3,
                worker: Some("w".into()),
                error: None,
            },
            attempt: 1,
            worker: "w".into(),
            metrics: EpisodeMetrics {
                success,
                oracle_success: true,
                ne_m,
                spl: if success { 0.8 } else { 0.0 },
                ndtw: 0.5,
                path_length_m: 5.0,
                actions: 100,
                wall_time_s: 2.0,
                vlm_calls: 7,
                cost_usd: 0.0,
                outcome: serde_json::Value::Null,
                error: None,
            },
            completed_at: chrono::DateTime::UNIX_EPOCH,
        }
    }

    #[test]
    fn groups_means_and_latency_come_from_the_rows() {
        let sweep = Sweep {
            id: 1,
            label: "t".into(),
            config: serde_json::json!({}),
            max_attempts: 3,
            created_at: chrono::DateTime::UNIX_EPOCH,
        };
        let mut failed = result(4, "a", 0, false, f64::NAN);
        failed.metrics.error = Some("scene_unavailable".into());
        let results = vec![
            result(1, "a", 0, true, 1.0),
            result(2, "a", 0, false, 5.0),
            result(3, "a", 1, true, 2.0),
            failed,
        ];
        let calls = vec![CallStat {
            backbone: "a".into(),
            config_label: "hops=1".into(),
            call: "rank_views".into(),
            model: "m".into(),
            calls: 4,
            cache_hits: 1,
            input_tokens: 400,
            output_tokens: 40,
            cost_usd: 0.02,
            total_latency_ms: 1000,
            max_latency_ms: 400,
        }];
        let timings = vec![TimingStat {
            backbone: "a".into(),
            config_label: "hops=1".into(),
            phase: "execute".into(),
            count: 2,
            total_ms: 600,
            max_ms: 400,
            steps: 30,
        }];
        let r = assemble(sweep, Progress::default(), &results, &calls, &timings);
        assert_eq!(r.table.len(), 2);
        let h0 = &r.table[0];
        assert_eq!(
            (h0.configuration.as_str(), h0.episodes, h0.errors),
            ("hops=0", 3, 1)
        );
        // The errored episode counts as a failure in SR and SPL (1 of 3, 0.8 / 3); its
        // NE is unknown (no start distance stored), so NE is over the other two.
        assert!((h0.sr - 1.0 / 3.0).abs() < 1e-12, "{}", h0.sr);
        assert!((h0.spl - 0.8 / 3.0).abs() < 1e-12, "{}", h0.spl);
        assert_eq!(h0.ne_m, 3.0);
        assert!(h0.failures.contains(&(crate::stats::Failure::Error, 1)));
        assert!(!h0.calls_recorded);
        assert_eq!(h0.vlm_calls, 21, "from the loop's own counts");
        let h1 = &r.table[1];
        assert!(h1.calls_recorded);
        assert_eq!((h1.vlm_calls, h1.input_tokens, h1.sr), (4, 400, 1.0));
        let rank = r
            .latency
            .iter()
            .find(|l| l.source == "vlm")
            .expect("vlm row");
        assert_eq!((rank.mean_ms, rank.max_ms), (250.0, 400.0));
        let exec = r
            .latency
            .iter()
            .find(|l| l.source == "phase")
            .expect("phase row");
        assert_eq!(exec.component, "Local execution");
        assert_eq!(exec.per_step_ms, Some(20.0));
        assert_eq!(r.episodes.len(), 4);
        assert_eq!(r.episodes[3].ne_m, None);
        // One line per episode, each an object with its metrics and ladder rung.
        let jsonl = results_jsonl(&r).expect("jsonl");
        let lines: Vec<serde_json::Value> = jsonl
            .lines()
            .map(|l| serde_json::from_str(l).expect("a JSON line"))
            .collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0]["episode_id"], "1");
        assert_eq!(lines[0]["failure"], serde_json::Value::Null);
        assert_eq!(lines[3]["failure"], "error");
        assert_eq!(lines[3]["ne_m"], serde_json::Value::Null);
        assert_eq!(lines[1]["vlm_calls"], 7);
        assert!(lines[1]["failure"].is_string());
    }
}
