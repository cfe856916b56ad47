//! scenefilter-net: the multi-task recurrent perception network in burn and nothing else. Its
//! parts are one burn module per file, the whole network is
//! [`SceneFilter`](scene_filter::SceneFilter); beside it the losses ([`loss`]), weight files
//! ([`weights`]), the backend chosen by cargo feature ([`backend`]), and the CPU engine
//! ([`cpu`]): the network as one plan on plain-Rust kernels, for streaming and for training.
//! `model/NETWORK.md` describes the architecture and the measurements. The network reproduces
//! a PyTorch network for CARLA clips (its layer-for-layer twin is `model/benches/pytorch_step.py`);
//! "the PyTorch original" in comments is that network and its training.

pub mod agreement;
pub mod allocator;
pub mod backend;
pub mod device;
pub mod error;
pub mod loss;
pub mod weights;

pub mod camera_decoder;
pub mod camera_encoder;
pub mod cpu;
pub mod depth_decoder;
pub mod ego_motion;
pub mod encoder;
pub mod geometric_filter;
pub mod motion_encoder;
pub mod scene_filter;
pub mod seg_decoder;
pub mod state;
pub mod upsample;

pub use cpu::{CpuEngine, CpuOutput, CpuState, CpuTrainer};
pub use fast::{FastOutput, FastSceneFilter, FastState};

/// The CPU engine's streaming step under its old names (deprecated: use [`cpu`]'s), kept so
/// callers compile unchanged.
pub mod fast {
    pub use crate::cpu::{
        CpuEngine as FastSceneFilter, CpuOutput as FastOutput, CpuState as FastState,
    };
}

/// The CPU engine's training step under its old names (deprecated: use [`cpu`]'s), kept so
/// callers compile unchanged.
pub mod fast_train {
    pub use crate::cpu::{
        adam, loss, params, Adam, ClipOutputs, CpuTrainer as FastTrainer, ParamStore, TrainClip,
    };
}
pub use scene_filter::{
    PlainStepOutput, SceneFilter, SceneFilterConfig, SequenceOutput, StepOutput,
};
pub use state::State;
pub use upsample::UpsampleMode;
