//! The gRPC services: `Environment` (agent side) and `Evaluator` (evaluation side).

use crate::benchmark::{self, Split};
use crate::config::{FrameEncoding, SimConfig};
use crate::sessions::{EpisodeRef, Session, SessionError, SessionStore};
use navi_episodes::format::{EpisodeFile, GroundTruth};
use navi_proto::v1;
use navi_proto::v1::environment_server::{Environment, EnvironmentServer};
use navi_proto::v1::evaluator_server::{Evaluator, EvaluatorServer};
use navi_service::{ErrorCode, status};
use navi_world::World;
use std::collections::HashMap;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use tokio::sync::OnceCell;
use tonic::{Request, Response, Status};

/// One split's episodes and ground truth.
pub struct SplitData {
    pub name: String,
    pub file: EpisodeFile,
    pub gt: GroundTruth,
    by_id: HashMap<String, usize>,
}

impl SplitData {
    fn new(name: String, file: EpisodeFile, gt: GroundTruth) -> Self {
        let by_id = file
            .episodes
            .iter()
            .enumerate()
            .map(|(i, e)| (e.episode_id.to_string(), i))
            .collect();
        SplitData {
            name,
            file,
            gt,
            by_id,
        }
    }

    pub fn episode(&self, id: &str) -> Option<EpisodeRef> {
        let e = self.file.episodes.get(*self.by_id.get(id)?)?;
        Some(EpisodeRef {
            split: self.name.clone(),
            episode: e.clone(),
            gt: self.gt.get(id).cloned(),
        })
    }
}

pub struct SimService {
    cfg: SimConfig,
    /// Evaluation-only truth of rendered frames (oracle perception), when asked for.
    oracle: Option<Arc<crate::oracle::FrameLabelStore>>,
    splits: Mutex<HashMap<String, Arc<OnceCell<Arc<SplitData>>>>>,
    worlds: Mutex<Vec<(String, Arc<World>)>>,
    sessions: SessionStore,
}

fn session_status(e: SessionError) -> Status {
    let (code, detail) = match &e {
        SessionError::UnknownSession(_) => (ErrorCode::NotFound, "unknown_session"),
        SessionError::EpisodeOver(_) => (ErrorCode::FailedPrecondition, "episode_over"),
        SessionError::TooManySessions { .. } => (ErrorCode::ResourceExhausted, "too_many_sessions"),
        SessionError::UnreachableGoal(_) => (ErrorCode::FailedPrecondition, "unreachable_goal"),
        SessionError::Metrics(_) | SessionError::Render(_) | SessionError::Poisoned => {
            (ErrorCode::Internal, "internal")
        }
    };
    let field = match &e {
        SessionError::UnknownSession(_) => "session_id",
        _ => "",
    };
    navi_service::error::status_at(code, detail, e.to_string(), field)
}

fn internal(e: impl std::fmt::Display) -> Status {
    status(ErrorCode::Internal, "internal", e.to_string())
}

/// The ground-truth file beside an episode file: `x.json.gz` -> `x_gt.json.gz`.
pub fn gt_path_for(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let (stem, ext) = match name.find(".json") {
        Some(i) => (&name[..i], &name[i..]),
        None => (name, ""),
    };
    path.with_file_name(format!("{stem}_gt{ext}"))
}

impl SimService {
    pub fn new(cfg: SimConfig) -> Self {
        let sessions = SessionStore::new(cfg.max_sessions, cfg.idle_timeout);
        SimService {
            cfg,
            oracle: None,
            splits: Mutex::new(HashMap::new()),
            worlds: Mutex::new(Vec::new()),
            sessions,
        }
    }

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Records the truth of every frame its sessions render in `store`
    /// (evaluation-only: the error ladder's oracle perception).
    pub fn with_oracle(mut self, store: Arc<crate::oracle::FrameLabelStore>) -> Self {
        self.oracle = Some(store);
        self
    }

