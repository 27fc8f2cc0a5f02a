//! The missions' durable state on Postgres. Every read and write below the tenant
//! level takes the caller's tenant and filters on it: a row of another tenant is
//! indistinguishable from a row that does not exist.

use crate::MissionsError;
use serde::{Deserialize, Serialize};
use sqlx::{PgPool, Row};
use uuid::Uuid;

/// Bounds on what one request may store or ask for.
pub mod limits {
    pub const INSTRUCTION_CHARS: usize = 4096;
    pub const NAME_CHARS: usize = 128;
    pub const IDEMPOTENCY_KEY_CHARS: usize = 256;
    pub const PAGE_SIZE_MAX: u32 = 100;
    pub const PAGE_SIZE_DEFAULT: u32 = 20;
    pub const EVENTS_PER_READ: i64 = 500;
    pub const THUMBNAIL_BYTES: usize = 1 << 20;
    pub const MAX_ACTIONS: u32 = 5000;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MissionState {
    Queued,
    Dispatched,
    Running,
    Paused,
    Succeeded,
    Failed,
    Cancelled,
}

impl MissionState {
    pub const ALL: [MissionState; 7] = [
        MissionState::Queued,
        MissionState::Dispatched,
        MissionState::Running,
        MissionState::Paused,
        MissionState::Succeeded,
        MissionState::Failed,
        MissionState::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            MissionState::Queued => "queued",
            MissionState::Dispatched => "dispatched",
            MissionState::Running => "running",
            MissionState::Paused => "paused",
            MissionState::Succeeded => "succeeded",
            MissionState::Failed => "failed",
            MissionState::Cancelled => "cancelled",
        }
    }

    pub fn parse(s: &str) -> Option<MissionState> {
        MissionState::ALL.into_iter().find(|m| m.as_str() == s)
    }

    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            MissionState::Succeeded | MissionState::Failed | MissionState::Cancelled
        )
    }
}

/// A JSON Schema `integer`: a number with no fraction, `1.0` included (the
/// document says integer, and JSON Schema counts `1.0` as one).
fn integral<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    use serde::de::Error;
    let n = serde_json::Number::deserialize(d)?;
    if let Some(u) = n.as_u64() {
        return u32::try_from(u).map_err(|_| D::Error::custom(format!("{n} is out of range")));
    }
    match n.as_f64() {
        Some(f) if f.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&f) => Ok(f as u32),
        _ => Err(D::Error::custom(format!(
            "{n} is not a non-negative integer"
        ))),
    }
}

/// What an operator may set per mission.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MissionParameters {
    /// Reasoning backbone (`navi-rules`, `emulator`, or a configured VLM).
    pub backbone: String,
    /// Action budget of the mission (turns of the scans count).
    #[serde(deserialize_with = "integral")]
    pub max_actions: u32,
    /// Exploration budget in outward hops per sub-goal.
    #[serde(deserialize_with = "integral")]
    pub hops: u32,
    /// Upper bound on select-move-verify cycles.
    #[serde(deserialize_with = "integral")]
    pub max_cycles: u32,
    /// Steps one motion segment may take.
    #[serde(deserialize_with = "integral")]
    pub segment_max_steps: u32,
}

impl Default for MissionParameters {
    fn default() -> Self {
        let a = navi_orchestrator::AgentConfig::default();
        MissionParameters {
            backbone: a.backbone,
            max_actions: 500,
            hops: a.hops,
            max_cycles: a.max_cycles,
            segment_max_steps: a.segment_max_steps,
        }
    }
}

impl MissionParameters {
    pub fn validate(&self) -> Result<(), MissionsError> {
        let bad = |m: &str| Err(MissionsError::Invalid(m.to_string()));
        if self.max_actions == 0 || self.max_actions > limits::MAX_ACTIONS {
            return bad("parameters.max_actions must be within 1..=5000");
        }
        if self.hops > 3 {
            return bad("parameters.hops must be within 0..=3");
        }
        if self.max_cycles == 0 || self.max_cycles > 200 {
            return bad("parameters.max_cycles must be within 1..=200");
        }
        if self.segment_max_steps == 0 || self.segment_max_steps > 500 {
            return bad("parameters.segment_max_steps must be within 1..=500");
        }
        if self.backbone.is_empty() || self.backbone.chars().count() > 64 {
            return bad("parameters.backbone must be 1..=64 characters");
        }
        Ok(())
    }

