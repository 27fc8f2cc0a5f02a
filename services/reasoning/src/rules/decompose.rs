//! Rule-based decomposition of English R2R-style instructions into typed sub-goals.
//!
//! The pipeline is deliberately simple and inspectable:
//!
//! 1. tokenise, lowercase, and fix the handful of typos the real data has
//!    ("passed" for "past", "bed room", "int he", ...);
//! 2. split into sentences at `.`, `!`, `?`, `;`;
//! 3. split sentences into clauses at commas, "and", "then" and purpose "to" when
//!    the next word starts a new action (a motion verb, or a motion preposition
//!    after a comma: "go through the den, through the dining room");
//! 4. per clause, find the direction words, the noun phrases (with the relation that
//!    introduced them), pick the clause's target and derive the completion type;
//! 5. fold bare "stop"/"wait there" clauses into the sub-goal before them, and mark
//!    the last sub-goal terminal.
//!
//! Every clause is traced with what became of it, so that coverage can be measured.

use crate::error::ReasoningError;
use navi_domain::{CompletionType, Direction, SubGoal};

/// Longest instruction accepted, in characters (the real ones are under 300).
pub const MAX_INSTRUCTION_CHARS: usize = 4000;
/// Most sub-goals one instruction may produce.
pub const MAX_SUB_GOALS: usize = 32;

/// What became of one clause.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClauseOutcome {
    /// It produced the sub-goal with this index.
    SubGoal(u32),
    /// A bare stop ("and wait there") folded into the sub-goal with this index.
    StopFolded(u32),
    /// Nothing actionable was found.
    Dropped,
}

/// One clause of the instruction and its outcome.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClauseTrace {
    pub text: String,
    pub outcome: ClauseOutcome,
}

/// A decomposition with its trace: sentences, each a list of clauses.
#[derive(Debug, Clone, PartialEq)]
pub struct Decomposition {
    pub sub_goals: Vec<SubGoal>,
    pub sentences: Vec<Vec<ClauseTrace>>,
    /// True when nothing was parsed and the whole instruction became one sub-goal.
    pub fallback: bool,
}

/// Decomposes `instruction` into ordered sub-goals (the last one terminal).
pub fn decompose(instruction: &str) -> Result<Vec<SubGoal>, ReasoningError> {
    Ok(decompose_traced(instruction)?.sub_goals)
}

/// Like [`decompose`], with the per-clause trace.
pub fn decompose_traced(instruction: &str) -> Result<Decomposition, ReasoningError> {
    let trimmed = instruction.trim();
    if trimmed.is_empty() {
        return Err(ReasoningError::invalid("instruction", "is empty"));
    }
    if trimmed.chars().count() > MAX_INSTRUCTION_CHARS {
        return Err(ReasoningError::invalid(
            "instruction",
            format!("is longer than {MAX_INSTRUCTION_CHARS} characters"),
        ));
    }
    let tokens = fix_typos(tokenize(trimmed));
    let sentences = split_sentences(&tokens);
    let mut goals: Vec<Draft> = Vec::new();
    let mut traces: Vec<Vec<ClauseTrace>> = Vec::new();
    let n_sentences = sentences.len();
    for (si, sentence) in sentences.iter().enumerate() {
        let mut trace = Vec::new();
        for clause in split_clauses(sentence) {
            let text = clause_text(clause);
            if text.is_empty() {
                continue;
            }
            let outcome = match analyse(clause, si + 1 == n_sentences) {
                Analysis::Goal(d) => {
                    goals.push(*d);
                    ClauseOutcome::SubGoal((goals.len() - 1) as u32)
                }
                Analysis::RoomThenTurn(room, turn) => {
                    goals.push(*room);
                    goals.push(*turn);
                    ClauseOutcome::SubGoal((goals.len() - 2) as u32)
                }
                Analysis::BareStop => match goals.last_mut() {
                    Some(prev) => {
                        prev.stop = true;
                        ClauseOutcome::StopFolded((goals.len() - 1) as u32)
                    }
                    None => ClauseOutcome::Dropped,
                },
                Analysis::Nothing => ClauseOutcome::Dropped,
            };
            trace.push(ClauseTrace { text, outcome });
        }
        traces.push(trace);
    }
    if goals.len() > MAX_SUB_GOALS {
        return Err(ReasoningError::invalid(
            "instruction",
            format!("yields more than {MAX_SUB_GOALS} sub-goals"),
        ));
    }
    let fallback = goals.is_empty();
    if fallback {
        goals.push(Draft {
            text: trimmed.to_string(),
            completion: CompletionType::DirectionFollow,
            entities: Vec::new(),
            direction: Direction::Forward,
            relation: String::new(),
            ordinal: None,
            visual_query: String::new(),
            stop: true,
        });
    }
    let last = goals.len() - 1;
    let sub_goals = goals
        .into_iter()
        .enumerate()
        .map(|(i, d)| d.finish(i as u32, i == last))
        .collect();
    Ok(Decomposition {
        sub_goals,
        sentences: traces,
        fallback,
    })
}

