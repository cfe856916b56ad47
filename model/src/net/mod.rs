//! The seed network's parts, one burn module per file, and the whole network
//! [`SceneFilter`](scene_filter::SceneFilter).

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
