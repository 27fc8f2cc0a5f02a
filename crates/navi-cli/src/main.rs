//! `navi`: the command line of Navi. Every subcommand prints a human summary, or one
//! JSON document with `--json` for machines.

use anyhow::Context;
use clap::{Parser, Subcommand};
use prost::Message;

#[derive(Parser)]
#[command(
    name = "navi",
    version,
    about = "Navi: RGB-only zero-shot vision-and-language navigation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job. Until the orchestrator lands it checks the build and lists the
    /// services of the contracts.
    Demo {
        #[arg(long)]
        json: bool,
    },
    /// Evaluations that print figures.
    Eval {
        #[command(subcommand)]
        what: Eval,
    },
    /// Lists every gRPC service and method of the navi.v1 contracts.
    Services {
        #[arg(long)]
        json: bool,
    },
}

/// The real R2R-CE instructions shipped beside the repository.
const OPENNAV: &str = "../shared/data/r2r-ce/OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz";

#[derive(Subcommand)]
enum Eval {
    /// navi-rules decomposition over an R2R-CE file: sub-goal, entity, direction and
    /// coverage statistics (key `instructions`: how many were read).
    Decompose {
        /// R2R-CE episode file, gzipped or not.
        #[arg(long, default_value = OPENNAV)]
        episodes: std::path::PathBuf,
        #[arg(long)]
        json: bool,
    },
}

#[derive(serde::Serialize)]
struct ServiceInfo {
    name: String,
    file: String,
    methods: Vec<String>,
}

fn services() -> anyhow::Result<Vec<ServiceInfo>> {
    let set = prost_types::FileDescriptorSet::decode(navi_proto::FILE_DESCRIPTOR_SET)
        .context("decoding the embedded descriptor set")?;
    let mut out = Vec::new();
    for file in set.file {
        for s in &file.service {
            out.push(ServiceInfo {
                name: format!("{}.{}", file.package(), s.name()),
                file: file.name().to_string(),
                methods: s
                    .method
                    .iter()
                    .map(|m| {
                        let stream = match (m.client_streaming(), m.server_streaming()) {
                            (true, true) => " (bidi stream)",
                            (false, true) => " (server stream)",
                            (true, false) => " (client stream)",
                            _ => "",
                        };
                        format!("{}{stream}", m.name())
                    })
                    .collect(),
            });
        }
    }
    Ok(out)
}

fn print_services(json: bool) -> anyhow::Result<()> {
    let list = services()?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({ "services": list }))?
        );
    } else {
        for s in &list {
            println!("{:<24} {:<28} {}", s.name, s.file, s.methods.join(", "));
        }
    }
    Ok(())
}

/// One JSON document with `--json`; otherwise a line per top-level key.
fn print_report(report: &serde_json::Value, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
        return Ok(());
    }
    match report.as_object() {
        Some(map) => {
            for (k, v) in map {
                println!("{k:<24} {}", serde_json::to_string(v)?);
            }
        }
        None => println!("{report}"),
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Services { json } => print_services(json),
        Command::Eval {
            what: Eval::Decompose { episodes, json },
        } => {
            let report = navi_reasoning::decompose_report(&episodes)
                .with_context(|| format!("decomposing {}", episodes.display()))?;
            print_report(&report, json)
        }
        Command::Demo { json } => {
            if !json {
                println!(
                    "navi {}: the services of the navi.v1 contracts",
                    env!("CARGO_PKG_VERSION")
                );
            }
            print_services(json)
        }
    }
}
