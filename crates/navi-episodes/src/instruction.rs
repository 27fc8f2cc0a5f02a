//! R2R-style English instructions generated from a [`Route`].
//!
//! # What the real R2R-CE instructions look like
//!
//! Measured on the 100 instructions of the OpenNav val_unseen subset
//! (`OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz`):
//!
//! - **Length**: 8 to 43 whitespace-separated words, mean 24.7, median 25, standard
//!   deviation 8.2; 1 to 6 sentences, mean 2.5. [`REAL_WORD_COUNTS`] holds the sorted
//!   counts; the generator samples its length target from them.
//! - **Form**: imperative second-person sentences, clauses chained with "and"
//!   (154 times), "then" (23) and commas ("Exit the bathroom, go up the stairs, turn
//!   right, walk down the hall, ..."). The last sentence is nearly always the stop
//!   (88 of 100 end with a stop/wait clause).
//! - **Opening verbs**: walk (31), turn (20), go (16), leave (12), exit (11), take (4),
//!   head (2), move, follow, face. Overall "walk" is the commonest verb (100 uses).
//! - **Turns**: "turn left/right" (58), "take a left/right" (21), "make a left/right"
//!   (5), "turn around" (6), slight turns as "turn slight right", "go slightly right";
//!   also "take a sharp left", "make a hard left". Turns are anchored to rooms or
//!   landmarks: "take a left in the hallway", "turn right into the little room",
//!   "turn left at the end of the bar", "take a right at the large clock".
//! - **Rooms** are named plainly and often repeated: bedroom (32), bathroom (28),
//!   hallway (27) / hall (16), kitchen (21), living room, dining room, closet, "entry
//!   way"; room transitions as "leave the bedroom", "exit the bathroom", "walk out of
//!   the room", "walk into the bedroom", "go through the door into the hallway",
//!   "enter the room on the right".
//! - **Portals**: door (37), doorway (27), archway, "entry way", "open door".
//! - **Landmarks** are furniture and fixtures (bed, table, couch, sink, stairs, rug,
//!   pool, piano), sometimes with a colour/material/size ("white rug", "red carpet",
//!   "large painting"), passed as "walk past the X" (12), "walk by the X", "walk
//!   between the X and Y", "keeping the fireplace on your left", "on your left/right".
//! - **Stops**: "stop at" (11), "stop by" (7), "stop next to" (6), "stop in front of"
//!   (5), "stop in the doorway", "wait at/by/near/in", "stop when you get to", "stop
//!   once you enter the room", sometimes closed with "and wait there".
//!
//! Casing slips, typos and double spaces of the real data are not reproduced.
//!
//! # How the generator works
//!
//! Each leg becomes one or more clauses (start: optional turn, optional landmarks,
//! leaving the start room; later legs: entering the room through its portal, with the
//! entry turn fused in, optional landmarks or a "down the hallway" traversal), then the
//! stop clause. Clauses are grouped into sentences of one to three joined clauses.
//! Rooms of every leg, every non-straight turn and the stop target are always named;
//! landmarks and flourishes are optional. Several candidates of increasing verbosity
//! are generated and the one closest to a word count drawn from the real distribution
//! is kept, so the lengths follow the real data as far as the route's mandatory
//! content allows. Everything is drawn from the caller's rng: same seed, same text.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{EpisodesError, Result};
use crate::route::{Landmark, PortalKind, RoomType, Route, RouteLeg, Side, StopTarget, Turn};

/// Sorted word counts of the 100 real OpenNav R2R-CE val_unseen instructions.
pub const REAL_WORD_COUNTS: [u8; 100] = [
    8, 10, 10, 10, 10, 11, 11, 12, 12, 13, 14, 14, 15, 15, 15, 15, 16, 16, 16, 17, 17, 18, 18, 18,
    18, 20, 20, 20, 20, 20, 21, 21, 21, 21, 21, 21, 21, 21, 22, 22, 22, 23, 23, 23, 23, 23, 24, 24,
    25, 25, 25, 25, 26, 26, 26, 26, 26, 26, 26, 27, 27, 27, 27, 27, 28, 28, 28, 28, 28, 29, 29, 29,
    30, 31, 31, 31, 31, 32, 32, 32, 32, 32, 32, 33, 34, 34, 35, 35, 35, 36, 36, 36, 37, 38, 38, 39,
    39, 39, 43, 43,
];

