//! Paired comparisons: two arms (backbone x configuration, of one sweep or of two)
//! run on the same episodes, compared episode by episode. The SR and SPL
//! differences (A - B) carry 95 % bootstrap intervals over the paired episodes and
//! the SR difference the exact McNemar test; an errored episode is a failure.
//! Episodes only one arm ran are left out and counted.

use crate::report::{EpisodeRow, SweepReport};
use crate::stats::{Interval, mcnemar_exact, paired_difference, wilson};
use std::collections::HashMap;

/// One episode of an arm, as a comparison reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// What pairs it with the other arm's row: split and episode id.
    pub key: String,
    /// Succeeded and did not error.
    pub success: bool,
    /// SPL, 0 when errored.
    pub spl: f64,
}

/// A against B over the episodes both ran.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Paired {
    pub a: String,
    pub b: String,
    pub episodes_paired: usize,
    pub episodes_unpaired: usize,
    pub sr_a: Interval,
    pub sr_b: Interval,
    /// SR(A) - SR(B) on the paired episodes.
    pub sr_difference: Interval,
    pub spl_difference: Interval,
    pub only_a_succeeded: usize,
    pub only_b_succeeded: usize,
    /// Exact two-sided McNemar p-value of the SR difference.
    pub mcnemar_p: f64,
}

impl Paired {
    /// One line: `A vs B: SR +4.0 points [-1.0, +9.0], McNemar p 0.22 (n 100; 6 / 2)`.
    pub fn line(&self) -> String {
        format!(
            "{} vs {}: SR {:+.1} points [{:+.1}, {:+.1}], McNemar p {:.3}; SPL {:+.3} [{:+.3}, {:+.3}] (paired {}, unpaired {}; only A {}, only B {})",
            self.a,
            self.b,
            self.sr_difference.value * 100.0,
            self.sr_difference.lo * 100.0,
            self.sr_difference.hi * 100.0,
            self.mcnemar_p,
            self.spl_difference.value,
            self.spl_difference.lo,
            self.spl_difference.hi,
            self.episodes_paired,
            self.episodes_unpaired,
            self.only_a_succeeded,
            self.only_b_succeeded,
        )
    }
}

/// Compares `a` with `b`, pairing rows by key (a key seen twice in one arm keeps its
/// last row: a retried job's final attempt).
pub fn paired(a_label: &str, a: &[Outcome], b_label: &str, b: &[Outcome]) -> Paired {
    let last = |rows: &[Outcome]| -> Vec<Outcome> {
        let mut at: HashMap<&str, usize> = HashMap::new();
        let mut out: Vec<Outcome> = Vec::new();
        for r in rows {
            match at.get(r.key.as_str()) {
                Some(&i) => out[i] = r.clone(),
                None => {
                    at.insert(&r.key, out.len());
                    out.push(r.clone());
                }
            }
        }
        out
    };
    let (a, b) = (last(a), last(b));
    let by_key: HashMap<&str, &Outcome> = b.iter().map(|o| (o.key.as_str(), o)).collect();
    let pairs: Vec<(&Outcome, &Outcome)> = a
        .iter()
        .filter_map(|x| by_key.get(x.key.as_str()).map(|y| (x, *y)))
        .collect();
    let n = pairs.len();
    let sr = |o: &Outcome| f64::from(u8::from(o.success));
    let sr_a: Vec<f64> = pairs.iter().map(|(x, _)| sr(x)).collect();
    let sr_b: Vec<f64> = pairs.iter().map(|(_, y)| sr(y)).collect();
    let spl_a: Vec<f64> = pairs.iter().map(|(x, _)| x.spl).collect();
    let spl_b: Vec<f64> = pairs.iter().map(|(_, y)| y.spl).collect();
    let only_a = pairs
        .iter()
        .filter(|(x, y)| x.success && !y.success)
        .count();
    let only_b = pairs
        .iter()
        .filter(|(x, y)| !x.success && y.success)
        .count();
    let wins = |side: &[f64]| side.iter().filter(|s| **s > 0.5).count();
    Paired {
        a: a_label.to_string(),
        b: b_label.to_string(),
        episodes_paired: n,
        episodes_unpaired: a.len() + b.len() - 2 * n,
        sr_a: wilson(wins(&sr_a), n),
        sr_b: wilson(wins(&sr_b), n),
        sr_difference: paired_difference(&sr_a, &sr_b),
        spl_difference: paired_difference(&spl_a, &spl_b),
        only_a_succeeded: only_a,
        only_b_succeeded: only_b,
        mcnemar_p: mcnemar_exact(only_a, only_b),
    }
}

/// An arm of a sweep: one backbone x configuration.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Arm {
    pub backbone: String,
    pub configuration: String,
}

impl Arm {
    pub fn label(&self) -> String {
        format!("{}/{}", self.backbone, self.configuration)
    }
}

