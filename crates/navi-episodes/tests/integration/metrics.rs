#![allow(clippy::unwrap_used)]

use navi_episodes::EpisodesError;
use navi_episodes::metrics::*;

fn x(v: f32) -> [f32; 3] {
    [v, 0.0, 0.0]
}

fn line(n: usize) -> Vec<[f32; 3]> {
    (0..n).map(|i| x(i as f32)).collect()
}

/// Open floor: geodesic = euclidean.
fn to_goal(goal: [f32; 3]) -> impl Fn([f32; 3]) -> f32 {
    move |p| ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2) + (p[2] - goal[2]).powi(2)).sqrt()
}

struct Case {
    name: &'static str,
    positions: Vec<[f32; 3]>,
    stop: bool,
    reference: Vec<[f32; 3]>,
    goal: [f32; 3],
    l_override: Option<f32>,
    // expected
    ne: f32,
    success: bool,
    oracle: bool,
    path: f32,
    spl: f32,
    ndtw: f32,
    steps: usize,
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "straight line to the goal",
            positions: line(6),
            stop: true,
            reference: line(6),
            goal: x(5.0),
            l_override: None,
            ne: 0.0,
            success: true,
            oracle: true,
            path: 5.0,
            spl: 1.0,
            ndtw: 1.0,
            steps: 5,
        },
        Case {
            // DTW: the last reference point (x=5) aligns with x=4: cost 1.
            name: "stops one metre short",
            positions: line(5),
            stop: true,
            reference: line(6),
            goal: x(5.0),
            l_override: None,
            ne: 1.0,
            success: true,
            oracle: true,
            path: 4.0,
            spl: 1.0,
            ndtw: (-1.0f32 / 18.0).exp(),
            steps: 4,
        },
        Case {
            // p = 3 + 4 + 3 = 10, l = 4; DTW = 0 + 3 + 3 + 0 = 6, |R| = 2.
            name: "detour around a wall",
            positions: vec![x(0.0), [0.0, 0.0, 3.0], [4.0, 0.0, 3.0], x(4.0)],
            stop: true,
            reference: vec![x(0.0), x(4.0)],
            goal: x(4.0),
            l_override: None,
            ne: 0.0,
            success: true,
            oracle: true,
            path: 10.0,
            spl: 0.4,
            ndtw: (-1.0f32).exp(),
            steps: 3,
        },
        Case {
            name: "reaches the goal but never stops",
            positions: line(6),
            stop: false,
            reference: line(6),
            goal: x(5.0),
            l_override: None,
            ne: 0.0,
            success: false,
            oracle: true,
            path: 5.0,
            spl: 0.0,
            ndtw: 1.0,
            steps: 5,
        },
        Case {
            // Final distance exactly 3.0: not a success (strict <), nor an oracle success.
            // DTW = 1 + 2 + 3 (x=3,4,5 align with x=2).
            name: "stops exactly at the radius",
            positions: line(3),
            stop: true,
            reference: line(6),
            goal: x(5.0),
            l_override: None,
            ne: 3.0,
            success: false,
            oracle: false,
            path: 2.0,
            spl: 0.0,
            ndtw: (-6.0f32 / 18.0).exp(),
            steps: 2,
        },
        Case {
            // Passes 2 m from the goal then walks back: DTW = 0 + 2 + 5 = 7.
            name: "oracle success only",
            positions: vec![x(0.0), x(3.0), x(0.0)],
            stop: true,
            reference: vec![x(0.0), x(5.0)],
            goal: x(5.0),
            l_override: None,
            ne: 5.0,
            success: false,
            oracle: true,
            path: 6.0,
            spl: 0.0,
            ndtw: (-7.0f32 / 6.0).exp(),
            steps: 2,
        },
        Case {
            // Two turns in place at the start: more steps, same path and nDTW.
            name: "turns in place are deduplicated for nDTW",
            positions: [vec![x(0.0), x(0.0)], line(6)].concat(),
            stop: true,
            reference: line(6),
            goal: x(5.0),
            l_override: None,
            ne: 0.0,
            success: true,
            oracle: true,
            path: 5.0,
            spl: 1.0,
            ndtw: 1.0,
            steps: 7,
        },
        Case {
            // The dataset's l (8) exceeds the path (5): SPL = 8 / 8.
            name: "start-goal distance from the dataset",
            positions: line(6),
            stop: true,
            reference: line(6),
            goal: x(5.0),
            l_override: Some(8.0),
            ne: 0.0,
            success: true,
            oracle: true,
            path: 5.0,
            spl: 1.0,
            ndtw: 1.0,
            steps: 5,
        },
        Case {
            name: "starts on the goal and stops",
            positions: vec![x(5.0)],
            stop: true,
            reference: vec![x(5.0)],
            goal: x(5.0),
            l_override: None,
            ne: 0.0,
            success: true,
            oracle: true,
            path: 0.0,
            spl: 1.0,
            ndtw: 1.0,
            steps: 0,
        },
    ]
}

