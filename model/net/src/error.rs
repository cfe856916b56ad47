//! The error type of the network's public entry points: bad tensor shapes or data handed in by
//! callers (trainer, node), and weight files that cannot be read or do not fit.

use std::path::PathBuf;

/// What went wrong in the network library, naming the input, field or file at fault.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A tensor handed in has the wrong shape for the configured network.
    #[error("{name}: expected shape {expected}, got {actual:?}")]
    Shape {
        /// Which input (e.g. `frames`, `flow`).
        name: &'static str,
        /// The shape expected, in words (e.g. `[B,T,3,H,W] with H,W divisible by 4`).
        expected: String,
        /// The shape received.
        actual: Vec<usize>,
    },
    /// A plain buffer does not hold as many values as its declared shape needs.
    #[error("{name}: {len} values do not fill shape {shape:?} ({needed} needed)")]
    DataLength {
        /// Which buffer.
        name: &'static str,
        /// Values given.
        len: usize,
        /// Shape declared.
        shape: Vec<usize>,
        /// Values that shape needs.
        needed: usize,
    },
    /// The recurrent state belongs to another batch size or resolution than this frame.
    #[error("state: {0}")]
    State(String),
    /// The configuration is not usable (names the field).
    #[error("config field `{field}`: {reason}")]
    Config {
        /// The field at fault.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A config or state file is not valid JSON for its type.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A weights file does not fit the network it is loaded into (names the tensor).
    #[error("{path}: weights do not fit this network: {reason}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What did not fit, naming the tensor.
        reason: String,
    },
    /// The compute backend or device asked for cannot be used (names the backend).
    #[error(transparent)]
    Backend(#[from] crate::device::BackendError),
}

/// Result alias of the model crate.
pub type Result<T, E = ModelError> = std::result::Result<T, E>;
