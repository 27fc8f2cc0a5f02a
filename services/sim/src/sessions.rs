//! Environment sessions: one body in one episode. Bounded in number; idle sessions
//! are reclaimed. All state here is privileged (true pose, goal); only rendered RGB
//! and counters leave through the Environment.

use crate::config::SimConfig;
use navi_episodes::format::{Episode as R2rEpisode, GtEntry};
use navi_episodes::metrics::{EpisodeMetrics, EpisodeTrace, episode_metrics};
use navi_world::{Action, DistanceField, MotionConfig, Pose, Renderer, World};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The client's id, cut to `navi_service::error::ECHO_CHARS` characters: an error
    /// message must stay far under the client's header limit.
    #[error("session {0} is not open (closed, reclaimed after idling, or never existed)")]
    UnknownSession(String),
    #[error("session {0}: the episode is over; reset a new session")]
    EpisodeOver(String),
    #[error("{open} sessions are open, the limit is {limit}")]
    TooManySessions { open: usize, limit: usize },
    #[error("goal of episode {0} is unreachable in its scene")]
    UnreachableGoal(String),
    #[error("metrics: {0}")]
    Metrics(#[from] navi_episodes::EpisodesError),
    #[error("renderer: {0}")]
    Render(#[from] navi_world::WorldError),
    #[error("session state poisoned by an earlier panic")]
    Poisoned,
}

/// What a session knows about its episode (privileged).
#[derive(Debug, Clone)]
pub struct EpisodeRef {
    pub split: String,
    pub episode: R2rEpisode,
    pub gt: Option<GtEntry>,
}

pub struct Session {
    pub id: String,
    pub episode: EpisodeRef,
    world: Arc<World>,
    field: DistanceField,
    motion: MotionConfig,
    renderer: Renderer,
    pose: Pose,
    poses: Vec<Pose>,
    actions_taken: u32,
    max_actions: u32,
    stop_called: bool,
    collisions: u32,
    success_radius_m: f32,
    last_used: Instant,
    /// Actuation noise, seeded per episode so that a run is reproducible.
    rng: rand_chacha::ChaCha8Rng,
    /// Evaluation-only: where rendered frames' truth goes (oracle perception).
    oracle: Option<std::sync::Arc<crate::oracle::FrameLabelStore>>,
}

impl Session {
    pub fn new(
        id: String,
        episode: EpisodeRef,
        world: Arc<World>,
        cfg: &SimConfig,
    ) -> Result<Session, SessionError> {
        let goal = episode
            .episode
            .goals
            .first()
            .map(|g| g.position)
            .ok_or_else(|| SessionError::UnreachableGoal(episode.episode.episode_id.to_string()))?;
        let field = world
            .nav()
            .distance_field(goal)
            .ok_or_else(|| SessionError::UnreachableGoal(episode.episode.episode_id.to_string()))?;
        let pose = Pose::new(
            episode.episode.start_position[0],
            episode.episode.start_position[2],
            episode.episode.start_yaw(),
        );
        let radius = episode
            .episode
            .goals
            .first()
            .map(|g| g.radius)
            .filter(|r| *r > 0.0)
            .unwrap_or(cfg.success_radius_m);
        let rng = {
            use rand::SeedableRng;
            let tag = episode
                .episode
                .episode_id
                .to_string()
                .bytes()
                .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                    (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
                });
            rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ tag)
        };
        Ok(Session {
            id,
            episode,
            world,
            field,
            motion: cfg.motion(),
            renderer: Renderer::new(cfg.render())?,
            pose,
            poses: vec![pose],
            actions_taken: 0,
            max_actions: cfg.max_actions,
            stop_called: false,
            collisions: 0,
            success_radius_m: radius,
            last_used: Instant::now(),
            rng,
            oracle: None,
        })
    }

    pub fn is_over(&self) -> bool {
        self.stop_called || self.actions_taken >= self.max_actions
    }

    pub fn actions_taken(&self) -> u32 {
        self.actions_taken
    }

    pub fn actions_remaining(&self) -> u32 {
        self.max_actions.saturating_sub(self.actions_taken)
    }

    /// Keeps the truth of every frame rendered from now on in `store`
    /// (evaluation-only; the error ladder's oracle perception reads it).
    pub fn with_oracle(mut self, store: std::sync::Arc<crate::oracle::FrameLabelStore>) -> Self {
        self.oracle = Some(store);
        self
    }

    /// Renders the current view; RGB only leaves this function (the label map goes
    /// to the evaluation-side oracle store, when one is attached).
    pub fn render_rgb(&mut self) -> Vec<u8> {
        self.last_used = Instant::now();
        let f = self.renderer.render(&self.world, &self.pose);
        if let Some(store) = &self.oracle {
            let room = f.room.and_then(|r| {
                serde_json::to_value(r)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
            });
            store.record(
                f.width as u32,
                f.height as u32,
                &f.rgb,
                crate::oracle::FrameTruth {
                    labels: f.labels.clone(),
                    room,
                },
            );
        }
        f.rgb.clone()
    }

    /// Executes one action. STOP ends the episode; so does the action limit.
    pub fn step(&mut self, action: Action) -> Result<(), SessionError> {
        self.last_used = Instant::now();
        if self.is_over() {
            return Err(SessionError::EpisodeOver(self.id.clone()));
        }
        self.actions_taken += 1;
        if action == Action::Stop {
            self.stop_called = true;
        } else {
            let out = navi_world::step_noisy(
                self.world.nav(),
                &self.pose,
                action,
                &self.motion,
                &mut self.rng,
            );
            if out.collided {
                self.collisions += 1;
            }
            self.pose = out.pose;
        }
        self.poses.push(self.pose);
        Ok(())
    }

    /// VLN-CE metrics of the episode so far (evaluator side).
    pub fn metrics(&self) -> Result<(EpisodeMetrics, u32, bool), SessionError> {
        let positions: Vec<[f32; 3]> = self.poses.iter().map(|p| p.position).collect();
        let reference: Vec<[f32; 3]> = match &self.episode.gt {
            Some(gt) if !gt.locations.is_empty() => gt.locations.clone(),
            _ => self.episode.episode.reference_path.clone(),
        };
        let mut trace = EpisodeTrace::new(&positions, self.stop_called, &reference);
        trace.success_radius = self.success_radius_m;
        let start = self.episode.episode.start_position;
        trace.start_goal_geodesic = Some(self.geodesic(start, None));
        let last = positions.last().copied();
        let radius = self.success_radius_m;
        let m = episode_metrics(&trace, &|p: [f32; 3]| {
            // The smoothed path is exact to a few cm; the grid field reads up to ~8 %
            // high. Use the exact one wherever a threshold or the final NE depends on it.
            let near = if Some(p) == last { None } else { Some(radius) };
            self.geodesic(p, near)
        })?;
        Ok((m, self.collisions, self.stop_called))
    }

    /// Geodesic distance to the goal. With `near_radius`, points clearly farther than
    /// it get the fast grid estimate (an overestimate by at most ~8 %).
    fn geodesic(&self, p: [f32; 3], near_radius: Option<f32>) -> f32 {
        let fast = self.field.distance(p[0], p[2]);
        if !fast.is_finite() {
            return f32::INFINITY;
        }
        if near_radius.is_some_and(|r| fast / 1.09 > r + 0.05) {
            return fast;
        }
        self.world
            .nav()
            .geodesic_on_field(&self.field, p)
            .unwrap_or(fast)
    }

    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    pub fn reference_path(&self) -> &[[f32; 3]] {
        &self.episode.episode.reference_path
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn success_radius_m(&self) -> f32 {
        self.success_radius_m
    }
}

