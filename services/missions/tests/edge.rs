//! The missions API at its edge, in-process on a fresh Postgres database: the REST
//! router and the gRPC service over the same `Api`, no agent cluster and no robot.
//! Input that Postgres cannot store, keys that try to grant more than they hold,
//! idempotency keys reused with another request, and the Authorization scheme's case.

use axum::body::Body;
use http::{Request, StatusCode};
use navi_missions::api::Api;
use navi_missions::store::MissionStore;
use navi_missions::{auth, dispatch, grpc, link, rest};
use navi_proto::v1;
use navi_proto::v1::missions_server::Missions;
use navi_store::{TestDatabase, test_admin_url};
use std::sync::Arc;
use tower::ServiceExt;

struct Edge {
    db: TestDatabase,
    api: Arc<Api>,
    router: axum::Router,
    /// A key of the tenant with every scope.
    key: String,
    _stop: tokio::sync::watch::Sender<bool>,
}

/// Agent services that are never called: lazily connected channels to a closed port.
fn idle_services() -> navi_orchestrator::Services {
    let ch = navi_service::runner::connect_lazy("http://127.0.0.1:9").expect("endpoint");
    navi_orchestrator::Services {
        reasoning: v1::reasoning_client::ReasoningClient::new(ch.clone()),
        localnav: v1::local_nav_client::LocalNavClient::new(ch.clone()),
        place: v1::place_client::PlaceClient::new(ch),
        perception: None,
        policy: Default::default(),
    }
}

async fn edge() -> Edge {
    let db = TestDatabase::create(&test_admin_url())
        .await
        .expect("test database");
    let store = MissionStore::new(db.pool.clone());
    let hub = link::Hub::new(store.clone(), link::LinkConfig::default());
    let dispatcher = dispatch::Dispatcher::new(
        store.clone(),
        hub.clone(),
        idle_services(),
        navi_missions::body::BodyConfig::default(),
    );
    let (stop, stopping) = tokio::sync::watch::channel(false);
    let api = Arc::new(Api {
        store: store.clone(),
        auth: auth::Authenticator::new(store.clone(), 1000.0, 1000),
        hub,
        dispatcher,
        stopping,
    });
    let (_, key) = auth::bootstrap_tenant(&store, "edge")
        .await
        .expect("tenant");
    Edge {
        router: rest::router(api.clone()),
        api,
        db,
        key,
        _stop: stop,
    }
}

impl Edge {
    async fn call(
        &self,
        method: &str,
        path: &str,
        auth: &str,
        headers: &[(&str, &str)],
        body: serde_json::Value,
    ) -> (StatusCode, serde_json::Value) {
        let mut req = Request::builder()
            .method(method)
            .uri(path)
            .header("authorization", auth)
            .header("content-type", "application/json");
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        let req = req.body(Body::from(body.to_string())).expect("request");
        let resp = self.router.clone().oneshot(req).await.expect("response");
        let status = resp.status();
        let bytes = axum::body::to_bytes(resp.into_body(), 1 << 20)
            .await
            .expect("body");
        let v = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
        (status, v)
    }

    async fn post(
        &self,
        path: &str,
        key: &str,
        body: serde_json::Value,
    ) -> (StatusCode, serde_json::Value) {
        self.call("POST", path, &format!("Bearer {key}"), &[], body)
            .await
    }

    async fn robot(&self, name: &str) {
        let (s, v) = self
            .post("/v1/robots", &self.key, serde_json::json!({ "name": name }))
            .await;
        assert_eq!(s, StatusCode::CREATED, "register {name}: {v}");
    }

    async fn finish(self) {
        self.db.drop_database().await.expect("drop test database");
    }
}

fn detail(v: &serde_json::Value) -> &str {
    v["detail"].as_str().unwrap_or_default()
}

