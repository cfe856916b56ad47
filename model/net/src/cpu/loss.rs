//! The three training losses of [`crate::loss::LossConfig`] on plain buffers, with their
//! gradients: cross-entropy (class weights, ignore index, PyTorch's weighted mean), log-depth
//! L1 (through the depth head's `exp(clamp(x))`), pose MSE over frames 1.. with the rotation
//! weight, and the weighted total. Same formulas as `loss.rs`, so the values match burn's.

use rayon::prelude::*;

use super::kernels::exp_approx;
use crate::loss::{LossConfig, LossValues};

/// The gradients of the total loss with respect to the network's raw outputs.
pub struct OutputGrads {
    /// d total / d logits, per frame `[C, H*W]`.
    pub logits: Vec<Vec<f32>>,
    /// d total / d depth-head output (before clamp and exp), per frame `[H*W]`.
    pub depth_pre: Vec<Vec<f32>>,
    /// d total / d pose (frames of the clip, 6 each; frame 0's is zero).
    pub pose: Vec<[f32; 6]>,
}

/// Losses and their gradients. `logits[t]` is `[C, hw]`, `depth_pre[t]` the head output
/// before the clamp, `depth[t]` the depth in metres, `pose[t]` the masked pose.
#[allow(clippy::too_many_arguments)]
pub fn losses_and_grads(
    config: &LossConfig,
    logits: &[Vec<f32>],
    classes: usize,
    class_ids: &[u8],
    depth_pre: &[Vec<f32>],
    depth: &[Vec<f32>],
    depth_lo: f32,
    depth_hi: f32,
    target_depth: &[f32],
    pose: &[[f32; 6]],
    target_pose: &[f32],
) -> (LossValues, OutputGrads) {
    let t = logits.len();
    let hw = logits[0].len() / classes;
    // The weight of class y, None where y is the ignored index.
    let weight = |y: usize| -> Option<f32> {
        let w = || config.class_weights.as_ref().map_or(1.0, |w| w[y]);
        (config.ignore_index != Some(y)).then(w)
    };

    // Cross-entropy: sum(w nll) / sum(w), the gradient w (softmax - onehot) from the same
    // pass, scaled once sum(w) is known.
    let per_frame: Vec<(f64, f64, Vec<f32>)> = (0..t)
        .into_par_iter()
        .map(|f| {
            cross_entropy(
                &logits[f],
                &class_ids[f * hw..(f + 1) * hw],
                classes,
                weight,
            )
        })
        .collect();
    let num: f64 = per_frame.iter().map(|v| v.0).sum();
    let den: f64 = per_frame.iter().map(|v| v.1).sum::<f64>().max(1e-12);
    let seg = (num / den) as f32;
    let seg_scale = (config.segmentation_weight / den) as f32;
    let g_logits: Vec<Vec<f32>> = per_frame
        .into_iter()
        .map(|(_, _, mut g)| {
            g.par_iter_mut().for_each(|v| *v *= seg_scale);
            g
        })
        .collect();

    // Log-depth L1: mean |ln max(y, eps) - ln max(d, eps)|, d = exp(clamp(x, lo, hi)).
    let eps = config.depth_eps as f32;
    let n_depth = (t * hw) as f64;
    let depth_scale = (config.depth_weight / n_depth) as f32;
    let mut depth_sum = 0.0f64;
    let mut g_depth = Vec::with_capacity(t);
    for f in 0..t {
        let target = &target_depth[f * hw..(f + 1) * hw];
        let (d, x) = (&depth[f], &depth_pre[f]);
        let mut g = vec![0.0f32; hw];
        // Partial sums collected in order, then added in order (deterministic).
        let sums: Vec<f64> = g
            .par_chunks_mut(4096)
            .enumerate()
            .map(|(ci, gc)| {
                let mut s = 0.0f64;
                for (j, gv) in gc.iter_mut().enumerate() {
                    let p = ci * 4096 + j;
                    let diff = target[p].max(eps).ln() - d[p].max(eps).ln();
                    s += diff.abs() as f64;
                    // d|a - ln max(d, eps)| / dd = -sign(diff) / d where d >= eps; then
                    // dd/dx = d where lo <= x <= hi.
                    let sign = if diff > 0.0 {
                        1.0
                    } else if diff < 0.0 {
                        -1.0
                    } else {
                        0.0
                    };
                    let gd = if d[p] >= eps {
                        -sign * depth_scale / d[p]
                    } else {
                        0.0
                    };
                    *gv = if x[p] >= depth_lo && x[p] <= depth_hi {
                        gd * d[p]
                    } else {
                        0.0
                    };
                }
                s
            })
            .collect();
        depth_sum += sums.iter().sum::<f64>();
        g_depth.push(g);
    }
    let depth_loss = (depth_sum / n_depth) as f32;

    // Pose MSE over frames 1.. (all frames when the clip has one).
    let first = if t > 1 { 1 } else { 0 };
    let count = ((t - first) * 3) as f32;
    let rw = config.rotation_weight as f32;
    let (mut tr, mut rot) = (0.0f64, 0.0f64);
    let mut g_pose = vec![[0.0f32; 6]; t];
    let pw = config.pose_weight as f32;
    for f in first..t {
        for k in 0..6 {
            let diff = pose[f][k] - target_pose[f * 6 + k];
            if k < 3 {
                tr += (diff * diff) as f64;
                g_pose[f][k] = pw * 2.0 * diff / count;
            } else {
                rot += (diff * diff) as f64;
                g_pose[f][k] = pw * rw * 2.0 * diff / count;
            }
        }
    }
    let pose_loss = (tr / count as f64 + config.rotation_weight * rot / count as f64) as f32;
    let total = (config.segmentation_weight * seg as f64
        + config.depth_weight * depth_loss as f64
        + config.pose_weight * pose_loss as f64) as f32;
    (
        LossValues {
            total,
            segmentation: seg,
            depth: depth_loss,
            pose: pose_loss,
        },
        OutputGrads {
            logits: g_logits,
            depth_pre: g_depth,
            pose: g_pose,
        },
    )
}