/// The open sessions, bounded, with idle reclamation.
pub struct SessionStore {
    sessions: Mutex<HashMap<String, Arc<Mutex<Session>>>>,
    limit: usize,
    idle_timeout: Duration,
}

impl SessionStore {
    pub fn new(limit: usize, idle_timeout: Duration) -> Self {
        SessionStore {
            sessions: Mutex::new(HashMap::new()),
            limit,
            idle_timeout,
        }
    }

    /// Drops sessions idle for longer than the timeout; returns how many.
    pub fn reclaim_idle(&self) -> usize {
        let Ok(mut map) = self.sessions.lock() else {
            return 0;
        };
        let before = map.len();
        let timeout = self.idle_timeout;
        map.retain(|_, s| match s.try_lock() {
            Ok(s) => s.last_used.elapsed() < timeout,
            // In use right now: certainly not idle.
            Err(_) => true,
        });
        before - map.len()
    }

    pub fn insert(&self, session: Session) -> Result<Arc<Mutex<Session>>, SessionError> {
        let reclaimed = self.reclaim_idle();
        if reclaimed > 0 {
            tracing::info!(reclaimed, "reclaimed idle sessions");
        }
        let mut map = self.sessions.lock().map_err(|_| SessionError::Poisoned)?;
        if map.len() >= self.limit {
            return Err(SessionError::TooManySessions {
                open: map.len(),
                limit: self.limit,
            });
        }
        let id = session.id.clone();
        let s = Arc::new(Mutex::new(session));
        map.insert(id, s.clone());
        Ok(s)
    }

    pub fn get(&self, id: &str) -> Result<Arc<Mutex<Session>>, SessionError> {
        let map = self.sessions.lock().map_err(|_| SessionError::Poisoned)?;
        map.get(id)
            .cloned()
            .ok_or_else(|| SessionError::UnknownSession(navi_service::error::echo(id).into_owned()))
    }