fn run(c: &Case) -> EpisodeMetrics {
    let mut trace = EpisodeTrace::new(&c.positions, c.stop, &c.reference);
    trace.start_goal_geodesic = c.l_override;
    episode_metrics(&trace, &to_goal(c.goal)).unwrap()
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}

#[test]
fn per_episode_metrics_match_hand_computed_values() {
    for c in cases() {
        let m = run(&c);
        let n = c.name;
        assert!(close(m.ne_m, c.ne), "{n}: ne {}", m.ne_m);
        assert_eq!(m.success, c.success, "{n}: success");
        assert_eq!(m.oracle_success, c.oracle, "{n}: oracle");
        assert_eq!(m.stop_called, c.stop, "{n}");
        assert!(
            close(m.path_length_m, c.path),
            "{n}: path {}",
            m.path_length_m
        );
        assert!(close(m.spl, c.spl), "{n}: spl {}", m.spl);
        assert!(close(m.ndtw, c.ndtw), "{n}: ndtw {} vs {}", m.ndtw, c.ndtw);
        let sdtw = if c.success { c.ndtw } else { 0.0 };
        assert!(close(m.sdtw, sdtw), "{n}: sdtw {}", m.sdtw);
        assert_eq!(m.steps, c.steps, "{n}: steps");
    }
}

#[test]
fn custom_radius_changes_success() {
    let positions = line(3);
    let reference = line(6);
    let mut trace = EpisodeTrace::new(&positions, true, &reference);
    trace.success_radius = 3.5;
    let m = episode_metrics(&trace, &to_goal(x(5.0))).unwrap();
    assert!(m.success && m.oracle_success);
    // l = 5, p = 2: SPL = 5 / 5.
    assert!(close(m.spl, 1.0));
    // nDTW normalises by the radius too: exp(-6 / (6 * 3.5)).
    assert!(close(m.ndtw, (-6.0f32 / 21.0).exp()));
}

#[test]
fn unreachable_goal_gives_infinite_error_and_failure() {
    let positions = line(3);
    let reference = line(3);
    let trace = EpisodeTrace::new(&positions, true, &reference);
    let m = episode_metrics(&trace, &|_| f32::INFINITY).unwrap();
    assert!(m.ne_m.is_infinite());
    assert!(!m.success && !m.oracle_success);
    assert_eq!(m.spl, 0.0);
}

#[test]
fn bad_inputs_are_rejected() {
    let ok = line(3);
    let empty: Vec<[f32; 3]> = Vec::new();
    let nan = vec![x(0.0), [f32::NAN, 0.0, 0.0]];
    let g = to_goal(x(5.0));
    let cases: Vec<(&str, EpisodeTrace<'_>)> = vec![
        ("no positions", EpisodeTrace::new(&empty, true, &ok)),
        ("no reference", EpisodeTrace::new(&ok, true, &empty)),
        ("nan position", EpisodeTrace::new(&nan, true, &ok)),
        (
            "zero radius",
            EpisodeTrace {
                success_radius: 0.0,
                ..EpisodeTrace::new(&ok, true, &ok)
            },
        ),
    ];
    for (name, trace) in cases {
        assert!(
            matches!(
                episode_metrics(&trace, &g),
                Err(EpisodesError::InvalidInput(_))
            ),
            "{name}"
        );
    }
}

