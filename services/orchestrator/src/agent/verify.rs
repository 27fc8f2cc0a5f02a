//! VerifyProgress at a stop, with the fallback for unusable answers, the look-ahead
//! to the terminal sub-goal and the chain of sub-goals one visit completes.

use super::{AgentError, Episode};
use navi_domain::Verdict;
use navi_proto::v1;

/// Whether a reasoning failure is the backbone's answer being unusable (refused,
/// truncated, unreadable, rejected upstream): retrying the same call cannot help,
/// so the loop falls back instead of ending the episode.
pub(super) fn is_bad_answer(status: &tonic::Status) -> bool {
    status.code() == tonic::Code::FailedPrecondition
        && navi_service::error::detail_of(status).is_some_and(|d| d.code.starts_with("vlm_"))
}

/// The last sub-goal from `from` (inclusive) up to the terminal `terminal`
/// (exclusive) that is complete in a named room: the room the terminal's target is
/// in. None when the instruction names no room on the way there.
fn room_gate(sub_goals: &[v1::SubGoal], from: u32, terminal: u32) -> Option<v1::SubGoal> {
    sub_goals
        .iter()
        .filter(|g| g.index >= from && g.index < terminal)
        .rfind(|g| {
            g.completion == v1::CompletionType::RoomEnter as i32
                || (g.completion == v1::CompletionType::RoomExit as i32 && g.entities.len() >= 2)
        })
        .cloned()
}

/// How a verdict goes into the cycle log: the decision's kind ("verify",
/// "lookahead") and what its rationale is prefixed with (empty: nothing).
struct Note {
    label: &'static str,
    context: String,
}

impl Episode<'_, '_> {
    /// Verifies the sub-goal just worked on at the stop reached, then, where the
    /// waypoint does not commit, the terminal sub-goal (`lookahead_terminal`).
    /// Returns the verdict and the sub-goal it is for (the terminal one when the
    /// look-ahead committed it).
    pub(super) async fn verify_arrival(
        &mut self,
        sub_goal: &v1::SubGoal,
        kind: v1::AssociationKind,
        view: u32,
        how: &str,
    ) -> Result<(Verdict, v1::SubGoal), AgentError> {
        let t = std::time::Instant::now();
        let note = Note {
            label: "verify",
            context: String::new(),
        };
        let (v, rationale) = self.verify_here(sub_goal, kind, note).await?;
        self.mem.log.time("verify", t, 0);
        let line = format!(
            "sub-goal {} view {view} {how} -> {:?} {v:?}: {}",
            sub_goal.index, kind, rationale
        );
        tracing::debug!(decision = %line, "cycle");
        self.out.decisions.push(line.clone());
        self.st.history.push(line);
        if self.st.history.len() > 8 {
            self.st.history.remove(0);
        }
        if v != Verdict::Commit
            && self.cfg.lookahead_terminal
            && !sub_goal.terminal
            && let Some(found) = self.look_ahead(sub_goal, Some(v), kind).await?
        {
            return Ok(found);
        }
        Ok((v, sub_goal.clone()))
    }

    /// The terminal sub-goal verified on this visit while `current` is the sub-goal
    /// being worked on (`known`: its verdict here, when it was asked): where the last
    /// room the instruction names before the terminal is confirmed here
    /// (`lookahead_room_gate`) and the terminal commits, the loop jumps to it.
    async fn look_ahead(
        &mut self,
        current: &v1::SubGoal,
        known: Option<Verdict>,
        kind: v1::AssociationKind,
    ) -> Result<Option<(Verdict, v1::SubGoal)>, AgentError> {
        let Some(last) = self.st.sub_goals.last().cloned() else {
            return Ok(None);
        };
        if self.cfg.lookahead_room_gate
            && let Some(gate) = room_gate(&self.st.sub_goals, current.index, last.index)
        {
            // The terminal's room: the current sub-goal's own verdict when it is
            // that room's, else that room's sub-goal verified here.
            let here = match known {
                Some(v) if gate.index == current.index => v,
                _ => {
                    let note = Note {
                        label: "lookahead",
                        context: format!(
                            "the terminal sub-goal's room (sub-goal {}) here",
                            gate.index
                        ),
                    };
                    self.verify_here(&gate, kind, note).await?.0
                }
            };
            if here != Verdict::Commit {
                return Ok(None);
            }
        }
        let note = Note {
            label: "lookahead",
            context: format!("the terminal sub-goal {} here", last.index),
        };
        let (lv, why) = self.verify_here(&last, kind, note).await?;
        if lv != Verdict::Commit {
            return Ok(None);
        }
        self.out.decisions.push(format!(
            "sub-goal {} (terminal) here -> Commit: {why}",
            last.index
        ));
        self.st.g = self.st.sub_goals.len() - 1;
        Ok(Some((lv, last)))
    }

