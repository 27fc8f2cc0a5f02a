//! The information protocol, checked on the contracts themselves: everything the agent
//! can receive is reachable from the agent-side services, and none of it can carry a
//! pose, depth, semantics from the simulator, or a geodesic distance.

use prost::Message;
use prost_types::{DescriptorProto, FileDescriptorSet, field_descriptor_proto::Type};
use std::collections::{BTreeSet, HashMap};

struct Contracts {
    /// fully qualified message name -> (file, descriptor)
    messages: HashMap<String, (String, DescriptorProto)>,
    services: HashMap<String, Vec<(String, String)>>,
}

fn load() -> Contracts {
    let set =
        FileDescriptorSet::decode(navi_proto::FILE_DESCRIPTOR_SET).expect("descriptor set decodes");
    let mut messages = HashMap::new();
    let mut services = HashMap::new();
    for file in set.file {
        let pkg = file.package().to_string();
        let name = file.name().to_string();
        fn add(
            prefix: &str,
            file: &str,
            msgs: &[DescriptorProto],
            out: &mut HashMap<String, (String, DescriptorProto)>,
        ) {
            for m in msgs {
                let fq = format!("{prefix}.{}", m.name());
                add(&fq, file, &m.nested_type, out);
                out.insert(fq, (file.to_string(), m.clone()));
            }
        }
        add(&format!(".{pkg}"), &name, &file.message_type, &mut messages);
        for s in &file.service {
            let methods = s
                .method
                .iter()
                .map(|m| (m.input_type().to_string(), m.output_type().to_string()))
                .collect();
            services.insert(format!("{pkg}.{}", s.name()), methods);
        }
    }
    Contracts { messages, services }
}

/// Every message reachable from a service's requests and responses, with the file
/// that defines it and every field name on the way.
fn reachable(c: &Contracts, service: &str) -> (BTreeSet<String>, BTreeSet<String>) {
    let mut seen = BTreeSet::new();
    let mut fields = BTreeSet::new();
    let mut stack: Vec<String> = c.services[service]
        .iter()
        .flat_map(|(i, o)| [i.clone(), o.clone()])
        .collect();
    while let Some(name) = stack.pop() {
        if !seen.insert(name.clone()) {
            continue;
        }
        let (_, msg) = &c.messages[&name];
        for f in &msg.field {
            fields.insert(format!("{name}.{}", f.name()));
            if f.r#type() == Type::Message {
                stack.push(f.type_name().to_string());
            }
        }
    }
    (seen, fields)
}

const AGENT_SIDE: [&str; 5] = [
    "navi.v1.Environment",
    "navi.v1.Perception",
    "navi.v1.LocalNav",
    "navi.v1.Place",
    "navi.v1.Reasoning",
];

/// Words that would mean privileged information is on the wire.
const PRIVILEGED_WORDS: [&str; 12] = [
    "pose",
    "poses",
    "position",
    "positions",
    "rotation",
    "depth",
    "geodesic",
    "location",
    "locations",
    "coordinates",
    "xyz",
    "trajectory",
];
const PRIVILEGED_FIELDS: [&str; 4] = ["x_m", "y_m", "z_m", "yaw_deg"];

fn privileged(leaf: &str) -> Option<&'static str> {
    if let Some(f) = PRIVILEGED_FIELDS.iter().find(|f| **f == leaf) {
        return Some(f);
    }
    leaf.split('_')
        .find_map(|tok| PRIVILEGED_WORDS.iter().find(|w| **w == tok).copied())
}

#[test]
fn agent_side_services_never_reference_evaluator_types() {
    let c = load();
    for service in AGENT_SIDE {
        let (messages, _) = reachable(&c, service);
        for m in messages {
            let file = &c.messages[&m].0;
            assert_ne!(
                file, "navi/v1/evaluator.proto",
                "{service} reaches {m} from {file}"
            );
        }
    }
}

#[test]
fn agent_side_fields_cannot_carry_privileged_information() {
    let c = load();
    for service in AGENT_SIDE {
        let (_, fields) = reachable(&c, service);
        for f in &fields {
            let leaf = f.rsplit('.').next().unwrap_or_default().to_lowercase();
            if let Some(word) = privileged(&leaf) {
                panic!("{service} exposes field {f} ({word})");
            }
        }
    }
}

#[test]
fn environment_responses_hold_rgb_and_counters_only() {
    let c = load();
    let (_, fields) = reachable(&c, "navi.v1.Environment");
    let leaves: BTreeSet<&str> = fields
        .iter()
        .filter(|f| {
            f.contains(".Observation.")
                || f.contains(".ResetResponse.")
                || f.contains(".StepResponse.")
        })
        .map(|f| f.rsplit('.').next().unwrap_or_default())
        .collect();
    let allowed: BTreeSet<&str> = [
        "rgb",
        "actions_taken",
        "actions_remaining",
        "episode_over",
        "session_id",
        "instruction",
        "observation",
        "body",
    ]
    .into_iter()
    .collect();
    assert_eq!(
        leaves, allowed,
        "the observation carries exactly these fields"
    );
}

#[test]
fn the_privileged_check_would_catch_the_evaluator() {
    // Guards the guard: the same walk over the Evaluator finds what it must find.
    let c = load();
    let (_, fields) = reachable(&c, "navi.v1.Evaluator");
    let hits: Vec<_> = fields
        .iter()
        .filter_map(|f| privileged(f.rsplit('.').next().unwrap_or_default()))
        .collect();
    assert!(hits.contains(&"poses"), "{hits:?}");
    assert!(hits.contains(&"x_m"), "{hits:?}");
}

#[test]
fn every_listed_service_exists_in_the_contracts() {
    let c = load();
    for s in navi_proto::SERVICES
        .iter()
        .filter(|s| s.starts_with("navi."))
    {
        assert!(c.services.contains_key(*s), "{s} missing");
    }
    assert_eq!(c.services.len(), navi_proto::SERVICES.len() - 1);
}
