//! Metric sums over clips ([`MetricsAccumulator`]) in a form that can be saved inside a
//! training checkpoint, so a resumed epoch reports exactly what an uninterrupted one would,
//! and the [`Summary`] of a split they give. The metric functions are
//! `scenefilter_data::metrics`'.

use serde::{Deserialize, Serialize};

use crate::batch::ClipPrediction;
use scenefilter_data::carla::Clip;
use scenefilter_data::metrics::{
    ate, rpe, temporal_consistency, ConfusionMatrix, DepthAccumulator,
};
use scenefilter_data::palette::{class_name, NUM_CLASSES};
use scenefilter_data::pose::compose_trajectory;
use scenefilter_net::loss::LossValues;

/// Depth metrics count pixels whose truth lies in `(DEPTH_EVAL_MIN_M, DEPTH_EVAL_MAX_M]`: the
/// project's one range ([`scenefilter_data::metrics::DEPTH_MIN_M`]), which the node's scoring and
/// `run_summary` use too.
pub const DEPTH_EVAL_MIN_M: f64 = scenefilter_data::metrics::DEPTH_MIN_M;
/// Upper end of the depth evaluation range, metres.
pub const DEPTH_EVAL_MAX_M: f64 = scenefilter_data::metrics::DEPTH_MAX_M;

/// Metric sums over clips, serialisable (it lives in training checkpoints). Each task is
/// optional: a baseline that predicts only depth reports only depth.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct MetricsAccumulator {
    /// Clips added.
    pub clips: usize,
    /// Confusion counts `truth * n + pred` (empty until segmentation is added).
    pub confusion: Vec<u64>,
    /// Classes of the confusion matrix.
    pub num_classes: usize,
    /// Pixel-weighted sums of abs_rel, sq_rel, rmse^2, rmse_log^2, delta1..3.
    pub depth_sums: [f64; 7],
    /// Depth pixels counted.
    pub depth_count: u64,
    /// Sum over clips of ATE^2 x poses, and the poses counted.
    pub ate_sq_sum: f64,
    pub ate_count: u64,
    /// Sums over clips of RPE^2 x steps (translation, rotation in rad), and the steps.
    pub rpe_trans_sq_sum: f64,
    pub rpe_rot_sq_sum: f64,
    pub rpe_count: u64,
    /// Sum of per-frame-pair temporal consistencies, and the pairs counted.
    pub temporal_sum: f64,
    pub temporal_count: u64,
    /// Clip-weighted sums of the losses, and the clips counted.
    pub loss_sums: [f64; 4],
    pub loss_clips: u64,
}

/// Per-class segmentation scores.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ClassScore {
    /// Class id (0..22).
    pub id: usize,
    /// CARLA's name of the class.
    pub name: String,
    /// IoU; `None` when the class is absent from truth and prediction.
    pub iou: Option<f64>,
    /// Accuracy (recall); `None` when absent from the truth.
    pub accuracy: Option<f64>,
    /// Ground-truth pixels of the class.
    pub truth_pixels: u64,
}

/// The metrics of a split, with the report's key names.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub clips: usize,
    pub macc: Option<f64>,
    pub miou: Option<f64>,
    pub pixel_acc: Option<f64>,
    pub depth_abs_rel: Option<f64>,
    pub depth_sq_rel: Option<f64>,
    pub depth_rmse: Option<f64>,
    pub depth_rmse_log: Option<f64>,
    pub delta1: Option<f64>,
    pub delta2: Option<f64>,
    pub delta3: Option<f64>,
    pub ate_m: Option<f64>,
    pub rpe_trans_m: Option<f64>,
    pub rpe_rot_deg: Option<f64>,
    pub temporal_consistency: Option<f64>,
    pub loss_total: Option<f64>,
    pub loss_segmentation: Option<f64>,
    pub loss_depth: Option<f64>,
    pub loss_pose: Option<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_class: Vec<ClassScore>,
}

impl Summary {
    /// A value by its report key (`macc`, `depth_rmse`, `loss_total`, ...).
    pub fn value(&self, key: &str) -> Option<f64> {
        match key {
            "macc" => self.macc,
            "miou" => self.miou,
            "pixel_acc" => self.pixel_acc,
            "depth_abs_rel" => self.depth_abs_rel,
            "depth_sq_rel" => self.depth_sq_rel,
            "depth_rmse" => self.depth_rmse,
            "depth_rmse_log" => self.depth_rmse_log,
            "delta1" => self.delta1,
            "delta2" => self.delta2,
            "delta3" => self.delta3,
            "ate_m" => self.ate_m,
            "rpe_trans_m" => self.rpe_trans_m,
            "rpe_rot_deg" => self.rpe_rot_deg,
            "temporal_consistency" => self.temporal_consistency,
            "loss_total" => self.loss_total,
            "loss_segmentation" => self.loss_segmentation,
            "loss_depth" => self.loss_depth,
            "loss_pose" => self.loss_pose,
            _ => None,
        }
    }
}

