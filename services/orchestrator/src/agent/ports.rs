//! What the loop needs of each agent-side service, as traits: the gRPC clients
//! implement them for the cluster, and a test can implement them in memory to drive
//! the loop without processes. Requests and replies stay the wire messages; a
//! failure is the service's `tonic::Status`, which the loop tells apart (a bad
//! backbone answer falls back, anything else ends the episode).

use super::{AgentError, rpc};
use navi_proto::v1;
use navi_proto::v1::local_nav_client::LocalNavClient;
use navi_proto::v1::perception_client::PerceptionClient;
use navi_proto::v1::place_client::PlaceClient;
use navi_proto::v1::reasoning_client::ReasoningClient;
use navi_service::runner::Channel;
use std::time::Duration;
use tonic::Status;

/// The reasoning service: decomposition, view ranking, refinement, verification.
#[tonic::async_trait]
pub trait ReasoningPort: Send {
    async fn decompose(&mut self, r: v1::DecomposeRequest)
    -> Result<v1::DecomposeResponse, Status>;
    async fn rank_views(
        &mut self,
        r: v1::RankViewsRequest,
    ) -> Result<v1::RankViewsResponse, Status>;
    async fn refine_view(
        &mut self,
        r: v1::RefineViewRequest,
    ) -> Result<v1::RefineViewResponse, Status>;
    async fn verify_progress(
        &mut self,
        r: v1::VerifyProgressRequest,
    ) -> Result<v1::VerifyProgressResponse, Status>;
}

/// The place service: visit descriptors, association, keyframe matching.
#[tonic::async_trait]
pub trait PlacePort: Send {
    async fn build_visit(
        &mut self,
        r: v1::BuildVisitRequest,
    ) -> Result<v1::BuildVisitResponse, Status>;
    async fn associate(&mut self, r: v1::AssociateRequest)
    -> Result<v1::AssociateResponse, Status>;
    async fn match_view(
        &mut self,
        r: v1::MatchViewRequest,
    ) -> Result<v1::MatchViewResponse, Status>;
}

/// The perception service: floor masks and open-vocabulary detection.
#[tonic::async_trait]
pub trait PerceptionPort: Send {
    async fn floor_mask(
        &mut self,
        r: v1::FloorMaskRequest,
    ) -> Result<v1::FloorMaskResponse, Status>;
    async fn detect(&mut self, r: v1::DetectRequest) -> Result<v1::DetectResponse, Status>;
}

/// Local navigation: one motion segment is a conversation, opened with its start
/// message; the service answers with actions (each answered by the frame it
/// produced) until it reports arrival or failure.
#[tonic::async_trait]
pub trait LocalNavPort: Send {
    async fn open(&mut self, start: v1::SegmentStart)
    -> Result<Box<dyn SegmentStream>, AgentError>;
}

/// One open segment.
#[tonic::async_trait]
pub trait SegmentStream: Send {
    /// The next reply; `None` when the service ended the stream.
    async fn next(&mut self) -> Result<Option<v1::SegmentResponse>, AgentError>;
    /// The frame an action produced.
    async fn frame(&mut self, frame: v1::Frame) -> Result<(), AgentError>;
}

/// The services one episode talks to. Perception is optional: without it the loop
/// heads straight ahead at the configured row.
pub struct Ports<'a> {
    pub reasoning: Box<dyn ReasoningPort + 'a>,
    pub localnav: Box<dyn LocalNavPort + 'a>,
    pub place: Box<dyn PlacePort + 'a>,
    pub perception: Option<Box<dyn PerceptionPort + 'a>>,
}

/// How the loop's calls ride out a service that restarts or stops answering
/// (issue 18, defect 3): every unary call has a deadline, a call refused for want of
/// the service (UNAVAILABLE: connection refused or reset while it restarts) is tried
/// again with backoff while the patience lasts, and a segment whose localnav stops
/// answering ends DEADLINE_EXCEEDED instead of hanging the episode. Every call the
/// loop makes is safe to repeat: reasoning, place and perception answer from the
/// request alone, and a segment is only reopened before its first action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CallPolicy {
    /// Deadline of one place or perception call.
    pub deadline: Duration,
    /// Deadline of one reasoning call: a VLM call, its repair round and its wait for
    /// the backbone's concurrency limit.
    pub reasoning_deadline: Duration,
    /// How long calls refused as UNAVAILABLE are tried again (zero: never), with
    /// backoff from 100 ms doubling to 2 s.
    pub patience: Duration,
    /// Longest wait for localnav's next reply in a segment.
    pub segment_idle: Duration,
}

