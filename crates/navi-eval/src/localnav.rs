//! LocalNav's evaluation in the built-in simulator (evaluator side).
//!
//! Each segment: a body is placed in a generated world, a target is chosen in its
//! rendered view with the simulator's privileged labels and depth (a doorway's
//! floor, the floor at the foot of an object, a corridor floor point, open floor),
//! and the segment runs through the real LocalNav gRPC service, which receives only
//! the RGB frames rendered as the body executes its commands. Privileged data is
//! used to choose the target and to measure the outcome, never sent to the service.
//!
//! Measured: arrival rate; for arrivals the gap between the body and the target's
//! floor point (a floor point leaves the bottom of a level camera at
//! `camera_height / tan(vfov / 2)`, 1.25 m for the default camera) and the lateral
//! error (the target's distance from the body's heading line).

pub mod bench;

pub use bench::bench;

use navi_domain::{FailureReason, SegmentOutcome};
use navi_episodes::route::RoomType;
use navi_localnav::wire::{Reply, failure_reason_to_wire};
use navi_localnav::{LocalNavConfig, LocalNavError, LocalNavService};
use navi_proto::v1;
use navi_proto::v1::local_nav_client::LocalNavClient;
use navi_world::labels::{CATEGORIES, LABEL_FLOOR, LABEL_OBJECT_BASE};
use navi_world::{MotionConfig, Pose, RenderConfig, Renderer, World, WorldConfig, WorldKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Instant;
use tonic::transport::Channel;

/// What an evaluation runs.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub segments: usize,
    pub seed: u64,
    pub width: usize,
    pub height: usize,
    pub hfov_deg: f32,
    pub camera_height_m: f32,
    pub forward_step_m: f32,
    pub turn_step_deg: f32,
    pub max_steps: u32,
    pub policy: String,
    /// Segments run in one generated world before the next is generated.
    pub segments_per_world: usize,
    /// Range of the target's floor distance from the body at the start.
    pub min_distance_m: f32,
    pub max_distance_m: f32,
    /// Segments in flight at once.
    pub concurrency: usize,
    /// Worlds painted in flat colours (`World::plain_surfaces`).
    pub plain_surfaces: bool,
    /// Bodies stop at contact instead of sliding along obstacles.
    pub stop_at_contact: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            segments: 200,
            seed: 7,
            width: 224,
            height: 224,
            hfov_deg: 90.0,
            camera_height_m: 1.25,
            forward_step_m: 0.25,
            turn_step_deg: 15.0,
            max_steps: 120,
            policy: "servo".into(),
            segments_per_world: 10,
            min_distance_m: 2.0,
            max_distance_m: 6.0,
            concurrency: 2,
            plain_surfaces: false,
            stop_at_contact: false,
        }
    }
}

impl EvalOptions {
    fn validate(&self) -> Result<(), LocalNavError> {
        let bad = |m: &str| Err(LocalNavError::Evaluation(m.to_string()));
        if self.segments == 0 || self.segments > 100_000 {
            return bad("segments must be within 1..=100000");
        }
        if self.segments_per_world == 0 || self.concurrency == 0 || self.concurrency > 64 {
            return bad("segments_per_world must be positive, concurrency within 1..=64");
        }
        if !(self.min_distance_m > 0.0 && self.min_distance_m < self.max_distance_m) {
            return bad("need 0 < min_distance_m < max_distance_m");
        }
        Ok(())
    }

    pub fn render(&self) -> RenderConfig {
        RenderConfig {
            width: self.width,
            height: self.height,
            hfov_deg: self.hfov_deg,
            camera_height_m: self.camera_height_m,
            noise_std: None,
            noise_seed: self.seed,
        }
    }

    pub fn motion(&self) -> MotionConfig {
        MotionConfig {
            forward_step_m: self.forward_step_m,
            turn_step_deg: self.turn_step_deg,
            actuation_noise: None,
            sliding: !self.stop_at_contact,
        }
    }