/// Issue 18: a NUL byte in an instruction, robot name or key label was a 500 (Postgres
/// refuses 0x00); control characters are refused at the edge with the field named, a
/// whitespace-only robot name is refused, and newline and tab stay allowed in an
/// instruction.
#[tokio::test]
async fn nul_and_control_characters_are_400_naming_the_field() {
    let e = edge().await;
    e.robot("r1").await;
    let cases = [
        (
            "/v1/robots",
            serde_json::json!({ "name": "r\u{0}2" }),
            "name",
        ),
        (
            "/v1/robots",
            serde_json::json!({ "name": "r\u{1b}[2J" }),
            "name",
        ),
        ("/v1/robots", serde_json::json!({ "name": "   " }), "name"),
        (
            "/v1/missions",
            serde_json::json!({ "robot": "r1", "instruction": "go\u{0} to the door" }),
            "instruction",
        ),
        (
            "/v1/missions",
            serde_json::json!({ "robot": "r\u{0}1", "instruction": "go" }),
            "robot",
        ),
        (
            "/v1/keys",
            serde_json::json!({ "scopes": ["missions:read"], "label": "a\u{0}b" }),
            "label",
        ),
    ];
    for (path, body, field) in cases {
        let (s, v) = e.post(path, &e.key, body.clone()).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{path} {body}: {v}");
        assert!(detail(&v).starts_with(field), "{path} {body}: {v}");
    }
    let (s, v) = e
        .post(
            "/v1/missions",
            &e.key,
            serde_json::json!({ "robot": "r1", "instruction": "Go to the door.\n\tThen stop." }),
        )
        .await;
    assert_eq!(s, StatusCode::CREATED, "{v}");

    // gRPC SubmitMission answered INTERNAL for the same input.
    let svc = grpc::MissionsService { api: e.api.clone() };
    let mut req = tonic::Request::new(v1::SubmitMissionRequest {
        robot_id: "r1".into(),
        instruction: "go\u{0} to the door".into(),
        config: None,
        idempotency_key: String::new(),
        backbone: String::new(),
    });
    req.metadata_mut().insert(
        "authorization",
        format!("Bearer {}", e.key).parse().expect("metadata"),
    );
    let err = svc.submit_mission(req).await.expect_err("nul instruction");
    assert_eq!(err.code(), tonic::Code::InvalidArgument, "{err:?}");
    assert!(
        err.message().starts_with("instruction"),
        "{}",
        err.message()
    );
    e.finish().await;
}

/// Issue 18: a key with only `keys:admin` created a key with every scope.
#[tokio::test]
async fn a_key_grants_only_scopes_it_holds() {
    let e = edge().await;
    let (s, v) = e
        .post(
            "/v1/keys",
            &e.key,
            serde_json::json!({ "scopes": ["keys:admin"] }),
        )
        .await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let admin_only = v["key"].as_str().expect("key").to_string();
    let (s, v) = e
        .post(
            "/v1/keys",
            &admin_only,
            serde_json::json!({ "scopes": ["keys:admin", "missions:write"] }),
        )
        .await;
    assert_eq!(s, StatusCode::FORBIDDEN, "{v}");
    assert!(detail(&v).contains("missions:write"), "{v}");
    // What it holds it may grant.
    let (s, v) = e
        .post(
            "/v1/keys",
            &admin_only,
            serde_json::json!({ "scopes": ["keys:admin"] }),
        )
        .await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    // An unknown scope is still the request's fault, not a permission question.
    let (s, v) = e
        .post(
            "/v1/keys",
            &admin_only,
            serde_json::json!({ "scopes": ["root"] }),
        )
        .await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    e.finish().await;
}