// ---------------------------------------------------------------- tokens

#[derive(Debug, Clone, PartialEq, Eq)]
enum Tok {
    Word { raw: String, low: String },
    Punct(char),
}

impl Tok {
    fn word(raw: &str) -> Tok {
        Tok::Word {
            raw: raw.to_string(),
            low: raw.to_lowercase(),
        }
    }
    fn low(&self) -> &str {
        match self {
            Tok::Word { low, .. } => low,
            Tok::Punct(_) => "",
        }
    }
}

fn tokenize(text: &str) -> Vec<Tok> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let flush = |cur: &mut String, out: &mut Vec<Tok>| {
        if !cur.is_empty() {
            out.push(Tok::word(cur));
            cur.clear();
        }
    };
    for c in text.chars() {
        if c.is_alphanumeric() || c == '\'' || c == '-' {
            cur.push(c);
        } else {
            flush(&mut cur, &mut out);
            if matches!(c, '.' | ',' | ';' | '!' | '?' | ':') {
                out.push(Tok::Punct(c));
            }
        }
    }
    flush(&mut cur, &mut out);
    out
}

/// Typos and split compounds of the real R2R data.
fn fix_typos(tokens: Vec<Tok>) -> Vec<Tok> {
    const PAIRS: [(&str, &str, &str); 8] = [
        ("bed", "room", "bedroom"),
        ("bath", "room", "bathroom"),
        ("door", "way", "doorway"),
        ("entry", "way", "entryway"),
        ("entrance", "way", "entrance"),
        ("stair", "well", "stairwell"),
        ("dining", "to", "dining room"),
        ("you", "left", "your left"),
    ];
    let mut out: Vec<Tok> = Vec::with_capacity(tokens.len());
    let mut i = 0;
    while i < tokens.len() {
        let a = tokens[i].low();
        let b = tokens.get(i + 1).map(Tok::low).unwrap_or("");
        if a == "int" && b == "he" {
            out.push(Tok::word("in"));
            out.push(Tok::word("the"));
            i += 2;
            continue;
        }
        if let Some((_, _, joined)) = PAIRS.iter().find(|(x, y, _)| *x == a && *y == b) {
            for w in joined.split(' ') {
                out.push(Tok::word(w));
            }
            i += 2;
            continue;
        }
        let single = match a {
            "passed" => Some("past"),
            "wlk" => Some("walk"),
            "strait" => Some("straight"),
            "dinning" => Some("dining"),
            "thru" => Some("through"),
            "upstairs" => Some("upstairs"),
            _ => None,
        };
        match single {
            Some(w) => out.push(Tok::word(w)),
            None => out.push(tokens[i].clone()),
        }
        i += 1;
    }
    out
}

fn split_sentences(tokens: &[Tok]) -> Vec<&[Tok]> {
    tokens
        .split(|t| matches!(t, Tok::Punct('.' | '!' | '?' | ';')))
        .filter(|s| s.iter().any(|t| matches!(t, Tok::Word { .. })))
        .collect()
}

fn clause_text(clause: &[Tok]) -> String {
    let mut s = String::new();
    for t in clause {
        match t {
            Tok::Word { raw, .. } => {
                if !s.is_empty() {
                    s.push(' ');
                }
                s.push_str(raw);
            }
            Tok::Punct(c) => s.push(*c),
        }
    }
    s.trim_matches(|c: char| c == ',' || c.is_whitespace())
        .to_string()
}

// ---------------------------------------------------------------- vocabulary