impl MetricsAccumulator {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one clip's label maps (`[T,H,W]` ids, any length as long as both agree).
    pub fn add_segmentation(&mut self, truth: &[u8], pred: &[u8]) {
        if self.confusion.is_empty() {
            self.num_classes = NUM_CLASSES;
            self.confusion = vec![0; NUM_CLASSES * NUM_CLASSES];
        }
        let mut m = ConfusionMatrix::new(self.num_classes);
        m.add(truth, pred, None);
        let n = self.num_classes;
        for t in 0..n {
            for p in 0..n {
                self.confusion[t * n + p] += m.count(t, p);
            }
        }
    }

    /// Adds one clip's depth maps (metres).
    pub fn add_depth(&mut self, truth: &[f32], pred: &[f32]) {
        let mut acc = DepthAccumulator::standard();
        acc.add(truth, pred);
        let m = acc.finish();
        let n = m.count as f64;
        let s = &mut self.depth_sums;
        s[0] += m.abs_rel * n;
        s[1] += m.sq_rel * n;
        s[2] += m.rmse * m.rmse * n;
        s[3] += m.rmse_log * m.rmse_log * n;
        s[4] += m.delta1 * n;
        s[5] += m.delta2 * n;
        s[6] += m.delta3 * n;
        self.depth_count += m.count;
    }

    /// Adds one clip's trajectory: the predicted relative motions composed from identity
    /// against the true poses (anchored at the clip's first frame).
    pub fn add_trajectory(&mut self, truth: &[nalgebra::Isometry3<f64>], motion: &[[f32; 6]]) {
        let estimated = compose_trajectory(motion);
        let a = ate(&estimated, truth);
        self.ate_sq_sum += a * a * truth.len() as f64;
        self.ate_count += truth.len() as u64;
        let r = rpe(&estimated, truth);
        self.rpe_trans_sq_sum += r.translation_rmse.powi(2) * r.steps as f64;
        self.rpe_rot_sq_sum += r.rotation_rmse.powi(2) * r.steps as f64;
        self.rpe_count += r.steps as u64;
    }

    /// Adds the temporal consistency of predicted labels `[T,H,W]` under the clip's flows
    /// `[T,2,H,W]` (the data module's convention: `flow_t` on frame t's grid points back to
    /// frame t-1), on pixels marked valid (`valid[t]`, when given).
    pub fn add_temporal(
        &mut self,
        labels: &[u8],
        flows: &[f32],
        valid: Option<&[Vec<bool>]>,
        frames: usize,
        height: usize,
        width: usize,
    ) {
        let n = height * width;
        for t in 1..frames {
            let current = &labels[t * n..(t + 1) * n];
            let previous = &labels[(t - 1) * n..t * n];
            // temporal_consistency follows a flow from its first map into its second: frame
            // t's pixels, moved by -flow_t, land on frame t-1.
            let backward: Vec<f32> = flows[t * 2 * n..(t + 1) * 2 * n]
                .iter()
                .map(|v| -v)
                .collect();
            let mask = valid.and_then(|v| v.get(t)).map(|m| m.as_slice());
            if let Some(c) = temporal_consistency(current, previous, &backward, mask, width, height)
            {
                self.temporal_sum += c;
                self.temporal_count += 1;
            }
        }
    }

    /// Adds a batch's losses, weighted by its clips.
    pub fn add_losses(&mut self, losses: LossValues, clips: usize) {
        let v = [losses.total, losses.segmentation, losses.depth, losses.pose];
        for (s, x) in self.loss_sums.iter_mut().zip(v) {
            *s += f64::from(x) * clips as f64;
        }
        self.loss_clips += clips as u64;
    }

    /// Adds every task of one clip's prediction.
    pub fn add_clip(&mut self, clip: &Clip, pred: &ClipPrediction, valid: Option<&[Vec<bool>]>) {
        self.add_segmentation(&clip.class_ids, &pred.class_ids);
        self.add_depth(&clip.depth_m, &pred.depth_m);
        self.add_trajectory(&clip.poses, &pred.motion);
        self.add_temporal(
            &pred.class_ids,
            &clip.flows,
            valid,
            clip.frames,
            clip.height,
            clip.width,
        );
        self.clips += 1;
    }

