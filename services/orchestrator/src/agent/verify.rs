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
        let last = self.st.sub_goals.last().cloned();
        match last {
            Some(last)
                if v != Verdict::Commit && self.cfg.lookahead_terminal && !sub_goal.terminal =>
            {
                let note = Note {
                    label: "lookahead",
                    context: format!("the terminal sub-goal {} here", last.index),
                };
                let (lv, why) = self.verify_here(&last, kind, note).await?;
                if lv != Verdict::Commit {
                    return Ok((v, sub_goal.clone()));
                }
                self.out.decisions.push(format!(
                    "sub-goal {} (terminal) here -> Commit: {why}",
                    last.index
                ));
                self.st.g = self.st.sub_goals.len() - 1;
                Ok((lv, last))
            }
            _ => Ok((v, sub_goal.clone())),
        }
    }

    /// The stop that completed one sub-goal may complete the next (out of the kitchen
    /// is into the hallway): each next one is checked on the same visit before any
    /// action is spent on it. True when the terminal sub-goal committed.
    pub(super) async fn chain_verify(
        &mut self,
        kind: v1::AssociationKind,
    ) -> Result<bool, AgentError> {
        while let Some(next) = self.st.sub_goals.get(self.st.g).cloned() {
            let note = Note {
                label: "verify",
                context: format!("on arrival for sub-goal {}", next.index),
            };
            let (nv, why) = self.verify_here(&next, kind, note).await?;
            if nv != Verdict::Commit {
                return Ok(false);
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