const MOTION_VERBS: [&str; 34] = [
    "walk", "go", "turn", "take", "make", "head", "move", "proceed", "continue", "keep", "follow",
    "exit", "leave", "enter", "stop", "wait", "stand", "pass", "cross", "climb", "descend",
    "ascend", "face", "travel", "veer", "bear", "step", "approach", "get", "come", "stay", "halt",
    "navigate", "use",
];
const ING_VERBS: [&str; 14] = [
    "walking",
    "going",
    "heading",
    "entering",
    "exiting",
    "leaving",
    "turning",
    "following",
    "taking",
    "passing",
    "moving",
    "making",
    "continuing",
    "climbing",
];
/// Verbs that start a new clause even without a conjunction ("go through the door
/// straight across the hall walk straight through the kitchen").
const RUN_ON_VERBS: [&str; 9] = [
    "walk", "go", "turn", "stop", "stand", "wait", "enter", "exit", "leave",
];
/// Verbs that are also nouns inside a phrase ("the animal head").
const NOUN_VERBS: [&str; 5] = ["head", "bear", "step", "face", "turn"];
const STOP_VERBS: [&str; 5] = ["stop", "wait", "stand", "halt", "stay"];
const MOTION_PREPS: [&str; 11] = [
    "through", "into", "past", "to", "towards", "toward", "out", "down", "up", "along", "across",
];
const DETERMINERS: [&str; 18] = [
    "the", "a", "an", "this", "that", "these", "those", "some", "another", "your", "its", "other",
    "each", "any", "his", "her", "their", "my",
];
const ROOM_HEADS: [&str; 33] = [
    "room", "bedroom", "bathroom", "kitchen", "hallway", "hall", "corridor", "closet", "den",
    "foyer", "office", "study", "library", "laundry", "gym", "sauna", "lounge", "washroom",
    "pantry", "garage", "patio", "porch", "balcony", "landing", "entryway", "lobby", "nursery",
    "area", "level", "loft", "attic", "basement", "walkway",
];
const PORTAL_HEADS: [&str; 11] = [
    "door",
    "doors",
    "doorway",
    "doorways",
    "archway",
    "arch",
    "entrance",
    "exit",
    "opening",
    "gate",
    "threshold",
];
const STAIR_HEADS: [&str; 6] = [
    "stairs",
    "staircase",
    "stairway",
    "steps",
    "stairwell",
    "stair",
];
/// Heads that name a part of something ("the end of the hall"): the thing is the
/// entity, the part goes into the relation.
const PART_HEADS: [&str; 17] = [
    "end", "corner", "edge", "top", "bottom", "side", "front", "back", "middle", "foot", "base",
    "set", "flight", "pair", "rest", "center", "centre",
];
/// Heads that are never a target on their own.
const NON_ENTITIES: [&str; 14] = [
    "left", "right", "way", "floor", "wall", "walls", "ground", "ceiling", "place", "spot", "one",
    "there", "here", "level",
];
/// Words that end a noun phrase (besides prepositions and verbs).
const NP_STOPS: [&str; 50] = [
    "keeping",
    "leading",
    "says",
    "placed",
    "which",
    "whose",
    "and",
    "or",
    "but",
    "then",
    "so",
    "you",
    "it",
    "there",
    "which",
    "that",
    "who",
    "where",
    "when",
    "once",
    "until",
    "while",
    "as",
    "if",
    "straight",
    "forward",
    "ahead",
    "again",
    "directly",
    "immediately",
    "all",
    "here",
    "more",
    "just",
    "slightly",
    "around",
    "away",
    "back",
    "inside",
    "outside",
    "about",
    "also",
    "too",
    "is",
    "are",
    "will",
    "be",
    "see",
    "reach",
    "get",
];

fn is_verb(w: &str) -> bool {
    MOTION_VERBS.contains(&w) || ING_VERBS.contains(&w)
}

/// Multi-word relations, longest first.
const MULTI_RELATIONS: [&[&str]; 15] = [
    &["outside", "of"],
    &["to", "the", "left", "of"],
    &["to", "the", "right", "of"],
    &["on", "the", "left", "of"],
    &["on", "the", "right", "of"],
    &["in", "front", "of"],
    &["on", "top", "of"],
    &["in", "between"],
    &["next", "to"],
    &["out", "of"],
    &["close", "to"],
    &["left", "of"],
    &["right", "of"],
    &["adjacent", "to"],
    &["up", "to"],
];
const SINGLE_RELATIONS: [&str; 31] = [
    "past",
    "by",
    "near",
    "beside",
    "behind",
    "around",
    "through",
    "into",
    "to",
    "towards",
    "toward",
    "at",
    "in",
    "on",
    "along",
    "alongside",
    "across",
    "under",
    "over",
    "between",
    "before",
    "after",
    "from",
    "of",
    "with",
    "up",
    "down",
    "onto",
    "inside",
    "out",
    "opposite",
];

/// The relation a direct object gets from its verb ("exit the kitchen" = out of).
fn verb_relation(w: &str) -> Option<&'static str> {
    Some(match w {
        "exit" | "leave" | "exiting" | "leaving" => "out of",
        "enter" | "entering" => "into",
        "take" | "taking" | "use" => "through",
        "follow" | "following" => "along",
        "face" | "facing" => "facing",
        "pass" | "passing" => "past",
        "cross" => "across",
        "approach" | "reach" => "to",
        "see" => "until",
        "climb" | "climbing" | "ascend" => "up",
        "descend" => "down",
        "stop" | "wait" | "stand" | "halt" | "be" => "at",
        "get" => "to",
        _ => return None,
    })
}

fn ordinal_of(w: &str) -> Option<u32> {
    Some(match w {
        "first" | "1st" => 1,
        "second" | "2nd" => 2,
        "third" | "3rd" => 3,
        "fourth" | "4th" => 4,
        "fifth" | "5th" => 5,
        _ => return None,
    })
}

fn starts_relation(words: &[&str], i: usize) -> Option<(String, usize)> {
    for rel in MULTI_RELATIONS {
        if words.len() >= i + rel.len() && words[i..i + rel.len()] == *rel {
            return Some((rel.join(" "), rel.len()));
        }
    }
    let w = words[i];
    SINGLE_RELATIONS.contains(&w).then(|| (w.to_string(), 1))
}

