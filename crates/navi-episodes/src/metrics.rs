//! VLN-CE / habitat-lab navigation metrics.
//!
//! Per episode (see [`episode_metrics`]):
//! - **NE** (navigation error): geodesic distance from the final position to the goal.
//! - **success**: STOP was called and NE < success radius (strictly; at exactly the
//!   radius is a failure, as in habitat-lab's `distance_to_target < success_distance`).
//! - **oracle success**: some visited position (the start included) is closer than the
//!   radius.
//! - **path length**: sum of euclidean step lengths.
//! - **SPL** = S · l / max(l, p) with l the start-goal geodesic distance and p the path
//!   length (defined as S when both are 0, and as 0 when l is not finite).
//! - **nDTW** = exp(−DTW(P, R) / (|R| · radius)) with euclidean point distances, R the
//!   ground-truth locations and P the agent positions with consecutive duplicates
//!   removed (VLN-CE only records a location when the agent moved). DTW is computed
//!   exactly (VLN-CE uses the `fastdtw` approximation, which can only be larger or
//!   equal).
//! - **SDTW** = S · nDTW.
//! - **steps**: number of actions, i.e. `positions.len() − 1` (one position recorded at
//!   the start and after every action).
//!
//! Aggregates ([`aggregate`]) are plain means over episodes; `sr` and `osr` are
//! fractions in 0..=1, not percentages.

use serde::{Deserialize, Serialize};

use crate::error::{EpisodesError, Result};

/// VLN-CE's success distance, metres.
pub const DEFAULT_SUCCESS_RADIUS: f32 = 3.0;

/// What one episode's evaluation needs besides the geodesic-distance function.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeTrace<'a> {
    /// Agent positions: the start, then one per action taken.
    pub positions: &'a [[f32; 3]],
    /// Whether the agent called STOP (as opposed to running out of steps).
    pub stop_called: bool,
    /// Ground-truth reference locations (the gt file's `locations`).
    pub reference: &'a [[f32; 3]],
    /// Success radius, metres (default [`DEFAULT_SUCCESS_RADIUS`]).
    pub success_radius: f32,
    /// Start-to-goal geodesic distance `l` for SPL. `None`: the geodesic function at the
    /// first position (habitat-lab's definition). Pass `info.geodesic_distance` to use
    /// the dataset's figure.
    pub start_goal_geodesic: Option<f32>,
}

impl<'a> EpisodeTrace<'a> {
    /// A trace with the default radius and the start-goal distance from the geodesic
    /// function.
    pub fn new(positions: &'a [[f32; 3]], stop_called: bool, reference: &'a [[f32; 3]]) -> Self {
        EpisodeTrace {
            positions,
            stop_called,
            reference,
            success_radius: DEFAULT_SUCCESS_RADIUS,
            start_goal_geodesic: None,
        }
    }
}

/// The metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Navigation error: final geodesic distance to the goal, metres.
    pub ne_m: f32,
    pub success: bool,
    pub oracle_success: bool,
    pub stop_called: bool,
    pub path_length_m: f32,
    /// Start-goal geodesic distance used for SPL, metres.
    pub start_goal_geodesic_m: f32,
    pub spl: f32,
    pub ndtw: f32,
    pub sdtw: f32,
    pub steps: usize,
}

/// Means and counts over a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AggregateMetrics {
    pub episodes: usize,
    pub successes: usize,
    pub oracle_successes: usize,
    pub stopped: usize,
    /// Success rate, fraction 0..=1.
    pub sr: f64,
    /// Oracle success rate, fraction 0..=1.
    pub osr: f64,
    pub spl: f64,
    /// Mean navigation error, metres.
    pub ne_m: f64,
    pub ndtw: f64,
    pub sdtw: f64,
    pub path_length_m: f64,
    pub steps: f64,
}

fn euclid(a: [f32; 3], b: [f32; 3]) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Sum of euclidean step lengths.
pub fn path_length(positions: &[[f32; 3]]) -> f32 {
    positions.windows(2).map(|w| euclid(w[0], w[1])).sum()
}

