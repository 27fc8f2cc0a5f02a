//! Place association figures, in release:
//! `cargo run --release -p navi-eval --example place_eval -- eval [pairs] [seed]`
//! `cargo run --release -p navi-eval --example place_eval -- calibrate [pairs] [seed]`
//! `cargo run --release -p navi-eval --example place_eval -- bench [anchors] [visits] [seed]`
//! `cargo run --release -p navi-eval --example place_eval -- dump train|val [pairs] [seed]`
//! (every pair's raw evidence under the default thresholds, for error analysis)

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize, d: u64| -> anyhow::Result<u64> {
        Ok(args.get(i).map(|s| s.parse()).transpose()?.unwrap_or(d))
    };
    let v = match args.first().map(String::as_str) {
        Some("calibrate") => {
            let mut v = navi_eval::place::calibrate(num(1, 600)? as usize, num(2, 2026)?)?;
            if args.iter().all(|a| a != "--results")
                && let Some(o) = v.as_object_mut()
            {
                o.remove("results");
            }
            v
        }
        Some("dump") => {
            let split = match args.get(1).map(String::as_str) {
                Some("train") => navi_sim::benchmark::Split::Train,
                Some("val") => navi_sim::benchmark::Split::ValUnseen,
                other => anyhow::bail!("dump train|val, got {other:?}"),
            };
            let t = navi_place::Thresholds::default();
            let results =
                navi_eval::place::run_pairs(split, num(3, 2026)?, num(2, 500)? as usize, &t)?;
            serde_json::to_value(results)?
        }
        Some("bench") => {
            navi_eval::place::bench(num(1, 30)? as usize, num(2, 40)? as usize, num(3, 2026)?)?
        }
        _ => navi_eval::place::evaluate(num(1, 500)? as usize, num(2, 2026)?)?,
    };
    println!("{}", serde_json::to_string_pretty(&v)?);
    Ok(())
}