// ---------------------------------------------------------------- clauses

fn split_clauses(sentence: &[Tok]) -> Vec<&[Tok]> {
    let mut clauses = Vec::new();
    let mut start = 0;
    let mut i = 0;
    let word_at = |j: usize| sentence.get(j).map(Tok::low).unwrap_or("");
    while i < sentence.len() {
        let t = &sentence[i];
        let mut cut: Option<(usize, usize)> = None; // (end of clause, start of next)
        match t {
            Tok::Punct(',') | Tok::Punct(':') => {
                // skip joiners after the comma
                let mut j = i + 1;
                while matches!(word_at(j), "and" | "then") {
                    j += 1;
                }
                let next = word_at(j);
                if is_verb(next) || MOTION_PREPS.contains(&next) || next == "once" {
                    cut = Some((i, j));
                }
            }
            Tok::Word { low, .. } if low == "and" || low == "then" => {
                let mut j = i + 1;
                while matches!(word_at(j), "and" | "then") {
                    j += 1;
                }
                let next = word_at(j);
                let prev = if i > 0 { word_at(i - 1) } else { "" };
                let new_action = is_verb(next) && !ING_VERBS.contains(&next);
                let elided_motion = low == "and" && matches!(next, "into" | "through" | "out");
                let then_turn =
                    low == "then" && !matches!(prev, "will" | "you") && DETERMINERS.contains(&next);
                if new_action || elided_motion || then_turn {
                    cut = Some((i, j));
                }
            }
            Tok::Word { low, .. } if low == "to" => {
                let next = word_at(i + 1);
                let prev = if i > 0 { word_at(i - 1) } else { "" };
                if is_verb(next)
                    && !ING_VERBS.contains(&next)
                    && matches!(prev, "left" | "right" | "around" | "again" | "more")
                {
                    cut = Some((i, i + 1));
                }
            }
            Tok::Word { low, .. } if RUN_ON_VERBS.contains(&low.as_str()) && i > start + 1 => {
                let prev = word_at(i - 1);
                let next = word_at(i + 1);
                let prev_is_noun = !SINGLE_RELATIONS.contains(&prev)
                    && !DETERMINERS.contains(&prev)
                    && !is_verb(prev)
                    && !NP_STOPS.contains(&prev)
                    && !matches!(prev, "to" | "and" | "then" | "not" | "will" | "can't");
                let next_starts =
                    matches!(next, "left" | "right" | "straight" | "forward" | "around")
                        || DETERMINERS.contains(&next)
                        || SINGLE_RELATIONS.contains(&next);
                let verb_before = sentence[start..i].iter().any(|t| is_verb(t.low()));
                if prev_is_noun && next_starts && verb_before {
                    cut = Some((i, i));
                }
            }
            Tok::Word { low, .. } if ING_VERBS.contains(&low.as_str()) && i > start => {
                let prev = word_at(i - 1);
                let prev_is_noun = !SINGLE_RELATIONS.contains(&prev)
                    && !is_verb(prev)
                    && !matches!(
                        prev,
                        "and" | "then" | "keep" | "keeping" | "before" | "after"
                    );
                let after_stop = sentence[start..i]
                    .iter()
                    .any(|t| STOP_VERBS.contains(&t.low()));
                if prev_is_noun && !after_stop {
                    cut = Some((i, i));
                }
            }
            _ => {}
        }
        if let Some((end, next)) = cut {
            if end > start {
                clauses.push(&sentence[start..end]);
            }
            start = next;
            i = next.max(i + 1);
        } else {
            i += 1;
        }
    }
    if start < sentence.len() {
        clauses.push(&sentence[start..]);
    }
    clauses
        .into_iter()
        .map(trim_joiners)
        .filter(|c| c.iter().any(|t| matches!(t, Tok::Word { .. })))
        .collect()
}

/// Drops joiners and commas left at either end of a clause.
fn trim_joiners(mut c: &[Tok]) -> &[Tok] {
    let joiner = |t: &Tok| matches!(t, Tok::Punct(_)) || matches!(t.low(), "and" | "then");
    while c.first().is_some_and(joiner) {
        c = &c[1..];
    }
    while c.last().is_some_and(joiner) {
        c = &c[..c.len() - 1];
    }
    c
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Room,
    Portal,
    Stairs,
    Object,
}

#[derive(Debug, Clone)]
struct Np {
    text: String,
    kind: Kind,
    relation: String,
    ordinal: Option<u32>,
    /// Index of the first word of the phrase within the clause.
    at: usize,
}

