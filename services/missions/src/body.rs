//! [`RobotBody`]: the loop's [`Body`] over a robot link. Each action goes out as an
//! order with a sequence number; the body waits for the frame that follows it. A
//! broken link pauses the mission until the robot is back (then the same order is
//! sent again: the robot executes a seq once and answers a repeat with its current
//! frame) or the grace period ends. Cancellation is checked at every step.

use crate::MissionsError;
use crate::link::{self, ConnState, RobotSlot};
use crate::store::{MissionState, MissionStore};
use navi_domain::{Action, BodySpec};
use navi_orchestrator::body::{Body, BodyError};
use navi_proto::v1;
use navi_proto::v1::place_client::PlaceClient;
use navi_service::runner::Channel;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;
use tokio::sync::watch;
use uuid::Uuid;

#[derive(Debug, Clone)]
pub struct BodyConfig {
    pub grace: Duration,
    /// Without a frame for this long the order is sent again (a dropped frame).
    pub resend_after: Duration,
    /// Orders sent per action before the robot counts as unresponsive.
    pub max_sends: u32,
}

impl Default for BodyConfig {
    fn default() -> Self {
        BodyConfig {
            grace: Duration::from_secs(30),
            resend_after: Duration::from_secs(3),
            max_sends: 5,
        }
    }
}

pub struct RobotBody {
    slot: Arc<RobotSlot>,
    store: MissionStore,
    mission: Uuid,
    instruction: String,
    spec: BodySpec,
    frame: v1::Image,
    remaining: u32,
    over: bool,
    cancel: watch::Receiver<bool>,
    cfg: BodyConfig,
    /// Actions executed, for the mission's progress.
    pub executed: Arc<AtomicU32>,
    /// The mission's anchors so far (filled by the mission's cycle sink), against
    /// which the body relocalises after a reconnection.
    pub anchors: Arc<std::sync::Mutex<Vec<v1::AnchorCandidate>>>,
    place: Option<PlaceClient<Channel>>,
    /// Set by a reconnection; the next completed action is followed by a full turn
    /// in place (six views) and an association against `anchors`.
    relocalise: bool,
    /// Held by the operator: no order goes out while true.
    pause: watch::Receiver<bool>,
}

fn cancelled() -> BodyError {
    BodyError::Rpc(tonic::Status::cancelled("mission cancelled"))
}

/// The message of the error a lost link ends the episode with.
pub const LINK_LOST: &str = "robot link lost";

impl RobotBody {
    /// A body on the robot of `slot`, starting from its latest frame.
    #[allow(clippy::too_many_arguments)]
    pub async fn start(
        slot: Arc<RobotSlot>,
        store: MissionStore,
        mission: Uuid,
        instruction: String,
        max_actions: u32,
        cancel: watch::Receiver<bool>,
        cfg: BodyConfig,
        place: Option<PlaceClient<Channel>>,
        pause: watch::Receiver<bool>,
    ) -> Result<RobotBody, MissionsError> {
        let mut status = slot.status();
        let deadline = tokio::time::Instant::now() + cfg.grace;
        link::wait_online(&mut status, deadline).await?;
        let mut spec = slot
            .spec()
            .ok_or_else(|| MissionsError::Internal("robot online without a factsheet".into()))?;
        spec.max_actions = max_actions;
        let mut frames = slot.frames();
        let frame = loop {
            if let Some(f) = frames.borrow_and_update().as_ref() {
                break f.image.clone();
            }
            tokio::time::timeout_at(deadline, frames.changed())
                .await
                .map_err(|_| MissionsError::Internal("the robot sent no frame".into()))?
                .map_err(|_| MissionsError::LinkLost)?;
        };
        Ok(RobotBody {
            slot,
            store,
            mission,
            instruction,
            spec,
            frame,
            remaining: max_actions,
            over: false,
            cancel,
            cfg,
            executed: Arc::new(AtomicU32::new(0)),
            anchors: Arc::new(std::sync::Mutex::new(Vec::new())),
            place,
            relocalise: false,
            pause,
        })
    }

    /// Waits for the link to be back within the grace period, pausing the mission
    /// meanwhile.
    async fn ride_out_break(&mut self) -> Result<(), BodyError> {
        let grace_s = self.cfg.grace.as_secs_f64();
        let _ = self
            .store
            .transition(
                self.mission,
                MissionState::Paused,
                &format!(
                    "robot link {:?}: paused, waiting up to {grace_s} s for the robot",
                    self.slot.state()
                ),
                None,
            )
            .await;
        let deadline = tokio::time::Instant::now() + self.cfg.grace;
        let mut status = self.slot.status();
        let back = tokio::select! {
            r = link::wait_online(&mut status, deadline) => r,
            _ = wait_cancel(&mut self.cancel) => return Err(cancelled()),
        };
        match back {
            Ok(_) => {
                self.relocalise = true;
                let _ = self
                    .store
                    .transition(
                        self.mission,
                        MissionState::Running,
                        "robot link back within the grace period: resumed",
                        None,
                    )
                    .await;
                Ok(())
            }
            Err(_) => Err(BodyError::Rpc(tonic::Status::unavailable(format!(
                "{LINK_LOST}: no reconnection within the grace period of {grace_s} s"
            )))),
        }
    }
}

