//! The OpenAPI 3.1 document of the REST API, generated from the router's own route
//! table ([`crate::rest::ROUTES`]) and the schemas below.

use crate::rest::ROUTES;
use serde_json::{Value, json};

fn schemas() -> Value {
    let states = json!([
        "queued",
        "dispatched",
        "running",
        "paused",
        "succeeded",
        "failed",
        "cancelled"
    ]);
    json!({
        "Problem": {
            "type": "object",
            "description": "RFC 9457 problem details",
            "required": ["type", "title", "status", "detail"],
            "properties": {
                "type": {"type": "string"}, "title": {"type": "string"},
                "status": {"type": "integer"}, "detail": {"type": "string"},
                "code": {"type": "string"}
            }
        },
        "MissionParameters": {
            "type": "object",
            "additionalProperties": false,
            "properties": {
                "backbone": {"type": "string", "maxLength": 64},
                "max_actions": {"type": "integer", "minimum": 1, "maximum": 5000},
                "hops": {"type": "integer", "minimum": 0, "maximum": 3},
                "max_cycles": {"type": "integer", "minimum": 1, "maximum": 200},
                "segment_max_steps": {"type": "integer", "minimum": 1, "maximum": 500}
            }
        },
        "SubmitMission": {
            "type": "object",
            "additionalProperties": false,
            "required": ["robot", "instruction"],
            "properties": {
                "robot": {"type": "string", "description": "robot name or id"},
                "instruction": {"type": "string", "minLength": 1, "maxLength": 4096},
                "parameters": {"$ref": "#/components/schemas/MissionParameters"}
            }
        },
        "Mission": {
            "type": "object",
            "required": ["id", "robot", "robot_id", "instruction", "parameters", "state", "failure_reason",
                         "current_sub_goal", "anchors", "actions_used", "created_at", "updated_at"],
            "properties": {
                "id": {"type": "string", "format": "uuid"},
                "robot": {"type": "string"},
                "robot_id": {"type": "string", "format": "uuid"},
                "instruction": {"type": "string"},
                "parameters": {"$ref": "#/components/schemas/MissionParameters"},
                "state": {"type": "string", "enum": states},
                "failure_reason": {"type": "string"},
                "current_sub_goal": {"type": "integer"},
                "anchors": {"type": "integer"},
                "actions_used": {"type": "integer"},
                "created_at": {"type": "string", "format": "date-time"},
                "updated_at": {"type": "string", "format": "date-time"}
            }
        },
        "MissionPage": {
            "type": "object",
            "required": ["missions"],
            "properties": {
                "missions": {"type": "array", "items": {"$ref": "#/components/schemas/Mission"}},
                "next_page_token": {"type": ["string", "null"]}
            }
        },
        "MissionEvent": {
            "type": "object",
            "required": ["mission_id", "seq", "state", "message", "at"],
            "properties": {
                "mission_id": {"type": "string", "format": "uuid"},
                "seq": {"type": "integer"},
                "state": {"type": "string", "enum": states},
                "message": {"type": "string"},
                "at": {"type": "string", "format": "date-time"}
            }
        },
        "Graph": {
            "type": "object",
            "required": ["mission_id", "anchors", "edges"],
            "properties": {
                "mission_id": {"type": "string"},
                "anchors": {"type": "array", "items": {
                    "type": "object",
                    "properties": {
                        "anchor_id": {"type": "string"}, "description": {"type": "string"},
                        "thumbnail": {"type": "string", "description": "data:image/jpeg;base64 URI"}
                    }
                }},
                "edges": {"type": "array", "items": {
                    "type": "object",
                    "properties": {
                        "from_anchor": {"type": "string"}, "to_anchor": {"type": "string"},
                        "actions": {"type": "integer"}
                    }
                }}
            }
        },
        "Robot": {
            "type": "object",
            "required": ["robot_id", "name", "connection"],
            "properties": {
                "robot_id": {"type": "string", "format": "uuid"},
                "name": {"type": "string"},
                "connection": {"type": "string", "enum": ["ONLINE", "OFFLINE", "CONNECTIONBROKEN"]},
                "factsheet": {"type": ["object", "null"]},
                "active_mission_id": {"type": ["string", "null"]}
            }
        },
        "RobotList": {
            "type": "object",
            "required": ["robots"],
            "properties": {"robots": {"type": "array", "items": {"$ref": "#/components/schemas/Robot"}}}
        },
        "RegisterRobot": {
            "type": "object", "additionalProperties": false, "required": ["name"],
            "properties": {"name": {"type": "string", "minLength": 1, "maxLength": 128}}
        },
        "RegisteredRobot": {
            "type": "object", "required": ["robot_id", "name", "credential"],
            "properties": {
                "robot_id": {"type": "string", "format": "uuid"},
                "name": {"type": "string"},
                "credential": {"type": "string", "description": "shown once"}
            }
        },
        "CreateKey": {
            "type": "object", "additionalProperties": false, "required": ["scopes"],
            "properties": {
                "scopes": {"type": "array", "minItems": 1, "items": {"type": "string",
                    "enum": crate::auth::scope::ALL}},
                "label": {"type": "string", "maxLength": 256}
            }
        },
        "CreatedKey": {
            "type": "object", "required": ["key_id", "key", "scopes"],
            "properties": {
                "key_id": {"type": "string"},
                "key": {"type": "string", "description": "shown once"},
                "scopes": {"type": "array", "items": {"type": "string"}}
            }
        }
    })
}

