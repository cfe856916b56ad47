//! The fast CPU training step of [`SceneFilter`]: a hand-written forward with saved activations
//! and backward for this fixed network, batch 1 (one clip of T frames), on plain `f32` CHW
//! buffers and the kernels of the inference path ([`super::kernels`]: Winograd / banded
//! im2col + sgemm), then Adam. It computes what burn autodiff computes for
//! `forward_sequence` + `LossConfig::compute` + `AdamConfig` (tests check every gradient and
//! the losses against burn's), about 4x faster on this CPU.
//!
//! - [`params`]: the network's tensors as named buffers, read from and written back into the
//!   burn module (so weights are still saved as a `SceneFilter`);
//! - [`forward`]: the parameter layout, the convs of a step, the training forward;
//! - [`layers`]: forward and backward of each layer kind;
//! - [`backward`]: the network's backward (through time for both recurrences);
//! - [`loss`]: the three losses and their gradients;
//! - [`adam`]: burn's Adam on buffers.
//!
//! Supported: both pretrain settings, bilinear upsampling (the default; a `TransposedConv`
//! network is refused with an error naming the burn step), every [`LossConfig`] option.
//!
//! ```ignore
//! let mut trainer = FastTrainer::new(&model, LossConfig::new(), 1e-8)?;
//! let losses = trainer.step(&clip, 1e-3)?;            // forward, backward, Adam
//! let model = trainer.write_into(model);               // the burn module with the new weights
//! ```

pub mod adam;
pub mod backward;
pub mod forward;
pub mod layers;
pub mod loss;
pub mod params;

#[cfg(test)]
mod tests;

use crate::error::{ModelError, Result};
use crate::loss::{LossConfig, LossValues};
use crate::scene_filter::SceneFilter;

pub use adam::Adam;
pub use params::ParamStore;

/// One training clip (batch 1) as plain row-major buffers.
#[derive(Clone, Copy, Debug)]
pub struct TrainClip<'a> {
    /// Frames in the clip.
    pub frames: usize,
    /// Input height.
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// RGB in [0,1], `[T,3,H,W]`.
    pub images: &'a [f32],
    /// Flow from the previous frame in input pixels, `[T,2,H,W]`.
    pub flows: &'a [f32],
    /// Class id per pixel, `[T,H,W]`.
    pub class_ids: &'a [u8],
    /// Depth in metres, `[T,H,W]`.
    pub depth: &'a [f32],
    /// Relative motion (t vs t-1), `[T,6]`.
    pub pose: &'a [f32],
}

/// The network's tensors, Adam's state and the loss settings of a fast training run.
#[derive(Clone, Debug)]
pub struct FastTrainer {
    store: ParamStore,
    layout: forward::Layout,
    loss: LossConfig,
    adam: Adam,
    classes: usize,
    downsampling: usize,
}

impl FastTrainer {
    /// A trainer starting from `model`'s weights and BatchNorm statistics, with fresh Adam
    /// state of `adam_epsilon` (burn's default is 1e-5).
    pub fn new(model: &SceneFilter, loss: LossConfig, adam_epsilon: f32) -> Result<Self> {
        let store = ParamStore::from_model(model);
        let layout = forward::Layout::new(model, &store)?;
        let classes = layout.seg_classifier.cout;
        if let Some(w) = &loss.class_weights {
            if w.len() != classes {
                return Err(ModelError::Config {
                    field: "class_weights",
                    reason: format!("{} weights for {classes} classes", w.len()),
                });
            }
        }
        let adam = Adam::new(adam_epsilon, store.values.len());
        Ok(Self {
            store,
            layout,
            loss,
            adam,
            classes,
            downsampling: model.downsampling(),
        })
    }

    /// The tensors (parameters and BatchNorm running statistics).
    pub fn params(&self) -> &ParamStore {
        &self.store
    }

    /// Adam's state.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// Replaces Adam's state (e.g. from a checkpoint).
    pub fn set_adam(&mut self, adam: Adam) {
        self.adam = adam;
    }

    /// Adam's moments as bytes ([`Adam::to_bytes`]), for checkpoints.
    pub fn adam_bytes(&self) -> Vec<u8> {
        self.adam.to_bytes()
    }

    /// Restores Adam's moments from [`FastTrainer::adam_bytes`]; `Err` with the reason when
    /// they do not belong to this network.
    pub fn load_adam_bytes(&mut self, bytes: &[u8]) -> std::result::Result<(), String> {
        let mut adam = self.adam.clone();
        adam.load_bytes(bytes)?;
        for (i, s) in adam.state.iter().enumerate() {
            if let Some(m) = s {
                if m.m.len() != self.store.values[i].len() {
                    return Err(format!(
                        "moments of {} have {} values, the tensor {}",
                        self.store.names[i],
                        m.m.len(),
                        self.store.values[i].len()
                    ));
                }
            }
        }
        self.adam = adam;
        Ok(())
    }

    /// `model` (of the same config) with this trainer's weights and BatchNorm statistics.
    pub fn write_into(&self, model: SceneFilter) -> SceneFilter {
        self.store.write_into(model)
    }

