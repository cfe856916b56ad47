//! Checkpoints of a run: `RUN/checkpoints/<name>/` holds the weights (`model.bpk` with its
//! `model.config.json`), the Adam state (`optimizer.bpk`, and `fast_adam.bin` when the run
//! uses the fast training step) and the trainer's position
//! (`state.json`: epoch, clips done in it, global step, the epoch's metric sums). The data
//! order is a function of (seed, epoch) and the corruptions of (seed, clip), so these are all
//! a resumed run needs to continue exactly.
//!
//! A checkpoint is written into `<name>.tmp` and renamed into place, then
//! `checkpoints/latest.json` is replaced the same way: a crash while writing leaves the
//! previous checkpoint current.

use std::path::{Path, PathBuf};

use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{io_error, Result, TrainError};
use crate::eval::accumulator::MetricsAccumulator;
use scenefilter_net::SceneFilter;

/// Where the trainer is.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct TrainerState {
    /// The epoch in progress (0-based); equals `epochs` when the run is complete.
    pub epoch: usize,
    /// Clips of this epoch's order already trained on.
    pub position: usize,
    /// Optimiser steps done.
    pub global_step: u64,
    /// This epoch's training metric sums so far.
    pub train_metrics: MetricsAccumulator,
    /// Wall time of this epoch so far, seconds.
    pub epoch_seconds: f64,
    /// Wall time of the whole run so far, seconds.
    pub total_seconds: f64,
    /// Lowest validation total loss seen, and its epoch.
    pub best_validation: Option<(f64, usize)>,
}

/// The fast training step's Adam moments in a checkpoint (`optimizer.bpk` then holds burn's
/// optimiser, unused by that step).
pub const FAST_ADAM_FILE: &str = "fast_adam.bin";

/// The `latest.json` pointer.
#[derive(Serialize, Deserialize)]
struct Latest {
    name: String,
}

/// The checkpoints directory of run `run`.
pub fn checkpoints_dir(run: &Path) -> PathBuf {
    run.join("checkpoints")
}

/// The Adam optimiser of `config`.
pub fn make_optimizer(config: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new()
        .with_epsilon(config.adam_epsilon as f32)
        .init()
}

fn checkpoint_error(path: &Path, reason: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// Writes checkpoint `name` of `run` and makes it the latest.
pub fn save(
    run: &Path,
    name: &str,
    config: &TrainConfig,
    model: &SceneFilter,
    optimizer: &ModuleOptimizer,
    fast_adam: Option<&[u8]>,
    state: &TrainerState,
) -> Result<PathBuf> {
    // BatchNorm's running statistics hold their latest update aside until synchronised, and a
    // record reads the synchronised value: `valid()` synchronises the state shared with `model`,
    // so the checkpoint holds exactly the statistics the next step starts from.
    let _synchronised = model.valid();
    let root = checkpoints_dir(run);
    std::fs::create_dir_all(&root).map_err(|e| io_error(&root, e))?;
    let dir = root.join(name);
    let tmp = root.join(format!("{name}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io_error(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io_error(&tmp, e))?;
    scenefilter_net::weights::save(model, &config.model_config(), tmp.join("model.bpk"))?;
    let opt_path = tmp.join("optimizer.bpk");
    optimizer
        .save(&opt_path)
        .map_err(|e| checkpoint_error(&opt_path, format!("{e:?}")))?;
    if let Some(bytes) = fast_adam {
        let p = tmp.join(FAST_ADAM_FILE);
        std::fs::write(&p, bytes).map_err(|e| io_error(&p, e))?;
    }
    let state_path = tmp.join("state.json");
    let text = serde_json::to_string(state).map_err(|source| TrainError::Json {
        path: state_path.clone(),
        source,
    })?;
    std::fs::write(&state_path, text).map_err(|e| io_error(&state_path, e))?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| io_error(&dir, e))?;
    }
    std::fs::rename(&tmp, &dir).map_err(|e| io_error(&dir, e))?;
    let latest = root.join("latest.json");
    let latest_tmp = root.join("latest.json.tmp");
    let text = serde_json::to_string(&Latest { name: name.into() }).expect("plain struct");
    std::fs::write(&latest_tmp, text).map_err(|e| io_error(&latest_tmp, e))?;
    std::fs::rename(&latest_tmp, &latest).map_err(|e| io_error(&latest, e))?;
    Ok(dir)
}

/// The directory of the latest checkpoint of `run`.
pub fn latest(run: &Path) -> Result<PathBuf> {
    let path = checkpoints_dir(run).join("latest.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| checkpoint_error(&path, format!("no checkpoint to resume from ({e})")))?;
    let latest: Latest = serde_json::from_str(&text).map_err(|source| TrainError::Json {
        path: path.clone(),
        source,
    })?;
    Ok(checkpoints_dir(run).join(latest.name))
}

/// A checkpoint read back: weights on `device`, optimiser state and trainer position.
pub struct Loaded {
    /// The network (with the run's config).
    pub model: SceneFilter,
    /// Adam with its moments.
    pub optimizer: ModuleOptimizer,
    /// The fast step's Adam moments (`fast_adam.bin`), in a run that uses the fast step.
    pub fast_adam: Option<Vec<u8>>,
    /// Where to continue.
    pub state: TrainerState,
}

/// Reads checkpoint `dir` for the run configured by `config`. Writes nothing.
pub fn load(dir: &Path, config: &TrainConfig, device: &Device) -> Result<Loaded> {
    for file in [
        "model.bpk",
        "model.config.json",
        "optimizer.bpk",
        "state.json",
    ] {
        let p = dir.join(file);
        if !p.is_file() {
            return Err(checkpoint_error(&p, "missing"));
        }
    }
    let state_path = dir.join("state.json");
    let text = std::fs::read_to_string(&state_path).map_err(|e| io_error(&state_path, e))?;
    let state: TrainerState = serde_json::from_str(&text).map_err(|source| TrainError::Json {
        path: state_path.clone(),
        source,
    })?;
    let model = scenefilter_net::weights::load_with_config(
        &config.model_config(),
        dir.join("model.bpk"),
        device,
    )?;
    let opt_path = dir.join("optimizer.bpk");
    let optimizer = make_optimizer(config)
        .load(&opt_path)
        .map_err(|e| checkpoint_error(&opt_path, format!("unreadable optimiser state: {e:?}")))?;
    let fast_path = dir.join(FAST_ADAM_FILE);
    let fast_adam = if fast_path.is_file() {
        Some(std::fs::read(&fast_path).map_err(|e| io_error(&fast_path, e))?)
    } else {
        None
    };
    Ok(Loaded {
        model,
        optimizer,
        fast_adam,
        state,
    })
}

/// Removes step checkpoints (`step_*`) of `run` beyond the newest `keep`, never `current`.
pub fn prune_step_checkpoints(run: &Path, keep: usize, current: &str) -> Result<()> {
    let root = checkpoints_dir(run);
    let mut steps: Vec<String> = std::fs::read_dir(&root)
        .map_err(|e| io_error(&root, e))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|n| n.starts_with("step_") && !n.ends_with(".tmp"))
        .collect();
    steps.sort();
    let excess = steps.len().saturating_sub(keep);
    for name in steps.into_iter().take(excess) {
        if name != current {
            let p = root.join(&name);
            std::fs::remove_dir_all(&p).map_err(|e| io_error(&p, e))?;
        }
    }
    Ok(())
}
