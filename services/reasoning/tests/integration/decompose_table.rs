//! A table of instructions (real OpenNav R2R-CE ones and generated-style ones) with
//! the decomposition navi-rules must produce. The last sub-goal is always terminal.

use navi_domain::CompletionType as C;
use navi_domain::Direction as D;
use navi_reasoning::rules::decompose;

/// (completion, direction, entities, relation, ordinal, visual query)
type Expect = (
    C,
    D,
    &'static [&'static str],
    &'static str,
    u32,
    &'static str,
);

const TABLE: &[(&str, &[Expect])] = &[
    // generated-style
    (
        "Walk out of the bedroom and turn right. Go down the hallway past the plant and stop at the wooden door.",
        &[
            (C::RoomExit, D::None, &["bedroom"], "out of", 0, "bedroom"),
            (C::DirectionFollow, D::Right, &[], "", 0, ""),
            (
                C::DirectionFollow,
                D::None,
                &["hallway", "plant"],
                "down",
                0,
                "hallway",
            ),
            (
                C::PortalStop,
                D::None,
                &["wooden door"],
                "at",
                0,
                "wooden door",
            ),
        ],
    ),
    (
        "Leave the kitchen and take a left in the hallway. Walk past the large wooden table and enter the living room through the doorway. Stop next to the white couch.",
        &[
            (C::RoomExit, D::None, &["kitchen"], "out of", 0, "kitchen"),
            // a turn in a room: the room to reach, then the turn
            (C::RoomEnter, D::None, &["hallway"], "into", 0, "hallway"),
            (C::DirectionFollow, D::Left, &[], "", 0, ""),
            (
                C::ObjectReach,
                D::None,
                &["large wooden table"],
                "past",
                0,
                "large wooden table",
            ),
            (
                C::RoomEnter,
                D::None,
                &["living room", "doorway"],
                "into",
                0,
                "living room",
            ),
            (
                C::ObjectStop,
                D::None,
                &["white couch"],
                "next to",
                0,
                "white couch",
            ),
        ],
    ),
    (
        "Turn around and go through the second door on the left. Wait in the office.",
        &[
            (C::DirectionFollow, D::Back, &[], "", 0, ""),
            (C::PortalTraverse, D::Left, &["door"], "through", 2, "door"),
            (C::RoomEnter, D::None, &["office"], "in", 0, "office"),
        ],
    ),
    (
        "Go up the stairs, turn left and walk into the bathroom. Stop in front of the sink.",
        &[
            (C::PortalTraverse, D::Up, &["stairs"], "up", 0, "stairs"),
            (C::DirectionFollow, D::Left, &[], "", 0, ""),
            (C::RoomEnter, D::None, &["bathroom"], "into", 0, "bathroom"),
            (C::ObjectStop, D::None, &["sink"], "in front of", 0, "sink"),
        ],
    ),
    // real (OpenNav R2R-CE val_unseen)
    (
        "Go straight past the pool. Walk between the bar and chairs.  Stop when you get to the corner of the bar.  That's where you will wait. ",
        &[
            (C::ObjectReach, D::Forward, &["pool"], "past", 0, "pool"),
            (
                C::ObjectReach,
                D::None,
                &["bar", "chairs"],
                "between",
                0,
                "bar",
            ),
            (
                C::ObjectStop,
                D::None,
                &["bar"],
                "to the corner of",
                0,
                "bar",
            ),
        ],
    ),
    (
        "Leave the bedroom and take a left in the hallway. Go straight and go into the room that is the second on the left. Stop in the doorway to the room. ",
        &[
            (C::RoomExit, D::None, &["bedroom"], "out of", 0, "bedroom"),
            // a turn in a room: the room to reach, then the turn
            (C::RoomEnter, D::None, &["hallway"], "into", 0, "hallway"),
            (C::DirectionFollow, D::Left, &[], "", 0, ""),
            (C::DirectionFollow, D::Forward, &[], "", 0, ""),
            (C::RoomEnter, D::Left, &["room"], "into", 2, "room"),
            (
                C::PortalStop,
                D::None,
                &["doorway", "room"],
                "in",
                0,
                "doorway",
            ),
        ],
    ),
    (
        "Exit the bathroom, go up the stairs, turn right, walk down the hall, enter the room at the end of the hall, wait at the sculpture. ",
        &[
            (C::RoomExit, D::None, &["bathroom"], "out of", 0, "bathroom"),
            (C::PortalTraverse, D::Up, &["stairs"], "up", 0, "stairs"),
            (C::DirectionFollow, D::Right, &[], "", 0, ""),
            (C::DirectionFollow, D::None, &["hall"], "down", 0, "hall"),
            (C::RoomEnter, D::None, &["room", "hall"], "into", 0, "room"),
            (C::ObjectStop, D::None, &["sculpture"], "at", 0, "sculpture"),
        ],
    ),
    (
        "Go straight into the door in front of you, turn left and then turn left again to go into the bathroom. Wait by the second sink. ",
        &[
            (C::PortalTraverse, D::Forward, &["door"], "into", 0, "door"),
            (C::DirectionFollow, D::Left, &[], "", 0, ""),
            (C::DirectionFollow, D::Left, &[], "", 0, ""),
            (C::RoomEnter, D::None, &["bathroom"], "into", 0, "bathroom"),
            (C::ObjectStop, D::None, &["sink"], "by", 2, "sink"),
        ],
    ),
    (
        // "wait there" folds into the sub-goal before it
        "Walk through the doorway to the right of the dining room table then go through the doorway by the flower pot.  Take the doorway directly left of the staircase and wait there. ",
        &[
            (
                C::PortalTraverse,
                D::Right,
                &["doorway", "dining room table"],
                "through",
                0,
                "doorway",
            ),
            (
                C::PortalTraverse,
                D::None,
                &["doorway", "flower pot"],
                "through",
                0,
                "doorway",
            ),
            (
                C::PortalStop,
                D::Left,
                &["doorway", "staircase"],
                "through",
                0,
                "doorway",
            ),
        ],
    ),
    (
        // a descriptive sentence naming the room reached is kept
        "Go straight and then turn to the right and go to the bathroom door.  Go through the doorway and walk through the bathroom to the other door.  You will then be in a gym.  Stop when you get into this room and wait. ",
        &[
            (C::DirectionFollow, D::Forward, &[], "", 0, ""),
            (C::DirectionFollow, D::Right, &[], "", 0, ""),
            (
                C::PortalTraverse,
                D::None,
                &["bathroom door"],
                "to",
                0,
                "bathroom door",
            ),
            (
                C::PortalTraverse,
                D::None,
                &["doorway"],
                "through",
                0,
                "doorway",
            ),
            (
                C::PortalTraverse,
                D::None,
                &["bathroom", "door"],
                "to",
                0,
                "door",
            ),
            (C::RoomEnter, D::None, &["gym"], "in", 0, "gym"),
            (C::RoomEnter, D::None, &["room"], "into", 0, "room"),
        ],
    ),
    (
        // typos of the real data: "passed", "int he", missing spaces after periods
        "Leave the room and take a left int he hall. Enter the room which is first on the right.Take a right and stop on the rug in front of the animal head on the floor. ",
        &[
            (C::RoomExit, D::None, &["room"], "out of", 0, "room"),
            // a turn in a room: the room to reach, then the turn
            (C::RoomEnter, D::None, &["hall"], "into", 0, "hall"),
            (C::DirectionFollow, D::Left, &[], "", 0, ""),
            (C::RoomEnter, D::Right, &["room"], "into", 1, "room"),
            (C::DirectionFollow, D::Right, &[], "", 0, ""),
            (
                C::ObjectStop,
                D::None,
                &["rug", "animal head"],
                "on",
                0,
                "rug",
            ),
        ],
    ),
    (
        "Walk passed the dining table and continue towards the kitchen. Walk through the kitchen passed the counters and stove and stop near the sink. ",
        &[
            (
                C::ObjectReach,
                D::None,
                &["dining table"],
                "past",
                0,
                "dining table",
            ),
            (C::RoomEnter, D::None, &["kitchen"], "towards", 0, "kitchen"),
            (
                C::RoomEnter,
                D::None,
                &["kitchen", "counters", "stove"],
                "through",
                0,
                "kitchen",
            ),
            (C::ObjectStop, D::None, &["sink"], "near", 0, "sink"),
        ],
    ),
];

#[test]
fn decompositions_match_the_table() {
    let mut failures = Vec::new();
    for (text, expected) in TABLE {
        let got = decompose(text).expect("decomposes");
        let got_rows: Vec<String> = got
            .iter()
            .map(|g| {
                format!(
                    "{:?} {:?} {:?} {:?} {} {:?}",
                    g.completion,
                    g.direction,
                    g.entities,
                    g.relation,
                    g.ordinal.unwrap_or(0),
                    g.visual_query
                )
            })
            .collect();
        let want_rows: Vec<String> = expected
            .iter()
            .map(|(c, d, e, r, o, q)| format!("{c:?} {d:?} {e:?} {r:?} {o} {q:?}"))
            .collect();
        if got_rows != want_rows {
            failures.push(format!(
                "{text}\n  want:\n    {}\n  got:\n    {}",
                want_rows.join("\n    "),
                got_rows.join("\n    ")
            ));
        }
        for (i, g) in got.iter().enumerate() {
            assert_eq!(g.index as usize, i, "{text}");
            assert_eq!(g.terminal, i + 1 == got.len(), "{text}: terminal flag");
            assert!(!g.text.is_empty());
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}
