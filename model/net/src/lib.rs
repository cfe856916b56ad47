//! scenefilter-net: the multi-task recurrent perception network in burn and nothing else. Its
//! parts are one burn module per file, the whole network is
//! [`SceneFilter`](scene_filter::SceneFilter); beside it the losses ([`loss`]), weight files
//! ([`weights`]), the backend chosen by cargo feature ([`backend`]), a plain-Rust CPU
//! inference path ([`fast`] on [`kernels`]) and its training twin ([`fast_train`]).
//! `model/NETWORK.md` describes the architecture and the measurements. The network reproduces
//! a PyTorch network for CARLA clips (its layer-for-layer twin is `model/benches/pytorch_step.py`);
//! "the PyTorch original" in comments is that network and its training.

pub mod agreement;
pub mod backend;
pub mod device;
pub mod error;
pub mod loss;
pub mod weights;

pub mod camera_decoder;
pub mod camera_encoder;
pub mod depth_decoder;
pub mod ego_motion;
pub mod encoder;
pub mod fast;
pub mod fast_train;
pub mod geometric_filter;
pub mod kernels;
pub mod motion_encoder;
pub mod scene_filter;
pub mod seg_decoder;
pub mod state;
pub mod upsample;

pub use fast::{FastOutput, FastSceneFilter, FastState};
pub use scene_filter::{
    PlainStepOutput, SceneFilter, SceneFilterConfig, SequenceOutput, StepOutput,
};
pub use state::State;
pub use upsample::UpsampleMode;