#[test]
fn dtw_and_path_length_helpers() {
    assert_eq!(dtw(&line(4), &line(4)), 0.0);
    assert!(dtw(&[], &line(2)).is_infinite());
    // Single point against a line: sum of distances 0 + 1 + 2.
    assert!((dtw(&[x(0.0)], &line(3)) - 3.0).abs() < 1e-9);
    assert!(close(path_length(&line(4)), 3.0));
    assert_eq!(path_length(&[x(1.0)]), 0.0);
    assert!(close(ndtw(&line(3), &line(3), 3.0), 1.0));
}

#[test]
fn aggregate_means_and_counts() {
    let all: Vec<EpisodeMetrics> = cases().iter().map(run).collect();
    // straight, detour, never stopped
    let picked = [all[0], all[2], all[3]];
    let a = aggregate(&picked).unwrap();
    assert_eq!(a.episodes, 3);
    assert_eq!(a.successes, 2);
    assert_eq!(a.oracle_successes, 3);
    assert_eq!(a.stopped, 2);
    assert!((a.sr - 2.0 / 3.0).abs() < 1e-9);
    assert!((a.osr - 1.0).abs() < 1e-9);
    assert!((a.spl - 1.4 / 3.0).abs() < 1e-6);
    assert!(a.ne_m.abs() < 1e-9);
    let e1 = f64::from((-1.0f32).exp());
    assert!((a.ndtw - (2.0 + e1) / 3.0).abs() < 1e-6);
    assert!((a.sdtw - (1.0 + e1) / 3.0).abs() < 1e-6);
    assert!((a.path_length_m - 20.0 / 3.0).abs() < 1e-5);
    assert!((a.steps - 13.0 / 3.0).abs() < 1e-9);
    assert!(matches!(
        aggregate(&[]),
        Err(EpisodesError::InvalidInput(_))
    ));

    let json = serde_json::to_value(a).unwrap();
    for key in ["sr", "osr", "spl", "ne_m", "ndtw", "sdtw", "episodes"] {
        assert!(json.get(key).is_some(), "{key}");
    }
    let back: AggregateMetrics = serde_json::from_value(json).unwrap();
    assert_eq!(back, a);
    let per = serde_json::to_string(&all[0]).unwrap();
    assert!(per.contains("\"oracle_success\":true"));
}

/// The ground-truth follower, scored against itself with euclidean distance standing in
/// for the geodesic (a lower bound of it): every episode ends within the radius and
/// nDTW is exactly 1.
#[test]
fn real_ground_truth_scores_as_expected() {
    use navi_episodes::format::{read_episodes, read_ground_truth};
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/r2r-ce");
    let dir = std::env::var_os("NAVI_R2R_CE_DIR").map_or(dir, std::path::PathBuf::from);
    let file = read_episodes(dir.join("OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz")).unwrap();
    let gt = read_ground_truth(dir.join("OpenNav_R2R-CE_100_v1-2_val_unseen_gt.json.gz")).unwrap();
    let mut all = Vec::new();
    for e in &file.episodes {
        let g = e.ground_truth(&gt).unwrap();
        let mut trace = EpisodeTrace::new(&g.locations, true, &g.locations);
        trace.start_goal_geodesic = Some(e.info.geodesic_distance);
        let m = episode_metrics(&trace, &to_goal(e.goals[0].position)).unwrap();
        assert!(m.success, "episode {}: ne {}", e.episode_id, m.ne_m);
        assert!(close(m.ndtw, 1.0));
        // Positions are recorded per FORWARD step of 0.25 m.
        assert!(
            (m.path_length_m - 0.25 * g.forward_steps as f32).abs() < 0.05 * g.forward_steps as f32
        );
        all.push(m);
    }
    let a = aggregate(&all).unwrap();
    assert_eq!(a.episodes, 100);
    assert!((a.sr - 1.0).abs() < 1e-12 && (a.sdtw - 1.0).abs() < 1e-6);
    println!(
        "gt follower: spl {:.3} ne {:.2} path {:.2}",
        a.spl, a.ne_m, a.path_length_m
    );
}