fn kind_of(words: &[&str]) -> Kind {
    let head = words.last().copied().unwrap_or("");
    // "storeroom", "playroom", "mudroom": an English compound in -room is a room
    // (three letters or more before it: not "broom", "groom").
    let compound_room = head.len() >= 7 && head.ends_with("room");
    if words.ends_with(&["entrance", "hall"]) || ROOM_HEADS.contains(&head) || compound_room {
        Kind::Room
    } else if PORTAL_HEADS.contains(&head) {
        Kind::Portal
    } else if STAIR_HEADS.contains(&head) {
        Kind::Stairs
    } else {
        Kind::Object
    }
}

/// Noun phrases of a clause, each with the relation that introduced it.
fn noun_phrases(words: &[&str]) -> (Vec<Np>, Option<u32>) {
    let mut nps: Vec<Np> = Vec::new();
    let mut loose_ordinal = None;
    let mut i = 0;
    let mut pending: Option<String> = None;
    while i < words.len() {
        let w = words[i];
        if let Some(o) = ordinal_of(w) {
            loose_ordinal.get_or_insert(o);
        }
        if let Some((rel, n)) = starts_relation(words, i) {
            pending = Some(match pending.take() {
                // "walk out through the door": the last relation wins
                Some(_) | None => rel,
            });
            i += n;
            continue;
        }
        if let Some(rel) = verb_relation(w) {
            // a verb followed by a determiner or a noun takes a direct object
            let next = words.get(i + 1).copied().unwrap_or("");
            if !next.is_empty() && starts_relation(words, i + 1).is_none() && !is_stop(next) {
                pending = Some(rel.to_string());
            }
            i += 1;
            continue;
        }
        let Some(rel) = pending.take() else {
            i += 1;
            continue;
        };
        // parse a noun phrase at i
        let mut j = i;
        let mut ordinal = None;
        while j < words.len() && (DETERMINERS.contains(&words[j]) || words[j] == "next") {
            j += 1;
        }
        if let Some(o) = words.get(j).and_then(|w| ordinal_of(w)) {
            ordinal = Some(o);
            j += 1;
        }
        let np_start = j;
        let mut body: Vec<&str> = Vec::new();
        while j < words.len() && body.len() < 4 {
            let w = words[j];
            let modifier_side = body.is_empty()
                && matches!(w, "left" | "right" | "leftmost" | "rightmost")
                && words.get(j + 1).is_some_and(|n| {
                    !is_stop(n)
                        && !DETERMINERS.contains(n)
                        && starts_relation(words, j + 1).is_none()
                });
            let noun_verb = !body.is_empty() && NOUN_VERBS.contains(&w);
            if !modifier_side
                && !noun_verb
                && (is_stop(w) || (starts_relation(words, j).is_some() && !body.is_empty()))
            {
                break;
            }
            if !modifier_side && starts_relation(words, j).is_some() {
                break;
            }
            body.push(w);
            j += 1;
        }
        if body.is_empty() {
            i = j.max(i + 1);
            continue;
        }
        let head = body.last().copied().unwrap_or("");
        // "the end of the hall": keep the hall, fold the part into the relation
        if PART_HEADS.contains(&head) && matches!(words.get(j).copied(), Some("of" | "to")) {
            let part = body.join(" ");
            pending = Some(if rel == "of" {
                format!("{part} of")
            } else {
                format!("{rel} the {part} of")
            });
            i = j + 1;
            continue;
        }
        if head == "entrance" && matches!(words.get(j).copied(), Some("of" | "to")) {
            // "the entrance to the dining room" is a portal of that room
            let mut k = j + 1;
            while k < words.len() && DETERMINERS.contains(&words[k]) {
                k += 1;
            }
            let mut room: Vec<&str> = Vec::new();
            while k < words.len() && room.len() < 3 && !is_stop(words[k]) {
                if starts_relation(words, k).is_some() {
                    break;
                }
                room.push(words[k]);
                k += 1;
            }
            if !room.is_empty() {
                nps.push(Np {
                    text: format!("{} entrance", room.join(" ")),
                    kind: Kind::Portal,
                    relation: rel,
                    ordinal,
                    at: np_start,
                });
                i = k;
                continue;
            }
        }
        let bare_part = PART_HEADS.contains(&head);
        let generic_area = head == "area" && body.len() == 1;
        if !(NON_ENTITIES.contains(&head) || bare_part || generic_area) {
            nps.push(Np {
                text: body.join(" "),
                kind: kind_of(&body),
                relation: rel.clone(),
                ordinal,
                at: np_start,
            });
        }
        // "past the counters and stove": the relation carries over a plain "and"
        if words.get(j) == Some(&"and") {
            let after = words.get(j + 1).copied().unwrap_or("");
            if !after.is_empty() && !is_verb(after) && starts_relation(words, j + 1).is_none() {
                pending = Some(rel);
                i = j + 1;
                continue;
            }
        }
        i = j.max(i + 1);
    }
    (nps, loose_ordinal)
}

fn is_stop(w: &str) -> bool {
    NP_STOPS.contains(&w) || is_verb(w) || w.is_empty()
}

