//! The REST face of the missions API (axum): JSON in and out, Server-Sent Events for
//! a mission's progress, RFC 9457 problem details for every error (including bad
//! JSON, oversized bodies, unknown routes and methods), and `/openapi.json`, built
//! from [`ROUTES`], the same table the router is built from.

use crate::MissionsError;
use crate::api::{Api, SubmitMission};
use crate::errors::problem;
use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{MethodRouter, get, post};
use base64::Engine;
use std::collections::{HashMap, VecDeque};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

/// Largest request body accepted.
pub const MAX_BODY_BYTES: usize = 64 * 1024;

/// One route: what the router serves and what the OpenAPI document says about it.
#[derive(Debug, Clone, Copy)]
pub struct RouteDoc {
    pub method: &'static str,
    pub path: &'static str,
    pub operation_id: &'static str,
    pub summary: &'static str,
    /// Request body schema (component name).
    pub request: Option<&'static str>,
    pub ok_status: u16,
    /// Response schema (component name), or "sse".
    pub response: &'static str,
    pub authenticated: bool,
    /// The scope a key must hold for the route (None: any key of the tenant, or no
    /// key where the route is public). The tenancy and scope matrix test
    /// (`tests/edge.rs`) calls every route with a key lacking it and expects 403.
    pub scope: Option<&'static str>,
    pub path_id: bool,
    pub query: &'static [&'static str],
}

pub const ROUTES: &[RouteDoc] = &[
    RouteDoc {
        method: "post",
        path: "/v1/missions",
        operation_id: "submitMission",
        summary: "Submit a mission to a robot (Idempotency-Key header makes a retry return the same mission)",
        request: Some("SubmitMission"),
        ok_status: 201,
        response: "Mission",
        authenticated: true,
        scope: Some(crate::auth::scope::WRITE),
        path_id: false,
        query: &[],
    },
    RouteDoc {
        method: "get",
        path: "/v1/missions",
        operation_id: "listMissions",
        summary: "List the tenant's missions, newest first",
        request: None,
        ok_status: 200,
        response: "MissionPage",
        authenticated: true,
        scope: Some(crate::auth::scope::READ),
        path_id: false,
        query: &["robot", "state", "page_size", "page_token"],
    },
    RouteDoc {
        method: "get",
        path: "/v1/missions/{id}",
        operation_id: "getMission",
        summary: "One mission",
        request: None,
        ok_status: 200,
        response: "Mission",
        authenticated: true,
        scope: Some(crate::auth::scope::READ),
        path_id: true,
        query: &[],
    },
    RouteDoc {
        method: "post",
        path: "/v1/missions/{id}/cancel",
        operation_id: "cancelMission",
        summary: "Cancel a mission (a running one stops within one step)",
        request: None,
        ok_status: 200,
        response: "Mission",
        authenticated: true,
        scope: Some(crate::auth::scope::WRITE),
        path_id: true,
        query: &[],
    },
    RouteDoc {
        method: "post",
        path: "/v1/missions/{id}/pause",
        operation_id: "pauseMission",
        summary: "Hold a running mission: no further order goes to the robot, which gets a PAUSE instant action",
        request: None,
        ok_status: 200,
        response: "Mission",
        authenticated: true,
        scope: Some(crate::auth::scope::WRITE),
        path_id: true,
        query: &[],
    },
    RouteDoc {
        method: "post",
        path: "/v1/missions/{id}/resume",
        operation_id: "resumeMission",
        summary: "Resume a mission the operator paused (RESUME instant action)",
        request: None,
        ok_status: 200,
        response: "Mission",
        authenticated: true,
        scope: Some(crate::auth::scope::WRITE),
        path_id: true,
        query: &[],
    },
    RouteDoc {
        method: "get",
        path: "/v1/missions/{id}/events",
        operation_id: "missionEvents",
        summary: "The mission's events as Server-Sent Events, until a terminal state (Last-Event-ID resumes)",
        request: None,
        ok_status: 200,
        response: "sse",
        authenticated: true,
        scope: Some(crate::auth::scope::READ),
        path_id: true,
        query: &[],
    },
    RouteDoc {
        method: "get",
        path: "/v1/missions/{id}/graph",
        operation_id: "missionGraph",
        summary: "The mission's anchor graph with one JPEG thumbnail per anchor",
        request: None,
        ok_status: 200,
        response: "Graph",
        authenticated: true,
        scope: Some(crate::auth::scope::READ),
        path_id: true,
        query: &[],
    },
    RouteDoc {
        method: "get",
        path: "/v1/robots",
        operation_id: "listRobots",
        summary: "The tenant's robots with their connection state",
        request: None,
        ok_status: 200,
        response: "RobotList",
        authenticated: true,
        scope: Some(crate::auth::scope::READ),
        path_id: false,
        query: &[],
    },
    RouteDoc {
        method: "post",
        path: "/v1/robots",
        operation_id: "registerRobot",
        summary: "Register a robot; its credential is shown once",
        request: Some("RegisterRobot"),
        ok_status: 201,
        response: "RegisteredRobot",
        authenticated: true,
        scope: Some(crate::auth::scope::ROBOTS),
        path_id: false,
        query: &[],
    },
    RouteDoc {
        method: "post",
        path: "/v1/keys",
        operation_id: "createKey",
        summary: "Create an operator API key of the caller's tenant; the key is shown once",
        request: Some("CreateKey"),
        ok_status: 201,
        response: "CreatedKey",
        authenticated: true,
        scope: Some(crate::auth::scope::KEYS),
        path_id: false,
        query: &[],
    },
    RouteDoc {
        method: "post",
        path: "/v1/keys/{id}/revoke",
        operation_id: "revokeKey",
        summary: "Revoke an operator API key",
        request: None,
        ok_status: 204,
        response: "",
        authenticated: true,
        scope: Some(crate::auth::scope::KEYS),
        path_id: true,
        query: &[],
    },
    RouteDoc {
        method: "get",
        path: "/openapi.json",
        operation_id: "openapi",
        summary: "This document",
        request: None,
        ok_status: 200,
        response: "",
        authenticated: false,
        scope: None,
        path_id: false,
        query: &[],
    },
];

