//! `navi eval compare A B`: two runs (`navi run` / `navi demo` JSON reports) on the
//! same episodes, compared episode by episode: the paired difference of SR and SPL
//! (A - B) with 95 % bootstrap intervals over episodes, and the exact McNemar test
//! for SR. An episode either run lacks is left out and counted.

use anyhow::Context;
use navi_eval::stats::{mcnemar_exact, paired_difference, wilson};
use std::collections::HashMap;

/// (success, spl) by episode id, in file order.
fn rows(report: &serde_json::Value) -> anyhow::Result<Vec<(String, bool, f64)>> {
    let eps = report["episodes"]
        .as_array()
        .context("the report has no \"episodes\" list")?;
    eps.iter()
        .map(|e| {
            let id = e["episode_id"]
                .as_str()
                .context("an episode without \"episode_id\"")?
                .to_string();
            // An errored episode is a failure whatever the row says.
            let errored = !e["error"].is_null();
            let success = e["success"].as_bool().unwrap_or(false) && !errored;
            let spl = if errored {
                0.0
            } else {
                e["spl"].as_f64().unwrap_or(0.0)
            };
            Ok((id, success, spl))
        })
        .collect()
}

/// The comparison of `a` against `b` as a JSON document.
pub fn compare(a: &serde_json::Value, b: &serde_json::Value) -> anyhow::Result<serde_json::Value> {
    let (ra, rb) = (rows(a)?, rows(b)?);
    let by_id: HashMap<&str, (bool, f64)> = rb
        .iter()
        .map(|(id, s, p)| (id.as_str(), (*s, *p)))
        .collect();
    let paired: Vec<((bool, f64), (bool, f64))> = ra
        .iter()
        .filter_map(|(id, s, p)| by_id.get(id.as_str()).map(|o| ((*s, *p), *o)))
        .collect();
    let n = paired.len();
    let sr_a: Vec<f64> = paired
        .iter()
        .map(|(x, _)| f64::from(u8::from(x.0)))
        .collect();
    let sr_b: Vec<f64> = paired
        .iter()
        .map(|(_, y)| f64::from(u8::from(y.0)))
        .collect();
    let spl_a: Vec<f64> = paired.iter().map(|(x, _)| x.1).collect();
    let spl_b: Vec<f64> = paired.iter().map(|(_, y)| y.1).collect();
    let only_a = paired.iter().filter(|(x, y)| x.0 && !y.0).count();
    let only_b = paired.iter().filter(|(x, y)| !x.0 && y.0).count();
    let wins = |v: &[f64]| v.iter().filter(|x| **x > 0.5).count();
    Ok(serde_json::json!({
        "episodes_paired": n,
        "episodes_unpaired": ra.len() + rb.len() - 2 * n,
        "sr_a": wilson(wins(&sr_a), n),
        "sr_b": wilson(wins(&sr_b), n),
        "sr_difference": paired_difference(&sr_a, &sr_b),
        "spl_difference": paired_difference(&spl_a, &spl_b),
        "only_a_succeeded": only_a,
        "only_b_succeeded": only_b,
        "mcnemar_p": mcnemar_exact(only_a, only_b),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(rows: &[(&str, bool, f64)]) -> serde_json::Value {
        serde_json::json!({
            "episodes": rows
                .iter()
                .map(|(id, s, p)| serde_json::json!({
                    "episode_id": id, "success": s, "spl": p, "error": null
                }))
                .collect::<Vec<_>>()
        })
    }

    #[test]
    fn episodes_are_paired_by_id_and_the_difference_is_a_minus_b() {
        let a = report(&[
            ("0", true, 0.8),
            ("1", true, 0.6),
            ("2", false, 0.0),
            ("9", true, 1.0),
        ]);
        let b = report(&[("2", false, 0.0), ("1", false, 0.0), ("0", true, 0.4)]);
        let c = compare(&a, &b).expect("compare");
        assert_eq!(c["episodes_paired"], 3);
        assert_eq!(c["episodes_unpaired"], 1);
        // SR 2/3 against 1/3: difference 1/3; SPL (0.4 + 0.6 + 0) / 3.
        let d = c["sr_difference"]["value"].as_f64().expect("sr");
        assert!((d - 1.0 / 3.0).abs() < 1e-12, "{c}");
        let s = c["spl_difference"]["value"].as_f64().expect("spl");
        assert!((s - 1.0 / 3.0).abs() < 1e-12, "{c}");
        assert_eq!(
            (c["only_a_succeeded"].clone(), c["only_b_succeeded"].clone()),
            (1.into(), 0.into())
        );
        assert_eq!(c["mcnemar_p"], 1.0);
        let mut errored = b.clone();
        errored["episodes"][2]["error"] = "reasoning: unavailable".into();
        let c = compare(&a, &errored).expect("compare");
        assert_eq!(c["only_a_succeeded"], 2, "an errored episode is a failure");
    }
}
