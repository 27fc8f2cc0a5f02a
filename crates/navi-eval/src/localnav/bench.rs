//! `navi bench localnav`: latency of one local-execution step (decode + track +
//! policy + the gRPC stream round trip) at 224x224, servo policy.
//!
//! Frames are recorded first by running simulator segments through the service,
//! then replayed through a fresh service on loopback with one worker, timing every
//! frame from send to reply. The service is deterministic, so a replay sees the
//! same motion the body really made; rendering is not part of the timed step. The
//! same frames also run through a segment session directly (no transport) for the
//! compute share.

use super::{EvalOptions, LocalServer, run_segments};
use navi_localnav::segment::{SegmentParams, SegmentSession, SegmentStart, make_policy};
use navi_localnav::wire::{FrameRequest, Reply, StartRequest};
use navi_localnav::{LocalNavConfig, LocalNavError};
use navi_proto::v1;
use serde_json::{Value, json};
use std::time::Instant;

/// Largest number of timed steps.
pub const MAX_BENCH_STEPS: usize = 1_000_000;

fn percentile_ms(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    (sorted[i] * 1000.0).round() / 1000.0
}

fn summary(mut ms: Vec<f64>) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len().max(1) as f64;
    (
        percentile_ms(&ms, 0.5),
        percentile_ms(&ms, 0.99),
        (mean * 1000.0).round() / 1000.0,
    )
}

fn compute_only(
    recordings: &[(v1::SegmentStart, Vec<v1::Frame>)],
    cfg: &LocalNavConfig,
    steps: usize,
) -> Result<Vec<f64>, LocalNavError> {
    let mut times = Vec::with_capacity(steps);
    'outer: loop {
        for (start, frames) in recordings {
            let req = StartRequest::try_from(start.clone())?;
            let params = SegmentParams::resolve(&req.params, cfg)?;
            let limits = cfg.image_limits;
            let start = SegmentStart {
                target_view: navi_vision::decode(&req.target_view, &limits).map_err(|source| {
                    LocalNavError::InvalidImage {
                        field: "start.target_view",
                        source,
                    }
                })?,
                point: req.point,
                goal_crop: None,
                params,
                floor_mask: None,
            };
            let policy = make_policy(&start, None)?;
            let (mut session, first) = SegmentSession::start(start, policy, cfg.tracker.clone())?;
            if first.is_end() {
                continue;
            }
            for f in frames {
                let fr = FrameRequest::try_from(f.clone())?;
                let t0 = Instant::now();
                let rgb = navi_vision::decode(&fr.rgb, &limits).map_err(|source| {
                    LocalNavError::InvalidImage {
                        field: "frame.rgb",
                        source,
                    }
                })?;
                let reply = session.on_frame(fr.seq, &rgb, None)?;
                times.push(t0.elapsed().as_secs_f64() * 1000.0);
                if times.len() >= steps {
                    break 'outer;
                }
                if reply.is_end() {
                    break;
                }
            }
        }
        if times.is_empty() {
            return Err(LocalNavError::Evaluation("no frames to replay".into()));
        }
    }
    Ok(times)
}

/// Times `steps` frames (at least 1, at most [`MAX_BENCH_STEPS`]).
pub async fn bench(steps: usize) -> Result<Value, LocalNavError> {
    let steps = steps.clamp(1, MAX_BENCH_STEPS);
    let opts = EvalOptions {
        segments: 24,
        seed: 11,
        segments_per_world: 6,
        concurrency: 1,
        ..EvalOptions::default()
    };
    // Record.
    let recorder = LocalServer::start(LocalNavConfig::default()).await?;
    let records = run_segments(&recorder.client, &opts, true).await;
    recorder.shutdown().await?;
    let recordings: Vec<(v1::SegmentStart, Vec<v1::Frame>)> = records?
        .into_iter()
        .filter_map(|r| r.recording)
        .filter(|(_, frames)| !frames.is_empty())
        .collect();
    if recordings.is_empty() {
        return Err(LocalNavError::Evaluation(
            "recording produced no frames".into(),
        ));
    }
    let frame_bytes = recordings[0]
        .1
        .first()
        .and_then(|f| f.rgb.as_ref())
        .map(|i| i.data.len())
        .unwrap_or(0);

    // Replay through the stream, one worker.
    let cfg = LocalNavConfig {
        workers: 1,
        ..LocalNavConfig::default()
    };
    let server = LocalServer::start(cfg.clone()).await?;
    let mut client = server.client.clone();
    let mut times = Vec::with_capacity(steps);
    let mut first_frames = Vec::new();
    let t_all = Instant::now();
    'outer: loop {
        for (start, frames) in &recordings {
            let (tx, rx) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(2);
            let send = |msg| {
                let tx = tx.clone();
                async move {
                    tx.send(v1::SegmentRequest { msg: Some(msg) })
                        .await
                        .map_err(|_| LocalNavError::Evaluation("request stream closed".into()))
                }
            };
            send(v1::segment_request::Msg::Start(start.clone())).await?;
            let mut responses = client
                .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
                .await
                .map_err(|e| LocalNavError::Evaluation(e.to_string()))?
                .into_inner();
            let first = responses
                .message()
                .await
                .map_err(|e| LocalNavError::Evaluation(e.to_string()))?;
            if first
                .map(Reply::try_from)
                .transpose()?
                .is_none_or(|r| r.is_end())
            {
                continue;
            }
            for (k, f) in frames.iter().enumerate() {
                let t0 = Instant::now();
                send(v1::segment_request::Msg::Frame(f.clone())).await?;
                let reply = responses
                    .message()
                    .await
                    .map_err(|e| LocalNavError::Evaluation(e.to_string()))?;
                let ms = t0.elapsed().as_secs_f64() * 1000.0;
                times.push(ms);
                if k == 0 {
                    first_frames.push(ms);
                }
                if times.len() >= steps {
                    break 'outer;
                }
                match reply.map(Reply::try_from).transpose()? {
                    Some(r) if !r.is_end() => {}
                    _ => break,
                }
            }
        }
    }
    let wall_s = t_all.elapsed().as_secs_f64();
    server.shutdown().await?;
    let (p50, p99, mean) = summary(times);
    let (f50, f99, _) = summary(first_frames);

    let recs = recordings.clone();
    let cfg2 = cfg.clone();
    let compute = tokio::task::spawn_blocking(move || compute_only(&recs, &cfg2, steps))
        .await
        .map_err(|e| LocalNavError::Worker(e.to_string()))??;
    let (c50, c99, cmean) = summary(compute);
    Ok(json!({
        "bench": "localnav",
        "p50_ms": p50,
        "p99_ms": p99,
        "mean_ms": mean,
        "steps": steps,
        "first_frame_p50_ms": f50,
        "first_frame_p99_ms": f99,
        "compute_p50_ms": c50,
        "compute_p99_ms": c99,
        "compute_mean_ms": cmean,
        "width": opts.width,
        "height": opts.height,
        "policy": "servo",
        "frame_bytes": frame_bytes,
        "recorded_segments": recordings.len(),
        "wall_s": (wall_s * 100.0).round() / 100.0,
    }))
}
