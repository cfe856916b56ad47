//! scenefilter-train: training and evaluation of [`SceneFilter`](scenefilter_net::SceneFilter)
//! in three regimes (`pretrain`, `finetune`, `e2e`) on Base or Corrupted CARLA, with run
//! directories holding the config, checkpoints (weights, optimiser state, data position),
//! `metrics.csv` and PNG plots, and the evaluation of trained weights on a split. The node does
//! not link this crate: it holds the command-line, progress-bar and plotting libraries.
//!
//! - [`config`]: [`TrainConfig`](config::TrainConfig) (serde, saved as `RUN/config.json`),
//!   the model presets and the command-line overrides;
//! - [`batch`]: clips from scenefilter-data turned into tensors and targets;
//! - [`checkpoint`]: checkpoints written atomically and read back for `--resume`;
//! - [`log`]: `metrics.csv` (one row per epoch and split) and `steps.csv` (one row per step);
//! - [`plots`]: the PNG figures drawn from `metrics.csv`, and the line charts `eval` uses;
//! - [`trainer`]: the training loop;
//! - [`data_parallel`]: one training step over several devices (`--devices 0,1`);
//! - [`eval`]: metrics accumulated over clips, the baselines, the evaluation driver, its
//!   pictures and its Rerun log;
//! - [`flow_source`]: the dataset's flow or flow estimated from the clips (`--flow-source`);
//! - [`error`]: the [`TrainError`] of all of them.

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod data_parallel;
pub mod error;
pub mod eval;
pub mod flow_source;
pub mod log;
pub mod plots;
pub mod trainer;

pub use error::{Result, TrainError};