    /// Where a floor point leaves the bottom of the image (a level camera).
    pub fn expected_gap_m(&self) -> f32 {
        let f = self.width as f32 * 0.5 / (self.hfov_deg.to_radians() * 0.5).tan();
        let half_vfov = (self.height as f32 * 0.5 / f).atan();
        self.camera_height_m / half_vfov.tan()
    }
}

/// Kinds of target chosen in a view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetKind {
    Doorway,
    Object,
    Corridor,
    Floor,
}

impl TargetKind {
    pub const ALL: [TargetKind; 4] = [
        TargetKind::Doorway,
        TargetKind::Object,
        TargetKind::Corridor,
        TargetKind::Floor,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            TargetKind::Doorway => "doorway",
            TargetKind::Object => "object",
            TargetKind::Corridor => "corridor",
            TargetKind::Floor => "floor",
        }
    }
}

/// A target chosen with privileged data: the pixel sent to the service and the
/// floor point it shows.
#[derive(Debug, Clone, Copy)]
pub struct Target {
    pub kind: TargetKind,
    pub pixel: [u32; 2],
    pub floor_point: [f32; 3],
    pub distance_m: f32,
}

/// A simulated body with a camera (the environment side of a segment).
pub struct SimBody {
    world: Arc<World>,
    renderer: Renderer,
    motion: MotionConfig,
    pub pose: Pose,
    pub collisions: u32,
}

impl SimBody {
    pub fn new(
        world: Arc<World>,
        render: RenderConfig,
        motion: MotionConfig,
        pose: Pose,
    ) -> Result<Self, LocalNavError> {
        Ok(SimBody {
            world,
            renderer: Renderer::new(render).map_err(world_error)?,
            motion,
            pose,
            collisions: 0,
        })
    }

    /// Renders the current view and returns it as a raw RGB wire image.
    pub fn view(&mut self) -> v1::Image {
        let f = self.renderer.render(&self.world, &self.pose);
        v1::Image {
            encoding: v1::ImageEncoding::RawRgb8 as i32,
            width: f.width as u32,
            height: f.height as u32,
            data: f.rgb.clone(),
        }
    }

    pub fn act(&mut self, action: navi_domain::Action) {
        let a = match action {
            navi_domain::Action::Stop => navi_world::Action::Stop,
            navi_domain::Action::MoveForward => navi_world::Action::MoveForward,
            navi_domain::Action::TurnLeft => navi_world::Action::TurnLeft,
            navi_domain::Action::TurnRight => navi_world::Action::TurnRight,
        };
        let out = navi_world::step(self.world.nav(), &self.pose, a, &self.motion);
        self.collisions += u32::from(out.collided);
        self.pose = out.pose;
    }

