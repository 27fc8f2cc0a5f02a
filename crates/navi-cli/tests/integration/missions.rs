//! Fleet missions end to end: a tenant key, a registered robot, navi-robot on a
//! navi-sim body over the robot link (real gRPC on loopback), missions over REST (with
//! SSE) and gRPC against a fresh Postgres database; link breaks, cancellation,
//! idempotency, tenant isolation and bad input.

use crate::missions_common;

use missions_common::*;
use navi_missions::MissionsConfig;
use navi_proto::v1;
use std::time::Duration;

fn cfg_with_grace(grace_ms: u64) -> MissionsConfig {
    let mut c = MissionsConfig::default().with_grace(Duration::from_millis(grace_ms));
    c.link.heartbeat_interval = Duration::from_millis(300);
    c.link.heartbeat_timeout = Duration::from_secs(3);
    c.body.resend_after = Duration::from_secs(2);
    c
}

async fn wait_instruction(robot: &Robot) -> String {
    for _ in 0..200 {
        let s = robot.now();
        if !s.instruction.is_empty() {
            return s.instruction;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("robot never reset its body");
}

/// REST + SSE: the mission reaches the agent's own terminal state, the event stream
/// shows its lifecycle in order, the robot executed exactly the actions the mission
/// counts, and the anchor graph has thumbnails.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_mission_reaches_a_terminal_state_with_sse_events() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        cfg_with_grace(5000),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let robot = h.robot(&id, &cred, "0", |_| {});
    h.wait_robot(&key, "r1", "ONLINE").await;
    let instruction = wait_instruction(&robot).await;
    // A backbone the reasoning service does not serve is refused at submit (issue 18,
    // defect 12), naming it and the ones it serves; nothing is queued.
    let mut bad = quick_params(150);
    bad["backbone"] = serde_json::json!("no-such-vlm");
    let r = h
        .submit(
            &key,
            serde_json::json!({"robot": "r1", "instruction": instruction, "parameters": bad}),
            None,
        )
        .await;
    assert_eq!(r.status(), 400);
    let p: serde_json::Value = r.json().await.expect("problem");
    let detail = p["detail"].as_str().expect("detail");
    assert!(
        detail.contains("no-such-vlm") && detail.contains("emulator"),
        "{detail}"
    );
    let r = h
        .submit(&key, serde_json::json!({"robot": "r1", "instruction": instruction, "parameters": quick_params(150)}), None)
        .await;
    assert_eq!(r.status(), 201);
    let m: serde_json::Value = r.json().await.expect("json");
    let mid = m["id"].as_str().expect("id").to_string();
    let sse = h
        .client
        .get(h.url(&format!("/v1/missions/{mid}/events")))
        .bearer_auth(&key)
        .send()
        .await
        .expect("sse");
    assert_eq!(sse.status(), 200);
    assert!(
        sse.headers()["content-type"]
            .to_str()
            .expect("ct")
            .starts_with("text/event-stream")
    );
    let events = tokio::time::timeout(Duration::from_secs(300), read_sse(sse))
        .await
        .expect("the event stream ended with the mission");
    let states: Vec<&str> = events
        .iter()
        .map(|e| e["state"].as_str().expect("state"))
        .collect();
    let seqs: Vec<u64> = events
        .iter()
        .map(|e| e["seq"].as_u64().expect("seq"))
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "contiguous event seqs {seqs:?}"
    );
    assert_eq!(states[0], "queued");
    assert!(
        states.contains(&"dispatched") && states.contains(&"running"),
        "{states:?}"
    );
    let last = *states.last().expect("events");
    assert!(
        matches!(last, "succeeded" | "failed"),
        "terminal last: {states:?}"
    );
    // Last-Event-ID resumes the feed after that event: only the terminal one is left.
    let resumed = h
        .client
        .get(h.url(&format!("/v1/missions/{mid}/events")))
        .bearer_auth(&key)
        .header("Last-Event-ID", (seqs[seqs.len() - 1] - 1).to_string())
        .send()
        .await
        .expect("sse");
    let tail = read_sse(resumed).await;
    assert_eq!(tail.len(), 1, "{tail:?}");
    assert_eq!(tail[0]["state"], last);
    let m = h.mission(&key, &mid).await;
    eprintln!("rest mission outcome: {m}");
    assert_eq!(m["state"], last);
    let used = m["actions_used"].as_u64().expect("actions");
    assert!(
        used >= 20,
        "at least the first scan ran on the robot: {used}"
    );
    assert!(used <= 150, "the budget holds: {used}");
    assert_eq!(
        robot.now().executed,
        used,
        "every counted action was executed by the robot once"
    );
    if last == "failed" {
        let reason = m["failure_reason"].as_str().expect("reason");
        assert!(
            reason.starts_with("the agent did not reach the goal"),
            "{reason}"
        );
    }
    assert!(m["anchors"].as_u64().expect("anchors") >= 1);
    let g: serde_json::Value = h
        .client
        .get(h.url(&format!("/v1/missions/{mid}/graph")))
        .bearer_auth(&key)
        .send()
        .await
        .expect("graph")
        .json()
        .await
        .expect("json");
    let anchors = g["anchors"].as_array().expect("anchors");
    assert_eq!(anchors.len() as u64, m["anchors"].as_u64().expect("n"));
    assert!(
        anchors[0]["thumbnail"]
            .as_str()
            .expect("thumb")
            .starts_with("data:image/jpeg;base64,/9j/")
    );
    // The robot is free again and shows no active mission.
    let robots: serde_json::Value = h
        .client
        .get(h.url("/v1/robots"))
        .bearer_auth(&key)
        .send()
        .await
        .expect("robots")
        .json()
        .await
        .expect("json");
    assert!(robots["robots"][0]["active_mission_id"].is_null());
    assert_eq!(robots["robots"][0]["factsheet"]["image_width"], 224);
    robot.stop().await;
    h.finish().await;
}

