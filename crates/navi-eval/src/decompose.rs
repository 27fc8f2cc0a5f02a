//! The `navi eval decompose --json` report: what navi-rules extracts from a file of
//! R2R-CE episodes, and how much of the text it covers.

use navi_domain::{CompletionType, Direction};
use navi_reasoning::ReasoningError;
use navi_reasoning::rules::{ClauseOutcome, decompose_traced};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::Path;

/// Reads the episodes in `path` (R2R-CE JSON, gzipped or plain) and reports on the
/// decomposition of their instructions.
pub fn decompose_report(path: &Path) -> Result<Value, ReasoningError> {
    let file = navi_episodes::format::read_episodes(path).map_err(|e| ReasoningError::Read {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let texts: Vec<&str> = file
        .episodes
        .iter()
        .map(|e| e.instruction.instruction_text.as_str())
        .collect();
    let mut report = decompose_report_for(&texts);
    if let Value::Object(m) = &mut report {
        m.insert("source".into(), json!(path.display().to_string()));
    }
    Ok(report)
}

fn snake<T: serde::Serialize>(v: T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

fn top(counts: &BTreeMap<String, usize>, n: usize) -> Value {
    let mut v: Vec<(&String, &usize)> = counts.iter().collect();
    v.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
    Value::Array(
        v.into_iter()
            .take(n)
            .map(|(k, c)| json!({"name": k, "count": c}))
            .collect(),
    )
}

fn round(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// The report over instruction texts (no I/O: the testable core).
pub fn decompose_report_for(texts: &[&str]) -> Value {
    let mut counts: Vec<usize> = Vec::new();
    let mut completions: BTreeMap<String, usize> = BTreeMap::new();
    let mut directions: BTreeMap<String, usize> = BTreeMap::new();
    let mut relations: BTreeMap<String, usize> = BTreeMap::new();
    let mut entities: BTreeMap<String, usize> = BTreeMap::new();
    let mut terminal_targets: BTreeMap<String, usize> = BTreeMap::new();
    let mut terminal_completions: BTreeMap<String, usize> = BTreeMap::new();
    let (mut with_terminal, mut terminal_with_target, mut with_entity) = (0usize, 0, 0);
    let (mut sentences, mut sentences_covered) = (0usize, 0usize);
    let (mut clauses, mut clauses_covered, mut folded) = (0usize, 0usize, 0usize);
    let (mut entity_mentions, mut with_ordinal, mut fallbacks) = (0usize, 0usize, 0usize);
    let mut errors: Vec<Value> = Vec::new();
    let mut dropped: Vec<String> = Vec::new();
    for (i, text) in texts.iter().enumerate() {
        let d = match decompose_traced(text) {
            Ok(d) => d,
            Err(e) => {
                errors.push(json!({"index": i, "error": e.to_string()}));
                continue;
            }
        };
        if d.fallback {
            fallbacks += 1;
        }
        counts.push(d.sub_goals.len());
        for s in &d.sentences {
            sentences += 1;
            let mut covered = false;
            for c in s {
                clauses += 1;
                match c.outcome {
                    ClauseOutcome::SubGoal(_) => {
                        clauses_covered += 1;
                        covered = true;
                    }
                    ClauseOutcome::StopFolded(_) => {
                        clauses_covered += 1;
                        folded += 1;
                        covered = true;
                    }
                    ClauseOutcome::Dropped => dropped.push(c.text.clone()),
                }
            }
            if covered {
                sentences_covered += 1;
            }
        }
        let mut any_entity = false;
        for g in &d.sub_goals {
            *completions.entry(snake(g.completion)).or_default() += 1;
            if g.direction != Direction::None {
                *directions.entry(snake(g.direction)).or_default() += 1;
            }
            if !g.relation.is_empty() {
                *relations.entry(g.relation.clone()).or_default() += 1;
            }
            if g.ordinal.is_some() {
                with_ordinal += 1;
            }
            for e in &g.entities {
                any_entity = true;
                entity_mentions += 1;
                *entities.entry(e.clone()).or_default() += 1;
            }
            if g.terminal {
                with_terminal += 1;
                *terminal_completions.entry(snake(g.completion)).or_default() += 1;
                if !g.visual_query.is_empty() {
                    terminal_with_target += 1;
                    *terminal_targets.entry(g.visual_query.clone()).or_default() += 1;
                }
            }
        }
        if any_entity {
            with_entity += 1;
        }
    }
    let n = texts.len();
    let parsed = counts.len();
    let total: usize = counts.iter().sum();
    let frac = |a: usize, b: usize| {
        if b == 0 {
            0.0
        } else {
            round(a as f64 / b as f64)
        }
    };
    let mut histogram: BTreeMap<String, usize> = BTreeMap::new();
    for c in &counts {
        *histogram.entry(format!("{c:02}")).or_default() += 1;
    }
    let stop_types = [CompletionType::ObjectStop, CompletionType::PortalStop].map(snake);
    json!({
        "backbone": "navi-rules",
        "instructions": n,
        "decomposed": parsed,
        "errors": errors,
        "sub_goals": {
            "total": total,
            "mean": frac(total, parsed),
            "min": counts.iter().min().copied().unwrap_or(0),
            "max": counts.iter().max().copied().unwrap_or(0),
            "histogram": histogram,
            "by_completion": completions,
            "with_ordinal": with_ordinal,
        },
        "entities": {
            "mentions": entity_mentions,
            "distinct": entities.len(),
            "mean_per_instruction": frac(entity_mentions, parsed),
            "top": top(&entities, 25),
        },
        "directions": directions,
        "relations": top(&relations, 20),
        "terminal_targets": {
            "with_target": terminal_with_target,
            "explicit_stop_types": stop_types
                .iter()
                .map(|t| terminal_completions.get(t).copied().unwrap_or(0))
                .sum::<usize>(),
            "by_completion": terminal_completions,
            "distinct": terminal_targets.len(),
            "top": top(&terminal_targets, 25),
        },
        "coverage": {
            "with_terminal": frac(with_terminal, n),
            "terminal_with_target": frac(terminal_with_target, n),
            "with_entity": frac(with_entity, n),
            "sentences": sentences,
            "sentences_with_sub_goal": sentences_covered,
            "sentence_coverage": frac(sentences_covered, sentences),
            "clauses": clauses,
            "clauses_with_sub_goal": clauses_covered,
            "clauses_folded_into_stop": folded,
            "clause_coverage": frac(clauses_covered, clauses),
            "fallbacks": fallbacks,
        },
        "dropped_clauses": dropped,
    })
}
