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
    e.submit("r1", "Go to the door.\n\tThen stop.").await;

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

/// What the tenancy and scope matrices call with: a mission of the tenant (on robot
/// `alpha`), a revoked key of it, and a key of another tenant.
struct Matrix {
    mission: String,
    revoked: String,
    foreign: String,
}

impl Edge {
    /// Submits `instruction` to `robot` with the all-scope key: the mission's id.
    async fn submit(&self, robot: &str, instruction: &str) -> String {
        let (s, v) = self
            .post(
                "/v1/missions",
                &self.key,
                serde_json::json!({ "robot": robot, "instruction": instruction }),
            )
            .await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
        v["id"].as_str().expect("mission id").to_string()
    }

    /// A new key of the tenant holding `scopes`: (key id, key).
    async fn key_with(&self, scopes: Vec<&'static str>) -> (String, String) {
        let (s, v) = self
            .post(
                "/v1/keys",
                &self.key,
                serde_json::json!({ "scopes": scopes }),
            )
            .await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
        (
            v["key_id"].as_str().expect("key id").to_string(),
            v["key"].as_str().expect("key").to_string(),
        )
    }
}

async fn matrix(e: &Edge) -> Matrix {
    e.robot("alpha").await;
    let mission = e.submit("alpha", "go to the door").await;
    let (revoked_id, revoked) = e.key_with(auth::scope::ALL.to_vec()).await;
    let (s, v) = e
        .post(
            &format!("/v1/keys/{revoked_id}/revoke"),
            &e.key,
            serde_json::json!({}),
        )
        .await;
    assert_eq!(s, StatusCode::NO_CONTENT, "{v}");
    let (_, foreign) = auth::bootstrap_tenant(&e.api.store, "other")
        .await
        .expect("second tenant");
    Matrix {
        mission,
        revoked,
        foreign,
    }
}

/// A request body the route's schema accepts, for the tenancy and scope matrix: a new
/// request schema without a sample here fails the matrix, so no route goes untested.
fn sample_body(schema: &str, robot: &str) -> serde_json::Value {
    match schema {
        "SubmitMission" => serde_json::json!({ "robot": robot, "instruction": "go to the door" }),
        "RegisterRobot" => serde_json::json!({ "name": "matrix-robot" }),
        "CreateKey" => serde_json::json!({ "scopes": [auth::scope::READ] }),
        other => panic!("the matrix has no sample body for request schema {other}: add one"),
    }
}

/// Issue 18 item 4: every authenticated route of the route table (`rest::ROUTES`,
/// which also writes the OpenAPI document) x {no key, a revoked key, another
/// tenant's key, a key holding every scope but the route's}: 401, 401, 404 where the
/// route names one of the tenant's resources (and, on a listing, nothing of the
/// tenant's in the answer), 403. A route added to the table is covered without a new
/// test; one that forgets its scope check, or declares another scope than it checks,
/// fails here.
#[tokio::test]
async fn every_route_refuses_missing_revoked_foreign_and_unscoped_keys() {
    let e = edge().await;
    let Matrix {
        mission,
        revoked,
        foreign,
    } = matrix(&e).await;
    // A key of the tenant for revokeKey's path.
    let (target_key_id, _) = e.key_with(vec![auth::scope::READ]).await;

    let mut checked = 0;
    for r in rest::ROUTES.iter().filter(|r| r.authenticated) {
        let id = if r.path.starts_with("/v1/keys/") {
            &target_key_id
        } else {
            &mission
        };
        let path = r.path.replace("{id}", id);
        let body = r
            .request
            .map(|schema| sample_body(schema, "alpha"))
            .unwrap_or(serde_json::json!({}));
        let method = r.method.to_uppercase();
        let call = |auth: String| {
            let (e, method, path, body) = (&e, &method, &path, &body);
            async move {
                tokio::time::timeout(
                    std::time::Duration::from_secs(10),
                    e.call(method, path, &auth, &[], body.clone()),
                )
                .await
                .unwrap_or_else(|_| panic!("{method} {path}: no answer in 10 s (a stream opened?)"))
            }
        };
        let what = format!("{} {}", method, r.path);

        let (s, v) = call(String::new()).await;
        assert_eq!(s, StatusCode::UNAUTHORIZED, "{what}, no key: {v}");
        let (s, v) = call(format!("Bearer {revoked}")).await;
        assert_eq!(s, StatusCode::UNAUTHORIZED, "{what}, revoked key: {v}");

        let (s, v) = call(format!("Bearer {foreign}")).await;
        let names_a_resource = r.path_id || r.request == Some("SubmitMission");
        if names_a_resource {
            assert_eq!(
                s,
                StatusCode::NOT_FOUND,
                "{what}, another tenant's key: {v}"
            );
        } else {
            // Collections and creations act in the caller's own tenant: nothing of
            // this tenant's may show.
            assert!(s.is_success(), "{what}, another tenant's key: {s} {v}");
            let text = v.to_string();
            assert!(
                !text.contains(&mission) && !text.contains("alpha"),
                "{what}: another tenant sees this tenant's resources: {v}"
            );
        }

        let scope = r
            .scope
            .unwrap_or_else(|| panic!("{what}: an authenticated route declares its scope"));
        let others: Vec<&'static str> = auth::scope::ALL
            .iter()
            .copied()
            .filter(|s| *s != scope)
            .collect();
        let (_, unscoped) = e.key_with(others).await;
        let (s, v) = call(format!("Bearer {unscoped}")).await;
        assert_eq!(
            s,
            StatusCode::FORBIDDEN,
            "{what}, a key without {scope}: {v}"
        );
        assert!(
            detail(&v).contains(scope),
            "{what}: the 403 names {scope}: {v}"
        );
        checked += 1;
    }
    assert_eq!(
        checked,
        rest::ROUTES.iter().filter(|r| r.authenticated).count()
    );
    assert!(checked >= 12, "{checked} routes");
    e.finish().await;
}

