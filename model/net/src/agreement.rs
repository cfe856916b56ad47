//! The network on another device against the CPU, on the same weights and input: the
//! streaming step's outputs ([`step_agreement`]) and the losses of burn training steps
//! ([`train_losses`], run once per device). `bench_step --backend` and the agreement tests
//! (`tests/gpu_agreement.rs`, feature `wgpu`) use them.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;

use crate::backend::tensor_to_vec;
use crate::error::Result;
use crate::loss::{LossConfig, LossValues, Targets};
use crate::{SceneFilter, State};

/// The largest absolute differences between two devices' outputs of one streaming step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepDiff {
    /// Relative pose `[B,6]`.
    pub pose: f32,
    /// Depth in metres `[B,1,H,W]`.
    pub depth: f32,
    /// Segmentation logits `[B,C,H,W]`.
    pub segmentation: f32,
}

impl StepDiff {
    /// The largest of the three.
    pub fn max(&self) -> f32 {
        self.pose.max(self.depth).max(self.segmentation)
    }
}

/// The largest absolute difference between two tensors' values (read back to the host), or
/// infinity where their shapes differ or either holds a NaN.
pub fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    let (a, sa) = tensor_to_vec(a);
    let (b, sb) = tensor_to_vec(b);
    if sa != sb {
        return f32::INFINITY;
    }
    a.iter().zip(&b).fold(0.0f32, |m, (x, y)| {
        let d = (x - y).abs();
        if d.is_nan() {
            f32::INFINITY
        } else {
            m.max(d)
        }
    })
}

/// `tensor` on `device`, through the host (works between any two backends).
pub fn to_device<const D: usize>(tensor: Tensor<D>, device: &Device) -> Tensor<D> {
    Tensor::from_data(tensor.into_data(), device)
}

/// An integer tensor on `device`, through the host.
pub fn int_to_device<const D: usize>(tensor: Tensor<D, Int>, device: &Device) -> Tensor<D, Int> {
    Tensor::from_data(tensor.into_data(), device)
}

/// Streams `inputs` (frame `[B,3,H,W]`, flow `[B,2,H,W]` pairs, on `model`'s device) through
/// `model` and through a copy of it on `other`, each with its own fresh state, and returns
/// the differences of every step's outputs (so the second step exercises the recurrent state).
pub fn step_agreement(
    model: &SceneFilter,
    other: &Device,
    inputs: &[(Tensor<4>, Tensor<4>)],
) -> Result<Vec<StepDiff>> {
    let copy = model.clone().to_device(other);
    let (mut state, mut copy_state) = (State::new(), State::new());
    let mut diffs = Vec::with_capacity(inputs.len());
    for (frame, flow) in inputs {
        let a = model.step(&mut state, frame.clone(), flow.clone())?;
        let b = copy.step(
            &mut copy_state,
            to_device(frame.clone(), other),
            to_device(flow.clone(), other),
        )?;
        diffs.push(StepDiff {
            pose: max_abs_diff(a.pose, b.pose),
            depth: max_abs_diff(a.depth, b.depth),
            segmentation: max_abs_diff(a.segmentation, b.segmentation),
        });
    }
    Ok(diffs)
}

/// `steps` burn training steps (forward over the clip, losses, backward, Adam at `lr`) of a
/// copy of `model` on `device` (made an autodiff device here), on a copy of the clip
/// (`frames` `[B,T,3,H,W]`, `flows` `[B,T,2,H,W]`, `targets`): the losses of each step.
#[allow(clippy::too_many_arguments)]
pub fn train_losses(
    model: &SceneFilter,
    device: &Device,
    frames: &Tensor<5>,
    flows: &Tensor<5>,
    targets: &Targets,
    loss: &LossConfig,
    steps: usize,
    lr: f64,
) -> Result<Vec<LossValues>> {
    let ad = device.clone().autodiff();
    // `to_device` keeps the parameters' autodiff association (none, from a plain device):
    // `train` turns gradient tracking on for the training copy.
    let mut model = model.clone().to_device(&ad).train();
    let frames = to_device(frames.clone(), &ad);
    let flows = to_device(flows.clone(), &ad);
    let targets = Targets {
        segmentation: int_to_device(targets.segmentation.clone(), &ad),
        depth: to_device(targets.depth.clone(), &ad),
        pose: to_device(targets.pose.clone(), &ad),
    };
    let mut optimizer = AdamConfig::new().init();
    let mut values = Vec::with_capacity(steps);
    for _ in 0..steps {
        let out = model.forward_sequence(frames.clone(), flows.clone())?;
        let losses = loss.compute(&out, &targets)?;
        values.push(losses.values());
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        model = optimizer.step(lr, model, grads);
    }
    Ok(values)
}

/// The largest relative difference `|a - b| / max(|b|, 1e-6)` between two runs' losses
/// (total, segmentation, depth, pose of every step); infinity where the step counts differ.
pub fn max_rel_loss_diff(a: &[LossValues], b: &[LossValues]) -> f32 {
    if a.len() != b.len() {
        return f32::INFINITY;
    }
    let rel = |x: f32, y: f32| {
        let d = (x - y).abs() / y.abs().max(1e-6);
        if d.is_nan() {
            f32::INFINITY
        } else {
            d
        }
    };
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| {
        m.max(rel(x.total, y.total))
            .max(rel(x.segmentation, y.segmentation))
            .max(rel(x.depth, y.depth))
            .max(rel(x.pose, y.pose))
    })
}