    /// Chooses a target of kind `want` in the current view (privileged: labels and
    /// depth of the rendered frame, the world's portals and rooms).
    pub fn pick_target<R: Rng>(
        &mut self,
        want: TargetKind,
        opts: &EvalOptions,
        rng: &mut R,
    ) -> Option<Target> {
        let pose = self.pose;
        let hfov_deg = self.renderer.config().hfov_deg;
        let frame = self.renderer.render(&self.world, &pose);
        let (w, h) = (frame.width, frame.height);
        let f = w as f32 * 0.5 / (hfov_deg.to_radians() * 0.5).tan();
        let (cx, cy) = (w as f32 * 0.5, h as f32 * 0.5);
        let (sin, cos) = (pose.yaw_rad.sin(), pose.yaw_rad.cos());
        let margin = (w as f32 * 0.2) as usize;
        let nav = self.world.nav();
        let here = pose.position;
        let here_portal = self.world.portal_index_at(here[0], here[2]);
        let gap = opts.expected_gap_m();
        let mut candidates: Vec<Target> = Vec::new();
        for y in (cy as usize + 2)..h.saturating_sub(2) {
            for x in margin..w.saturating_sub(margin) {
                let i = y * w + x;
                if frame.labels[i] != LABEL_FLOOR || !frame.depth_m[i].is_finite() {
                    continue;
                }
                // Camera space (x right, z forward) to the world.
                let z = frame.depth_m[i];
                let xc = (x as f32 + 0.5 - cx) * z / f;
                let (dx, dz) = (xc * cos - z * sin, -xc * sin - z * cos);
                let p = [here[0] + dx, 0.0, here[2] + dz];
                let d = dx.hypot(dz);
                if d < opts.min_distance_m || d > opts.max_distance_m {
                    continue;
                }
                let kind = if self
                    .world
                    .portal_index_at(p[0], p[2])
                    .is_some_and(|pi| Some(pi) != here_portal)
                {
                    TargetKind::Doorway
                } else if (1..=3).any(|k| {
                    y >= k && {
                        let l = frame.labels[i - k * w];
                        l >= LABEL_OBJECT_BASE
                            && CATEGORIES
                                .get((l - LABEL_OBJECT_BASE) as usize)
                                .is_some_and(|c| c.is_obstacle())
                    }
                }) {
                    TargetKind::Object
                } else if self.world.room_at(p[0], p[2]) == Some(RoomType::Hallway) {
                    TargetKind::Corridor
                } else {
                    TargetKind::Floor
                };
                if kind != want && want != TargetKind::Floor {
                    continue;
                }
                // A straight approach to where arrival is expected must be walkable.
                let t = ((d - gap) / d).max(0.0);
                let stop = [here[0] + dx * t, 0.0, here[2] + dz * t];
                if !nav.is_navigable(stop[0], stop[2]) || !nav.line_of_sight(here, stop) {
                    continue;
                }
                candidates.push(Target {
                    kind,
                    pixel: [x as u32, y as u32],
                    floor_point: p,
                    distance_m: d,
                });
            }
        }
        if candidates.is_empty() {
            return None;
        }
        Some(candidates[rng.random_range(0..candidates.len())])
    }

    /// Outcome geometry: (gap, lateral, forward) of `target` from the body, metres.
    pub fn measure(&self, target: &Target) -> (f32, f32, f32) {
        let fwd = self.pose.forward();
        let dx = target.floor_point[0] - self.pose.position[0];
        let dz = target.floor_point[2] - self.pose.position[2];
        let forward = fwd[0] * dx + fwd[2] * dz;
        let lateral = (fwd[0] * dz - fwd[2] * dx).abs();
        (dx.hypot(dz), lateral, forward)
    }
}

/// One finished segment.
#[derive(Debug, Clone)]
pub struct SegmentRecord {
    pub kind: TargetKind,
    pub outcome: SegmentOutcome,
    pub initial_distance_m: f32,
    pub gap_m: f32,
    pub lateral_m: f32,
    pub forward_m: f32,
    pub collisions: u32,
    /// The start and the frames sent, when recording (for the benchmark's replay).
    pub recording: Option<(v1::SegmentStart, Vec<v1::Frame>)>,
}

/// Starts a LocalNav service in-process on an ephemeral loopback port.
pub(crate) struct LocalServer {
    pub client: LocalNavClient<Channel>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<Result<(), LocalNavError>>>,
}

impl LocalServer {
    pub async fn start(cfg: LocalNavConfig) -> Result<LocalServer, LocalNavError> {
        let listener = navi_service::runner::bind(&cfg.server).await?;
        let addr = format!("http://{}", listener.local_addr()?);
        let service = tokio::task::spawn_blocking(move || LocalNavService::new(cfg))
            .await
            .map_err(|e| LocalNavError::Worker(e.to_string()))??;
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(service.serve(listener, async {
            let _ = rx.await;
        }));
        let channel = navi_service::runner::endpoint(&addr)
            .map_err(|e| LocalNavError::Evaluation(e.to_string()))?
            .connect()
            .await
            .map_err(|e| LocalNavError::Evaluation(format!("connect {addr}: {e}")))?;
        Ok(LocalServer {
            client: LocalNavClient::new(channel),
            stop: Some(tx),
            task: Some(task),
        })
    }