/// The same over gRPC: SubmitMission, WatchMission to the end, ListRobots, and a
/// second mission queued behind the first (one active mission per robot).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_missions_run_one_at_a_time_to_terminal_states() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        cfg_with_grace(5000),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let robot = h.robot(&id, &cred, "1", |_| {});
    h.wait_robot(&key, "r1", "ONLINE").await;
    let instruction = wait_instruction(&robot).await;
    let ch = navi_service::runner::endpoint(&format!("http://{}", h.grpc))
        .expect("ep")
        .connect()
        .await
        .expect("connect");
    let mut client = v1::missions_client::MissionsClient::new(ch);
    let submit = |instr: &str| v1::SubmitMissionRequest {
        robot_id: "r1".into(),
        instruction: instr.to_string(),
        config: Some(v1::AgentConfig {
            hops: 1,
            max_actions: 60,
            use_cache: true,
        }),
        idempotency_key: String::new(),
        backbone: "emulator".into(),
    };
    let first = client
        .submit_mission(authed(&key, submit(&instruction)))
        .await
        .expect("submit")
        .into_inner();
    let second = client
        .submit_mission(authed(&key, submit("walk to the door and stop")))
        .await
        .expect("submit")
        .into_inner();
    assert_ne!(first.mission_id, second.mission_id);
    // Without a key: UNAUTHENTICATED.
    let e = client
        .get_mission(tonic::Request::new(v1::GetMissionRequest {
            mission_id: first.mission_id.clone(),
        }))
        .await
        .expect_err("no key");
    assert_eq!(e.code(), tonic::Code::Unauthenticated);
    let mut watch = client
        .watch_mission(authed(
            &key,
            v1::GetMissionRequest {
                mission_id: first.mission_id.clone(),
            },
        ))
        .await
        .expect("watch")
        .into_inner();
    let mut seen = Vec::new();
    let mut second_active_while_first_ran = false;
    while let Some(ev) = tokio::time::timeout(Duration::from_secs(300), watch.message())
        .await
        .expect("watch in time")
        .expect("event")
    {
        let st = ev.mission.as_ref().expect("mission").state;
        seen.push(st);
        let s2 = client
            .get_mission(authed(
                &key,
                v1::GetMissionRequest {
                    mission_id: second.mission_id.clone(),
                },
            ))
            .await
            .expect("get")
            .into_inner();
        if st == v1::MissionState::Running as i32 && s2.state != v1::MissionState::Queued as i32 {
            second_active_while_first_ran = true;
        }
    }
    assert!(
        !second_active_while_first_ran,
        "the second mission waited for the first"
    );
    let done = client
        .get_mission(authed(
            &key,
            v1::GetMissionRequest {
                mission_id: first.mission_id.clone(),
            },
        ))
        .await
        .expect("get")
        .into_inner();
    assert!(
        [
            v1::MissionState::Succeeded as i32,
            v1::MissionState::Failed as i32
        ]
        .contains(&done.state),
        "terminal: {done:?}"
    );
    eprintln!("grpc mission outcome: {done:?}");
    assert_eq!(seen.last(), Some(&done.state));
    assert!(
        done.actions_used >= 20 && done.actions_used <= 60,
        "{}",
        done.actions_used
    );
    // The second one runs next.
    let key2 = key.clone();
    let m2 = h.wait_for(&key2, &second.mission_id, 300, terminal).await;
    assert!(m2["actions_used"].as_u64().expect("n") >= 1);
    assert_eq!(
        robot.now().executed,
        u64::from(done.actions_used) + m2["actions_used"].as_u64().expect("n")
    );
    let robots = client
        .list_robots(authed(&key, v1::ListRobotsRequest {}))
        .await
        .expect("robots")
        .into_inner();
    assert_eq!(robots.robots.len(), 1);
    assert_eq!(
        robots.robots[0].connection,
        v1::ConnectionState::Online as i32
    );
    let list = client
        .list_missions(authed(
            &key,
            v1::ListMissionsRequest {
                robot_id: "r1".into(),
                state: 0,
                page_size: 1,
                page_token: String::new(),
            },
        ))
        .await
        .expect("list")
        .into_inner();
    assert_eq!(list.missions.len(), 1);
    assert_eq!(
        list.missions[0].mission_id, second.mission_id,
        "newest first"
    );
    let page2 = client
        .list_missions(authed(
            &key,
            v1::ListMissionsRequest {
                robot_id: String::new(),
                state: 0,
                page_size: 1,
                page_token: list.next_page_token.clone(),
            },
        ))
        .await
        .expect("list")
        .into_inner();
    assert_eq!(page2.missions[0].mission_id, first.mission_id);
    assert!(page2.next_page_token.is_empty());
    robot.stop().await;
    h.finish().await;
}

