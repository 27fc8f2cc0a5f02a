//! The Perception service: request validation and bounds, the bounded blocking pool
//! inference runs on, the backend registry, and the gRPC surface.

use crate::PerceptionError;
use crate::backend::{Backend, DetectOutput, Registry, SceneLabels};
use crate::config::PerceptionConfig;
use crate::grounding_dino;
use crate::mask::Mask;
use crate::navi_seg::NaviSeg;
use navi_domain::{EncodedImage, RgbImage};
use navi_proto::v1;
use navi_proto::v1::perception_server::PerceptionServer;
use std::future::Future;
use std::sync::Arc;
use tokio::sync::Semaphore;
use tonic::{Request, Response, Status};

/// The service core: usable in-process (evaluation, benchmarks, the all-in-one
/// binary) or behind gRPC through [`Perception`].
pub struct PerceptionService {
    cfg: PerceptionConfig,
    registry: Registry,
    pool: Arc<Semaphore>,
    /// Compressed frames decoded lately.
    decoded: Arc<crate::decoded::Decoded>,
}

impl PerceptionService {
    /// The configured backends: `navi-seg` from the model directory, and
    /// `grounding-dino` when its files are configured.
    pub fn new(cfg: PerceptionConfig) -> Result<Self, PerceptionError> {
        Self::new_with_oracle(cfg, None)
    }

    /// [`PerceptionService::new`] with navi-seg answering from `oracle` (the
    /// evaluation-only oracle-perception rung of the error ladder).
    pub fn new_with_oracle(
        cfg: PerceptionConfig,
        oracle: Option<Arc<dyn crate::navi_seg::OracleLabels>>,
    ) -> Result<Self, PerceptionError> {
        let mut registry = Registry::new(cfg.default_backend.clone());
        // navi-seg is always loaded when it is the default; otherwise only when its
        // model card is there (a grounding-dino-only server needs no navi-seg files).
        let seg_dir = crate::navi_seg::resolve_dir(&cfg.model_dir);
        if cfg.default_backend == crate::navi_seg::NAME
            || seg_dir.join(crate::navi_seg::CARD_FILE).exists()
        {
            let seg = NaviSeg::load(&seg_dir, cfg.navi_seg_options()).map_err(|e| {
                PerceptionError::Model(format!(
                    "navi-seg from {}: {e} (set NAVI_PERCEPTION_MODEL_DIR)",
                    seg_dir.display()
                ))
            })?;
            let seg = match oracle {
                Some(o) => seg.with_oracle(o),
                None => seg,
            };
            registry.register(Arc::new(seg))?;
        }
        if let Some(g) = &cfg.grounding_dino {
            registry.register(grounding_dino::load(g, &cfg)?)?;
        }
        Self::with_registry(cfg, registry)
    }

