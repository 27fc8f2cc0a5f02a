//! The dispatcher: one active mission per robot. When a robot is online and has
//! queued missions, the oldest is dispatched and run by the Navi-Agent loop on a
//! [`RobotBody`]; progress, the anchor graph and the terminal state go to Postgres.

use crate::MissionsError;
use crate::body::{BodyConfig, LINK_LOST, RobotBody};
use crate::link::{ConnState, Hub};
use crate::store::{GraphAnchorIn, GraphEdge, MissionState, MissionStore, Progress};
use navi_orchestrator::Services;
use navi_orchestrator::record::{CycleExtras, CycleRecord, CycleSink};
use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Notify, watch};
use uuid::Uuid;

/// How long submit waits for the reasoning service's list of backbones.
const BACKBONE_CHECK: Duration = Duration::from_secs(3);

/// A running mission's cancel signal, robot and pause signal.
type Control = (watch::Sender<bool>, Uuid, watch::Sender<bool>);

pub struct Dispatcher {
    store: MissionStore,
    hub: Arc<Hub>,
    services: Services,
    body: BodyConfig,
    cancels: Mutex<HashMap<Uuid, Control>>,
    busy: Mutex<HashSet<Uuid>>,
    /// Running missions, aborted at shutdown (their rows stay active, and the next
    /// process queues them again).
    tasks: Mutex<Vec<tokio::task::AbortHandle>>,
    pub wake: Notify,
}

impl Dispatcher {
    pub fn new(
        store: MissionStore,
        hub: Arc<Hub>,
        services: Services,
        body: BodyConfig,
    ) -> Arc<Self> {
        Arc::new(Dispatcher {
            store,
            hub,
            services,
            body,
            cancels: Mutex::new(HashMap::new()),
            busy: Mutex::new(HashSet::new()),
            tasks: Mutex::new(Vec::new()),
            wake: Notify::new(),
        })
    }

    /// Refuses a backbone the reasoning service does not serve: the caller's mistake,
    /// answered at submit instead of when the robot is already waiting. A reasoning
    /// service that cannot be asked (down, restarting, slow) does not block
    /// submission: the mission is queued, and if the name is still unknown when it
    /// runs it fails with that cause.
    pub async fn check_backbone(&self, backbone: &str) -> Result<(), MissionsError> {
        let mut client = self.services.reasoning.clone();
        let mut req = tonic::Request::new(navi_proto::v1::ListBackbonesRequest {});
        req.set_timeout(BACKBONE_CHECK);
        let served = match tokio::time::timeout(BACKBONE_CHECK, client.list_backbones(req)).await {
            Ok(Ok(r)) => r.into_inner().backbones,
            Ok(Err(status)) => {
                tracing::warn!(code = ?status.code(), "backbone not checked at submit: ListBackbones failed");
                return Ok(());
            }
            Err(_) => {
                tracing::warn!("backbone not checked at submit: ListBackbones timed out");
                return Ok(());
            }
        };
        if served.iter().any(|b| b.name == backbone) {
            return Ok(());
        }
        let names: Vec<&str> = served.iter().take(32).map(|b| b.name.as_str()).collect();
        Err(MissionsError::Invalid(format!(
            "parameters.backbone: {} is not served by the reasoning service (it serves: {})",
            navi_service::echo(backbone),
            names.join(", ")
        )))
    }

    /// Signals a running mission to stop (the store already has the request).
    pub fn cancel(&self, mission: Uuid) {
        let robot = match self.cancels.lock() {
            Ok(m) => m.get(&mission).map(|(tx, robot, _)| {
                let _ = tx.send(true);
                *robot
            }),
            Err(_) => None,
        };
        // Tell the robot at once, whatever the loop is doing (an RPC, or waiting on
        // a frame): it must not start another motion of this mission.
        if let Some(slot) = robot.and_then(|r| self.hub.slot(r)) {
            slot.send(crate::link::instant(
                navi_proto::v1::InstantActionKind::Cancel,
                mission,
            ));
        }
    }

