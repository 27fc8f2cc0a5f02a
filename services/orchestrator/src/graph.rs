//! The coordinate-free anchor graph of one episode: anchors (places known by their
//! canonical visit descriptor) and directed traversal edges (the executed actions and
//! keyframes). No coordinates anywhere.

use navi_domain::{Action, AnchorId};
use navi_proto::v1;
use std::collections::{HashMap, HashSet};

pub struct Anchor {
    pub id: AnchorId,
    pub canonical: v1::VisitDescriptor,
    /// Scan view indices rejected here, per sub-goal index.
    pub rejected: HashMap<u32, HashSet<u32>>,
}

pub struct Edge {
    pub from: AnchorId,
    pub to: AnchorId,
    pub actions: Vec<Action>,
    pub keyframes: Vec<v1::Image>,
}

#[derive(Default)]
pub struct AnchorGraph {
    pub anchors: Vec<Anchor>,
    pub edges: Vec<Edge>,
}

impl AnchorGraph {
    pub fn add_anchor(&mut self, canonical: v1::VisitDescriptor) -> AnchorId {
        let id = AnchorId(format!("a{}", self.anchors.len()));
        self.anchors.push(Anchor {
            id: id.clone(),
            canonical,
            rejected: HashMap::new(),
        });
        id
    }

    /// Puts back an anchor under the id it had (resuming an episode).
    pub fn insert_anchor(&mut self, id: AnchorId, canonical: v1::VisitDescriptor) {
        self.anchors.push(Anchor {
            id,
            canonical,
            rejected: HashMap::new(),
        });
    }

    pub fn anchor_mut(&mut self, id: &AnchorId) -> Option<&mut Anchor> {
        self.anchors.iter_mut().find(|a| &a.id == id)
    }

    pub fn anchor(&self, id: &AnchorId) -> Option<&Anchor> {
        self.anchors.iter().find(|a| &a.id == id)
    }

    pub fn candidates(&self) -> Vec<v1::AnchorCandidate> {
        self.anchors
            .iter()
            .map(|a| v1::AnchorCandidate {
                anchor_id: a.id.0.clone(),
                canonical: Some(a.canonical.clone()),
            })
            .collect()
    }

    pub fn reject(&mut self, anchor: &AnchorId, sub_goal: u32, view: u32) {
        if let Some(a) = self.anchor_mut(anchor) {
            a.rejected.entry(sub_goal).or_default().insert(view);
        }
    }

    pub fn clear_rejected(&mut self, anchor: &AnchorId, sub_goal: u32) {
        if let Some(a) = self.anchor_mut(anchor) {
            a.rejected.remove(&sub_goal);
        }
    }

    pub fn rejected(&self, anchor: &AnchorId, sub_goal: u32) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .anchor(anchor)
            .and_then(|a| a.rejected.get(&sub_goal))
            .map(|s| s.iter().copied().collect())
            .unwrap_or_default();
        v.sort_unstable();
        v
    }

    /// A one-line summary for the reasoning backbone's memory context.
    pub fn summary(&self) -> String {
        format!(
            "{} places known, {} traversals",
            self.anchors.len(),
            self.edges.len()
        )
    }
}