/// Issue 18: an Idempotency-Key reused with a different body returned 200 with the
/// first mission and dropped the new instruction.
#[tokio::test]
async fn an_idempotency_key_reused_with_another_request_is_422() {
    let e = edge().await;
    e.robot("r1").await;
    e.robot("r2").await;
    let auth = format!("Bearer {}", e.key);
    let key = [("idempotency-key", "k-1")];
    let first = serde_json::json!({ "robot": "r1", "instruction": "go to the kitchen" });
    let (s, m) = e
        .call("POST", "/v1/missions", &auth, &key, first.clone())
        .await;
    assert_eq!(s, StatusCode::CREATED, "{m}");
    let (s, again) = e.call("POST", "/v1/missions", &auth, &key, first).await;
    assert_eq!(s, StatusCode::OK, "{again}");
    assert_eq!(again["id"], m["id"]);
    for other in [
        serde_json::json!({ "robot": "r1", "instruction": "go to the bedroom" }),
        serde_json::json!({ "robot": "r2", "instruction": "go to the kitchen" }),
        serde_json::json!({ "robot": "r1", "instruction": "go to the kitchen",
                            "parameters": { "hops": 0 } }),
    ] {
        let (s, v) = e
            .call("POST", "/v1/missions", &auth, &key, other.clone())
            .await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{other}: {v}");
        assert_eq!(v["code"], "idempotency_key_reused", "{v}");
    }
    let missions: i64 = sqlx::query_scalar("SELECT count(*) FROM missions")
        .fetch_one(&e.db.pool)
        .await
        .expect("count");
    assert_eq!(missions, 1);
    let doc = navi_missions::openapi::document();
    assert!(
        doc["paths"]["/v1/missions"]["post"]["responses"]["422"].is_object(),
        "422 documented"
    );
    e.finish().await;
}

/// Issue 18: `Authorization: bearer ...` was refused; the scheme is case-insensitive
/// (RFC 7235), the key itself is not.
#[tokio::test]
async fn the_bearer_scheme_is_case_insensitive() {
    let e = edge().await;
    for scheme in ["Bearer", "bearer", "BEARER"] {
        let (s, v) = e
            .call(
                "POST",
                "/v1/robots",
                &format!("{scheme} {}", e.key),
                &[],
                serde_json::json!({ "name": format!("robot-{scheme}") }),
            )
            .await;
        assert_eq!(s, StatusCode::CREATED, "{scheme}: {v}");
    }
    for bad in [
        format!("Basic {}", e.key),
        format!("Bearer{}", e.key),
        format!("Bearer {}", e.key.to_uppercase()),
    ] {
        let (s, v) = e
            .call(
                "POST",
                "/v1/robots",
                &bad,
                &[],
                serde_json::json!({ "name": "x" }),
            )
            .await;
        assert_eq!(s, StatusCode::UNAUTHORIZED, "{bad}: {v}");
    }
    e.finish().await;
}

/// Defect 11: the server agrees with its OpenAPI document. Lengths are characters
/// (JSON Schema's `maxLength`), not bytes; `hops: 1.0` is a JSON Schema integer; a
/// duplicate robot name is a documented 409; empty scopes and an empty
/// Idempotency-Key are refused by the document as by the server.
#[tokio::test]
async fn the_server_and_its_openapi_document_agree() {
    let e = edge().await;
    // 128 two-byte characters: 256 bytes, within maxLength 128.
    let long = "é".repeat(128);
    let (s, v) = e
        .post("/v1/robots", &e.key, serde_json::json!({ "name": long }))
        .await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let (s, v) = e
        .post(
            "/v1/robots",
            &e.key,
            serde_json::json!({ "name": "é".repeat(129) }),
        )
        .await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    let (s, v) = e
        .post("/v1/robots", &e.key, serde_json::json!({ "name": long }))
        .await;
    assert_eq!(s, StatusCode::CONFLICT, "{v}");
    let (s, v) = e
        .post(
            "/v1/missions",
            &e.key,
            serde_json::json!({ "robot": long, "instruction": "go", "parameters": { "hops": 1.0 } }),
        )
        .await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    let (s, v) = e
        .post(
            "/v1/missions",
            &e.key,
            serde_json::json!({ "robot": long, "instruction": "go", "parameters": { "hops": 1.5 } }),
        )
        .await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");

    let doc = navi_missions::openapi::document();
    let register = &doc["paths"]["/v1/robots"]["post"]["responses"];
    assert!(register.get("409").is_some(), "{register}");
    assert_eq!(
        doc["components"]["schemas"]["CreateKey"]["properties"]["scopes"]["minItems"],
        1
    );
    let params = doc["paths"]["/v1/missions"]["post"]["parameters"]
        .as_array()
        .expect("parameters");
    let idem = params
        .iter()
        .find(|p| p["name"] == "Idempotency-Key")
        .expect("Idempotency-Key");
    assert_eq!(idem["schema"]["minLength"], 1);
}