/// A generated instruction.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GeneratedInstruction {
    /// The English text, e.g. "Leave the bedroom and take a left in the hallway. ...".
    pub text: String,
    /// Lower-case word tokens of `text` (see [`tokenize`]).
    pub tokens: Vec<String>,
    /// One structural signature per sentence: the ids of its clause templates and
    /// joiners, e.g. `"exit:leave+and+turnin:in_the"`. For analysis and tests.
    pub sentence_templates: Vec<String>,
}

/// Names used for a room type; the first is the canonical one.
pub fn room_names(room: RoomType) -> &'static [&'static str] {
    match room {
        RoomType::Bedroom => &["bedroom"],
        RoomType::Kitchen => &["kitchen", "kitchen", "kitchen area"],
        RoomType::Bathroom => &["bathroom", "bathroom", "washroom"],
        RoomType::LivingRoom => &["living room", "lounge", "sitting room", "living area"],
        RoomType::DiningRoom => &["dining room", "dining room", "dining area"],
        RoomType::Hallway => &["hallway", "corridor", "hall"],
        RoomType::Office => &["office", "study"],
        RoomType::Library => &["library", "reading room"],
        RoomType::Storage => &["storage room", "storeroom", "storage area"],
        RoomType::Laundry => &["laundry room", "laundry"],
        RoomType::EntranceHall => &["entrance hall", "foyer", "entryway"],
        RoomType::StairsLanding => &["landing", "stair landing"],
    }
}

/// Names used for a portal kind; the first is the canonical one.
pub fn portal_names(kind: PortalKind) -> &'static [&'static str] {
    match kind {
        PortalKind::Door => &["door", "door", "open door"],
        PortalKind::Doorway => &["doorway", "doorway", "entryway", "opening"],
        PortalKind::Archway => &["archway", "arch", "arched doorway"],
    }
}

/// Phrases used for a turn (empty for [`Turn::Straight`]). No phrase of one turn is a
/// substring of a phrase of another.
pub fn turn_phrases(turn: Turn) -> &'static [&'static str] {
    match turn {
        Turn::Straight => &[],
        Turn::Left => &[
            "turn left",
            "turn left",
            "take a left",
            "make a left",
            "go left",
        ],
        Turn::Right => &[
            "turn right",
            "turn right",
            "take a right",
            "make a right",
            "go right",
        ],
        Turn::SlightLeft => &[
            "veer left",
            "bear left",
            "turn slightly left",
            "go slightly left",
        ],
        Turn::SlightRight => &[
            "veer right",
            "bear right",
            "turn slightly right",
            "go slightly right",
        ],
        Turn::Around => &["turn around", "turn all the way around"],
    }
}

/// Motion verbs.
const MOVE: [&str; 8] = [
    "walk", "walk", "walk", "go", "go", "head", "move", "proceed",
];

/// Lower-case word tokens: letters, digits and apostrophes; everything else separates.
pub fn tokenize(text: &str) -> Vec<String> {
    text.split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// Number of whitespace-separated words, the measure used for [`REAL_WORD_COUNTS`].
pub fn word_count(text: &str) -> usize {
    text.split_whitespace().count()
}

/// Generate an instruction for `route`, drawing every choice from `rng`.
pub fn generate<R: Rng + ?Sized>(route: &Route, rng: &mut R) -> Result<GeneratedInstruction> {
    check_route(route)?;
    let target = usize::from(REAL_WORD_COUNTS[rng.random_range(0..REAL_WORD_COUNTS.len())]);
    const VERBOSITY: [f64; 6] = [0.0, 0.0, 0.3, 0.5, 0.75, 1.0];
    let mut best: Option<(usize, Draft)> = None;
    for v in VERBOSITY {
        let mut sub = ChaCha8Rng::seed_from_u64(rng.next_u64());
        let draft = Builder::new(route, &mut sub, v).build();
        let miss = word_count(&draft.text).abs_diff(target);
        if best.as_ref().is_none_or(|(m, _)| miss < *m) {
            best = Some((miss, draft));
        }
    }
    let (_, draft) = best.ok_or_else(|| EpisodesError::InvalidInput("no candidate".into()))?;
    Ok(GeneratedInstruction {
        tokens: tokenize(&draft.text),
        text: draft.text,
        sentence_templates: draft.templates,
    })
}

/// [`generate`] with a fresh `ChaCha8Rng` seeded from `seed`.
pub fn generate_from_seed(route: &Route, seed: u64) -> Result<GeneratedInstruction> {
    generate(route, &mut ChaCha8Rng::seed_from_u64(seed))
}

fn check_route(route: &Route) -> Result<()> {
    if route.legs.is_empty() {
        return Err(EpisodesError::InvalidInput("route has no legs".into()));
    }
    let empty_landmark = route
        .legs
        .iter()
        .flat_map(|l| &l.landmarks_passed)
        .chain(match &route.stop {
            StopTarget::Object(lm) => Some(lm),
            _ => None,
        })
        .any(|lm| lm.category.trim().is_empty());
    if empty_landmark {
        return Err(EpisodesError::InvalidInput(
            "landmark with an empty category".into(),
        ));
    }
    Ok(())
}

/// A clause: lower-case text without final punctuation.
struct Clause {
    text: String,
    id: &'static str,
    /// Must begin a sentence ("once in the hall, turn left").
    leads: bool,
}

struct Draft {
    text: String,
    templates: Vec<String>,
}

struct Builder<'a, R: Rng + ?Sized> {
    route: &'a Route,
    rng: &'a mut R,
    /// 0 = only what must be said, 1 = every landmark and flourish.
    v: f64,
    clauses: Vec<Clause>,
    /// The name chosen for each leg's room, used for every mention of that leg.
    names: Vec<&'static str>,
}

