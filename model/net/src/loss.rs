//! The training losses, as the design gives them, each reported separately and summed with
//! weights:
//! - segmentation: cross-entropy with optional class weights and an ignore index (PyTorch's
//!   semantics: the weighted mean over non-ignored pixels);
//! - depth: log-depth L1, `mean |log(max(y, eps)) - log(max(y_hat, eps))|`;
//! - pose: MSE on the relative motion, translation plus `rotation_weight` times rotation
//!   (frames 1.. only: frame 0 is identity by construction).

use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use burn::tensor::Int;

use crate::error::{ModelError, Result};
use crate::scene_filter::SequenceOutput;

/// Weights and options of the losses.
#[derive(Config, Debug)]
pub struct LossConfig {
    /// Weight of the segmentation loss in the total.
    #[config(default = 1.0)]
    pub segmentation_weight: f64,
    /// Weight of the depth loss in the total.
    #[config(default = 1.0)]
    pub depth_weight: f64,
    /// Weight of the pose loss in the total.
    #[config(default = 1.0)]
    pub pose_weight: f64,
    /// Weight of the rotation error relative to translation inside the pose loss.
    #[config(default = 1.0)]
    pub rotation_weight: f64,
    /// Per-class weights of the cross-entropy (length = number of classes).
    #[config(default = "None")]
    pub class_weights: Option<Vec<f32>>,
    /// Class id whose pixels take no part in the segmentation loss.
    #[config(default = "None")]
    pub ignore_index: Option<usize>,
    /// Depth clamp before the log, metres.
    #[config(default = 1e-3)]
    pub depth_eps: f64,
}

/// Ground truth of a clip.
#[derive(Clone, Debug)]
pub struct Targets {
    /// Class id per pixel `[B,T,H,W]`.
    pub segmentation: Tensor<4, Int>,
    /// Depth in metres `[B,T,1,H,W]`.
    pub depth: Tensor<5>,
    /// Relative motion `[B,T,6]` (t vs t-1; zeros at t=0), as `crate::pose::relative_motions`.
    pub pose: Tensor<3>,
}

/// Each loss (a one-element tensor, differentiable) and their weighted sum.
#[derive(Clone, Debug)]
pub struct Losses {
    /// Weighted sum: what to call `backward` on.
    pub total: Tensor<1>,
    /// Cross-entropy.
    pub segmentation: Tensor<1>,
    /// Log-depth L1.
    pub depth: Tensor<1>,
    /// Pose MSE (translation + rotation_weight * rotation).
    pub pose: Tensor<1>,
}

/// [`Losses`] read back as numbers, for logs and plots.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LossValues {
    /// Weighted sum.
    pub total: f32,
    /// Cross-entropy.
    pub segmentation: f32,
    /// Log-depth L1.
    pub depth: f32,
    /// Pose MSE.
    pub pose: f32,
}

fn scalar(t: &Tensor<1>) -> f32 {
    t.clone().into_scalar::<f32>()
}

impl Losses {
    /// The losses as numbers (reads them from the device).
    pub fn values(&self) -> LossValues {
        LossValues {
            total: scalar(&self.total),
            segmentation: scalar(&self.segmentation),
            depth: scalar(&self.depth),
            pose: scalar(&self.pose),
        }
    }
}

/// Cross-entropy of `logits` `[N,C,H,W]` against class ids `[N,H,W]`: the mean over pixels of
/// `-w[y] log softmax(logits)[y]` divided by the mean of `w[y]`, pixels of `ignore_index`
/// excluded (PyTorch `F.cross_entropy(weight=, ignore_index=)`). Zero when every pixel is
/// ignored. Ids must lie in `[0, C)` (or equal `ignore_index`).
pub fn cross_entropy(
    logits: Tensor<4>,
    target: Tensor<3, Int>,
    class_weights: Option<&[f32]>,
    ignore_index: Option<usize>,
) -> Tensor<1> {
    let [n, c, h, w] = logits.dims();
    let device = logits.device();
    let log_p = log_softmax(logits, 1);
    let target = target.reshape([n, 1, h, w]);
    let (safe_target, valid) = match ignore_index {
        Some(ignore) => {
            let ignored = target.clone().equal_elem(ignore as i64);
            (
                target.mask_fill(ignored.clone(), 0),
                ignored.bool_not().float(),
            )
        }
        None => (target, Tensor::<4>::ones([n, 1, h, w], &device)),
    };
    let nll = log_p.gather(1, safe_target.clone()).neg();
    let weight = match class_weights {
        Some(weights) => {
            assert_eq!(weights.len(), c, "class_weights needs one weight per class");
            Tensor::<1>::from_floats(weights, &device)
                .select(0, safe_target.reshape([n * h * w]))
                .reshape([n, 1, h, w])
                * valid
        }
        None => valid,
    };
    let denominator = weight.clone().sum().clamp_min(1e-12);
    (nll * weight).sum() / denominator
}

