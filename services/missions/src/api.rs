//! The operations of the missions API, shared by REST and gRPC: authenticated,
//! scoped, tenant-filtered, audited. Another tenant's mission or robot is
//! `NotFound`, exactly like one that does not exist.

use crate::MissionsError;
use crate::auth::{Authenticator, Principal, scope};
use crate::dispatch::Dispatcher;
use crate::link::{ConnState, Hub};
use crate::store::{
    GraphAnchor, GraphEdge, Mission, MissionEvent, MissionParameters, MissionState, MissionStore,
};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use uuid::Uuid;

pub struct Api {
    pub store: MissionStore,
    pub auth: Authenticator,
    pub hub: Arc<Hub>,
    pub dispatcher: Arc<Dispatcher>,
    /// True once the service is shutting down: event feeds end.
    pub stopping: tokio::sync::watch::Receiver<bool>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubmitMission {
    pub robot: String,
    pub instruction: String,
    #[serde(default)]
    pub parameters: MissionParameters,
}

#[derive(Debug, Clone, Serialize)]
pub struct RobotView {
    pub robot_id: Uuid,
    pub name: String,
    pub connection: ConnState,
    pub factsheet: Option<serde_json::Value>,
    pub active_mission_id: Option<Uuid>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RegisteredRobot {
    pub robot_id: Uuid,
    pub name: String,
    /// Shown once; only its hash is kept.
    pub credential: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct CreatedKey {
    pub key_id: String,
    /// Shown once; only its hash is kept.
    pub key: String,
    pub scopes: Vec<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Page {
    pub missions: Vec<Mission>,
    pub next_page_token: Option<String>,
}

pub fn parse_id(id: &str, what: &str) -> Result<Uuid, MissionsError> {
    Uuid::parse_str(id)
        .map_err(|_| MissionsError::NotFound(format!("{what} {}", navi_service::echo(id))))
}

/// Refuses client text that cannot be stored or shown: NUL (Postgres refuses 0x00 in
/// text, which made these a 500) and every other control character, except newline
/// and tab in `free_form` text. The error names the field.
pub fn check_text(field: &str, text: &str, free_form: bool) -> Result<(), MissionsError> {
    let allowed = |c: char| free_form && (c == '\n' || c == '\t');
    match text.chars().find(|&c| c.is_control() && !allowed(c)) {
        None => Ok(()),
        Some(c) => Err(MissionsError::Invalid(format!(
            "{field} must not contain control characters (found U+{:04X})",
            u32::from(c)
        ))),
    }
}

impl Api {
    pub async fn principal(&self, authorization: Option<&str>) -> Result<Principal, MissionsError> {
        self.auth.authenticate(authorization).await
    }

    pub async fn submit(
        &self,
        p: &Principal,
        req: SubmitMission,
        idempotency_key: Option<&str>,
    ) -> Result<(Mission, bool), MissionsError> {
        p.require(scope::WRITE)?;
        check_text("robot", &req.robot, false)?;
        check_text("instruction", &req.instruction, true)?;
        if let Some(k) = idempotency_key {
            check_text("Idempotency-Key", k, false)?;
        }
        let robot = self
            .store
            .robot(p.tenant, &req.robot)
            .await?
            .ok_or_else(|| {
                MissionsError::NotFound(format!("robot {}", navi_service::echo(&req.robot)))
            })?;
        self.dispatcher
            .check_backbone(&req.parameters.backbone)
            .await?;
        let s = self
            .store
            .submit(
                p.tenant,
                &robot,
                &req.instruction,
                &req.parameters,
                idempotency_key,
            )
            .await?;
        if s.created {
            self.store
                .audit(
                    p.tenant,
                    &p.key_id,
                    "mission.submit",
                    Some(s.mission.id),
                    &robot.name,
                )
                .await?;
            self.dispatcher.wake.notify_one();
        }
        Ok((s.mission, s.created))
    }

    pub async fn get(&self, p: &Principal, id: &str) -> Result<Mission, MissionsError> {
        p.require(scope::READ)?;
        let id = parse_id(id, "mission")?;
        self.store
            .mission(p.tenant, id)
            .await?
            .ok_or_else(|| MissionsError::NotFound(format!("mission {id}")))
    }

    pub async fn cancel(&self, p: &Principal, id: &str) -> Result<Mission, MissionsError> {
        p.require(scope::WRITE)?;
        let id = parse_id(id, "mission")?;
        let m = self
            .store
            .request_cancel(p.tenant, id)
            .await?
            .ok_or_else(|| MissionsError::NotFound(format!("mission {id}")))?;
        self.dispatcher.cancel(id);
        self.store
            .audit(
                p.tenant,
                &p.key_id,
                "mission.cancel",
                Some(id),
                m.state.as_str(),
            )
            .await?;
        Ok(m)
    }

    /// Pauses (`paused`) or resumes a running mission of the caller's tenant.
    pub async fn set_paused(
        &self,
        p: &Principal,
        id: &str,
        paused: bool,
    ) -> Result<Mission, MissionsError> {
        p.require(scope::WRITE)?;
        let id = parse_id(id, "mission")?;
        let m = self
            .store
            .mission(p.tenant, id)
            .await?
            .ok_or_else(|| MissionsError::NotFound(format!("mission {id}")))?;
        let (from, to, verb) = if paused {
            (MissionState::Running, MissionState::Paused, "paused")
        } else {
            (MissionState::Paused, MissionState::Running, "resumed")
        };
        if m.state != from || !self.dispatcher.set_paused(id, paused) {
            return Err(MissionsError::Conflict(format!(
                "a {} mission cannot be {verb} (it is {})",
                from.as_str(),
                m.state.as_str()
            )));
        }
        self.store
            .transition(id, to, &format!("{verb} by the operator"), None)
            .await?;
        self.store
            .audit(
                p.tenant,
                &p.key_id,
                if paused {
                    "mission.pause"
                } else {
                    "mission.resume"
                },
                Some(id),
                "",
            )
            .await?;
        self.store
            .mission(p.tenant, id)
            .await?
            .ok_or_else(|| MissionsError::NotFound(format!("mission {id}")))
    }

    pub async fn list(
        &self,
        p: &Principal,
        robot: Option<&str>,
        state: Option<&str>,
        page_size: Option<u32>,
        page_token: Option<&str>,
    ) -> Result<Page, MissionsError> {
        p.require(scope::READ)?;
        let robot = match robot.filter(|r| !r.is_empty()) {
            None => None,
            Some(r) => {
                check_text("robot", r, false)?;
                Some(
                    self.store
                        .robot(p.tenant, r)
                        .await?
                        .ok_or_else(|| {
                            MissionsError::NotFound(format!("robot {}", navi_service::echo(r)))
                        })?
                        .id,
                )
            }
        };
        let state = match state.filter(|s| !s.is_empty()) {
            None => None,
            Some(s) => Some(MissionState::parse(s).ok_or_else(|| {
                MissionsError::Invalid(format!(
                    "state must be one of queued, dispatched, running, paused, succeeded, failed, cancelled; not {}",
                    navi_service::echo(s)
                ))
            })?),
        };
        let token = match page_token.filter(|t| !t.is_empty()) {
            None => None,
            Some(t) => Some(
                t.parse::<i64>()
                    .ok()
                    .filter(|v| *v > 0)
                    .ok_or_else(|| MissionsError::Invalid("bad page_token".into()))?,
            ),
        };
        let size = page_size.unwrap_or(crate::store::limits::PAGE_SIZE_DEFAULT);
        if size == 0 || size > crate::store::limits::PAGE_SIZE_MAX {
            return Err(MissionsError::Invalid(
                "page_size must be within 1..=100".into(),
            ));
        }
        let (missions, next) = self.store.list(p.tenant, robot, state, size, token).await?;
        Ok(Page {
            missions,
            next_page_token: next.map(|n| n.to_string()),
        })
    }

    pub async fn events(
        &self,
        p: &Principal,
        id: Uuid,
        after: u64,
    ) -> Result<Vec<MissionEvent>, MissionsError> {
        p.require(scope::READ)?;
        self.store.events(p.tenant, id, after).await
    }

    pub async fn graph(
        &self,
        p: &Principal,
        id: &str,
    ) -> Result<(Vec<GraphAnchor>, Vec<GraphEdge>), MissionsError> {
        p.require(scope::READ)?;
        let id = parse_id(id, "mission")?;
        self.store
            .graph(p.tenant, id)
            .await?
            .ok_or_else(|| MissionsError::NotFound(format!("mission {id}")))
    }

    pub async fn robots(&self, p: &Principal) -> Result<Vec<RobotView>, MissionsError> {
        p.require(scope::READ)?;
        let mut out = Vec::new();
        for r in self.store.robots(p.tenant).await? {
            let factsheet: Option<serde_json::Value> =
                sqlx::query_scalar("SELECT factsheet FROM robots WHERE id = $1")
                    .bind(r.id)
                    .fetch_one(self.store.pool())
                    .await?;
            out.push(RobotView {
                robot_id: r.id,
                name: r.name.clone(),
                connection: self.hub.state_of(r.id),
                factsheet,
                active_mission_id: self.store.active_mission(r.id).await?,
            });
        }
        Ok(out)
    }

    pub async fn register_robot(
        &self,
        p: &Principal,
        name: &str,
    ) -> Result<RegisteredRobot, MissionsError> {
        p.require(scope::ROBOTS)?;
        check_text("name", name, false)?;
        let credential = crate::auth::new_robot_credential();
        let c = credential.clone();
        let hash = tokio::task::spawn_blocking(move || crate::auth::hash_secret(&c))
            .await
            .map_err(|e| MissionsError::Internal(e.to_string()))??;
        let id = self.store.insert_robot(p.tenant, name, &hash).await?;
        self.store
            .audit(p.tenant, &p.key_id, "robot.register", None, name)
            .await?;
        Ok(RegisteredRobot {
            robot_id: id,
            name: name.to_string(),
            credential,
        })
    }

    pub async fn create_key(
        &self,
        p: &Principal,
        scopes: Vec<String>,
        label: &str,
    ) -> Result<CreatedKey, MissionsError> {
        p.require(scope::KEYS)?;
        check_text("label", label, false)?;
        for s in &scopes {
            if !scope::ALL.contains(&s.as_str()) {
                return Err(MissionsError::Invalid(format!(
                    "scopes: unknown scope {}",
                    navi_service::echo(s)
                )));
            }
        }
        // A key can grant only what it holds: `keys:admin` alone must not mint a key
        // that submits missions.
        if let Some(s) = scopes.iter().find(|s| !p.scopes.contains(s)) {
            return Err(MissionsError::Forbidden(format!(
                "a key can grant only scopes it holds; it lacks {s}"
            )));
        }
        let key = crate::auth::create_key(&self.store, p.tenant, &scopes, label).await?;
        let key_id = crate::auth::parse_key(&key)
            .map(|(i, _)| i.to_string())
            .ok_or_else(|| MissionsError::Internal("generated key does not parse".into()))?;
        self.store
            .audit(p.tenant, &p.key_id, "key.create", None, &key_id)
            .await?;
        Ok(CreatedKey {
            key_id,
            key,
            scopes,
        })
    }

    pub async fn revoke_key(&self, p: &Principal, key_id: &str) -> Result<(), MissionsError> {
        p.require(scope::KEYS)?;
        check_text("key id", key_id, false)?;
        if !self.store.revoke_key(p.tenant, key_id).await? {
            return Err(MissionsError::NotFound(format!(
                "key {}",
                navi_service::echo(key_id)
            )));
        }
        self.auth.forget(key_id);
        self.store
            .audit(p.tenant, &p.key_id, "key.revoke", None, key_id)
            .await?;
        Ok(())
    }
}