    pub fn sessions(&self) -> &SessionStore {
        &self.sessions
    }

    fn known_split(&self, name: &str) -> bool {
        Split::parse(name).is_ok() || self.cfg.datasets.iter().any(|(n, _)| n == name)
    }

    /// The episodes of a split, generated or read on first use.
    pub async fn split(&self, name: &str) -> Result<Arc<SplitData>, Status> {
        if !self.known_split(name) {
            let mut known: Vec<String> =
                vec!["train".into(), "val_seen".into(), "val_unseen".into()];
            known.extend(self.cfg.datasets.iter().map(|(n, _)| n.clone()));
            return Err(navi_service::error::status_at(
                ErrorCode::NotFound,
                "unknown_split",
                format!(
                    "unknown split {:?}; known: {}",
                    navi_service::error::echo(name),
                    known.join(", ")
                ),
                "split",
            ));
        }
        let cell = {
            let mut map = self.splits.lock().map_err(internal)?;
            map.entry(name.to_string()).or_default().clone()
        };
        let cfg = self.cfg.clone();
        let name = name.to_string();
        cell.get_or_try_init(|| async move {
            tokio::task::spawn_blocking(move || load_split(&cfg, &name))
                .await
                .map_err(internal)?
        })
        .await
        .cloned()
    }

    async fn world(&self, scene_id: &str) -> Result<Arc<World>, Status> {
        if let Some(w) = self
            .worlds
            .lock()
            .map_err(internal)?
            .iter()
            .find(|(id, _)| id == scene_id)
            .map(|(_, w)| w.clone())
        {
            return Ok(w);
        }
        let id = scene_id.to_string();
        let plain = self.cfg.plain_surfaces;
        let world = tokio::task::spawn_blocking(move || {
            benchmark::build_world(&id).map(|mut w| {
                if plain {
                    w.plain_surfaces();
                }
                w
            })
        })
        .await
            .map_err(internal)?
            .map_err(|e| match e {
                benchmark::BenchmarkError::ForeignScene(_) => status(
                    ErrorCode::FailedPrecondition,
                    "scene_unavailable",
                    format!(
                        "{e}; this episode needs a third-party simulator (e.g. a Habitat adapter) serving the same Environment contract"
                    ),
                ),
                other => internal(other),
            })?;
        let world = Arc::new(world);
        let mut cache = self.worlds.lock().map_err(internal)?;
        if cache.len() >= self.cfg.world_cache {
            cache.remove(0);
        }
        cache.push((scene_id.to_string(), world.clone()));
        Ok(world)
    }

    fn encode(&self, rgb: Vec<u8>) -> Result<v1::Image, Status> {
        let (w, h) = (self.cfg.width, self.cfg.height);
        match self.cfg.frame_encoding {
            FrameEncoding::Raw => Ok(v1::Image {
                encoding: v1::ImageEncoding::RawRgb8 as i32,
                width: w,
                height: h,
                data: rgb,
            }),
            FrameEncoding::Png => Ok(v1::Image {
                encoding: v1::ImageEncoding::Png as i32,
                width: w,
                height: h,
                data: encode_png(w, h, &rgb).map_err(internal)?,
            }),
        }
    }

    fn body(&self) -> v1::BodySpec {
        v1::BodySpec {
            hfov_deg: f64::from(self.cfg.hfov_deg),
            image_width: self.cfg.width,
            image_height: self.cfg.height,
            forward_step_m: f64::from(self.cfg.forward_step_m),
            turn_step_deg: f64::from(self.cfg.turn_step_deg),
            max_actions: self.cfg.max_actions,
            camera_height_m: f64::from(self.cfg.camera_height_m),
        }
    }

