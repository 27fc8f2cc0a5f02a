//! The RGB-only rule in the crate graph: no agent-side crate may reach the simulator,
//! the episode files or this crate through its normal or build dependencies (directly
//! or through another workspace crate). `[dev-dependencies]` are allowed: tests may
//! render scenes.
//!
//! Read from `cargo metadata --format-version 1 --offline --no-deps`: every forbidden
//! crate is a workspace member, and only workspace members can depend on one, so the
//! workspace's own manifests are the whole graph that matters.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// The crates the agent runs on (served processes and the loop).
const AGENT_SIDE: [&str; 6] = [
    "navi-orchestrator",
    "navi-reasoning",
    "navi-localnav",
    "navi-place",
    "navi-perception",
    "navi-missions",
];

/// What holds poses, depth, labels, geodesics or the Evaluator.
const FORBIDDEN: [&str; 4] = ["navi-world", "navi-sim", "navi-episodes", "navi-eval"];

/// Workspace package -> its normal and build dependencies (package names).
fn workspace_graph() -> BTreeMap<String, BTreeSet<String>> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../Cargo.toml");
    let out = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--offline",
            "--no-deps",
        ])
        .arg("--manifest-path")
        .arg(&manifest)
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata is JSON");
    let mut graph = BTreeMap::new();
    for p in meta["packages"].as_array().expect("packages") {
        let name = p["name"].as_str().expect("package name").to_string();
        let deps = p["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["kind"].as_str() != Some("dev"))
            .filter_map(|d| d["name"].as_str().map(str::to_string))
            .collect();
        graph.insert(name, deps);
    }
    graph
}

/// Every path from `from` to a forbidden crate through normal / build dependencies.
fn violations(graph: &BTreeMap<String, BTreeSet<String>>, from: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut stack = vec![vec![from.to_string()]];
    let mut seen = BTreeSet::new();
    while let Some(path) = stack.pop() {
        let Some(last) = path.last() else { continue };
        for dep in graph.get(last).into_iter().flatten() {
            let mut next = path.clone();
            next.push(dep.clone());
            if FORBIDDEN.contains(&dep.as_str()) {
                found.push(next.join(" -> "));
            } else if graph.contains_key(dep) && seen.insert(dep.clone()) {
                stack.push(next);
            }
        }
    }
    found
}

#[test]
fn agent_side_crates_do_not_depend_on_the_simulator_or_the_evaluation() {
    let graph = workspace_graph();
    for name in AGENT_SIDE.iter().chain(FORBIDDEN.iter()) {
        assert!(
            graph.contains_key(*name),
            "{name} is not a workspace package any more: update this test"
        );
    }
    let bad: Vec<String> = AGENT_SIDE
        .iter()
        .flat_map(|c| violations(&graph, c))
        .collect();
    assert!(
        bad.is_empty(),
        "agent-side crates reach simulator / evaluation crates outside [dev-dependencies]:\n  {}",
        bad.join("\n  ")
    );
}

#[test]
fn the_check_sees_a_forbidden_dependency() {
    let mut graph = BTreeMap::new();
    graph.insert("navi-a".to_string(), BTreeSet::from(["navi-b".to_string()]));
    graph.insert(
        "navi-b".to_string(),
        BTreeSet::from(["navi-sim".to_string(), "serde".to_string()]),
    );
    graph.insert("navi-sim".to_string(), BTreeSet::new());
    assert_eq!(
        violations(&graph, "navi-a"),
        ["navi-a -> navi-b -> navi-sim"]
    );
    assert!(violations(&graph, "navi-sim").is_empty());
}
