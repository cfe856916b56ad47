//! Training of [`SceneFilter`](crate::net::SceneFilter): the seed's three regimes (`pretrain`,
//! `finetune`, `e2e`) on Base or Corrupted CARLA, with run directories holding the config,
//! checkpoints (weights, optimiser state, data position), `metrics.csv` and PNG plots.
//!
//! - [`config`]: [`TrainConfig`](config::TrainConfig) (serde, saved as `RUN/config.json`),
//!   the model presets and the command-line overrides;
//! - [`batch`]: clips from the data module turned into tensors and targets;
//! - [`checkpoint`]: checkpoints written atomically and read back for `--resume`;
//! - [`log`]: `metrics.csv` (one row per epoch and split) and `steps.csv` (one row per step);
//! - [`plots`]: the PNG figures drawn from `metrics.csv`, and the line charts `eval` uses;
//! - [`trainer`]: the training loop.

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod log;
pub mod plots;
pub mod trainer;

use std::path::PathBuf;

use crate::data::DataError;
use crate::error::ModelError;

/// What can go wrong training or evaluating; each names the file, field or split at fault.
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
    Data(#[from] DataError),
    /// The network refused its input, config or weights.
    #[error("model: {0}")]
    Model(#[from] ModelError),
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

/// Result alias of training and evaluation.
pub type Result<T, E = TrainError> = std::result::Result<T, E>;

pub(crate) fn io_error(path: &std::path::Path, source: std::io::Error) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}
