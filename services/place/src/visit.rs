//! Visit descriptors: what BuildVisit computes from a six-view scan, its wire form
//! (`navi.v1.VisitDescriptor`), validation of descriptors that come back from
//! clients, and the binary encoding kept in the cache.

use crate::PlaceError;
use crate::descriptor::{PlaceDescriptor, ViewInput};
use crate::features::{self, LocalFeatures, ORB_BYTES, OrbParams, orb_from_bytes, orb_to_bytes};
use navi_domain::{ImageLimits, RgbImage, Scan};
use navi_proto::v1;
use prost::Message;

/// Views are processed with their longer side scaled down to this many pixels;
/// keypoints are in that working frame.
pub const WORK_MAX_SIDE_PX: u32 = 320;

/// Bounds on descriptors accepted from clients.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DescriptorLimits {
    pub max_global_dims: usize,
    pub max_keypoints: usize,
}

impl Default for DescriptorLimits {
    fn default() -> Self {
        DescriptorLimits {
            max_global_dims: 8192,
            max_keypoints: 2048,
        }
    }
}

/// What a semantic signature says, as the agent's own perception described it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Semantics {
    pub room_type: String,
    pub room_confidence: f32,
    pub objects: Vec<String>,
}

impl Semantics {
    const MAX_OBJECTS: usize = 256;
    const MAX_TEXT: usize = 256;

    pub fn from_wire(s: v1::SemanticSignature) -> Result<Semantics, PlaceError> {
        if s.objects.len() > Self::MAX_OBJECTS
            || s.room_type.len() > Self::MAX_TEXT
            || s.objects.iter().any(|o| o.len() > Self::MAX_TEXT)
            || s.description.len() > 16 * 1024
        {
            return Err(PlaceError::invalid(
                "semantics",
                "semantic signature too large",
            ));
        }
        if !s.room_confidence.is_finite() || !(0.0..=1.0).contains(&s.room_confidence) {
            return Err(PlaceError::invalid(
                "semantics.room_confidence",
                "must lie within 0..=1",
            ));
        }
        let norm = |t: &str| t.trim().to_lowercase();
        let mut objects: Vec<String> = s
            .objects
            .iter()
            .map(|o| norm(o))
            .filter(|o| !o.is_empty())
            .collect();
        objects.sort();
        objects.dedup();
        Ok(Semantics {
            room_type: norm(&s.room_type),
            room_confidence: s.room_confidence,
            objects,
        })
    }

    pub fn to_wire(&self) -> v1::SemanticSignature {
        v1::SemanticSignature {
            room_type: self.room_type.clone(),
            room_confidence: self.room_confidence,
            objects: self.objects.clone(),
            description: String::new(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.room_type.is_empty() && self.objects.is_empty()
    }
}

/// One view's descriptors.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewFeatures {
    pub yaw_in_scan_deg: f64,
    pub global: Vec<f32>,
    pub local: LocalFeatures,
}

/// A visit: the six views' descriptors (in scan order), the backend that made them,
/// the content hash of the scan, and optional semantics.
#[derive(Debug, Clone, PartialEq)]
pub struct Visit {
    pub content_hash: String,
    pub backend: String,
    pub views: Vec<ViewFeatures>,
    pub semantics: Option<Semantics>,
}

impl Visit {
    pub fn to_wire(&self) -> v1::VisitDescriptor {
        v1::VisitDescriptor {
            content_hash: self.content_hash.clone(),
            views: self
                .views
                .iter()
                .map(|v| {
                    let mut kp = Vec::with_capacity(v.local.points.len() * 8);
                    for p in &v.local.points {
                        kp.extend_from_slice(&p[0].to_le_bytes());
                        kp.extend_from_slice(&p[1].to_le_bytes());
                    }
                    let mut desc = Vec::with_capacity(v.local.descriptors.len() * ORB_BYTES);
                    for d in &v.local.descriptors {
                        orb_to_bytes(d, &mut desc);
                    }
                    v1::ViewDescriptor {
                        yaw_in_scan_deg: v.yaw_in_scan_deg,
                        global_f32: v.global.iter().flat_map(|x| x.to_le_bytes()).collect(),
                        keypoints_f32: kp,
                        orb_descriptors: desc,
                    }
                })
                .collect(),
            semantics: self.semantics.as_ref().map(Semantics::to_wire),
            backend: self.backend.clone(),
        }
    }

