//! The coordinate-free memory: anchors (places known by appearance), visits
//! (observations at a stop) and traversal edges (executed motions).

use serde::{Deserialize, Serialize};
use std::fmt;

macro_rules! id_type {
    ($name:ident) => {
        #[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub struct $name(pub String);

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }
    };
}

id_type!(AnchorId);
id_type!(VisitId);
id_type!(EdgeId);

/// The result of associating a visit with the anchor graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Association {
    /// The visit is at a known anchor; its view i matches the anchor's view
    /// (i + view_shift) mod 6.
    Same {
        anchor: AnchorId,
        view_shift: i32,
    },
    New,
    /// Several anchors fit, or the evidence is too weak either way. Such a visit is
    /// kept but never advances the instruction nor serves as a backtrack target.
    Ambiguous {
        candidates: Vec<AnchorId>,
    },
}

impl Association {
    pub fn kind(&self) -> AssociationKind {
        match self {
            Association::Same { .. } => AssociationKind::Same,
            Association::New => AssociationKind::New,
            Association::Ambiguous { .. } => AssociationKind::Ambiguous,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AssociationKind {
    Same,
    New,
    Ambiguous,
}

/// Why a motion segment ended without arrival.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    Lost,
    LeftFrame,
    MaxSteps,
    Timeout,
    /// Motion commands left the view unchanged (a wall ahead, a stalled motor).
    Blocked,
}

/// How a motion segment ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "outcome")]
pub enum SegmentOutcome {
    Arrival {
        actions: Vec<crate::Action>,
    },
    Failure {
        reason: FailureReason,
        actions: Vec<crate::Action>,
        detail: String,
    },
}
