//! The prompts sent to real VLMs, their answer schemas and the validation of replies.
//!
//! Each prompt lives in a versioned file under `prompts/` whose first line is the
//! marker `navi-prompt: <name>.v<N>`; the emulator recognises prompts by it. A change
//! to a prompt's wording must bump its version: the version is part of the cache key
//! and is recorded with every call.

use crate::model::{RankedView, Refinement, Signature, Verification};
use navi_domain::{CompletionType, Direction, SubGoal, Verdict};
use serde::Deserialize;
use serde_json::{Value, json};

/// The marker every prompt file starts with.
pub const MARKER: &str = "navi-prompt: ";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Prompt {
    Decompose,
    RankViews,
    RefineView,
    VerifyProgress,
    Describe,
}

impl Prompt {
    pub const ALL: [Prompt; 5] = [
        Prompt::Decompose,
        Prompt::RankViews,
        Prompt::RefineView,
        Prompt::VerifyProgress,
        Prompt::Describe,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Prompt::Decompose => "decompose",
            Prompt::RankViews => "rank_views",
            Prompt::RefineView => "refine_view",
            Prompt::VerifyProgress => "verify_progress",
            Prompt::Describe => "describe",
        }
    }

    /// The version recorded with every call, e.g. `decompose.v1`.
    pub fn version(self) -> &'static str {
        match self {
            Prompt::Decompose => "decompose.v1",
            Prompt::RankViews => "rank_views.v1",
            Prompt::RefineView => "refine_view.v1",
            Prompt::VerifyProgress => "verify_progress.v1",
            Prompt::Describe => "describe.v1",
        }
    }

    /// The system prompt text.
    pub fn system(self) -> &'static str {
        match self {
            Prompt::Decompose => include_str!("../prompts/decompose.v1.md"),
            Prompt::RankViews => include_str!("../prompts/rank_views.v1.md"),
            Prompt::RefineView => include_str!("../prompts/refine_view.v1.md"),
            Prompt::VerifyProgress => include_str!("../prompts/verify_progress.v1.md"),
            Prompt::Describe => include_str!("../prompts/describe.v1.md"),
        }
    }

    /// Recognises a prompt by the marker in a system message.
    pub fn detect(system_text: &str) -> Option<Prompt> {
        let at = system_text.find(MARKER)?;
        let rest = &system_text[at + MARKER.len()..];
        let version = rest.split_whitespace().next()?;
        Prompt::ALL.into_iter().find(|p| p.version() == version)
    }

    /// A reply's answer, decoded and conformed to the schema (see [`crate::reply`]).
    pub fn decode(self, content: &str) -> Result<Value, String> {
        crate::reply::decode(content, &self.schema())
    }

    /// The JSON schema of the answer, for `response_format: json_schema`.
    pub fn schema(self) -> Value {
        let s = |props: Value, required: &[&str]| {
            json!({"type": "object", "properties": props, "required": required,
                   "additionalProperties": false})
        };
        match self {
            Prompt::Decompose => s(
                json!({"sub_goals": {"type": "array", "minItems": 1, "items": s(json!({
                    "text": {"type": "string"},
                    "completion": {"type": "string", "enum": COMPLETIONS},
                    "entities": {"type": "array", "items": {"type": "string"}},
                    "direction": {"type": "string", "enum": DIRECTIONS},
                    "relation": {"type": "string"},
                    "ordinal": {"type": ["integer", "null"], "minimum": 1},
                    "visual_query": {"type": "string"},
                    "terminal": {"type": "boolean"},
                }), &["text", "completion", "entities", "direction", "relation", "ordinal",
                      "visual_query", "terminal"])}}),
                &["sub_goals"],
            ),
            Prompt::RankViews => s(
                json!({"ranked": {"type": "array", "minItems": 1, "items": s(json!({
                    "view_index": {"type": "integer", "minimum": 0, "maximum": 5},
                    "score": {"type": "number", "minimum": 0, "maximum": 1},
                    "reason": {"type": "string"},
                }), &["view_index", "score", "reason"])}}),
                &["ranked"],
            ),
            Prompt::RefineView => s(
                json!({
                    "best_index": {"type": "integer", "minimum": 0, "maximum": 2},
                    "target_point": {"anyOf": [{"type": "null"}, s(json!({
                        "x_px": {"type": "number"}, "y_px": {"type": "number"}}),
                        &["x_px", "y_px"])]},
                    "reason": {"type": "string"},
                }),
                &["best_index", "target_point", "reason"],
            ),
            Prompt::VerifyProgress => s(
                json!({
                    "verdict": {"type": "string",
                                "enum": ["commit", "intermediate", "wrong", "uncertain"]},
                    "rationale": {"type": "string"},
                }),
                &["verdict", "rationale"],
            ),
            Prompt::Describe => s(
                json!({
                    "room_type": {"type": "string"},
                    "room_confidence": {"type": "number", "minimum": 0, "maximum": 1},
                    "objects": {"type": "array", "items": {"type": "string"}, "maxItems": 20},
                    "description": {"type": "string"},
                }),
                &["room_type", "room_confidence", "objects", "description"],
            ),
        }
    }
}