fn side_of(words: &[&str], i: usize) -> Option<bool> {
    // true = left
    match words[i] {
        "left" | "leftmost" => Some(true),
        "right" | "rightmost" => Some(false),
        _ => None,
    }
}

fn direction_of(words: &[&str]) -> Direction {
    let turnish = |w: &str| {
        matches!(
            w,
            "turn"
                | "a"
                | "the"
                | "your"
                | "to"
                | "slight"
                | "slightly"
                | "hard"
                | "sharp"
                | "go"
                | "veer"
                | "bear"
                | "make"
                | "take"
                | "and"
                | "immediately"
                | "on"
                | "walk"
                | "head"
                | "turning"
                | "keep"
                | "first"
                | "second"
                | "third"
                | "next"
                | "another"
                | "last"
        )
    };
    for i in 0..words.len() {
        if words[i] == "turn" && matches!(words.get(i + 1).copied(), Some("around" | "all")) {
            if words.get(i + 1) == Some(&"all") && words.get(i + 3) != Some(&"around") {
                continue;
            }
            return Direction::Back;
        }
        if let Some(left) = side_of(words, i) {
            let prev = if i > 0 { words[i - 1] } else { "" };
            let next = words.get(i + 1).copied().unwrap_or("");
            let adverb = words[i] == "right"
                && !turnish(prev)
                && matches!(
                    next,
                    "next"
                        | "inside"
                        | "at"
                        | "there"
                        | "here"
                        | "outside"
                        | "in"
                        | "by"
                        | "before"
                        | "after"
                        | "behind"
                        | "beside"
                        | "near"
                );
            if adverb {
                continue;
            }
            let slight = words[i.saturating_sub(2)..i]
                .iter()
                .any(|w| matches!(*w, "slight" | "slightly" | "veer" | "bear"));
            return match (left, slight) {
                (true, false) => Direction::Left,
                (false, false) => Direction::Right,
                (true, true) => Direction::SlightLeft,
                (false, true) => Direction::SlightRight,
            };
        }
    }
    let stairs = words
        .iter()
        .any(|w| STAIR_HEADS.contains(w) || *w == "flight");
    for (i, w) in words.iter().enumerate() {
        match *w {
            "upstairs" => return Direction::Up,
            "downstairs" => return Direction::Down,
            "up" if stairs || words.get(i + 1) == Some(&"stairs") => return Direction::Up,
            "down" if stairs => return Direction::Down,
            _ => {}
        }
    }
    if words
        .iter()
        .any(|w| matches!(*w, "straight" | "forward" | "ahead"))
    {
        return Direction::Forward;
    }
    if words.contains(&"back") && words.iter().any(|w| matches!(*w, "go" | "walk")) {
        return Direction::Back;
    }
    Direction::None
}

/// A sub-goal before indices and the terminal flag are known.
#[derive(Debug, Clone)]
struct Draft {
    text: String,
    completion: CompletionType,
    entities: Vec<String>,
    direction: Direction,
    relation: String,
    ordinal: Option<u32>,
    visual_query: String,
    /// The instruction says to stop here.
    stop: bool,
}

impl Draft {
    fn finish(mut self, index: u32, terminal: bool) -> SubGoal {
        use CompletionType as C;
        let arrival = !matches!(
            self.relation.as_str(),
            "past" | "through" | "along" | "across" | "down" | "alongside" | "around" | "out of"
        );
        if terminal && (self.stop || arrival) {
            self.completion = match self.completion {
                C::ObjectReach => C::ObjectStop,
                C::PortalTraverse if self.stop || self.relation != "through" => C::PortalStop,
                other => other,
            };
        } else if !terminal {
            self.completion = match self.completion {
                C::ObjectStop => C::ObjectReach,
                C::PortalStop => C::PortalTraverse,
                other => other,
            };
        }
        SubGoal {
            index,
            text: self.text,
            completion: self.completion,
            entities: self.entities,
            direction: self.direction,
            relation: self.relation,
            ordinal: self.ordinal,
            visual_query: self.visual_query,
            terminal,
        }
    }
}

enum Analysis {
    Goal(Box<Draft>),
    /// "turn left in the library": be in the room, then turn there (two sub-goals,
    /// the room first; the turn steers whatever comes after it).
    RoomThenTurn(Box<Draft>, Box<Draft>),
    BareStop,
    Nothing,
}

const DESTINATION: [&str; 9] = [
    "into", "to", "towards", "toward", "onto", "inside", "until", "up to", "facing",
];
const PASSING: [&str; 14] = [
    "through",
    "past",
    "by",
    "along",
    "alongside",
    "across",
    "down",
    "up",
    "between",
    "in between",
    "around",
    "behind",
    "beside",
    "near",
];

