//! Evaluation-side statistics: where each failed episode went (the failure ladder),
//! 95 % intervals (Wilson for rates, bootstrap over episodes for means) and paired
//! differences between two configurations run on the same episodes. Nothing here is
//! seen by the loop: it reads evaluator metrics only.

/// Why an episode did not succeed. The categories partition every episode:
///
/// - `error`: the episode errored (a service failed); it scores as a failure.
/// - `near_no_stop`: it came within the success radius but never called STOP.
/// - `out_of_actions`: it never came within the radius and spent the action budget.
/// - `never_near`: it never came within the radius and the loop ended before the
///   budget (its cycle bound, or it ran out of sub-goals without a terminal commit).
/// - `stopped_early`: it called STOP outside the radius, never having been within
///   it, after travelling less than the start's geodesic distance minus the radius.
/// - `stopped_wrong_place`: it called STOP outside the radius otherwise (it went far
///   enough, or it had been within the radius before and went on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    Error,
    NearNoStop,
    OutOfActions,
    NeverNear,
    StoppedEarly,
    StoppedWrongPlace,
}

impl Failure {
    pub const ALL: [Failure; 6] = [
        Failure::NeverNear,
        Failure::NearNoStop,
        Failure::StoppedEarly,
        Failure::StoppedWrongPlace,
        Failure::OutOfActions,
        Failure::Error,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Failure::Error => "error",
            Failure::NearNoStop => "near_no_stop",
            Failure::OutOfActions => "out_of_actions",
            Failure::NeverNear => "never_near",
            Failure::StoppedEarly => "stopped_early",
            Failure::StoppedWrongPlace => "stopped_wrong_place",
        }
    }

    pub fn parse(s: &str) -> Option<Failure> {
        Failure::ALL.into_iter().find(|f| f.name() == s)
    }
}

/// What the classification needs of one scored episode (all evaluator-side).
#[derive(Debug, Clone, Copy)]
pub struct Scored {
    pub errored: bool,
    pub success: bool,
    pub oracle_success: bool,
    pub stop_called: bool,
    pub path_length_m: f64,
    pub start_distance_m: f64,
    pub success_radius_m: f64,
    pub actions: u32,
    pub max_actions: u32,
}

/// The failure category of an episode; `None` for a success.
pub fn classify(s: &Scored) -> Option<Failure> {
    if s.errored {
        return Some(Failure::Error);
    }
    if s.success {
        return None;
    }
    Some(match (s.stop_called, s.oracle_success) {
        (false, true) => Failure::NearNoStop,
        (false, false) if s.max_actions > 0 && s.actions >= s.max_actions => Failure::OutOfActions,
        (false, false) => Failure::NeverNear,
        (true, false) if s.path_length_m < s.start_distance_m - s.success_radius_m => {
            Failure::StoppedEarly
        }
        (true, _) => Failure::StoppedWrongPlace,
    })
}

/// Counts per category, in [`Failure::ALL`] order, for every category.
pub fn breakdown(failures: impl IntoIterator<Item = Option<Failure>>) -> Vec<(Failure, usize)> {
    let mut counts: Vec<(Failure, usize)> = Failure::ALL.iter().map(|f| (*f, 0)).collect();
    for f in failures.into_iter().flatten() {
        if let Some(c) = counts.iter_mut().find(|(k, _)| *k == f) {
            c.1 += 1;
        }
    }
    counts
}

/// A point estimate with its 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Interval {
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// `0.300 [0.216, 0.400]` (or percentages with `pct`).
    pub fn show(&self, pct: bool) -> String {
        if pct {
            format!(
                "{:.1} % [{:.1}, {:.1}]",
                self.value * 100.0,
                self.lo * 100.0,
                self.hi * 100.0
            )
        } else {
            format!("{:.3} [{:.3}, {:.3}]", self.value, self.lo, self.hi)
        }
    }
}

