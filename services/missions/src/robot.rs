//! navi-robot's library side: a reference robot that drives a body of an
//! `Environment` server (navi-sim or any adapter) over the robot link. It sends only
//! what a real robot would: its factsheet, JPEG frames and acks. For tests and
//! demos it can add network delay, drop frames and disconnect.

use anyhow::Context;
use navi_proto::v1;
use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::robot_link_client::RobotLinkClient;
use navi_proto::v1::robot_message::Msg as Up;
use navi_proto::v1::server_message::Msg as Down;
use std::collections::VecDeque;
use std::time::Duration;
use tokio::sync::{mpsc, watch};

#[derive(Debug, Clone)]
pub struct RobotOptions {
    /// gRPC address of the orchestrator's robot link (`http://host:port`).
    pub orchestrator: String,
    pub robot_id: String,
    pub credential: String,
    /// gRPC address of the Environment that is this robot's body.
    pub environment: String,
    pub split: String,
    pub episode_id: String,
    /// Added before each action is executed (network and actuation delay).
    pub delay: Duration,
    /// Drops the frame of every n-th executed action (0: never); the orchestrator
    /// sends the order again and gets the frame then.
    pub drop_every: u32,
    /// Drops the link after this many executed actions (each value once).
    pub disconnect_after: Vec<u64>,
    /// Wait before reconnecting.
    pub reconnect_delay: Duration,
    pub heartbeat_interval: Duration,
    pub max_message_bytes: usize,
}

impl Default for RobotOptions {
    fn default() -> Self {
        RobotOptions {
            orchestrator: "http://127.0.0.1:50070".into(),
            robot_id: String::new(),
            credential: String::new(),
            environment: "http://127.0.0.1:50051".into(),
            split: "val_unseen".into(),
            episode_id: "0".into(),
            delay: Duration::ZERO,
            drop_every: 0,
            disconnect_after: Vec::new(),
            reconnect_delay: Duration::from_millis(500),
            heartbeat_interval: Duration::from_secs(1),
            max_message_bytes: 16 * 1024 * 1024,
        }
    }
}

/// What the robot has done so far (for logs and tests).
#[derive(Debug, Clone, Default)]
pub struct RobotStatus {
    /// The Environment session that is the body (the evaluator side may score it).
    pub session_id: String,
    /// The simulator episode's instruction (a convenience of a simulated robot: a
    /// real one has none; operators give the instruction with the mission).
    pub instruction: String,
    pub executed: u64,
    pub last_action_seq: u64,
    pub connections: u32,
    pub cancels: u32,
    pub frames_dropped: u32,
    pub pauses: u32,
    pub resumes: u32,
    /// Actions executed after the last cancel order arrived.
    pub executed_since_cancel: u64,
}

fn frame_msg(seq: u64, jpeg: &v1::Image, after: u64) -> v1::RobotMessage {
    v1::RobotMessage {
        seq,
        msg: Some(Up::Frame(v1::RobotFrame {
            rgb: Some(jpeg.clone()),
            after_action_seq: after,
        })),
    }
}

fn jpeg_frame(img: &v1::Image) -> anyhow::Result<v1::Image> {
    let j = navi_orchestrator::jpeg::jpeg_of(img).context("frame does not encode as JPEG")?;
    Ok(navi_orchestrator::jpeg::image_of_jpeg(&j))
}

