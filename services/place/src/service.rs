//! The Place service: request validation, the descriptor cache, the bounded pool
//! for vision work, and the gRPC surface.

use crate::PlaceError;
use crate::associate::{self, AssociateOutcome};
use crate::config::PlaceConfig;
use crate::descriptor::{BowOrb, OnnxDescriptor, PlaceDescriptor};
use crate::features::OrbParams;
use crate::matchview::{self, KeyframeInput, MatchViewOutcome};
use crate::visit::{self, DescriptorLimits, Semantics, Visit};
use navi_cache::{Cache, CacheOptions};
use navi_domain::{AnchorId, Association, EncodedImage, Scan};
use navi_proto::v1;
use navi_proto::v1::place_server::PlaceServer;
use std::collections::HashSet;
use std::future::Future;
use std::sync::Arc;
use tokio::sync::Semaphore;
use tonic::{Request, Response, Status};

/// The service core: usable in-process (the all-in-one binary, evaluation) or behind
/// gRPC through [`Place`].
pub struct PlaceService {
    cfg: PlaceConfig,
    descriptor: Arc<dyn PlaceDescriptor>,
    cache: Cache,
    pool: Arc<Semaphore>,
    orb: OrbParams,
    limits: DescriptorLimits,
}

/// The BuildVisit result.
#[derive(Debug, Clone, PartialEq)]
pub struct BuiltVisit {
    pub visit: Visit,
    pub cache_hit: bool,
}

impl PlaceService {
    /// A service with the configured backend (the shipped `bow-orb` unless an ONNX
    /// model is configured) and cache.
    pub fn new(cfg: PlaceConfig) -> Result<Self, PlaceError> {
        let descriptor: Arc<dyn PlaceDescriptor> = match &cfg.onnx_model {
            None => Arc::new(BowOrb::shipped()?),
            Some(m) => {
                let bytes = std::fs::read(&m.path)
                    .map_err(|e| PlaceError::Model(format!("reading {}: {e}", m.path.display())))?;
                let name = m
                    .path
                    .file_stem()
                    .map(|s| s.to_string_lossy().to_string())
                    .unwrap_or_else(|| "model".into());
                Arc::new(OnnxDescriptor::from_memory(
                    &bytes,
                    &name,
                    m.input_width,
                    m.input_height,
                    8192,
                )?)
            }
        };
        let cache = match &cfg.redis_url {
            Some(url) => Cache::new(
                url,
                CacheOptions {
                    prefix: cfg.cache_prefix.clone(),
                    ttl: cfg.cache_ttl,
                    max_value_bytes: cfg.cache_max_value_bytes,
                    ..CacheOptions::default()
                },
            )?,
            None => Cache::disabled(),
        };
        Ok(Self::with_parts(cfg, descriptor, cache))
    }

    /// A service with an explicit backend and cache (tests, embedding).
    pub fn with_parts(
        cfg: PlaceConfig,
        descriptor: Arc<dyn PlaceDescriptor>,
        cache: Cache,
    ) -> Self {
        PlaceService {
            pool: Arc::new(Semaphore::new(cfg.workers)),
            orb: OrbParams::default(),
            limits: DescriptorLimits::default(),
            cfg,
            descriptor,
            cache,
        }
    }

    pub fn config(&self) -> &PlaceConfig {
        &self.cfg
    }

    pub fn cache(&self) -> &Cache {
        &self.cache
    }

    pub fn backend(&self) -> &str {
        self.descriptor.backend()
    }