/// Pixels per block of [`cross_entropy`]: each class plane is read a block at a time, so the
/// max, the exponentials and the sums run along contiguous runs of pixels.
const CE_BLOCK: usize = 512;

/// The cross-entropy of one frame's logits `l` `[classes, hw]` against `ids` `[hw]`: the sum of
/// the pixels' weighted negative log-likelihoods (log-softmax shifted by the max), the sum of
/// their weights, and the former's gradient `w (softmax - onehot)` (zero where ignored).
fn cross_entropy(
    l: &[f32],
    ids: &[u8],
    classes: usize,
    weight: impl Fn(usize) -> Option<f32>,
) -> (f64, f64, Vec<f32>) {
    let hw = ids.len();
    let mut g = vec![0.0f32; classes * hw];
    let (mut num, mut den) = (0.0f64, 0.0f64);
    let mut block = vec![0.0f32; 3 * CE_BLOCK];
    for p0 in (0..hw).step_by(CE_BLOCK) {
        let n = CE_BLOCK.min(hw - p0);
        let (m, rest) = block.split_at_mut(CE_BLOCK);
        let (s, k) = rest.split_at_mut(CE_BLOCK);
        let (m, s, k) = (&mut m[..n], &mut s[..n], &mut k[..n]);
        m.copy_from_slice(&l[p0..p0 + n]);
        for c in 1..classes {
            m.iter_mut()
                .zip(&l[c * hw + p0..][..n])
                .for_each(|(m, &v)| *m = m.max(v));
        }
        s.fill(0.0);
        for c in 0..classes {
            let (gc, lc) = (&mut g[c * hw + p0..][..n], &l[c * hw + p0..][..n]);
            for (((g, &v), &m), s) in gc.iter_mut().zip(lc).zip(&*m).zip(s.iter_mut()) {
                *g = exp_approx(v - m);
                *s += *g;
            }
        }
        for (j, k) in k.iter_mut().enumerate() {
            let y = ids[p0 + j] as usize;
            *k = match weight(y) {
                Some(w) => {
                    num -= (w * (l[y * hw + p0 + j] - m[j] - s[j].ln())) as f64;
                    den += w as f64;
                    w / s[j]
                }
                None => 0.0,
            };
        }
        for c in 0..classes {
            let gc = &mut g[c * hw + p0..][..n];
            gc.iter_mut().zip(&*k).for_each(|(g, &k)| *g *= k);
        }
        for j in 0..n {
            let y = ids[p0 + j] as usize;
            if let Some(w) = weight(y) {
                g[y * hw + p0 + j] -= w;
            }
        }
    }
    (num, den, g)
}
