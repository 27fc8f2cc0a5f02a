#![allow(clippy::unwrap_used)]

use std::collections::HashSet;

use navi_episodes::instruction::*;
use navi_episodes::route::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const ROOMS: [RoomType; 12] = [
    RoomType::Bedroom,
    RoomType::Kitchen,
    RoomType::Bathroom,
    RoomType::LivingRoom,
    RoomType::DiningRoom,
    RoomType::Hallway,
    RoomType::Office,
    RoomType::Library,
    RoomType::Storage,
    RoomType::Laundry,
    RoomType::EntranceHall,
    RoomType::StairsLanding,
];
const PORTALS: [PortalKind; 3] = [PortalKind::Door, PortalKind::Doorway, PortalKind::Archway];
const TURNS: [Turn; 9] = [
    Turn::Straight,
    Turn::Straight,
    Turn::Straight,
    Turn::Left,
    Turn::Right,
    Turn::SlightLeft,
    Turn::SlightRight,
    Turn::Left,
    Turn::Around,
];
const OBJECTS: [(&str, &[&str]); 8] = [
    ("sofa", &["white", "large"]),
    ("plant", &["green"]),
    ("dining_table", &["wooden"]),
    ("bed", &["large"]),
    ("sink", &[]),
    ("lamp", &["tall", "brass"]),
    ("bookshelf", &["wooden"]),
    ("rug", &["red"]),
];

fn landmark(rng: &mut ChaCha8Rng) -> Landmark {
    let (c, attrs) = OBJECTS[rng.random_range(0..OBJECTS.len())];
    Landmark {
        category: c.into(),
        attributes: attrs.iter().map(|s| s.to_string()).collect(),
        side: [Side::Left, Side::Right, Side::Ahead][rng.random_range(0..3)],
    }
}

fn random_route(rng: &mut ChaCha8Rng) -> Route {
    let n = rng.random_range(1..=4);
    let legs = (0..n)
        .map(|i| RouteLeg {
            room: ROOMS[rng.random_range(0..ROOMS.len())],
            entered_via: (i > 0).then(|| PORTALS[rng.random_range(0..3)]),
            turn_on_entry: TURNS[rng.random_range(0..TURNS.len())],
            landmarks_passed: (0..rng.random_range(0..=2))
                .map(|_| landmark(rng))
                .collect(),
            length_m: rng.random_range(2.0..10.0),
        })
        .collect::<Vec<_>>();
    let stop = match rng.random_range(0..4) {
        0 | 1 => StopTarget::Object(landmark(rng)),
        2 => StopTarget::Room(legs[legs.len() - 1].room),
        _ => StopTarget::Portal {
            kind: PORTALS[rng.random_range(0..3)],
            attributes: vec!["wooden".into()],
        },
    };
    Route { legs, stop }
}

fn routes(n: usize) -> Vec<Route> {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    (0..n).map(|_| random_route(&mut rng)).collect()
}

fn example() -> Route {
    Route {
        legs: vec![
            RouteLeg {
                room: RoomType::Bedroom,
                entered_via: None,
                turn_on_entry: Turn::Straight,
                landmarks_passed: vec![],
                length_m: 3.0,
            },
            RouteLeg {
                room: RoomType::Hallway,
                entered_via: Some(PortalKind::Door),
                turn_on_entry: Turn::Right,
                landmarks_passed: vec![Landmark {
                    category: "plant".into(),
                    attributes: vec!["green".into()],
                    side: Side::Left,
                }],
                length_m: 7.0,
            },
        ],
        stop: StopTarget::Portal {
            kind: PortalKind::Door,
            attributes: vec!["wooden".into()],
        },
    }
}

fn mentions_any(text: &str, names: &[&str]) -> bool {
    names.iter().any(|n| text.contains(n))
}

#[test]
fn prints_samples() {
    for (i, r) in routes(15).iter().enumerate() {
        let g = generate_from_seed(r, i as u64).unwrap();
        println!("{} | {}", word_count(&g.text), g.text);
    }
    println!("{}", generate_from_seed(&example(), 1).unwrap().text);
}

#[test]
fn deterministic_from_seed() {
    for (i, r) in routes(50).iter().enumerate() {
        let a = generate_from_seed(r, i as u64).unwrap();
        let b = generate(r, &mut ChaCha8Rng::seed_from_u64(i as u64)).unwrap();
        assert_eq!(a, b);
    }
    let r = example();
    let texts: HashSet<String> = (0..20)
        .map(|s| generate_from_seed(&r, s).unwrap().text)
        .collect();
    assert!(
        texts.len() >= 10,
        "only {} distinct texts over 20 seeds",
        texts.len()
    );
}