    async fn with_session<T: Send + 'static>(
        &self,
        id: &str,
        f: impl FnOnce(&mut Session) -> Result<T, SessionError> + Send + 'static,
    ) -> Result<T, Status> {
        let s = self.sessions.get(id).map_err(session_status)?;
        tokio::task::spawn_blocking(move || {
            let mut guard = s.lock().map_err(|_| SessionError::Poisoned)?;
            f(&mut guard)
        })
        .await
        .map_err(internal)?
        .map_err(session_status)
    }
}

fn load_split(cfg: &SimConfig, name: &str) -> Result<Arc<SplitData>, Status> {
    if let Ok(split) = Split::parse(name) {
        let (file, gt) = benchmark::generate(
            split,
            cfg.episodes_per_split,
            cfg.seed,
            &cfg.motion(),
            cfg.max_actions as usize,
        )
        .map_err(internal)?;
        return Ok(Arc::new(SplitData::new(name.to_string(), file, gt)));
    }
    let Some((_, path)) = cfg.datasets.iter().find(|(n, _)| n == name) else {
        return Err(status(
            ErrorCode::NotFound,
            "unknown_split",
            format!("unknown split {name:?}"),
        ));
    };
    let bad = |e: navi_episodes::EpisodesError| {
        status(ErrorCode::FailedPrecondition, "bad_dataset", e.to_string())
    };
    let file = navi_episodes::format::read_episodes(path).map_err(bad)?;
    let gt_path = gt_path_for(path);
    let gt = if gt_path.exists() {
        navi_episodes::format::read_ground_truth(&gt_path).map_err(bad)?
    } else {
        GroundTruth::new()
    };
    Ok(Arc::new(SplitData::new(name.to_string(), file, gt)))
}

/// PNG-encodes an RGB8 buffer.
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
    }
    Ok(out)
}

/// A shared handle on the simulator service: what the gRPC servers hold.
#[derive(Clone)]
pub struct Sim(pub Arc<SimService>);

impl std::ops::Deref for Sim {
    type Target = SimService;
    fn deref(&self) -> &SimService {
        &self.0
    }
}

#[tonic::async_trait]
impl Environment for Sim {
    async fn list_episodes(
        &self,
        req: Request<v1::ListEpisodesRequest>,
    ) -> Result<Response<v1::ListEpisodesResponse>, Status> {
        let req = req.into_inner();
        let split = self.split(&req.split).await?;
        let start: usize = if req.page_token.is_empty() {
            0
        } else {
            req.page_token.parse().map_err(|_| {
                navi_service::error::status_at(
                    ErrorCode::InvalidArgument,
                    "bad_page_token",
                    format!(
                        "invalid page_token {:?}",
                        navi_service::error::echo(&req.page_token)
                    ),
                    "page_token",
                )
            })?
        };
        let size = match req.page_size as usize {
            0 => 100,
            n => n,
        }
        .min(self.cfg.max_page_size);
        let all = &split.file.episodes;
        let end = (start + size).min(all.len());
        let episodes = all
            .get(start.min(all.len())..end)
            .unwrap_or_default()
            .iter()
            .map(|e| v1::EpisodeSummary {
                episode_id: e.episode_id.to_string(),
                split: split.name.clone(),
                scene_id: e.scene_id.clone(),
            })
            .collect();
        Ok(Response::new(v1::ListEpisodesResponse {
            episodes,
            next_page_token: if end < all.len() {
                end.to_string()
            } else {
                String::new()
            },
        }))
    }

