//! The `navi.v1.LocalNav` gRPC service: one bidirectional stream per segment.
//!
//! Protocol: the first client message is a SegmentStart; the service answers it with
//! the first ActionCommand (seq 0, computed on the target view). Then every Frame
//! (strictly increasing `seq`, same size as the target view) is answered with an
//! ActionCommand for that seq, or with the segment's end (Arrival or Failure), after
//! which the service closes the stream. Protocol and input errors end the stream
//! with INVALID_ARGUMENT; a client that goes away ends the segment with nothing left
//! behind (the stream's state lives in the response stream itself, no task is
//! spawned per segment). All image and model work runs on the blocking pool, at most
//! `workers` frames at once.

use crate::config::LocalNavConfig;
use crate::error::LocalNavError;
use crate::policy::VintModel;
use crate::segment::{SegmentParams, SegmentSession, SegmentStart, make_policy};
use crate::wire::{FrameRequest, Reply, Request, StartRequest};
use futures::{Stream, StreamExt};
use navi_domain::{FailureReason, ImageLimits, SegmentOutcome};
use navi_proto::v1;
use navi_proto::v1::local_nav_server::{LocalNav, LocalNavServer};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use tokio::sync::Semaphore;
use tokio::time::Instant;
use tonic::{Status, Streaming};

type Inbound = Pin<Box<dyn Stream<Item = Result<v1::SegmentRequest, Status>> + Send>>;
/// The response stream of one segment.
pub type SegmentStream = Pin<Box<dyn Stream<Item = Result<v1::SegmentResponse, Status>> + Send>>;

struct Inner {
    cfg: LocalNavConfig,
    vint: Option<Arc<VintModel>>,
    workers: Arc<Semaphore>,
    active: AtomicUsize,
}

/// The LocalNav service. Cheap to clone; clones share their limits.
#[derive(Clone)]
pub struct LocalNavService {
    inner: Arc<Inner>,
}

struct ActiveGuard(Arc<Inner>);

impl Drop for ActiveGuard {
    fn drop(&mut self) {
        self.0.active.fetch_sub(1, Ordering::SeqCst);
    }
}

impl LocalNavService {
    /// Builds the service; loads the ViNT model when one is configured (blocking).
    pub fn new(cfg: LocalNavConfig) -> Result<Self, LocalNavError> {
        let vint = match &cfg.vint_model {
            Some(path) => Some(Arc::new(VintModel::from_file(path, cfg.vint_threads)?)),
            None => None,
        };
        Ok(Self::with_model(cfg, vint))
    }

    /// Builds the service around an already loaded model (or none).
    pub fn with_model(cfg: LocalNavConfig, vint: Option<Arc<VintModel>>) -> Self {
        let workers = Arc::new(Semaphore::new(cfg.workers.max(1)));
        LocalNavService {
            inner: Arc::new(Inner {
                cfg,
                vint,
                workers,
                active: AtomicUsize::new(0),
            }),
        }
    }

    pub fn config(&self) -> &LocalNavConfig {
        &self.inner.cfg
    }

    /// Segments whose stream is currently open.
    pub fn active_segments(&self) -> usize {
        self.inner.active.load(Ordering::SeqCst)
    }

    fn admit(&self) -> Result<ActiveGuard, LocalNavError> {
        let limit = self.inner.cfg.max_segments;
        let before = self.inner.active.fetch_add(1, Ordering::SeqCst);
        let guard = ActiveGuard(self.inner.clone());
        if before >= limit {
            return Err(LocalNavError::Busy { limit });
        }
        Ok(guard)
    }

    /// Drives one segment over any stream of requests (the gRPC handler uses the
    /// client's stream; in-process callers may pass their own).
    pub fn drive<S>(&self, inbound: S) -> Result<SegmentStream, LocalNavError>
    where
        S: Stream<Item = Result<v1::SegmentRequest, Status>> + Send + 'static,
    {
        let guard = self.admit()?;
        let state = StreamState {
            inner: self.inner.clone(),
            inbound: Box::pin(inbound),
            phase: Phase::AwaitStart,
            _guard: guard,
        };
        Ok(Box::pin(futures::stream::unfold(state, next_response)))
    }