/// The arms of a report, in the order of its table.
pub fn arms(report: &SweepReport) -> Vec<Arm> {
    report
        .table
        .iter()
        .map(|t| Arm {
            backbone: t.backbone.clone(),
            configuration: t.configuration.clone(),
        })
        .collect()
}

/// The episodes of `arm`.
pub fn outcomes(report: &SweepReport, arm: &Arm) -> Vec<Outcome> {
    report
        .episodes
        .iter()
        .filter(|e| e.backbone == arm.backbone && e.configuration == arm.configuration)
        .map(outcome)
        .collect()
}

fn outcome(e: &EpisodeRow) -> Outcome {
    let errored = e.error.is_some();
    Outcome {
        key: format!("{}/{}", e.split, e.episode_id),
        success: e.success && !errored,
        spl: if errored { 0.0 } else { e.spl },
    }
}

/// The one arm `spec` names: `BACKBONE/CONFIGURATION`, or a backbone or a
/// configuration alone when that picks out a single arm.
pub fn resolve(report: &SweepReport, spec: &str) -> Result<Arm, String> {
    let all = arms(report);
    let hits: Vec<&Arm> = all
        .iter()
        .filter(|a| a.label() == spec)
        .chain(
            all.iter()
                .filter(|a| a.label() != spec && (a.backbone == spec || a.configuration == spec)),
        )
        .collect();
    let exact = hits.iter().find(|a| a.label() == spec);
    match (exact, hits.as_slice()) {
        (Some(a), _) => Ok((*a).clone()),
        (None, [one]) => Ok((*one).clone()),
        (None, []) => Err(format!(
            "no arm {spec:?} in sweep {}; its arms: {}",
            report.sweep.id,
            labels(&all)
        )),
        (None, many) => Err(format!(
            "{spec:?} names {} arms of sweep {} ({}); name one as BACKBONE/CONFIGURATION",
            many.len(),
            report.sweep.id,
            labels(&many.iter().map(|a| (*a).clone()).collect::<Vec<_>>())
        )),
    }
}

fn labels(arms: &[Arm]) -> String {
    arms.iter().map(Arm::label).collect::<Vec<_>>().join(", ")
}

/// `--compare A,B`: arm A against arm B of one sweep.
pub fn compare_arms(report: &SweepReport, a: &str, b: &str) -> Result<Paired, String> {
    let (x, y) = (resolve(report, a)?, resolve(report, b)?);
    if x == y {
        return Err(format!("{a:?} and {b:?} are the same arm ({})", x.label()));
    }
    Ok(paired(
        &x.label(),
        &outcomes(report, &x),
        &y.label(),
        &outcomes(report, &y),
    ))
}

/// Every pair of arms that differ in one factor (the same backbone under two
/// configurations, or two backbones under the same configuration), in table order.
pub fn one_factor_pairs(report: &SweepReport) -> Vec<Paired> {
    let all = arms(report);
    let mut out = Vec::new();
    for (i, x) in all.iter().enumerate() {
        for y in &all[i + 1..] {
            if (x.backbone == y.backbone) != (x.configuration == y.configuration) {
                out.push(paired(
                    &x.label(),
                    &outcomes(report, x),
                    &y.label(),
                    &outcomes(report, y),
                ));
            }
        }
    }
    out
}

