//! The gRPC surface: request validation, wire conversion, dispatch to the named
//! backbone, and `run`.

use crate::backbone::Registry;
use crate::config::ReasoningConfig;
use crate::error::ReasoningError;
use crate::model::{
    CallOptions, MAX_HISTORY_ENTRIES, MAX_HISTORY_ENTRY_CHARS, MAX_MEMORY_SUMMARY_CHARS,
    RankViewsInput, RefineInput, Signature, VerifyInput,
};
use crate::rules::{Evidence, NoEvidence};
use navi_domain::{ImageLimits, Scan, SubGoal, View};
use navi_proto::require;
use navi_proto::v1;
use navi_proto::v1::reasoning_server::{Reasoning, ReasoningServer};
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status};

/// The metadata key that switches the response cache off for one request
/// (`x-navi-cache: off`).
pub const CACHE_HEADER: &str = "x-navi-cache";

/// The largest views reasoning accepts: what the perception service accepts
/// (`navi_perception::PerceptionConfig::default().image_limits`, checked by a test in
/// navi-cli), since navi-rules hands every view to it; a larger view would pass here
/// and be refused there.
pub const IMAGE_LIMITS: ImageLimits = ImageLimits {
    max_width: 2048,
    max_height: 2048,
    max_bytes: 12 * 1024 * 1024,
};

/// The Reasoning gRPC service.
pub struct ReasoningService {
    registry: Arc<Registry>,
    limits: ImageLimits,
}

impl ReasoningService {
    pub fn new(registry: Arc<Registry>) -> Self {
        ReasoningService {
            registry,
            limits: IMAGE_LIMITS,
        }
    }
}

fn options<T>(req: &Request<T>) -> CallOptions {
    let off = req
        .metadata()
        .get(CACHE_HEADER)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| matches!(v.trim(), "off" | "false" | "0" | "no"));
    CallOptions { use_cache: !off }
}

fn sub_goal(g: Option<v1::SubGoal>) -> Result<SubGoal, ReasoningError> {
    let g =
        require(g, "sub_goal").map_err(|e| ReasoningError::invalid("sub_goal", e.to_string()))?;
    SubGoal::try_from(g).map_err(|e| ReasoningError::invalid("sub_goal", e.to_string()))
}

fn checked_views(views: &[View], limits: &ImageLimits, field: &str) -> Result<(), ReasoningError> {
    for (i, v) in views.iter().enumerate() {
        // Reasoning never decodes, but the backbone (or perception behind navi-rules)
        // would: a view whose header is broken or lies about its size stops here.
        v.image
            .validate(limits)
            .and_then(|()| v.image.check_header())
            .map_err(|e| ReasoningError::invalid(format!("{field}[{i}].image"), e.to_string()))?;
    }
    Ok(())
}

fn scan(s: Option<v1::Scan>, field: &str, limits: &ImageLimits) -> Result<Scan, ReasoningError> {
    let s = s.ok_or_else(|| ReasoningError::invalid(field, "is required"))?;
    let s = Scan::try_from(s).map_err(|e| ReasoningError::invalid(field, e.to_string()))?;
    checked_views(&s.views, limits, &format!("{field}.views"))?;
    Ok(s)
}

fn signature_from_wire(s: v1::SemanticSignature) -> Result<Signature, ReasoningError> {
    if !s.room_confidence.is_finite() || !(0.0..=1.0).contains(&s.room_confidence) {
        return Err(ReasoningError::invalid(
            "semantics.room_confidence",
            "must be between 0 and 1",
        ));
    }
    if s.objects.len() > 256 || s.description.len() > 8_000 {
        return Err(ReasoningError::invalid("semantics", "is too large"));
    }
    Ok(Signature {
        room_type: s.room_type,
        room_confidence: s.room_confidence,
        objects: s.objects,
        description: s.description,
    })
}

fn signature_to_wire(s: Signature) -> v1::SemanticSignature {
    v1::SemanticSignature {
        room_type: s.room_type,
        room_confidence: s.room_confidence,
        objects: s.objects,
        description: s.description,
    }
}

