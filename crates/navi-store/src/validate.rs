//! Checks every write against the bounds of [`crate::model::limits`] before a
//! transaction opens, so that bad input is a clear error and changes nothing.

use crate::StoreError;
use crate::model::limits::*;
use crate::model::*;
use std::time::Duration;

fn invalid(msg: impl Into<String>) -> StoreError {
    StoreError::Invalid(msg.into())
}

pub(crate) fn text(what: &str, s: &str) -> Result<(), StoreError> {
    if s.len() > MAX_TEXT_BYTES {
        return Err(invalid(format!(
            "{what} is {} bytes, more than {MAX_TEXT_BYTES}",
            s.len()
        )));
    }
    Ok(())
}

fn name(what: &str, s: &str) -> Result<(), StoreError> {
    if s.is_empty() {
        return Err(invalid(format!("{what} is empty")));
    }
    if s.len() > 256 {
        return Err(invalid(format!("{what} is longer than 256 bytes")));
    }
    Ok(())
}

pub(crate) fn json(what: &str, v: &serde_json::Value, max: usize) -> Result<String, StoreError> {
    let s = serde_json::to_string(v).map_err(|e| invalid(format!("{what}: {e}")))?;
    if s.len() > max {
        return Err(invalid(format!(
            "{what} is {} bytes serialised, more than {max}",
            s.len()
        )));
    }
    Ok(s)
}

fn items<T>(what: &str, v: &[T]) -> Result<(), StoreError> {
    if v.len() > MAX_ITEMS_PER_CYCLE {
        return Err(invalid(format!(
            "{} {what} in one cycle, more than {MAX_ITEMS_PER_CYCLE}",
            v.len()
        )));
    }
    Ok(())
}

fn jpeg(what: &str, bytes: &[u8]) -> Result<(), StoreError> {
    if bytes.len() > MAX_JPEG_BYTES {
        return Err(invalid(format!(
            "{what} is {} bytes, more than {MAX_JPEG_BYTES}",
            bytes.len()
        )));
    }
    // SOI marker up front, EOI marker at the end.
    if bytes.len() < 4 || bytes[..2] != [0xFF, 0xD8] || bytes[bytes.len() - 2..] != [0xFF, 0xD9] {
        return Err(invalid(format!("{what} is not a JPEG")));
    }
    Ok(())
}

fn actions(what: &str, a: &[String]) -> Result<(), StoreError> {
    if a.len() > MAX_ACTIONS_PER_CYCLE {
        return Err(invalid(format!(
            "{} {what}, more than {MAX_ACTIONS_PER_CYCLE}",
            a.len()
        )));
    }
    if let Some(bad) = a.iter().find(|a| {
        !matches!(
            a.as_str(),
            "stop" | "move_forward" | "turn_left" | "turn_right"
        )
    }) {
        return Err(invalid(format!("{what}: unknown action {bad:?}")));
    }
    Ok(())
}

pub(crate) fn lease_ms(d: Duration) -> Result<i64, StoreError> {
    let ms = d.as_millis();
    if ms > u128::from(MAX_LEASE_MS) {
        return Err(invalid(format!(
            "lease of {ms} ms is longer than {MAX_LEASE_MS}"
        )));
    }
    Ok(ms as i64)
}

pub(crate) fn page(limit: u32) -> i64 {
    i64::from(limit.clamp(1, MAX_PAGE_ROWS))
}

pub(crate) struct SweepJson {
    pub config: String,
    pub jobs: Vec<String>,
}

pub(crate) fn sweep(spec: &SweepSpec) -> Result<SweepJson, StoreError> {
    text("sweep label", &spec.label)?;
    if spec.label.len() > 256 {
        return Err(invalid("sweep label is longer than 256 bytes"));
    }
    if !(1..=MAX_ATTEMPTS).contains(&spec.max_attempts) {
        return Err(invalid(format!(
            "max_attempts must be 1..={MAX_ATTEMPTS}, got {}",
            spec.max_attempts
        )));
    }
    if spec.jobs.is_empty() {
        return Err(invalid("a sweep needs at least one job"));
    }
    if spec.jobs.len() > MAX_JOBS_PER_SWEEP {
        return Err(invalid(format!(
            "{} jobs, more than {MAX_JOBS_PER_SWEEP}",
            spec.jobs.len()
        )));
    }
    let config = json("sweep config", &spec.config, MAX_CONFIG_BYTES)?;
    let mut jobs = Vec::with_capacity(spec.jobs.len());
    let mut seen = std::collections::HashSet::new();
    for j in &spec.jobs {
        name("split", &j.split)?;
        name("episode id", &j.episode_id)?;
        name("backbone", &j.backbone)?;
        name("configuration label", &j.config_label)?;
        if !seen.insert((&j.split, &j.episode_id, &j.backbone, &j.config_label)) {
            return Err(invalid(format!(
                "job {}/{} {} {} is listed twice",
                j.split, j.episode_id, j.backbone, j.config_label
            )));
        }
        jobs.push(json("job config", &j.config, MAX_CONFIG_BYTES)?);
    }
    Ok(SweepJson { config, jobs })
}

