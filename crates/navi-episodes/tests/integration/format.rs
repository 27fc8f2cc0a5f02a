#![allow(clippy::unwrap_used)]

use std::collections::HashSet;
use std::f32::consts::FRAC_1_SQRT_2;
use std::io::Write;
use std::path::PathBuf;

use navi_episodes::EpisodesError;
use navi_episodes::format::*;

fn data_dir() -> PathBuf {
    match std::env::var_os("NAVI_R2R_CE_DIR") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/r2r-ce"),
    }
}

fn episodes_path() -> PathBuf {
    data_dir().join("OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz")
}

fn gt_path() -> PathBuf {
    data_dir().join("OpenNav_R2R-CE_100_v1-2_val_unseen_gt.json.gz")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("navi-episodes-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(bytes).unwrap();
    enc.finish().unwrap()
}

const MINIMAL: &str = r#"{"episodes": [{
  "episode_id": 7, "trajectory_id": 42, "scene_id": "mp3d/x/x.glb",
  "start_position": [1.0, 0.0, 2.0], "start_rotation": [0, 0.7071068, 0, 0.7071068],
  "info": {"geodesic_distance": 5.5}, "goals": [{"position": [3.0, 0.0, 4.0], "radius": 3.0}],
  "instruction": {"instruction_text": "Walk to the sofa."},
  "reference_path": [[1.0, 0.0, 2.0], [3.0, 0.0, 4.0]]
}]}"#;

#[test]
fn real_opennav_file_parses_with_expected_statistics() {
    let file = read_episodes(episodes_path()).unwrap();
    let eps = &file.episodes;
    assert_eq!(eps.len(), 100);
    let trajectories: HashSet<_> = eps.iter().map(|e| &e.trajectory_id).collect();
    assert_eq!(trajectories.len(), 97);
    let scenes: HashSet<_> = eps.iter().map(|e| e.scene_id.as_str()).collect();
    assert_eq!(scenes.len(), 10);
    let ids: HashSet<_> = eps.iter().map(|e| &e.episode_id).collect();
    assert_eq!(ids.len(), 100);
    assert!(eps.iter().all(|e| matches!(e.episode_id.0, Id::Int(_))));

    let g: Vec<f64> = eps
        .iter()
        .map(|e| f64::from(e.info.geodesic_distance))
        .collect();
    let mean = g.iter().sum::<f64>() / g.len() as f64;
    let min = g.iter().cloned().fold(f64::INFINITY, f64::min);
    let max = g.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert!((mean - 8.99).abs() < 0.01, "mean {mean}");
    assert!((min - 3.85).abs() < 0.01, "min {min}");
    assert!((max - 17.0).abs() < 0.01, "max {max}");

    assert!(
        eps.iter()
            .all(|e| e.goals.len() == 1 && e.goals[0].radius == 3.0)
    );
    assert!(
        eps.iter()
            .all(|e| e.instruction.instruction_tokens.is_some())
    );
    assert!(eps.iter().all(|e| e.reference_path.len() >= 2));
    let vocab = file.instruction_vocab.as_ref().unwrap();
    assert!(vocab.get("word_list").is_some());

    let first = &eps[0];
    assert_eq!(first.episode_id, EpisodeId::from(7));
    assert_eq!(first.trajectory_id, TrajectoryId::from(42));
    assert_eq!(first.scene_id, "mp3d/x8F5xyUWy9e/x8F5xyUWy9e.glb");
    assert!(
        first
            .instruction
            .instruction_text
            .starts_with("Go straight past the pool.")
    );
}