#[test]
fn every_room_turn_and_stop_is_mentioned() {
    for (i, r) in routes(500).iter().enumerate() {
        let g = generate_from_seed(r, i as u64).unwrap();
        let text = g.text.to_lowercase();
        for (j, leg) in r.legs.iter().enumerate() {
            let portal_ok = leg
                .entered_via
                .is_some_and(|k| mentions_any(&text, portal_names(k)));
            assert!(
                mentions_any(&text, room_names(leg.room)) || portal_ok,
                "route {i} leg {j} {:?} not mentioned: {text}",
                leg.room
            );
        }
        for turn in [
            Turn::Left,
            Turn::Right,
            Turn::SlightLeft,
            Turn::SlightRight,
            Turn::Around,
        ] {
            let needed = r.legs.iter().filter(|l| l.turn_on_entry == turn).count();
            let said: usize = turn_phrases(turn)
                .iter()
                .collect::<HashSet<_>>()
                .iter()
                .map(|p| text.matches(**p).count())
                .sum();
            assert!(
                said >= needed,
                "route {i}: {turn:?} needed {needed}, said {said}: {text}"
            );
        }
        let stop_ok = match &r.stop {
            StopTarget::Object(lm) => text.contains(&lm.category.replace('_', " ")),
            StopTarget::Room(room) => mentions_any(&text, room_names(*room)),
            StopTarget::Portal { kind, .. } => mentions_any(&text, portal_names(*kind)),
        };
        assert!(
            stop_ok,
            "route {i}: stop {:?} not mentioned: {text}",
            r.stop
        );
        let last = g.text.rsplit(". ").next().unwrap().to_lowercase();
        assert!(
            last.contains("stop") || last.contains("wait"),
            "route {i}: last sentence {last:?}"
        );
    }
}

#[test]
fn turns_are_said_in_route_order() {
    let r = example();
    for seed in 0..50 {
        let text = generate_from_seed(&r, seed).unwrap().text.to_lowercase();
        let hall = ["hallway", "corridor", "hall"]
            .iter()
            .filter_map(|n| text.find(n))
            .min()
            .unwrap();
        let bed = text.find("bedroom").unwrap();
        assert!(bed < hall, "{text}");
        assert!(text.ends_with("door.") || text.contains("door"), "{text}");
    }
}

#[test]
fn length_statistics_match_real_data() {
    let rs = routes(400);
    let counts: Vec<usize> = rs
        .iter()
        .enumerate()
        .map(|(i, r)| word_count(&generate_from_seed(r, i as u64).unwrap().text))
        .collect();
    let mean = counts.iter().sum::<usize>() as f64 / counts.len() as f64;
    let real_mean = REAL_WORD_COUNTS.iter().map(|&c| f64::from(c)).sum::<f64>() / 100.0;
    assert!((real_mean - 24.66).abs() < 1e-9);
    let min = *counts.iter().min().unwrap();
    let max = *counts.iter().max().unwrap();
    let inside = counts.iter().filter(|&&c| (8..=43).contains(&c)).count();
    println!(
        "mean {mean:.1} min {min} max {max} inside {inside}/{}",
        counts.len()
    );
    assert!((mean - real_mean).abs() < 5.0, "mean {mean}");
    assert!(min >= 6, "min {min}");
    assert!(max <= 55, "max {max}");
    assert!(
        inside * 100 >= counts.len() * 90,
        "{inside} of {} in 8..=43",
        counts.len()
    );
}

#[test]
fn outputs_are_varied() {
    let rs = routes(200);
    let mut sentences = HashSet::new();
    let mut clauses = HashSet::new();
    let mut openings = HashSet::new();
    for (i, r) in rs.iter().enumerate() {
        let g = generate_from_seed(r, i as u64).unwrap();
        for s in &g.sentence_templates {
            sentences.insert(s.clone());
            for part in s.split('+') {
                if part.contains(':') {
                    clauses.insert(part.to_string());
                }
            }
        }
        openings.insert(g.tokens[0].clone());
    }
    println!(
        "{} sentence templates, {} clause templates, {} openings",
        sentences.len(),
        clauses.len(),
        openings.len()
    );
    assert!(sentences.len() >= 100, "{}", sentences.len());
    assert!(clauses.len() >= 40, "{}", clauses.len());
    assert!(openings.len() >= 8, "{openings:?}");
}

#[test]
fn tokens_are_lowercase_words() {
    let g = generate_from_seed(&example(), 3).unwrap();
    assert_eq!(g.tokens, tokenize(&g.text));
    assert!(g.tokens.iter().all(|t| !t.is_empty()
        && t.chars().all(|c| c.is_alphanumeric() || c == '\'')
        && *t == t.to_lowercase()));
    assert_eq!(
        tokenize("Walk out, then STOP. Don't."),
        ["walk", "out", "then", "stop", "don't"]
    );
    assert_eq!(g.tokens.len(), word_count(&g.text));
}

#[test]
fn rejects_unusable_routes() {
    let empty = Route {
        legs: vec![],
        stop: StopTarget::Room(RoomType::Kitchen),
    };
    assert!(generate_from_seed(&empty, 0).is_err());
    let mut r = example();
    r.stop = StopTarget::Object(Landmark {
        category: " ".into(),
        attributes: vec![],
        side: Side::Ahead,
    });
    assert!(generate_from_seed(&r, 0).is_err());
}