    async fn reset(
        &self,
        req: Request<v1::ResetRequest>,
    ) -> Result<Response<v1::ResetResponse>, Status> {
        let req = req.into_inner();
        let split = self.split(&req.split).await?;
        let episode = split.episode(&req.episode_id).ok_or_else(|| {
            navi_service::error::status_at(
                ErrorCode::NotFound,
                "unknown_episode",
                format!(
                    "split {} has no episode {:?}",
                    split.name,
                    navi_service::error::echo(&req.episode_id)
                ),
                "episode_id",
            )
        })?;
        let world = self.world(&episode.episode.scene_id).await?;
        let instruction = episode.episode.instruction.instruction_text.clone();
        let cfg = self.cfg.clone();
        let id = uuid::Uuid::new_v4().to_string();
        let sid = id.clone();
        let oracle = self.oracle.clone();
        let mut session = tokio::task::spawn_blocking(move || {
            Session::new(sid, episode, world, &cfg).map(|s| match oracle {
                Some(o) => s.with_oracle(o),
                None => s,
            })
        })
        .await
        .map_err(internal)?
        .map_err(session_status)?;
        let rgb = tokio::task::spawn_blocking(move || {
            let rgb = session.render_rgb();
            (session, rgb)
        })
        .await
        .map_err(internal)?;
        let (session, rgb) = rgb;
        let remaining = session.actions_remaining();
        self.sessions.insert(session).map_err(session_status)?;
        tracing::debug!(session = %id, "session opened");
        Ok(Response::new(v1::ResetResponse {
            session_id: id,
            instruction,
            observation: Some(v1::Observation {
                rgb: Some(self.encode(rgb)?),
                actions_taken: 0,
                actions_remaining: remaining,
                episode_over: false,
            }),
            body: Some(self.body()),
        }))
    }

    async fn step(
        &self,
        req: Request<v1::StepRequest>,
    ) -> Result<Response<v1::StepResponse>, Status> {
        let req = req.into_inner();
        let action = navi_proto::action_from_wire(req.action)?;
        let action = match action {
            navi_domain::Action::Stop => navi_world::Action::Stop,
            navi_domain::Action::MoveForward => navi_world::Action::MoveForward,
            navi_domain::Action::TurnLeft => navi_world::Action::TurnLeft,
            navi_domain::Action::TurnRight => navi_world::Action::TurnRight,
        };
        let (rgb, taken, remaining, over) = self
            .with_session(&req.session_id, move |s| {
                navi_service::cpu::metered("sim.step_render", || {
                    s.step(action)?;
                    Ok((
                        s.render_rgb(),
                        s.actions_taken(),
                        s.actions_remaining(),
                        s.is_over(),
                    ))
                })
            })
            .await?;
        let rgb = navi_service::cpu::metered("sim.encode", || self.encode(rgb))?;
        Ok(Response::new(v1::StepResponse {
            observation: Some(v1::Observation {
                rgb: Some(rgb),
                actions_taken: taken,
                actions_remaining: remaining,
                episode_over: over,
            }),
        }))
    }

    async fn close(
        &self,
        req: Request<v1::CloseRequest>,
    ) -> Result<Response<v1::CloseResponse>, Status> {
        self.sessions
            .remove(&req.into_inner().session_id)
            .map_err(session_status)?;
        Ok(Response::new(v1::CloseResponse {}))
    }
}

fn world_pose(p: &navi_world::Pose) -> v1::WorldPose {
    v1::WorldPose {
        x_m: f64::from(p.position[0]),
        y_m: f64::from(p.position[1]),
        z_m: f64::from(p.position[2]),
        yaw_deg: f64::from(p.yaw_rad.to_degrees()),
    }
}

#[tonic::async_trait]
impl Evaluator for Sim {
    async fn episode_metrics(
        &self,
        req: Request<v1::EpisodeMetricsRequest>,
    ) -> Result<Response<v1::EpisodeMetricsResponse>, Status> {
        let id = req.into_inner().session_id;
        let (m, collisions, stop, episode_id, radius) = self
            .with_session(&id, |s| {
                let (m, c, stop) = s.metrics()?;
                Ok((
                    m,
                    c,
                    stop,
                    s.episode.episode.episode_id.to_string(),
                    s.success_radius_m(),
                ))
            })
            .await?;
        Ok(Response::new(v1::EpisodeMetricsResponse {
            episode_id,
            distance_to_goal_m: f64::from(m.ne_m),
            success: m.success,
            oracle_success: m.oracle_success,
            spl: f64::from(m.spl),
            path_length_m: f64::from(m.path_length_m),
            ndtw: Some(f64::from(m.ndtw)),
            sdtw: Some(f64::from(m.sdtw)),
            steps: m.steps as u32,
            geodesic_start_to_goal_m: f64::from(m.start_goal_geodesic_m),
            success_radius_m: f64::from(radius),
            stop_called: stop,
            collisions,
        }))
    }