    pub async fn shutdown(mut self) -> Result<(), LocalNavError> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            t.await
                .map_err(|e| LocalNavError::Worker(e.to_string()))??;
        }
        Ok(())
    }
}

fn world_error(e: navi_world::WorldError) -> LocalNavError {
    LocalNavError::World(e.to_string())
}

fn rpc(e: tonic::Status) -> LocalNavError {
    LocalNavError::Evaluation(format!("localnav rpc: {} ({:?})", e.message(), e.code()))
}

async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, LocalNavError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| LocalNavError::Worker(e.to_string()))
}

/// Places a body and chooses a target of kind `want` (or any floor after a few
/// attempts). Blocking.
fn place(
    world: Arc<World>,
    opts: &EvalOptions,
    want: TargetKind,
    seed: u64,
) -> Result<(SimBody, Target), LocalNavError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut body = SimBody::new(
        world.clone(),
        opts.render(),
        opts.motion(),
        Pose::new(0.0, 0.0, 0.0),
    )?;
    for attempt in 0..400 {
        let Some(p) = world.nav().sample_navigable(&mut rng) else {
            break;
        };
        body.pose = Pose::new(
            p[0],
            p[2],
            rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
        );
        let kind = if attempt < 300 {
            want
        } else {
            TargetKind::Floor
        };
        if let Some(t) = body.pick_target(kind, opts, &mut rng) {
            return Ok((body, t));
        }
    }
    Err(LocalNavError::Evaluation(format!(
        "no target of kind {} found (seed {seed})",
        want.as_str()
    )))
}

/// Runs one segment through the service with the body in the loop.
pub(crate) async fn run_segment(
    client: &mut LocalNavClient<Channel>,
    mut body: SimBody,
    target: Target,
    opts: &EvalOptions,
    record: bool,
) -> Result<SegmentRecord, LocalNavError> {
    let (initial_distance_m, _, _) = body.measure(&target);
    let (view, mut body) = blocking(move || (body.view(), body)).await?;
    let start = v1::SegmentStart {
        target_view: Some(view),
        point: Some(v1::Point2 {
            x_px: target.pixel[0] as f32,
            y_px: target.pixel[1] as f32,
        }),
        goal_crop: None,
        params: Some(v1::SegmentParams {
            max_steps: opts.max_steps,
            timeout_ms: 120_000,
            hfov_deg: opts.hfov_deg as f64,
            policy: opts.policy.clone(),
            align_tolerance_deg: 0.0,
        }),
        floor_mask: None,
    };
    let mut frames = Vec::new();
    let (tx, rx) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(2);
    let send = |tx: &tokio::sync::mpsc::Sender<v1::SegmentRequest>, msg| {
        let tx = tx.clone();
        async move {
            tx.send(v1::SegmentRequest { msg: Some(msg) })
                .await
                .map_err(|_| LocalNavError::Evaluation("request stream closed".into()))
        }
    };
    send(&tx, v1::segment_request::Msg::Start(start.clone())).await?;
    let mut responses = client
        .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .map_err(rpc)?
        .into_inner();
    let mut seq = 0u64;
    let outcome = loop {
        let Some(msg) = responses.message().await.map_err(rpc)? else {
            return Err(LocalNavError::Evaluation(
                "the service closed the segment without an ending".into(),
            ));
        };
        match Reply::try_from(msg)? {
            Reply::End(o) => break o,
            Reply::Command(c) => {
                seq += 1;
                let (view, b) = blocking(move || {
                    body.act(c.action);
                    (body.view(), body)
                })
                .await?;
                body = b;
                let frame = v1::Frame {
                    seq,
                    rgb: Some(view),
                    floor_mask: None,
                };
                if record {
                    frames.push(frame.clone());
                }
                send(&tx, v1::segment_request::Msg::Frame(frame)).await?;
            }
        }
    };
    let (gap_m, lateral_m, forward_m) = body.measure(&target);
    Ok(SegmentRecord {
        kind: target.kind,
        outcome,
        initial_distance_m,
        gap_m,
        lateral_m,
        forward_m,
        collisions: body.collisions,
        recording: record.then_some((start, frames)),
    })
}