    /// Runs blocking vision work on the blocking pool, at most `workers` at a time.
    async fn blocking<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> Result<T, PlaceError> + Send + 'static,
    ) -> Result<T, PlaceError> {
        let _permit = self
            .pool
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| PlaceError::Internal("worker pool closed".into()))?;
        tokio::task::spawn_blocking(f)
            .await
            .map_err(|e| PlaceError::Internal(format!("vision task failed: {e}")))?
    }

    fn check_images<'a>(
        &self,
        images: impl Iterator<Item = (String, &'a EncodedImage)>,
    ) -> Result<(), PlaceError> {
        for (field, img) in images {
            img.validate(&self.cfg.image_limits)
                .map_err(|e| PlaceError::Invalid {
                    field,
                    reason: e.to_string(),
                })?;
        }
        Ok(())
    }

    /// BuildVisit: descriptors of a six-view scan, from the cache when present.
    pub async fn build_visit(
        &self,
        scan: Scan,
        semantics: Option<Semantics>,
    ) -> Result<BuiltVisit, PlaceError> {
        if scan.views.len() != Scan::VIEWS {
            return Err(PlaceError::invalid(
                "scan.views",
                format!("a scan has {} views, got {}", Scan::VIEWS, scan.views.len()),
            ));
        }
        self.check_images(
            scan.views
                .iter()
                .enumerate()
                .map(|(i, v)| (format!("scan.views[{i}].image"), &v.image)),
        )?;
        let scan = Arc::new(scan);
        let backend = self.descriptor.backend().to_string();
        let key = {
            let scan = scan.clone();
            self.blocking(move || {
                Ok(navi_service::cpu::metered("place.hash", || {
                    visit::content_hash(&scan, &backend)
                }))
            })
            .await?
        };
        if let Some(bytes) = self.cache.get(&key).await {
            match Visit::decode_cached(&bytes, &self.limits) {
                Some(mut v) if v.backend == self.descriptor.backend() => {
                    v.semantics = semantics;
                    return Ok(BuiltVisit {
                        visit: v,
                        cache_hit: true,
                    });
                }
                _ => tracing::warn!(key, "undecodable cached visit; recomputing"),
            }
        }
        let descriptor = self.descriptor.clone();
        let limits = self.cfg.image_limits;
        let orb = self.orb;
        let hash = key.clone();
        let mut v = self
            .blocking(move || {
                navi_service::cpu::metered("place.build_visit", || {
                    let images = visit::decode_scan(&scan, &limits)?;
                    let yaws: Vec<f64> = scan.views.iter().map(|v| v.yaw_in_scan_deg).collect();
                    visit::describe_views(&images, &yaws, descriptor.as_ref(), &orb, hash)
                })
            })
            .await?;
        self.cache.set(&key, &v.encode_cached()).await;
        v.semantics = semantics;
        Ok(BuiltVisit {
            visit: v,
            cache_hit: false,
        })
    }

    /// Associate: the visit against candidate anchors.
    pub async fn associate(
        &self,
        visit: Visit,
        candidates: Vec<(AnchorId, Visit)>,
    ) -> Result<AssociateOutcome, PlaceError> {
        if candidates.is_empty() {
            return Err(PlaceError::invalid(
                "candidates",
                "at least one candidate is needed",
            ));
        }
        if candidates.len() > self.cfg.max_candidates {
            return Err(PlaceError::invalid(
                "candidates",
                format!(
                    "{} candidates, more than {}",
                    candidates.len(),
                    self.cfg.max_candidates
                ),
            ));
        }
        let dims = visit.views[0].global.len();
        let mut seen = HashSet::new();
        for (i, (id, c)) in candidates.iter().enumerate() {
            if id.0.is_empty() || id.0.len() > 256 {
                return Err(PlaceError::Invalid {
                    field: format!("candidates[{i}].anchor_id"),
                    reason: "missing or longer than 256 bytes".into(),
                });
            }
            if !seen.insert(&id.0) {
                return Err(PlaceError::Invalid {
                    field: format!("candidates[{i}].anchor_id"),
                    reason: format!("duplicate anchor {}", navi_service::echo(&id.0)),
                });
            }
            if c.backend != visit.backend || c.views[0].global.len() != dims {
                return Err(PlaceError::Invalid {
                    field: format!("candidates[{i}].canonical"),
                    reason: format!(
                        "descriptor from backend {:?} ({} dims) cannot be compared with the visit's {:?} ({dims} dims)",
                        navi_service::echo(&c.backend),
                        c.views[0].global.len(),
                        navi_service::echo(&visit.backend)
                    ),
                });
            }
        }
        let t = self.cfg.thresholds;
        self.blocking(move || {
            navi_service::cpu::metered("place.associate", || {
                associate::associate(&visit, &candidates, &t)
            })
        })
        .await
    }

    /// MatchView: the current frame against an edge's keyframes.
    pub async fn match_view(
        &self,
        current: EncodedImage,
        keyframes: Vec<(u32, EncodedImage, Option<[f32; 2]>)>,
    ) -> Result<MatchViewOutcome, PlaceError> {
        if keyframes.is_empty() {
            return Err(PlaceError::invalid(
                "keyframes",
                "at least one keyframe is needed",
            ));
        }
        if keyframes.len() > self.cfg.max_keyframes {
            return Err(PlaceError::invalid(
                "keyframes",
                format!(
                    "{} keyframes, more than {}",
                    keyframes.len(),
                    self.cfg.max_keyframes
                ),
            ));
        }
        self.check_images(
            std::iter::once(("current".to_string(), &current)).chain(
                keyframes
                    .iter()
                    .enumerate()
                    .map(|(i, k)| (format!("keyframes[{i}].image"), &k.1)),
            ),
        )?;
        for (i, (_, img, t)) in keyframes.iter().enumerate() {
            if let Some(p) = t
                && !(p[0].is_finite()
                    && p[1].is_finite()
                    && p[0] >= 0.0
                    && p[1] >= 0.0
                    && p[0] < img.width as f32
                    && p[1] < img.height as f32)
            {
                return Err(PlaceError::Invalid {
                    field: format!("keyframes[{i}].target_point"),
                    reason: "outside the keyframe image".into(),
                });
            }
        }
        let limits = self.cfg.image_limits;
        let params = self.cfg.match_view;
        self.blocking(move || {
            let cur = navi_vision::decode(&current, &limits)
                .map_err(|e| PlaceError::image("current", e))?;
            let kfs = keyframes
                .into_iter()
                .enumerate()
                .map(|(i, (index, img, target_point))| {
                    Ok(KeyframeInput {
                        index,
                        image: navi_vision::decode(&img, &limits)
                            .map_err(|e| PlaceError::image(format!("keyframes[{i}].image"), e))?,
                        target_point,
                    })
                })
                .collect::<Result<Vec<_>, PlaceError>>()?;
            matchview::match_view(&cur, &kfs, &params)
        })
        .await
    }
}