    /// Whether tensor `i` is trained by this network (not a BatchNorm buffer, not the
    /// bypassed ConvLSTM of pretrain mode).
    pub fn is_trained(&self, i: usize) -> bool {
        let bypassed = self.layout.pretrain && self.store.names[i].starts_with("geometric_filter.");
        !self.store.is_buffer(i) && !bypassed
    }

    fn check(&self, clip: &TrainClip) -> Result<()> {
        let (t, h, w) = (clip.frames, clip.height, clip.width);
        let k = self.downsampling;
        if t == 0 || h == 0 || w == 0 || !h.is_multiple_of(k) || !w.is_multiple_of(k) {
            return Err(ModelError::Shape {
                name: "clip",
                expected: format!("T >= 1 frames with H and W positive multiples of {k}"),
                actual: vec![t, h, w],
            });
        }
        let hw = h * w;
        let lens = [
            ("clip.images", clip.images.len(), 3 * hw),
            ("clip.flows", clip.flows.len(), 2 * hw),
            ("clip.depth", clip.depth.len(), hw),
            ("clip.class_ids", clip.class_ids.len(), hw),
            ("clip.pose", clip.pose.len(), 6),
        ];
        for (name, len, per_frame) in lens {
            if len != t * per_frame {
                return Err(ModelError::DataLength {
                    name,
                    len,
                    shape: vec![t, per_frame],
                    needed: t * per_frame,
                });
            }
        }
        let ignore = self.loss.ignore_index;
        if let Some(&bad) = clip
            .class_ids
            .iter()
            .find(|&&c| c as usize >= self.classes && Some(c as usize) != ignore)
        {
            return Err(ModelError::Shape {
                name: "targets.segmentation",
                expected: format!("class ids in [0, {})", self.classes),
                actual: vec![bad as usize],
            });
        }
        Ok(())
    }

    /// Forward and backward of `clip`: the losses and the gradient of every tensor (zeros for
    /// buffers). Updates the BatchNorm running statistics, as a burn training forward does.
    pub fn forward_backward(&mut self, clip: &TrainClip) -> Result<(LossValues, Vec<Vec<f32>>)> {
        let (values, grads, _) = self.forward_backward_outputs(clip, false)?;
        Ok((values, grads))
    }

    /// [`forward_backward`](Self::forward_backward) that also returns the clip's outputs
    /// when `outputs` (else an empty [`ClipOutputs`]).
    fn forward_backward_outputs(
        &mut self,
        clip: &TrainClip,
        outputs: bool,
    ) -> Result<(LossValues, Vec<Vec<f32>>, ClipOutputs)> {
        self.check(clip)?;
        let net = forward::Net::new(&self.layout, &self.store);
        let saved = forward::forward(&self.layout, &net, &mut self.store, clip);
        let (lo, hi) = forward::depth_clamp();
        let (values, out) = loss::losses_and_grads(
            &self.loss,
            &saved.logits,
            self.classes,
            clip.class_ids,
            &saved.depth_pre,
            &saved.depth,
            lo,
            hi,
            clip.depth,
            &saved.pose,
            clip.pose,
        );
        let grads = backward::backward(&self.layout, &net, &self.store, clip, &saved, out);
        let outputs = if outputs {
            ClipOutputs::from_saved(&saved, self.classes)
        } else {
            ClipOutputs::default()
        };
        Ok((values, grads, outputs))
    }

    /// One training step: forward, backward and an Adam update at learning rate `lr`.
    pub fn step(&mut self, clip: &TrainClip, lr: f64) -> Result<LossValues> {
        Ok(self.step_with_outputs(clip, lr, false)?.0)
    }

    /// [`step`](Self::step) that also returns the network's outputs on the clip (before the
    /// update) when `outputs`, for the training metrics.
    pub fn step_with_outputs(
        &mut self,
        clip: &TrainClip,
        lr: f64,
        outputs: bool,
    ) -> Result<(LossValues, ClipOutputs)> {
        let (values, grads, out) = self.forward_backward_outputs(clip, outputs)?;
        for (i, g) in grads.iter().enumerate() {
            if self.is_trained(i) {
                self.adam.step(i, lr, &mut self.store.values[i], g);
            }
        }
        Ok((values, out))
    }
}

/// The outputs of a training forward on one clip, as plain buffers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClipOutputs {
    /// Arg-max class id per pixel (the first maximum, as burn's argmax), `[T,H,W]`.
    pub class_ids: Vec<u8>,
    /// Depth in metres, `[T,H,W]`.
    pub depth_m: Vec<f32>,
    /// Relative pose per frame (frame 0 zeros).
    pub pose: Vec<[f32; 6]>,
}

impl ClipOutputs {
    fn from_saved(saved: &forward::Saved, classes: usize) -> Self {
        let mut class_ids = Vec::new();
        for logits in &saved.logits {
            let hw = logits.len() / classes;
            class_ids.extend((0..hw).map(|p| {
                let (mut best, mut best_v) = (0usize, logits[p]);
                for c in 1..classes {
                    if logits[c * hw + p] > best_v {
                        best = c;
                        best_v = logits[c * hw + p];
                    }
                }
                best.min(255) as u8
            }));
        }
        Self {
            class_ids,
            depth_m: saved.depth.concat(),
            pose: saved.pose.clone(),
        }
    }
}