    pub fn remove(&self, id: &str) -> Result<(), SessionError> {
        let mut map = self.sessions.lock().map_err(|_| SessionError::Poisoned)?;
        map.remove(id)
            .map(|_| ())
            .ok_or_else(|| SessionError::UnknownSession(navi_service::error::echo(id).into_owned()))
    }

    pub fn len(&self) -> usize {
        self.sessions.lock().map(|m| m.len()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    //! Metrics of whole sessions on a small hand-made map, against values computed by
    //! hand. The map: corridor A (x 0..6, z 0..1.5) and corridor B (x 4.5..6, z 1.62..7)
    //! joined by a full-width archway at z 1.5..1.62.
    use super::*;
    use navi_episodes::format::{
        EpisodeId, EpisodeInfo, Goal, Instruction, TrajectoryId, yaw_to_quaternion,
    };
    use navi_episodes::route::{PortalKind, RoomType};
    use navi_world::Rect;

    fn l_world() -> Arc<World> {
        Arc::new(World::from_plan(
            &[
                (RoomType::Hallway, Rect::new(0.0, 0.0, 6.0, 1.5)),
                (RoomType::Hallway, Rect::new(4.5, 1.62, 6.0, 7.0)),
            ],
            &[(
                PortalKind::Archway,
                [0, 1],
                Rect::new(4.5, 1.5, 6.0, 1.62),
                true,
            )],
            2.6,
            0.1,
        ))
    }

    const START: [f32; 3] = [1.0, 0.0, 0.75];
    const GOAL: [f32; 3] = [5.25, 0.0, 6.0];

    /// Shortest path from START to GOAL by hand: it wraps the inner corner (4.5, 1.5)
    /// on a disk of the agent radius: two tangents plus the arc between them.
    fn hand_geodesic() -> f32 {
        let (c, r) = ([4.5f32, 1.5f32], 0.1f32);
        let da = ((START[0] - c[0]).powi(2) + (START[2] - c[1]).powi(2)).sqrt();
        let db = ((GOAL[0] - c[0]).powi(2) + (GOAL[2] - c[1]).powi(2)).sqrt();
        // Angle at the corner between the directions to START and to GOAL, minus the
        // parts of it the two tangents already cover, is the arc on the disk.
        let ang_a = (START[2] - c[1]).atan2(START[0] - c[0]);
        let ang_b = (GOAL[2] - c[1]).atan2(GOAL[0] - c[0]);
        let arc = (ang_a - ang_b).abs() - (r / da).acos() - (r / db).acos();
        (da * da - r * r).sqrt() + (db * db - r * r).sqrt() + r * arc.max(0.0)
    }

    fn session(start_yaw: f32, max_actions: u32) -> Session {
        let ep = R2rEpisode {
            episode_id: EpisodeId::from(1),
            trajectory_id: TrajectoryId::from(1),
            scene_id: "test/l".into(),
            start_position: START,
            start_rotation: yaw_to_quaternion(start_yaw),
            info: EpisodeInfo {
                geodesic_distance: 0.0,
                extra: Default::default(),
            },
            goals: vec![Goal {
                position: GOAL,
                radius: 3.0,
                extra: Default::default(),
            }],
            instruction: Instruction {
                instruction_text: "go".into(),
                instruction_tokens: None,
                extra: Default::default(),
            },
            reference_path: vec![START, [4.5, 0.0, 1.5], GOAL],
            extra: Default::default(),
        };
        let cfg = SimConfig {
            max_actions,
            turn_step_deg: 15.0,
            ..SimConfig::default()
        };
        session_with(start_yaw, &cfg, ep)
    }

    fn session_with(_yaw: f32, cfg: &SimConfig, ep: R2rEpisode) -> Session {
        Session::new(
            "s".into(),
            EpisodeRef {
                split: "t".into(),
                episode: ep,
                gt: None,
            },
            l_world(),
            cfg,
        )
        .expect("session")
    }

    fn session_cfg(start_yaw: f32, cfg: SimConfig) -> Session {
        let base = session(start_yaw, cfg.max_actions);
        session_with(start_yaw, &cfg, base.episode.episode.clone())
    }

    fn run(s: &mut Session, plan: &[(Action, usize)]) {
        for (a, n) in plan {
            for _ in 0..*n {
                s.step(*a).expect("step");
            }
        }
    }

    // Facing +x is yaw -90 degrees; 6 right turns of 15 degrees face +z (yaw 180).
    const EAST: f32 = -std::f32::consts::FRAC_PI_2;

    #[test]
    fn walk_around_the_corner_and_stop_near_the_goal() {
        let mut s = session(EAST, 500);
        run(
            &mut s,
            &[
                (Action::MoveForward, 16),
                (Action::TurnRight, 6),
                (Action::MoveForward, 12),
                (Action::Stop, 1),
            ],
        );
        let (m, collisions, stop) = s.metrics().expect("metrics");
        assert!(stop && s.is_over());
        assert_eq!(collisions, 0);
        assert_eq!(m.steps, 35);
        // end at (5.0, 3.75): a straight line of sight to the goal
        let ne = ((5.25f32 - 5.0).powi(2) + (6.0f32 - 3.75).powi(2)).sqrt();
        assert!((m.ne_m - ne).abs() < 0.03, "ne {} vs {ne}", m.ne_m);
        assert!((m.path_length_m - 7.0).abs() < 1e-3, "{}", m.path_length_m);
        let l = hand_geodesic();
        assert!(
            (m.start_goal_geodesic_m - l).abs() < 0.05,
            "l {} vs {l}",
            m.start_goal_geodesic_m
        );
        assert!(m.success && m.oracle_success);
        // SPL = S * l / max(l, p) with p = 7.0 < l
        assert!((m.spl - 1.0).abs() < 1e-6);
    }

    #[test]
    fn stopping_at_the_start_fails_with_ne_equal_to_the_geodesic() {
        let mut s = session(EAST, 500);
        run(&mut s, &[(Action::Stop, 1)]);
        let (m, _, _) = s.metrics().expect("metrics");
        let l = hand_geodesic();
        assert!((m.ne_m - l).abs() < 0.05, "{} vs {l}", m.ne_m);
        assert!(!m.success && !m.oracle_success);
        assert_eq!((m.spl, m.path_length_m), (0.0, 0.0));
    }

    #[test]
    fn reaching_without_stop_is_oracle_success_only() {
        let mut s = session(EAST, 34);
        run(
            &mut s,
            &[
                (Action::MoveForward, 16),
                (Action::TurnRight, 6),
                (Action::MoveForward, 12),
            ],
        );
        assert!(s.is_over(), "the action limit ends the episode");
        assert!(matches!(
            s.step(Action::Stop),
            Err(SessionError::EpisodeOver(_))
        ));
        let (m, _, stop) = s.metrics().expect("metrics");
        assert!(!stop);
        assert!(m.oracle_success && !m.success);
        assert_eq!(m.spl, 0.0);
    }

    #[test]
    fn walking_into_a_wall_slides_and_counts_collisions() {
        // Facing -z (yaw 0) from z = 0.75: the wall at z = 0 stops the body at the agent
        // radius, 0.65 m later.
        let mut s = session(0.0, 500);
        run(&mut s, &[(Action::MoveForward, 6)]);
        let (m, collisions, _) = s.metrics().expect("metrics");
        assert!((m.path_length_m - 0.65).abs() < 0.03, "{}", m.path_length_m);
        assert!(collisions >= 3, "{collisions}");
    }

    #[test]
    fn without_sliding_a_glancing_wall_stops_the_body() {
        // 30 degrees off the wall's normal: sliding carries the body along the wall,
        // a bumper stops it at the first contact.
        let plan = [(Action::TurnRight, 3), (Action::MoveForward, 8)];
        let mut slide = session_cfg(0.0, SimConfig::default());
        run(&mut slide, &plan);
        let mut stop = session_cfg(
            0.0,
            SimConfig {
                sliding: false,
                ..SimConfig::default()
            },
        );
        run(&mut stop, &plan);
        let (a, ca, _) = slide.metrics().expect("metrics");
        let (b, cb, _) = stop.metrics().expect("metrics");
        assert!(ca > 0 && cb > 0, "both touch the wall: {ca} {cb}");
        assert!(
            a.path_length_m > b.path_length_m + 0.3,
            "slide {} vs stop {}",
            a.path_length_m,
            b.path_length_m
        );
    }

    #[test]
    fn actuation_noise_is_seeded_and_moves_the_body_off_the_plan() {
        let plan = [(Action::TurnRight, 3), (Action::MoveForward, 8)];
        let noisy = || SimConfig {
            actuation_forward_std_m: 0.05,
            actuation_turn_std_deg: 2.0,
            ..SimConfig::default()
        };
        let end = |cfg: SimConfig| {
            let mut s = session_cfg(EAST, cfg);
            run(&mut s, &plan);
            s.pose
        };
        let exact = end(SimConfig::default());
        let (a, b) = (end(noisy()), end(noisy()));
        assert_eq!(a, b, "the same seed and episode give the same noise");
        let off = (a.position[0] - exact.position[0]).hypot(a.position[2] - exact.position[2]);
        assert!(off > 1e-3 && off < 1.0, "{off}");
        assert!(noisy().motion().actuation_noise.is_some());
        assert!(SimConfig::default().motion().actuation_noise.is_none());
    }
}