#[tonic::async_trait]
impl Reasoning for ReasoningService {
    async fn decompose(
        &self,
        request: Request<v1::DecomposeRequest>,
    ) -> Result<Response<v1::DecomposeResponse>, Status> {
        let opts = options(&request);
        let r = request.into_inner();
        let backbone = self.registry.get(&r.backbone)?;
        let text = r.instruction.trim();
        if text.is_empty() {
            return Err(ReasoningError::invalid("instruction", "is empty").into());
        }
        if text.chars().count() > crate::rules::decompose::MAX_INSTRUCTION_CHARS {
            return Err(ReasoningError::invalid("instruction", "is too long").into());
        }
        let reply = backbone.decompose(text, opts).await?;
        Ok(Response::new(v1::DecomposeResponse {
            sub_goals: reply.value.into_iter().map(Into::into).collect(),
            call: Some(crate::metrics::observed(reply.call)),
        }))
    }

    async fn rank_views(
        &self,
        request: Request<v1::RankViewsRequest>,
    ) -> Result<Response<v1::RankViewsResponse>, Status> {
        let opts = options(&request);
        let r = request.into_inner();
        let backbone = self.registry.get(&r.backbone)?;
        if r.memory_summary.chars().count() > MAX_MEMORY_SUMMARY_CHARS {
            return Err(ReasoningError::invalid("memory_summary", "is too long").into());
        }
        if let Some(bad) = r
            .excluded_views
            .iter()
            .find(|i| **i as usize >= Scan::VIEWS)
        {
            return Err(ReasoningError::invalid(
                "excluded_views",
                format!("view {bad} does not exist"),
            )
            .into());
        }
        if r.excluded_views.len() >= Scan::VIEWS
            && (0..Scan::VIEWS as u32).all(|i| r.excluded_views.contains(&i))
        {
            return Err(ReasoningError::invalid("excluded_views", "excludes every view").into());
        }
        let input = RankViewsInput {
            sub_goal: sub_goal(r.sub_goal)?,
            scan: scan(r.scan, "scan", &self.limits)?,
            memory_summary: r.memory_summary,
            excluded_views: r.excluded_views,
        };
        let reply = backbone.rank_views(&input, opts).await?;
        Ok(Response::new(v1::RankViewsResponse {
            ranked: reply
                .value
                .into_iter()
                .map(|v| v1::RankedView {
                    view_index: v.view_index,
                    score: v.score,
                    reason: v.reason,
                })
                .collect(),
            call: Some(crate::metrics::observed(reply.call)),
        }))
    }

    async fn refine_view(
        &self,
        request: Request<v1::RefineViewRequest>,
    ) -> Result<Response<v1::RefineViewResponse>, Status> {
        let opts = options(&request);
        let r = request.into_inner();
        let backbone = self.registry.get(&r.backbone)?;
        if r.views.len() != 3 {
            return Err(ReasoningError::invalid(
                "views",
                format!(
                    "refinement takes 3 views (-30, 0, +30 deg), got {}",
                    r.views.len()
                ),
            )
            .into());
        }
        let views: Vec<View> = r
            .views
            .into_iter()
            .map(View::try_from)
            .collect::<Result<_, _>>()
            .map_err(|e| ReasoningError::invalid("views", e.to_string()))?;
        checked_views(&views, &self.limits, "views")?;
        let input = RefineInput {
            sub_goal: sub_goal(r.sub_goal)?,
            views,
        };
        let reply = backbone.refine_view(&input, opts).await?;
        Ok(Response::new(v1::RefineViewResponse {
            best_index: reply.value.best_index,
            target_point: reply
                .value
                .target_point_px
                .map(|(x_px, y_px)| v1::Point2 { x_px, y_px }),
            reason: reply.value.reason,
            call: Some(crate::metrics::observed(reply.call)),
        }))
    }

