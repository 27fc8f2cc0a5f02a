//! The robot link: robots connect outbound with `RobotLink.Open` (hello with their
//! credential, factsheet, then frames and action acknowledgements) and receive
//! actions, instant actions and heartbeats. The [`Hub`] keeps one slot per robot:
//! its connection state (ONLINE / OFFLINE / CONNECTIONBROKEN), the sender of the
//! current connection, the latest frame and the latest acknowledgement. A robot only
//! ever sends RGB (JPEG), its factsheet and acks; nothing else has a field here.

use crate::MissionsError;
use crate::store::MissionStore;
use navi_domain::{BodySpec, ImageLimits};
use navi_proto::v1;
use navi_proto::v1::robot_message::Msg as In;
use navi_proto::v1::server_message::Msg as Out;
use std::collections::HashMap;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Notify, mpsc, watch};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};
use uuid::Uuid;

#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// How long a mission waits for a broken link to come back before it fails.
    pub grace: Duration,
    pub heartbeat_interval: Duration,
    /// A link that sends nothing for this long is broken.
    pub heartbeat_timeout: Duration,
    /// Time for a connecting robot to send hello and factsheet.
    pub handshake_timeout: Duration,
    pub frame_limits: ImageLimits,
    /// Outbound messages buffered per connection.
    pub outbound_queue: usize,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            grace: Duration::from_secs(30),
            heartbeat_interval: Duration::from_secs(1),
            heartbeat_timeout: Duration::from_secs(5),
            handshake_timeout: Duration::from_secs(10),
            frame_limits: ImageLimits {
                max_width: 1920,
                max_height: 1920,
                max_bytes: 4 * 1024 * 1024,
            },
            outbound_queue: 64,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum ConnState {
    Online,
    Offline,
    Connectionbroken,
}

impl ConnState {
    pub fn wire(self) -> v1::ConnectionState {
        match self {
            ConnState::Online => v1::ConnectionState::Online,
            ConnState::Offline => v1::ConnectionState::Offline,
            ConnState::Connectionbroken => v1::ConnectionState::Connectionbroken,
        }
    }
}

/// The connection state with the generation of the connection it describes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkStatus {
    pub state: ConnState,
    pub generation: u64,
}

/// A decoded frame (raw RGB) and the action it follows.
#[derive(Debug, Clone)]
pub struct FrameIn {
    pub after_action_seq: u64,
    pub image: v1::Image,
    pub generation: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AckIn {
    pub action_seq: u64,
    pub executed: bool,
}

struct Conn {
    generation: u64,
    tx: mpsc::Sender<Result<v1::ServerMessage, Status>>,
    seq: Arc<AtomicU64>,
}

pub struct RobotSlot {
    pub robot_id: Uuid,
    pub tenant_id: Uuid,
    status: watch::Sender<LinkStatus>,
    frame: watch::Sender<Option<FrameIn>>,
    ack: watch::Sender<Option<AckIn>>,
    spec: Mutex<Option<BodySpec>>,
    conn: Mutex<Option<Conn>>,
    /// The newest action seq the robot acknowledged.
    last_acked: AtomicU64,
    /// The newest action seq sent to the robot (action seqs never repeat per robot
    /// within this process).
    pub next_action_seq: AtomicU64,
}

impl RobotSlot {
    pub fn status(&self) -> watch::Receiver<LinkStatus> {
        self.status.subscribe()
    }
    pub fn frames(&self) -> watch::Receiver<Option<FrameIn>> {
        self.frame.subscribe()
    }
    pub fn acks(&self) -> watch::Receiver<Option<AckIn>> {
        self.ack.subscribe()
    }
    pub fn spec(&self) -> Option<BodySpec> {
        self.spec.lock().ok().and_then(|s| *s)
    }
    pub fn state(&self) -> ConnState {
        self.status.borrow().state
    }