const COMPLETIONS: [&str; 7] = [
    "room_enter",
    "room_exit",
    "portal_traverse",
    "portal_stop",
    "object_reach",
    "object_stop",
    "direction_follow",
];
const DIRECTIONS: [&str; 9] = [
    "none",
    "forward",
    "left",
    "right",
    "slight_left",
    "slight_right",
    "back",
    "up",
    "down",
];

/// Longest string field accepted in a reply.
const MAX_REPLY_STRING: usize = 2_000;
const MAX_REPLY_LIST: usize = 64;

fn typed<T: for<'de> Deserialize<'de>>(v: &Value) -> Result<T, String> {
    T::deserialize(v).map_err(|e| format!("does not match the schema: {e}"))
}

fn bounded(field: &str, s: &str) -> Result<(), String> {
    if s.chars().count() > MAX_REPLY_STRING {
        return Err(format!(
            "`{field}` is longer than {MAX_REPLY_STRING} characters"
        ));
    }
    Ok(())
}

#[derive(Deserialize)]
struct WireSubGoal {
    text: String,
    completion: CompletionType,
    #[serde(default)]
    entities: Vec<String>,
    direction: Direction,
    #[serde(default)]
    relation: String,
    #[serde(default)]
    ordinal: Option<u32>,
    #[serde(default)]
    visual_query: String,
    terminal: bool,
}

#[derive(Deserialize)]
struct DecomposeReply {
    sub_goals: Vec<WireSubGoal>,
}

pub fn validate_decompose(v: &Value) -> Result<Vec<SubGoal>, String> {
    let r: DecomposeReply = typed(v)?;
    if r.sub_goals.is_empty() {
        return Err("`sub_goals` is empty".into());
    }
    if r.sub_goals.len() > crate::rules::decompose::MAX_SUB_GOALS {
        return Err("too many sub-goals".into());
    }
    let n = r.sub_goals.len();
    let terminals = r.sub_goals.iter().filter(|g| g.terminal).count();
    if terminals != 1 || !r.sub_goals[n - 1].terminal {
        return Err("exactly one sub-goal, the last, must have `terminal: true`".into());
    }
    r.sub_goals
        .into_iter()
        .enumerate()
        .map(|(i, g)| {
            if g.text.trim().is_empty() {
                return Err(format!("sub_goals[{i}].text is empty"));
            }
            bounded("text", &g.text)?;
            bounded("visual_query", &g.visual_query)?;
            if g.entities.len() > MAX_REPLY_LIST {
                return Err(format!("sub_goals[{i}].entities has too many items"));
            }
            if g.ordinal == Some(0) {
                return Err(format!("sub_goals[{i}].ordinal must be null or at least 1"));
            }
            Ok(SubGoal {
                index: i as u32,
                text: g.text,
                completion: g.completion,
                entities: g.entities,
                direction: g.direction,
                relation: g.relation,
                ordinal: g.ordinal,
                visual_query: g.visual_query,
                terminal: g.terminal,
            })
        })
        .collect()
}

#[derive(Deserialize)]
struct RankReply {
    ranked: Vec<RankedView>,
}

/// Validates a ranking against the views that may be chosen.
pub fn validate_rank(v: &Value, allowed: &[u32]) -> Result<Vec<RankedView>, String> {
    let r: RankReply = typed(v)?;
    if r.ranked.is_empty() {
        return Err("`ranked` is empty".into());
    }
    let mut seen = Vec::new();
    for item in &r.ranked {
        if !allowed.contains(&item.view_index) {
            return Err(format!(
                "view_index {} is not one of the allowed views {allowed:?}",
                item.view_index
            ));
        }
        if seen.contains(&item.view_index) {
            return Err(format!("view_index {} appears twice", item.view_index));
        }
        seen.push(item.view_index);
        if !item.score.is_finite() || !(0.0..=1.0).contains(&item.score) {
            return Err(format!("score {} is not between 0 and 1", item.score));
        }
        bounded("reason", &item.reason)?;
    }
    Ok(r.ranked)
}