fn problem_response(description: &str) -> Value {
    json!({
        "description": description,
        "content": {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
    })
}

/// The document.
pub fn document() -> Value {
    let mut paths = serde_json::Map::new();
    for r in ROUTES {
        let mut op = serde_json::Map::new();
        op.insert("operationId".into(), json!(r.operation_id));
        op.insert("summary".into(), json!(r.summary));
        let mut params = Vec::new();
        if r.path_id {
            params.push(
                json!({"name": "id", "in": "path", "required": true, "schema": {"type": "string"}}),
            );
        }
        for q in r.query {
            let schema = if *q == "page_size" {
                json!({"type": "integer", "minimum": 1, "maximum": 100})
            } else {
                json!({"type": "string"})
            };
            params.push(json!({"name": q, "in": "query", "required": false, "schema": schema}));
        }
        if r.operation_id == "submitMission" {
            params.push(
                json!({"name": "Idempotency-Key", "in": "header", "required": false,
                               "schema": {"type": "string", "minLength": 1, "maxLength": 256}}),
            );
        }
        if r.operation_id == "missionEvents" {
            params.push(
                json!({"name": "Last-Event-ID", "in": "header", "required": false,
                               "schema": {"type": "string"}}),
            );
        }
        if !params.is_empty() {
            op.insert("parameters".into(), Value::Array(params));
        }
        if let Some(req) = r.request {
            op.insert(
                "requestBody".into(),
                json!({"required": true, "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{req}")}}}}),
            );
        }
        let mut responses = serde_json::Map::new();
        let ok = match r.response {
            "" if r.ok_status == 204 => json!({"description": "done"}),
            "" => {
                json!({"description": "the OpenAPI document", "content": {"application/json": {"schema": {"type": "object"}}}})
            }
            "sse" => {
                json!({"description": "a stream of `mission` events whose data is a MissionEvent",
                            "content": {"text/event-stream": {"schema": {"type": "string"}}}})
            }
            s => {
                json!({"description": "ok", "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{s}")}}}})
            }
        };
        responses.insert(r.ok_status.to_string(), ok);
        if r.operation_id == "submitMission" {
            responses.insert(
                "200".into(),
                json!({"description": "the mission an earlier request with the same Idempotency-Key created",
                       "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Mission"}}}}),
            );
            responses.insert(
                "422".into(),
                problem_response(
                    "the Idempotency-Key was already used with a different request (code idempotency_key_reused)",
                ),
            );
        }
        if r.authenticated {
            responses.insert("400".into(), problem_response("malformed request"));
            responses.insert("401".into(), problem_response("missing or invalid API key"));
            let scope = r.scope.unwrap_or("any");
            let forbidden = if r.operation_id == "createKey" {
                format!(
                    "the key lacks {scope}, or a scope it asks to grant (a key grants only scopes it holds)"
                )
            } else {
                format!("the key lacks {scope}")
            };
            responses.insert("403".into(), problem_response(&forbidden));
            responses.insert(
                "404".into(),
                problem_response("no such resource in the caller's tenant"),
            );
            responses.insert("413".into(), problem_response("request body too large"));
            responses.insert(
                "429".into(),
                problem_response("rate limit of the key exceeded"),
            );
            if r.operation_id == "registerRobot" {
                responses.insert(
                    "409".into(),
                    problem_response("a robot of that name is already registered in the tenant"),
                );
            }
            if r.operation_id == "pauseMission" || r.operation_id == "resumeMission" {
                responses.insert(
                    "409".into(),
                    problem_response("the mission is not in a state that allows it"),
                );
            }
            // OpenAPI 3.1 lets a non-OAuth scheme list the roles it needs: the scope.
            let roles: Vec<&str> = r.scope.into_iter().collect();
            op.insert("security".into(), json!([{ "bearer": roles }]));
        }
        op.insert("responses".into(), Value::Object(responses));
        let entry = paths
            .entry(r.path.to_string())
            .or_insert_with(|| Value::Object(serde_json::Map::new()));
        if let Value::Object(m) = entry {
            m.insert(r.method.to_string(), Value::Object(op));
        }
    }
    json!({
        "openapi": "3.1.0",
        "info": {"title": "Navi missions API", "version": env!("CARGO_PKG_VERSION"),
                 "description": "Fleet missions for the Navi vision-and-language navigation agent"},
        "paths": Value::Object(paths),
        "components": {
            "schemas": schemas(),
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer",
                                           "description": "operator API key navi_<id>_<secret>"}}
        }
    })
}