/// The link drops after 25 actions and comes back within the grace period: the
/// mission pauses, resumes and ends in a terminal state of the agent's own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn disconnect_within_grace_pauses_then_resumes_and_completes() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        cfg_with_grace(8000),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let robot = h.robot(&id, &cred, "2", |o| {
        o.disconnect_after = vec![25];
        o.reconnect_delay = Duration::from_millis(800);
        o.drop_every = 17;
    });
    h.wait_robot(&key, "r1", "ONLINE").await;
    let instruction = wait_instruction(&robot).await;
    let r = h.submit(&key, serde_json::json!({"robot": "r1", "instruction": instruction, "parameters": quick_params(80)}), None).await;
    let mid = r.json::<serde_json::Value>().await.expect("json")["id"]
        .as_str()
        .expect("id")
        .to_string();
    let m = h.wait_for(&key, &mid, 300, terminal).await;
    assert!(
        matches!(m["state"].as_str(), Some("succeeded" | "failed")),
        "{m}"
    );
    if m["state"] == "failed" {
        assert!(
            m["failure_reason"]
                .as_str()
                .expect("r")
                .starts_with("the agent did not reach the goal"),
            "{m}"
        );
    }
    let s = robot.now();
    assert!(s.connections >= 2, "the robot reconnected: {s:?}");
    assert!(
        s.frames_dropped >= 1,
        "frames were dropped and recovered: {s:?}"
    );
    assert_eq!(
        s.executed,
        m["actions_used"].as_u64().expect("n"),
        "no action executed twice or lost"
    );
    let events: Vec<navi_missions::store::MissionEvent> = h
        .store
        .events(
            h.store
                .mission_any(mid.parse().expect("uuid"))
                .await
                .expect("m")
                .expect("m")
                .0,
            mid.parse().expect("uuid"),
            0,
        )
        .await
        .expect("events");
    let paused = events
        .iter()
        .position(|e| e.state == navi_missions::store::MissionState::Paused)
        .expect("a paused event");
    assert!(
        events[paused..]
            .iter()
            .any(|e| e.message.contains("resumed")),
        "resumed after the pause: {events:?}"
    );
    // Back online, the robot turned once in place and the six views were associated
    // with the mission's anchor graph (the first scan made at least one anchor).
    assert!(
        events[paused..].iter().any(|e| e
            .message
            .starts_with("relocalised after the reconnection by place association: ")),
        "relocalised: {events:?}"
    );
    robot.stop().await;
    h.finish().await;
}