    /// Holds (true) or releases (false) a mission running here; tells its robot with
    /// a PAUSE / RESUME instant action. False when no such mission runs here.
    pub fn set_paused(&self, mission: Uuid, paused: bool) -> bool {
        let robot = match self.cancels.lock() {
            Ok(m) => m.get(&mission).map(|(_, robot, p)| {
                let _ = p.send(paused);
                *robot
            }),
            Err(_) => None,
        };
        let Some(robot) = robot else {
            return false;
        };
        if let Some(slot) = self.hub.slot(robot) {
            let kind = if paused {
                navi_proto::v1::InstantActionKind::Pause
            } else {
                navi_proto::v1::InstantActionKind::Resume
            };
            slot.send(crate::link::instant(kind, mission));
        }
        true
    }

    /// Runs until `shutdown`: wakes on submissions, robots coming online, finished
    /// missions, and once a second.
    pub async fn run(self: Arc<Self>, shutdown: impl std::future::Future<Output = ()>) {
        tokio::pin!(shutdown);
        let online = self.hub.online.clone();
        loop {
            if let Err(e) = self.clone().dispatch_ready().await {
                tracing::warn!(error = %e, "dispatch pass failed");
            }
            tokio::select! {
                _ = &mut shutdown => break,
                _ = self.wake.notified() => {}
                _ = online.notified() => {}
                _ = tokio::time::sleep(Duration::from_secs(1)) => {}
            }
        }
        if let Ok(mut t) = self.tasks.lock() {
            for h in t.drain(..) {
                h.abort();
            }
        }
    }

    async fn dispatch_ready(self: Arc<Self>) -> Result<(), MissionsError> {
        for robot in self.store.robots_with_queued().await? {
            if self.hub.state_of(robot) != ConnState::Online {
                continue;
            }
            {
                let busy = self
                    .busy
                    .lock()
                    .map_err(|_| MissionsError::Internal("busy set".into()))?;
                if busy.contains(&robot) {
                    continue;
                }
            }
            let Some(mission) = self.store.dispatch_next(robot).await? else {
                continue;
            };
            if let Ok(mut b) = self.busy.lock() {
                b.insert(robot);
            }
            let (tx, rx) = watch::channel(false);
            let (pause_tx, pause_rx) = watch::channel(false);
            if let Ok(mut c) = self.cancels.lock() {
                c.insert(mission, (tx, robot, pause_tx));
            }
            let me = self.clone();
            let task = tokio::spawn(async move {
                let end = me.run_mission(mission, robot, rx, pause_rx).await;
                let (state, reason, message) = match end {
                    Ok(t) => t,
                    Err(e) => (MissionState::Failed, e.to_string(), format!("failed: {e}")),
                };
                let reason = (state == MissionState::Failed).then_some(reason.as_str());
                if let Err(e) = me.store.transition(mission, state, &message, reason).await {
                    tracing::error!(%mission, error = %e, "recording the mission's end failed");
                }
                if let Ok(mut c) = me.cancels.lock() {
                    c.remove(&mission);
                }
                if let Ok(mut b) = me.busy.lock() {
                    b.remove(&robot);
                }
                me.wake.notify_one();
            });
            if let Ok(mut t) = self.tasks.lock() {
                t.retain(|h| !h.is_finished());
                t.push(task.abort_handle());
            }
        }
        Ok(())
    }