/// `--baseline`: every arm of `report` against the same arm of `baseline` (another
/// sweep on the same episodes); arms only one sweep has are named in the error when
/// none is shared.
pub fn against_baseline(
    report: &SweepReport,
    baseline: &SweepReport,
) -> Result<Vec<Paired>, String> {
    let theirs = arms(baseline);
    let shared: Vec<Arm> = arms(report)
        .into_iter()
        .filter(|a| theirs.contains(a))
        .collect();
    if shared.is_empty() {
        return Err(format!(
            "sweeps {} and {} share no arm (backbone/configuration): {} against {}",
            report.sweep.id,
            baseline.sweep.id,
            labels(&arms(report)),
            labels(&theirs)
        ));
    }
    Ok(shared
        .iter()
        .map(|arm| {
            paired(
                &format!("sweep {} {}", report.sweep.id, arm.label()),
                &outcomes(report, arm),
                &format!("sweep {} {}", baseline.sweep.id, arm.label()),
                &outcomes(baseline, arm),
            )
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(key: &str, success: bool, spl: f64) -> Outcome {
        Outcome {
            key: key.into(),
            success,
            spl,
        }
    }

    #[test]
    fn a_hand_computed_comparison() {
        // Ten paired episodes: A alone succeeds on 1, 2, 3, 4, 5, B alone on 6, both
        // on 7, neither on 8, 9, 10; one episode only A ran.
        let mut a = vec![];
        let mut b = vec![];
        for i in 1..=10 {
            let (sa, sb) = match i {
                1..=5 => (true, false),
                6 => (false, true),
                7 => (true, true),
                _ => (false, false),
            };
            a.push(o(&i.to_string(), sa, if sa { 0.5 } else { 0.0 }));
            b.push(o(&i.to_string(), sb, if sb { 0.25 } else { 0.0 }));
        }
        a.push(o("11", true, 1.0));
        let p = paired("A", &a, "B", &b);
        assert_eq!((p.episodes_paired, p.episodes_unpaired), (10, 1));
        assert_eq!((p.only_a_succeeded, p.only_b_succeeded), (5, 1));
        // SR 6/10 against 2/10: +0.4. SPL (6 * 0.5 - 2 * 0.25) / 10 = 0.25.
        assert!((p.sr_difference.value - 0.4).abs() < 1e-12);
        assert!((p.spl_difference.value - 0.25).abs() < 1e-12);
        assert_eq!((p.sr_a.value, p.sr_b.value), (0.6, 0.2));
        // McNemar on 5 against 1: 2 * P(X <= 1), X ~ Bin(6, 1/2) = 2 * 7 / 64.
        assert!((p.mcnemar_p - 14.0 / 64.0).abs() < 1e-12, "{}", p.mcnemar_p);
        assert!(p.sr_difference.lo <= 0.4 && p.sr_difference.hi >= 0.4);
        assert!(p.line().contains("SR +40.0 points"), "{}", p.line());
    }

    #[test]
    fn a_retried_key_keeps_its_last_row() {
        let a = vec![o("1", false, 0.0), o("1", true, 1.0)];
        let b = vec![o("1", false, 0.0)];
        let p = paired("A", &a, "B", &b);
        assert_eq!((p.episodes_paired, p.only_a_succeeded), (1, 1));
    }

    fn sweep(id: i64, arms: &[(&str, u32, &[bool])]) -> SweepReport {
        let mut rows = Vec::new();
        for (backbone, hops, wins) in arms {
            for (i, w) in wins.iter().enumerate() {
                let mut r =
                    crate::report::tests::result(rows.len() as i64 + 1, backbone, *hops, *w, 1.0);
                r.job.spec.episode_id = i.to_string();
                rows.push(r);
            }
        }
        let info = navi_store::Sweep {
            id,
            label: "t".into(),
            config: serde_json::json!({}),
            max_attempts: 3,
            created_at: chrono::DateTime::UNIX_EPOCH,
        };
        crate::report::assemble(info, navi_store::Progress::default(), &rows, &[], &[])
    }

    #[test]
    fn arms_are_named_by_label_or_by_a_factor_that_picks_one() {
        let r = sweep(
            7,
            &[
                ("a", 0, &[true, true, false]),
                ("a", 1, &[false, true, false]),
                ("b", 1, &[false, false, false]),
            ],
        );
        assert_eq!(
            resolve(&r, "a/hops=1").map(|a| a.label()),
            Ok("a/hops=1".into())
        );
        assert_eq!(resolve(&r, "b").map(|a| a.label()), Ok("b/hops=1".into()));
        assert_eq!(
            resolve(&r, "hops=0").map(|a| a.label()),
            Ok("a/hops=0".into())
        );
        let many = resolve(&r, "a").expect_err("two arms");
        assert!(many.contains("a/hops=0, a/hops=1"), "{many}");
        let none = resolve(&r, "c").expect_err("no arm");
        assert!(
            none.contains("its arms: a/hops=0, a/hops=1, b/hops=1"),
            "{none}"
        );
        let p = compare_arms(&r, "hops=0", "a/hops=1").expect("compare");
        assert_eq!(
            (p.episodes_paired, p.only_a_succeeded, p.only_b_succeeded),
            (3, 1, 0)
        );
        assert!(
            compare_arms(&r, "b", "b/hops=1").is_err(),
            "the same arm twice"
        );
        // a/hops=0 and b/hops=1 differ in both factors: two one-factor pairs.
        let pairs: Vec<(String, String)> = one_factor_pairs(&r)
            .into_iter()
            .map(|p| (p.a, p.b))
            .collect();
        assert_eq!(
            pairs,
            vec![
                ("a/hops=0".to_string(), "a/hops=1".to_string()),
                ("a/hops=1".to_string(), "b/hops=1".to_string()),
            ]
        );
    }

    #[test]
    fn a_baseline_sweep_is_compared_arm_by_arm() {
        let now = sweep(2, &[("a", 1, &[true, true]), ("c", 1, &[true, true])]);
        let before = sweep(1, &[("a", 1, &[false, true]), ("b", 1, &[true, false])]);
        let p = against_baseline(&now, &before).expect("a shared arm");
        assert_eq!(p.len(), 1);
        assert_eq!(
            (p[0].a.as_str(), p[0].b.as_str()),
            ("sweep 2 a/hops=1", "sweep 1 a/hops=1")
        );
        assert!((p[0].sr_difference.value - 0.5).abs() < 1e-12);
        let other = sweep(3, &[("d", 0, &[true])]);
        assert!(
            against_baseline(&other, &before)
                .expect_err("nothing shared")
                .contains("share no arm")
        );
    }
}
