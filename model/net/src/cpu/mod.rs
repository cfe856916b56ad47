//! The CPU engine: the network run on plain `f32` CHW buffers and hand-written kernels instead
//! of burn ops, for streaming inference ([`CpuEngine`]) and for training ([`CpuTrainer`]),
//! batch 1. The network is written down once, as a [`Plan`] built from the burn module; both
//! run it.
//!
//! - [`plan`]: the ops of the network and their tensors, found by parameter id;
//! - [`ops`]: forward and backward of each op, and the [`Tape`](ops) between them;
//! - [`network`]: the walk over the plan, frame by frame, forward and in reverse;
//! - [`decoders`]: the segmentation and depth decoders over a clip's frames;
//! - [`engine`]: the streaming step; [`train`]: the training step;
//! - [`kernels`]: convolutions (Winograd, im2col + sgemm), resampling and pooling, the cell;
//! - [`params`]: the module's tensors as buffers; [`loss`]: the losses and their gradients;
//!   [`adam`]: burn's Adam on buffers.

pub mod adam;
pub mod decoders;
pub mod engine;
pub mod kernels;
pub mod loss;
pub mod network;
pub mod ops;
pub mod params;
pub mod plan;
pub mod train;

#[cfg(test)]
mod tests;

pub use adam::Adam;
pub use engine::{CpuEngine, CpuOutput};
pub use network::CpuState;
pub use params::ParamStore;
pub use plan::Plan;
pub use train::{ClipOutputs, CpuTrainer, TrainClip};