type S = State<Arc<Api>>;

fn authorization(h: &HeaderMap) -> Option<&str> {
    h.get(http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
}

fn json_body<T: serde::de::DeserializeOwned>(
    body: Result<Bytes, BytesRejection>,
    headers: &HeaderMap,
) -> Result<T, MissionsError> {
    let body = body.map_err(|r| {
        if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            MissionsError::TooLarge(format!("request body exceeds {MAX_BODY_BYTES} bytes"))
        } else {
            MissionsError::Invalid(format!("unreadable request body: {r}"))
        }
    })?;
    if let Some(ct) = headers.get(http::header::CONTENT_TYPE)
        && !ct
            .to_str()
            .map(|c| c.starts_with("application/json"))
            .unwrap_or(false)
    {
        return Err(MissionsError::Invalid(
            "Content-Type must be application/json".into(),
        ));
    }
    serde_json::from_slice(&body)
        .map_err(|e| MissionsError::Invalid(format!("malformed JSON body: {e}")))
}

fn json(status: StatusCode, v: &impl serde::Serialize) -> Response {
    (status, axum::Json(v)).into_response()
}

async fn submit(
    State(api): S,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    let req: SubmitMission = json_body(body, &headers)?;
    let key = headers
        .get("idempotency-key")
        .map(|v| {
            v.to_str()
                .map_err(|_| MissionsError::Invalid("Idempotency-Key must be visible ASCII".into()))
        })
        .transpose()?;
    let (m, created) = api.submit(&p, req, key).await?;
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let mut r = json(status, &m);
    if let Ok(v) = http::HeaderValue::from_str(&format!("/v1/missions/{}", m.id)) {
        r.headers_mut().insert(http::header::LOCATION, v);
    }
    Ok(r)
}

async fn list(
    State(api): S,
    headers: HeaderMap,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    for k in q.keys() {
        if !["robot", "state", "page_size", "page_token"].contains(&k.as_str()) {
            return Err(MissionsError::Invalid(format!(
                "unknown query parameter {k}"
            )));
        }
    }
    let size = q
        .get("page_size")
        .map(|s| {
            s.parse::<u32>()
                .map_err(|_| MissionsError::Invalid("page_size must be a number".into()))
        })
        .transpose()?;
    let page = api
        .list(
            &p,
            q.get("robot").map(String::as_str),
            q.get("state").map(String::as_str),
            size,
            q.get("page_token").map(String::as_str),
        )
        .await?;
    Ok(json(StatusCode::OK, &page))
}

async fn get_mission(
    State(api): S,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    Ok(json(StatusCode::OK, &api.get(&p, &id).await?))
}

async fn cancel(
    State(api): S,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    Ok(json(StatusCode::OK, &api.cancel(&p, &id).await?))
}

async fn pause(
    State(api): S,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    Ok(json(StatusCode::OK, &api.set_paused(&p, &id, true).await?))
}

async fn resume(
    State(api): S,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    Ok(json(StatusCode::OK, &api.set_paused(&p, &id, false).await?))
}

