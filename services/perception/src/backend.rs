//! The backend trait every perception model sits behind, what backends answer, and
//! the registry that selects one by name.
//!
//! Backends are blocking (model inference, OpenCV): the service calls them on its
//! bounded blocking pool, never on the async runtime.

use crate::PerceptionError;
use crate::mask::Mask;
use navi_domain::RgbImage;
use navi_proto::v1;
use std::sync::Arc;

/// A box in pixels of the image the request carried: `[x_min, x_max) x [y_min, y_max)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxPx {
    pub x_min: f32,
    pub y_min: f32,
    pub x_max: f32,
    pub y_max: f32,
}

impl BoxPx {
    pub fn to_wire(self) -> v1::BoxPx {
        v1::BoxPx {
            x_min: self.x_min,
            y_min: self.y_min,
            x_max: self.x_max,
            y_max: self.y_max,
        }
    }
}

/// One instance of a phrase in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// The phrase as the client sent it.
    pub phrase: String,
    /// The model class the phrase was mapped to.
    pub label: String,
    pub score: f32,
    pub box_px: BoxPx,
    /// At the size of the request image.
    pub mask: Mask,
}

impl Detection {
    pub fn to_wire(&self) -> v1::Detection {
        v1::Detection {
            phrase: self.phrase.clone(),
            label: self.label.clone(),
            score: self.score,
            r#box: Some(self.box_px.to_wire()),
            mask: Some(self.mask.to_wire()),
        }
    }
}

/// The Detect answer: detections per image (request order) and the phrases the
/// backend could not map to anything it knows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DetectOutput {
    pub per_image: Vec<Vec<Detection>>,
    pub unmapped: Vec<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LabelScore {
    pub label: String,
    pub score: f32,
    /// Fraction of the image covered (objects only; 0 for room types).
    pub area_fraction: f32,
}

impl LabelScore {
    pub fn to_wire(&self) -> v1::LabelScore {
        v1::LabelScore {
            label: self.label.clone(),
            score: self.score,
            area_fraction: self.area_fraction,
        }
    }
}

/// What an image shows, in words: a room-type distribution (descending) and the
/// visible objects (descending by area).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneLabels {
    pub room_types: Vec<LabelScore>,
    pub objects: Vec<LabelScore>,
}

impl SceneLabels {
    pub fn to_wire(&self) -> v1::SceneLabels {
        v1::SceneLabels {
            room_types: self.room_types.iter().map(LabelScore::to_wire).collect(),
            objects: self.objects.iter().map(LabelScore::to_wire).collect(),
        }
    }
}

/// A perception model. Every method takes a batch (one scan is six views) and
/// answers one entry per image, in order.
pub trait Backend: Send + Sync {
    /// The registry name (`navi-seg`, `grounding-dino`).
    fn name(&self) -> &str;

    /// The classes the backend can name (empty for open-vocabulary backends).
    fn classes(&self) -> &[String];

    /// Instances of each phrase with score >= `min_score`.
    fn detect(
        &self,
        images: &[RgbImage],
        phrases: &[String],
        min_score: f32,
    ) -> Result<DetectOutput, PerceptionError>;

    /// The floor of each image, at the image's size.
    fn floor_mask(&self, images: &[RgbImage]) -> Result<Vec<Mask>, PerceptionError>;

    /// Room types and visible objects of each image.
    fn scene_labels(&self, images: &[RgbImage]) -> Result<Vec<SceneLabels>, PerceptionError>;
}

/// Backends by name, with a default.
#[derive(Clone)]
pub struct Registry {
    backends: Vec<Arc<dyn Backend>>,
    default: String,
}

impl Registry {
    /// A registry whose default is `default` (which must be registered before use).
    pub fn new(default: impl Into<String>) -> Self {
        Registry {
            backends: Vec::new(),
            default: default.into(),
        }
    }

    pub fn register(&mut self, backend: Arc<dyn Backend>) -> Result<(), PerceptionError> {
        if self.backends.iter().any(|b| b.name() == backend.name()) {
            return Err(PerceptionError::Internal(format!(
                "backend {} registered twice",
                backend.name()
            )));
        }
        self.backends.push(backend);
        Ok(())
    }

    pub fn default_name(&self) -> &str {
        &self.default
    }

    pub fn names(&self) -> Vec<&str> {
        self.backends.iter().map(|b| b.name()).collect()
    }

    /// The backend called `name`; the empty name selects the default.
    pub fn get(&self, name: &str) -> Result<Arc<dyn Backend>, PerceptionError> {
        let wanted = if name.is_empty() { &self.default } else { name };
        self.backends
            .iter()
            .find(|b| b.name() == wanted)
            .cloned()
            .ok_or_else(|| {
                PerceptionError::invalid(
                    "backend",
                    format!(
                        "unknown backend {:?} (this server has: {})",
                        navi_service::echo(wanted),
                        self.names().join(", ")
                    ),
                )
            })
    }
}