    /// Adds another accumulator.
    pub fn merge(&mut self, other: &MetricsAccumulator) {
        if !other.confusion.is_empty() {
            if self.confusion.is_empty() {
                self.num_classes = other.num_classes;
                self.confusion = vec![0; other.confusion.len()];
            }
            for (a, b) in self.confusion.iter_mut().zip(&other.confusion) {
                *a += b;
            }
        }
        for (a, b) in self.depth_sums.iter_mut().zip(other.depth_sums) {
            *a += b;
        }
        self.depth_count += other.depth_count;
        self.ate_sq_sum += other.ate_sq_sum;
        self.ate_count += other.ate_count;
        self.rpe_trans_sq_sum += other.rpe_trans_sq_sum;
        self.rpe_rot_sq_sum += other.rpe_rot_sq_sum;
        self.rpe_count += other.rpe_count;
        self.temporal_sum += other.temporal_sum;
        self.temporal_count += other.temporal_count;
        for (a, b) in self.loss_sums.iter_mut().zip(other.loss_sums) {
            *a += b;
        }
        self.loss_clips += other.loss_clips;
        self.clips += other.clips;
    }

    /// The confusion matrix of everything added so far.
    pub fn confusion_matrix(&self) -> ConfusionMatrix {
        let n = self.num_classes;
        let mut m = ConfusionMatrix::new(n);
        // ConfusionMatrix is built from label maps: feed each cell's count as a run of pairs.
        const CHUNK: u64 = 1 << 20;
        for t in 0..n {
            for p in 0..n {
                let mut left = self.confusion[t * n + p];
                while left > 0 {
                    let k = left.min(CHUNK) as usize;
                    m.add(&vec![t as u8; k], &vec![p as u8; k], None);
                    left -= k as u64;
                }
            }
        }
        m
    }

    /// The metrics so far; tasks never added are `None`.
    pub fn finish(&self) -> Summary {
        let mut s = Summary {
            clips: self.clips,
            ..Summary::default()
        };
        if !self.confusion.is_empty() {
            let m = self.confusion_matrix();
            s.pixel_acc = Some(m.pixel_accuracy());
            s.macc = Some(m.mean_accuracy());
            s.miou = Some(m.mean_iou());
            let ious = m.per_class_iou();
            let accs = m.per_class_accuracy();
            s.per_class = (0..m.num_classes())
                .map(|c| ClassScore {
                    id: c,
                    name: class_name(c as u8).unwrap_or("?").to_string(),
                    iou: ious[c],
                    accuracy: accs[c],
                    truth_pixels: (0..m.num_classes()).map(|p| m.count(c, p)).sum(),
                })
                .collect();
        }
        if self.depth_count > 0 {
            let n = self.depth_count as f64;
            let d = self.depth_sums;
            s.depth_abs_rel = Some(d[0] / n);
            s.depth_sq_rel = Some(d[1] / n);
            s.depth_rmse = Some((d[2] / n).sqrt());
            s.depth_rmse_log = Some((d[3] / n).sqrt());
            s.delta1 = Some(d[4] / n);
            s.delta2 = Some(d[5] / n);
            s.delta3 = Some(d[6] / n);
        }
        if self.ate_count > 0 {
            s.ate_m = Some((self.ate_sq_sum / self.ate_count as f64).sqrt());
        }
        if self.rpe_count > 0 {
            s.rpe_trans_m = Some((self.rpe_trans_sq_sum / self.rpe_count as f64).sqrt());
            s.rpe_rot_deg = Some(
                (self.rpe_rot_sq_sum / self.rpe_count as f64)
                    .sqrt()
                    .to_degrees(),
            );
        }
        if self.temporal_count > 0 {
            s.temporal_consistency = Some(self.temporal_sum / self.temporal_count as f64);
        }
        if self.loss_clips > 0 {
            let n = self.loss_clips as f64;
            s.loss_total = Some(self.loss_sums[0] / n);
            s.loss_segmentation = Some(self.loss_sums[1] / n);
            s.loss_depth = Some(self.loss_sums[2] / n);
            s.loss_pose = Some(self.loss_sums[3] / n);
        }
        s
    }
}

/// The per-class IoU table as Markdown.
pub fn per_class_table(s: &Summary) -> String {
    let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{:.3}", v));
    let mut text = String::from(
        "| id | class | IoU | accuracy | truth pixels |\n| --- | --- | --- | --- | --- |\n",
    );
    for c in &s.per_class {
        text.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            c.id,
            c.name,
            f(c.iou),
            f(c.accuracy),
            c.truth_pixels
        ));
    }
    text.push_str(&format!(
        "| | **mean** | **{}** | **{}** | |\n",
        f(s.miou),
        f(s.macc)
    ));
    text
}