#[derive(Deserialize)]
struct Point {
    x_px: f32,
    y_px: f32,
}

#[derive(Deserialize)]
struct RefineReply {
    best_index: u32,
    #[serde(default)]
    target_point: Option<Point>,
    #[serde(default)]
    reason: String,
}

/// Validates a refinement over `sizes` (width, height of each view).
pub fn validate_refine(v: &Value, sizes: &[(u32, u32)]) -> Result<Refinement, String> {
    let r: RefineReply = typed(v)?;
    let Some(&(w, h)) = sizes.get(r.best_index as usize) else {
        return Err(format!(
            "best_index {} is not below {}",
            r.best_index,
            sizes.len()
        ));
    };
    bounded("reason", &r.reason)?;
    let point = match r.target_point {
        None => None,
        Some(p) => {
            let inside = p.x_px.is_finite()
                && p.y_px.is_finite()
                && (0.0..w as f32).contains(&p.x_px)
                && (0.0..h as f32).contains(&p.y_px);
            if !inside {
                return Err(format!(
                    "target_point ({}, {}) is outside the {w}x{h} image",
                    p.x_px, p.y_px
                ));
            }
            Some((p.x_px, p.y_px))
        }
    };
    Ok(Refinement {
        best_index: r.best_index,
        target_point_px: point,
        reason: r.reason,
    })
}

#[derive(Deserialize)]
struct VerifyReply {
    verdict: Verdict,
    rationale: String,
}

pub fn validate_verify(v: &Value, ambiguous: bool) -> Result<Verification, String> {
    let r: VerifyReply = typed(v)?;
    bounded("rationale", &r.rationale)?;
    if ambiguous && r.verdict == Verdict::Commit {
        return Err("an ambiguous place must never be `commit`".into());
    }
    Ok(Verification {
        verdict: r.verdict,
        rationale: r.rationale,
    })
}

pub fn validate_describe(v: &Value) -> Result<Signature, String> {
    let r: Signature = typed(v)?;
    if !r.room_confidence.is_finite() || !(0.0..=1.0).contains(&r.room_confidence) {
        return Err(format!(
            "room_confidence {} is not between 0 and 1",
            r.room_confidence
        ));
    }
    if r.objects.len() > 20 {
        return Err("more than 20 objects".into());
    }
    bounded("description", &r.description)?;
    bounded("room_type", &r.room_type)?;
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_prompt_carries_its_marker_and_schema() {
        for p in Prompt::ALL {
            assert_eq!(Prompt::detect(p.system()), Some(p), "{}", p.version());
            assert!(p.system().contains("JSON"), "{}", p.version());
            assert_eq!(p.schema()["type"], "object");
        }
        assert_eq!(Prompt::detect("no marker"), None);
    }

    #[test]
    fn replies_are_extracted_and_validated() {
        let v = Prompt::VerifyProgress
            .decode("```json\n{\"verdict\": \"commit\", \"rationale\": \"x\"}\n```")
            .expect("fenced");
        assert_eq!(
            validate_verify(&v, false).map(|r| r.verdict),
            Ok(Verdict::Commit)
        );
        assert!(validate_verify(&v, true).is_err());
        assert!(
            Prompt::VerifyProgress
                .decode("{\"verdict\": \"comm")
                .is_err()
        );
        let rank = json!({"ranked": [{"view_index": 7, "score": 0.5, "reason": ""}]});
        assert!(validate_rank(&rank, &[0, 1, 2]).is_err());
        let bad = json!({"sub_goals": [{"text": "go", "completion": "fly",
            "entities": [], "direction": "left", "relation": "", "ordinal": null,
            "visual_query": "", "terminal": true}]});
        let err = validate_decompose(&bad).expect_err("unknown completion");
        assert!(err.contains("fly"), "{err}");
        let refine =
            json!({"best_index": 1, "target_point": {"x_px": 500, "y_px": 1}, "reason": ""});
        assert!(validate_refine(&refine, &[(10, 10); 3]).is_err());
    }
}