/// `mean |log(max(target, eps)) - log(max(pred, eps))|` over all elements.
pub fn log_depth_l1<const D: usize>(pred: Tensor<D>, target: Tensor<D>, eps: f64) -> Tensor<1> {
    (target.clamp_min(eps).log() - pred.clamp_min(eps).log())
        .abs()
        .mean()
}

/// Pose MSE on `[B,T,6]`: mean squared translation error + `rotation_weight` * mean squared
/// axis-angle error, over frames 1.. (all frames when T is 1).
pub fn pose_mse(pred: Tensor<3>, target: Tensor<3>, rotation_weight: f64) -> Tensor<1> {
    let [_, t, _] = pred.dims();
    let (pred, target) = if t > 1 {
        (pred.slice(s![.., 1..]), target.slice(s![.., 1..]))
    } else {
        (pred, target)
    };
    let diff = (pred - target).powi_scalar(2);
    let translation = diff.clone().slice(s![.., .., 0..3]).mean();
    let rotation = diff.slice(s![.., .., 3..6]).mean();
    translation + rotation.mul_scalar(rotation_weight)
}

impl LossConfig {
    /// All losses of a clip's outputs against its targets. Checks shapes and class ids and
    /// returns an error naming the target at fault.
    pub fn compute(&self, output: &SequenceOutput, targets: &Targets) -> Result<Losses> {
        let [b, t, c, h, w] = output.segmentation.dims();
        if targets.segmentation.dims() != [b, t, h, w] {
            return Err(ModelError::Shape {
                name: "targets.segmentation",
                expected: format!("[{b}, {t}, {h}, {w}]"),
                actual: targets.segmentation.dims().to_vec(),
            });
        }
        if targets.depth.dims() != output.depth.dims() {
            return Err(ModelError::Shape {
                name: "targets.depth",
                expected: format!("{:?}", output.depth.dims()),
                actual: targets.depth.dims().to_vec(),
            });
        }
        if targets.pose.dims() != output.pose.dims() {
            return Err(ModelError::Shape {
                name: "targets.pose",
                expected: format!("{:?}", output.pose.dims()),
                actual: targets.pose.dims().to_vec(),
            });
        }
        if let Some(weights) = &self.class_weights {
            if weights.len() != c {
                return Err(ModelError::Config {
                    field: "class_weights",
                    reason: format!("{} weights for {c} classes", weights.len()),
                });
            }
        }
        // Class ids out of range would index outside the logits: check them here.
        let ids = targets.segmentation.clone();
        let min = ids.clone().min().into_scalar::<i64>();
        let ignored = self.ignore_index.map(|i| i as i64);
        let max = match ignored {
            Some(i) => ids
                .clone()
                .mask_fill(ids.clone().equal_elem(i), 0)
                .max()
                .into_scalar::<i64>(),
            None => ids.max().into_scalar::<i64>(),
        };
        if min < 0 && Some(min) != ignored || max >= c as i64 {
            return Err(ModelError::Shape {
                name: "targets.segmentation",
                expected: format!("class ids in [0, {c})"),
                actual: vec![min.max(0) as usize, max.max(0) as usize],
            });
        }
        let segmentation = cross_entropy(
            output.segmentation.clone().reshape([b * t, c, h, w]),
            targets.segmentation.clone().reshape([b * t, h, w]),
            self.class_weights.as_deref(),
            self.ignore_index,
        );
        let depth = log_depth_l1(output.depth.clone(), targets.depth.clone(), self.depth_eps);
        let pose = pose_mse(
            output.pose.clone(),
            targets.pose.clone(),
            self.rotation_weight,
        );
        let total = segmentation.clone().mul_scalar(self.segmentation_weight)
            + depth.clone().mul_scalar(self.depth_weight)
            + pose.clone().mul_scalar(self.pose_weight);
        Ok(Losses {
            total,
            segmentation,
            depth,
            pose,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device() -> Device {
        crate::backend::default_device()
    }

    fn close(a: f32, b: f32) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }

    #[test]
    fn cross_entropy_of_a_hand_computed_case() {
        let d = device();
        // One image of 1x2 pixels, 2 classes. Pixel 0 logits (0, 0), truth 0: -ln 0.5.
        // Pixel 1 logits (ln 3, 0) -> p = (0.75, 0.25), truth 1: -ln 0.25.
        let logits = Tensor::<4>::from_floats([[[[0.0, 3f32.ln()]], [[0.0, 0.0]]]], &d);
        let target = Tensor::<3, Int>::from_ints([[[0, 1]]], &d);
        let plain = cross_entropy(logits.clone(), target.clone(), None, None);
        close(scalar(&plain), (-(0.5f32.ln()) - 0.25f32.ln()) / 2.0);
        // Class weights (1, 3): (1 * ln2 + 3 * ln4) / (1 + 3).
        let weighted = cross_entropy(logits.clone(), target.clone(), Some(&[1.0, 3.0]), None);
        close(scalar(&weighted), (2f32.ln() + 3.0 * 4f32.ln()) / 4.0);
        // Ignore class 1: only pixel 0 counts.
        let ignored = cross_entropy(logits.clone(), target, None, Some(1));
        close(scalar(&ignored), 2f32.ln());
        // Everything ignored: zero, not NaN.
        let all = Tensor::<3, Int>::from_ints([[[1, 1]]], &d);
        close(scalar(&cross_entropy(logits, all, None, Some(1))), 0.0);
    }

    #[test]
    fn log_depth_l1_of_a_hand_computed_case() {
        let d = device();
        // |ln 2 - ln 1| = ln 2, |ln 10 - ln 10| = 0, and a clamped pair: target 0 -> eps 0.5,
        // pred 1: |ln 0.5 - ln 1| = ln 2.
        let pred = Tensor::<1>::from_floats([1.0, 10.0, 1.0], &d);
        let target = Tensor::<1>::from_floats([2.0, 10.0, 0.0], &d);
        close(
            scalar(&log_depth_l1(pred, target, 0.5)),
            2.0 * 2f32.ln() / 3.0,
        );
    }

    #[test]
    fn pose_mse_skips_the_first_frame_and_weights_rotation() {
        let d = device();
        let pred = Tensor::<3>::from_floats(
            [[
                [5.0, 5.0, 5.0, 5.0, 5.0, 5.0],
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.3],
            ]],
            &d,
        );
        let target = Tensor::<3>::zeros([1, 2, 6], &d);
        // Translation: (1 + 0 + 0) / 3; rotation: 0.09 / 3, weighted by 10.
        close(
            scalar(&pose_mse(pred, target, 10.0)),
            1.0 / 3.0 + 10.0 * 0.09 / 3.0,
        );
    }

    #[test]
    fn total_is_the_weighted_sum_and_bad_ids_are_refused() {
        let d = device();
        let output = SequenceOutput {
            segmentation: Tensor::zeros([1, 2, 3, 2, 2], &d),
            depth: Tensor::ones([1, 2, 1, 2, 2], &d),
            pose: Tensor::zeros([1, 2, 6], &d),
        };
        let targets = Targets {
            segmentation: Tensor::zeros([1, 2, 2, 2], &d),
            depth: Tensor::ones([1, 2, 1, 2, 2], &d).mul_scalar(std::f32::consts::E),
            pose: Tensor::ones([1, 2, 6], &d),
        };
        let config = LossConfig::new()
            .with_segmentation_weight(2.0)
            .with_depth_weight(3.0)
            .with_pose_weight(0.5);
        let v = config.compute(&output, &targets).unwrap().values();
        close(v.segmentation, 3f32.ln());
        close(v.depth, 1.0);
        close(v.pose, 2.0);
        close(v.total, 2.0 * 3f32.ln() + 3.0 + 1.0);
        let bad = Targets {
            segmentation: Tensor::ones([1, 2, 2, 2], &d).mul_scalar(3),
            ..targets
        };
        let err = config.compute(&output, &bad).unwrap_err().to_string();
        assert!(err.contains("targets.segmentation"), "{err}");
    }
}
