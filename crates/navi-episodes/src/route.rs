//! A semantic description of a path through a world: what an instruction can talk
//! about. Produced by the world generator (evaluator side, from the true path) and
//! consumed by the instruction generator. Holds no coordinates.

use serde::{Deserialize, Serialize};

/// Room types of the built-in simulator (and the names R2R instructions use for them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoomType {
    Bedroom,
    Kitchen,
    Bathroom,
    LivingRoom,
    DiningRoom,
    Hallway,
    Office,
    Library,
    Storage,
    Laundry,
    EntranceHall,
    StairsLanding,
}

/// How two rooms connect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PortalKind {
    /// A doorway with an open door leaf.
    Door,
    /// A doorway without a leaf, framed.
    Doorway,
    Archway,
}

/// Where the route turns, relative to the walker's heading before the turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Turn {
    Straight,
    SlightLeft,
    Left,
    SlightRight,
    Right,
    Around,
}

/// Which side of the walker something is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
    Ahead,
}

/// A visible thing an instruction can name: an object category ("sofa", "plant",
/// "wooden door") with optional attributes ("green", "wooden", "large").
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Landmark {
    /// Category name as the simulator's label set spells it, e.g. "dining_table".
    pub category: String,
    /// Adjectives that are true of this instance: colour, material, size.
    pub attributes: Vec<String>,
    pub side: Side,
}

/// One room of the route, entered through `entered_via` (None for the start room).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RouteLeg {
    pub room: RoomType,
    pub entered_via: Option<PortalKind>,
    /// The turn the walker makes on entering this room (or at the start, for the first leg).
    pub turn_on_entry: Turn,
    /// Landmarks passed in this room, in the order they are passed.
    pub landmarks_passed: Vec<Landmark>,
    /// Approximate length walked in this room, metres (lets the generator say "all the
    /// way down the hallway").
    pub length_m: f32,
}

/// What the route ends at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum StopTarget {
    /// Stop next to an object.
    Object(Landmark),
    /// Stop in (or at the entrance of) a room.
    Room(RoomType),
    /// Stop at / in a portal (the door, the archway).
    Portal {
        kind: PortalKind,
        attributes: Vec<String>,
    },
}

/// The whole route: legs in order, then the stop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Route {
    pub legs: Vec<RouteLeg>,
    pub stop: StopTarget,
}
