//! The crate's single error type.

use std::path::PathBuf;

/// Everything that can go wrong reading, validating or writing episodes and computing
/// metrics.
#[derive(Debug, thiserror::Error)]
pub enum EpisodesError {
    /// The file could not be opened, read or written.
    #[error("{path}: {action}: {source}")]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The gzip stream is corrupt or truncated.
    #[error("{path}: corrupt or truncated gzip stream: {source}")]
    Gzip {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The (decompressed) content is larger than the configured bound.
    #[error("{path}: content exceeds the limit of {limit} bytes")]
    TooLarge { path: PathBuf, limit: u64 },
    /// The content is not valid JSON, or does not have the expected shape.
    /// `location` names where: line/column and, when it can be found, the JSON path
    /// (e.g. `episodes[3].start_position (episode_id 42)`).
    #[error("{path}: {kind} at {location}: {message}")]
    Json {
        path: PathBuf,
        kind: &'static str,
        location: String,
        message: String,
    },
    /// An episode or ground-truth entry parsed but violates an invariant.
    #[error("episode {episode_id}: {field}: {reason}")]
    Invalid {
        episode_id: String,
        field: String,
        reason: String,
    },
    /// Inputs to a computation (metrics, instruction generation) are unusable.
    #[error("invalid input: {0}")]
    InvalidInput(String),
}

/// Result alias for this crate.
pub type Result<T, E = EpisodesError> = std::result::Result<T, E>;
