//! The training configuration: [`TrainConfig`] (serde; saved as `RUN/config.json` and read
//! back by `--resume`), the model presets, and [`TrainArgs`], the command-line overrides
//! (clap) applied on top of a config file or the defaults.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};

use crate::error::{io_error, Result, TrainError};
use scenefilter_data::carla::{ClipConfig, SequenceKey, DEFAULT_CLIP_FRAMES};
use scenefilter_data::palette::NUM_CLASSES;
use scenefilter_net::loss::LossConfig;
use scenefilter_net::SceneFilterConfig;

/// The three training regimes of the PyTorch original.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Regime {
    /// Encoder and decoders without the recurrent filters (both bypassed), from scratch.
    Pretrain,
    /// The whole network with the filters, starting from a pretrain run's weights (`--init`).
    Finetune,
    /// The whole network with the filters, from scratch.
    E2e,
}

impl Regime {
    /// Whether the network runs with its recurrent filters bypassed.
    pub fn bypasses_filters(self) -> bool {
        self == Regime::Pretrain
    }

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Regime::Pretrain => "pretrain",
            Regime::Finetune => "finetune",
            Regime::E2e => "e2e",
        }
    }
}

/// Network sizes to start from (`--model`); the full network config is saved in the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ModelPreset {
    /// The PyTorch original's sizes (3.06 M parameters, made for 256x512).
    Seed,
    /// Reduced widths for small inputs on CPUs (the shipped default model).
    Small,
    /// The smallest network of the same structure (tests).
    Tiny,
}

impl ModelPreset {
    /// The network config of this preset for `num_classes` classes.
    pub fn config(self, num_classes: usize) -> SceneFilterConfig {
        match self {
            ModelPreset::Seed => {
                let mut c = SceneFilterConfig::seed();
                c.seg_decoder.num_classes = num_classes;
                c
            }
            ModelPreset::Small => SceneFilterConfig::small(num_classes),
            ModelPreset::Tiny => SceneFilterConfig::tiny(num_classes),
        }
    }
}

fn default_epochs() -> usize {
    10
}
fn default_batch() -> usize {
    1
}
fn default_lr() -> f64 {
    3e-4
}
fn default_epsilon() -> f64 {
    // PyTorch's Adam default, which the PyTorch original used (burn's own default is 1e-5).
    1e-8
}
fn default_frames() -> usize {
    DEFAULT_CLIP_FRAMES
}
fn default_stride() -> usize {
    20
}
fn default_height() -> usize {
    scenefilter_data::carla::MODEL_HEIGHT
}
fn default_width() -> usize {
    scenefilter_data::carla::MODEL_WIDTH
}
fn default_backend() -> String {
    "default".into()
}
fn default_workers() -> usize {
    2
}
fn default_devices() -> Vec<usize> {
    vec![0]
}
fn default_keep() -> usize {
    2
}
fn default_model() -> SceneFilterConfig {
    SceneFilterConfig::seed()
}
fn default_loss() -> LossConfig {
    LossConfig::new()
}

