//! The error type of training and evaluation.

use std::path::PathBuf;

use scenefilter_data::DataError;
use scenefilter_net::error::ModelError;

/// What can go wrong training or evaluating; each names the file, field or split at fault.
///
/// The dataset's and the network's errors are wrapped with their message in this one's and
/// not as its `source`, so an error chain (anyhow's `Caused by:`) does not print them twice.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A config value is not usable.
    #[error("config field `{field}`: {reason}")]
    Config {
        /// The field at fault.
        field: String,
        /// Why.
        reason: String,
    },
    /// Reading the dataset failed.
    #[error("dataset: {0}")]
    Data(DataError),
    /// The network refused its input, config or weights.
    #[error("model: {0}")]
    Model(ModelError),
    /// A split has no clip to train or evaluate on.
    #[error("{root}: the {split} split (towns {towns:?}) has no clip of {frames} frames")]
    EmptySplit {
        /// Dataset root.
        root: PathBuf,
        /// Split name.
        split: String,
        /// Towns of the split.
        towns: Vec<u32>,
        /// Frames per clip asked for.
        frames: usize,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file is not what it should be.
    #[error("{path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A checkpoint is missing, truncated or does not belong to this run.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint directory or file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A run directory already holds a run (starting over it would lose it).
    #[error("{path}: already holds a run ({what}); use --resume or another --out")]
    RunExists {
        /// The run directory.
        path: PathBuf,
        /// What was found.
        what: String,
    },
    /// Drawing a picture failed.
    #[error("plot {path}: {reason}")]
    Plot {
        /// The picture file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

impl From<DataError> for TrainError {
    fn from(e: DataError) -> Self {
        TrainError::Data(e)
    }
}

impl From<ModelError> for TrainError {
    fn from(e: ModelError) -> Self {
        TrainError::Model(e)
    }
}

/// Result alias of training and evaluation.
pub type Result<T, E = TrainError> = std::result::Result<T, E>;

/// The error of a failed read or write of `path`.
pub(crate) fn io_error(path: &std::path::Path, source: std::io::Error) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}