/// One frame's metrics against its truth: mIoU, AbsRel and the position error (metres,
/// both trajectories anchored at the sequence's first frame).
pub fn frame_metrics(
    truth_ids: &[u8],
    pred_ids: &[u8],
    truth_depth: &[f32],
    pred_depth: &[f32],
    truth_pose: &nalgebra::Isometry3<f64>,
    pose: &nalgebra::Isometry3<f64>,
) -> [(&'static str, Option<f64>); 3] {
    let mut c = ConfusionMatrix::new(NUM_CLASSES);
    c.add(truth_ids, pred_ids, None);
    let mut d = DepthAccumulator::standard();
    d.add(truth_depth, pred_depth);
    let depth = d.finish();
    [
        ("miou", Some(c.mean_iou())),
        ("abs_rel", (depth.count > 0).then_some(depth.abs_rel)),
        (
            "position_error_m",
            Some((pose.translation.vector - truth_pose.translation.vector).norm()),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accumulated_metrics_equal_the_metrics_of_the_whole() {
        // Two "clips" of segmentation and depth added separately must give the metrics of
        // both at once.
        let t1 = [0u8, 1, 1, 2];
        let p1 = [0u8, 1, 2, 2];
        let t2 = [2u8, 2, 0, 0];
        let p2 = [2u8, 0, 0, 1];
        let mut acc = MetricsAccumulator::new();
        acc.add_segmentation(&t1, &p1);
        acc.add_segmentation(&t2, &p2);
        let mut whole = ConfusionMatrix::new(NUM_CLASSES);
        whole.add(&[t1, t2].concat(), &[p1, p2].concat(), None);
        let s = acc.finish();
        assert_eq!(s.miou, Some(whole.mean_iou()));
        assert_eq!(s.macc, Some(whole.mean_accuracy()));
        assert_eq!(s.pixel_acc, Some(5.0 / 8.0));
        let d1 = [1.0f32, 2.0, 500.0];
        let e1 = [1.5f32, 2.0, 1.0];
        let d2 = [4.0f32, 8.0];
        let e2 = [4.0f32, 4.0];
        acc.add_depth(&d1, &e1);
        acc.add_depth(&d2, &e2);
        let mut dw = DepthAccumulator::new(DEPTH_EVAL_MIN_M, DEPTH_EVAL_MAX_M);
        dw.add(&[&d1[..], &d2[..]].concat(), &[&e1[..], &e2[..]].concat());
        let w = dw.finish();
        let s = acc.finish();
        assert_eq!(w.count, 4, "500 m is outside the evaluation range");
        assert!((s.depth_abs_rel.unwrap() - w.abs_rel).abs() < 1e-12);
        assert!((s.depth_rmse.unwrap() - w.rmse).abs() < 1e-12);
        assert!((s.delta1.unwrap() - w.delta1).abs() < 1e-12);
        // Serialises (it lives in checkpoints) and reads back equal.
        let back: MetricsAccumulator =
            serde_json::from_str(&serde_json::to_string(&acc).unwrap()).unwrap();
        assert_eq!(back, acc);
    }

    #[test]
    fn zero_motion_against_a_straight_drive() {
        let truth: Vec<_> = (0..3)
            .map(|i| nalgebra::Isometry3::translation(i as f64, 0.0, 0.0))
            .collect();
        let mut acc = MetricsAccumulator::new();
        acc.add_trajectory(&truth, &[[0.0; 6]; 3]);
        let s = acc.finish();
        // Positions 0, 1, 2 against 0: RMSE sqrt(5/3); every step misses 1 m.
        assert!((s.ate_m.unwrap() - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((s.rpe_trans_m.unwrap() - 1.0).abs() < 1e-12);
        let mut exact = MetricsAccumulator::new();
        exact.add_trajectory(
            &truth,
            &[
                [0.0; 6],
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ],
        );
        assert!(exact.finish().ate_m.unwrap() < 1e-12);
    }

    #[test]
    fn temporal_consistency_follows_the_flow_back() {
        // 1x4 frames: labels shift one pixel right between frames, and the flow says so.
        let labels = [0u8, 1, 2, 3, 9, 0, 1, 2];
        let mut flows = vec![0.0f32; 2 * 2 * 4];
        for x in 0..4 {
            flows[2 * 4 + x] = 1.0; // frame 1: u = +1
        }
        let mut acc = MetricsAccumulator::new();
        acc.add_temporal(&labels, &flows, None, 2, 1, 4);
        // Pixel 0 of frame 1 points outside; pixels 1..3 find their labels: 3 of 3.
        assert_eq!(acc.finish().temporal_consistency, Some(1.0));
    }
}