/// Issue 18 item 4, gRPC: every method of `navi.v1.Missions` (read from the compiled
/// descriptor, so a new method fails here until it is added) x the same four keys:
/// UNAUTHENTICATED, UNAUTHENTICATED, NOT_FOUND on the tenant's mission (a listing
/// shows nothing of it), PERMISSION_DENIED.
#[tokio::test]
async fn every_grpc_method_refuses_missing_revoked_foreign_and_unscoped_keys() {
    use prost::Message as _;
    use tonic::Code;
    let e = edge().await;
    let Matrix {
        mission,
        revoked,
        foreign,
    } = matrix(&e).await;

    let set = prost_types::FileDescriptorSet::decode(navi_proto::FILE_DESCRIPTOR_SET)
        .expect("descriptor set");
    let methods: Vec<String> = set
        .file
        .iter()
        .flat_map(|f| f.service.iter())
        .filter(|s| s.name() == "Missions")
        .flat_map(|s| s.method.iter().map(|m| m.name().to_string()))
        .collect();
    assert!(methods.len() >= 6, "{methods:?}");

    let svc = grpc::MissionsService { api: e.api.clone() };
    fn with_key<T>(msg: T, key: &Option<String>) -> tonic::Request<T> {
        let mut req = tonic::Request::new(msg);
        if let Some(k) = key {
            req.metadata_mut().insert(
                "authorization",
                format!("Bearer {k}").parse().expect("metadata"),
            );
        }
        req
    }
    fn shown<T: std::fmt::Debug>(r: tonic::Response<T>) -> String {
        format!("{:?}", r.into_inner())
    }
    // One call of `method` with `key`: the status code, and the answer's text (Debug)
    // when it succeeded.
    let call = |method: String, key: Option<String>| {
        let (svc, mission) = (&svc, &mission);
        async move {
            let got: Result<String, tonic::Status> = match method.as_str() {
                "SubmitMission" => svc
                    .submit_mission(with_key(
                        v1::SubmitMissionRequest {
                            robot_id: "alpha".into(),
                            instruction: "go to the door".into(),
                            config: None,
                            idempotency_key: String::new(),
                            backbone: String::new(),
                        },
                        &key,
                    ))
                    .await
                    .map(shown),
                "GetMission" => svc
                    .get_mission(with_key(
                        v1::GetMissionRequest {
                            mission_id: mission.clone(),
                        },
                        &key,
                    ))
                    .await
                    .map(shown),
                "CancelMission" => svc
                    .cancel_mission(with_key(
                        v1::CancelMissionRequest {
                            mission_id: mission.clone(),
                        },
                        &key,
                    ))
                    .await
                    .map(shown),
                "ListMissions" => svc
                    .list_missions(with_key(v1::ListMissionsRequest::default(), &key))
                    .await
                    .map(shown),
                "WatchMission" => svc
                    .watch_mission(with_key(
                        v1::GetMissionRequest {
                            mission_id: mission.clone(),
                        },
                        &key,
                    ))
                    .await
                    .map(|_| "a stream".to_string()),
                "ListRobots" => svc
                    .list_robots(with_key(v1::ListRobotsRequest {}, &key))
                    .await
                    .map(shown),
                other => panic!("the matrix has no call for Missions/{other}: add one"),
            };
            got
        }
    };
    let code = |r: &Result<String, tonic::Status>| match r {
        Ok(_) => Code::Ok,
        Err(s) => s.code(),
    };
    for m in &methods {
        let r = call(m.clone(), None).await;
        assert_eq!(code(&r), Code::Unauthenticated, "{m}, no key: {r:?}");
        let r = call(m.clone(), Some(revoked.clone())).await;
        assert_eq!(code(&r), Code::Unauthenticated, "{m}, revoked key: {r:?}");
        let r = call(m.clone(), Some(foreign.clone())).await;
        if m.starts_with("List") {
            let text = r.as_ref().expect("a listing in the caller's own tenant");
            assert!(
                !text.contains(&mission) && !text.contains("alpha"),
                "{m}: another tenant sees this tenant's resources: {text}"
            );
        } else {
            assert_eq!(code(&r), Code::NotFound, "{m}, another tenant's key: {r:?}");
        }
        // The scope the REST route of the same operation declares.
        let op = {
            let mut c = m.chars();
            let first = c.next().expect("name").to_ascii_lowercase();
            let rest: String = c.collect();
            match format!("{first}{rest}").as_str() {
                "watchMission" => "missionEvents".to_string(),
                o => o.to_string(),
            }
        };
        let scope = rest::ROUTES
            .iter()
            .find(|r| r.operation_id == op)
            .and_then(|r| r.scope)
            .unwrap_or_else(|| panic!("{m}: no REST route {op} with a scope"));
        let others: Vec<&'static str> = auth::scope::ALL
            .iter()
            .copied()
            .filter(|s| *s != scope)
            .collect();
        let (_, unscoped) = e.key_with(others).await;
        let r = call(m.clone(), Some(unscoped)).await;
        assert_eq!(
            code(&r),
            Code::PermissionDenied,
            "{m}, a key without {scope}: {r:?}"
        );
    }
    e.finish().await;
}