    /// Sends `msg` on the current connection; false when there is none or it is full
    /// (the caller waits for a reconnect and sends again).
    pub fn send(&self, msg: Out) -> bool {
        let Ok(conn) = self.conn.lock() else {
            return false;
        };
        let Some(c) = conn.as_ref() else {
            return false;
        };
        let seq = c.seq.fetch_add(1, Ordering::SeqCst) + 1;
        c.tx.try_send(Ok(v1::ServerMessage {
            seq,
            msg: Some(msg),
        }))
        .is_ok()
    }
}

/// Every robot slot of this process.
pub struct Hub {
    pub store: MissionStore,
    pub cfg: LinkConfig,
    slots: Mutex<HashMap<Uuid, Arc<RobotSlot>>>,
    generations: AtomicU64,
    /// Woken when a robot comes online (the dispatcher looks for work).
    pub online: Arc<Notify>,
}

impl Hub {
    pub fn new(store: MissionStore, cfg: LinkConfig) -> Arc<Hub> {
        Arc::new(Hub {
            store,
            cfg,
            slots: Mutex::new(HashMap::new()),
            generations: AtomicU64::new(0),
            online: Arc::new(Notify::new()),
        })
    }

    pub fn slot(&self, robot: Uuid) -> Option<Arc<RobotSlot>> {
        self.slots.lock().ok()?.get(&robot).cloned()
    }

    pub fn state_of(&self, robot: Uuid) -> ConnState {
        self.slot(robot)
            .map(|s| s.state())
            .unwrap_or(ConnState::Offline)
    }

    /// Ends every robot link with UNAVAILABLE (shutdown): the robots reconnect to the
    /// next process.
    pub fn close_all(&self) {
        let slots: Vec<Arc<RobotSlot>> = match self.slots.lock() {
            Ok(m) => m.values().cloned().collect(),
            Err(_) => return,
        };
        for slot in slots {
            if let Ok(mut c) = slot.conn.lock()
                && let Some(conn) = c.take()
            {
                let _ = conn
                    .tx
                    .try_send(Err(Status::unavailable("orchestrator shutting down")));
            }
            slot.status.send_modify(|s| s.state = ConnState::Offline);
        }
    }

    pub fn spec_of(&self, robot: Uuid) -> Option<BodySpec> {
        self.slot(robot).and_then(|s| s.spec())
    }