#[test]
fn real_gt_file_parses_and_matches_episodes() {
    let file = read_episodes(episodes_path()).unwrap();
    let gt = read_ground_truth(gt_path()).unwrap();
    assert_eq!(gt.len(), 100);
    for e in &file.episodes {
        let entry = e.ground_truth(&gt).unwrap();
        assert_eq!(entry.actions.last(), Some(&Action::Stop));
        let forwards = entry
            .actions
            .iter()
            .filter(|a| **a == Action::Forward)
            .count();
        assert_eq!(entry.forward_steps as usize, forwards);
        assert_eq!(entry.locations.len(), forwards + 1);
        let d = dist(entry.locations[0], e.start_position);
        assert!(
            d < 0.5,
            "episode {}: gt starts {d} m from start",
            e.episode_id
        );
    }
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn real_file_round_trips_gzipped_and_plain() {
    let file = read_episodes(episodes_path()).unwrap();
    let gt = read_ground_truth(gt_path()).unwrap();
    for name in ["rt.json.gz", "rt.json"] {
        let p = scratch(name);
        write_episodes(&p, &file).unwrap();
        let raw = std::fs::read(&p).unwrap();
        assert_eq!(raw.starts_with(&[0x1f, 0x8b]), name.ends_with(".gz"));
        let back = read_episodes(&p).unwrap();
        assert_eq!(back, file);
        let pg = scratch(&format!("gt_{name}"));
        write_ground_truth(&pg, &gt).unwrap();
        assert_eq!(read_ground_truth(&pg).unwrap(), gt);
    }
}

#[test]
fn unknown_fields_are_tolerated_and_preserved() {
    let text = MINIMAL
        .replace(
            r#""scene_id""#,
            r#""extra_field": {"a": [1, 2]}, "scene_id""#,
        )
        .replace(r#""radius": 3.0"#, r#""radius": 3.0, "rooms": null"#)
        .replace(r#"{"episodes""#, r#"{"version": "v1-3", "episodes""#);
    let file = parse_episodes("mem.json".as_ref(), text.as_bytes(), true).unwrap();
    assert!(file.instruction_vocab.is_none());
    assert_eq!(file.extra["version"], "v1-3");
    assert!(file.episodes[0].extra.contains_key("extra_field"));
    assert!(file.episodes[0].goals[0].extra.contains_key("rooms"));
    let p = scratch("extra.json");
    write_episodes(&p, &file).unwrap();
    assert_eq!(read_episodes(&p).unwrap(), file);
}

#[test]
fn string_episode_ids_are_accepted() {
    let text = MINIMAL.replace(r#""episode_id": 7"#, r#""episode_id": "ep-7""#);
    let file = parse_episodes("mem.json".as_ref(), text.as_bytes(), true).unwrap();
    assert_eq!(
        file.episodes[0].episode_id,
        EpisodeId(Id::Str("ep-7".into()))
    );
    assert_eq!(file.episodes[0].episode_id.to_string(), "ep-7");
}

#[test]
fn gzip_is_detected_by_magic_not_extension() {
    let p = scratch("gz_without_ext.json");
    std::fs::write(&p, gzip(MINIMAL.as_bytes())).unwrap();
    assert_eq!(read_episodes(&p).unwrap().episodes.len(), 1);
    let q = scratch("plain_named.json.gz");
    std::fs::write(&q, MINIMAL).unwrap();
    assert_eq!(read_episodes(&q).unwrap().episodes.len(), 1);
}

#[test]
fn truncated_gzip_is_a_clear_error() {
    let full = std::fs::read(episodes_path()).unwrap();
    let p = scratch("truncated.json.gz");
    let mut gzip_errors = 0;
    for fraction in [0.1, 0.5, 0.9, 0.999] {
        let cut = (full.len() as f64 * fraction) as usize;
        std::fs::write(&p, &full[..cut]).unwrap();
        let err = read_episodes(&p).unwrap_err();
        match &err {
            EpisodesError::Gzip { path, .. } => {
                assert_eq!(path, &p);
                gzip_errors += 1;
            }
            // A cut right at a deflate block end can decode "cleanly" to truncated JSON.
            EpisodesError::Json { kind, .. } => assert_eq!(*kind, "truncated JSON"),
            other => panic!("unexpected error {other:?}"),
        }
        assert!(err.to_string().contains("truncated.json.gz"), "{err}");
    }
    assert!(gzip_errors >= 3, "{gzip_errors}");
    // Only the trailer (CRC + size) missing.
    std::fs::write(&p, &full[..full.len() - 4]).unwrap();
    assert!(matches!(read_episodes(&p), Err(EpisodesError::Gzip { .. })));
}

#[test]
fn size_bound_is_enforced_after_decompression() {
    let opts = ReadOptions {
        max_bytes: 1000,
        validate: true,
    };
    let err = read_episodes_with(episodes_path(), &opts).unwrap_err();
    assert!(
        matches!(err, EpisodesError::TooLarge { limit: 1000, .. }),
        "{err:?}"
    );
    let p = scratch("small.json");
    std::fs::write(&p, MINIMAL).unwrap();
    let opts = ReadOptions {
        max_bytes: MINIMAL.len() as u64,
        validate: true,
    };
    assert!(read_episodes_with(&p, &opts).is_ok());
    let opts = ReadOptions {
        max_bytes: MINIMAL.len() as u64 - 1,
        validate: true,
    };
    assert!(matches!(
        read_episodes_with(&p, &opts),
        Err(EpisodesError::TooLarge { .. })
    ));
}

#[test]
fn missing_file_names_the_path() {
    let err = read_episodes("/nonexistent/episodes.json.gz").unwrap_err();
    assert!(matches!(err, EpisodesError::Io { action: "open", .. }));
    assert!(err.to_string().contains("/nonexistent/episodes.json.gz"));
}

/// (name, text, expected kind, substrings the message must contain)
#[test]
fn malformed_json_is_reported_with_location() {
    let cases: Vec<(&str, String, &str, Vec<&str>)> = vec![
        (
            "garbage",
            "not json".into(),
            "invalid JSON",
            vec!["line 1 column"],
        ),
        (
            "trailing comma",
            MINIMAL.replace(r#"[3.0, 0.0, 4.0]]"#, r#"[3.0, 0.0, 4.0],]"#),
            "invalid JSON",
            vec!["at line 6 column 55: trailing comma"],
        ),
        (
            "truncated",
            MINIMAL[..120].into(),
            "truncated JSON",
            vec!["line 3", "EOF"],
        ),
        (
            "episodes not an array",
            r#"{"episodes": 3}"#.into(),
            "unexpected JSON content",
            vec!["episodes"],
        ),
        (
            "missing episodes",
            r#"{"eps": []}"#.into(),
            "unexpected JSON content",
            vec!["missing field `episodes`"],
        ),
        (
            "position is a string",
            MINIMAL.replace(
                "[1.0, 0.0, 2.0], \"start_rotation",
                "\"here\", \"start_rotation",
            ),
            "unexpected JSON content",
            vec!["episodes[0].start_position (episode_id 7)", "invalid type"],
        ),
        (
            "position has two numbers",
            MINIMAL.replace(
                "[1.0, 0.0, 2.0], \"start_rotation",
                "[1.0, 2.0], \"start_rotation",
            ),
            "unexpected JSON content",
            vec!["episodes[0].start_position", "length 2"],
        ),
        (
            "radius is a string",
            MINIMAL.replace(r#""radius": 3.0"#, r#""radius": "3""#),
            "unexpected JSON content",
            vec!["episodes[0].goals (episode_id 7)"],
        ),
        (
            "missing instruction",
            MINIMAL.replace(
                r#""instruction": {"instruction_text": "Walk to the sofa."},"#,
                "",
            ),
            "unexpected JSON content",
            vec!["episodes[0] (episode_id 7)", "missing field `instruction`"],
        ),
        (
            "episode id is a float",
            MINIMAL.replace(r#""episode_id": 7"#, r#""episode_id": 7.5"#),
            "unexpected JSON content",
            vec!["episodes[0].episode_id"],
        ),
    ];
    for (name, text, kind, needles) in cases {
        let err = parse_episodes("bad.json".as_ref(), text.as_bytes(), true).unwrap_err();
        let EpisodesError::Json { kind: k, .. } = &err else {
            panic!("{name}: expected a JSON error, got {err:?}");
        };
        assert_eq!(*k, kind, "{name}: {err}");
        let msg = err.to_string();
        assert!(msg.contains("bad.json"), "{name}: {msg}");
        for n in needles {
            assert!(msg.contains(n), "{name}: {msg:?} lacks {n:?}");
        }
    }
}

#[test]
fn malformed_gt_names_the_episode() {
    let cases = [
        (
            r#"{"12": {"locations": [[0,0,0]], "actions": [1, 7, 0], "forward_steps": 1}}"#,
            "\"12\"",
            "invalid action 7",
        ),
        (
            r#"{"12": {"locations": [[0,0,0]], "actions": [0]}}"#,
            "episode 12",
            "forward_steps",
        ),
        (
            r#"{"12": {"locations": "x", "actions": [0], "forward_steps": 0}}"#,
            "[\"12\"].locations",
            "invalid type",
        ),
        (r#"[1, 2]"#, "$", "object"),
    ];
    for (text, where_, what) in cases {
        let err = parse_ground_truth("gt.json".as_ref(), text.as_bytes(), true).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, EpisodesError::Json { .. }), "{msg}");
        assert!(
            msg.contains(where_) && msg.contains(what),
            "{msg:?} lacks {where_:?}/{what:?}"
        );
    }
    let empty = r#"{"5": {"locations": [], "actions": [0], "forward_steps": 0}}"#;
    let err = parse_ground_truth("gt.json".as_ref(), empty.as_bytes(), true).unwrap_err();
    assert!(
        matches!(&err, EpisodesError::Invalid { episode_id, field, .. } if episode_id == "5" && field == "locations"),
        "{err}"
    );
}

#[test]
fn validation_failures_name_episode_and_field() {
    let base = parse_episodes("m.json".as_ref(), MINIMAL.as_bytes(), true)
        .unwrap()
        .episodes
        .remove(0);
    type Mutation = fn(&mut Episode);
    let cases: Vec<(&str, Mutation)> = vec![
        ("start_position", |e| e.start_position[1] = f32::NAN),
        ("start_position", |e| e.start_position[0] = f32::INFINITY),
        ("start_rotation", |e| {
            e.start_rotation = [0.0, 0.5, 0.0, 0.5]
        }),
        ("start_rotation", |e| {
            e.start_rotation = [FRAC_1_SQRT_2, 0.0, 0.0, FRAC_1_SQRT_2]
        }),
        ("start_rotation", |e| e.start_rotation[3] = f32::NAN),
        ("info.geodesic_distance", |e| {
            e.info.geodesic_distance = -1.0
        }),
        ("info.geodesic_distance", |e| {
            e.info.geodesic_distance = f32::INFINITY
        }),
        ("goals", |e| e.goals.clear()),
        ("goals[0].radius", |e| e.goals[0].radius = 0.0),
        ("goals[0].radius", |e| e.goals[0].radius = -3.0),
        ("goals[0].position", |e| {
            e.goals[0].position[2] = f32::NEG_INFINITY
        }),
        ("instruction.instruction_text", |e| {
            e.instruction.instruction_text = "  \n".into()
        }),
        ("scene_id", |e| e.scene_id.clear()),
        ("reference_path[1]", |e| e.reference_path[1][0] = f32::NAN),
    ];
    assert!(base.validate().is_ok());
    for (field, mutate) in cases {
        let mut e = base.clone();
        mutate(&mut e);
        match e.validate() {
            Err(EpisodesError::Invalid {
                episode_id,
                field: f,
                ..
            }) => {
                assert_eq!(episode_id, "7");
                assert_eq!(f, field);
            }
            other => panic!("{field}: expected Invalid, got {other:?}"),
        }
    }
    // The same through the reader, and a negative-w quaternion is fine.
    let mut e = base.clone();
    e.start_rotation = [0.0, 0.9857222, 0.0, -0.16837934];
    assert!(e.validate().is_ok());
    let file = EpisodeFile {
        episodes: vec![base.clone(), base],
        instruction_vocab: None,
        extra: Default::default(),
    };
    let err = file.validate().unwrap_err();
    assert!(matches!(&err, EpisodesError::Invalid { field, .. } if field == "episode_id"));
    let text = MINIMAL.replace(r#""radius": 3.0"#, r#""radius": 0"#);
    let err = parse_episodes("m.json".as_ref(), text.as_bytes(), true).unwrap_err();
    assert_eq!(
        err.to_string(),
        "episode 7: goals[0].radius: must be finite and > 0, got 0"
    );
    assert!(parse_episodes("m.json".as_ref(), text.as_bytes(), false).is_ok());
}

#[test]
fn yaw_quaternion_helpers_follow_habitat() {
    use std::f32::consts::{FRAC_PI_2, PI};
    let cases = [0.0, FRAC_PI_2, -FRAC_PI_2, 1.0, -2.5, PI];
    for yaw in cases {
        let q = yaw_to_quaternion(yaw);
        assert_eq!(q[0], 0.0);
        assert_eq!(q[2], 0.0);
        assert!((q.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-6);
        let back = quaternion_to_yaw(q);
        assert!(wrap_angle(back - yaw).abs() < 1e-5, "{yaw} -> {back}");
        let neg = quaternion_to_yaw(q.map(|v| -v));
        assert!(wrap_angle(neg - yaw).abs() < 1e-5, "-q: {yaw} -> {neg}");
        let f = forward_from_yaw(yaw);
        assert!(wrap_angle(yaw_from_direction(f) - yaw).abs() < 1e-5);
    }
    // Identity looks along -z; +90 degrees (left turn, counter-clockwise seen from +y) looks along -x.
    let f0 = forward_from_yaw(0.0);
    assert!(f0[0].abs() < 1e-6 && (f0[2] + 1.0).abs() < 1e-6);
    let f90 = forward_from_yaw(FRAC_PI_2);
    assert!((f90[0] + 1.0).abs() < 1e-6 && f90[2].abs() < 1e-6);
    // The real first episode's start rotation.
    let yaw = quaternion_to_yaw([0.0, 0.985_722_24, 0.0, -0.168_379_35]);
    let expected = wrap_angle(2.0 * 0.985_722_3_f32.atan2(-0.168_379_34));
    assert!((yaw - expected).abs() < 1e-6);
    assert!(yaw > -PI && yaw <= PI);
}