// ---- gRPC ----

/// The gRPC face of [`PlaceService`].
#[derive(Clone)]
pub struct Place(pub Arc<PlaceService>);

fn image_from_wire(img: Option<v1::Image>, field: &str) -> Result<EncodedImage, PlaceError> {
    let img = img.ok_or_else(|| PlaceError::invalid(field, "missing"))?;
    EncodedImage::try_from(img).map_err(|e| PlaceError::invalid(field, e.to_string()))
}

fn association_to_wire(a: &Association) -> v1::associate_response::Decision {
    use v1::associate_response::Decision;
    match a {
        Association::Same { anchor, view_shift } => Decision::Same(v1::SameAnchor {
            anchor_id: anchor.0.clone(),
            view_shift: *view_shift,
        }),
        Association::New => Decision::NewPlace(v1::NewPlace {}),
        Association::Ambiguous { candidates } => Decision::Ambiguous(v1::AmbiguousPlace {
            anchor_ids: candidates.iter().map(|c| c.0.clone()).collect(),
        }),
    }
}

#[tonic::async_trait]
impl v1::place_server::Place for Place {
    async fn build_visit(
        &self,
        req: Request<v1::BuildVisitRequest>,
    ) -> Result<Response<v1::BuildVisitResponse>, Status> {
        let req = req.into_inner();
        let scan = req
            .scan
            .ok_or_else(|| PlaceError::invalid("scan", "missing"))?;
        let scan = Scan::try_from(scan).map_err(|e| PlaceError::invalid("scan", e.to_string()))?;
        let semantics = req
            .semantics
            .map(Semantics::from_wire)
            .transpose()?
            .filter(|s| !s.is_empty());
        let built = self.0.build_visit(scan, semantics).await?;
        Ok(Response::new(v1::BuildVisitResponse {
            visit: Some(built.visit.to_wire()),
            cache_hit: built.cache_hit,
        }))
    }