/// The link drops and stays away longer than the grace period: the mission fails
/// with the reason.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn disconnect_beyond_grace_fails_with_the_reason() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        cfg_with_grace(1000),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let robot = h.robot(&id, &cred, "0", |o| {
        o.disconnect_after = vec![10];
        o.reconnect_delay = Duration::from_secs(4);
    });
    h.wait_robot(&key, "r1", "ONLINE").await;
    let r = h.submit(&key, serde_json::json!({"robot": "r1", "instruction": "go to the kitchen", "parameters": quick_params(200)}), None).await;
    let mid = r.json::<serde_json::Value>().await.expect("json")["id"]
        .as_str()
        .expect("id")
        .to_string();
    let m = h.wait_for(&key, &mid, 120, terminal).await;
    assert_eq!(m["state"], "failed", "{m}");
    let reason = m["failure_reason"].as_str().expect("reason");
    assert!(
        reason.contains("robot link lost") && reason.contains("grace period"),
        "{reason}"
    );
    // The robot executed 10 actions before it dropped the link; the 10th frame may be
    // lost with the link, so the mission confirmed 9 or 10, never more.
    assert_eq!(robot.now().executed, 10);
    let used = m["actions_used"].as_u64().expect("n");
    assert!((9..=10).contains(&used), "{used}");
    robot.stop().await;
    h.finish().await;
}

/// Cancel while the robot is moving: the mission is cancelled, the robot got the
/// cancel instant action and executed at most the one action in flight afterwards.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_mid_segment_stops_the_robot_within_one_step() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        cfg_with_grace(5000),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let robot = h.robot(&id, &cred, "0", |o| o.delay = Duration::from_millis(40));
    h.wait_robot(&key, "r1", "ONLINE").await;
    let r = h.submit(&key, serde_json::json!({"robot": "r1", "instruction": "walk down the hall to the bedroom", "parameters": quick_params(400)}), None).await;
    let mid = r.json::<serde_json::Value>().await.expect("json")["id"]
        .as_str()
        .expect("id")
        .to_string();
    h.wait_for(&key, &mid, 120, |m| m["state"] == "running")
        .await;
    // Past the first scan (20 turns), in a motion segment or the next scan.
    robot.wait_executed(30, 120).await;
    let c = h
        .client
        .post(h.url(&format!("/v1/missions/{mid}/cancel")))
        .bearer_auth(&key)
        .send()
        .await
        .expect("cancel");
    assert_eq!(c.status(), 200);
    let at_cancel = robot.now().executed;
    let m = h.wait_for(&key, &mid, 30, terminal).await;
    assert_eq!(m["state"], "cancelled", "{m}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let s = robot.now();
    assert!(
        s.executed <= at_cancel + 1,
        "robot executed {} after {at_cancel} at the cancel",
        s.executed
    );
    assert_eq!(s.cancels, 1, "the robot got the cancel instant action");
    // Cancelling again changes nothing.
    let again: serde_json::Value = h
        .client
        .post(h.url(&format!("/v1/missions/{mid}/cancel")))
        .bearer_auth(&key)
        .send()
        .await
        .expect("cancel")
        .json()
        .await
        .expect("json");
    assert_eq!(again["state"], "cancelled");
    robot.stop().await;
    h.finish().await;
}

