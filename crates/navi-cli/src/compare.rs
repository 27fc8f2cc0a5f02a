//! `navi eval compare A B`: two runs (`navi run` / `navi demo` JSON reports) on the
//! same episodes, compared episode by episode: the paired difference of SR and SPL
//! (A - B) with 95 % bootstrap intervals over episodes, and the exact McNemar test
//! for SR. An episode either run lacks is left out and counted.

use anyhow::Context;
use navi_eval::compare::{Outcome, paired};

/// The episodes of a report, in file order.
fn rows(report: &serde_json::Value) -> anyhow::Result<Vec<Outcome>> {
    let eps = report["episodes"]
        .as_array()
        .context("the report has no \"episodes\" list")?;
    eps.iter()
        .map(|e| {
            let key = e["episode_id"]
                .as_str()
                .context("an episode without \"episode_id\"")?
                .to_string();
            // An errored episode is a failure whatever the row says.
            let errored = !e["error"].is_null();
            Ok(Outcome {
                key,
                success: e["success"].as_bool().unwrap_or(false) && !errored,
                spl: if errored {
                    0.0
                } else {
                    e["spl"].as_f64().unwrap_or(0.0)
                },
            })
        })
        .collect()
}

/// The comparison of `a` against `b` as a JSON document.
pub fn compare(a: &serde_json::Value, b: &serde_json::Value) -> anyhow::Result<serde_json::Value> {
    Ok(serde_json::to_value(paired(
        "A",
        &rows(a)?,
        "B",
        &rows(b)?,
    ))?)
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