/// Runs the robot until `shutdown`; reconnects whenever the link drops.
pub async fn run_robot(
    opts: RobotOptions,
    status: watch::Sender<RobotStatus>,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    tokio::pin!(shutdown);
    let ch = navi_service::runner::endpoint(&opts.environment)?
        .connect()
        .await
        .with_context(|| format!("connecting to the environment {}", opts.environment))?;
    let mut env = EnvironmentClient::new(ch)
        .max_decoding_message_size(opts.max_message_bytes)
        .max_encoding_message_size(opts.max_message_bytes);
    let reset = env
        .reset(v1::ResetRequest {
            split: opts.split.clone(),
            episode_id: opts.episode_id.clone(),
        })
        .await?
        .into_inner();
    let body = reset.body.context("reset without body spec")?;
    let first = reset
        .observation
        .and_then(|o| o.rgb)
        .context("reset without a frame")?;
    let session = reset.session_id.clone();
    status.send_modify(|s| {
        s.session_id = session.clone();
        s.instruction = reset.instruction.clone();
    });
    tracing::info!(session, instruction = %reset.instruction, "robot body ready");
    let factsheet = v1::Factsheet {
        hfov_deg: body.hfov_deg,
        image_width: first.width,
        image_height: first.height,
        forward_step_m: body.forward_step_m,
        turn_step_deg: body.turn_step_deg,
        camera_height_m: body.camera_height_m,
    };
    let mut frame = jpeg_frame(&first)?;
    let mut last_executed = 0u64;
    let mut executed = 0u64;
    let mut disconnects: VecDeque<u64> = {
        let mut d = opts.disconnect_after.clone();
        d.sort_unstable();
        d.into()
    };
    let mut cancelled = false;
    loop {
        let ch = match navi_service::runner::endpoint(&opts.orchestrator)?
            .connect()
            .await
        {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(error = %e, "orchestrator unreachable");
                tokio::select! {
                    _ = &mut shutdown => return Ok(()),
                    _ = tokio::time::sleep(opts.reconnect_delay) => continue,
                }
            }
        };
        let mut client = RobotLinkClient::new(ch)
            .max_decoding_message_size(opts.max_message_bytes)
            .max_encoding_message_size(opts.max_message_bytes);
        let (tx, rx) = mpsc::channel::<v1::RobotMessage>(32);
        let mut seq = 0u64;
        let mut next = || {
            seq += 1;
            seq
        };
        let hello = v1::RobotMessage {
            seq: next(),
            msg: Some(Up::Hello(v1::RobotHello {
                robot_id: opts.robot_id.clone(),
                credential: opts.credential.clone(),
            })),
        };
        let fs = v1::RobotMessage {
            seq: next(),
            msg: Some(Up::Factsheet(factsheet)),
        };
        let f0 = frame_msg(next(), &frame, last_executed);
        for m in [hello, fs, f0] {
            tx.send(m).await?;
        }
        let mut inbound = match client
            .open(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
        {
            Ok(r) => r.into_inner(),
            Err(s) if s.code() == tonic::Code::Unauthenticated => {
                anyhow::bail!("the orchestrator refused the robot: {}", s.message())
            }
            Err(s) => {
                tracing::warn!(error = %s, "robot link refused");
                tokio::select! {
                    _ = &mut shutdown => return Ok(()),
                    _ = tokio::time::sleep(opts.reconnect_delay) => continue,
                }
            }
        };
        status.send_modify(|s| s.connections += 1);
        let mut tick = tokio::time::interval(opts.heartbeat_interval);
        let drop_link = loop {
            let msg = tokio::select! {
                _ = &mut shutdown => return Ok(()),
                _ = tick.tick() => {
                    let hb = v1::RobotMessage { seq: next(), msg: Some(Up::Heartbeat(v1::Heartbeat { sent_unix_ms: 0 })) };
                    if tx.send(hb).await.is_err() { break false; }
                    continue;
                }
                m = inbound.message() => m,
            };
            let msg = match msg {
                Ok(Some(m)) => m,
                Ok(None) => break false,
                Err(e) => {
                    tracing::warn!(error = %e, "robot link closed by the orchestrator");
                    break false;
                }
            };
            match msg.msg {
                Some(Down::Welcome(w)) => {
                    tracing::info!(session = %w.session_id, resume_from_seq = w.resume_from_seq, "robot link open");
                }
                Some(Down::Action(order)) => {
                    if order.action_seq <= last_executed {
                        // A repeat of an order already executed: answer with the frame.
                        if tx
                            .send(frame_msg(next(), &frame, last_executed))
                            .await
                            .is_err()
                        {
                            break false;
                        }
                        continue;
                    }
                    if !opts.delay.is_zero() {
                        tokio::time::sleep(opts.delay).await;
                    }
                    let (ok, detail) = match env
                        .step(v1::StepRequest {
                            session_id: session.clone(),
                            action: order.action,
                        })
                        .await
                    {
                        Ok(r) => match r.into_inner().observation.and_then(|o| o.rgb) {
                            Some(img) => {
                                frame = jpeg_frame(&img)?;
                                (true, String::new())
                            }
                            None => (false, "no frame".to_string()),
                        },
                        Err(s) => (false, s.message().to_string()),
                    };
                    last_executed = order.action_seq;
                    executed += 1;
                    status.send_modify(|s| {
                        s.executed = executed;
                        s.last_action_seq = last_executed;
                        if cancelled {
                            s.executed_since_cancel += 1;
                        }
                    });
                    let ack = v1::RobotMessage {
                        seq: next(),
                        msg: Some(Up::Ack(v1::ActionAck {
                            action_seq: order.action_seq,
                            executed: ok,
                            detail,
                        })),
                    };
                    if tx.send(ack).await.is_err() {
                        break false;
                    }
                    if opts.drop_every > 0 && executed.is_multiple_of(u64::from(opts.drop_every)) {
                        status.send_modify(|s| s.frames_dropped += 1);
                    } else if tx
                        .send(frame_msg(next(), &frame, last_executed))
                        .await
                        .is_err()
                    {
                        break false;
                    }
                    if disconnects.front() == Some(&executed) {
                        disconnects.pop_front();
                        break true;
                    }
                }
                Some(Down::Instant(i)) => {
                    let kind = v1::InstantActionKind::try_from(i.kind).unwrap_or_default();
                    tracing::info!(?kind, mission = %i.mission_id, "instant action");
                    if kind == v1::InstantActionKind::Pause {
                        status.send_modify(|s| s.pauses += 1);
                    }
                    if kind == v1::InstantActionKind::Resume {
                        status.send_modify(|s| s.resumes += 1);
                    }
                    if kind == v1::InstantActionKind::Cancel {
                        cancelled = true;
                        status.send_modify(|s| {
                            s.cancels += 1;
                            s.executed_since_cancel = 0;
                        });
                    }
                }
                Some(Down::Heartbeat(_)) | None => {}
            }
        };
        if drop_link {
            tracing::info!(executed, "dropping the robot link on purpose");
        }
        drop(inbound);
        drop(tx);
        drop(client);
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            _ = tokio::time::sleep(opts.reconnect_delay) => {}
        }
    }
}
