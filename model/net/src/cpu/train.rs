//! The CPU engine's training step of [`SceneFilter`], batch 1 (one clip of T frames): the
//! [`Plan`]'s forward frame by frame with a recording [`Tape`] per frame, the decoders over the
//! clip (training-mode BatchNorm over its frames), the losses ([`super::loss`]), the backward
//! walking the plan in reverse (the decoders, then last frame first, through time for both
//! recurrences), then Adam ([`super::adam`]). It computes what burn autodiff computes for
//! `forward_sequence` + `LossConfig::compute` + `AdamConfig` (tests check every gradient and
//! the losses against burn's).
//!
//! Supported: both pretrain settings, bilinear upsampling (the default; a `TransposedConv`
//! network is refused with an error naming the burn step), every [`LossConfig`] option.
//!
//! ```ignore
//! let mut trainer = CpuTrainer::new(&model, LossConfig::new(), 1e-8)?;
//! let losses = trainer.step(&clip, 1e-3)?;            // forward, backward, Adam
//! let model = trainer.write_into(model);               // the burn module with the new weights
//! ```

use super::adam::Adam;
use super::engine::{argmax_classes, check_len, check_size};
use super::loss::losses_and_grads;
use super::network::{
    depth_clamp, depth_metres, frame_backward, frame_forward, Carries, CpuState, FrameGrads,
};
use super::ops::{add, Buf, Tape, Weights};
use super::params::ParamStore;
use super::plan::Plan;
use crate::error::{ModelError, Result};
use crate::loss::{LossConfig, LossValues};
use crate::scene_filter::SceneFilter;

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

/// The network's tensors, Adam's state and the loss settings of a training run.
#[derive(Clone, Debug)]
pub struct CpuTrainer {
    store: ParamStore,
    plan: Plan,
    loss: LossConfig,
    adam: Adam,
    classes: usize,
}

impl CpuTrainer {
    /// A trainer starting from `model`'s weights and BatchNorm statistics, with fresh Adam
    /// state of `adam_epsilon` (burn's default is 1e-5).
    pub fn new(model: &SceneFilter, loss: LossConfig, adam_epsilon: f32) -> Result<Self> {
        let store = ParamStore::from_model(model);
        let plan = Plan::new(model, &store)?;
        if !plan.bilinear() {
            return Err(ModelError::Config {
                field: "cpu",
                reason: "the CPU training step supports bilinear upsampling only (the default); \
                         train a TransposedConv network with the burn step"
                    .into(),
            });
        }
        let classes = plan.classifier.conv.cout;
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
            plan,
            loss,
            adam,
            classes,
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

    /// Restores Adam's moments from [`CpuTrainer::adam_bytes`]; `Err` with the reason when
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
        let bypassed = self.plan.pretrain && self.store.names[i].starts_with("geometric_filter.");
        !self.store.is_buffer(i) && !bypassed
    }

    fn check(&self, clip: &TrainClip) -> Result<()> {
        let (t, h, w) = (clip.frames, clip.height, clip.width);
        check_size("clip", vec![t, h, w], [h, w], self.plan.downsampling)?;
        let hw = h * w;
        check_len("clip.images", clip.images.len(), vec![t, 3 * hw])?;
        check_len("clip.flows", clip.flows.len(), vec![t, 2 * hw])?;
        check_len("clip.depth", clip.depth.len(), vec![t, hw])?;
        check_len("clip.class_ids", clip.class_ids.len(), vec![t, hw])?;
        check_len("clip.pose", clip.pose.len(), vec![t, 6])?;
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
        let size = [clip.height, clip.width];
        let plan = &self.plan;
        let convs = plan.prepare(&self.store.values, true);
        let wt = Weights {
            vals: &self.store.values,
            convs: &convs,
        };
        let (filtered, pose, mut tapes, hw) = forward_frames(plan, wt, clip);
        let (seg, depth_decoder) = (plan.seg_decoder(), plan.depth_decoder());
        let (logits, seg_rec, bn_stats) = seg.forward(wt, &filtered, plan.hidden, hw, true);
        let (depth_pre, depth_rec, _) = depth_decoder.forward(wt, &filtered, plan.hidden, hw, true);
        let (lo, hi) = depth_clamp();
        let depth: Vec<Vec<f32>> = depth_pre.iter().cloned().map(depth_metres).collect();
        let (values, out) = losses_and_grads(
            &self.loss,
            &logits,
            self.classes,
            clip.class_ids,
            &depth_pre,
            &depth,
            lo,
            hi,
            clip.depth,
            &pose,
            clip.pose,
        );
        let mut grads = self.store.zeros_like();
        let g_seg = seg.backward(wt, out.logits, seg_rec, hw, &mut grads);
        let g_depth = depth_decoder.backward(wt, out.depth_pre, depth_rec, hw, &mut grads);
        let mut carry = Carries::default();
        let frame_grads = out.pose.into_iter().zip(g_seg).zip(g_depth);
        for (f, ((pose, mut filtered), g_depth)) in frame_grads.enumerate().rev() {
            add(&mut filtered, &g_depth);
            let g = FrameGrads { pose, filtered };
            frame_backward(plan, wt, g, size, &mut carry, &mut tapes[f], &mut grads);
        }
        for (bn, mean, var) in bn_stats {
            // As burn: running = (1 - momentum) running + momentum batch.
            let m = bn.momentum as f32;
            for (i, stat) in [(bn.mean, mean), (bn.var, var)] {
                let running = self.store.values[i].iter_mut().zip(&stat);
                running.for_each(|(r, &v)| *r = *r * (1.0 - m) + v * m);
            }
        }
        let outputs = if outputs {
            let class_ids = logits
                .iter()
                .flat_map(|l| argmax_classes(l, self.classes))
                .collect();
            ClipOutputs {
                class_ids,
                depth_m: depth.concat(),
                pose,
            }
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

/// The clip's frames forward, each recording on its tape: the filtered features and the pose
/// of each, the tapes, and the features' size.
fn forward_frames(
    plan: &Plan,
    wt: Weights,
    clip: &TrainClip,
) -> (Vec<Buf>, Vec<[f32; 6]>, Vec<Tape>, [usize; 2]) {
    let (size, hw_in) = ([clip.height, clip.width], clip.height * clip.width);
    let mut state = CpuState::new();
    let (mut filtered, mut poses, mut tapes) = (Vec::new(), Vec::new(), Vec::new());
    for f in 0..clip.frames {
        let mut tape = Tape::new(true);
        let frame = &clip.images[f * 3 * hw_in..][..3 * hw_in];
        let flow = &clip.flows[f * 2 * hw_in..][..2 * hw_in];
        let (x, pose) = frame_forward(plan, wt, &mut state, frame, flow, size, &mut tape);
        filtered.push(x);
        poses.push(pose);
        tapes.push(tape);
    }
    (filtered, poses, tapes, state.dims)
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