    async fn associate(
        &self,
        req: Request<v1::AssociateRequest>,
    ) -> Result<Response<v1::AssociateResponse>, Status> {
        let req = req.into_inner();
        let limits = DescriptorLimits::default();
        let visit = Visit::from_wire(
            req.visit
                .ok_or_else(|| PlaceError::invalid("visit", "missing"))?,
            &limits,
            "visit",
        )?;
        let candidates = req
            .candidates
            .into_iter()
            .enumerate()
            .map(|(i, c)| {
                let field = format!("candidates[{i}].canonical");
                let canonical = c
                    .canonical
                    .ok_or_else(|| PlaceError::invalid(&field, "missing"))?;
                Ok((
                    AnchorId(c.anchor_id),
                    Visit::from_wire(canonical, &limits, &field)?,
                ))
            })
            .collect::<Result<Vec<_>, PlaceError>>()?;
        let out = self.0.associate(visit, candidates).await?;
        decision_metric(&out.association);
        Ok(Response::new(v1::AssociateResponse {
            decision: Some(association_to_wire(&out.association)),
            evidence: out
                .evidence
                .iter()
                .map(|e| v1::CandidateScore {
                    anchor_id: e.anchor.0.clone(),
                    retrieval_score: e.retrieval_score,
                    view_shift: e.view_shift,
                    inliers: e.inliers,
                    // -1 when the check was not possible (a signature missing).
                    semantic_agreement: e.semantic_agreement,
                })
                .collect(),
        }))
    }

    async fn match_view(
        &self,
        req: Request<v1::MatchViewRequest>,
    ) -> Result<Response<v1::MatchViewResponse>, Status> {
        let req = req.into_inner();
        let current = image_from_wire(req.current, "current")?;
        let keyframes = req
            .keyframes
            .into_iter()
            .enumerate()
            .map(|(i, k)| {
                let img = image_from_wire(k.image, &format!("keyframes[{i}].image"))?;
                Ok((k.index, img, k.target_point.map(|p| [p.x_px, p.y_px])))
            })
            .collect::<Result<Vec<_>, PlaceError>>()?;
        let out = self.0.match_view(current, keyframes).await?;
        use v1::match_view_response::Result as R;
        let result = match out {
            MatchViewOutcome::Matched {
                keyframe_index,
                quality,
                inliers,
                target_point,
            } => R::Matched(v1::ViewMatch {
                keyframe_index,
                quality,
                inliers,
                target_point: target_point.map(|p| v1::Point2 {
                    x_px: p[0],
                    y_px: p[1],
                }),
            }),
            MatchViewOutcome::NoCorrespondence { reason } => {
                R::None(v1::NoCorrespondence { reason })
            }
        };
        Ok(Response::new(v1::MatchViewResponse {
            result: Some(result),
        }))
    }
}

/// Serves Place on `listener` until `shutdown` resolves.
pub async fn run(
    cfg: PlaceConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), PlaceError> {
    let server_cfg = cfg.server.clone();
    let svc = PlaceService::new(cfg)?;
    serve_service(svc, &server_cfg, listener, shutdown).await
}

/// Serves an already built service (tests with an explicit backend or cache).
pub async fn serve_service(
    svc: PlaceService,
    server_cfg: &navi_service::ServerConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), PlaceError> {
    let routes = tonic::service::Routes::new(navi_service::limit!(
        PlaceServer::new(Place(Arc::new(svc))),
        server_cfg
    ));
    Ok(navi_service::serve(server_cfg, routes, &["navi.v1.Place"], listener, shutdown).await?)
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, prometheus_client::encoding::EncodeLabelSet)]
struct DecisionLabel {
    decision: &'static str,
}

/// Counts association decisions (SAME / NEW / AMBIGUOUS) for Prometheus.
fn decision_metric(a: &navi_domain::Association) {
    use prometheus_client::metrics::{counter::Counter, family::Family};
    static M: std::sync::OnceLock<Family<DecisionLabel, Counter>> = std::sync::OnceLock::new();
    let decision = match a {
        navi_domain::Association::Same { .. } => "same",
        navi_domain::Association::New => "new",
        navi_domain::Association::Ambiguous { .. } => "ambiguous",
    };
    M.get_or_init(|| {
        navi_service::metrics::counter_family(
            "navi_place_associations",
            "place association decisions, by decision",
        )
    })
    .get_or_create(&DecisionLabel { decision })
    .inc();
}