/// Exact dynamic-time-warping distance between two point sequences, euclidean point
/// cost. `O(|a|·|b|)` time, `O(|b|)` memory. Infinite if either is empty.
pub fn dtw(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::INFINITY;
    }
    let mut prev = vec![f64::INFINITY; b.len() + 1];
    let mut cur = vec![f64::INFINITY; b.len() + 1];
    prev[0] = 0.0;
    for &p in a {
        cur[0] = f64::INFINITY;
        for (j, &q) in b.iter().enumerate() {
            let cost = f64::from(euclid(p, q));
            let best = prev[j].min(prev[j + 1]).min(cur[j]);
            cur[j + 1] = cost + best;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// Normalised DTW: exp(−DTW(P, R) / (|R| · radius)), with consecutive duplicate
/// positions of `positions` removed first.
pub fn ndtw(positions: &[[f32; 3]], reference: &[[f32; 3]], radius: f32) -> f32 {
    let mut dedup: Vec<[f32; 3]> = Vec::with_capacity(positions.len());
    for &p in positions {
        if dedup.last() != Some(&p) {
            dedup.push(p);
        }
    }
    let d = dtw(&dedup, reference);
    (-d / (reference.len() as f64 * f64::from(radius))).exp() as f32
}

/// Compute one episode's metrics. `geodesic_to_goal` is the simulator's geodesic
/// distance from a point to the episode's goal (it may return infinity for an
/// unreachable point; NE is then infinite and the episode fails).
pub fn episode_metrics(
    trace: &EpisodeTrace<'_>,
    geodesic_to_goal: &dyn Fn([f32; 3]) -> f32,
) -> Result<EpisodeMetrics> {
    let (Some(&first), Some(&last)) = (trace.positions.first(), trace.positions.last()) else {
        return Err(EpisodesError::InvalidInput(
            "metrics need at least one agent position".into(),
        ));
    };
    if trace.reference.is_empty() {
        return Err(EpisodesError::InvalidInput(
            "metrics need at least one reference location".into(),
        ));
    }
    let radius = trace.success_radius;
    if !radius.is_finite() || radius <= 0.0 {
        return Err(EpisodesError::InvalidInput(format!(
            "success radius must be finite and > 0, got {radius}"
        )));
    }
    if let Some(p) = trace
        .positions
        .iter()
        .chain(trace.reference)
        .find(|p| p.iter().any(|v| !v.is_finite()))
    {
        return Err(EpisodesError::InvalidInput(format!(
            "non-finite position {p:?}"
        )));
    }

    let ne = geodesic_to_goal(last);
    let success = trace.stop_called && ne < radius;
    let oracle_success = trace
        .positions
        .iter()
        .any(|&p| geodesic_to_goal(p) < radius);
    let p = path_length(trace.positions);
    let l = trace
        .start_goal_geodesic
        .unwrap_or_else(|| geodesic_to_goal(first));
    let s = if success { 1.0 } else { 0.0 };
    let denom = l.max(p);
    let spl = if !success || !l.is_finite() {
        0.0
    } else if denom > 0.0 {
        l / denom
    } else {
        1.0
    };
    let ndtw = ndtw(trace.positions, trace.reference, radius);
    Ok(EpisodeMetrics {
        ne_m: ne,
        success,
        oracle_success,
        stop_called: trace.stop_called,
        path_length_m: p,
        start_goal_geodesic_m: l,
        spl,
        ndtw,
        sdtw: s * ndtw,
        steps: trace.positions.len() - 1,
    })
}

/// Means and counts over episodes. Errors on an empty slice (the means are undefined).
pub fn aggregate(metrics: &[EpisodeMetrics]) -> Result<AggregateMetrics> {
    if metrics.is_empty() {
        return Err(EpisodesError::InvalidInput(
            "cannot aggregate zero episodes".into(),
        ));
    }
    let n = metrics.len() as f64;
    let mean = |f: fn(&EpisodeMetrics) -> f64| metrics.iter().map(f).sum::<f64>() / n;
    let count = |f: fn(&EpisodeMetrics) -> bool| metrics.iter().filter(|m| f(m)).count();
    let successes = count(|m| m.success);
    let oracle_successes = count(|m| m.oracle_success);
    Ok(AggregateMetrics {
        episodes: metrics.len(),
        successes,
        oracle_successes,
        stopped: count(|m| m.stop_called),
        sr: successes as f64 / n,
        osr: oracle_successes as f64 / n,
        spl: mean(|m| f64::from(m.spl)),
        ne_m: mean(|m| f64::from(m.ne_m)),
        ndtw: mean(|m| f64::from(m.ndtw)),
        sdtw: mean(|m| f64::from(m.sdtw)),
        path_length_m: mean(|m| f64::from(m.path_length_m)),
        steps: mean(|m| m.steps as f64),
    })
}