    /// Serves LocalNav (plus health and reflection) on `listener` until `shutdown`.
    pub async fn serve(
        self,
        listener: tokio::net::TcpListener,
        shutdown: impl Future<Output = ()> + Send,
    ) -> Result<(), LocalNavError> {
        let server_cfg = self.inner.cfg.server.clone();
        let routes = tonic::service::Routes::new(navi_service::limit!(
            LocalNavServer::new(self),
            server_cfg
        ));
        navi_service::serve(
            &server_cfg,
            routes,
            &["navi.v1.LocalNav"],
            listener,
            shutdown,
        )
        .await?;
        Ok(())
    }
}

/// Builds the service from `cfg` and serves it on `listener` until `shutdown`.
pub async fn run(
    cfg: LocalNavConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), LocalNavError> {
    let svc = tokio::task::spawn_blocking(move || LocalNavService::new(cfg))
        .await
        .map_err(|e| LocalNavError::Worker(e.to_string()))??;
    svc.serve(listener, shutdown).await
}

#[tonic::async_trait]
impl LocalNav for LocalNavService {
    type SegmentStream = SegmentStream;

    async fn segment(
        &self,
        request: tonic::Request<Streaming<v1::SegmentRequest>>,
    ) -> Result<tonic::Response<Self::SegmentStream>, Status> {
        let stream = self.drive(request.into_inner())?;
        Ok(tonic::Response::new(stream))
    }
}

enum Phase {
    AwaitStart,
    Running {
        session: Box<SegmentSession>,
        deadline: Instant,
    },
    Done,
}

struct StreamState {
    inner: Arc<Inner>,
    inbound: Inbound,
    phase: Phase,
    _guard: ActiveGuard,
}

/// Runs `f` on the blocking pool, at most `workers` at once.
async fn blocking<T: Send + 'static>(
    inner: &Inner,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, LocalNavError> {
    let permit = inner
        .workers
        .clone()
        .acquire_owned()
        .await
        .map_err(|e| LocalNavError::Worker(e.to_string()))?;
    tokio::task::spawn_blocking(move || {
        let _permit = permit;
        f()
    })
    .await
    .map_err(|e| LocalNavError::Worker(e.to_string()))
}

/// The status that ends a stream whose next client message could not be read, or
/// `None` when the client cancelled (nobody is listening). Ending with OK here told a
/// client that a segment had ended without Arrival or Failure.
fn inbound_error(e: &Status) -> Option<Status> {
    tracing::debug!(code = ?e.code(), error = %e.message(), "segment message unreadable");
    match e.code() {
        tonic::Code::Cancelled => None,
        // tonic's answer to a message over the server's receive limit.
        tonic::Code::OutOfRange | tonic::Code::ResourceExhausted => Some(navi_service::status(
            navi_service::ErrorCode::ResourceExhausted,
            "message_too_large",
            "a segment message is larger than the server accepts",
        )),
        _ => Some(navi_service::status(
            navi_service::ErrorCode::InvalidArgument,
            "undecodable_message",
            "a segment message cannot be decoded",
        )),
    }
}

fn decode(
    img: &navi_domain::EncodedImage,
    limits: &ImageLimits,
    field: &'static str,
) -> Result<navi_domain::RgbImage, LocalNavError> {
    navi_vision::decode(img, limits).map_err(|source| match source {
        navi_vision::VisionError::OpenCv(e) => LocalNavError::OpenCv(e),
        source => LocalNavError::InvalidImage { field, source },
    })
}