/// The serialised JSON parts of a cycle.
pub(crate) struct CycleJson {
    pub actions: String,
    pub snapshot: String,
    pub edge_actions: Vec<String>,
}

pub(crate) fn cycle(c: &CycleRow) -> Result<CycleJson, StoreError> {
    if c.cycle >= MAX_CYCLES_PER_JOB {
        return Err(invalid(format!(
            "cycle {} is beyond the {MAX_CYCLES_PER_JOB} a job may commit",
            c.cycle
        )));
    }
    actions("cycle actions", &c.actions)?;
    items("sub-goals", &c.sub_goals)?;
    items("anchors", &c.anchors)?;
    items("visits", &c.visits)?;
    items("edges", &c.edges)?;
    items("decisions", &c.decisions)?;
    items("calls", &c.calls)?;
    items("timings", &c.timings)?;
    for g in &c.sub_goals {
        text("sub-goal text", &g.text)?;
        text("sub-goal completion", &g.completion)?;
    }
    let mut bytes = 0usize;
    for a in &c.anchors {
        name("anchor id", &a.anchor_id)?;
        text("anchor description", &a.description)?;
        if a.descriptor.len() > MAX_DESCRIPTOR_BYTES {
            return Err(invalid(format!(
                "anchor descriptor is {} bytes, more than {MAX_DESCRIPTOR_BYTES}",
                a.descriptor.len()
            )));
        }
        bytes += a.descriptor.len();
    }
    for v in &c.visits {
        name("visit anchor id", &v.anchor_id)?;
        if !matches!(v.kind.as_str(), "anchor" | "same" | "new" | "ambiguous") {
            return Err(invalid(format!("unknown visit kind {:?}", v.kind)));
        }
        if v.views_jpeg.len() > MAX_VIEWS_PER_VISIT {
            return Err(invalid(format!(
                "{} views in a visit, more than {MAX_VIEWS_PER_VISIT}",
                v.views_jpeg.len()
            )));
        }
        for j in &v.views_jpeg {
            jpeg("visit view", j)?;
            bytes += j.len();
        }
    }
    let mut edge_actions = Vec::with_capacity(c.edges.len());
    for e in &c.edges {
        name("edge from", &e.from_anchor)?;
        name("edge to", &e.to_anchor)?;
        actions("edge actions", &e.actions)?;
        if e.keyframes_jpeg.len() > MAX_KEYFRAMES_PER_EDGE {
            return Err(invalid(format!(
                "{} keyframes on an edge, more than {MAX_KEYFRAMES_PER_EDGE}",
                e.keyframes_jpeg.len()
            )));
        }
        for j in &e.keyframes_jpeg {
            jpeg("edge keyframe", j)?;
            bytes += j.len();
        }
        edge_actions.push(json(
            "edge actions",
            &serde_json::json!(e.actions),
            usize::MAX,
        )?);
    }
    for d in &c.decisions {
        text("decision kind", &d.kind)?;
        text("decision outcome", &d.outcome)?;
        text("decision rationale", &d.rationale)?;
    }
    for k in &c.calls {
        name("call", &k.call)?;
        text("call backbone", &k.backbone)?;
        text("call model", &k.model)?;
        text("call prompt version", &k.prompt_version)?;
        if !k.cost_usd.is_finite() || k.cost_usd < 0.0 {
            return Err(invalid(format!("call cost {} is not a cost", k.cost_usd)));
        }
    }
    for t in &c.timings {
        name("timing phase", &t.phase)?;
    }
    if bytes > MAX_CYCLE_BYTES {
        return Err(invalid(format!(
            "the cycle's images and descriptors are {bytes} bytes, more than {MAX_CYCLE_BYTES}"
        )));
    }
    Ok(CycleJson {
        actions: json("cycle actions", &serde_json::json!(c.actions), usize::MAX)?,
        snapshot: json("cycle snapshot", &c.snapshot, MAX_SNAPSHOT_BYTES)?,
        edge_actions,
    })
}

pub(crate) struct MetricsJson {
    pub outcome: String,
    pub trajectory: Option<String>,
}