/// Runs `opts.segments` segments (each in a world shared by `segments_per_world`).
pub(crate) async fn run_segments(
    client: &LocalNavClient<Channel>,
    opts: &EvalOptions,
    record: bool,
) -> Result<Vec<SegmentRecord>, LocalNavError> {
    use futures::StreamExt;
    let mut records = Vec::with_capacity(opts.segments);
    let worlds = opts.segments.div_ceil(opts.segments_per_world);
    for wi in 0..worlds {
        let wseed = opts.seed.wrapping_mul(1_000_003).wrapping_add(wi as u64);
        let kind = if wi % 2 == 0 {
            WorldKind::Home
        } else {
            WorldKind::Office
        };
        let plain = opts.plain_surfaces;
        let world = Arc::new(
            blocking(move || {
                World::generate(&WorldConfig::new(wseed, kind)).map(|mut w| {
                    if plain {
                        w.plain_surfaces();
                    }
                    w
                })
            })
            .await?
            .map_err(world_error)?,
        );
        let first = wi * opts.segments_per_world;
        let last = (first + opts.segments_per_world).min(opts.segments);
        let results: Vec<Result<SegmentRecord, LocalNavError>> = futures::stream::iter(first..last)
            .map(|si| {
                let world = world.clone();
                let mut client = client.clone();
                let opts = opts.clone();
                async move {
                    let want = TargetKind::ALL[si % TargetKind::ALL.len()];
                    let seg_seed = opts.seed.wrapping_mul(7919).wrapping_add(si as u64);
                    let o = opts.clone();
                    let (body, target) =
                        blocking(move || place(world, &o, want, seg_seed)).await??;
                    run_segment(&mut client, body, target, &opts, record).await
                }
            })
            .buffer_unordered(opts.concurrency)
            .collect()
            .await;
        for r in results {
            records.push(r?);
        }
    }
    Ok(records)
}

/// Mean and percentiles (nearest rank) of `v`.
pub fn distribution(v: &[f32]) -> Value {
    if v.is_empty() {
        return json!({ "n": 0 });
    }
    let mut s: Vec<f64> = v.iter().map(|x| *x as f64).collect();
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    let mean = s.iter().sum::<f64>() / s.len() as f64;
    let r = |x: f64| (x * 1000.0).round() / 1000.0;
    json!({
        "n": s.len(),
        "mean": r(mean),
        "p50": r(q(0.5)),
        "p90": r(q(0.9)),
        "min": r(s[0]),
        "max": r(s[s.len() - 1]),
    })
}

fn reason_name(r: FailureReason) -> &'static str {
    failure_reason_to_wire(r).as_str_name()
}

