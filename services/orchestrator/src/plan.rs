//! The sub-goal plan as the loop executes it. A pure turn ("Turn left.", "Bear
//! right.") names no place and no thing: walking a whole segment and rescanning to
//! complete it costs a cycle (a six-view scan is 30 actions at 10 degrees) and leaves
//! the body wherever the segment ended. Folded into the sub-goal after it as that
//! sub-goal's direction, the turn steers the next selection instead: the views of a
//! scan are relative to the heading the body arrived with, so "left" means the same
//! thing in both.

use navi_proto::v1;

/// Whether a sub-goal is a bare turn: a direction to follow with nothing to reach.
fn is_bare_turn(g: &v1::SubGoal) -> bool {
    g.completion == v1::CompletionType::DirectionFollow as i32
        && g.entities.is_empty()
        && g.visual_query.trim().is_empty()
        && !g.terminal
        && !matches!(
            v1::Direction::try_from(g.direction),
            Ok(v1::Direction::Unspecified | v1::Direction::None) | Err(_)
        )
}

fn has_direction(g: &v1::SubGoal) -> bool {
    !matches!(
        v1::Direction::try_from(g.direction),
        Ok(v1::Direction::Unspecified | v1::Direction::None) | Err(_)
    )
}

/// Folds every bare turn into the next sub-goal when that one has no direction of
/// its own (its text is kept in front of the next one's); indices are renumbered.
/// Returns the plan and how many turns were folded.
pub fn fold_turns(sub_goals: Vec<v1::SubGoal>) -> (Vec<v1::SubGoal>, usize) {
    let mut out: Vec<v1::SubGoal> = Vec::with_capacity(sub_goals.len());
    let mut pending: Option<v1::SubGoal> = None;
    let mut folded = 0;
    for mut g in sub_goals {
        if let Some(turn) = pending.take() {
            if has_direction(&g) {
                out.push(turn);
            } else {
                g.direction = turn.direction;
                g.text = format!("{} {}", turn.text.trim(), g.text.trim());
                folded += 1;
            }
        }
        if is_bare_turn(&g) {
            pending = Some(g);
        } else {
            out.push(g);
        }
    }
    out.extend(pending);
    for (i, g) in out.iter_mut().enumerate() {
        g.index = i as u32;
    }
    (out, folded)
}

/// Gives a room exit that names only the room it leaves the room the next sub-goal
/// enters ("leave the kitchen", "enter the corridor"): the exit is complete in that
/// room, not in whichever room a doorway happened to open onto, so a wrong doorway is
/// not committed and then walked on from. The entity is appended and the text says
/// it, so any backbone reads the same goal. Returns how many exits were given one.
pub fn fold_exits(sub_goals: &mut [v1::SubGoal]) -> usize {
    let mut n = 0;
    for i in 1..sub_goals.len() {
        let (head, tail) = sub_goals.split_at_mut(i);
        let (exit, next) = (&mut head[i - 1], &tail[0]);
        if exit.completion == v1::CompletionType::RoomExit as i32
            && next.completion == v1::CompletionType::RoomEnter as i32
            && exit.entities.len() <= 1
            && let Some(room) = next.entities.last()
            && !exit.entities.contains(room)
        {
            exit.text = format!("{}, into the {}", exit.text.trim(), room.trim());
            exit.entities.push(room.clone());
            n += 1;
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal(text: &str, c: v1::CompletionType, d: v1::Direction, entity: &str) -> v1::SubGoal {
        v1::SubGoal {
            text: text.into(),
            completion: c as i32,
            direction: d as i32,
            entities: if entity.is_empty() {
                vec![]
            } else {
                vec![entity.into()]
            },
            visual_query: entity.into(),
            ..Default::default()
        }
    }

    #[test]
    fn a_bare_turn_becomes_the_direction_of_the_next_sub_goal() {
        use v1::CompletionType as C;
        use v1::Direction as D;
        let mut stop = goal("Stop by the sink.", C::ObjectStop, D::None, "sink");
        stop.terminal = true;
        let plan = vec![
            goal("Turn left.", C::DirectionFollow, D::Left, ""),
            goal("Exit the bathroom.", C::RoomExit, D::None, "bathroom"),
            goal("Bear right.", C::DirectionFollow, D::Right, ""),
            goal("Turn left into the hall.", C::RoomEnter, D::Left, "hall"),
            stop,
        ];
        let (out, folded) = fold_turns(plan);
        assert_eq!(folded, 1);
        let texts: Vec<&str> = out.iter().map(|g| g.text.as_str()).collect();
        assert_eq!(
            texts,
            [
                "Turn left. Exit the bathroom.",
                "Bear right.",
                "Turn left into the hall.",
                "Stop by the sink."
            ],
            "a turn before a sub-goal with its own direction stays"
        );
        assert_eq!(out[0].direction, D::Left as i32);
        assert_eq!(out[0].completion, C::RoomExit as i32);
        assert_eq!(
            out.iter().map(|g| g.index).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        assert!(out[3].terminal);
    }

    #[test]
    fn a_last_or_terminal_turn_is_kept() {
        use v1::CompletionType as C;
        use v1::Direction as D;
        let mut last = goal("Turn around and stop.", C::DirectionFollow, D::Back, "");
        last.terminal = true;
        let (out, folded) = fold_turns(vec![
            goal("Walk forward.", C::DirectionFollow, D::Forward, ""),
            last,
        ]);
        assert_eq!(folded, 0);
        assert_eq!(out.len(), 2);
        let (out, folded) = fold_turns(vec![goal("Turn left.", C::DirectionFollow, D::Left, "")]);
        assert_eq!((out.len(), folded), (1, 0));
    }

    #[test]
    fn an_exit_is_complete_in_the_room_the_next_sub_goal_enters() {
        let mut plan = vec![
            goal(
                "leave the kitchen",
                v1::CompletionType::RoomExit,
                v1::Direction::None,
                "kitchen",
            ),
            goal(
                "enter the corridor",
                v1::CompletionType::RoomEnter,
                v1::Direction::None,
                "corridor",
            ),
            goal(
                "exit the corridor",
                v1::CompletionType::RoomExit,
                v1::Direction::None,
                "corridor",
            ),
            goal(
                "stop at the sofa",
                v1::CompletionType::ObjectStop,
                v1::Direction::None,
                "sofa",
            ),
        ];
        assert_eq!(fold_exits(&mut plan), 1);
        assert_eq!(plan[0].entities, vec!["kitchen", "corridor"]);
        assert_eq!(plan[0].text, "leave the kitchen, into the corridor");
        // An exit not followed by an entry keeps its own goal.
        assert_eq!(plan[2].entities, vec!["corridor"]);
        // Folding twice changes nothing more.
        assert_eq!(fold_exits(&mut plan), 0);
    }
}