pub(crate) fn metrics(
    m: &EpisodeMetrics,
    trajectory: Option<&serde_json::Value>,
) -> Result<MetricsJson, StoreError> {
    if let Some(e) = &m.error {
        text("result error", e)?;
    }
    for (what, v) in [
        ("spl", m.spl),
        // NaN is "not computed" (stored as NULL); an infinity is a bug.
        ("ndtw", if m.ndtw.is_nan() { 0.0 } else { m.ndtw }),
        ("path_length_m", m.path_length_m),
        ("wall_time_s", m.wall_time_s),
        ("cost_usd", m.cost_usd),
    ] {
        if !v.is_finite() {
            return Err(invalid(format!("result {what} is {v}")));
        }
    }
    if m.ne_m.is_infinite() {
        return Err(invalid("result ne_m is infinite"));
    }
    Ok(MetricsJson {
        outcome: json("result outcome", &m.outcome, MAX_OUTCOME_BYTES)?,
        trajectory: trajectory
            .map(|t| json("evaluator trajectory", t, MAX_TRAJECTORY_BYTES))
            .transpose()?,
    })
}

/// Stored `ne_m`: NaN (not measured) is NULL, which both backends keep as such.
pub(crate) fn ne_to_db(ne_m: f64) -> Option<f64> {
    (!ne_m.is_nan()).then_some(ne_m)
}

/// A JSON column stored as TEXT, decoded.
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(
    what: &str,
    s: &str,
) -> Result<T, StoreError> {
    serde_json::from_str(s).map_err(|e| StoreError::Corrupt(format!("{what}: {e}")))
}

pub(crate) fn status(s: &str) -> Result<JobStatus, StoreError> {
    JobStatus::parse(s).ok_or_else(|| StoreError::Corrupt(format!("job status {s:?}")))
}

pub(crate) fn u32_of(what: &str, v: i64) -> Result<u32, StoreError> {
    u32::try_from(v).map_err(|_| StoreError::Corrupt(format!("{what} {v} out of range")))
}

pub(crate) fn u64_of(v: i64) -> u64 {
    u64::try_from(v).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jpg() -> Vec<u8> {
        vec![0xFF, 0xD8, 0xFF, 0xE0, 1, 2, 0xFF, 0xD9]
    }

    #[test]
    fn bounds_and_shapes_are_checked() {
        let ok = CycleRow {
            actions: vec!["turn_left".into()],
            visits: vec![VisitRow {
                anchor_id: "a0".into(),
                kind: "anchor".into(),
                views_jpeg: vec![jpg()],
            }],
            ..CycleRow::default()
        };
        assert!(cycle(&ok).is_ok());
        let cases: Vec<(CycleRow, &str)> = vec![
            (
                CycleRow {
                    actions: vec!["fly".into()],
                    ..ok.clone()
                },
                "unknown action",
            ),
            (
                CycleRow {
                    visits: vec![VisitRow {
                        views_jpeg: vec![vec![1, 2, 3, 4, 5]],
                        ..ok.visits[0].clone()
                    }],
                    ..ok.clone()
                },
                "not a JPEG",
            ),
            (
                CycleRow {
                    visits: vec![VisitRow {
                        views_jpeg: vec![vec![0xFF; MAX_JPEG_BYTES + 1]],
                        ..ok.visits[0].clone()
                    }],
                    ..ok.clone()
                },
                "more than",
            ),
            (
                CycleRow {
                    decisions: vec![
                        DecisionRow {
                            kind: "verify".into(),
                            outcome: "commit".into(),
                            rationale: String::new(),
                        };
                        MAX_ITEMS_PER_CYCLE + 1
                    ],
                    ..ok.clone()
                },
                "decisions in one cycle",
            ),
            (
                CycleRow {
                    snapshot: serde_json::json!("x".repeat(MAX_SNAPSHOT_BYTES)),
                    ..ok.clone()
                },
                "snapshot",
            ),
            (
                CycleRow {
                    cycle: MAX_CYCLES_PER_JOB,
                    ..ok.clone()
                },
                "beyond",
            ),
        ];
        for (c, want) in cases {
            let err = cycle(&c).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(err.contains(want), "want {want:?}, got {err:?}");
        }
    }

    #[test]
    fn nan_distance_is_null_and_leases_are_bounded() {
        assert_eq!(ne_to_db(f64::NAN), None);
        assert_eq!(ne_to_db(1.5), Some(1.5));
        assert!(lease_ms(Duration::from_secs(7200)).is_err());
        assert_eq!(lease_ms(Duration::from_millis(250)).ok(), Some(250));
        assert_eq!(page(0), 1);
        assert_eq!(page(u32::MAX), i64::from(MAX_PAGE_ROWS));
    }
}
