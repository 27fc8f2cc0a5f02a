//! Starts navi-localnav in-process on port 0 (the same service `run` serves), and
//! builds simulator scenes for the tests. The simulator's privileged data is used
//! here only to choose targets; the service receives RGB frames alone.

#![allow(dead_code)]

use navi_eval::localnav::{EvalOptions, SimBody, Target, TargetKind};
use navi_localnav::{LocalNavConfig, LocalNavService};
use navi_proto::v1;
use navi_proto::v1::local_nav_client::LocalNavClient;
use navi_world::{World, WorldConfig, WorldKind};
use rand::SeedableRng;
use std::sync::Arc;
use tokio::sync::mpsc;
use tonic::transport::Channel;

pub struct LocalNavHandle {
    pub client: LocalNavClient<Channel>,
    pub service: LocalNavService,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for LocalNavHandle {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

pub async fn spawn_localnav(cfg: LocalNavConfig) -> LocalNavHandle {
    let listener = navi_service::runner::bind(&cfg.server).await.expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let service = LocalNavService::new(cfg).expect("service");
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let svc = service.clone();
    tokio::spawn(async move {
        svc.serve(listener, async {
            let _ = rx.await;
        })
        .await
        .expect("localnav serves");
    });
    let channel = navi_service::runner::endpoint(&addr)
        .expect("endpoint")
        .connect()
        .await
        .expect("connect");
    LocalNavHandle {
        client: LocalNavClient::new(channel),
        service,
        stop: Some(tx),
    }
}

/// A client side of one segment stream.
pub struct SegmentClient {
    pub tx: mpsc::Sender<v1::SegmentRequest>,
    pub rx: tonic::Streaming<v1::SegmentResponse>,
}

impl SegmentClient {
    pub async fn open(client: &mut LocalNavClient<Channel>, start: v1::SegmentStart) -> Self {
        let (tx, rx) = mpsc::channel(4);
        tx.send(v1::SegmentRequest {
            msg: Some(v1::segment_request::Msg::Start(start)),
        })
        .await
        .expect("send start");
        let rx = client
            .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .expect("segment stream")
            .into_inner();
        SegmentClient { tx, rx }
    }

    pub async fn frame(&self, seq: u64, rgb: v1::Image) {
        self.tx
            .send(v1::SegmentRequest {
                msg: Some(v1::segment_request::Msg::Frame(v1::Frame {
                    seq,
                    rgb: Some(rgb),
                    floor_mask: None,
                })),
            })
            .await
            .expect("send frame");
    }

    /// The next response, or the stream's error status.
    pub async fn next(&mut self) -> Result<Option<v1::SegmentResponse>, tonic::Status> {
        self.rx.message().await
    }
}

pub fn params(max_steps: u32) -> v1::SegmentParams {
    v1::SegmentParams {
        max_steps,
        timeout_ms: 60_000,
        hfov_deg: 90.0,
        policy: "servo".into(),
        align_tolerance_deg: 0.0,
    }
}

pub fn start(view: v1::Image, point: [f32; 2], params: v1::SegmentParams) -> v1::SegmentStart {
    v1::SegmentStart {
        target_view: Some(view),
        point: Some(v1::Point2 {
            x_px: point[0],
            y_px: point[1],
        }),
        goal_crop: None,
        params: Some(params),
        floor_mask: None,
    }
}

pub fn world(seed: u64) -> Arc<World> {
    Arc::new(World::generate(&WorldConfig::new(seed, WorldKind::Home)).expect("world"))
}

/// A body in `world` looking at a target of kind `kind`, chosen with the simulator's
/// privileged labels and depth.
pub fn scene(world: Arc<World>, kind: TargetKind, seed: u64) -> (SimBody, Target) {
    let opts = EvalOptions::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut body = SimBody::new(
        world.clone(),
        opts.render(),
        opts.motion(),
        navi_world::Pose::new(0.0, 0.0, 0.0),
    )
    .expect("body");
    for _ in 0..500 {
        let p = world.nav().sample_navigable(&mut rng).expect("navigable");
        body.pose = navi_world::Pose::new(p[0], p[2], rand::Rng::random_range(&mut rng, -3.1..3.1));
        if let Some(t) = body.pick_target(kind, &opts, &mut rng) {
            return (body, t);
        }
    }
    panic!("no {kind:?} target found");
}

pub fn noise_image(w: u32, h: u32, seed: u64) -> v1::Image {
    let mut s = seed | 1;
    let data = (0..w * h * 3)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 56) as u8
        })
        .collect();
    v1::Image {
        encoding: v1::ImageEncoding::RawRgb8 as i32,
        width: w,
        height: h,
        data,
    }
}