impl Default for CallPolicy {
    fn default() -> Self {
        CallPolicy {
            deadline: Duration::from_secs(60),
            reasoning_deadline: Duration::from_secs(600),
            patience: Duration::from_secs(30),
            segment_idle: Duration::from_secs(30),
        }
    }
}

const FIRST_BACKOFF: Duration = Duration::from_millis(100);
const MAX_BACKOFF: Duration = Duration::from_secs(2);

/// Whether a failed call may succeed when tried again unchanged: the service was not
/// there (UNAVAILABLE; the reasoning service also answers UNAVAILABLE when its
/// backbone is overloaded after its own retries) or the connection broke under the
/// call (tonic reports a reset transport as UNKNOWN "transport error").
pub fn is_transient(status: &Status) -> bool {
    match status.code() {
        tonic::Code::Unavailable => true,
        tonic::Code::Unknown => {
            let m = status.message();
            m.contains("transport error") || m.contains("connection") || m.contains("h2 protocol")
        }
        _ => false,
    }
}

/// One unary call under `policy`: `call` is made again (with a fresh request) while
/// it fails transiently and the patience lasts; each try has `deadline`, sent to the
/// server as `grpc-timeout` and enforced here.
async fn with_policy<T, F, Fut>(
    policy: CallPolicy,
    deadline: Duration,
    rpc: &'static str,
    mut call: F,
) -> Result<T, Status>
where
    F: FnMut(Duration) -> Fut + Send,
    Fut: std::future::Future<Output = Result<tonic::Response<T>, Status>> + Send,
    T: Send,
{
    let started = tokio::time::Instant::now();
    let mut backoff = FIRST_BACKOFF;
    let mut tries = 1u32;
    loop {
        let late = || {
            Status::deadline_exceeded(format!("{rpc}: no answer in {} ms", deadline.as_millis()))
        };
        let answer = match tokio::time::timeout(deadline, call(deadline)).await {
            // tonic enforces the `grpc-timeout` it sent as CANCELLED "Timeout expired".
            Ok(Err(s))
                if s.code() == tonic::Code::Cancelled && s.message() == "Timeout expired" =>
            {
                Err(late())
            }
            Ok(a) => a.map(tonic::Response::into_inner),
            Err(_) => Err(late()),
        };
        match answer {
            Err(s) if is_transient(&s) && started.elapsed() + backoff <= policy.patience => {
                tracing::warn!(rpc, tries, code = ?s.code(), "service unavailable; trying again");
                crate::metrics::call_retried(rpc);
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(MAX_BACKOFF);
                tries += 1;
            }
            Err(s) if tries > 1 => {
                return Err(Status::new(
                    s.code(),
                    format!("{} (after {tries} tries)", s.message()),
                ));
            }
            answer => return answer,
        }
    }
}

/// `r` as a request with `deadline` sent along (`grpc-timeout`).
fn request<R>(r: R, deadline: Duration) -> tonic::Request<R> {
    let mut req = tonic::Request::new(r);
    req.set_timeout(deadline);
    req
}

/// A gRPC client as a port, its calls under a [`CallPolicy`].
pub struct Grpc<'a, C> {
    pub client: &'a mut C,
    pub policy: CallPolicy,
}

macro_rules! unary {
    ($self:ident, $client:ty, $method:ident, $r:ident, $deadline:expr, $rpc:literal) => {{
        let client: $client = $self.client.clone();
        with_policy($self.policy, $deadline, $rpc, move |d| {
            let mut c = client.clone();
            let r = $r.clone();
            async move { c.$method(request(r, d)).await }
        })
        .await
    }};
}

