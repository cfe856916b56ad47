//! Clips of the data module ([`Clip`]) stacked into the network's input tensors and the loss
//! targets, and the network's outputs read back into plain per-clip buffers for the metrics.

use burn::prelude::*;
use burn::tensor::Int;

use crate::error::{Result, TrainError};
use scenefilter_data::carla::Clip;
use scenefilter_net::backend::{
    int_tensor_from_vec, int_tensor_to_vec, tensor_from_vec, tensor_to_vec,
};
use scenefilter_net::loss::Targets;
use scenefilter_net::SequenceOutput;

/// A batch of clips as tensors.
#[derive(Clone, Debug)]
pub struct Batch {
    /// Frames `[B,T,3,H,W]` in [0,1].
    pub frames: Tensor<5>,
    /// Flows `[B,T,2,H,W]` in pixels.
    pub flows: Tensor<5>,
    /// Ground truth.
    pub targets: Targets,
}

/// Stacks `clips` (all of one size) into a batch on `device`.
pub fn make_batch(clips: &[Clip], device: &Device) -> Result<Batch> {
    let first = clips.first().ok_or_else(|| TrainError::Config {
        field: "batch".into(),
        reason: "a batch needs at least one clip".into(),
    })?;
    let (b, t, h, w) = (clips.len(), first.frames, first.height, first.width);
    for c in clips {
        if (c.frames, c.height, c.width) != (t, h, w) {
            return Err(TrainError::Config {
                field: "batch".into(),
                reason: format!(
                    "clip {} is {}x{}x{} but the batch is {t}x{h}x{w}",
                    c.key, c.frames, c.height, c.width
                ),
            });
        }
    }
    let mut images = Vec::with_capacity(b * t * 3 * h * w);
    let mut flows = Vec::with_capacity(b * t * 2 * h * w);
    let mut ids = Vec::with_capacity(b * t * h * w);
    let mut depth = Vec::with_capacity(b * t * h * w);
    let mut pose = Vec::with_capacity(b * t * 6);
    for c in clips {
        images.extend_from_slice(&c.images);
        flows.extend_from_slice(&c.flows);
        ids.extend(c.class_ids.iter().map(|&i| i64::from(i)));
        depth.extend_from_slice(&c.depth_m);
        for m in c.relative_motion_6dof() {
            pose.extend(m.iter().map(|&v| v as f32));
        }
    }
    Ok(Batch {
        frames: tensor_from_vec("clip.images", images, [b, t, 3, h, w], device)?,
        flows: tensor_from_vec("clip.flows", flows, [b, t, 2, h, w], device)?,
        targets: Targets {
            segmentation: int_tensor_from_vec("clip.class_ids", ids, [b, t, h, w], device)?,
            depth: tensor_from_vec("clip.depth_m", depth, [b, t, 1, h, w], device)?,
            pose: tensor_from_vec("clip.relative_motion", pose, [b, t, 6], device)?,
        },
    })
}

/// The network's outputs for one clip as plain buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipPrediction {
    /// Frames, height, width.
    pub frames: usize,
    pub height: usize,
    pub width: usize,
    /// Arg-max class id `[T,H,W]`.
    pub class_ids: Vec<u8>,
    /// Depth in metres `[T,H,W]`.
    pub depth_m: Vec<f32>,
    /// Relative motion per frame (frame 0 identity).
    pub motion: Vec<[f32; 6]>,
}

/// Splits a batch's outputs into one [`ClipPrediction`] per clip (reads them off the device).
pub fn predictions(output: &SequenceOutput) -> Vec<ClipPrediction> {
    let [b, t, _, h, w] = output.segmentation.dims();
    let ids: Tensor<4, Int> = output.segmentation.clone().argmax(2).reshape([b, t, h, w]);
    let (ids, _) = int_tensor_to_vec(ids);
    let (depth, _) = tensor_to_vec(output.depth.clone());
    let (pose, _) = tensor_to_vec(output.pose.clone());
    let n = t * h * w;
    (0..b)
        .map(|i| ClipPrediction {
            frames: t,
            height: h,
            width: w,
            class_ids: ids[i * n..(i + 1) * n]
                .iter()
                .map(|&c| c.clamp(0, 255) as u8)
                .collect(),
            depth_m: depth[i * n..(i + 1) * n].to_vec(),
            motion: pose[i * t * 6..(i + 1) * t * 6]
                .chunks_exact(6)
                .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5]])
                .collect(),
        })
        .collect()
}