/// Everything a training run depends on. Saved as `RUN/config.json`; a config file given
/// with `--config` has this form (missing fields take their defaults).
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct TrainConfig {
    /// Which of the three regimes.
    pub regime: Regime,
    /// Dataset root (`TownXX/seq_NNNN` below it).
    pub data: PathBuf,
    /// Train and validate on Corrupted CARLA (corruptions seeded by `seed` and the clip).
    #[serde(default)]
    pub corrupted: bool,
    /// Photometric augmentation of the training clips (colour jitter, blur, noise, JPEG;
    /// `scenefilter_data::augment`), drawn per clip and epoch, besides `corrupted`.
    #[serde(default)]
    pub augment: bool,
    /// Weights to start from (`finetune`: a pretrain run's `weights/last.bpk`, or any
    /// weights file whose config matches `model`).
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// Passes over the training split.
    #[serde(default = "default_epochs")]
    pub epochs: usize,
    /// Clips per optimiser step.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Adam learning rate.
    #[serde(default = "default_lr")]
    pub lr: f64,
    /// Adam epsilon.
    #[serde(default = "default_epsilon")]
    pub adam_epsilon: f64,
    /// Loss weights and options.
    #[serde(default = "default_loss")]
    pub loss: LossConfig,
    /// Frames per clip.
    #[serde(default = "default_frames")]
    pub clip_frames: usize,
    /// Frames between the starts of consecutive clips of a sequence.
    #[serde(default = "default_stride")]
    pub clip_stride: usize,
    /// Input height the clips are resized to.
    #[serde(default = "default_height")]
    pub height: usize,
    /// Input width the clips are resized to.
    #[serde(default = "default_width")]
    pub width: usize,
    /// Seed of the weight initialisation, the data order and the corruptions.
    #[serde(default)]
    pub seed: u64,
    /// Compute backend: `cpu` (also `default`, `flex`), `wgpu` or `cuda`, parsed by
    /// [`scenefilter_net::device::BackendKind`]; a GPU backend needs a build with its feature and trains
    /// with the burn step (`fast_step: false`; the fast step is CPU-only).
    #[serde(default = "default_backend")]
    pub backend: String,
    /// The devices of `backend` to train on, the main one first (`[0, 1]`: data-parallel on
    /// two GPUs, `batch_size` clips each per step; see `data_parallel`). More than one
    /// device trains with the burn step.
    #[serde(default = "default_devices")]
    pub devices: Vec<usize>,
    /// The network.
    #[serde(default = "default_model")]
    pub model: SceneFilterConfig,
    /// Also write a checkpoint every this many steps (0: only at the end of each epoch).
    #[serde(default)]
    pub checkpoint_every: usize,
    /// Step checkpoints kept (older ones are removed; epoch checkpoints are all kept).
    #[serde(default = "default_keep")]
    pub keep_step_checkpoints: usize,
    /// Use at most this many training clips (the first of the split).
    #[serde(default)]
    pub max_train_clips: Option<usize>,
    /// Validate on at most this many clips.
    #[serde(default)]
    pub max_val_clips: Option<usize>,
    /// Clip decoding threads.
    #[serde(default = "default_workers")]
    pub workers: usize,
    /// Sequences left out (`Town03/seq_0042`).
    #[serde(default)]
    pub excluded: Vec<String>,
    /// Train with the fast CPU step (`net::fast_train`: hand-written backward, same
    /// gradients as burn autodiff) where it applies (batch size 1, bilinear upsampling);
    /// `false` (`--burn-step`) uses burn autodiff. A resumed run keeps its step.
    #[serde(default = "default_fast_step")]
    pub fast_step: bool,
    /// Share of the clips (training and validation; chosen by `seed` and the clip, the same
    /// every epoch) whose flow is estimated from their frames instead of read from the
    /// dataset (`flow_source`): 1 is `--flow-source internal`.
    #[serde(default)]
    pub internal_flow_fraction: f64,
}

fn default_fast_step() -> bool {
    true
}

impl TrainConfig {
    /// A config with the defaults for `regime` on `data`.
    pub fn new(regime: Regime, data: impl Into<PathBuf>) -> Self {
        Self {
            regime,
            data: data.into(),
            corrupted: false,
            augment: false,
            init_from: None,
            epochs: default_epochs(),
            batch_size: default_batch(),
            lr: default_lr(),
            adam_epsilon: default_epsilon(),
            loss: default_loss(),
            clip_frames: default_frames(),
            clip_stride: default_stride(),
            height: default_height(),
            width: default_width(),
            seed: 0,
            backend: default_backend(),
            devices: default_devices(),
            model: default_model(),
            checkpoint_every: 0,
            keep_step_checkpoints: default_keep(),
            max_train_clips: None,
            max_val_clips: None,
            workers: default_workers(),
            excluded: Vec::new(),
            fast_step: default_fast_step(),
            internal_flow_fraction: 0.0,
        }
    }