async fn graph(
    State(api): S,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    let (anchors, edges) = api.graph(&p, &id).await?;
    let b64 = base64::engine::general_purpose::STANDARD;
    let anchors: Vec<serde_json::Value> = anchors
        .iter()
        .map(|a| {
            serde_json::json!({
                "anchor_id": a.anchor_id,
                "description": a.description,
                "thumbnail": format!("data:image/jpeg;base64,{}", b64.encode(&a.thumbnail_jpeg)),
            })
        })
        .collect();
    Ok(json(
        StatusCode::OK,
        &serde_json::json!({ "mission_id": id, "anchors": anchors, "edges": edges }),
    ))
}

async fn robots(State(api): S, headers: HeaderMap) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    Ok(json(
        StatusCode::OK,
        &serde_json::json!({ "robots": api.robots(&p).await? }),
    ))
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RegisterRobot {
    name: String,
}

async fn register_robot(
    State(api): S,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    let req: RegisterRobot = json_body(body, &headers)?;
    Ok(json(
        StatusCode::CREATED,
        &api.register_robot(&p, &req.name).await?,
    ))
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CreateKey {
    scopes: Vec<String>,
    #[serde(default)]
    label: String,
}

async fn create_key(
    State(api): S,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    let req: CreateKey = json_body(body, &headers)?;
    Ok(json(
        StatusCode::CREATED,
        &api.create_key(&p, req.scopes, &req.label).await?,
    ))
}

async fn revoke_key(
    State(api): S,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, MissionsError> {
    let p = api.principal(authorization(&headers)).await?;
    api.revoke_key(&p, &id).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn openapi() -> Response {
    (
        [(http::header::CONTENT_TYPE, "application/json")],
        crate::openapi::document().to_string(),
    )
        .into_response()
}

struct Feed {
    api: Arc<Api>,
    principal: crate::auth::Principal,
    id: uuid::Uuid,
    after: u64,
    pending: VecDeque<crate::store::MissionEvent>,
    done: bool,
}

async fn events(
    State(api): S,
    headers: HeaderMap,
    Path(id): Path<String>,
) -> Result<Response, MissionsError> {
    let principal = api.principal(authorization(&headers)).await?;
    let m = api.get(&principal, &id).await?;
    let after = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok())
        .unwrap_or(0);
    let feed = Feed {
        api: api.clone(),
        principal,
        id: m.id,
        after,
        pending: VecDeque::new(),
        done: false,
    };
    let stream = futures::stream::unfold(feed, |mut f| async move {
        loop {
            if let Some(e) = f.pending.pop_front() {
                f.after = e.seq;
                if e.state.is_terminal() && f.pending.is_empty() {
                    f.done = true;
                }
                let data = serde_json::json!({
                    "mission_id": f.id, "seq": e.seq, "state": e.state, "message": e.message, "at": e.at,
                });
                let ev = Event::default()
                    .id(e.seq.to_string())
                    .event("mission")
                    .data(data.to_string());
                return Some((Ok::<_, Infallible>(ev), f));
            }
            if f.done || *f.api.stopping.borrow() {
                return None;
            }
            match f.api.events(&f.principal, f.id, f.after).await {
                Ok(v) if !v.is_empty() => f.pending.extend(v),
                Ok(_) => {
                    // Nothing new: a terminal mission whose events were all sent ends the feed.
                    match f.api.store.mission(f.principal.tenant, f.id).await {
                        Ok(Some(m)) if m.state.is_terminal() => {
                            if let Ok(v) = f.api.events(&f.principal, f.id, f.after).await
                                && !v.is_empty()
                            {
                                f.pending.extend(v);
                                continue;
                            }
                            return None;
                        }
                        Ok(Some(_)) => tokio::time::sleep(Duration::from_millis(200)).await,
                        _ => return None,
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "event feed stopped");
                    return None;
                }
            }
        }
    });
    Ok(Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response())
}

fn handler(op: &str) -> MethodRouter<Arc<Api>> {
    match op {
        "submitMission" => post(submit),
        "listMissions" => get(list),
        "getMission" => get(get_mission),
        "cancelMission" => post(cancel),
        "pauseMission" => post(pause),
        "resumeMission" => post(resume),
        "missionEvents" => get(events),
        "missionGraph" => get(graph),
        "listRobots" => get(robots),
        "registerRobot" => post(register_robot),
        "createKey" => post(create_key),
        "revokeKey" => post(revoke_key),
        _ => get(openapi),
    }
}

/// The REST router over `api`.
pub fn router(api: Arc<Api>) -> Router {
    let mut r: Router<Arc<Api>> = Router::new();
    for route in ROUTES {
        r = r.route(route.path, handler(route.operation_id));
    }
    r.fallback(|| async { problem(StatusCode::NOT_FOUND, "not_found", "no such route") })
        .method_not_allowed_fallback(|| async {
            problem(
                StatusCode::METHOD_NOT_ALLOWED,
                "method_not_allowed",
                "method not allowed on this route",
            )
        })
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .with_state(api)
}