const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> Interval {
    if n == 0 {
        return Interval {
            value: 0.0,
            lo: 0.0,
            hi: 0.0,
        };
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    Interval {
        value: p,
        lo: (centre - half).max(0.0),
        hi: (centre + half).min(1.0),
    }
}

/// Bootstrap resamples behind every bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// splitmix64: a fixed-seed generator, so that an interval is reproducible.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Mean of `xs` with a 95 % percentile-bootstrap interval over its elements.
pub fn bootstrap_mean(xs: &[f64]) -> Interval {
    if xs.is_empty() {
        return Interval {
            value: 0.0,
            lo: 0.0,
            hi: 0.0,
        };
    }
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    let mut rng = SplitMix(0x5EED_2026);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| xs[rng.below(n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    Interval {
        value: mean,
        lo: percentile(&means, 0.025),
        hi: percentile(&means, 0.975),
    }
}

/// The paired difference `mean(a - b)` over episodes both ran (same index), with a
/// 95 % bootstrap interval over episodes.
pub fn paired_difference(a: &[f64], b: &[f64]) -> Interval {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    bootstrap_mean(&d)
}

/// Exact two-sided McNemar test: `b` episodes where only A succeeded, `c` where only
/// B did. The p-value of a binomial(b + c, 1/2) as extreme as observed.
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let k = b.min(c);
    // P(X <= k) for X ~ Bin(n, 1/2), in log space to stay finite for large n.
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    let mut ln_choose = 0.0f64;
    let mut tail = 0.0f64;
    for i in 0..=k {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        tail += (ln_choose + ln_half_n).exp();
    }
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scored() -> Scored {
        Scored {
            errored: false,
            success: false,
            oracle_success: false,
            stop_called: false,
            path_length_m: 5.0,
            start_distance_m: 10.0,
            success_radius_m: 3.0,
            actions: 200,
            max_actions: 500,
        }
    }

    #[test]
    fn every_episode_falls_in_one_category() {
        let s = scored();
        assert_eq!(classify(&Scored { success: true, ..s }), None);
        assert_eq!(
            classify(&Scored {
                errored: true,
                success: true,
                ..s
            }),
            Some(Failure::Error)
        );
        assert_eq!(
            classify(&Scored {
                oracle_success: true,
                ..s
            }),
            Some(Failure::NearNoStop)
        );
        assert_eq!(
            classify(&Scored { actions: 500, ..s }),
            Some(Failure::OutOfActions)
        );
        assert_eq!(classify(&s), Some(Failure::NeverNear));
        assert_eq!(
            classify(&Scored {
                stop_called: true,
                ..s
            }),
            Some(Failure::StoppedEarly)
        );
        assert_eq!(
            classify(&Scored {
                stop_called: true,
                path_length_m: 9.0,
                ..s
            }),
            Some(Failure::StoppedWrongPlace)
        );
        assert_eq!(
            classify(&Scored {
                stop_called: true,
                oracle_success: true,
                ..s
            }),
            Some(Failure::StoppedWrongPlace)
        );
        let counts = breakdown([Some(Failure::Error), None, Some(Failure::Error)]);
        assert_eq!(counts.len(), Failure::ALL.len());
        assert!(counts.contains(&(Failure::Error, 2)));
        for f in Failure::ALL {
            assert_eq!(Failure::parse(f.name()), Some(f));
        }
    }

    #[test]
    fn wilson_matches_a_hand_computation() {
        // 40 of 100: centre (0.4 + 1.9208/100) / 1.038415 = 0.40370; half-width
        // 1.96 * sqrt(0.0024 + 0.0000960) / 1.038415 = 0.09431.
        let w = wilson(40, 100);
        assert!((w.lo - 0.3094).abs() < 1e-3, "{w:?}");
        assert!((w.hi - 0.4980).abs() < 1e-3, "{w:?}");
        let z = wilson(0, 100);
        assert!(z.lo.abs() < 1e-12, "{z:?}");
        assert!((z.hi - 0.0370).abs() < 1e-3, "{z:?}");
        assert_eq!(wilson(0, 0).hi, 0.0);
    }

    #[test]
    fn bootstrap_brackets_the_mean_and_is_reproducible() {
        let xs: Vec<f64> = (0..100).map(|i| f64::from(i % 10)).collect();
        let a = bootstrap_mean(&xs);
        assert_eq!(a, bootstrap_mean(&xs));
        assert!((a.value - 4.5).abs() < 1e-9);
        assert!(a.lo < 4.5 && a.hi > 4.5 && a.hi - a.lo < 2.0, "{a:?}");
        let same = paired_difference(&xs, &xs);
        assert_eq!((same.lo, same.hi), (0.0, 0.0));
        let better: Vec<f64> = xs.iter().map(|x| x + 1.0).collect();
        let d = paired_difference(&better, &xs);
        assert_eq!((d.value, d.lo, d.hi), (1.0, 1.0, 1.0));
    }

    #[test]
    fn mcnemar_matches_the_binomial_tail() {
        // b = 1, c = 9: 2 * (1 + 10) / 1024 = 0.021484375.
        assert!((mcnemar_exact(1, 9) - 0.021_484_375).abs() < 1e-12);
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert_eq!(mcnemar_exact(5, 5), 1.0);
    }
}