    async fn run_mission(
        &self,
        mission: Uuid,
        robot: Uuid,
        cancel: watch::Receiver<bool>,
        pause: watch::Receiver<bool>,
    ) -> Result<(MissionState, String, String), MissionsError> {
        let (_, m) = self
            .store
            .mission_any(mission)
            .await?
            .ok_or_else(|| MissionsError::NotFound("mission".into()))?;
        if self.store.cancel_requested(mission).await? {
            return Ok((
                MissionState::Cancelled,
                String::new(),
                "cancelled before it ran".into(),
            ));
        }
        let slot = self
            .hub
            .slot(robot)
            .ok_or_else(|| MissionsError::Internal("dispatched to a robot never seen".into()))?;
        let mut body = match RobotBody::start(
            slot,
            self.store.clone(),
            mission,
            m.instruction.clone(),
            m.parameters.max_actions,
            cancel.clone(),
            self.body.clone(),
            Some(self.services.place.clone()),
            pause,
        )
        .await
        {
            Ok(b) => b,
            Err(MissionsError::LinkLost) => {
                let r = "robot link lost before the mission started, beyond the grace period"
                    .to_string();
                return Ok((MissionState::Failed, r.clone(), r));
            }
            Err(e) => return Err(e),
        };
        self.store
            .transition(mission, MissionState::Running, "running", None)
            .await?;
        let mut sink = MissionSink {
            store: self.store.clone(),
            mission,
            anchors: 0,
            executed: body.executed.clone(),
            graph: body.anchors.clone(),
        };
        let mut services = self.services.clone();
        let cfg = m.parameters.agent_config();
        let out =
            navi_orchestrator::run_episode_with(&mut body, &mut services, &cfg, &mut sink, &[])
                .await;
        let used = body.executed.load(Ordering::SeqCst);
        self.store.set_actions_used(mission, used).await?;
        if *cancel.borrow() {
            return Ok((
                MissionState::Cancelled,
                String::new(),
                format!("cancelled after {used} actions; the robot was told to stop"),
            ));
        }
        Ok(match out {
            Ok(o) if o.stop_called => (
                MissionState::Succeeded,
                String::new(),
                format!(
                    "the agent committed the terminal sub-goal and stopped ({}/{} sub-goals, {used} actions)",
                    o.committed, o.sub_goals
                ),
            ),
            Ok(o) => {
                let r = format!(
                    "the agent did not reach the goal: {}/{} sub-goals committed when the budget ran out ({used} actions, {} cycles)",
                    o.committed, o.sub_goals, o.cycles
                );
                (MissionState::Failed, r.clone(), r)
            }
            Err(e) => {
                let text = e.to_string();
                let r = if text.contains(LINK_LOST) {
                    text
                } else {
                    format!("the agent stopped on an error: {text}")
                };
                (MissionState::Failed, r.clone(), r)
            }
        })
    }
}

/// Mission progress from each cycle of the loop.
struct MissionSink {
    store: MissionStore,
    mission: Uuid,
    anchors: u32,
    executed: Arc<AtomicU32>,
    /// The body's copy of the anchors, for relocalisation after a reconnection.
    graph: Arc<Mutex<Vec<navi_proto::v1::AnchorCandidate>>>,
}

#[tonic::async_trait]
impl CycleSink for MissionSink {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String> {
        self.commit_with(record, &CycleExtras::default()).await
    }

    async fn commit_with(
        &mut self,
        record: &CycleRecord,
        _extras: &CycleExtras,
    ) -> Result<(), String> {
        self.anchors += record.anchors.len() as u32;
        if let Ok(mut g) = self.graph.lock() {
            for a in &record.anchors {
                if let Ok(d) = <navi_proto::v1::VisitDescriptor as prost::Message>::decode(
                    a.descriptor.as_slice(),
                ) {
                    g.push(navi_proto::v1::AnchorCandidate {
                        anchor_id: a.anchor_id.clone(),
                        canonical: Some(d),
                    });
                }
            }
        }
        let decisions: Vec<String> = record
            .decisions
            .iter()
            .take(8)
            .map(|d| format!("{} {}", d.kind, d.outcome))
            .collect();
        let p = Progress {
            current_sub_goal: record.sub_goal_index,
            anchors: self.anchors,
            actions_used: self.executed.load(Ordering::SeqCst),
            new_anchors: record
                .anchors
                .iter()
                .map(|a| GraphAnchorIn {
                    anchor_id: a.anchor_id.clone(),
                    description: a.description.clone(),
                    thumbnail_jpeg: a.views_jpeg.first().cloned().unwrap_or_default(),
                })
                .collect(),
            new_edges: record
                .edges
                .iter()
                .map(|e| GraphEdge {
                    from_anchor: e.from_anchor.clone(),
                    to_anchor: e.to_anchor.clone(),
                    actions: e.actions.len() as u32,
                })
                .collect(),
            message: format!(
                "cycle {}: sub-goal {}, {} anchors, {} actions; {}",
                record.cycle,
                record.sub_goal_index,
                self.anchors,
                self.executed.load(Ordering::SeqCst),
                decisions.join(", ")
            ),
        };
        self.store
            .progress(self.mission, &p)
            .await
            .map_err(|e| e.to_string())
    }
}
