//! The Environment and Evaluator over gRPC: what the agent receives, and clear errors
//! for bad input.

use crate::common;

use navi_proto::v1::*;
use navi_sim::SimConfig;
use prost::Message;

fn small_cfg() -> SimConfig {
    SimConfig {
        episodes_per_split: 5,
        ..SimConfig::default()
    }
}

async fn reset(
    sim: &mut common::SimHandle,
    split: &str,
    id: &str,
) -> Result<ResetResponse, tonic::Status> {
    sim.env
        .reset(ResetRequest {
            split: split.into(),
            episode_id: id.into(),
        })
        .await
        .map(|r| r.into_inner())
}

async fn step(
    sim: &mut common::SimHandle,
    session: &str,
    action: Action,
) -> Result<Observation, tonic::Status> {
    sim.env
        .step(StepRequest {
            session_id: session.into(),
            action: action as i32,
        })
        .await
        .map(|r| r.into_inner().observation.expect("observation"))
}

fn detail(s: &tonic::Status) -> String {
    navi_service::error::detail_of(s)
        .map(|d| d.code)
        .unwrap_or_default()
}

#[tokio::test]
async fn observations_are_rgb_and_counters_and_change_with_motion() {
    let mut sim = common::spawn_sim(small_cfg()).await;
    let r = reset(&mut sim, "val_unseen", "0").await.expect("reset");
    let body = r.body.expect("body spec");
    assert_eq!(
        (body.image_width, body.image_height, body.hfov_deg),
        (224, 224, 90.0)
    );
    assert_eq!(body.max_actions, 500);
    assert_eq!(
        body.camera_height_m, 1.25,
        "the renderer's camera, said to the agent"
    );
    let obs = r.observation.expect("observation");
    let rgb = obs.rgb.expect("rgb");
    assert_eq!(rgb.encoding, ImageEncoding::RawRgb8 as i32);
    assert_eq!(rgb.data.len(), 224 * 224 * 3);
    assert_eq!(
        (obs.actions_taken, obs.actions_remaining, obs.episode_over),
        (0, 500, false)
    );
    // The bytes on the wire decode into nothing but the declared fields: prost keeps
    // no unknown fields, so re-encoding gives the same length.
    let wire = ResetResponse {
        session_id: r.session_id.clone(),
        instruction: r.instruction.clone(),
        observation: Some(Observation {
            rgb: Some(rgb.clone()),
            ..obs
        }),
        body: Some(body),
    };
    assert_eq!(
        ResetResponse::decode(wire.encode_to_vec().as_slice()).expect("decode"),
        wire
    );

    let turned = step(&mut sim, &r.session_id, Action::TurnLeft)
        .await
        .expect("turn");
    assert_eq!((turned.actions_taken, turned.actions_remaining), (1, 499));
    assert_ne!(
        turned.rgb.expect("rgb").data,
        rgb.data,
        "turning changes the view"
    );

    let stopped = step(&mut sim, &r.session_id, Action::Stop)
        .await
        .expect("stop");
    assert!(stopped.episode_over);
    let after = step(&mut sim, &r.session_id, Action::MoveForward)
        .await
        .expect_err("over");
    assert_eq!(after.code(), tonic::Code::FailedPrecondition);
    assert_eq!(detail(&after), "episode_over");

    let m = sim
        .eval
        .episode_metrics(EpisodeMetricsRequest {
            session_id: r.session_id.clone(),
        })
        .await
        .expect("metrics")
        .into_inner();
    assert!(m.stop_called);
    assert_eq!(m.steps, 2);
    assert!(
        m.geodesic_start_to_goal_m >= 5.0,
        "episodes are 5-20 m: {}",
        m.geodesic_start_to_goal_m
    );
    assert!(
        (m.distance_to_goal_m - m.geodesic_start_to_goal_m).abs() < 0.05,
        "turning in place does not move"
    );
    assert_eq!(m.path_length_m, 0.0);
    let traj = sim
        .eval
        .trajectory(TrajectoryRequest {
            session_id: r.session_id.clone(),
        })
        .await
        .expect("traj")
        .into_inner();
    assert_eq!(traj.poses.len(), 3);
    // One left turn of the default protocol (the paper's 10 degrees).
    assert!((traj.poses[1].yaw_deg - traj.poses[0].yaw_deg - 10.0).abs() < 1e-3);
    let map = sim
        .eval
        .top_down_map(TopDownMapRequest {
            session_id: r.session_id.clone(),
        })
        .await
        .expect("map")
        .into_inner();
    assert_eq!(&map.png[1..4], b"PNG");
    sim.env
        .close(CloseRequest {
            session_id: r.session_id.clone(),
        })
        .await
        .expect("close");
    let gone = sim
        .eval
        .episode_metrics(EpisodeMetricsRequest {
            session_id: r.session_id,
        })
        .await
        .expect_err("closed");
    assert_eq!(gone.code(), tonic::Code::NotFound);
}