#[tonic::async_trait]
impl ReasoningPort for Grpc<'_, ReasoningClient<Channel>> {
    async fn decompose(
        &mut self,
        r: v1::DecomposeRequest,
    ) -> Result<v1::DecomposeResponse, Status> {
        let d = self.policy.reasoning_deadline;
        unary!(self, ReasoningClient<Channel>, decompose, r, d, "Decompose")
    }
    async fn rank_views(
        &mut self,
        r: v1::RankViewsRequest,
    ) -> Result<v1::RankViewsResponse, Status> {
        let d = self.policy.reasoning_deadline;
        unary!(
            self,
            ReasoningClient<Channel>,
            rank_views,
            r,
            d,
            "RankViews"
        )
    }
    async fn refine_view(
        &mut self,
        r: v1::RefineViewRequest,
    ) -> Result<v1::RefineViewResponse, Status> {
        let d = self.policy.reasoning_deadline;
        unary!(
            self,
            ReasoningClient<Channel>,
            refine_view,
            r,
            d,
            "RefineView"
        )
    }
    async fn verify_progress(
        &mut self,
        r: v1::VerifyProgressRequest,
    ) -> Result<v1::VerifyProgressResponse, Status> {
        let d = self.policy.reasoning_deadline;
        unary!(
            self,
            ReasoningClient<Channel>,
            verify_progress,
            r,
            d,
            "VerifyProgress"
        )
    }
}

#[tonic::async_trait]
impl PlacePort for Grpc<'_, PlaceClient<Channel>> {
    async fn build_visit(
        &mut self,
        r: v1::BuildVisitRequest,
    ) -> Result<v1::BuildVisitResponse, Status> {
        let d = self.policy.deadline;
        unary!(self, PlaceClient<Channel>, build_visit, r, d, "BuildVisit")
    }
    async fn associate(
        &mut self,
        r: v1::AssociateRequest,
    ) -> Result<v1::AssociateResponse, Status> {
        let d = self.policy.deadline;
        unary!(self, PlaceClient<Channel>, associate, r, d, "Associate")
    }
    async fn match_view(
        &mut self,
        r: v1::MatchViewRequest,
    ) -> Result<v1::MatchViewResponse, Status> {
        let d = self.policy.deadline;
        unary!(self, PlaceClient<Channel>, match_view, r, d, "MatchView")
    }
}

#[tonic::async_trait]
impl PerceptionPort for Grpc<'_, PerceptionClient<Channel>> {
    async fn floor_mask(
        &mut self,
        r: v1::FloorMaskRequest,
    ) -> Result<v1::FloorMaskResponse, Status> {
        let d = self.policy.deadline;
        unary!(
            self,
            PerceptionClient<Channel>,
            floor_mask,
            r,
            d,
            "FloorMask"
        )
    }
    async fn detect(&mut self, r: v1::DetectRequest) -> Result<v1::DetectResponse, Status> {
        let d = self.policy.deadline;
        unary!(self, PerceptionClient<Channel>, detect, r, d, "Detect")
    }
}

/// A segment over the gRPC bidirectional stream; the request side is bounded and
/// every wait for a reply is bounded by the policy's `segment_idle`.
struct GrpcSegment {
    tx: tokio::sync::mpsc::Sender<v1::SegmentRequest>,
    replies: tonic::Streaming<v1::SegmentResponse>,
    idle: Duration,
}

/// Localnav went away under a segment (its side of the stream is gone).
fn closed() -> AgentError {
    AgentError::Rpc {
        service: "localnav",
        status: Status::unavailable("Segment: the stream closed"),
    }
}

#[tonic::async_trait]
impl LocalNavPort for Grpc<'_, LocalNavClient<Channel>> {
    /// Opens the stream, again while localnav is unavailable and the patience lasts:
    /// no action has been taken before the service's first reply.
    async fn open(
        &mut self,
        start: v1::SegmentStart,
    ) -> Result<Box<dyn SegmentStream>, AgentError> {
        let idle = self.policy.segment_idle;
        let (tx, replies) = with_policy(self.policy, idle, "Segment", |_| {
            let mut c = self.client.clone();
            let start = start.clone();
            async move {
                let (tx, rx) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(4);
                tx.send(v1::SegmentRequest {
                    msg: Some(v1::segment_request::Msg::Start(start)),
                })
                .await
                .map_err(|_| Status::unavailable("localnav stream closed"))?;
                let replies = c
                    .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
                    .await?;
                Ok(replies.map(|r| (tx, r)))
            }
        })
        .await
        .map_err(rpc("localnav"))?;
        Ok(Box::new(GrpcSegment { tx, replies, idle }))
    }
}

