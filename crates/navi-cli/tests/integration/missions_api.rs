//! The missions API without a moving robot: idempotent submission, tenant
//! isolation on every endpoint (404, nothing changed), problem details for bad input
//! (REST) and proper statuses (gRPC, robot link), rate limits, the OpenAPI document,
//! and missions surviving a restart of the service.

use crate::missions_common;

use missions_common::*;
use navi_missions::MissionsConfig;
use navi_proto::v1;
use std::time::Duration;

async fn problem(r: reqwest::Response, status: u16) -> serde_json::Value {
    assert_eq!(r.status().as_u16(), status);
    assert_eq!(
        r.headers()["content-type"].to_str().expect("ct"),
        "application/problem+json"
    );
    let v: serde_json::Value = r.json().await.expect("problem json");
    assert_eq!(v["status"], status);
    assert!(v["type"].as_str().is_some_and(|t| !t.is_empty()));
    assert!(v["title"].as_str().is_some_and(|t| !t.is_empty()));
    assert!(v["detail"].as_str().is_some_and(|t| !t.is_empty()));
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_idempotency_key_twice_makes_one_mission() {
    let h = start(fresh_db().await, None, MissionsConfig::default()).await;
    let key = h.tenant("acme").await;
    h.register_robot(&key, "r1").await;
    let body = serde_json::json!({"robot": "r1", "instruction": "go to the kitchen"});
    let a = h.submit(&key, body.clone(), Some("order-17")).await;
    assert_eq!(a.status(), 201);
    let a: serde_json::Value = a.json().await.expect("json");
    let b = h.submit(&key, body.clone(), Some("order-17")).await;
    assert_eq!(b.status(), 200, "a replay answers with the first mission");
    let b: serde_json::Value = b.json().await.expect("json");
    assert_eq!(a["id"], b["id"]);
    let c: serde_json::Value = h
        .submit(&key, body.clone(), Some("order-18"))
        .await
        .json()
        .await
        .expect("json");
    assert_ne!(a["id"], c["id"]);
    let list: serde_json::Value = h
        .client
        .get(h.url("/v1/missions"))
        .bearer_auth(&key)
        .send()
        .await
        .expect("list")
        .json()
        .await
        .expect("json");
    assert_eq!(list["missions"].as_array().expect("missions").len(), 2);
    // A robot offline keeps its missions queued.
    assert_eq!(
        h.mission(&key, a["id"].as_str().expect("id")).await["state"],
        "queued"
    );
    let audit: i64 =
        sqlx::query_scalar("SELECT count(*) FROM audit_log WHERE action = 'mission.submit'")
            .fetch_one(h.store.pool())
            .await
            .expect("audit");
    assert_eq!(audit, 2, "one audit row per mission created");
    h.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_tenants_missions_and_robots_are_not_found_and_unchanged() {
    let h = start(fresh_db().await, None, MissionsConfig::default()).await;
    let a = h.tenant("tenant-a").await;
    let b = h.tenant("tenant-b").await;
    h.register_robot(&a, "shared-name").await;
    let m: serde_json::Value = h
        .submit(
            &a,
            serde_json::json!({"robot": "shared-name", "instruction": "go to the kitchen"}),
            Some("k1"),
        )
        .await
        .json()
        .await
        .expect("json");
    let mid = m["id"].as_str().expect("id").to_string();
    let unknown = uuid::Uuid::new_v4().to_string();
    for path in [
        format!("/v1/missions/{mid}"),
        format!("/v1/missions/{mid}/events"),
        format!("/v1/missions/{mid}/graph"),
    ] {
        let r = h
            .client
            .get(h.url(&path))
            .bearer_auth(&b)
            .send()
            .await
            .expect("get");
        let p_b = problem(r, 404).await;
        // Exactly what a mission that does not exist looks like (modulo the id).
        let r = h
            .client
            .get(h.url(&path.replace(&mid, &unknown)))
            .bearer_auth(&b)
            .send()
            .await
            .expect("get");
        let p_u = problem(r, 404).await;
        assert_eq!(
            p_b["detail"].as_str().expect("d").replace(&mid, "X"),
            p_u["detail"].as_str().expect("d").replace(&unknown, "X")
        );
    }
    problem(
        h.client
            .post(h.url(&format!("/v1/missions/{mid}/cancel")))
            .bearer_auth(&b)
            .send()
            .await
            .expect("cancel"),
        404,
    )
    .await;
    problem(
        h.submit(
            &b,
            serde_json::json!({"robot": "shared-name", "instruction": "x"}),
            None,
        )
        .await,
        404,
    )
    .await;
    let list: serde_json::Value = h
        .client
        .get(h.url("/v1/missions"))
        .bearer_auth(&b)
        .send()
        .await
        .expect("list")
        .json()
        .await
        .expect("json");
    assert_eq!(list["missions"].as_array().expect("m").len(), 0);
    problem(
        h.client
            .get(h.url("/v1/missions?robot=shared-name"))
            .bearer_auth(&b)
            .send()
            .await
            .expect("list"),
        404,
    )
    .await;
    let robots: serde_json::Value = h
        .client
        .get(h.url("/v1/robots"))
        .bearer_auth(&b)
        .send()
        .await
        .expect("robots")
        .json()
        .await
        .expect("json");
    assert_eq!(robots["robots"].as_array().expect("r").len(), 0);
    // Same idempotency key in tenant B makes B's own mission? B has no robot: 404, and A's mission is untouched.
    problem(
        h.submit(
            &b,
            serde_json::json!({"robot": "shared-name", "instruction": "x"}),
            Some("k1"),
        )
        .await,
        404,
    )
    .await;
    // B may register a robot of the same name; it is B's own.
    h.register_robot(&b, "shared-name").await;
    let mb: serde_json::Value = h
        .submit(
            &b,
            serde_json::json!({"robot": "shared-name", "instruction": "y"}),
            Some("k1"),
        )
        .await
        .json()
        .await
        .expect("json");
    assert_ne!(mb["id"], m["id"], "idempotency keys are per tenant");
    // Revoking: B cannot revoke A's key.
    let a_key_id = navi_missions::auth::parse_key(&a)
        .expect("key")
        .0
        .to_string();
    problem(
        h.client
            .post(h.url(&format!("/v1/keys/{a_key_id}/revoke")))
            .bearer_auth(&b)
            .send()
            .await
            .expect("revoke"),
        404,
    )
    .await;
    // gRPC: NOT_FOUND as well.
    let ch = navi_service::runner::endpoint(&format!("http://{}", h.grpc))
        .expect("ep")
        .connect()
        .await
        .expect("connect");
    let mut client = v1::missions_client::MissionsClient::new(ch);
    let e = client
        .get_mission(authed(
            &b,
            v1::GetMissionRequest {
                mission_id: mid.clone(),
            },
        ))
        .await
        .expect_err("b");
    assert_eq!(e.code(), tonic::Code::NotFound);
    let e = client
        .cancel_mission(authed(
            &b,
            v1::CancelMissionRequest {
                mission_id: mid.clone(),
            },
        ))
        .await
        .expect_err("b");
    assert_eq!(e.code(), tonic::Code::NotFound);
    let e = match client
        .watch_mission(authed(
            &b,
            v1::GetMissionRequest {
                mission_id: mid.clone(),
            },
        ))
        .await
    {
        Ok(_) => panic!("tenant B watched tenant A's mission"),
        Err(e) => e,
    };
    assert_eq!(e.code(), tonic::Code::NotFound);
    let l = client
        .list_missions(authed(&b, v1::ListMissionsRequest::default()))
        .await
        .expect("list")
        .into_inner();
    assert!(l.missions.iter().all(|x| x.mission_id != mid));
    // Nothing changed for A.
    let after = h.mission(&a, &mid).await;
    assert_eq!(after["state"], "queued");
    assert_eq!(after["updated_at"], m["updated_at"]);
    let revoked: i64 =
        sqlx::query_scalar("SELECT count(*) FROM api_keys WHERE revoked_at IS NOT NULL")
            .fetch_one(h.store.pool())
            .await
            .expect("q");
    assert_eq!(revoked, 0);
    h.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_problem_details_and_keys_are_enforced() {
    let cfg = MissionsConfig {
        rate_per_s: 0.5,
        rate_burst: 40,
        ..Default::default()
    };
    let h = start(fresh_db().await, None, cfg).await;
    let key = h.tenant("acme").await;
    let (_, robot_credential) = h.register_robot(&key, "r1").await;
    let post = |body: &'static str| {
        h.client
            .post(h.url("/v1/missions"))
            .bearer_auth(&key)
            .header("content-type", "application/json")
            .body(body)
            .send()
    };
    let p = problem(
        post("{\"robot\": \"r1\", \"instruction\": ")
            .await
            .expect("post"),
        400,
    )
    .await;
    assert!(p["detail"].as_str().expect("d").contains("malformed JSON"));
    problem(
        post("{\"robot\": \"r1\", \"instruction\": \"x\", \"colour\": 1}")
            .await
            .expect("post"),
        400,
    )
    .await;
    problem(
        post("{\"robot\": \"r1\", \"instruction\": \"\"}")
            .await
            .expect("post"),
        400,
    )
    .await;
    problem(
        post("{\"robot\": \"r1\", \"instruction\": \"x\", \"parameters\": {\"max_actions\": 0}}")
            .await
            .expect("post"),
        400,
    )
    .await;
    let big = format!(
        "{{\"robot\": \"r1\", \"instruction\": \"{}\"}}",
        "a".repeat(200_000)
    );
    problem(
        h.client
            .post(h.url("/v1/missions"))
            .bearer_auth(&key)
            .header("content-type", "application/json")
            .body(big)
            .send()
            .await
            .expect("post"),
        413,
    )
    .await;
    problem(
        h.client
            .post(h.url("/v1/missions"))
            .bearer_auth(&key)
            .header("content-type", "text/plain")
            .body("{}")
            .send()
            .await
            .expect("post"),
        400,
    )
    .await;
    problem(
        h.client
            .get(h.url("/v1/missions?state=flying"))
            .bearer_auth(&key)
            .send()
            .await
            .expect("get"),
        400,
    )
    .await;
    problem(
        h.client
            .get(h.url("/v1/missions?page_size=1000"))
            .bearer_auth(&key)
            .send()
            .await
            .expect("get"),
        400,
    )
    .await;
    problem(
        h.client
            .get(h.url("/v1/missions/not-a-uuid"))
            .bearer_auth(&key)
            .send()
            .await
            .expect("get"),
        404,
    )
    .await;
    problem(
        h.client
            .get(h.url("/v1/nowhere"))
            .bearer_auth(&key)
            .send()
            .await
            .expect("get"),
        404,
    )
    .await;
    problem(
        h.client
            .delete(h.url("/v1/missions"))
            .bearer_auth(&key)
            .send()
            .await
            .expect("delete"),
        405,
    )
    .await;
    // Keys: missing, malformed, wrong secret, a robot's credential, revoked, lacking scope.
    problem(
        h.client
            .get(h.url("/v1/missions"))
            .bearer_auth(&robot_credential)
            .send()
            .await
            .expect("get"),
        401,
    )
    .await;
    problem(
        h.client
            .get(h.url("/v1/missions"))
            .send()
            .await
            .expect("get"),
        401,
    )
    .await;
    problem(
        h.client
            .get(h.url("/v1/missions"))
            .bearer_auth("navi_nope")
            .send()
            .await
            .expect("get"),
        401,
    )
    .await;
    let (kid, _) = navi_missions::auth::parse_key(&key).expect("parse");
    let forged = format!("navi_{kid}_{}", "0".repeat(64));
    problem(
        h.client
            .get(h.url("/v1/missions"))
            .bearer_auth(&forged)
            .send()
            .await
            .expect("get"),
        401,
    )
    .await;
    let ro: serde_json::Value = h
        .client
        .post(h.url("/v1/keys"))
        .bearer_auth(&key)
        .json(&serde_json::json!({"scopes": ["missions:read"], "label": "viewer"}))
        .send()
        .await
        .expect("key")
        .json()
        .await
        .expect("json");
    let ro_key = ro["key"].as_str().expect("key").to_string();
    assert_eq!(
        h.client
            .get(h.url("/v1/missions"))
            .bearer_auth(&ro_key)
            .send()
            .await
            .expect("get")
            .status(),
        200
    );
    problem(
        h.submit(
            &ro_key,
            serde_json::json!({"robot": "r1", "instruction": "x"}),
            None,
        )
        .await,
        403,
    )
    .await;
    let stored: String = sqlx::query_scalar("SELECT secret_hash FROM api_keys WHERE key_id = $1")
        .bind(ro["key_id"].as_str().expect("id"))
        .fetch_one(h.store.pool())
        .await
        .expect("hash");
    assert!(
        stored.starts_with("argon2id$")
            && !stored.contains(ro_key.rsplit('_').next().expect("secret")),
        "only a hash is stored"
    );
    let r = h
        .client
        .post(h.url(&format!(
            "/v1/keys/{}/revoke",
            ro["key_id"].as_str().expect("id")
        )))
        .bearer_auth(&key)
        .send()
        .await
        .expect("revoke");
    assert_eq!(r.status(), 204);
    problem(
        h.client
            .get(h.url("/v1/missions"))
            .bearer_auth(&ro_key)
            .send()
            .await
            .expect("get"),
        401,
    )
    .await;
    // Rate limit: the burst of 40 is spent by now or within a few more calls.
    let mut limited = None;
    for _ in 0..60 {
        let r = h
            .client
            .get(h.url("/v1/robots"))
            .bearer_auth(&key)
            .send()
            .await
            .expect("get");
        if r.status() == 429 {
            assert!(r.headers().contains_key("retry-after"));
            limited = Some(problem(r, 429).await);
            break;
        }
    }
    assert!(limited.is_some(), "the key was rate limited");
    h.finish().await;
}

/// A raw robot client on the link: bad credential, bad first message, oversized and
/// mis-sized frames, acks of actions never sent each end the stream with a status.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_robot_link_refuses_bad_credentials_and_bad_frames() {
    let mut cfg = MissionsConfig::default();
    cfg.link.heartbeat_timeout = Duration::from_secs(1);
    cfg.link.heartbeat_interval = Duration::from_millis(200);
    let h = start(fresh_db().await, None, cfg).await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let ch = navi_service::runner::endpoint(&format!("http://{}", h.grpc))
        .expect("ep")
        .connect()
        .await
        .expect("connect");
    let mut link =
        v1::robot_link_client::RobotLinkClient::new(ch).max_encoding_message_size(64 << 20);
    use v1::robot_message::Msg;
    let hello = |c: &str| v1::RobotMessage {
        seq: 1,
        msg: Some(Msg::Hello(v1::RobotHello {
            robot_id: id.clone(),
            credential: c.into(),
        })),
    };
    let fs = v1::RobotMessage {
        seq: 2,
        msg: Some(Msg::Factsheet(v1::Factsheet {
            hfov_deg: 90.0,
            image_width: 64,
            image_height: 48,
            forward_step_m: 0.25,
            turn_step_deg: 15.0,
            camera_height_m: 1.25,
        })),
    };
    let jpeg = |w: u32, h: u32, extra: usize| {
        let raw = v1::Image {
            encoding: v1::ImageEncoding::RawRgb8 as i32,
            width: w,
            height: h,
            data: vec![90; (w * h * 3) as usize],
        };
        let mut j = navi_orchestrator::jpeg::image_of_jpeg(
            &navi_orchestrator::jpeg::jpeg_of(&raw).expect("jpeg"),
        );
        j.data.extend(std::iter::repeat_n(0u8, extra));
        j
    };
    let frame = |seq: u64, img: v1::Image| v1::RobotMessage {
        seq,
        msg: Some(Msg::Frame(v1::RobotFrame {
            rgb: Some(img),
            after_action_seq: 0,
        })),
    };
    async fn open(
        link: &mut v1::robot_link_client::RobotLinkClient<tonic::transport::Channel>,
        msgs: Vec<v1::RobotMessage>,
    ) -> tonic::Status {
        let (tx, rx) = tokio::sync::mpsc::channel(8);
        for m in msgs {
            tx.send(m).await.expect("queue");
        }
        let r = link
            .open(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await;
        let mut s = match r {
            Err(e) => return e,
            Ok(s) => s.into_inner(),
        };
        loop {
            match tokio::time::timeout(Duration::from_secs(10), s.message())
                .await
                .expect("the server ends the stream")
            {
                Ok(Some(_)) => continue,
                Ok(None) => panic!("stream ended without a status"),
                Err(e) => {
                    drop(tx);
                    return e;
                }
            }
        }
    }
    assert_eq!(
        open(&mut link, vec![hello("navirobot_wrong"), fs.clone()])
            .await
            .code(),
        tonic::Code::Unauthenticated
    );
    assert_eq!(
        open(&mut link, vec![fs.clone()]).await.code(),
        tonic::Code::InvalidArgument
    );
    let e = open(
        &mut link,
        vec![hello(&cred), fs.clone(), frame(3, jpeg(64, 48, 5 << 20))],
    )
    .await;
    assert_eq!(e.code(), tonic::Code::OutOfRange, "{e:?}");
    assert!(e.message().contains("exceed"), "{e:?}");
    let e = open(
        &mut link,
        vec![hello(&cred), fs.clone(), frame(3, jpeg(32, 24, 0))],
    )
    .await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("factsheet"), "{e:?}");
    let ack = v1::RobotMessage {
        seq: 4,
        msg: Some(Msg::Ack(v1::ActionAck {
            action_seq: 99,
            executed: true,
            detail: String::new(),
        })),
    };
    let e = open(
        &mut link,
        vec![hello(&cred), fs.clone(), frame(3, jpeg(64, 48, 0)), ack],
    )
    .await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("never sent"), "{e:?}");
    // A duplicate message seq is dropped, not fatal: the link stays up (heartbeats flow).
    let dup = frame(3, jpeg(64, 48, 0));
    let (tx, rx) = tokio::sync::mpsc::channel(8);
    for m in [hello(&cred), fs.clone(), frame(3, jpeg(64, 48, 0)), dup] {
        tx.send(m).await.expect("q");
    }
    let mut s = link
        .open(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .expect("open")
        .into_inner();
    let first = s.message().await.expect("msg").expect("welcome");
    assert!(matches!(
        first.msg,
        Some(v1::server_message::Msg::Welcome(_))
    ));
    h.wait_robot(&key, "r1", "ONLINE").await;
    // Silent past the heartbeat timeout: CONNECTIONBROKEN.
    h.wait_robot(&key, "r1", "CONNECTIONBROKEN").await;
    // An operator key is no robot credential.
    assert_eq!(
        open(&mut link, vec![hello(&key), fs.clone()]).await.code(),
        tonic::Code::Unauthenticated
    );
    drop(tx);
    drop(s);
    h.finish().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_lists_every_route_and_validates() {
    let h = start(fresh_db().await, None, MissionsConfig::default()).await;
    let doc: serde_json::Value = h
        .client
        .get(h.url("/openapi.json"))
        .send()
        .await
        .expect("get")
        .json()
        .await
        .expect("json");
    let paths = doc["paths"].as_object().expect("paths");
    let mut listed = 0;
    for r in navi_missions::rest::ROUTES {
        let op = &paths[r.path][r.method];
        assert_eq!(op["operationId"], r.operation_id, "{} {}", r.method, r.path);
        listed += 1;
        // The route is served: without a key it is a 401 problem or the document,
        // never the router's 404/405 fallback.
        let url = h.url(&r.path.replace("{id}", &uuid::Uuid::new_v4().to_string()));
        let resp = match r.method {
            "get" => h.client.get(&url).send().await,
            _ => h.client.post(&url).send().await,
        }
        .expect("call");
        let expected = if r.authenticated { 401 } else { 200 };
        assert_eq!(resp.status().as_u16(), expected, "{} {}", r.method, r.path);
    }
    let ops: usize = paths
        .values()
        .map(|p| p.as_object().expect("ops").len())
        .sum();
    assert_eq!(ops, listed, "the document has no route the table lacks");
    for required in [
        "/v1/missions",
        "/v1/missions/{id}",
        "/v1/missions/{id}/cancel",
        "/v1/missions/{id}/events",
        "/v1/missions/{id}/graph",
        "/v1/robots",
    ] {
        assert!(paths.contains_key(required), "{required}");
    }
    let file = std::env::temp_dir().join(format!(
        "navi-openapi-{}.json",
        uuid::Uuid::new_v4().simple()
    ));
    std::fs::write(&file, doc.to_string()).expect("write");
    let out = std::process::Command::new("python3")
        .args(["-m", "openapi_spec_validator"])
        .arg(&file)
        .output()
        .expect("python3 (tools/dev.sh setup installs openapi-spec-validator)");
    let _ = std::fs::remove_file(&file);
    assert!(
        out.status.success(),
        "openapi-spec-validator: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // A broken document fails the same validator (the check can fail).
    let mut broken = doc.clone();
    broken["paths"]["/v1/robots"]["get"]["responses"] = serde_json::json!("nope");
    let file = std::env::temp_dir().join(format!(
        "navi-openapi-bad-{}.json",
        uuid::Uuid::new_v4().simple()
    ));
    std::fs::write(&file, broken.to_string()).expect("write");
    let bad = std::process::Command::new("python3")
        .args(["-m", "openapi_spec_validator"])
        .arg(&file)
        .output()
        .expect("python3");
    let _ = std::fs::remove_file(&file);
    assert!(!bad.status.success());
    h.finish().await;
}

/// A queued mission survives a restart of the service: the new process serves it
/// from Postgres and runs it when the robot connects.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_queued_mission_survives_a_restart_and_runs() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        MissionsConfig::default(),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    // A retry repeats its request: the same key with another body is 422.
    let body = serde_json::json!({"robot": "r1", "instruction": "walk to the sofa and stop", "parameters": quick_params(40)});
    let m: serde_json::Value = h
        .submit(&key, body.clone(), Some("before-restart"))
        .await
        .json()
        .await
        .expect("json");
    let mid = m["id"].as_str().expect("id").to_string();
    let (db, cluster) = h.stop().await;
    let h = start(db, cluster, MissionsConfig::default()).await;
    assert_eq!(h.mission(&key, &mid).await["state"], "queued");
    let again: serde_json::Value = h
        .submit(&key, body, Some("before-restart"))
        .await
        .json()
        .await
        .expect("json");
    assert_eq!(again["id"], m["id"], "idempotency survives the restart");
    let robot = h.robot(&id, &cred, "3", |_| {});
    let done = h.wait_for(&key, &mid, 300, terminal).await;
    assert!(
        matches!(done["state"].as_str(), Some("succeeded" | "failed")),
        "{done}"
    );
    assert_eq!(
        robot.now().executed,
        done["actions_used"].as_u64().expect("n")
    );
    robot.stop().await;
    h.finish().await;
}

/// The service stops while a mission runs: the links end with UNAVAILABLE, the next
/// process queues the mission again, the robot reconnects by itself and the mission
/// runs to a terminal state from the robot's current place.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_mission_is_queued_again_after_a_restart_and_finishes() {
    let h = start(
        fresh_db().await,
        Some(start_cluster().await),
        MissionsConfig::default(),
    )
    .await;
    let key = h.tenant("acme").await;
    let (id, cred) = h.register_robot(&key, "r1").await;
    let grpc = h.grpc;
    let robot = h.robot(&id, &cred, "0", |o| {
        o.reconnect_delay = Duration::from_millis(300)
    });
    h.wait_robot(&key, "r1", "ONLINE").await;
    let m: serde_json::Value = h
        .submit(&key, serde_json::json!({"robot": "r1", "instruction": "walk to the sofa and stop", "parameters": quick_params(80)}), None)
        .await
        .json()
        .await
        .expect("json");
    let mid = m["id"].as_str().expect("id").to_string();
    robot.wait_executed(10, 120).await;
    let stopped = tokio::time::Instant::now();
    let (db, cluster) = h.stop().await;
    assert!(
        stopped.elapsed() < Duration::from_secs(5),
        "shutdown is not held by the robot link"
    );
    let before: String = sqlx::query_scalar("SELECT state FROM missions WHERE id = $1::uuid")
        .bind(&mid)
        .fetch_one(&db.pool)
        .await
        .expect("state");
    assert_eq!(
        before, "running",
        "an interrupted mission stays active in the store"
    );
    // The robot reconnects to the same address: start the next process there.
    let h = start_on(db, cluster, MissionsConfig::default(), grpc).await;
    let done = h.wait_for(&key, &mid, 300, terminal).await;
    assert!(
        matches!(done["state"].as_str(), Some("succeeded" | "failed")),
        "{done}"
    );
    let events = h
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
    assert!(
        events
            .iter()
            .any(|e| e.message.starts_with("orchestrator restarted")),
        "{events:?}"
    );
    assert!(robot.now().connections >= 2);
    robot.stop().await;
    h.finish().await;
}