/// Episode 0 of the built-in val_unseen split is one the agent completes over the
/// robot link at 15 degree turns (found by running episodes 0-4 as missions with the
/// loop of issue 16: 0, 1 and 2 commit their terminal sub-goal and stop, 3 spends its
/// 500 actions; 4 was not run again). The mission succeeds exactly then, and
/// the robot's STOP was its last action. The evaluator (test side only) is asked how
/// close the stop was, and the figure printed; the mission does not depend on it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_the_agent_completes_succeeds() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        cfg_with_grace(5000),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let robot = h.robot(&id, &cred, "0", |_| {});
    h.wait_robot(&key, "r1", "ONLINE").await;
    let instruction = wait_instruction(&robot).await;
    let params = serde_json::json!({"backbone": "emulator", "max_actions": 500});
    let r = h
        .submit(
            &key,
            serde_json::json!({"robot": "r1", "instruction": instruction, "parameters": params}),
            None,
        )
        .await;
    let mid = r.json::<serde_json::Value>().await.expect("json")["id"]
        .as_str()
        .expect("id")
        .to_string();
    let m = h.wait_for(&key, &mid, 600, terminal).await;
    let used = m["actions_used"].as_u64().expect("n");
    let session = robot.now().session_id;
    let mut eval = h.cluster.as_ref().expect("cluster").eval.clone();
    let metrics = eval
        .episode_metrics(v1::EpisodeMetricsRequest {
            session_id: session,
        })
        .await
        .expect("metrics")
        .into_inner();
    eprintln!(
        "completed mission: {m}; evaluator: success {} distance {:.2} m",
        metrics.success, metrics.distance_to_goal_m
    );
    assert_eq!(m["state"], "succeeded", "{m}");
    assert!(used < 500, "stopped before the budget: {used}");
    assert_eq!(robot.now().executed, used);
    assert_eq!(
        u64::from(metrics.steps),
        used,
        "the simulator saw exactly the mission's actions"
    );
    robot.stop().await;
    h.finish().await;
}

/// The operator pauses a running mission: the robot gets PAUSE and no further order
/// (at most the one in flight), resume goes on to a terminal state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pause_holds_the_robot_and_resume_goes_on() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        cfg_with_grace(5000),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let robot = h.robot(&id, &cred, "0", |o| o.delay = Duration::from_millis(30));
    h.wait_robot(&key, "r1", "ONLINE").await;
    let r = h
        .submit(&key, serde_json::json!({"robot": "r1", "instruction": "walk to the kitchen", "parameters": quick_params(60)}), None)
        .await;
    let mid = r.json::<serde_json::Value>().await.expect("json")["id"]
        .as_str()
        .expect("id")
        .to_string();
    // Resuming a mission that is not paused is a conflict.
    h.wait_for(&key, &mid, 120, |m| m["state"] == "running")
        .await;
    let c = h
        .client
        .post(h.url(&format!("/v1/missions/{mid}/resume")))
        .bearer_auth(&key)
        .send()
        .await
        .expect("resume");
    assert_eq!(c.status(), 409);
    robot.wait_executed(10, 120).await;
    let p = h
        .client
        .post(h.url(&format!("/v1/missions/{mid}/pause")))
        .bearer_auth(&key)
        .send()
        .await
        .expect("pause");
    assert_eq!(p.status(), 200);
    assert_eq!(
        p.json::<serde_json::Value>().await.expect("json")["state"],
        "paused"
    );
    let at_pause = robot.now().executed;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let held = robot.now();
    assert!(
        held.executed <= at_pause + 1,
        "held: {} after {at_pause}",
        held.executed
    );
    assert_eq!(held.pauses, 1);
    assert_eq!(h.mission(&key, &mid).await["state"], "paused");
    let r = h
        .client
        .post(h.url(&format!("/v1/missions/{mid}/resume")))
        .bearer_auth(&key)
        .send()
        .await
        .expect("resume");
    assert_eq!(r.status(), 200);
    let m = h.wait_for(&key, &mid, 300, terminal).await;
    assert!(
        matches!(m["state"].as_str(), Some("succeeded" | "failed")),
        "{m}"
    );
    let s = robot.now();
    assert_eq!(s.resumes, 1);
    assert!(s.executed > held.executed, "it went on after the resume");
    assert_eq!(s.executed, m["actions_used"].as_u64().expect("n"));
    robot.stop().await;
    h.finish().await;
}