    /// A service over explicit backends (tests, embedding).
    pub fn with_registry(
        cfg: PerceptionConfig,
        registry: Registry,
    ) -> Result<Self, PerceptionError> {
        registry.get("")?;
        Ok(PerceptionService {
            pool: Arc::new(Semaphore::new(cfg.workers)),
            decoded: Arc::default(),
            cfg,
            registry,
        })
    }

    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    /// Runs blocking work on the blocking pool, at most `workers` jobs at a time.
    async fn blocking<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> Result<T, PerceptionError> + Send + 'static,
    ) -> Result<T, PerceptionError> {
        let _permit = self
            .pool
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| PerceptionError::Internal("worker pool closed".into()))?;
        tokio::task::spawn_blocking(f)
            .await
            .map_err(|e| PerceptionError::Internal(format!("inference task failed: {e}")))?
    }

    /// Checks the batch's size and each image's declared size and payload (cheap; the
    /// decode happens on the pool).
    fn check_images(&self, images: &[EncodedImage]) -> Result<(), PerceptionError> {
        if images.is_empty() {
            return Err(PerceptionError::invalid(
                "images",
                "at least one image is needed",
            ));
        }
        if images.len() > self.cfg.max_images {
            return Err(PerceptionError::too_large(
                "images",
                format!(
                    "{} images, more than {} per request",
                    images.len(),
                    self.cfg.max_images
                ),
            ));
        }
        for (i, img) in images.iter().enumerate() {
            img.validate(&self.cfg.image_limits)
                .map_err(|e| PerceptionError::image(format!("images[{i}]"), e.into()))?;
        }
        Ok(())
    }

    fn check_phrases(&self, phrases: &[String]) -> Result<(), PerceptionError> {
        if phrases.is_empty() {
            return Err(PerceptionError::invalid(
                "phrases",
                "at least one phrase is needed",
            ));
        }
        if phrases.len() > self.cfg.max_phrases {
            return Err(PerceptionError::too_large(
                "phrases",
                format!(
                    "{} phrases, more than {} per request",
                    phrases.len(),
                    self.cfg.max_phrases
                ),
            ));
        }
        for (i, p) in phrases.iter().enumerate() {
            if p.trim().is_empty() {
                return Err(PerceptionError::invalid(
                    format!("phrases[{i}]"),
                    "empty phrase",
                ));
            }
            if p.len() > self.cfg.max_phrase_bytes {
                return Err(PerceptionError::too_large(
                    format!("phrases[{i}]"),
                    format!("{} bytes, more than {}", p.len(), self.cfg.max_phrase_bytes),
                ));
            }
        }
        Ok(())
    }

    /// Validates, then decodes and runs `f` on the pool.
    async fn with_decoded<T: Send + 'static>(
        &self,
        images: Vec<EncodedImage>,
        f: impl FnOnce(&[RgbImage]) -> Result<T, PerceptionError> + Send + 'static,
    ) -> Result<T, PerceptionError> {
        self.check_images(&images)?;
        let limits = self.cfg.image_limits;
        let cache = self.decoded.clone();
        self.blocking(move || {
            let decoded = navi_service::cpu::metered("perception.decode", || {
                images
                    .iter()
                    .enumerate()
                    .map(|(i, img)| {
                        cache
                            .get_or_decode(img, |img| navi_vision::decode(img, &limits))
                            .map_err(|e| PerceptionError::image(format!("images[{i}]"), e))
                    })
                    .collect::<Result<Vec<_>, _>>()
            })?;
            navi_service::cpu::metered("perception.model", || f(&decoded))
        })
        .await
    }

    /// Detect: instances of each phrase in each image, with the backend `backend`
    /// (empty: the default).
    pub async fn detect(
        &self,
        images: Vec<EncodedImage>,
        phrases: Vec<String>,
        backend: &str,
        min_score: f32,
    ) -> Result<DetectOutput, PerceptionError> {
        let b = self.registry.get(backend)?;
        if !min_score.is_finite() || !(0.0..=1.0).contains(&min_score) {
            return Err(PerceptionError::invalid(
                "min_score",
                format!("{min_score} is outside [0, 1]"),
            ));
        }
        self.check_phrases(&phrases)?;
        let n = images.len();
        let out = self
            .with_decoded(images, move |imgs| b.detect(imgs, &phrases, min_score))
            .await?;
        if out.per_image.len() != n {
            return Err(PerceptionError::Internal(format!(
                "backend answered {} images of {n}",
                out.per_image.len()
            )));
        }
        Ok(out)
    }

    /// FloorMask with the default backend.
    pub async fn floor_mask(
        &self,
        images: Vec<EncodedImage>,
    ) -> Result<Vec<Mask>, PerceptionError> {
        let b = self.registry.get("")?;
        self.with_decoded(images, move |imgs| b.floor_mask(imgs))
            .await
    }

    /// SceneLabels with the default backend.
    pub async fn scene_labels(
        &self,
        images: Vec<EncodedImage>,
    ) -> Result<Vec<SceneLabels>, PerceptionError> {
        let b = self.registry.get("")?;
        self.with_decoded(images, move |imgs| b.scene_labels(imgs))
            .await
    }

    /// The default backend, for in-process callers (evaluation, benchmarks).
    pub fn default_backend(&self) -> Result<Arc<dyn Backend>, PerceptionError> {
        self.registry.get("")
    }
}