    pub fn agent_config(&self) -> navi_orchestrator::AgentConfig {
        navi_orchestrator::AgentConfig {
            backbone: self.backbone.clone(),
            hops: self.hops,
            max_cycles: self.max_cycles,
            segment_max_steps: self.segment_max_steps,
            ..Default::default()
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Mission {
    pub id: Uuid,
    pub robot: String,
    pub robot_id: Uuid,
    pub instruction: String,
    pub parameters: MissionParameters,
    pub state: MissionState,
    pub failure_reason: String,
    pub current_sub_goal: u32,
    pub anchors: u32,
    pub actions_used: u32,
    pub created_at: chrono::DateTime<chrono::Utc>,
    pub updated_at: chrono::DateTime<chrono::Utc>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MissionEvent {
    pub seq: u64,
    pub state: MissionState,
    pub message: String,
    pub at: chrono::DateTime<chrono::Utc>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RobotRow {
    pub id: Uuid,
    pub tenant_id: Uuid,
    pub name: String,
    pub credential_hash: String,
}

#[derive(Debug, Clone)]
pub struct KeyRow {
    pub key_id: String,
    pub tenant_id: Uuid,
    pub secret_hash: String,
    pub scopes: Vec<String>,
    pub revoked: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct GraphAnchor {
    pub anchor_id: String,
    pub description: String,
    pub thumbnail_jpeg: Vec<u8>,
}

#[derive(Debug, Clone, Serialize)]
pub struct GraphEdge {
    pub from_anchor: String,
    pub to_anchor: String,
    pub actions: u32,
}

/// A progress update of a running mission.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    pub current_sub_goal: u32,
    pub anchors: u32,
    pub actions_used: u32,
    pub new_anchors: Vec<GraphAnchorIn>,
    pub new_edges: Vec<GraphEdge>,
    pub message: String,
}

#[derive(Debug, Clone, Default)]
pub struct GraphAnchorIn {
    pub anchor_id: String,
    pub description: String,
    pub thumbnail_jpeg: Vec<u8>,
}

/// Result of a submission: the mission and whether it was created now.
pub struct Submitted {
    pub mission: Mission,
    pub created: bool,
}

const MISSION_COLS: &str = "m.id, r.name AS robot, m.robot_id, m.instruction, m.parameters, m.state, \
     m.failure_reason, m.current_sub_goal, m.anchors, m.actions_used, m.created_at, m.updated_at";

fn mission_of(row: &sqlx::postgres::PgRow) -> Result<Mission, MissionsError> {
    let state: String = row.try_get("state")?;
    let params: serde_json::Value = row.try_get("parameters")?;
    Ok(Mission {
        id: row.try_get("id")?,
        robot: row.try_get("robot")?,
        robot_id: row.try_get("robot_id")?,
        instruction: row.try_get("instruction")?,
        parameters: serde_json::from_value(params)
            .map_err(|e| MissionsError::Internal(format!("stored parameters: {e}")))?,
        state: MissionState::parse(&state)
            .ok_or_else(|| MissionsError::Internal(format!("stored state {state}")))?,
        failure_reason: row.try_get("failure_reason")?,
        current_sub_goal: row.try_get::<i32, _>("current_sub_goal")? as u32,
        anchors: row.try_get::<i32, _>("anchors")? as u32,
        actions_used: row.try_get::<i32, _>("actions_used")? as u32,
        created_at: row.try_get("created_at")?,
        updated_at: row.try_get("updated_at")?,
    })
}

#[derive(Clone)]
pub struct MissionStore {
    pool: PgPool,
}

impl MissionStore {
    pub fn new(pool: PgPool) -> Self {
        MissionStore { pool }
    }

    pub fn pool(&self) -> &PgPool {
        &self.pool
    }

    pub async fn create_tenant(&self, name: &str) -> Result<Uuid, MissionsError> {
        if name.is_empty() || name.chars().count() > limits::NAME_CHARS {
            return Err(MissionsError::Invalid(
                "tenant name must be 1..=128 characters".into(),
            ));
        }
        let id = Uuid::new_v4();
        let r = sqlx::query("INSERT INTO tenants (id, name) VALUES ($1, $2)")
            .bind(id)
            .bind(name)
            .execute(&self.pool)
            .await;
        match r {
            Ok(_) => Ok(id),
            Err(sqlx::Error::Database(d)) if d.is_unique_violation() => {
                Err(MissionsError::Conflict(format!("tenant {name} exists")))
            }
            Err(e) => Err(e.into()),
        }
    }

    pub async fn tenant_by_name(&self, name: &str) -> Result<Option<Uuid>, MissionsError> {
        Ok(sqlx::query_scalar("SELECT id FROM tenants WHERE name = $1")
            .bind(name)
            .fetch_optional(&self.pool)
            .await?)
    }

    pub async fn insert_key(
        &self,
        tenant: Uuid,
        key_id: &str,
        secret_hash: &str,
        scopes: &[String],
        label: &str,
    ) -> Result<(), MissionsError> {
        sqlx::query(
            "INSERT INTO api_keys (key_id, tenant_id, secret_hash, scopes, label) VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(key_id)
        .bind(tenant)
        .bind(secret_hash)
        .bind(scopes)
        .bind(label)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub async fn key(&self, key_id: &str) -> Result<Option<KeyRow>, MissionsError> {
        let row = sqlx::query(
            "SELECT key_id, tenant_id, secret_hash, scopes, revoked_at IS NOT NULL AS revoked FROM api_keys WHERE key_id = $1",
        )
        .bind(key_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| {
            Ok(KeyRow {
                key_id: r.try_get("key_id")?,
                tenant_id: r.try_get("tenant_id")?,
                secret_hash: r.try_get("secret_hash")?,
                scopes: r.try_get("scopes")?,
                revoked: r.try_get("revoked")?,
            })
        })
        .transpose()
    }

    /// Revokes a key of `tenant`; false when the tenant has no such key.
    pub async fn revoke_key(&self, tenant: Uuid, key_id: &str) -> Result<bool, MissionsError> {
        let n = sqlx::query(
            "UPDATE api_keys SET revoked_at = COALESCE(revoked_at, now()) WHERE tenant_id = $1 AND key_id = $2",
        )
        .bind(tenant)
        .bind(key_id)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(n == 1)
    }

    pub async fn insert_robot(
        &self,
        tenant: Uuid,
        name: &str,
        credential_hash: &str,
    ) -> Result<Uuid, MissionsError> {
        if name.trim().is_empty() || name.chars().count() > limits::NAME_CHARS {
            return Err(MissionsError::Invalid(
                "name: a robot name must be 1..=128 characters and not blank".into(),
            ));
        }
        let id = Uuid::new_v4();
        let r = sqlx::query(
            "INSERT INTO robots (id, tenant_id, name, credential_hash) VALUES ($1, $2, $3, $4)",
        )
        .bind(id)
        .bind(tenant)
        .bind(name)
        .bind(credential_hash)
        .execute(&self.pool)
        .await;
        match r {
            Ok(_) => Ok(id),
            Err(sqlx::Error::Database(d)) if d.is_unique_violation() => {
                Err(MissionsError::Conflict(format!("robot {name} exists")))
            }
            Err(e) => Err(e.into()),
        }
    }

    /// A robot by id, any tenant (the robot link authenticates with its credential).
    pub async fn robot_by_id(&self, id: Uuid) -> Result<Option<RobotRow>, MissionsError> {
        let row =
            sqlx::query("SELECT id, tenant_id, name, credential_hash FROM robots WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?;
        row.map(|r| robot_of(&r)).transpose()
    }

    /// A robot of `tenant` by name or id.
    pub async fn robot(
        &self,
        tenant: Uuid,
        name_or_id: &str,
    ) -> Result<Option<RobotRow>, MissionsError> {
        let id = Uuid::parse_str(name_or_id).ok();
        let row = sqlx::query(
            "SELECT id, tenant_id, name, credential_hash FROM robots WHERE tenant_id = $1 AND (name = $2 OR id = $3)",
        )
        .bind(tenant)
        .bind(name_or_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| robot_of(&r)).transpose()
    }

    pub async fn robots(&self, tenant: Uuid) -> Result<Vec<RobotRow>, MissionsError> {
        let rows = sqlx::query(
            "SELECT id, tenant_id, name, credential_hash FROM robots WHERE tenant_id = $1 ORDER BY name LIMIT 1000",
        )
        .bind(tenant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(robot_of).collect()
    }

    pub async fn set_factsheet(
        &self,
        robot: Uuid,
        factsheet: &serde_json::Value,
    ) -> Result<(), MissionsError> {
        sqlx::query("UPDATE robots SET factsheet = $2 WHERE id = $1")
            .bind(robot)
            .bind(factsheet)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Submits a mission; with an idempotency key already used by the tenant, returns
    /// the mission that key made and creates nothing.
    pub async fn submit(
        &self,
        tenant: Uuid,
        robot: &RobotRow,
        instruction: &str,
        parameters: &MissionParameters,
        idempotency_key: Option<&str>,
    ) -> Result<Submitted, MissionsError> {
        if instruction.trim().is_empty() || instruction.chars().count() > limits::INSTRUCTION_CHARS
        {
            return Err(MissionsError::Invalid(
                "instruction must be 1..=4096 characters".into(),
            ));
        }
        if let Some(k) = idempotency_key
            && (k.is_empty() || k.chars().count() > limits::IDEMPOTENCY_KEY_CHARS)
        {
            return Err(MissionsError::Invalid(
                "Idempotency-Key must be 1..=256 characters".into(),
            ));
        }
        parameters.validate()?;
        let params =
            serde_json::to_value(parameters).map_err(|e| MissionsError::Internal(e.to_string()))?;
        let mut tx = self.pool.begin().await?;
        let id = Uuid::new_v4();
        let inserted: Option<Uuid> = sqlx::query_scalar(
            "INSERT INTO missions (id, tenant_id, robot_id, instruction, parameters, idempotency_key) \
             VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (tenant_id, idempotency_key) DO NOTHING RETURNING id",
        )
        .bind(id)
        .bind(tenant)
        .bind(robot.id)
        .bind(instruction)
        .bind(&params)
        .bind(idempotency_key)
        .fetch_optional(&mut *tx)
        .await?;
        let (id, created) = match inserted {
            Some(id) => {
                add_event(&mut tx, id, MissionState::Queued, "submitted").await?;
                (id, true)
            }
            None => {
                let (existing, robot_id, prev_instruction, prev_params): (
                    Uuid,
                    Uuid,
                    String,
                    serde_json::Value,
                ) = sqlx::query_as(
                    "SELECT id, robot_id, instruction, parameters FROM missions \
                     WHERE tenant_id = $1 AND idempotency_key = $2",
                )
                .bind(tenant)
                .bind(idempotency_key)
                .fetch_one(&mut *tx)
                .await?;
                // A retry repeats its request; a different request under the same key
                // is a client bug, and answering with the first mission would drop
                // the new instruction silently.
                if robot_id != robot.id || prev_instruction != instruction || prev_params != params
                {
                    return Err(MissionsError::IdempotencyMismatch(
                        "the Idempotency-Key was already used with a different request".into(),
                    ));
                }
                (existing, false)
            }
        };
        tx.commit().await?;
        let mission = self
            .mission(tenant, id)
            .await?
            .ok_or_else(|| MissionsError::Internal("submitted mission vanished".into()))?;
        Ok(Submitted { mission, created })
    }

    pub async fn mission(&self, tenant: Uuid, id: Uuid) -> Result<Option<Mission>, MissionsError> {
        let q = format!(
            "SELECT {MISSION_COLS} FROM missions m JOIN robots r ON r.id = m.robot_id WHERE m.tenant_id = $1 AND m.id = $2"
        );
        let row = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(tenant)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| mission_of(&r)).transpose()
    }

    /// A mission by id alone (the dispatcher, which already knows it is its own).
    pub async fn mission_any(&self, id: Uuid) -> Result<Option<(Uuid, Mission)>, MissionsError> {
        let q = format!(
            "SELECT m.tenant_id, {MISSION_COLS} FROM missions m JOIN robots r ON r.id = m.robot_id WHERE m.id = $1"
        );
        let row = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| Ok((r.try_get("tenant_id")?, mission_of(&r)?)))
            .transpose()
    }

    /// A page of the tenant's missions, newest first; the token is the last seen seq.
    pub async fn list(
        &self,
        tenant: Uuid,
        robot: Option<Uuid>,
        state: Option<MissionState>,
        page_size: u32,
        page_token: Option<i64>,
    ) -> Result<(Vec<Mission>, Option<i64>), MissionsError> {
        let size = page_size.clamp(1, limits::PAGE_SIZE_MAX) as i64;
        let q = format!(
            "SELECT m.seq, {MISSION_COLS} FROM missions m JOIN robots r ON r.id = m.robot_id \
             WHERE m.tenant_id = $1 AND ($2::uuid IS NULL OR m.robot_id = $2) \
             AND ($3::text IS NULL OR m.state = $3) AND ($4::bigint IS NULL OR m.seq < $4) \
             ORDER BY m.seq DESC LIMIT $5"
        );
        let rows = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(tenant)
            .bind(robot)
            .bind(state.map(|s| s.as_str()))
            .bind(page_token)
            .bind(size + 1)
            .fetch_all(&self.pool)
            .await?;
        let mut out = Vec::new();
        let mut last = None;
        for r in rows.iter().take(size as usize) {
            out.push(mission_of(r)?);
            last = Some(r.try_get::<i64, _>("seq")?);
        }
        let next = if rows.len() as i64 > size { last } else { None };
        Ok((out, next))
    }

    pub async fn events(
        &self,
        tenant: Uuid,
        mission: Uuid,
        after_seq: u64,
    ) -> Result<Vec<MissionEvent>, MissionsError> {
        let rows = sqlx::query(
            "SELECT e.seq, e.state, e.message, e.created_at FROM mission_events e \
             JOIN missions m ON m.id = e.mission_id \
             WHERE m.tenant_id = $1 AND e.mission_id = $2 AND e.seq > $3 ORDER BY e.seq LIMIT $4",
        )
        .bind(tenant)
        .bind(mission)
        .bind(after_seq as i64)
        .bind(limits::EVENTS_PER_READ)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let state: String = r.try_get("state")?;
                Ok(MissionEvent {
                    seq: r.try_get::<i64, _>("seq")? as u64,
                    state: MissionState::parse(&state)
                        .ok_or_else(|| MissionsError::Internal(format!("stored state {state}")))?,
                    message: r.try_get("message")?,
                    at: r.try_get("created_at")?,
                })
            })
            .collect()
    }

    /// Marks the cancel request and, for a mission not yet dispatched, cancels it at
    /// once. Returns the mission; `None` when the tenant has no such mission.
    pub async fn request_cancel(
        &self,
        tenant: Uuid,
        id: Uuid,
    ) -> Result<Option<Mission>, MissionsError> {
        let mut tx = self.pool.begin().await?;
        let state: Option<String> = sqlx::query_scalar(
            "SELECT state FROM missions WHERE tenant_id = $1 AND id = $2 FOR UPDATE",
        )
        .bind(tenant)
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(state) = state else {
            return Ok(None);
        };
        let state = MissionState::parse(&state)
            .ok_or_else(|| MissionsError::Internal(format!("stored state {state}")))?;
        if !state.is_terminal() {
            if state == MissionState::Queued {
                sqlx::query("UPDATE missions SET state = 'cancelled', cancel_requested = true, updated_at = now() WHERE id = $1")
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                add_event(
                    &mut tx,
                    id,
                    MissionState::Cancelled,
                    "cancelled before dispatch",
                )
                .await?;
            } else {
                sqlx::query(
                    "UPDATE missions SET cancel_requested = true, updated_at = now() WHERE id = $1",
                )
                .bind(id)
                .execute(&mut *tx)
                .await?;
                add_event(&mut tx, id, state, "cancel requested").await?;
            }
        }
        tx.commit().await?;
        self.mission(tenant, id).await
    }

    pub async fn cancel_requested(&self, id: Uuid) -> Result<bool, MissionsError> {
        Ok(
            sqlx::query_scalar("SELECT cancel_requested FROM missions WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?
                .unwrap_or(true),
        )
    }

    /// Takes the oldest queued mission of `robot` and marks it dispatched, unless the
    /// robot already has an active one.
    pub async fn dispatch_next(&self, robot: Uuid) -> Result<Option<Uuid>, MissionsError> {
        let mut tx = self.pool.begin().await?;
        // Serialise dispatches of one robot.
        sqlx::query("SELECT id FROM robots WHERE id = $1 FOR UPDATE")
            .bind(robot)
            .execute(&mut *tx)
            .await?;
        let active: i64 = sqlx::query_scalar(
            "SELECT count(*) FROM missions WHERE robot_id = $1 AND state IN ('dispatched', 'running', 'paused')",
        )
        .bind(robot)
        .fetch_one(&mut *tx)
        .await?;
        if active > 0 {
            return Ok(None);
        }
        let next: Option<Uuid> = sqlx::query_scalar(
            "SELECT id FROM missions WHERE robot_id = $1 AND state = 'queued' ORDER BY seq LIMIT 1 FOR UPDATE SKIP LOCKED",
        )
        .bind(robot)
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(id) = next {
            sqlx::query(
                "UPDATE missions SET state = 'dispatched', updated_at = now() WHERE id = $1",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?;
            add_event(
                &mut tx,
                id,
                MissionState::Dispatched,
                "dispatched to the robot",
            )
            .await?;
        }
        tx.commit().await?;
        Ok(next)
    }

    /// Moves a non-terminal mission to `state` with an event; a terminal mission is
    /// left as it is (false).
    pub async fn transition(
        &self,
        id: Uuid,
        state: MissionState,
        message: &str,
        failure_reason: Option<&str>,
    ) -> Result<bool, MissionsError> {
        let mut tx = self.pool.begin().await?;
        let n = sqlx::query(
            "UPDATE missions SET state = $2, failure_reason = COALESCE($3, failure_reason), updated_at = now() \
             WHERE id = $1 AND state NOT IN ('succeeded', 'failed', 'cancelled')",
        )
        .bind(id)
        .bind(state.as_str())
        .bind(failure_reason)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if n == 1 {
            add_event(&mut tx, id, state, message).await?;
        }
        tx.commit().await?;
        Ok(n == 1)
    }

    pub async fn progress(&self, id: Uuid, p: &Progress) -> Result<(), MissionsError> {
        let mut tx = self.pool.begin().await?;
        let state: Option<String> = sqlx::query_scalar(
            "UPDATE missions SET current_sub_goal = $2, anchors = $3, actions_used = $4, updated_at = now() \
             WHERE id = $1 RETURNING state",
        )
        .bind(id)
        .bind(p.current_sub_goal as i32)
        .bind(p.anchors as i32)
        .bind(p.actions_used as i32)
        .fetch_optional(&mut *tx)
        .await?;
        let state = state
            .and_then(|s| MissionState::parse(&s))
            .ok_or_else(|| MissionsError::NotFound("mission".into()))?;
        for a in &p.new_anchors {
            if a.thumbnail_jpeg.len() > limits::THUMBNAIL_BYTES {
                continue;
            }
            sqlx::query(
                "INSERT INTO mission_anchors (mission_id, anchor_id, description, thumbnail_jpeg) VALUES ($1, $2, $3, $4) \
                 ON CONFLICT DO NOTHING",
            )
            .bind(id)
            .bind(&a.anchor_id)
            .bind(&a.description)
            .bind(&a.thumbnail_jpeg)
            .execute(&mut *tx)
            .await?;
        }
        for e in &p.new_edges {
            sqlx::query(
                "INSERT INTO mission_edges (mission_id, ordinal, from_anchor, to_anchor, actions) \
                 SELECT $1, COALESCE(MAX(ordinal), 0) + 1, $2, $3, $4 FROM mission_edges WHERE mission_id = $1",
            )
            .bind(id)
            .bind(&e.from_anchor)
            .bind(&e.to_anchor)
            .bind(e.actions as i32)
            .execute(&mut *tx)
            .await?;
        }
        if !p.message.is_empty() {
            add_event(&mut tx, id, state, &p.message).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// An event in the mission's current state.
    pub async fn note(&self, id: Uuid, message: &str) -> Result<(), MissionsError> {
        let mut tx = self.pool.begin().await?;
        let state: Option<String> =
            sqlx::query_scalar("SELECT state FROM missions WHERE id = $1 FOR UPDATE")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
        let state = state
            .and_then(|s| MissionState::parse(&s))
            .ok_or_else(|| MissionsError::NotFound("mission".into()))?;
        add_event(&mut tx, id, state, message).await?;
        tx.commit().await?;
        Ok(())
    }

    /// The actions a mission used, as its body counted them.
    pub async fn set_actions_used(&self, id: Uuid, actions: u32) -> Result<(), MissionsError> {
        sqlx::query("UPDATE missions SET actions_used = $2 WHERE id = $1")
            .bind(id)
            .bind(actions as i32)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn graph(
        &self,
        tenant: Uuid,
        id: Uuid,
    ) -> Result<Option<(Vec<GraphAnchor>, Vec<GraphEdge>)>, MissionsError> {
        if self.mission(tenant, id).await?.is_none() {
            return Ok(None);
        }
        let anchors = sqlx::query(
            "SELECT anchor_id, description, thumbnail_jpeg FROM mission_anchors WHERE mission_id = $1 ORDER BY anchor_id LIMIT 1000",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| {
            Ok(GraphAnchor {
                anchor_id: r.try_get("anchor_id")?,
                description: r.try_get("description")?,
                thumbnail_jpeg: r.try_get("thumbnail_jpeg")?,
            })
        })
        .collect::<Result<Vec<_>, MissionsError>>()?;
        let edges = sqlx::query(
            "SELECT from_anchor, to_anchor, actions FROM mission_edges WHERE mission_id = $1 ORDER BY ordinal LIMIT 5000",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| {
            Ok(GraphEdge {
                from_anchor: r.try_get("from_anchor")?,
                to_anchor: r.try_get("to_anchor")?,
                actions: r.try_get::<i32, _>("actions")? as u32,
            })
        })
        .collect::<Result<Vec<_>, MissionsError>>()?;
        Ok(Some((anchors, edges)))
    }

    /// Missions a previous orchestrator process left active: back to the queue, so
    /// that they run again when their robot is online.
    pub async fn requeue_interrupted(&self) -> Result<Vec<Uuid>, MissionsError> {
        let mut tx = self.pool.begin().await?;
        let ids: Vec<Uuid> = sqlx::query_scalar(
            "UPDATE missions SET state = 'queued', updated_at = now() \
             WHERE state IN ('dispatched', 'running', 'paused') AND NOT cancel_requested RETURNING id",
        )
        .fetch_all(&mut *tx)
        .await?;
        for id in &ids {
            add_event(
                &mut tx,
                *id,
                MissionState::Queued,
                "orchestrator restarted: mission queued again, it restarts from the robot's current place",
            )
            .await?;
        }
        let cancelled: Vec<Uuid> = sqlx::query_scalar(
            "UPDATE missions SET state = 'cancelled', updated_at = now() \
             WHERE state IN ('dispatched', 'running', 'paused') AND cancel_requested RETURNING id",
        )
        .fetch_all(&mut *tx)
        .await?;
        for id in &cancelled {
            add_event(
                &mut tx,
                *id,
                MissionState::Cancelled,
                "cancelled (orchestrator restarted)",
            )
            .await?;
        }
        tx.commit().await?;
        Ok(ids)
    }

    /// Robots with queued missions (the dispatcher's work list).
    pub async fn robots_with_queued(&self) -> Result<Vec<Uuid>, MissionsError> {
        Ok(sqlx::query_scalar(
            "SELECT DISTINCT robot_id FROM missions WHERE state = 'queued' LIMIT 10000",
        )
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn active_mission(&self, robot: Uuid) -> Result<Option<Uuid>, MissionsError> {
        Ok(sqlx::query_scalar(
            "SELECT id FROM missions WHERE robot_id = $1 AND state IN ('dispatched', 'running', 'paused')",
        )
        .bind(robot)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn audit(
        &self,
        tenant: Uuid,
        key_id: &str,
        action: &str,
        mission: Option<Uuid>,
        detail: &str,
    ) -> Result<(), MissionsError> {
        sqlx::query(
            "INSERT INTO audit_log (tenant_id, key_id, action, mission_id, detail) VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(tenant)
        .bind(key_id)
        .bind(action)
        .bind(mission)
        .bind(detail)
        .execute(&self.pool)
        .await?;
        Ok(())
    }
}

fn robot_of(r: &sqlx::postgres::PgRow) -> Result<RobotRow, MissionsError> {
    Ok(RobotRow {
        id: r.try_get("id")?,
        tenant_id: r.try_get("tenant_id")?,
        name: r.try_get("name")?,
        credential_hash: r.try_get("credential_hash")?,
    })
}

async fn add_event(
    tx: &mut sqlx::Transaction<'_, sqlx::Postgres>,
    id: Uuid,
    state: MissionState,
    message: &str,
) -> Result<(), MissionsError> {
    let message: String = message.chars().take(1000).collect();
    // The mission row lock orders concurrent events of one mission.
    sqlx::query("SELECT id FROM missions WHERE id = $1 FOR UPDATE")
        .bind(id)
        .execute(&mut **tx)
        .await?;
    sqlx::query(
        "INSERT INTO mission_events (mission_id, seq, state, message) \
         SELECT $1, COALESCE(MAX(seq), 0) + 1, $2, $3 FROM mission_events WHERE mission_id = $1",
    )
    .bind(id)
    .bind(state.as_str())
    .bind(message)
    .execute(&mut **tx)
    .await?;
    Ok(())
}
