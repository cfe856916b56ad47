//! Saving and loading the network's weights (burnpack, `.bpk`, via burn's store) with its
//! config beside them as JSON (`<name>.config.json` next to `<name>.bpk`).
//!
//! Loading builds the network from the config, then applies the weights strictly: a tensor of
//! another shape, a missing tensor or an unknown one is refused, and the error names it.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::RecordError;

use crate::error::{ModelError, Result};
use crate::scene_filter::{SceneFilter, SceneFilterConfig};

/// Where the config of weights file `weights` lives: same name, extension `config.json`.
pub fn config_path_for(weights: &Path) -> PathBuf {
    weights.with_extension("config.json")
}

/// Writes `model`'s weights to `weights` (burnpack) and `config` beside it.
pub fn save(
    model: &SceneFilter,
    config: &SceneFilterConfig,
    weights: impl AsRef<Path>,
) -> Result<()> {
    let weights = weights.as_ref();
    let config_path = config_path_for(weights);
    std::fs::write(&config_path, config.to_string()).map_err(|source| ModelError::Io {
        path: config_path.clone(),
        source,
    })?;
    model
        .clone()
        .save_file(weights)
        .map_err(|e| record_error(weights, e))
}

/// Reads the config written beside `weights`.
pub fn load_config(weights: impl AsRef<Path>) -> Result<SceneFilterConfig> {
    let config_path = config_path_for(weights.as_ref());
    let text = std::fs::read_to_string(&config_path).map_err(|source| ModelError::Io {
        path: config_path.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| ModelError::Json {
        path: config_path,
        source,
    })
}

/// Loads the network saved at `weights` with the config beside it, onto `device`.
pub fn load(
    weights: impl AsRef<Path>,
    device: &Device,
) -> Result<(SceneFilter, SceneFilterConfig)> {
    let weights = weights.as_ref();
    let config = load_config(weights)?;
    let model = load_with_config(&config, weights, device)?;
    Ok((model, config))
}

/// Loads `weights` into a network built from `config` (which may differ from the one saved
/// beside it: a weights file that does not fit is refused, naming the tensor).
pub fn load_with_config(
    config: &SceneFilterConfig,
    weights: impl AsRef<Path>,
    device: &Device,
) -> Result<SceneFilter> {
    let weights = weights.as_ref();
    if !weights.exists() {
        return Err(ModelError::Io {
            path: weights.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "weights file not found"),
        });
    }
    let model = config.init(device)?;
    model
        .try_load_file(weights)
        .map_err(|e| record_error(weights, e))
}

fn record_error(path: &Path, error: RecordError) -> ModelError {
    match error {
        RecordError::Validation(reason) => ModelError::Weights {
            path: path.to_path_buf(),
            reason,
        },
        RecordError::Io(message) => ModelError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(message),
        },
    }
}