// ---- gRPC ----

/// The gRPC face of [`PerceptionService`].
#[derive(Clone)]
pub struct Perception(pub Arc<PerceptionService>);

fn images_from_wire(images: Vec<v1::Image>) -> Result<Vec<EncodedImage>, PerceptionError> {
    images
        .into_iter()
        .enumerate()
        .map(|(i, img)| {
            EncodedImage::try_from(img)
                .map_err(|e| PerceptionError::invalid(format!("images[{i}]"), e.to_string()))
        })
        .collect()
}

#[tonic::async_trait]
impl v1::perception_server::Perception for Perception {
    async fn detect(
        &self,
        req: Request<v1::DetectRequest>,
    ) -> Result<Response<v1::DetectResponse>, Status> {
        let req = req.into_inner();
        let images = images_from_wire(req.images)?;
        let out = self
            .0
            .detect(images, req.phrases, &req.backend, req.min_score)
            .await?;
        Ok(Response::new(v1::DetectResponse {
            results: out
                .per_image
                .iter()
                .map(|dets| v1::ImageDetections {
                    detections: dets.iter().map(|d| d.to_wire()).collect(),
                })
                .collect(),
            unmapped_phrases: out.unmapped,
        }))
    }

    async fn floor_mask(
        &self,
        req: Request<v1::FloorMaskRequest>,
    ) -> Result<Response<v1::FloorMaskResponse>, Status> {
        let images = images_from_wire(req.into_inner().images)?;
        let masks = self.0.floor_mask(images).await?;
        Ok(Response::new(v1::FloorMaskResponse {
            masks: masks.iter().map(Mask::to_wire).collect(),
        }))
    }

    async fn scene_labels(
        &self,
        req: Request<v1::SceneLabelsRequest>,
    ) -> Result<Response<v1::SceneLabelsResponse>, Status> {
        let images = images_from_wire(req.into_inner().images)?;
        let labels = self.0.scene_labels(images).await?;
        Ok(Response::new(v1::SceneLabelsResponse {
            labels: labels.iter().map(SceneLabels::to_wire).collect(),
        }))
    }
}

/// Serves Perception on `listener` until `shutdown` resolves.
pub async fn run(
    cfg: PerceptionConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), PerceptionError> {
    run_with_oracle(cfg, listener, shutdown, None).await
}

/// [`run`] with navi-seg answering from `oracle` (evaluation-only; in-process).
pub async fn run_with_oracle(
    cfg: PerceptionConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
    oracle: Option<Arc<dyn crate::navi_seg::OracleLabels>>,
) -> Result<(), PerceptionError> {
    let server_cfg = cfg.server.clone();
    // Loading models is blocking work.
    let svc = tokio::task::spawn_blocking(move || PerceptionService::new_with_oracle(cfg, oracle))
        .await
        .map_err(|e| PerceptionError::Internal(format!("loading models: {e}")))??;
    serve_service(svc, &server_cfg, listener, shutdown).await
}

/// Serves an already built service (tests with explicit backends).
pub async fn serve_service(
    svc: PerceptionService,
    server_cfg: &navi_service::ServerConfig,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), PerceptionError> {
    let routes = tonic::service::Routes::new(navi_service::limit!(
        PerceptionServer::new(Perception(Arc::new(svc))),
        server_cfg
    ));
    Ok(navi_service::serve(
        server_cfg,
        routes,
        &["navi.v1.Perception"],
        listener,
        shutdown,
    )
    .await?)
}
