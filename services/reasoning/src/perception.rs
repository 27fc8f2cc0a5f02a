//! Perception evidence for navi-rules from the perception service over gRPC: one
//! Detect (the sub-goal's visual query and a doorway), one SceneLabels and one
//! FloorMask call per set of views, issued together.

use crate::error::ReasoningError;
use crate::rules::{Evidence, ViewEvidence};
use navi_domain::View;
use navi_proto::v1;
use navi_proto::v1::perception_client::PerceptionClient;
use navi_service::runner::Channel;

/// The phrase asked alongside every query: room changes go through doorways.
pub const DOORWAY: &str = "doorway";

/// Below this room-type probability a view's scene label is left unknown.
const MIN_ROOM_SCORE: f32 = 0.4;

/// Objects covering less than this fraction of a view are not listed as visible.
const MIN_OBJECT_AREA: f32 = 0.005;

/// Evidence from a perception service.
#[derive(Clone)]
pub struct PerceptionEvidence {
    client: PerceptionClient<Channel>,
    backend: String,
    min_score: f32,
}

impl PerceptionEvidence {
    /// `backend` empty selects the perception server's default.
    pub fn new(channel: Channel, backend: &str, max_message_bytes: usize) -> Self {
        PerceptionEvidence {
            client: PerceptionClient::new(channel)
                .max_decoding_message_size(max_message_bytes)
                .max_encoding_message_size(max_message_bytes),
            backend: backend.to_string(),
            min_score: 0.3,
        }
    }
}

/// Perception refusing the request's own images (undecodable, mislabelled, too
/// large) is the caller's mistake and the same request will be refused again, so it
/// is INVALID_ARGUMENT; anything else is perception being unavailable (retryable).
/// Only the status code and message travel on, never its details or metadata.
fn perception_error(what: &str, status: tonic::Status) -> ReasoningError {
    use tonic::Code;
    match status.code() {
        Code::InvalidArgument | Code::OutOfRange => ReasoningError::Image(format!(
            "perception {what} refused the views: {}",
            status.message()
        )),
        code => {
            ReasoningError::Perception(format!("perception {what}: {code:?}: {}", status.message()))
        }
    }
}

/// Fraction of set bits in the lower half of a row-major, MSB-first bit mask.
pub fn lower_half_fraction(mask: &v1::Mask) -> Option<f32> {
    let (w, h) = (mask.width as usize, mask.height as usize);
    if w == 0 || h < 2 || mask.bits.len() * 8 < w * h {
        return None;
    }
    let bit = |i: usize| mask.bits[i / 8] >> (7 - (i % 8)) & 1 == 1;
    let start = (h / 2) * w;
    let set = (start..w * h).filter(|&i| bit(i)).count();
    Some(set as f32 / (w * h - start) as f32)
}

fn best_of<'a>(dets: &'a [v1::Detection], phrase: &str) -> Option<&'a v1::Detection> {
    dets.iter()
        .filter(|d| d.phrase == phrase)
        .max_by(|a, b| a.score.total_cmp(&b.score))
}

fn box_of(d: &v1::Detection) -> Option<[f32; 4]> {
    d.r#box
        .as_ref()
        .map(|b| [b.x_min, b.y_min, b.x_max, b.y_max])
}

fn area_fraction(d: &v1::Detection, w: u32, h: u32) -> f32 {
    match (&d.mask, &d.r#box) {
        (Some(m), _) if m.width > 0 && m.height > 0 => {
            let set: u32 = m.bits.iter().map(|b| b.count_ones()).sum();
            set as f32 / (m.width * m.height) as f32
        }
        (_, Some(b)) if w > 0 && h > 0 => {
            ((b.x_max - b.x_min).max(0.0) * (b.y_max - b.y_min).max(0.0)) / (w * h) as f32
        }
        _ => 0.0,
    }
}