/// The JSON report of a set of segments.
pub fn report(records: &[SegmentRecord], opts: &EvalOptions, elapsed_s: f64) -> Value {
    let arrivals: Vec<&SegmentRecord> = records
        .iter()
        .filter(|r| matches!(r.outcome, SegmentOutcome::Arrival { .. }))
        .collect();
    let mut failures = serde_json::Map::new();
    for r in records {
        if let SegmentOutcome::Failure { reason, .. } = &r.outcome {
            let e = failures
                .entry(reason_name(*reason).to_string())
                .or_insert(json!(0));
            *e = json!(e.as_u64().unwrap_or(0) + 1);
        }
    }
    let mut by_kind = serde_json::Map::new();
    for k in TargetKind::ALL {
        let of: Vec<&SegmentRecord> = records.iter().filter(|r| r.kind == k).collect();
        let arrived = of
            .iter()
            .filter(|r| matches!(r.outcome, SegmentOutcome::Arrival { .. }))
            .count();
        by_kind.insert(
            k.as_str().into(),
            json!({ "segments": of.len(), "arrived": arrived }),
        );
    }
    let steps: Vec<f32> = records
        .iter()
        .map(|r| match &r.outcome {
            SegmentOutcome::Arrival { actions } | SegmentOutcome::Failure { actions, .. } => {
                actions.len() as f32
            }
        })
        .collect();
    let col = |f: fn(&SegmentRecord) -> f32| arrivals.iter().map(|r| f(r)).collect::<Vec<f32>>();
    let failed: Vec<Value> = records
        .iter()
        .filter_map(|r| match &r.outcome {
            SegmentOutcome::Failure { reason, detail, .. } => Some(json!({
                "kind": r.kind.as_str(),
                "reason": reason_name(*reason),
                "detail": detail,
                "initial_distance_m": r.initial_distance_m,
            })),
            SegmentOutcome::Arrival { .. } => None,
        })
        .take(20)
        .collect();
    // Arrivals far from where a bottom exit should leave the body (tracking drift).
    let expected = opts.expected_gap_m();
    let off: Vec<Value> = arrivals
        .iter()
        .filter(|r| (r.gap_m - expected).abs() > 0.5)
        .map(|r| {
            json!({
                "kind": r.kind.as_str(),
                "gap_m": r.gap_m,
                "forward_m": r.forward_m,
                "initial_distance_m": r.initial_distance_m,
                "steps": match &r.outcome {
                    SegmentOutcome::Arrival { actions } | SegmentOutcome::Failure { actions, .. } => actions.len(),
                },
            })
        })
        .collect();
    json!({
        "segments": records.len(),
        "arrivals_off_by_more_than_0_5_m": off.len(),
        "off_examples": off.iter().take(10).cloned().collect::<Vec<_>>(),
        "arrived": arrivals.len(),
        "arrival_rate": if records.is_empty() { 0.0 } else { arrivals.len() as f64 / records.len() as f64 },
        "expected_gap_m": opts.expected_gap_m(),
        "gap_m": distribution(&col(|r| r.gap_m)),
        "lateral_m": distribution(&col(|r| r.lateral_m)),
        "forward_m": distribution(&col(|r| r.forward_m)),
        "initial_distance_m": distribution(&records.iter().map(|r| r.initial_distance_m).collect::<Vec<_>>()),
        "steps": distribution(&steps),
        "collisions": records.iter().map(|r| r.collisions as u64).sum::<u64>(),
        "failures": failures,
        "by_target": by_kind,
        "failed_examples": failed,
        "config": {
            "seed": opts.seed,
            "policy": opts.policy,
            "width": opts.width,
            "height": opts.height,
            "hfov_deg": opts.hfov_deg,
            "camera_height_m": opts.camera_height_m,
            "forward_step_m": opts.forward_step_m,
            "turn_step_deg": opts.turn_step_deg,
            "max_steps": opts.max_steps,
            "target_distance_m": [opts.min_distance_m, opts.max_distance_m],
        },
        "elapsed_s": (elapsed_s * 100.0).round() / 100.0,
    })
}

/// Runs an evaluation against an in-process service on a loopback port.
pub async fn evaluate(opts: EvalOptions) -> Result<Value, LocalNavError> {
    opts.validate()?;
    let t0 = Instant::now();
    // The evaluated service is configured as the served one (`NAVI_LOCALNAV_*`, the
    // tracker's knobs included), on a loopback port of its own.
    let mut lc = LocalNavConfig::from_source(&navi_service::config::EnvSource::from_process()?)?;
    lc.server = navi_service::config::ServerConfig::ephemeral();
    let server = LocalServer::start(lc).await?;
    let records = run_segments(&server.client, &opts, false).await;
    server.shutdown().await?;
    let records = records?;
    Ok(report(&records, &opts, t0.elapsed().as_secs_f64()))
}

/// `navi eval localnav`: `n` segments from `seed` with the default options, in
/// worlds with plain surfaces and bodies that stop at contact where asked.
pub async fn evaluate_segments(
    n: usize,
    seed: u64,
    plain_surfaces: bool,
    stop_at_contact: bool,
) -> Result<Value, LocalNavError> {
    evaluate(EvalOptions {
        segments: n,
        seed,
        plain_surfaces,
        stop_at_contact,
        ..EvalOptions::default()
    })
    .await
}