    fn slot_or_new(&self, robot: Uuid, tenant: Uuid) -> Result<Arc<RobotSlot>, Status> {
        let mut m = self
            .slots
            .lock()
            .map_err(|_| Status::internal("robot slots poisoned"))?;
        Ok(m.entry(robot)
            .or_insert_with(|| {
                Arc::new(RobotSlot {
                    robot_id: robot,
                    tenant_id: tenant,
                    status: watch::channel(LinkStatus {
                        state: ConnState::Offline,
                        generation: 0,
                    })
                    .0,
                    frame: watch::channel(None).0,
                    ack: watch::channel(None).0,
                    spec: Mutex::new(None),
                    conn: Mutex::new(None),
                    last_acked: AtomicU64::new(0),
                    next_action_seq: AtomicU64::new(0),
                })
            })
            .clone())
    }
}

fn factsheet_spec(f: &v1::Factsheet, limits: &ImageLimits) -> Result<BodySpec, Status> {
    let bad = |m: &str| Err(Status::invalid_argument(format!("factsheet: {m}")));
    if !(f.hfov_deg > 1.0 && f.hfov_deg < 180.0) {
        return bad("hfov_deg must be within (1, 180)");
    }
    if f.image_width == 0 || f.image_height == 0 {
        return bad("image_width and image_height must be positive");
    }
    if f.image_width > limits.max_width || f.image_height > limits.max_height {
        return bad(&format!(
            "image size {}x{} exceeds {}x{}",
            f.image_width, f.image_height, limits.max_width, limits.max_height
        ));
    }
    if !(f.forward_step_m > 0.0 && f.forward_step_m <= 5.0) {
        return bad("forward_step_m must be within (0, 5]");
    }
    if !(f.turn_step_deg > 0.0 && f.turn_step_deg <= 90.0) {
        return bad("turn_step_deg must be within (0, 90]");
    }
    if !(f.camera_height_m > 0.0 && f.camera_height_m <= 3.0) {
        return bad("camera_height_m must be within (0, 3]");
    }
    Ok(BodySpec {
        hfov_deg: f.hfov_deg,
        image_width: f.image_width,
        image_height: f.image_height,
        forward_step_m: f.forward_step_m,
        turn_step_deg: f.turn_step_deg,
        // The mission's own budget replaces it.
        max_actions: 0,
        camera_height_m: f.camera_height_m,
    })
}

/// Validates a robot frame (JPEG of the factsheet's size, within the limits) and
/// decodes it to raw RGB off the runtime.
async fn decode_frame(
    img: v1::Image,
    spec: &BodySpec,
    limits: &ImageLimits,
) -> Result<v1::Image, Status> {
    if img.encoding != v1::ImageEncoding::Jpeg as i32 {
        return Err(Status::invalid_argument("frame: robots send JPEG frames"));
    }
    if img.data.len() > limits.max_bytes {
        return Err(Status::out_of_range(format!(
            "frame: {} bytes exceed the limit of {} bytes",
            img.data.len(),
            limits.max_bytes
        )));
    }
    if img.width != spec.image_width || img.height != spec.image_height {
        return Err(Status::invalid_argument(format!(
            "frame: {}x{} is not the factsheet's {}x{}",
            img.width, img.height, spec.image_width, spec.image_height
        )));
    }
    let enc = navi_domain::EncodedImage::try_from(img)
        .map_err(|e| Status::invalid_argument(format!("frame: {e}")))?;
    let limits = *limits;
    let rgb = tokio::task::spawn_blocking(move || navi_vision::decode(&enc, &limits))
        .await
        .map_err(|e| Status::internal(e.to_string()))?
        .map_err(|e| match e {
            navi_vision::VisionError::OpenCv(e) => {
                // OpenCV's text (assertions, source lines) is for our logs only.
                tracing::error!(error = %e, "opencv failed on a robot frame");
                Status::internal("image processing failed")
            }
            e => Status::invalid_argument(format!("frame: {e}")),
        })?;
    Ok(v1::Image::from(navi_domain::EncodedImage::from_rgb(rgb)))
}

pub struct LinkService {
    pub hub: Arc<Hub>,
}

type OutStream = Pin<Box<dyn Stream<Item = Result<v1::ServerMessage, Status>> + Send>>;

async fn next_msg(
    inbound: &mut Streaming<v1::RobotMessage>,
    timeout: Duration,
    what: &str,
) -> Result<v1::RobotMessage, Status> {
    match tokio::time::timeout(timeout, inbound.next()).await {
        Err(_) => Err(Status::deadline_exceeded(format!("no {what} in time"))),
        Ok(None) => Err(Status::cancelled(format!("stream ended before {what}"))),
        Ok(Some(m)) => m,
    }
}

#[tonic::async_trait]
impl v1::robot_link_server::RobotLink for LinkService {
    type OpenStream = OutStream;

