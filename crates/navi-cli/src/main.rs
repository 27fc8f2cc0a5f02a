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
    /// Lists every gRPC service and method of the navi.v1 contracts.
    Services {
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

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Services { json } => print_services(json),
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
