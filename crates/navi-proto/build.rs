//! Generates the gRPC code for proto/navi/v1 with a vendored protoc, so that no
//! protoc is needed on the host. An explicit PROTOC in the environment wins.

use std::path::PathBuf;

const FILES: [&str; 8] = [
    "common",
    "environment",
    "evaluator",
    "perception",
    "localnav",
    "place",
    "reasoning",
    "orchestrator",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../proto");
    let files: Vec<PathBuf> = FILES
        .iter()
        .map(|f| root.join(format!("navi/v1/{f}.proto")))
        .collect();
    let mut config = tonic_prost_build::Config::new();
    if std::env::var_os("PROTOC").is_none() {
        config.protoc_executable(protoc_bin_vendored::protoc_bin_path()?);
    }
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("navi_v1_descriptor.bin"))
        .compile_with_config(config, &files, std::slice::from_ref(&root))?;
    println!("cargo:rerun-if-changed={}", root.display());
    println!("cargo:rerun-if-env-changed=PROTOC");
    Ok(())
}
