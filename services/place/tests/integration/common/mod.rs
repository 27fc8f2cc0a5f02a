//! Starts navi-place in-process on port 0 (the same `serve_service` / `run` the
//! binary uses) and renders scans from the built-in simulator.

#![allow(dead_code)]

use navi_place::{PlaceConfig, PlaceService};
use navi_proto::v1;
use navi_proto::v1::place_client::PlaceClient;
use navi_sim::benchmark::{self, Split};
use navi_world::{Pose, RenderConfig, Renderer, World};
use tonic::transport::Channel;

pub struct PlaceHandle {
    pub client: PlaceClient<Channel>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for PlaceHandle {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

pub async fn spawn_place(svc: PlaceService) -> PlaceHandle {
    let server = svc.config().server.clone();
    let listener = navi_service::runner::bind(&server).await.expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        navi_place::serve_service(svc, &server, listener, async {
            let _ = rx.await;
        })
        .await
        .expect("place serves");
    });
    let channel = navi_service::runner::endpoint(&addr)
        .expect("endpoint")
        .connect()
        .await
        .expect("connect");
    PlaceHandle {
        client: PlaceClient::new(channel)
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20),
        stop: Some(tx),
    }
}

pub async fn spawn_default() -> PlaceHandle {
    spawn_place(PlaceService::new(PlaceConfig::default()).expect("service")).await
}

pub fn redis_url() -> String {
    std::env::var("NAVI_TEST_REDIS_URL").unwrap_or_else(|_| "redis://127.0.0.1:6379".into())
}

/// A key prefix no other test (or test run) shares.
pub fn unique_prefix(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!("navi-test:place:{test}:{}:{nanos}:", std::process::id())
}

pub fn world(index: u64) -> World {
    benchmark::build_world(&benchmark::scene_id(Split::ValUnseen, 2026, index)).expect("world")
}

pub fn render(world: &World, pose: &Pose) -> v1::Image {
    let mut r = Renderer::new(RenderConfig::default()).expect("renderer");
    let f = r.render(world, pose);
    v1::Image {
        encoding: v1::ImageEncoding::RawRgb8 as i32,
        width: f.width as u32,
        height: f.height as u32,
        data: f.rgb.clone(),
    }
}

/// Six views at yaw0 + 0, 60, ..., 300 degrees from (x, z).
pub fn scan(world: &World, x: f32, z: f32, yaw0_deg: f32) -> v1::Scan {
    v1::Scan {
        views: (0..6)
            .map(|i| v1::View {
                image: Some(render(
                    world,
                    &Pose::new(x, z, (yaw0_deg + 60.0 * i as f32).to_radians()),
                )),
                yaw_in_scan_deg: 60.0 * i as f64,
            })
            .collect(),
    }
}

/// A navigable point well inside a room of `world`, and another one more than
/// `min_m` away from it in another room.
pub fn two_places(world: &World, min_m: f32) -> ([f32; 2], [f32; 2]) {
    let inside: Vec<[f32; 2]> = world
        .rooms()
        .iter()
        .filter_map(|r| {
            let c = r.rect.center();
            let p = world.nav().snap_to_navigable([c[0], 0.0, c[1]], 1.0)?;
            Some([p[0], p[2]])
        })
        .collect();
    for a in &inside {
        for b in &inside {
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            if d > min_m {
                return (*a, *b);
            }
        }
    }
    panic!("no two navigable room centres {min_m} m apart");
}

pub fn build_request(scan: v1::Scan) -> v1::BuildVisitRequest {
    v1::BuildVisitRequest {
        scan: Some(scan),
        semantics: None,
    }
}