#[tonic::async_trait]
impl Evidence for PerceptionEvidence {
    async fn views(
        &self,
        query: &str,
        views: &[View],
    ) -> Result<Vec<ViewEvidence>, ReasoningError> {
        if views.is_empty() {
            return Ok(Vec::new());
        }
        let images: Vec<v1::Image> = views.iter().map(|v| v.image.clone().into()).collect();
        let query = query.trim().to_lowercase();
        let mut phrases = vec![DOORWAY.to_string()];
        if !query.is_empty() && query != DOORWAY {
            phrases.push(query.clone());
        }
        let (mut c1, mut c2, mut c3) = (
            self.client.clone(),
            self.client.clone(),
            self.client.clone(),
        );
        let detect = c1.detect(v1::DetectRequest {
            images: images.clone(),
            phrases,
            backend: self.backend.clone(),
            min_score: self.min_score,
        });
        let labels = c2.scene_labels(v1::SceneLabelsRequest {
            images: images.clone(),
        });
        let floor = c3.floor_mask(v1::FloorMaskRequest { images });
        let (detect, labels, floor) = tokio::join!(detect, labels, floor);
        let detect = detect
            .map_err(|s| perception_error("detect", s))?
            .into_inner();
        let labels = labels
            .map_err(|s| perception_error("scene labels", s))?
            .into_inner();
        let floor = floor
            .map_err(|s| perception_error("floor mask", s))?
            .into_inner();
        if detect.results.len() != views.len()
            || labels.labels.len() != views.len()
            || floor.masks.len() != views.len()
        {
            return Err(ReasoningError::Perception(format!(
                "perception answered for a different number of views than the {} asked",
                views.len()
            )));
        }
        let query_mapped = !query.is_empty() && !detect.unmapped_phrases.contains(&query);
        let mut out = Vec::with_capacity(views.len());
        for (i, v) in views.iter().enumerate() {
            let (w, h) = (v.image.width, v.image.height);
            let dets = &detect.results[i].detections;
            let mut ev = ViewEvidence {
                floor_fraction: lower_half_fraction(&floor.masks[i]),
                ..ViewEvidence::default()
            };
            if query == DOORWAY {
                ev.phrase_score = Some(0.0);
            }
            if query_mapped || query == DOORWAY {
                let best = best_of(dets, &query);
                ev.phrase_score = Some(best.map(|d| d.score).unwrap_or(0.0));
                ev.phrase_area = best.map(|d| area_fraction(d, w, h));
                ev.phrase_box = best.and_then(box_of);
                ev.phrase_bottom = ev.phrase_box.filter(|_| h > 0).map(|b| b[3] / h as f32);
            }
            let door = best_of(dets, DOORWAY);
            ev.door_score = Some(door.map(|d| d.score).unwrap_or(0.0));
            ev.door_area = door.map(|d| area_fraction(d, w, h));
            ev.door_box = door.and_then(box_of);
            let l = &labels.labels[i];
            let mut rooms: Vec<(String, f32)> = l
                .room_types
                .iter()
                .map(|r| (r.label.clone(), r.score))
                .collect();
            rooms.sort_by(|a, b| b.1.total_cmp(&a.1));
            ev.scene_label = rooms
                .first()
                .filter(|r| r.1 >= MIN_ROOM_SCORE)
                .map(|r| r.0.clone());
            ev.rooms = rooms;
            ev.objects = l
                .objects
                .iter()
                .filter(|o| o.area_fraction >= MIN_OBJECT_AREA)
                .map(|o| o.label.clone())
                .collect();
            out.push(ev);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refused_views_are_the_callers_mistake_and_an_outage_is_retryable() {
        use navi_service::ErrorCode;
        let refused = perception_error("detect", tonic::Status::invalid_argument("bad jpeg"));
        assert_eq!(refused.code(), ErrorCode::InvalidArgument);
        assert_eq!(refused.detail_code(), "invalid_image");
        assert!(refused.to_string().contains("bad jpeg"), "{refused}");
        let down = perception_error("detect", tonic::Status::unavailable("connection refused"));
        assert_eq!(down.code(), ErrorCode::Unavailable);
        let status = tonic::Status::with_details(
            tonic::Code::Internal,
            "boom",
            tonic::codegen::Bytes::from_static(b"internal detail"),
        );
        let e = perception_error("floor mask", status);
        assert!(!e.to_string().contains("internal detail"), "{e}");
    }

    #[test]
    fn lower_half_counts_only_the_lower_rows() {
        // 4x2: top row all set, bottom row half set.
        let m = v1::Mask {
            width: 4,
            height: 2,
            bits: vec![0b1111_1100],
        };
        assert_eq!(lower_half_fraction(&m), Some(0.5));
        let short = v1::Mask {
            width: 8,
            height: 8,
            bits: vec![0; 3],
        };
        assert_eq!(lower_half_fraction(&short), None);
    }
}