fn begin(
    req: StartRequest,
    cfg: &LocalNavConfig,
    vint: Option<&Arc<VintModel>>,
) -> Result<(SegmentSession, Reply), LocalNavError> {
    let params = SegmentParams::resolve(&req.params, cfg)?;
    let target_view = decode(&req.target_view, &cfg.image_limits, "start.target_view")?;
    let goal_crop = req
        .goal_crop
        .as_ref()
        .map(|g| decode(g, &cfg.image_limits, "start.goal_crop"))
        .transpose()?;
    let start = SegmentStart {
        target_view,
        point: req.point,
        goal_crop,
        params,
        floor_mask: req.floor_mask,
    };
    let policy = make_policy(&start, vint)?;
    SegmentSession::start(start, policy, cfg.tracker.clone())
}

fn advance(
    session: &mut SegmentSession,
    frame: FrameRequest,
    limits: &ImageLimits,
) -> Result<Reply, LocalNavError> {
    let rgb = decode(&frame.rgb, limits, "frame.rgb")?;
    session.on_frame(frame.seq, &rgb, frame.floor_mask.as_ref())
}

mod metrics {
    use navi_service::metrics::{HistogramFamily, counter_family, histogram_family};
    use prometheus_client::encoding::EncodeLabelSet;
    use prometheus_client::metrics::counter::Counter;
    use prometheus_client::metrics::family::Family;
    use std::sync::OnceLock;

    #[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
    pub struct PolicyLabel {
        pub policy: String,
    }

    #[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
    pub struct EndLabel {
        pub policy: String,
        pub end: String,
    }

    pub struct M {
        pub step: HistogramFamily<PolicyLabel>,
        pub segments: Family<EndLabel, Counter>,
    }

    pub fn get() -> &'static M {
        static M: OnceLock<M> = OnceLock::new();
        M.get_or_init(|| M {
            step: histogram_family(
                "navi_localnav_step_duration_seconds",
                "one segment step: frame decode, point tracking and the policy, by policy",
            ),
            segments: counter_family(
                "navi_localnav_segments",
                "motion segments ended, by policy and end (arrival or the failure reason)",
            ),
        })
    }
}

fn log_end(outcome: &SegmentOutcome, policy: &str) {
    let end = match outcome {
        SegmentOutcome::Arrival { .. } => "arrival".to_string(),
        SegmentOutcome::Failure { reason, .. } => format!("{reason:?}").to_lowercase(),
    };
    metrics::get()
        .segments
        .get_or_create(&metrics::EndLabel {
            policy: policy.to_string(),
            end,
        })
        .inc();
    match outcome {
        SegmentOutcome::Arrival { actions } => {
            tracing::debug!(policy, steps = actions.len(), "segment arrived");
        }
        SegmentOutcome::Failure {
            reason,
            actions,
            detail,
        } => {
            tracing::debug!(
                policy,
                ?reason,
                steps = actions.len(),
                detail,
                "segment failed"
            );
        }
    }
}

type Item = Result<v1::SegmentResponse, Status>;