    /// Where the same-visit chain stopped short of the terminal sub-goal, at `next`
    /// (a direction it does not complete, or a waypoint not met here: `known` is its
    /// verdict then), the terminal one is looked for on this visit too
    /// (`lookahead_after_chain`): a goal in sight of the room just entered ends the
    /// episode here instead of being walked away from. True when it committed.
    async fn after_chain(
        &mut self,
        next: &v1::SubGoal,
        known: Option<Verdict>,
        kind: v1::AssociationKind,
    ) -> Result<bool, AgentError> {
        if !(self.cfg.lookahead_after_chain && self.cfg.lookahead_terminal) || next.terminal {
            return Ok(false);
        }
        let found = self.look_ahead(next, known, kind).await?.is_some();
        if found {
            self.out.committed += 1;
        }
        Ok(found)
    }

    /// The stop that completed one sub-goal may complete the next (out of the kitchen
    /// is into the hallway): each next one is checked on the same visit before any
    /// action is spent on it. True when the terminal sub-goal committed.
    pub(super) async fn chain_verify(
        &mut self,
        kind: v1::AssociationKind,
    ) -> Result<bool, AgentError> {
        while let Some(next) = self.st.sub_goals.get(self.st.g).cloned() {
            if !self.cfg.chain_directions
                && next.completion == v1::CompletionType::DirectionFollow as i32
            {
                // A direction needs a motion in it: it steers the next selection.
                return self.after_chain(&next, None, kind).await;
            }
            let note = Note {
                label: "verify",
                context: format!("on arrival for sub-goal {}", next.index),
            };
            let (nv, why) = self.verify_here(&next, kind, note).await?;
            if nv != Verdict::Commit {
                return self.after_chain(&next, Some(nv), kind).await;
            }
            self.out.committed += 1;
            let line = format!("sub-goal {} here too -> Commit: {why}", next.index);
            self.out.decisions.push(line);
            if next.terminal {
                return Ok(true);
            }
            self.st.g += 1;
        }
        Ok(false)
    }

    /// VerifyProgress on the current stop, recorded as a decision. A bad answer is
    /// UNCERTAIN for this cycle (recorded as a fallback decision), never the end of
    /// the episode.
    async fn verify_here(
        &mut self,
        sub_goal: &v1::SubGoal,
        kind: v1::AssociationKind,
        note: Note,
    ) -> Result<(Verdict, String), AgentError> {
        let reply = self
            .ports
            .reasoning
            .verify_progress(v1::VerifyProgressRequest {
                backbone: self.cfg.backbone.clone(),
                sub_goal: Some(sub_goal.clone()),
                association: kind as i32,
                visit: Some(self.st.scan.clone()),
                semantics: None,
                history: self.st.history.clone(),
            })
            .await;
        let (v, why) = match reply {
            Ok(r) => {
                self.mem.log.call(&mut self.out, "verify", &r.call);
                let v = navi_proto::verdict_from_wire(r.verdict)
                    .map_err(|e| AgentError::Protocol(e.to_string()))?;
                (v, r.rationale)
            }
            Err(status) if is_bad_answer(&status) => {
                self.out.fell_back(&status);
                let why = format!("verify failed ({}): uncertain", status.message());
                self.mem
                    .log
                    .decide("fallback", "verify uncertain", why.clone());
                (Verdict::Uncertain, why)
            }
            Err(status) => {
                return Err(AgentError::Rpc {
                    service: "reasoning",
                    status,
                });
            }
        };
        let rationale = if note.context.is_empty() {
            why.clone()
        } else {
            format!("{}: {why}", note.context)
        };
        self.mem
            .log
            .decide(note.label, format!("{v:?}").to_lowercase(), rationale);
        Ok((v, why))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal(index: u32, completion: v1::CompletionType, entities: &[&str]) -> v1::SubGoal {
        v1::SubGoal {
            index,
            completion: completion as i32,
            entities: entities.iter().map(|e| e.to_string()).collect(),
            terminal: false,
            ..Default::default()
        }
    }

    #[test]
    fn the_look_ahead_is_gated_by_the_last_room_before_the_terminal() {
        use v1::CompletionType as C;
        let plan = [
            goal(0, C::RoomExit, &["kitchen", "hallway"]),
            goal(1, C::RoomEnter, &["hallway"]),
            goal(2, C::RoomEnter, &["living room"]),
            goal(3, C::ObjectReach, &["sofa"]),
            goal(4, C::ObjectStop, &["rug"]),
        ];
        // From sub-goal 0 the rug is in the living room (sub-goal 2).
        assert_eq!(room_gate(&plan, 0, 4).map(|g| g.index), Some(2));
        // Working on the living room itself, it is its own gate.
        assert_eq!(room_gate(&plan, 2, 4).map(|g| g.index), Some(2));
        // Past the last room, nothing gates the look-ahead.
        assert_eq!(room_gate(&plan, 3, 4), None);
        // An exit that names only the room it leaves says nothing of where the goal is.
        let plan = [
            goal(0, C::RoomExit, &["kitchen"]),
            goal(1, C::ObjectStop, &["sink"]),
        ];
        assert_eq!(room_gate(&plan, 0, 1), None);
    }
}