    async fn verify_progress(
        &self,
        request: Request<v1::VerifyProgressRequest>,
    ) -> Result<Response<v1::VerifyProgressResponse>, Status> {
        let opts = options(&request);
        let r = request.into_inner();
        let backbone = self.registry.get(&r.backbone)?;
        let association = v1::AssociationKind::try_from(r.association)
            .map_err(|_| ReasoningError::invalid("association", "unknown value"))
            .and_then(|a| {
                navi_domain::AssociationKind::try_from(a)
                    .map_err(|e| ReasoningError::invalid("association", e.to_string()))
            })?;
        if r.history.len() > MAX_HISTORY_ENTRIES
            || r.history
                .iter()
                .any(|h| h.chars().count() > MAX_HISTORY_ENTRY_CHARS)
        {
            return Err(ReasoningError::invalid("history", "is too long").into());
        }
        let visit = match r.visit {
            Some(s) => Some(scan(Some(s), "visit", &self.limits)?),
            None => None,
        };
        let input = VerifyInput {
            sub_goal: sub_goal(r.sub_goal)?,
            association,
            visit,
            semantics: r.semantics.map(signature_from_wire).transpose()?,
            history: r.history,
        };
        let reply = backbone.verify_progress(&input, opts).await?;
        Ok(Response::new(v1::VerifyProgressResponse {
            verdict: v1::Verdict::from(reply.value.verdict) as i32,
            rationale: reply.value.rationale,
            call: Some(crate::metrics::observed(reply.call)),
        }))
    }

    async fn describe(
        &self,
        request: Request<v1::DescribeRequest>,
    ) -> Result<Response<v1::DescribeResponse>, Status> {
        let opts = options(&request);
        let r = request.into_inner();
        let backbone = self.registry.get(&r.backbone)?;
        let scan = scan(r.scan, "scan", &self.limits)?;
        let reply = backbone.describe(&scan, opts).await?;
        Ok(Response::new(v1::DescribeResponse {
            signature: Some(signature_to_wire(reply.value)),
            call: Some(crate::metrics::observed(reply.call)),
        }))
    }

    async fn list_backbones(
        &self,
        _: Request<v1::ListBackbonesRequest>,
    ) -> Result<Response<v1::ListBackbonesResponse>, Status> {
        Ok(Response::new(v1::ListBackbonesResponse {
            backbones: self
                .registry
                .list()
                .into_iter()
                .map(|b| v1::BackboneInfo {
                    name: b.name,
                    model: b.model,
                    kind: b.kind.to_string(),
                })
                .collect(),
        }))
    }
}

/// Serves the reasoning service on `listener` until `shutdown` resolves.
pub async fn run(
    config: ReasoningConfig,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ReasoningError> {
    let evidence = evidence_from_config(&config)?;
    run_with_evidence(config, evidence, listener, shutdown).await
}

/// The perception client the configuration names, or [`NoEvidence`]. The channel
/// connects lazily: a perception service that is not up yet fails calls, not startup.
pub fn evidence_from_config(config: &ReasoningConfig) -> Result<Arc<dyn Evidence>, ReasoningError> {
    match &config.perception_url {
        None => Ok(Arc::new(NoEvidence)),
        Some(url) => {
            let channel = navi_service::runner::connect_lazy(url).map_err(|e| {
                ReasoningError::Config(format!("NAVI_REASONING_PERCEPTION_URL {url}: {e}"))
            })?;
            Ok(Arc::new(crate::perception::PerceptionEvidence::new(
                channel,
                &config.perception_backend,
                config.server.max_message_bytes,
            )))
        }
    }
}

/// Like [`run`], with a perception evidence source for navi-rules.
pub async fn run_with_evidence(
    config: ReasoningConfig,
    evidence: Arc<dyn Evidence>,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ReasoningError> {
    let registry = Arc::new(Registry::from_config(&config, evidence)?);
    let cfg = config.server.clone();
    let routes = tonic::service::Routes::new(navi_service::limit!(
        ReasoningServer::new(ReasoningService::new(registry)),
        cfg
    ));
    navi_service::serve(&cfg, routes, &["navi.v1.Reasoning"], listener, shutdown)
        .await
        .map_err(|e| ReasoningError::Config(format!("server: {e}")))
}