#[tonic::async_trait]
impl SegmentStream for GrpcSegment {
    async fn next(&mut self) -> Result<Option<v1::SegmentResponse>, AgentError> {
        match tokio::time::timeout(self.idle, self.replies.message()).await {
            Ok(m) => m.map_err(rpc("localnav")),
            Err(_) => Err(AgentError::Rpc {
                service: "localnav",
                status: Status::deadline_exceeded(format!(
                    "Segment: no reply in {} ms",
                    self.idle.as_millis()
                )),
            }),
        }
    }
    async fn frame(&mut self, frame: v1::Frame) -> Result<(), AgentError> {
        self.tx
            .send(v1::SegmentRequest {
                msg: Some(v1::segment_request::Msg::Frame(frame)),
            })
            .await
            .map_err(|_| closed())
    }
}

/// A port borrowed (a test keeps its in-memory service to read it afterwards).
#[tonic::async_trait]
impl<T: ReasoningPort + ?Sized> ReasoningPort for &mut T {
    async fn decompose(
        &mut self,
        r: v1::DecomposeRequest,
    ) -> Result<v1::DecomposeResponse, Status> {
        (**self).decompose(r).await
    }
    async fn rank_views(
        &mut self,
        r: v1::RankViewsRequest,
    ) -> Result<v1::RankViewsResponse, Status> {
        (**self).rank_views(r).await
    }
    async fn refine_view(
        &mut self,
        r: v1::RefineViewRequest,
    ) -> Result<v1::RefineViewResponse, Status> {
        (**self).refine_view(r).await
    }
    async fn verify_progress(
        &mut self,
        r: v1::VerifyProgressRequest,
    ) -> Result<v1::VerifyProgressResponse, Status> {
        (**self).verify_progress(r).await
    }
}

#[tonic::async_trait]
impl<T: PlacePort + ?Sized> PlacePort for &mut T {
    async fn build_visit(
        &mut self,
        r: v1::BuildVisitRequest,
    ) -> Result<v1::BuildVisitResponse, Status> {
        (**self).build_visit(r).await
    }
    async fn associate(
        &mut self,
        r: v1::AssociateRequest,
    ) -> Result<v1::AssociateResponse, Status> {
        (**self).associate(r).await
    }
    async fn match_view(
        &mut self,
        r: v1::MatchViewRequest,
    ) -> Result<v1::MatchViewResponse, Status> {
        (**self).match_view(r).await
    }
}