fn analyse(clause: &[Tok], last_sentence: bool) -> Analysis {
    use CompletionType as C;
    let text = clause_text(clause);
    let words: Vec<&str> = clause
        .iter()
        .filter_map(|t| match t {
            Tok::Word { low, .. } => Some(low.as_str()),
            Tok::Punct(_) => None,
        })
        .collect();
    if words.is_empty() {
        return Analysis::Nothing;
    }
    let stop_at = words.iter().position(|w| STOP_VERBS.contains(w));
    let has_verb = words.iter().any(|w| is_verb(w)) || words.contains(&"upstairs");
    let motion_start = MOTION_PREPS.contains(&words[0]) || words[0] == "once";
    let direction = direction_of(&words);
    let (nps, loose_ordinal) = noun_phrases(&words);
    let descriptive = !has_verb && !motion_start;

    let target: Option<&Np> = if let Some(s) = stop_at {
        nps.iter().find(|n| n.at > s)
    } else if descriptive {
        nps.last()
    } else {
        let exit = nps
            .iter()
            .find(|n| n.relation == "out of" || n.relation == "out");
        let dest = nps
            .iter()
            .find(|n| DESTINATION.contains(&n.relation.as_str()));
        match (exit, dest) {
            (Some(x), Some(d)) if d.at > x.at && d.kind == Kind::Room => Some(d),
            (Some(x), _) => Some(x),
            (None, Some(d)) => Some(d),
            (None, None) => nps
                .iter()
                .find(|n| PASSING.contains(&n.relation.as_str()))
                .or(nps.first()),
        }
    };

    if stop_at.is_some() && target.is_none() {
        return Analysis::BareStop;
    }
    if descriptive {
        // "You will then be in a gym": a room the route reaches; "you are right next
        // to the washroom" at the end: where to stop. Anything else is commentary.
        let will = words.contains(&"will");
        let stopish = target.is_some_and(|t| {
            matches!(
                t.relation.as_str(),
                "next to" | "at" | "by" | "near" | "in front of" | "beside"
            )
        });
        let turn_only = target.is_none()
            && matches!(
                direction,
                Direction::Left | Direction::Right | Direction::SlightLeft | Direction::SlightRight
            );
        let keep = match target {
            Some(t) if will && t.kind == Kind::Room => true,
            Some(_) if last_sentence && stopish => true,
            None => turn_only,
            _ => false,
        };
        if !keep {
            return Analysis::Nothing;
        }
    }
    let exit_cue = words
        .iter()
        .any(|w| matches!(*w, "exit" | "leave" | "exiting" | "leaving"))
        || (words.contains(&"out") && !words.contains(&"of") && target.is_none());
    let turn = matches!(
        direction,
        Direction::Left
            | Direction::Right
            | Direction::SlightLeft
            | Direction::SlightRight
            | Direction::Back
    ) && words.iter().any(|w| {
        matches!(
            *w,
            "turn" | "take" | "make" | "go" | "veer" | "bear" | "turning" | "making" | "taking"
        )
    });

    let (completion, relation, query) = match target {
        None if exit_cue => (C::RoomExit, "out of".to_string(), String::new()),
        None if descriptive => (C::DirectionFollow, String::new(), String::new()),
        None => {
            if direction == Direction::None && !has_verb {
                return Analysis::Nothing;
            }
            return Analysis::Goal(Box::new(Draft {
                text,
                completion: C::DirectionFollow,
                entities: nps.iter().map(|n| n.text.clone()).collect(),
                direction,
                relation: String::new(),
                ordinal: loose_ordinal,
                visual_query: String::new(),
                stop: stop_at.is_some(),
            }));
        }
        Some(t) => {
            let rel = t.relation.as_str();
            let completion = if stop_at.is_some() || descriptive {
                match t.kind {
                    Kind::Portal => C::PortalStop,
                    Kind::Room => C::RoomEnter,
                    Kind::Stairs | Kind::Object => C::ObjectStop,
                }
            } else if rel == "out of" || rel == "out" {
                match t.kind {
                    Kind::Portal => C::PortalTraverse,
                    _ => C::RoomExit,
                }
            } else if (turn && matches!(rel, "at" | "in" | "after" | "before" | "by" | "on"))
                || (matches!(rel, "along" | "alongside" | "down" | "across")
                    && matches!(t.kind, Kind::Room | Kind::Object))
            {
                // a turn anchored at a landmark, or following a corridor or carpet
                C::DirectionFollow
            } else {
                match t.kind {
                    Kind::Room => C::RoomEnter,
                    Kind::Portal => C::PortalTraverse,
                    Kind::Stairs if rel.starts_with("up") || rel.starts_with("down") => {
                        C::PortalTraverse
                    }
                    Kind::Stairs | Kind::Object => C::ObjectReach,
                }
            };
            // "down the hall until you see a white vase": look for the vase
            let query = match nps.iter().find(|n| n.at > t.at && n.relation == "until") {
                Some(u) if completion == C::DirectionFollow => u.text.clone(),
                _ => t.text.clone(),
            };
            (completion, t.relation.clone(), query)
        }
    };
    let mut entities: Vec<String> = Vec::new();
    for n in &nps {
        if !entities.contains(&n.text) {
            entities.push(n.text.clone());
        }
    }
    let ordinal = target.and_then(|t| t.ordinal).or(loose_ordinal);
    // A turn "in the <room>" happens once the body is in that room: the room is a
    // place to reach (and to verify), the turn what to do there. As one direction
    // sub-goal it completed wherever the body happened to be, with nothing checked.
    if let Some(t) = target.filter(|t| {
        completion == C::DirectionFollow
            && turn
            && t.kind == Kind::Room
            && matches!(t.relation.as_str(), "in" | "inside")
    }) {
        let room = Draft {
            text: text.clone(),
            completion: C::RoomEnter,
            entities: vec![t.text.clone()],
            direction: Direction::None,
            relation: "into".into(),
            ordinal,
            visual_query: t.text.clone(),
            stop: false,
        };
        let turn = Draft {
            text,
            completion: C::DirectionFollow,
            entities: Vec::new(),
            direction,
            relation: String::new(),
            ordinal: None,
            visual_query: String::new(),
            stop: stop_at.is_some(),
        };
        return Analysis::RoomThenTurn(Box::new(room), Box::new(turn));
    }
    Analysis::Goal(Box::new(Draft {
        text,
        completion,
        entities,
        direction,
        relation,
        ordinal,
        visual_query: query,
        stop: stop_at.is_some() || descriptive,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<String> {
        fix_typos(tokenize(s))
            .into_iter()
            .filter_map(|t| match t {
                Tok::Word { low, .. } => Some(low),
                Tok::Punct(_) => None,
            })
            .collect()
    }

    #[test]
    fn compound_room_nouns_are_rooms() {
        for (np, room) in [
            (&["the", "storeroom"][..], true),
            (&["the", "playroom"][..], true),
            (&["a", "mudroom"][..], true),
            (&["the", "broom"][..], false),
            (&["the", "sofa"][..], false),
        ] {
            assert_eq!(kind_of(np) == Kind::Room, room, "{np:?}");
        }
    }

    #[test]
    fn typos_are_fixed() {
        assert_eq!(
            words("Walk passed the bed room int he hall"),
            ["walk", "past", "the", "bedroom", "in", "the", "hall"]
        );
    }

    #[test]
    fn clauses_split_on_new_actions_only() {
        let toks = fix_typos(tokenize(
            "Walk between the bar and chairs and stop at the sink, then turn left",
        ));
        let s = split_sentences(&toks);
        let c: Vec<String> = split_clauses(s[0]).into_iter().map(clause_text).collect();
        assert_eq!(
            c,
            [
                "Walk between the bar and chairs",
                "stop at the sink",
                "turn left"
            ]
        );
    }

    #[test]
    fn a_turn_in_a_room_is_the_room_then_the_turn() {
        let g =
            decompose("Leave the bedroom. Turn slightly left in the kitchen. Stop at the sink.")
                .expect("decomposed");
        let kinds: Vec<CompletionType> = g.iter().map(|g| g.completion).collect();
        assert_eq!(
            kinds,
            [
                CompletionType::RoomExit,
                CompletionType::RoomEnter,
                CompletionType::DirectionFollow,
                CompletionType::ObjectStop
            ]
        );
        assert_eq!(g[1].entities, ["kitchen"]);
        assert_eq!(g[1].direction, Direction::None);
        assert_eq!(g[2].direction, Direction::SlightLeft);
        assert!(g[2].entities.is_empty() && g[2].visual_query.is_empty());
        // A turn at a landmark stays one direction sub-goal.
        let g = decompose("Take a left at the doorway. Stop at the sink.").expect("decomposed");
        assert_eq!(g[0].completion, CompletionType::DirectionFollow);
        assert_eq!(g.len(), 2);
    }

    #[test]
    fn directions_table() {
        let cases = [
            ("turn left", Direction::Left),
            ("take a right at the clock", Direction::Right),
            ("turn slight right into the room", Direction::SlightRight),
            ("turn around", Direction::Back),
            ("wait right at the door", Direction::None),
            ("walk up the stairs", Direction::Up),
            ("walk down the flight of stairs", Direction::Down),
            ("walk down the hall", Direction::None),
            ("go straight", Direction::Forward),
            ("stop right inside the doorway", Direction::None),
        ];
        for (text, dir) in cases {
            let w = words(text);
            let w: Vec<&str> = w.iter().map(String::as_str).collect();
            assert_eq!(direction_of(&w), dir, "{text}");
        }
    }

    #[test]
    fn empty_and_oversize_instructions_are_rejected() {
        assert!(decompose("  ").is_err());
        assert!(decompose(&"walk ".repeat(2000)).is_err());
    }
}