    /// Reads a config file (JSON).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
        serde_json::from_str(&text).map_err(|source| TrainError::Json {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Writes the config as pretty JSON.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|source| TrainError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        std::fs::write(path, text).map_err(|e| io_error(path, e))
    }

    /// The network config as this regime runs it (filters bypassed in pretrain).
    pub fn model_config(&self) -> SceneFilterConfig {
        let mut c = self.model.clone();
        c.pretrain = self.regime.bypasses_filters();
        c
    }

    /// How clips are cut and resized.
    pub fn clip_config(&self) -> Result<ClipConfig> {
        let excluded = self
            .excluded
            .iter()
            .map(|s| {
                s.parse::<SequenceKey>()
                    .map_err(|reason| TrainError::Config {
                        field: "excluded".into(),
                        reason,
                    })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(ClipConfig {
            frames: self.clip_frames,
            stride: self.clip_stride,
            height: self.height,
            width: self.width,
            excluded,
            ..ClipConfig::default()
        })
    }

    /// The compute backend named by `backend`.
    pub fn backend_kind(&self) -> Result<scenefilter_net::device::BackendKind> {
        self.backend
            .parse()
            .map_err(
                |e: scenefilter_net::device::BackendError| TrainError::Config {
                    field: "backend".into(),
                    reason: e.to_string(),
                },
            )
    }

    /// Checks the values, naming the first field that is not usable.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| {
            Err(TrainError::Config {
                field: field.into(),
                reason,
            })
        };
        if self.epochs == 0 {
            return bad("epochs", "must be positive".into());
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be positive".into());
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr", format!("{} is not a positive number", self.lr));
        }
        if self.clip_frames < 2 {
            return bad(
                "clip_frames",
                "needs at least 2 frames (motion between frames)".into(),
            );
        }
        if self.clip_stride == 0 {
            return bad("clip_stride", "must be positive".into());
        }
        let k = self.model.downsampling();
        if self.height == 0
            || self.width == 0
            || !self.height.is_multiple_of(k)
            || !self.width.is_multiple_of(k)
        {
            return bad(
                "height/width",
                format!(
                    "{}x{} must be positive multiples of {k} (the encoder's downsampling)",
                    self.height, self.width
                ),
            );
        }
        if self.regime == Regime::Finetune && self.init_from.is_none() {
            return bad(
                "init_from",
                "finetune starts from a pretrain run's weights: give --init PATH".into(),
            );
        }
        let backend = self.backend_kind()?;
        if !backend.is_built() {
            return bad(
                "backend",
                format!(
                    "{backend} is not compiled in (this build has {}): rebuild with --features {}",
                    scenefilter_net::device::BackendKind::built_names(),
                    backend.feature()
                ),
            );
        }
        if self.devices.is_empty() {
            return bad("devices", "names no device (e.g. [0] or [0, 1])".into());
        }
        if let Some(d) = scenefilter_net::device::repeated_device(&self.devices) {
            return bad("devices", format!("device {d} is listed twice"));
        }
        if self.devices.len() > 1 && self.fast_step {
            return bad(
                "fast_step",
                format!(
                    "the fast training step runs on one CPU device; {} devices train with the \
                     burn step: set \"fast_step\": false (on the command line --devices implies \
                     --burn-step)",
                    self.devices.len()
                ),
            );
        }
        if !backend.is_cpu() && self.fast_step {
            return bad(
                "fast_step",
                format!(
                    "the fast training step runs on the CPU only; backend {backend} trains with \
                     the burn step: set \"fast_step\": false (on the command line --backend \
                     {backend} implies --burn-step)"
                ),
            );
        }
        self.model.validate()?;
        self.clip_config()?;
        Ok(())
    }
}

/// Command-line overrides of a [`TrainConfig`]; every option left out keeps the value of the
/// config file (`--config`) or the default.
#[derive(Args, Debug, Clone, Default)]
pub struct TrainArgs {
    /// Dataset root (TownXX/seq_NNNN below it).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Train on Corrupted CARLA (noise, illumination, blur; seeded per clip).
    #[arg(long)]
    pub corrupted: bool,
    /// Augment the training clips photometrically (colour jitter, blur, noise, JPEG), drawn
    /// per clip and epoch.
    #[arg(long)]
    pub augment: bool,
    /// Weights to start from (finetune: the pretrain run's RUN/weights/last.bpk).
    #[arg(long = "init")]
    pub init_from: Option<PathBuf>,
    #[arg(long)]
    pub epochs: Option<usize>,
    #[arg(long)]
    pub batch_size: Option<usize>,
    #[arg(long)]
    pub lr: Option<f64>,
    /// Weight of the segmentation loss.
    #[arg(long)]
    pub seg_weight: Option<f64>,
    /// Weight of the depth loss.
    #[arg(long)]
    pub depth_weight: Option<f64>,
    /// Weight of the pose loss.
    #[arg(long)]
    pub pose_weight: Option<f64>,
    /// Weight of rotation relative to translation in the pose loss.
    #[arg(long)]
    pub rotation_weight: Option<f64>,
    /// Frames per clip.
    #[arg(long)]
    pub clip_frames: Option<usize>,
    /// Frames between clip starts in a sequence.
    #[arg(long)]
    pub clip_stride: Option<usize>,
    #[arg(long)]
    pub height: Option<usize>,
    #[arg(long)]
    pub width: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Compute backend: cpu (default), wgpu or cuda (a build with that feature); a GPU
    /// backend implies --burn-step.
    #[arg(long)]
    pub backend: Option<String>,
    /// Devices of the backend to train on, data-parallel, the main one first (`0,1`: two
    /// GPUs, --batch-size clips each per step); more than one implies --burn-step.
    #[arg(long)]
    pub devices: Option<String>,
    /// Network sizes.
    #[arg(long, value_enum)]
    pub model: Option<ModelPreset>,
    /// A network config JSON (a `*.config.json` written beside weights).
    #[arg(long)]
    pub model_config: Option<PathBuf>,
    /// Also checkpoint every N steps.
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    #[arg(long)]
    pub max_train_clips: Option<usize>,
    #[arg(long)]
    pub max_val_clips: Option<usize>,
    /// Clip decoding threads.
    #[arg(long)]
    pub workers: Option<usize>,
    /// Train with burn autodiff instead of the fast CPU step.
    #[arg(long)]
    pub burn_step: bool,
    /// The flow the network sees: dataset (the flow files) or internal (estimated from the
    /// frames, as the node's flow_source:=internal); see --internal-flow-fraction.
    #[arg(long, value_enum)]
    pub flow_source: Option<crate::flow_source::FlowSource>,
    /// Share of clips trained on estimated flow, 0..=1 (overrides --flow-source).
    #[arg(long)]
    pub internal_flow_fraction: Option<f64>,
}

impl TrainArgs {
    /// `base` with every option given here applied.
    pub fn apply(&self, mut base: TrainConfig) -> Result<TrainConfig> {
        if let Some(v) = &self.data {
            base.data = v.clone();
        }
        if self.corrupted {
            base.corrupted = true;
        }
        if self.augment {
            base.augment = true;
        }
        if self.burn_step {
            base.fast_step = false;
        }
        match self.flow_source {
            Some(crate::flow_source::FlowSource::Dataset) => base.internal_flow_fraction = 0.0,
            Some(crate::flow_source::FlowSource::Internal) => base.internal_flow_fraction = 1.0,
            None => {}
        }
        if let Some(f) = self.internal_flow_fraction {
            if !(0.0..=1.0).contains(&f) {
                return Err(crate::TrainError::Config {
                    field: "internal_flow_fraction".into(),
                    reason: format!("{f} is not in 0..=1"),
                });
            }
            base.internal_flow_fraction = f;
        }
        if let Some(v) = &self.init_from {
            base.init_from = Some(v.clone());
        }
        macro_rules! set {
            ($($field:ident),*) => { $( if let Some(v) = &self.$field { base.$field = v.clone(); } )* };
        }
        set!(
            epochs,
            batch_size,
            lr,
            clip_frames,
            clip_stride,
            height,
            width,
            seed,
            backend,
            checkpoint_every,
            workers
        );
        // The fast step is CPU-only: a GPU backend named here trains with the burn step.
        if let Some(Ok(kind)) = self
            .backend
            .as_deref()
            .map(str::parse::<scenefilter_net::device::BackendKind>)
        {
            if !kind.is_cpu() {
                base.fast_step = false;
            }
        }
        if let Some(list) = &self.devices {
            let devices =
                scenefilter_net::device::parse_device_indices(list).map_err(|reason| {
                    TrainError::Config {
                        field: "devices".into(),
                        reason,
                    }
                })?;
            if devices.len() > 1 {
                base.fast_step = false;
            }
            base.devices = devices;
        }
        if self.max_train_clips.is_some() {
            base.max_train_clips = self.max_train_clips;
        }
        if self.max_val_clips.is_some() {
            base.max_val_clips = self.max_val_clips;
        }
        if let Some(v) = self.seg_weight {
            base.loss.segmentation_weight = v;
        }
        if let Some(v) = self.depth_weight {
            base.loss.depth_weight = v;
        }
        if let Some(v) = self.pose_weight {
            base.loss.pose_weight = v;
        }
        if let Some(v) = self.rotation_weight {
            base.loss.rotation_weight = v;
        }
        if let Some(p) = self.model {
            base.model = p.config(NUM_CLASSES);
        }
        if let Some(path) = &self.model_config {
            let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
            base.model = serde_json::from_str(&text).map_err(|source| TrainError::Json {
                path: path.clone(),
                source,
            })?;
        }
        Ok(base)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_apply_on_top_of_a_config_and_round_trip_through_json() {
        let base = TrainConfig::new(Regime::E2e, "/data");
        let args = TrainArgs {
            epochs: Some(3),
            lr: Some(1e-3),
            rotation_weight: Some(50.0),
            model: Some(ModelPreset::Tiny),
            corrupted: true,
            augment: true,
            ..TrainArgs::default()
        };
        let c = args.apply(base).unwrap();
        assert_eq!(
            (c.epochs, c.lr, c.corrupted, c.augment),
            (3, 1e-3, true, true)
        );
        assert_eq!(c.loss.rotation_weight, 50.0);
        assert_eq!(c.model.encoder.channels, vec![8, 16]);
        let text = serde_json::to_string(&c).unwrap();
        let back: TrainConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back.model.encoder.channels, vec![8, 16]);
        assert_eq!(back.regime, Regime::E2e);
        // A config file may leave fields out.
        let minimal: TrainConfig =
            serde_json::from_str(r#"{"regime": "pretrain", "data": "/d"}"#).unwrap();
        assert_eq!((minimal.epochs, minimal.lr), (10, 3e-4));
        assert!(!minimal.augment, "augmentation is off unless asked for");
        assert!(minimal.model_config().pretrain);
    }

    #[test]
    fn bad_values_name_their_field() {
        let mut c = TrainConfig::new(Regime::Finetune, "/d");
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("init_from"), "{err}");
        c.regime = Regime::E2e;
        c.height = 30;
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("height"), "{err}");
        c.height = 32;
        c.backend = "tpu".into();
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("backend"), "{err}");
        SceneFilterConfig::small(22).validate().unwrap();
    }

    #[test]
    fn a_gpu_backend_trains_with_the_burn_step() {
        use scenefilter_net::device::BackendKind;
        // The CPU names of older configs still parse.
        for name in ["default", "cpu", "flex+x86-v4"] {
            let mut c = TrainConfig::new(Regime::E2e, "/d");
            c.backend = name.into();
            c.validate().unwrap();
            assert!(c.fast_step);
        }
        for kind in [BackendKind::Wgpu, BackendKind::Cuda] {
            // --backend on the command line implies the burn step ...
            let args = TrainArgs {
                backend: Some(kind.name().into()),
                ..TrainArgs::default()
            };
            let c = args.apply(TrainConfig::new(Regime::E2e, "/d")).unwrap();
            assert!(!c.fast_step, "{kind}");
            let err = c.validate().map(|_| ()).map_err(|e| e.to_string());
            if kind.is_built() {
                assert_eq!(err, Ok(()));
                // ... a config file asking for the fast step on a GPU is refused, naming it.
                let mut fast = c.clone();
                fast.fast_step = true;
                let err = fast.validate().unwrap_err().to_string();
                assert!(
                    err.contains("fast_step") && err.contains("CPU only"),
                    "{err}"
                );
            } else {
                let err = err.unwrap_err();
                assert!(
                    err.contains("backend") && err.contains(&format!("--features {kind}")),
                    "{err}"
                );
            }
        }
    }
}
