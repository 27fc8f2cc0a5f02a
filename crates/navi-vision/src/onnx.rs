//! The process-wide ONNX Runtime environment, loaded from the shared library the
//! project installs (`ORT_DYLIB_PATH`, set by tools/dev.sh and .cargo/config.toml).

use std::path::PathBuf;
use std::sync::OnceLock;

#[derive(Debug, Clone, thiserror::Error)]
pub enum OnnxError {
    #[error(
        "onnx runtime library not found at {path}: run `bash tools/dev.sh setup` or set ORT_DYLIB_PATH"
    )]
    LibraryMissing { path: String },
    #[error("onnx runtime: {0}")]
    Runtime(String),
}

static ENV: OnceLock<Result<ort::environment::Environment, OnnxError>> = OnceLock::new();

fn library_path() -> PathBuf {
    match std::env::var_os("ORT_DYLIB_PATH") {
        Some(p) => PathBuf::from(p),
        None => PathBuf::from(".navi/onnxruntime/libonnxruntime.so"),
    }
}

/// The ONNX Runtime environment (one per process), loaded on first use.
pub fn ort_environment() -> Result<&'static ort::environment::Environment, OnnxError> {
    ENV.get_or_init(|| {
        let path = library_path();
        if !path.exists() {
            return Err(OnnxError::LibraryMissing {
                path: path.display().to_string(),
            });
        }
        let builder = ort::init_from(&path).map_err(|e| OnnxError::Runtime(e.to_string()))?;
        builder
            .with_name("navi")
            .build()
            .map_err(|e| OnnxError::Runtime(e.to_string()))
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// A session for `model` bytes with `threads` intra-op threads (1 keeps inference on
/// the calling worker thread, which is what a bounded pool wants).
pub fn session_from_memory(
    model: &[u8],
    threads: usize,
) -> Result<ort::session::Session, OnnxError> {
    let env = ort_environment()?;
    let err = |e: ort::Error| OnnxError::Runtime(e.to_string());
    let mut builder = ort::session::Session::builder(env)
        .map_err(err)?
        .with_intra_threads(threads)
        .map_err(|e| OnnxError::Runtime(e.to_string()))?;
    builder.commit_from_memory(model).map_err(err)
}