    /// Validates and converts a descriptor that came from a client; `field` names it
    /// in errors.
    pub fn from_wire(
        w: v1::VisitDescriptor,
        limits: &DescriptorLimits,
        field: &str,
    ) -> Result<Visit, PlaceError> {
        let bad = |sub: &str, reason: String| PlaceError::Invalid {
            field: format!("{field}{sub}"),
            reason,
        };
        if w.views.len() != Scan::VIEWS {
            return Err(bad(
                ".views",
                format!("a visit has {} views, got {}", Scan::VIEWS, w.views.len()),
            ));
        }
        if w.backend.is_empty() || w.backend.len() > 128 {
            return Err(bad(".backend", "missing or too long".into()));
        }
        let mut views = Vec::with_capacity(Scan::VIEWS);
        let mut dims = None;
        for (i, v) in w.views.into_iter().enumerate() {
            let at = |s: &str| format!(".views[{i}].{s}");
            if !v.yaw_in_scan_deg.is_finite() {
                return Err(bad(&at("yaw_in_scan_deg"), "not finite".into()));
            }
            let g = &v.global_f32;
            if g.is_empty() || g.len() % 4 != 0 || g.len() / 4 > limits.max_global_dims {
                return Err(bad(
                    &at("global_f32"),
                    format!(
                        "{} bytes: expected 4 * (1..={}) little-endian f32",
                        g.len(),
                        limits.max_global_dims
                    ),
                ));
            }
            let global: Vec<f32> = g
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if global.iter().any(|x| !x.is_finite()) {
                return Err(bad(&at("global_f32"), "contains a non-finite value".into()));
            }
            if *dims.get_or_insert(global.len()) != global.len() {
                return Err(bad(&at("global_f32"), "views differ in dimension".into()));
            }
            let (kp, desc) = (&v.keypoints_f32, &v.orb_descriptors);
            if kp.len() % 8 != 0 || desc.len() % ORB_BYTES != 0 {
                return Err(bad(
                    &at("keypoints_f32"),
                    "keypoints need 8 bytes each and descriptors 32".into(),
                ));
            }
            let n = kp.len() / 8;
            if n != desc.len() / ORB_BYTES {
                return Err(bad(
                    &at("orb_descriptors"),
                    format!("{n} keypoints but {} descriptors", desc.len() / ORB_BYTES),
                ));
            }
            if n > limits.max_keypoints {
                return Err(bad(
                    &at("keypoints_f32"),
                    format!("{n} keypoints, more than {}", limits.max_keypoints),
                ));
            }
            let points: Vec<[f32; 2]> = kp
                .chunks_exact(8)
                .map(|c| {
                    [
                        f32::from_le_bytes([c[0], c[1], c[2], c[3]]),
                        f32::from_le_bytes([c[4], c[5], c[6], c[7]]),
                    ]
                })
                .collect();
            if points
                .iter()
                .flatten()
                .any(|x| !x.is_finite() || x.abs() > 1e5)
            {
                return Err(bad(&at("keypoints_f32"), "keypoint out of range".into()));
            }
            views.push(ViewFeatures {
                yaw_in_scan_deg: v.yaw_in_scan_deg,
                global,
                local: LocalFeatures {
                    points,
                    descriptors: desc.chunks_exact(ORB_BYTES).map(orb_from_bytes).collect(),
                },
            });
        }
        let semantics = match w.semantics {
            Some(s) => Some(Semantics::from_wire(s)?).filter(|s| !s.is_empty()),
            None => None,
        };
        Ok(Visit {
            content_hash: w.content_hash,
            backend: w.backend,
            views,
            semantics,
        })
    }

    /// The cache encoding: a version byte, then the protobuf of the descriptor
    /// without semantics (which belong to the request, not the images).
    pub fn encode_cached(&self) -> Vec<u8> {
        let mut w = self.to_wire();
        w.semantics = None;
        let mut out = vec![CACHE_VERSION];
        out.extend_from_slice(&w.encode_to_vec());
        out
    }

    pub fn decode_cached(bytes: &[u8], limits: &DescriptorLimits) -> Option<Visit> {
        let (&version, body) = bytes.split_first()?;
        if version != CACHE_VERSION {
            return None;
        }
        let w = v1::VisitDescriptor::decode(body).ok()?;
        Visit::from_wire(w, limits, "cached").ok()
    }
}

// 2: eight ORB pyramid levels (the descriptors of version 1 had six).
pub const CACHE_VERSION: u8 = 2;

/// Validates and decodes the six views of `scan`.
pub fn decode_scan(scan: &Scan, limits: &ImageLimits) -> Result<Vec<RgbImage>, PlaceError> {
    if scan.views.len() != Scan::VIEWS {
        return Err(PlaceError::invalid(
            "scan.views",
            format!("a scan has {} views, got {}", Scan::VIEWS, scan.views.len()),
        ));
    }
    scan.views
        .iter()
        .enumerate()
        .map(|(i, v)| {
            navi_vision::decode(&v.image, limits)
                .map_err(|e| PlaceError::image(format!("scan.views[{i}].image"), e))
        })
        .collect()
}

/// The cache key of a scan under a backend: content hash of the backend id, the
/// feature version and every view (encoding, size, yaw and bytes).
pub fn content_hash(scan: &Scan, backend: &str) -> String {
    let mut parts: Vec<Vec<u8>> = vec![
        backend.as_bytes().to_vec(),
        format!("features-v{CACHE_VERSION}-{WORK_MAX_SIDE_PX}").into_bytes(),
    ];
    for v in &scan.views {
        let mut head = format!(
            "{:?}:{}x{}:",
            v.image.encoding, v.image.width, v.image.height
        )
        .into_bytes();
        head.extend_from_slice(&v.yaw_in_scan_deg.to_le_bytes());
        parts.push(head);
    }
    let mut refs: Vec<&[u8]> = parts.iter().map(Vec::as_slice).collect();
    for v in &scan.views {
        refs.push(&v.image.data);
    }
    navi_cache::content_key(&refs)
}

/// Computes a visit from decoded views (blocking).
pub fn describe_views(
    images: &[RgbImage],
    yaws: &[f64],
    descriptor: &dyn PlaceDescriptor,
    orb: &OrbParams,
    content_hash: String,
) -> Result<Visit, PlaceError> {
    let mut views = Vec::with_capacity(images.len());
    for (img, &yaw) in images.iter().zip(yaws) {
        let work = features::work_image(img, WORK_MAX_SIDE_PX)?;
        let local = features::orb(&work.gray, orb)?;
        let global = descriptor.describe(&ViewInput {
            rgb: &work.rgb_small,
            orb: &local,
        })?;
        views.push(ViewFeatures {
            yaw_in_scan_deg: yaw,
            global,
            local,
        });
    }
    Ok(Visit {
        content_hash,
        backend: descriptor.backend().to_string(),
        views,
        semantics: None,
    })
}