#[tonic::async_trait]
impl<T: LocalNavPort + ?Sized> LocalNavPort for &mut T {
    async fn open(
        &mut self,
        start: v1::SegmentStart,
    ) -> Result<Box<dyn SegmentStream>, AgentError> {
        (**self).open(start).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navi_proto::v1::local_nav_server::{LocalNav, LocalNavServer};
    use navi_proto::v1::perception_server::{Perception, PerceptionServer};
    use std::pin::Pin;
    use tokio_stream::wrappers::TcpListenerStream;

    /// Perception that answers every call with an empty reply.
    struct Blank;

    #[tonic::async_trait]
    impl Perception for Blank {
        async fn detect(
            &self,
            _: tonic::Request<v1::DetectRequest>,
        ) -> Result<tonic::Response<v1::DetectResponse>, Status> {
            Ok(tonic::Response::new(v1::DetectResponse::default()))
        }
        async fn floor_mask(
            &self,
            _: tonic::Request<v1::FloorMaskRequest>,
        ) -> Result<tonic::Response<v1::FloorMaskResponse>, Status> {
            Ok(tonic::Response::new(v1::FloorMaskResponse::default()))
        }
        async fn scene_labels(
            &self,
            _: tonic::Request<v1::SceneLabelsRequest>,
        ) -> Result<tonic::Response<v1::SceneLabelsResponse>, Status> {
            Ok(tonic::Response::new(v1::SceneLabelsResponse::default()))
        }
    }

    /// Local navigation that opens every segment and then never says anything (a
    /// SIGSTOPped process looks like this from the client).
    struct Mute;

    type Replies = Pin<Box<dyn futures::Stream<Item = Result<v1::SegmentResponse, Status>> + Send>>;

    #[tonic::async_trait]
    impl LocalNav for Mute {
        type SegmentStream = Replies;
        async fn segment(
            &self,
            _: tonic::Request<tonic::Streaming<v1::SegmentRequest>>,
        ) -> Result<tonic::Response<Replies>, Status> {
            Ok(tonic::Response::new(Box::pin(futures::stream::pending())))
        }
    }

    fn policy(patience_ms: u64, deadline_ms: u64) -> CallPolicy {
        CallPolicy {
            deadline: Duration::from_millis(deadline_ms),
            reasoning_deadline: Duration::from_millis(deadline_ms),
            patience: Duration::from_millis(patience_ms),
            segment_idle: Duration::from_millis(deadline_ms),
        }
    }

    /// A loopback port nothing listens on (yet).
    async fn free_addr() -> std::net::SocketAddr {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        l.local_addr().expect("addr")
    }

    fn perception_at(addr: std::net::SocketAddr) -> PerceptionClient<Channel> {
        PerceptionClient::new(
            navi_service::runner::connect_lazy(&format!("http://{addr}")).expect("channel"),
        )
    }

    async fn detect(client: &mut PerceptionClient<Channel>, p: CallPolicy) -> Result<(), Status> {
        let mut port = Grpc { client, policy: p };
        port.detect(v1::DetectRequest::default()).await.map(|_| ())
    }

    #[tokio::test]
    async fn a_call_waits_out_a_service_that_is_restarting() {
        let addr = free_addr().await;
        let server = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(600)).await;
            let l = tokio::net::TcpListener::bind(addr).await.expect("rebind");
            tonic::transport::Server::builder()
                .add_service(PerceptionServer::new(Blank))
                .serve_with_incoming(TcpListenerStream::new(l))
                .await
        });
        let mut client = perception_at(addr);
        let t = std::time::Instant::now();
        detect(&mut client, policy(10_000, 5_000))
            .await
            .expect("answered once the service is back");
        assert!(
            t.elapsed() >= Duration::from_millis(500),
            "{:?}",
            t.elapsed()
        );
        server.abort();
    }

    #[tokio::test]
    async fn without_patience_a_missing_service_fails_at_once_and_transiently() {
        let addr = free_addr().await;
        let mut client = perception_at(addr);
        let t = std::time::Instant::now();
        let err = detect(&mut client, policy(0, 5_000))
            .await
            .expect_err("nothing listens");
        assert_eq!(err.code(), tonic::Code::Unavailable, "{err}");
        assert!(is_transient(&err));
        assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
    }

    #[tokio::test]
    async fn a_service_that_accepts_and_never_answers_meets_the_deadline() {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = l.local_addr().expect("addr");
        // Accepts connections and holds them without a byte of HTTP/2.
        let hold = tokio::spawn(async move {
            let mut held = Vec::new();
            while let Ok((s, _)) = l.accept().await {
                held.push(s);
            }
        });
        let mut client = perception_at(addr);
        let t = std::time::Instant::now();
        let err = detect(&mut client, policy(10_000, 300))
            .await
            .expect_err("no answer");
        assert_eq!(err.code(), tonic::Code::DeadlineExceeded, "{err}");
        assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
        hold.abort();
    }

    #[tokio::test]
    async fn a_segment_whose_localnav_stops_answering_ends_instead_of_hanging() {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = l.local_addr().expect("addr");
        let server = tokio::spawn(
            tonic::transport::Server::builder()
                .add_service(LocalNavServer::new(Mute))
                .serve_with_incoming(TcpListenerStream::new(l)),
        );
        let mut client = LocalNavClient::new(
            navi_service::runner::connect_lazy(&format!("http://{addr}")).expect("channel"),
        );
        let mut port = Grpc {
            client: &mut client,
            policy: policy(0, 300),
        };
        let mut seg = port
            .open(v1::SegmentStart::default())
            .await
            .expect("the stream opens");
        let t = std::time::Instant::now();
        let err = match seg.next().await {
            Err(e) => e,
            Ok(m) => panic!("a reply from a mute service: {m:?}"),
        };
        assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
        assert!(
            matches!(&err, AgentError::Rpc { status, .. } if status.code() == tonic::Code::DeadlineExceeded),
            "{err}"
        );
        assert!(err.is_transient(), "an episode hit by this is tried again");
        server.abort();
    }
}