    async fn open(
        &self,
        request: Request<Streaming<v1::RobotMessage>>,
    ) -> Result<Response<Self::OpenStream>, Status> {
        let hub = self.hub.clone();
        let cfg = hub.cfg.clone();
        let mut inbound = request.into_inner();
        let hello = next_msg(&mut inbound, cfg.handshake_timeout, "hello").await?;
        let mut last_seq = hello.seq;
        let Some(In::Hello(h)) = hello.msg else {
            return Err(Status::invalid_argument("the first message must be hello"));
        };
        let unauth = || Status::unauthenticated("unknown robot or bad credential");
        let robot_id = Uuid::parse_str(&h.robot_id).map_err(|_| unauth())?;
        let row = hub
            .store
            .robot_by_id(robot_id)
            .await
            .map_err(|e| e.status())?
            .ok_or_else(unauth)?;
        let (cred, hash) = (h.credential.clone(), row.credential_hash.clone());
        if cred.len() > 256
            || !tokio::task::spawn_blocking(move || crate::auth::verify_secret(&cred, &hash))
                .await
                .map_err(|e| Status::internal(e.to_string()))?
        {
            return Err(unauth());
        }
        let fs = next_msg(&mut inbound, cfg.handshake_timeout, "factsheet").await?;
        if fs.seq <= last_seq {
            return Err(Status::invalid_argument("message seq must increase"));
        }
        last_seq = fs.seq;
        let Some(In::Factsheet(f)) = fs.msg else {
            return Err(Status::invalid_argument(
                "the second message must be the factsheet",
            ));
        };
        let spec = factsheet_spec(&f, &cfg.frame_limits)?;
        let fs_json = serde_json::json!({
            "hfov_deg": f.hfov_deg, "image_width": f.image_width, "image_height": f.image_height,
            "forward_step_m": f.forward_step_m, "turn_step_deg": f.turn_step_deg,
            "camera_height_m": f.camera_height_m,
        });
        hub.store
            .set_factsheet(robot_id, &fs_json)
            .await
            .map_err(|e| e.status())?;

        let slot = hub.slot_or_new(robot_id, row.tenant_id)?;
        let generation = hub.generations.fetch_add(1, Ordering::SeqCst) + 1;
        let (tx, rx) = mpsc::channel(cfg.outbound_queue.max(4));
        let seq = Arc::new(AtomicU64::new(0));
        let session_id = Uuid::new_v4().to_string();
        {
            let mut c = slot
                .conn
                .lock()
                .map_err(|_| Status::internal("robot slot poisoned"))?;
            // A newer connection replaces the old one (its sender is dropped).
            *c = Some(Conn {
                generation,
                tx: tx.clone(),
                seq: seq.clone(),
            });
            if let Ok(mut s) = slot.spec.lock() {
                *s = Some(spec);
            }
        }
        let first = seq.fetch_add(1, Ordering::SeqCst) + 1;
        tx.try_send(Ok(v1::ServerMessage {
            seq: first,
            msg: Some(Out::Welcome(v1::Welcome {
                session_id: session_id.clone(),
                resume_from_seq: slot.last_acked.load(Ordering::SeqCst),
            })),
        }))
        .map_err(|_| Status::internal("welcome not queued"))?;
        slot.status.send_replace(LinkStatus {
            state: ConnState::Online,
            generation,
        });
        tracing::info!(%robot_id, generation, "robot online");
        hub.online.notify_one();

        // Heartbeats to the robot while this connection is current.
        let hb_slot = slot.clone();
        let hb_tx = tx.clone();
        let hb_seq = seq.clone();
        let interval = cfg.heartbeat_interval;
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(interval);
            loop {
                tick.tick().await;
                let s = *hb_slot.status.borrow();
                if s.generation != generation || s.state != ConnState::Online || hb_tx.is_closed() {
                    break;
                }
                let now = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_millis() as u64)
                    .unwrap_or(0);
                let s = hb_seq.fetch_add(1, Ordering::SeqCst) + 1;
                // A full queue skips a heartbeat; the robot's own timeout is longer.
                let _ = hb_tx.try_send(Ok(v1::ServerMessage {
                    seq: s,
                    msg: Some(Out::Heartbeat(v1::Heartbeat { sent_unix_ms: now })),
                }));
            }
        });

        // The reader: frames and acks in, until the stream ends, breaks or times out.
        let rd_slot = slot.clone();
        drop(tx);
        let err_tx = {
            let c = slot
                .conn
                .lock()
                .map_err(|_| Status::internal("robot slot poisoned"))?;
            c.as_ref().map(|c| c.tx.clone())
        };
        tokio::spawn(async move {
            let end = read_loop(
                &mut inbound,
                &rd_slot,
                &cfg,
                spec,
                generation,
                &mut last_seq,
            )
            .await;
            let state = match &end {
                Ok(()) => ConnState::Offline,
                Err(_) => ConnState::Connectionbroken,
            };
            if let Err(status) = &end {
                tracing::warn!(%robot_id, generation, error = %status.message(), "robot link broken");
                if let Some(t) = &err_tx {
                    let _ = t.try_send(Err(status.clone()));
                }
            }
            if let Ok(mut c) = rd_slot.conn.lock()
                && c.as_ref().map(|c| c.generation) == Some(generation)
            {
                *c = None;
            }
            rd_slot.status.send_if_modified(|s| {
                if s.generation == generation {
                    s.state = state;
                    true
                } else {
                    false
                }
            });
        });
        let out = tokio_stream::wrappers::ReceiverStream::new(rx);
        Ok(Response::new(Box::pin(out)))
    }
}