    async fn trajectory(
        &self,
        req: Request<v1::TrajectoryRequest>,
    ) -> Result<Response<v1::TrajectoryResponse>, Status> {
        let id = req.into_inner().session_id;
        let (poses, reference) = self
            .with_session(&id, |s| {
                Ok((
                    s.poses().iter().map(world_pose).collect::<Vec<_>>(),
                    s.reference_path()
                        .iter()
                        .map(|p| world_pose(&navi_world::Pose::new(p[0], p[2], 0.0)))
                        .collect::<Vec<_>>(),
                ))
            })
            .await?;
        Ok(Response::new(v1::TrajectoryResponse {
            poses,
            reference_path: reference,
        }))
    }

    async fn top_down_map(
        &self,
        req: Request<v1::TopDownMapRequest>,
    ) -> Result<Response<v1::TopDownMapResponse>, Status> {
        let id = req.into_inner().session_id;
        let png = self
            .with_session(&id, |s| {
                let img = crate::service::draw_map(s.world(), s.reference_path(), s.poses());
                encode_png(img.width as u32, img.height as u32, &img.data)
                    .map_err(|e| SessionError::Render(navi_world::WorldError::Png(e)))
            })
            .await?;
        Ok(Response::new(v1::TopDownMapResponse { png }))
    }
}

/// A top-down map with the reference path (green), the trajectory (red) and the goal.
pub fn draw_map(
    world: &World,
    reference: &[[f32; 3]],
    poses: &[navi_world::Pose],
) -> navi_world::RgbImage {
    let mut map = navi_world::TopDownMap::new(world, 40.0);
    map.polyline(reference, [40, 200, 60], 3);
    let traj: Vec<[f32; 3]> = poses.iter().map(|p| p.position).collect();
    map.polyline(&traj, [220, 40, 40], 2);
    if let Some(goal) = reference.last() {
        map.marker(*goal, [40, 200, 60], 8);
    }
    if let Some(start) = poses.first() {
        map.arrow(start.position, start.yaw_rad, 0.8, [30, 30, 220]);
    }
    map.image
}

/// Serves Environment and Evaluator on `listener` until `shutdown`.
pub async fn run(
    cfg: SimConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), navi_service::ServeError> {
    run_with_oracle(cfg, listener, shutdown, None).await
}

/// [`run`], recording rendered frames' truth in `oracle` when given (evaluation-only).
pub async fn run_with_oracle(
    cfg: SimConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
    oracle: Option<Arc<crate::oracle::FrameLabelStore>>,
) -> Result<(), navi_service::ServeError> {
    let server_cfg = cfg.server.clone();
    let svc = SimService::new(cfg);
    let svc = Sim(Arc::new(match oracle {
        Some(o) => svc.with_oracle(o),
        None => svc,
    }));
    let reaper = {
        let svc = svc.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(std::time::Duration::from_secs(30));
            loop {
                tick.tick().await;
                let n = svc.sessions().reclaim_idle();
                if n > 0 {
                    tracing::info!(reclaimed = n, "reclaimed idle sessions");
                }
            }
        })
    };
    let routes = tonic::service::Routes::new(navi_service::limit!(
        EnvironmentServer::new(svc.clone()),
        server_cfg
    ))
    .add_service(navi_service::limit!(EvaluatorServer::new(svc), server_cfg));
    let res = navi_service::serve(
        &server_cfg,
        routes,
        &["navi.v1.Environment", "navi.v1.Evaluator"],
        listener,
        shutdown,
    )
    .await;
    reaper.abort();
    res
}