fn side_word(side: Side) -> Option<&'static str> {
    match side {
        Side::Left => Some("left"),
        Side::Right => Some("right"),
        Side::Ahead => None,
    }
}

/// "in the kitchen", but "on the landing".
fn in_room(room: RoomType) -> &'static str {
    if room == RoomType::StairsLanding {
        "on"
    } else {
        "in"
    }
}

fn is_corridor(room: RoomType) -> bool {
    matches!(room, RoomType::Hallway | RoomType::EntranceHall)
}

impl<'a, R: Rng + ?Sized> Builder<'a, R> {
    fn new(route: &'a Route, rng: &'a mut R, v: f64) -> Self {
        Builder {
            route,
            rng,
            v,
            clauses: Vec::new(),
            names: Vec::new(),
        }
    }

    fn pick<T: Copy>(&mut self, xs: &[T]) -> T {
        xs[self.rng.random_range(0..xs.len())]
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng.random_bool(p.clamp(0.0, 1.0))
    }

    fn mv(&mut self) -> &'static str {
        self.pick(&MOVE)
    }

    fn room(&mut self, r: RoomType) -> &'static str {
        self.pick(room_names(r))
    }

    fn portal(&mut self, k: PortalKind) -> &'static str {
        self.pick(portal_names(k))
    }

    fn turn(&mut self, t: Turn) -> &'static str {
        let phrases = turn_phrases(t);
        if phrases.is_empty() {
            "go straight"
        } else {
            self.pick(phrases)
        }
    }

    /// "the large wooden table".
    fn landmark(&mut self, lm: &Landmark) -> String {
        let mut s = String::from("the ");
        for a in lm.attributes.iter().take(2) {
            if !a.trim().is_empty() && self.chance(0.1 + 0.6 * self.v) {
                s.push_str(a.trim());
                s.push(' ');
            }
        }
        s.push_str(&lm.category.trim().replace('_', " "));
        s
    }

    fn portal_phrase(&mut self, kind: PortalKind, attributes: &[String]) -> String {
        let mut s = String::from("the ");
        let mut described = false;
        for a in attributes.iter().take(2) {
            if !a.trim().is_empty() && self.chance(0.2 + 0.7 * self.v) {
                s.push_str(a.trim());
                s.push(' ');
                described = true;
            }
        }
        let name = self.portal(kind);
        // "the wooden door", not "the wooden open door".
        s.push_str(if described {
            portal_names(kind)[0]
        } else {
            name
        });
        s
    }

    fn push(&mut self, id: &'static str, text: String) {
        self.clauses.push(Clause {
            text,
            id,
            leads: false,
        });
    }

    fn push_lead(&mut self, id: &'static str, text: String) {
        self.clauses.push(Clause {
            text,
            id,
            leads: true,
        });
    }

    /// The landmarks of a leg to mention, at most two.
    fn chosen_landmarks(&mut self, leg: &'a RouteLeg) -> Vec<&'a Landmark> {
        let p = 0.9 * self.v;
        let mut out = Vec::new();
        for lm in &leg.landmarks_passed {
            if out.len() < 2 && self.chance(p) {
                out.push(lm);
            }
        }
        out
    }

    /// A clause passing landmarks, optionally naming the room.
    fn passing(&mut self, lms: &[&Landmark], leg: usize) {
        let room = self.route.legs[leg].room;
        let r = self.names[leg];
        match lms {
            [] => {}
            [a, b] => {
                let opposite = matches!(
                    (a.side, b.side),
                    (Side::Left, Side::Right) | (Side::Right, Side::Left)
                );
                let (na, nb) = (self.landmark(a), self.landmark(b));
                let m = self.mv();
                if opposite && self.chance(0.6) {
                    self.push("pass:between", format!("{m} between {na} and {nb}"));
                } else if self.chance(0.5) {
                    self.push("pass:two", format!("{m} past {na} and {nb}"));
                } else {
                    let m = self.pick(&["walk", "go"]);
                    self.push("pass:by_two", format!("{m} by {na} and {nb}"));
                }
            }
            [a, ..] => {
                let n = self.landmark(a);
                let m = self.mv();
                let side = side_word(a.side);
                let choice = self.rng.random_range(0..8);
                match (choice, side) {
                    (0, _) => self.push("pass:past", format!("{m} past {n}")),
                    (1, _) => {
                        let m = self.pick(&["walk", "go"]);
                        self.push("pass:by", format!("{m} by {n}"));
                    }
                    (2, _) => self.push("pass:pass", format!("pass {n}")),
                    (3, Some(s)) => self.push("pass:side", format!("{m} past {n} on your {s}")),
                    (4, Some(s)) => self.push("pass:keep", format!("keep {n} on your {s}")),
                    (3 | 4, None) => self.push("pass:toward", format!("{m} toward {n}")),
                    (5, _) if is_corridor(room) => {
                        self.push("pass:down_past", format!("{m} down the {r} past {n}"));
                    }
                    (5 | 6, _) => {
                        self.push("pass:through_past", format!("{m} through the {r} past {n}"));
                    }
                    _ => self.push("pass:continue", format!("continue past {n}")),
                }
            }
        }
    }

    fn start_leg(&mut self, leg: &'a RouteLeg, single: bool) -> bool {
        if leg.turn_on_entry != Turn::Straight {
            let t = self.turn(leg.turn_on_entry);
            self.push("turn:start", t.to_string());
        }
        let lms = self.chosen_landmarks(leg);
        let room = leg.room;
        let r = self.names[0];
        if single {
            let m = self.mv();
            if lms.is_empty() {
                match self.rng.random_range(0..4) {
                    0 => self.push("trav:across", format!("{m} across the {r}")),
                    1 => self.push("trav:through", format!("{m} through the {r}")),
                    2 if is_corridor(room) => self.push("trav:down", format!("{m} down the {r}")),
                    _ => self.push("trav:into", format!("{m} further into the {r}")),
                }
            } else {
                // Name the room first, then the landmarks.
                if self.chance(0.5) {
                    self.push("trav:across", format!("{m} across the {r}"));
                    self.passing(&lms, 0);
                } else {
                    let names: Vec<String> = lms.iter().map(|l| self.landmark(l)).collect();
                    let joined = names.join(" and ");
                    self.push(
                        "trav:through_past",
                        format!("{m} through the {r} past {joined}"),
                    );
                }
            }
            return true;
        }
        self.passing(&lms, 0);
        // Leave the start room now, or let the next leg's entry say "out of X into Y".
        if lms.is_empty() && leg.turn_on_entry == Turn::Straight && self.chance(0.4) {
            return false;
        }
        let m = self.mv();
        match self.rng.random_range(0..5) {
            0 => self.push("exit:walk_out", format!("{m} out of the {r}")),
            1 => self.push("exit:exit", format!("exit the {r}")),
            2 => self.push("exit:leave", format!("leave the {r}")),
            3 => self.push("exit:head_out", format!("head out of the {r}")),
            _ => self.push("exit:straight_out", format!("{m} straight out of the {r}")),
        }
        true
    }

    fn entry(&mut self, i: usize, leg: &RouteLeg, prev: RoomType, prev_said: bool) {
        let room = leg.room;
        let same = room == prev;
        let r = self.names[i];
        let rn = if same {
            let w = self.pick(&["next", "other"]);
            format!("{w} {r}")
        } else {
            r.to_string()
        };
        let kind = leg.entered_via.unwrap_or(PortalKind::Doorway);
        let p = self.portal(kind);
        let m = self.mv();
        let turn = leg.turn_on_entry;
        if !prev_said {
            let pr = self.names[i - 1];
            match self.rng.random_range(0..3) {
                0 => self.push(
                    "exit:out_into",
                    format!("{m} out of the {pr} into the {rn}"),
                ),
                1 => self.push(
                    "exit:leave_enter",
                    format!("leave the {pr} and enter the {rn}"),
                ),
                _ => self.push(
                    "exit:through_into",
                    format!("exit the {pr} through the {p} into the {rn}"),
                ),
            }
            if turn != Turn::Straight {
                let t = self.turn(turn);
                self.push("turn:after_entry", t.to_string());
            }
            return;
        }
        if turn == Turn::Straight {
            match self.rng.random_range(0..7) {
                0 => self.push(
                    "enter:through_into",
                    format!("{m} through the {p} into the {rn}"),
                ),
                1 => self.push("enter:enter", format!("enter the {rn}")),
                2 => self.push("enter:into", format!("{m} into the {rn}")),
                3 => self.push(
                    "enter:through_to",
                    format!("{m} through the {p} to the {rn}"),
                ),
                4 => self.push("enter:straight_into", format!("{m} straight into the {rn}")),
                5 => self.push("enter:continue", format!("continue into the {rn}")),
                _ => self.push("enter:step", format!("step through the {p} into the {rn}")),
            }
            return;
        }
        let t = self.turn(turn);
        let around = turn == Turn::Around;
        match self.rng.random_range(0..8) {
            0 if !around => self.push("turnin:into", format!("{t} into the {rn}")),
            1 if !around => self.push(
                "turnin:through",
                format!("{t} through the {p} into the {rn}"),
            ),
            2 if !around => {
                let inn = in_room(room);
                self.push("turnin:in_the", format!("{t} {inn} the {rn}"));
            }
            3 if !around => self.push(
                "turnin:at_portal",
                format!("{t} at the {p} and enter the {rn}"),
            ),
            4 => {
                let inn = in_room(room);
                self.push_lead("turnin:once", format!("once {inn} the {rn}, {t}"));
            }
            5 => self.push_lead("turnin:once_you", format!("once you enter the {rn}, {t}")),
            6 => self.push("turnin:enter_and", format!("enter the {rn} and {t}")),
            _ => self.push(
                "turnin:through_and",
                format!("{m} through the {p} into the {rn} and {t}"),
            ),
        }
    }

    fn traverse(&mut self, i: usize, leg: &'a RouteLeg) {
        let lms = self.chosen_landmarks(leg);
        if !lms.is_empty() {
            self.passing(&lms, i);
            return;
        }
        if is_corridor(leg.room) && leg.length_m > 5.0 && self.chance(0.1 + 0.7 * self.v) {
            let r = self.names[i];
            let m = self.mv();
            match self.rng.random_range(0..3) {
                0 => self.push("trav:all_the_way", format!("{m} all the way down the {r}")),
                1 => self.push("trav:end", format!("{m} to the end of the {r}")),
                _ => self.push("trav:down", format!("{m} down the {r}")),
            }
        } else if self.chance(0.3 * self.v) {
            let m = self.mv();
            let w = self.pick(&["straight ahead", "forward", "straight"]);
            self.push("trav:forward", format!("{m} {w}"));
        }
    }

    fn stop(&mut self, last_room: RoomType) {
        let stop = &self.route.stop;
        match stop {
            StopTarget::Object(lm) => {
                let n = self.landmark(lm);
                let m = self.mv();
                match self.rng.random_range(0..11) {
                    0 => self.push("stop:at", format!("stop at {n}")),
                    1 => self.push("stop:wait_by", format!("wait by {n}")),
                    2 => self.push("stop:next_to", format!("stop next to {n}")),
                    3 => self.push("stop:in_front", format!("stop in front of {n}")),
                    4 => self.push("stop:when_reach", format!("stop when you reach {n}")),
                    5 => self.push("stop:wait_near", format!("wait near {n}")),
                    6 => self.push("stop:once_get", format!("stop once you get to {n}")),
                    7 => self.push("stop:beside", format!("stop beside {n}")),
                    8 => self.push("stop:walk_to", format!("{m} to {n} and stop")),
                    9 => self.push("stop:by", format!("stop by {n}")),
                    _ => self.push("stop:wait_next_to", format!("wait next to {n}")),
                }
            }
            StopTarget::Room(room) => {
                let room = *room;
                let r = if room == last_room {
                    self.names.last().copied().unwrap_or(room_names(room)[0])
                } else {
                    self.room(room)
                };
                let inn = in_room(room);
                if room == last_room {
                    match self.rng.random_range(0..4) {
                        0 => self.push("stop:room_once", format!("stop once you enter the {r}")),
                        1 => self.push("stop:room_wait_in", format!("wait {inn} the {r}")),
                        2 => self.push("stop:room_inside", format!("stop just inside the {r}")),
                        _ => self.push("stop:room_in", format!("stop {inn} the {r}")),
                    }
                } else {
                    match self.rng.random_range(0..3) {
                        0 => self.push(
                            "stop:room_entrance",
                            format!("stop at the entrance to the {r}"),
                        ),
                        1 => self.push(
                            "stop:room_before",
                            format!("stop just before you enter the {r}"),
                        ),
                        _ => self.push(
                            "stop:room_doorway",
                            format!("wait in the doorway of the {r}"),
                        ),
                    }
                }
            }
            StopTarget::Portal { kind, attributes } => {
                let n = self.portal_phrase(*kind, attributes);
                match self.rng.random_range(0..4) {
                    0 if *kind == PortalKind::Door => {
                        self.push("stop:portal_by", format!("stop by {n}"));
                    }
                    0 => self.push("stop:portal_in", format!("stop in {n}")),
                    1 => self.push("stop:portal_at", format!("wait at {n}")),
                    2 => self.push("stop:portal_front", format!("stop in front of {n}")),
                    _ => self.push("stop:portal_reach", format!("stop when you reach {n}")),
                }
            }
        }
        if self.chance(0.2 * self.v)
            && let Some(last) = self.clauses.last_mut()
            && last.text.starts_with("stop ")
        {
            last.text.push_str(" and wait there");
        }
    }

    fn build(mut self) -> Draft {
        let legs = &self.route.legs;
        self.names = legs.iter().map(|l| self.room(l.room)).collect();
        let single = legs.len() == 1;
        let mut prev_said = true;
        for (i, leg) in legs.iter().enumerate() {
            if i == 0 {
                prev_said = self.start_leg(leg, single);
            } else {
                self.entry(i, leg, legs[i - 1].room, prev_said);
                prev_said = true;
                self.traverse(i, leg);
            }
        }
        let last_room = legs.last().map_or(RoomType::Hallway, |l| l.room);
        self.stop(last_room);
        self.assemble()
    }

    fn assemble(mut self) -> Draft {
        let clauses = std::mem::take(&mut self.clauses);
        let mut groups: Vec<Vec<Clause>> = Vec::new();
        let mut cap = 2;
        for c in clauses {
            let start_new = match groups.last() {
                None => true,
                Some(g) => c.leads || g.len() >= cap || self.chance(0.35),
            };
            if start_new {
                cap = if self.chance(0.25) { 3 } else { 2 };
                groups.push(vec![c]);
            } else if let Some(g) = groups.last_mut() {
                g.push(c);
            }
        }
        let mut sentences = Vec::new();
        let mut templates = Vec::new();
        for (k, g) in groups.iter().enumerate() {
            let mut text = String::new();
            let mut sig = String::new();
            if k > 0 && !g[0].leads && self.chance(0.15 + 0.15 * self.v) {
                let (o, id) = self.pick(&[
                    ("then ", "then"),
                    ("next, ", "next"),
                    ("after that, ", "after"),
                ]);
                text.push_str(o);
                sig.push_str(id);
                sig.push('+');
            }
            for (j, c) in g.iter().enumerate() {
                if j > 0 {
                    let last = j + 1 == g.len();
                    let (joiner, id) = if last {
                        self.pick(&[
                            (" and ", "and"),
                            (" and ", "and"),
                            (", then ", "then"),
                            (" and then ", "andthen"),
                            (", and ", "and"),
                        ])
                    } else {
                        (", ", "comma")
                    };
                    text.push_str(joiner);
                    sig.push('+');
                    sig.push_str(id);
                    sig.push('+');
                }
                text.push_str(&c.text);
                sig.push_str(c.id);
            }
            // One walks onto a landing, not into it.
            for w in ["landing", "stair landing", "next landing", "other landing"] {
                text = text.replace(&format!("into the {w}"), &format!("onto the {w}"));
            }
            sentences.push(capitalise(&text) + ".");
            templates.push(sig);
        }
        Draft {
            text: sentences.join(" "),
            templates,
        }
    }
}

fn capitalise(s: &str) -> String {
    let mut chars = s.chars();
    match chars.next() {
        Some(f) => f.to_uppercase().chain(chars).collect(),
        None => String::new(),
    }
}