async fn next_response(mut st: StreamState) -> Option<(Item, StreamState)> {
    match std::mem::replace(&mut st.phase, Phase::Done) {
        Phase::Done => None,
        Phase::AwaitStart => {
            let first = tokio::time::timeout(st.inner.cfg.start_timeout, st.inbound.next()).await;
            let msg = match first {
                Err(_) => {
                    let e = navi_service::status(
                        navi_service::ErrorCode::DeadlineExceeded,
                        "start_timeout",
                        format!(
                            "no segment start within {} ms",
                            st.inner.cfg.start_timeout.as_millis()
                        ),
                    );
                    return Some((Err(e), st));
                }
                // The client went away or closed before starting: nothing to do.
                Ok(None) => return None,
                Ok(Some(Err(e))) => return inbound_error(&e).map(|e| (Err(e), st)),
                Ok(Some(Ok(msg))) => msg,
            };
            let req = match Request::try_from(msg) {
                Ok(Request::Start(s)) => *s,
                Ok(Request::Frame(_)) => {
                    let e = LocalNavError::invalid(
                        "segment_request",
                        "the first message of a segment must be a start",
                    );
                    return Some((Err(e.into()), st));
                }
                Err(e) => return Some((Err(e.into()), st)),
            };
            let inner = st.inner.clone();
            let started = Instant::now();
            let res = blocking(&st.inner, move || {
                navi_service::cpu::metered("localnav.begin", || {
                    begin(req, &inner.cfg, inner.vint.as_ref())
                })
            })
            .await;
            match res.and_then(|r| r) {
                Err(e) => Some((Err(e.into()), st)),
                Ok((session, reply)) => {
                    if let Reply::End(outcome) = &reply {
                        log_end(outcome, session.policy_name());
                    } else {
                        st.phase = Phase::Running {
                            deadline: started + session.params().timeout,
                            session: Box::new(session),
                        };
                    }
                    Some((Ok(reply.into()), st))
                }
            }
        }
        Phase::Running {
            mut session,
            deadline,
        } => {
            // The client owes the next frame within the idle timeout: a stream that
            // sends a start and then nothing must not hold its slot for the whole
            // segment timeout.
            let idle = st.inner.cfg.idle_timeout;
            let idle_deadline = Instant::now() + idle;
            let next =
                tokio::time::timeout_at(deadline.min(idle_deadline), st.inbound.next()).await;
            let msg = match next {
                Err(_) if idle_deadline < deadline => {
                    tracing::debug!(steps = session.actions().len(), "segment client idle");
                    let e = navi_service::status(
                        navi_service::ErrorCode::DeadlineExceeded,
                        "idle_timeout",
                        format!("no frame within {} ms of the last reply", idle.as_millis()),
                    );
                    return Some((Err(e), st));
                }
                Err(_) => {
                    let reply = session.fail(
                        FailureReason::Timeout,
                        format!(
                            "segment took longer than {} ms",
                            session.params().timeout.as_millis()
                        ),
                    );
                    if let Reply::End(o) = &reply {
                        log_end(o, session.policy_name());
                    }
                    return Some((Ok(reply.into()), st));
                }
                Ok(None) => {
                    tracing::debug!(steps = session.actions().len(), "client left the segment");
                    return None;
                }
                Ok(Some(Err(e))) => return inbound_error(&e).map(|e| (Err(e), st)),
                Ok(Some(Ok(msg))) => msg,
            };
            let frame = match Request::try_from(msg) {
                Ok(Request::Frame(f)) => f,
                Ok(Request::Start(_)) => {
                    let e = LocalNavError::invalid(
                        "segment_request",
                        "a segment has exactly one start; open a new stream for a new segment",
                    );
                    return Some((Err(e.into()), st));
                }
                Err(e) => return Some((Err(e.into()), st)),
            };
            if Instant::now() >= deadline {
                let reply = session.fail(
                    FailureReason::Timeout,
                    format!(
                        "segment took longer than {} ms",
                        session.params().timeout.as_millis()
                    ),
                );
                return Some((Ok(reply.into()), st));
            }
            let limits = st.inner.cfg.image_limits;
            let step_started = Instant::now();
            let res = blocking(&st.inner, move || {
                let r = navi_service::cpu::metered("localnav.track", || {
                    advance(&mut session, frame, &limits)
                });
                (session, r)
            })
            .await;
            if let Ok((session, _)) = &res {
                metrics::get()
                    .step
                    .get_or_create(&metrics::PolicyLabel {
                        policy: session.policy_name().to_string(),
                    })
                    .observe(step_started.elapsed().as_secs_f64());
            }
            match res {
                Err(e) => Some((Err(e.into()), st)),
                Ok((_, Err(e))) => Some((Err(e.into()), st)),
                Ok((session, Ok(reply))) => {
                    if let Reply::End(o) = &reply {
                        log_end(o, session.policy_name());
                    } else {
                        st.phase = Phase::Running { session, deadline };
                    }
                    Some((Ok(reply.into()), st))
                }
            }
        }
    }
}