async fn read_loop(
    inbound: &mut Streaming<v1::RobotMessage>,
    slot: &RobotSlot,
    cfg: &LinkConfig,
    spec: BodySpec,
    generation: u64,
    last_seq: &mut u64,
) -> Result<(), Status> {
    loop {
        if slot.status.borrow().generation != generation {
            // Replaced by a newer connection.
            return Ok(());
        }
        let msg = match tokio::time::timeout(cfg.heartbeat_timeout, inbound.next()).await {
            Err(_) => {
                return Err(Status::deadline_exceeded(
                    "robot sent nothing within the heartbeat timeout",
                ));
            }
            Ok(None) => return Ok(()),
            Ok(Some(Err(e))) => return Err(e),
            Ok(Some(Ok(m))) => m,
        };
        if msg.seq <= *last_seq {
            // A duplicate (or replay): already handled.
            tracing::debug!(
                seq = msg.seq,
                last = *last_seq,
                "duplicate robot message dropped"
            );
            continue;
        }
        if msg.seq > *last_seq + 1 {
            tracing::warn!(seq = msg.seq, last = *last_seq, "gap in robot message seq");
        }
        *last_seq = msg.seq;
        match msg.msg {
            Some(In::Frame(f)) => {
                let img = f
                    .rgb
                    .ok_or_else(|| Status::invalid_argument("frame without rgb"))?;
                let image = decode_frame(img, &spec, &cfg.frame_limits).await?;
                slot.frame.send_replace(Some(FrameIn {
                    after_action_seq: f.after_action_seq,
                    image,
                    generation,
                }));
            }
            Some(In::Ack(a)) => {
                let sent = slot.next_action_seq.load(Ordering::SeqCst);
                if a.action_seq == 0 || a.action_seq > sent {
                    return Err(Status::invalid_argument(format!(
                        "ack of action {} that was never sent (last sent {sent})",
                        a.action_seq
                    )));
                }
                slot.last_acked.fetch_max(a.action_seq, Ordering::SeqCst);
                slot.ack.send_replace(Some(AckIn {
                    action_seq: a.action_seq,
                    executed: a.executed,
                }));
            }
            Some(In::Heartbeat(_)) => {}
            Some(In::Hello(_)) | Some(In::Factsheet(_)) => {
                return Err(Status::invalid_argument(
                    "hello and factsheet are sent once, first",
                ));
            }
            None => return Err(Status::invalid_argument("empty robot message")),
        }
    }
}

impl MissionsError {
    pub fn status(&self) -> Status {
        crate::errors::grpc_status(self)
    }
}

/// Opens a ServerMessage order for action `seq`.
pub fn order(seq: u64, action: navi_domain::Action, mission: Uuid) -> Out {
    Out::Action(v1::ActionOrder {
        action_seq: seq,
        action: v1::Action::from(action) as i32,
        mission_id: mission.to_string(),
    })
}

pub fn instant(kind: v1::InstantActionKind, mission: Uuid) -> Out {
    Out::Instant(v1::InstantAction {
        kind: kind as i32,
        mission_id: mission.to_string(),
    })
}

/// Waits until the slot's connection is `Online`, at most until `deadline`.
pub async fn wait_online(
    status: &mut watch::Receiver<LinkStatus>,
    deadline: tokio::time::Instant,
) -> Result<LinkStatus, MissionsError> {
    loop {
        let s = *status.borrow_and_update();
        if s.state == ConnState::Online {
            return Ok(s);
        }
        match tokio::time::timeout_at(deadline, status.changed()).await {
            Err(_) => return Err(MissionsError::LinkLost),
            Ok(Err(_)) => return Err(MissionsError::LinkLost),
            Ok(Ok(())) => {}
        }
    }
}