async fn wait_cancel(cancel: &mut watch::Receiver<bool>) {
    loop {
        if *cancel.borrow_and_update() {
            return;
        }
        if cancel.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}

#[tonic::async_trait]
impl Body for RobotBody {
    fn spec(&self) -> BodySpec {
        self.spec
    }
    fn instruction(&self) -> &str {
        &self.instruction
    }
    fn frame(&self) -> &v1::Image {
        &self.frame
    }
    fn actions_remaining(&self) -> u32 {
        self.remaining
    }
    fn episode_over(&self) -> bool {
        self.over
    }

    async fn act(&mut self, action: Action) -> Result<&v1::Image, BodyError> {
        self.step(action).await?;
        if self.relocalise && !self.over {
            self.relocalise = false;
            self.relocalise_here().await?;
        }
        Ok(&self.frame)
    }
}

impl RobotBody {
    /// After a reconnection: a full turn in place (the heading the loop tracks is
    /// unchanged), the six views as a visit, and Place.Associate against the
    /// mission's anchors. The result is a mission event; the loop goes on from the
    /// same heading with the frame after the turn.
    async fn relocalise_here(&mut self) -> Result<(), BodyError> {
        let per_view = (60.0 / self.spec.turn_step_deg).round().max(1.0) as u32;
        let candidates = self.anchors.lock().map(|a| a.clone()).unwrap_or_default();
        let Some(mut place) = self.place.clone() else {
            return Ok(());
        };
        if candidates.is_empty() || self.remaining <= 6 * per_view {
            self.note("reconnected: no relocalisation (no anchor yet, or too few actions left)")
                .await;
            return Ok(());
        }
        let mut views = vec![v1::View {
            image: Some(self.frame.clone()),
            yaw_in_scan_deg: 0.0,
        }];
        for k in 1..=6u32 {
            for _ in 0..per_view {
                self.step(Action::TurnLeft).await?;
                if self.over {
                    return Ok(());
                }
            }
            if k < 6 {
                views.push(v1::View {
                    image: Some(self.frame.clone()),
                    yaw_in_scan_deg: f64::from(k * 60),
                });
            }
        }
        let visit = place
            .build_visit(v1::BuildVisitRequest {
                scan: Some(v1::Scan { views }),
                semantics: None,
            })
            .await?
            .into_inner()
            .visit;
        let assoc = place
            .associate(v1::AssociateRequest { visit, candidates })
            .await?
            .into_inner();
        use v1::associate_response::Decision;
        let what = match assoc.decision {
            Some(Decision::Same(s)) => format!(
                "SAME as anchor {} (view shift {})",
                s.anchor_id, s.view_shift
            ),
            Some(Decision::NewPlace(_)) => "NEW: not at a known anchor".to_string(),
            Some(Decision::Ambiguous(a)) => {
                format!("AMBIGUOUS between {}", a.anchor_ids.join(", "))
            }
            None => "no decision".to_string(),
        };
        self.note(&format!(
            "relocalised after the reconnection by place association: {what}"
        ))
        .await;
        Ok(())
    }

    async fn note(&self, message: &str) {
        if let Err(e) = self.store.note(self.mission, message).await {
            tracing::warn!(mission = %self.mission, error = %e, "mission event not recorded");
        }
    }

    async fn step(&mut self, action: Action) -> Result<(), BodyError> {
        while *self.pause.borrow_and_update() {
            tokio::select! {
                r = self.pause.changed() => {
                    if r.is_err() {
                        break;
                    }
                }
                _ = wait_cancel(&mut self.cancel) => return Err(cancelled()),
            }
        }
        if *self.cancel.borrow() {
            return Err(cancelled());
        }
        if self.over {
            return Err(BodyError::Rpc(tonic::Status::failed_precondition(
                "episode_over",
            )));
        }
        let seq = self.slot.next_action_seq.fetch_add(1, Ordering::SeqCst) + 1;
        let mut status = self.slot.status();
        let mut frames = self.slot.frames();
        let mut sends = 0u32;
        'send: loop {
            if status.borrow_and_update().state != ConnState::Online {
                self.ride_out_break().await?;
                continue;
            }
            if let Some(f) = frames.borrow_and_update().as_ref()
                && f.after_action_seq == seq
            {
                self.frame = f.image.clone();
                break;
            }
            if sends >= self.cfg.max_sends {
                return Err(BodyError::Rpc(tonic::Status::deadline_exceeded(format!(
                    "the robot answered none of {sends} orders of action {seq}"
                ))));
            }
            sends += 1;
            let _ = self.slot.send(link::order(seq, action, self.mission));
            let resend = tokio::time::sleep(self.cfg.resend_after);
            tokio::pin!(resend);
            loop {
                tokio::select! {
                    r = frames.changed() => {
                        if r.is_err() {
                            return Err(BodyError::Rpc(tonic::Status::unavailable(LINK_LOST)));
                        }
                        let got = frames.borrow_and_update().as_ref()
                            .filter(|f| f.after_action_seq == seq)
                            .map(|f| f.image.clone());
                        if let Some(img) = got {
                            self.frame = img;
                            break 'send;
                        }
                    }
                    r = status.changed() => {
                        if r.is_err() {
                            return Err(BodyError::Rpc(tonic::Status::unavailable(LINK_LOST)));
                        }
                        // Re-evaluate: a break pauses, a new connection gets the order again.
                        continue 'send;
                    }
                    _ = wait_cancel(&mut self.cancel) => return Err(cancelled()),
                    _ = &mut resend => continue 'send,
                }
            }
        }
        self.remaining = self.remaining.saturating_sub(1);
        self.executed.fetch_add(1, Ordering::SeqCst);
        if action == Action::Stop || self.remaining == 0 {
            self.over = true;
        }
        Ok(())
    }
}