#[tokio::test]
async fn bad_input_gets_clear_errors() {
    let mut sim = common::spawn_sim(small_cfg()).await;
    let cases: Vec<(&str, &str, tonic::Code, &str)> = vec![
        (
            "val_unseen",
            "999",
            tonic::Code::NotFound,
            "unknown_episode",
        ),
        ("test_split", "0", tonic::Code::NotFound, "unknown_split"),
    ];
    for (split, id, code, d) in cases {
        let e = reset(&mut sim, split, id).await.expect_err("must fail");
        assert_eq!(
            (e.code(), detail(&e).as_str()),
            (code, d),
            "{split}/{id}: {e:?}"
        );
        assert!(
            e.message()
                .contains(if d == "unknown_split" { split } else { id }),
            "{}",
            e.message()
        );
    }
    let e = step(&mut sim, "no-such-session", Action::Stop)
        .await
        .expect_err("unknown");
    assert_eq!(
        (e.code(), detail(&e).as_str()),
        (tonic::Code::NotFound, "unknown_session")
    );
    // A 100 KB id is echoed cut short: the status stays under the client's 16 KB
    // header limit and still says what was wrong (issue 18, defect 10).
    let long = "s".repeat(100_000);
    let e = step(&mut sim, &long, Action::Stop)
        .await
        .expect_err("unknown long");
    assert_eq!(
        (e.code(), detail(&e).as_str()),
        (tonic::Code::NotFound, "unknown_session")
    );
    assert!(e.message().len() < 1024, "{} bytes", e.message().len());
    let r = reset(&mut sim, "val_unseen", "1").await.expect("reset");
    let e = sim
        .env
        .step(StepRequest {
            session_id: r.session_id.clone(),
            action: 0,
        })
        .await
        .expect_err("unspecified");
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    let e = sim
        .env
        .step(StepRequest {
            session_id: r.session_id.clone(),
            action: 42,
        })
        .await
        .expect_err("unknown action");
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    let e = sim
        .env
        .list_episodes(ListEpisodesRequest {
            split: "val_unseen".into(),
            page_size: 2,
            page_token: "x".into(),
        })
        .await
        .expect_err("token");
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    // the session survived all of that
    step(&mut sim, &r.session_id, Action::MoveForward)
        .await
        .expect("still usable");
}

#[tokio::test]
async fn paging_lists_every_episode_once() {
    let mut sim = common::spawn_sim(small_cfg()).await;
    let mut token = String::new();
    let mut ids = Vec::new();
    loop {
        let page = sim
            .env
            .list_episodes(ListEpisodesRequest {
                split: "train".into(),
                page_size: 2,
                page_token: token.clone(),
            })
            .await
            .expect("page")
            .into_inner();
        assert!(page.episodes.len() <= 2);
        ids.extend(page.episodes.into_iter().map(|e| e.episode_id));
        if page.next_page_token.is_empty() {
            break;
        }
        token = page.next_page_token;
    }
    assert_eq!(ids, vec!["0", "1", "2", "3", "4"]);
}

#[tokio::test]
async fn sessions_are_bounded() {
    let mut sim = common::spawn_sim(SimConfig {
        max_sessions: 2,
        ..small_cfg()
    })
    .await;
    let a = reset(&mut sim, "val_unseen", "0").await.expect("first");
    reset(&mut sim, "val_unseen", "1").await.expect("second");
    let e = reset(&mut sim, "val_unseen", "2").await.expect_err("third");
    assert_eq!(
        (e.code(), detail(&e).as_str()),
        (tonic::Code::ResourceExhausted, "too_many_sessions")
    );
    sim.env
        .close(CloseRequest {
            session_id: a.session_id,
        })
        .await
        .expect("close");
    reset(&mut sim, "val_unseen", "2")
        .await
        .expect("room again");
}

#[tokio::test]
async fn idle_sessions_are_reclaimed() {
    let cfg = SimConfig {
        max_sessions: 1,
        idle_timeout: std::time::Duration::from_millis(50),
        ..small_cfg()
    };
    let mut sim = common::spawn_sim(cfg).await;
    let a = reset(&mut sim, "val_unseen", "0").await.expect("first");
    tokio::time::sleep(std::time::Duration::from_millis(120)).await;
    reset(&mut sim, "val_unseen", "1")
        .await
        .expect("the idle one was reclaimed");
    let e = step(&mut sim, &a.session_id, Action::Stop)
        .await
        .expect_err("reclaimed");
    assert_eq!(e.code(), tonic::Code::NotFound);
}

#[tokio::test]
async fn the_real_opennav_file_is_served_but_its_scenes_are_refused_clearly() {
    let cfg = SimConfig {
        datasets: vec![("opennav".into(), common::real_opennav())],
        ..small_cfg()
    };
    let mut sim = common::spawn_sim(cfg).await;
    let list = sim
        .env
        .list_episodes(ListEpisodesRequest {
            split: "opennav".into(),
            page_size: 1000,
            page_token: String::new(),
        })
        .await
        .expect("list")
        .into_inner();
    assert_eq!(list.episodes.len(), 100);
    assert!(list.episodes[0].scene_id.starts_with("mp3d/"));
    let e = reset(&mut sim, "opennav", &list.episodes[0].episode_id)
        .await
        .expect_err("no mp3d here");
    assert_eq!(
        (e.code(), detail(&e).as_str()),
        (tonic::Code::FailedPrecondition, "scene_unavailable")
    );
    assert!(e.message().contains("Habitat"), "{}", e.message());
}

#[tokio::test]
async fn malformed_dataset_files_are_reported_not_served() {
    let dir = std::env::temp_dir().join(format!("navi-sim-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("broken.json");
    std::fs::write(&path, br#"{"episodes": [{"episode_id": 1, "scene_id": 3"#).expect("write");
    let cfg = SimConfig {
        datasets: vec![("broken".into(), path)],
        ..small_cfg()
    };
    let mut sim = common::spawn_sim(cfg).await;
    let e = sim
        .env
        .list_episodes(ListEpisodesRequest {
            split: "broken".into(),
            page_size: 10,
            page_token: String::new(),
        })
        .await
        .expect_err("broken");
    assert_eq!(
        (e.code(), detail(&e).as_str()),
        (tonic::Code::FailedPrecondition, "bad_dataset")
    );
    assert!(e.message().contains("broken.json"), "{}", e.message());
    // other splits are unaffected
    reset(&mut sim, "val_unseen", "0")
        .await
        .expect("builtin still fine");
    std::fs::remove_dir_all(&dir).ok();
}
