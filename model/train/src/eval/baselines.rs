//! The trivial baselines the network must beat: the majority class, the mean depth and zero
//! motion, with statistics from the training split where there is one.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::accumulator::{MetricsAccumulator, Summary, DEPTH_EVAL_MAX_M, DEPTH_EVAL_MIN_M};
use super::clips::flow_valid_masks;
use crate::error::Result;
use scenefilter_data::carla::ClipDataset;

/// Statistics of a split for the trivial baselines.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct BaselineStats {
    /// The most frequent class.
    pub majority_class: u8,
    /// Mean depth of pixels in the evaluation range, metres.
    pub mean_depth_m: f32,
    /// Where the statistics come from (`train` split or, without one, the evaluated split).
    pub source: String,
    /// Clips they were computed on.
    pub clips: usize,
}

/// Majority class and mean depth over `max_clips` clips spread evenly over `dataset`.
pub fn baseline_stats(
    dataset: &ClipDataset,
    max_clips: usize,
    source: &str,
) -> Result<BaselineStats> {
    let mut counts = [0u64; 256];
    let (mut depth_sum, mut depth_n) = (0f64, 0u64);
    let n = dataset.len().min(max_clips);
    // Clips spread evenly over the split, so every town counts.
    for k in 0..n {
        let clip = dataset.get(k * dataset.len() / n)?;
        for &c in &clip.class_ids {
            counts[c as usize] += 1;
        }
        for &d in &clip.depth_m {
            let d = f64::from(d);
            if d > DEPTH_EVAL_MIN_M && d <= DEPTH_EVAL_MAX_M {
                depth_sum += d;
                depth_n += 1;
            }
        }
    }
    let majority_class = (0..256).max_by_key(|&c| counts[c]).unwrap_or(0) as u8;
    Ok(BaselineStats {
        majority_class,
        mean_depth_m: (depth_sum / depth_n.max(1) as f64) as f32,
        source: source.to_string(),
        clips: n,
    })
}

/// The baselines' summaries over every clip of `dataset`: `majority_class` (segmentation,
/// temporal consistency), `mean_depth` and `zero_motion`.
pub fn baseline_summaries(
    dataset: &ClipDataset,
    stats: &BaselineStats,
) -> Result<BTreeMap<String, Summary>> {
    let mut majority = MetricsAccumulator::new();
    let mut mean_depth = MetricsAccumulator::new();
    let mut zero_motion = MetricsAccumulator::new();
    for i in 0..dataset.len() {
        let clip = dataset.get(i)?;
        let n = clip.class_ids.len();
        let constant = vec![stats.majority_class; n];
        majority.add_segmentation(&clip.class_ids, &constant);
        let valid = flow_valid_masks(dataset, i)?;
        majority.add_temporal(
            &constant,
            &clip.flows,
            valid.as_deref(),
            clip.frames,
            clip.height,
            clip.width,
        );
        majority.clips += 1;
        mean_depth.add_depth(&clip.depth_m, &vec![stats.mean_depth_m; n]);
        mean_depth.clips += 1;
        zero_motion.add_trajectory(&clip.poses, &vec![[0.0; 6]; clip.frames]);
        zero_motion.clips += 1;
    }
    let mut baselines = BTreeMap::new();
    let mut majority_summary = majority.finish();
    majority_summary.per_class.clear();
    baselines.insert("majority_class".to_string(), majority_summary);
    baselines.insert("mean_depth".to_string(), mean_depth.finish());
    baselines.insert("zero_motion".to_string(), zero_motion.finish());
    Ok(baselines)
}

/// Whether the model beats every baseline on each task (all of that task's headline metrics:
/// mAcc, mIoU, pixel accuracy; AbsRel, RMSE, delta1; ATE, RPE t, RPE r).
pub fn beats_baselines(
    m: &Summary,
    baselines: &BTreeMap<String, Summary>,
) -> BTreeMap<String, bool> {
    let mut beats = BTreeMap::new();
    let maj = &baselines["majority_class"];
    beats.insert(
        "segmentation".to_string(),
        better(m.macc, maj.macc, true)
            && better(m.miou, maj.miou, true)
            && better(m.pixel_acc, maj.pixel_acc, true),
    );
    let md = &baselines["mean_depth"];
    beats.insert(
        "depth".to_string(),
        better(m.depth_abs_rel, md.depth_abs_rel, false)
            && better(m.depth_rmse, md.depth_rmse, false)
            && better(m.delta1, md.delta1, true),
    );
    let zm = &baselines["zero_motion"];
    beats.insert(
        "pose".to_string(),
        better(m.ate_m, zm.ate_m, false)
            && better(m.rpe_trans_m, zm.rpe_trans_m, false)
            && better(m.rpe_rot_deg, zm.rpe_rot_deg, false),
    );
    beats
}

fn better(model: Option<f64>, baseline: Option<f64>, higher_is_better: bool) -> bool {
    match (model, baseline) {
        (Some(m), Some(b)) => {
            if higher_is_better {
                m > b
            } else {
                m < b
            }
        }
        _ => false,
    }
}
