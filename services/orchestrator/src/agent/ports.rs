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
    pub reasoning: &'a mut dyn ReasoningPort,
    pub localnav: &'a mut dyn LocalNavPort,
    pub place: &'a mut dyn PlacePort,
    pub perception: Option<&'a mut dyn PerceptionPort>,
}

#[tonic::async_trait]
impl ReasoningPort for ReasoningClient<Channel> {
    async fn decompose(
        &mut self,
        r: v1::DecomposeRequest,
    ) -> Result<v1::DecomposeResponse, Status> {
        ReasoningClient::decompose(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
    async fn rank_views(
        &mut self,
        r: v1::RankViewsRequest,
    ) -> Result<v1::RankViewsResponse, Status> {
        ReasoningClient::rank_views(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
    async fn refine_view(
        &mut self,
        r: v1::RefineViewRequest,
    ) -> Result<v1::RefineViewResponse, Status> {
        ReasoningClient::refine_view(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
    async fn verify_progress(
        &mut self,
        r: v1::VerifyProgressRequest,
    ) -> Result<v1::VerifyProgressResponse, Status> {
        ReasoningClient::verify_progress(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
}

#[tonic::async_trait]
impl PlacePort for PlaceClient<Channel> {
    async fn build_visit(
        &mut self,
        r: v1::BuildVisitRequest,
    ) -> Result<v1::BuildVisitResponse, Status> {
        PlaceClient::build_visit(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
    async fn associate(
        &mut self,
        r: v1::AssociateRequest,
    ) -> Result<v1::AssociateResponse, Status> {
        PlaceClient::associate(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
    async fn match_view(
        &mut self,
        r: v1::MatchViewRequest,
    ) -> Result<v1::MatchViewResponse, Status> {
        PlaceClient::match_view(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
}

#[tonic::async_trait]
impl PerceptionPort for PerceptionClient<Channel> {
    async fn floor_mask(
        &mut self,
        r: v1::FloorMaskRequest,
    ) -> Result<v1::FloorMaskResponse, Status> {
        PerceptionClient::floor_mask(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
    async fn detect(&mut self, r: v1::DetectRequest) -> Result<v1::DetectResponse, Status> {
        PerceptionClient::detect(self, r)
            .await
            .map(tonic::Response::into_inner)
    }
}

/// A segment over the gRPC bidirectional stream; the request side is bounded.
struct GrpcSegment {
    tx: tokio::sync::mpsc::Sender<v1::SegmentRequest>,
    replies: tonic::Streaming<v1::SegmentResponse>,
}

fn closed() -> AgentError {
    AgentError::Protocol("localnav stream closed".into())
}

#[tonic::async_trait]
impl LocalNavPort for LocalNavClient<Channel> {
    async fn open(
        &mut self,
        start: v1::SegmentStart,
    ) -> Result<Box<dyn SegmentStream>, AgentError> {
        let (tx, rx) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(4);
        tx.send(v1::SegmentRequest {
            msg: Some(v1::segment_request::Msg::Start(start)),
        })
        .await
        .map_err(|_| closed())?;
        let replies = self
            .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .map_err(rpc("localnav"))?
            .into_inner();
        Ok(Box::new(GrpcSegment { tx, replies }))
    }
}

#[tonic::async_trait]
impl SegmentStream for GrpcSegment {
    async fn next(&mut self) -> Result<Option<v1::SegmentResponse>, AgentError> {
        self.replies.message().await.map_err(rpc("localnav"))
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
