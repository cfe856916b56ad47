//! Evaluation metrics on plain buffers (no burn): segmentation from a confusion matrix, depth
//! errors, trajectory errors (ATE, RPE) and temporal consistency of segmentation.

use nalgebra::Isometry3;

/// Confusion matrix of segmentation: `counts[truth * n + pred]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfusionMatrix {
    num_classes: usize,
    counts: Vec<u64>,
}

impl ConfusionMatrix {
    /// An empty matrix for `num_classes` classes.
    pub fn new(num_classes: usize) -> Self {
        Self {
            num_classes,
            counts: vec![0; num_classes * num_classes],
        }
    }

    /// Number of classes.
    pub fn num_classes(&self) -> usize {
        self.num_classes
    }

    /// Pixels with truth `truth` predicted as `pred`.
    pub fn count(&self, truth: usize, pred: usize) -> u64 {
        self.counts[truth * self.num_classes + pred]
    }

    /// Adds one label map pair. Pixels whose truth is `ignore`, or whose truth or prediction is
    /// out of range, are skipped (returned: how many were skipped for being out of range).
    pub fn add(&mut self, truth: &[u8], pred: &[u8], ignore: Option<u8>) -> usize {
        assert_eq!(
            truth.len(),
            pred.len(),
            "truth and prediction differ in size"
        );
        let n = self.num_classes;
        let mut out_of_range = 0;
        for (&t, &p) in truth.iter().zip(pred) {
            if Some(t) == ignore {
                continue;
            }
            let (t, p) = (t as usize, p as usize);
            if t >= n || p >= n {
                out_of_range += 1;
                continue;
            }
            self.counts[t * n + p] += 1;
        }
        out_of_range
    }

    /// Adds another matrix of the same size.
    pub fn merge(&mut self, other: &ConfusionMatrix) {
        assert_eq!(self.num_classes, other.num_classes);
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }

    fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    fn truth_count(&self, c: usize) -> u64 {
        (0..self.num_classes).map(|p| self.count(c, p)).sum()
    }

    fn pred_count(&self, c: usize) -> u64 {
        (0..self.num_classes).map(|t| self.count(t, c)).sum()
    }

    /// Correct pixels / all pixels (0 when empty).
    pub fn pixel_accuracy(&self) -> f64 {
        let total = self.total();
        if total == 0 {
            return 0.0;
        }
        let correct: u64 = (0..self.num_classes).map(|c| self.count(c, c)).sum();
        correct as f64 / total as f64
    }

    /// Per-class accuracy (recall) `TP / truth pixels`; `None` for classes absent from truth.
    pub fn per_class_accuracy(&self) -> Vec<Option<f64>> {
        (0..self.num_classes)
            .map(|c| {
                let truth = self.truth_count(c);
                (truth > 0).then(|| self.count(c, c) as f64 / truth as f64)
            })
            .collect()
    }

    /// Mean of the per-class accuracies over classes present in the truth (mAcc).
    pub fn mean_accuracy(&self) -> f64 {
        mean_present(&self.per_class_accuracy())
    }

    /// Per-class IoU `TP / (TP + FP + FN)`; `None` for classes absent from both truth and
    /// prediction.
    pub fn per_class_iou(&self) -> Vec<Option<f64>> {
        (0..self.num_classes)
            .map(|c| {
                let tp = self.count(c, c);
                let union = self.truth_count(c) + self.pred_count(c) - tp;
                (union > 0).then(|| tp as f64 / union as f64)
            })
            .collect()
    }

    /// Mean IoU over classes present in truth or prediction (mIoU).
    pub fn mean_iou(&self) -> f64 {
        mean_present(&self.per_class_iou())
    }
}

fn mean_present(values: &[Option<f64>]) -> f64 {
    let present: Vec<f64> = values.iter().flatten().copied().collect();
    if present.is_empty() {
        0.0
    } else {
        present.iter().sum::<f64>() / present.len() as f64
    }
}

/// Depth error metrics (the usual monocular-depth set).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DepthMetrics {
    /// mean |d - d*| / d*
    pub abs_rel: f64,
    /// mean (d - d*)^2 / d*
    pub sq_rel: f64,
    /// sqrt(mean (d - d*)^2)
    pub rmse: f64,
    /// sqrt(mean (ln d - ln d*)^2)
    pub rmse_log: f64,
    /// fraction with max(d/d*, d*/d) < 1.25
    pub delta1: f64,
    /// ... < 1.25^2
    pub delta2: f64,
    /// ... < 1.25^3
    pub delta3: f64,
    /// pixels counted
    pub count: u64,
}

/// The depth evaluation range of every scorer of the project (`evaluate`, the node's live and
/// offline scoring, `run_summary`): pixels whose truth lies in `(DEPTH_MIN_M, DEPTH_MAX_M]`
/// count. The usual protocol caps the range; CARLA's sky sits at its 1000 m far plane and is
/// left out.
pub const DEPTH_MIN_M: f64 = 0.1;
/// Upper end of the depth evaluation range, metres.
pub const DEPTH_MAX_M: f64 = 100.0;

/// The depth evaluation range as the scorers print it: `0.1-100 m`.
pub fn depth_range_label() -> String {
    format!("{DEPTH_MIN_M}-{DEPTH_MAX_M} m")
}

/// Accumulates depth errors over pixels with truth in `(min_depth, max_depth]`; predictions are
/// clamped to that range first (the usual protocol). [`DepthAccumulator::standard`] is the
/// project's one range ([`DEPTH_MIN_M`], [`DEPTH_MAX_M`]).
#[derive(Clone, Debug)]
pub struct DepthAccumulator {
    min_depth: f64,
    max_depth: f64,
    sums: [f64; 7],
    count: u64,
}

impl DepthAccumulator {
    /// An empty accumulator over truths in `(min_depth, max_depth]` metres.
    pub fn new(min_depth: f64, max_depth: f64) -> Self {
        Self {
            min_depth,
            max_depth,
            sums: [0.0; 7],
            count: 0,
        }
    }

    /// An empty accumulator over the project's evaluation range, `(DEPTH_MIN_M, DEPTH_MAX_M]`.
    pub fn standard() -> Self {
        Self::new(DEPTH_MIN_M, DEPTH_MAX_M)
    }

    /// The range counted, `(min, max]` metres.
    pub fn range(&self) -> (f64, f64) {
        (self.min_depth, self.max_depth)
    }

    /// Adds what another accumulator of the same range counted.
    pub fn merge(&mut self, other: &DepthAccumulator) {
        assert_eq!(self.range(), other.range(), "depth ranges differ");
        for (a, b) in self.sums.iter_mut().zip(&other.sums) {
            *a += b;
        }
        self.count += other.count;
    }

    /// Adds one depth map pair (metres).
    pub fn add(&mut self, truth: &[f32], pred: &[f32]) {
        assert_eq!(
            truth.len(),
            pred.len(),
            "truth and prediction differ in size"
        );
        for (&t, &p) in truth.iter().zip(pred) {
            let t = f64::from(t);
            if !(t > self.min_depth && t <= self.max_depth) {
                continue;
            }
            let p = f64::from(p);
            let p = if p.is_finite() {
                p.clamp(self.min_depth, self.max_depth)
            } else {
                self.max_depth
            };
            let diff = p - t;
            let ratio = (p / t).max(t / p);
            let s = &mut self.sums;
            s[0] += diff.abs() / t;
            s[1] += diff * diff / t;
            s[2] += diff * diff;
            s[3] += (p.ln() - t.ln()).powi(2);
            s[4] += f64::from(u8::from(ratio < 1.25));
            s[5] += f64::from(u8::from(ratio < 1.25f64.powi(2)));
            s[6] += f64::from(u8::from(ratio < 1.25f64.powi(3)));
            self.count += 1;
        }
    }

    /// The metrics so far (all zero when no pixel counted).
    pub fn finish(&self) -> DepthMetrics {
        let n = self.count.max(1) as f64;
        let s = self.sums;
        DepthMetrics {
            abs_rel: s[0] / n,
            sq_rel: s[1] / n,
            rmse: (s[2] / n).sqrt(),
            rmse_log: (s[3] / n).sqrt(),
            delta1: s[4] / n,
            delta2: s[5] / n,
            delta3: s[6] / n,
            count: self.count,
        }
    }
}

/// Absolute trajectory error: RMSE of the position differences between estimated and true
/// absolute poses (both starting at identity, so no alignment is applied).
pub fn ate(estimated: &[Isometry3<f64>], truth: &[Isometry3<f64>]) -> f64 {
    assert_eq!(
        estimated.len(),
        truth.len(),
        "trajectories differ in length"
    );
    if estimated.is_empty() {
        return 0.0;
    }
    let sum: f64 = estimated
        .iter()
        .zip(truth)
        .map(|(e, t)| (e.translation.vector - t.translation.vector).norm_squared())
        .sum();
    (sum / estimated.len() as f64).sqrt()
}

/// A forward jump of the stamps by more than this many times the median frame step of the
/// sequence so far starts a new sequence ([`SequenceSplitter`]).
pub const SEQUENCE_GAP_FACTOR: f64 = 5.0;
/// ... but a jump of this much or less never does (seconds).
pub const SEQUENCE_GAP_MIN_S: f64 = 0.5;
/// Before a sequence has a step to judge by, a jump of more than this starts a new one (s).
pub const SEQUENCE_GAP_FIRST_S: f64 = 2.0;
/// Frame steps the median is taken over (the most recent).
const SEQUENCE_STEPS_KEPT: usize = 64;

/// Where a stream of frames falls into sequences, from the frames' stamps alone, so that every
/// scorer splits a run the same way and scores each sequence against its own ground truth
/// (whose trajectory starts afresh): the first frame starts a sequence, and so does a stamp
/// that goes back (a looping bag) or jumps forward by more than [`SEQUENCE_GAP_FACTOR`] times
/// the sequence's median step (at least [`SEQUENCE_GAP_MIN_S`]; [`SEQUENCE_GAP_FIRST_S`]
/// while the sequence has no step yet). `carla_to_bag` separates sequences by 10 s.
#[derive(Clone, Debug, Default)]
pub struct SequenceSplitter {
    last_ns: Option<i64>,
    steps: Vec<i64>,
}

impl SequenceSplitter {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the frame stamped `stamp_ns` (nanoseconds; frames in stream order) starts a
    /// new sequence. A repeated stamp does not.
    pub fn starts_sequence(&mut self, stamp_ns: i64) -> bool {
        let Some(last) = self.last_ns.replace(stamp_ns) else {
            return true;
        };
        let step = stamp_ns.saturating_sub(last);
        if step == 0 {
            return false;
        }
        let limit_ns = if self.steps.is_empty() {
            SEQUENCE_GAP_FIRST_S * 1e9
        } else {
            let mut sorted = self.steps.clone();
            sorted.sort_unstable();
            let median = sorted[sorted.len() / 2] as f64;
            (SEQUENCE_GAP_FACTOR * median).max(SEQUENCE_GAP_MIN_S * 1e9)
        };
        if step < 0 || step as f64 > limit_ns {
            self.steps.clear();
            return true;
        }
        if self.steps.len() == SEQUENCE_STEPS_KEPT {
            self.steps.remove(0);
        }
        self.steps.push(step);
        false
    }
}

/// Relative pose error per step.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rpe {
    /// RMSE of the translation error per step, metres.
    pub translation_rmse: f64,
    /// RMSE of the rotation error angle per step, radians.
    pub rotation_rmse: f64,
    /// Steps counted.
    pub steps: usize,
}

/// RPE over consecutive frames: `E_i = (T_i^-1 T_{i+1})^-1 (P_i^-1 P_{i+1})`, error = |trans(E)|
/// and angle(E).
pub fn rpe(estimated: &[Isometry3<f64>], truth: &[Isometry3<f64>]) -> Rpe {
    assert_eq!(
        estimated.len(),
        truth.len(),
        "trajectories differ in length"
    );
    let steps = estimated.len().saturating_sub(1);
    if steps == 0 {
        return Rpe {
            translation_rmse: 0.0,
            rotation_rmse: 0.0,
            steps,
        };
    }
    let (mut t2, mut r2) = (0.0, 0.0);
    for i in 0..steps {
        let rel_est = estimated[i].inverse() * estimated[i + 1];
        let rel_true = truth[i].inverse() * truth[i + 1];
        let err = rel_true.inverse() * rel_est;
        t2 += err.translation.vector.norm_squared();
        r2 += err.rotation.angle().powi(2);
    }
    Rpe {
        translation_rmse: (t2 / steps as f64).sqrt(),
        rotation_rmse: (r2 / steps as f64).sqrt(),
        steps,
    }
}

/// Temporal consistency of segmentation between frames t-1 and t: the fraction of pixels p of
/// frame t-1 whose label equals frame t's label at `round(p + flow(p))`, counting only pixels
/// whose flow is finite, lands inside the image and (if given) is marked valid. `flow` is
/// `[2,H,W]` row-major (u then v, pixels), mapping frame t-1 to frame t. Returns `None` when no
/// pixel counts.
pub fn temporal_consistency(
    previous: &[u8],
    current: &[u8],
    flow: &[f32],
    valid: Option<&[bool]>,
    width: usize,
    height: usize,
) -> Option<f64> {
    let n = width * height;
    assert_eq!(
        previous.len(),
        n,
        "previous labels are not {width}x{height}"
    );
    assert_eq!(current.len(), n, "current labels are not {width}x{height}");
    assert_eq!(flow.len(), 2 * n, "flow is not 2x{height}x{width}");
    let (mut agree, mut counted) = (0u64, 0u64);
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            if valid.is_some_and(|v| !v[i]) {
                continue;
            }
            let (u, v) = (flow[i], flow[n + i]);
            if !u.is_finite() || !v.is_finite() {
                continue;
            }
            let tx = (x as f32 + u).round();
            let ty = (y as f32 + v).round();
            if tx < 0.0 || ty < 0.0 || tx >= width as f32 || ty >= height as f32 {
                continue;
            }
            counted += 1;
            if previous[i] == current[ty as usize * width + tx as usize] {
                agree += 1;
            }
        }
    }
    (counted > 0).then(|| agree as f64 / counted as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }

    #[test]
    fn confusion_matrix_metrics_by_hand() {
        // 4 classes; class 3 appears in neither truth nor prediction.
        // truth: 0 0 0 1 1 2 ; pred: 0 0 1 1 2 2 ; one ignored pixel (255).
        let mut cm = ConfusionMatrix::new(4);
        let skipped = cm.add(&[0, 0, 0, 1, 1, 2, 255], &[0, 0, 1, 1, 2, 2, 0], Some(255));
        assert_eq!(skipped, 0);
        close(cm.pixel_accuracy(), 4.0 / 6.0);
        // Recall: class 0 2/3, class 1 1/2, class 2 1/1; class 3 absent.
        assert_eq!(cm.per_class_accuracy()[3], None);
        close(cm.mean_accuracy(), (2.0 / 3.0 + 0.5 + 1.0) / 3.0);
        // IoU: 0: 2/(3+2-2)=2/3; 1: 1/(2+2-1)=1/3; 2: 1/(1+2-1)=1/2; 3 excluded.
        let iou = cm.per_class_iou();
        close(iou[0].unwrap(), 2.0 / 3.0);
        close(iou[1].unwrap(), 1.0 / 3.0);
        close(iou[2].unwrap(), 0.5);
        assert_eq!(iou[3], None);
        close(cm.mean_iou(), (2.0 / 3.0 + 1.0 / 3.0 + 0.5) / 3.0);
    }

    #[test]
    fn a_class_only_predicted_counts_in_miou_but_not_macc() {
        let mut cm = ConfusionMatrix::new(3);
        cm.add(&[0, 0], &[0, 2], None);
        close(cm.mean_accuracy(), 0.5); // only class 0 in truth: 1/2
        close(cm.mean_iou(), (0.5 + 0.0) / 2.0); // class 0: 1/2, class 2: 0/1
        let mut other = ConfusionMatrix::new(3);
        other.add(&[1], &[1], None);
        cm.merge(&other);
        close(cm.pixel_accuracy(), 2.0 / 3.0);
        assert_eq!(cm.add(&[7], &[0], None), 1);
    }

    #[test]
    fn depth_metrics_by_hand() {
        let mut acc = DepthAccumulator::new(0.0, 100.0);
        // Pairs (truth, pred): (1, 2), (4, 4); (0, 5) is outside the truth range.
        acc.add(&[1.0, 4.0, 0.0], &[2.0, 4.0, 5.0]);
        let m = acc.finish();
        assert_eq!(m.count, 2);
        close(m.abs_rel, (1.0 + 0.0) / 2.0);
        close(m.sq_rel, (1.0 + 0.0) / 2.0);
        close(m.rmse, (1.0f64 / 2.0).sqrt());
        close(m.rmse_log, (2f64.ln().powi(2) / 2.0).sqrt());
        close(m.delta1, 0.5); // ratio 2 fails 1.25, ratio 1 passes
        close(m.delta2, 0.5); // 2 > 1.5625
        close(m.delta3, 0.5); // 1.25^3 = 1.953125 < 2 still fails
    }

    fn iso(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, yaw)),
        )
    }

    #[test]
    fn ate_and_rpe_by_hand() {
        let truth = [iso(0.0, 0.0, 0.0), iso(1.0, 0.0, 0.0), iso(2.0, 0.0, 0.0)];
        // Estimate drifts: second step is 1.5 m instead of 1 m.
        let est = [iso(0.0, 0.0, 0.0), iso(1.0, 0.0, 0.0), iso(2.5, 0.0, 0.0)];
        close(ate(&est, &truth), (0.25f64 / 3.0).sqrt());
        let r = rpe(&est, &truth);
        assert_eq!(r.steps, 2);
        close(r.translation_rmse, (0.25f64 / 2.0).sqrt());
        close(r.rotation_rmse, 0.0);
        // A rotation error of 0.1 rad on one of two steps.
        let est_rot = [iso(0.0, 0.0, 0.0), iso(1.0, 0.0, 0.1), iso(2.0, 0.0, 0.1)];
        let r = rpe(&est_rot, &truth);
        close(r.rotation_rmse, (0.01f64 / 2.0).sqrt());
    }

    #[test]
    fn sequences_split_where_stamps_jump_or_go_back() {
        const MS: i64 = 1_000_000;
        let mut s = SequenceSplitter::new();
        let mut starts = Vec::new();
        // 10 fps, a 0.3 s dropout (kept), a 1.1 s jump (a new sequence: more than 5 steps of
        // 0.1 s), a repeated stamp, then stamps back to the start (a looping bag).
        let stamps = [0, 100, 200, 300, 600, 700, 1800, 1900, 1900, 2000, 0, 100];
        for (i, t) in stamps.iter().enumerate() {
            if s.starts_sequence(t * MS) {
                starts.push(i);
            }
        }
        assert_eq!(starts, [0, 6, 10]);
        // A slow stream (1 frame/s): a 2.5 s step is a dropout, not a new sequence; 10 s is one.
        let mut s = SequenceSplitter::new();
        let starts: Vec<bool> = [0, 1000, 2000, 4500, 5500, 15600]
            .iter()
            .map(|t| s.starts_sequence(t * MS))
            .collect();
        assert_eq!(starts, [true, false, false, false, false, true]);
        // Before a step is known, only a jump of more than 2 s starts a sequence.
        let mut s = SequenceSplitter::new();
        assert!(s.starts_sequence(0));
        assert!(!s.starts_sequence(1900 * MS));
        let mut s = SequenceSplitter::new();
        assert!(s.starts_sequence(0));
        assert!(s.starts_sequence(2100 * MS));
    }

    #[test]
    fn depth_accumulators_merge_to_the_whole() {
        let (t, p) = ([1.0, 4.0, 0.05, 50.0], [2.0, 4.0, 5.0, 500.0]);
        let mut whole = DepthAccumulator::standard();
        whole.add(&t, &p);
        let (mut a, mut b) = (DepthAccumulator::standard(), DepthAccumulator::standard());
        a.add(&t[..2], &p[..2]);
        b.add(&t[2..], &p[2..]);
        a.merge(&b);
        assert_eq!(a.finish(), whole.finish());
        // 0.05 m is below the range; 500 m predicted is clamped to 100 m.
        assert_eq!(whole.finish().count, 3);
        close(whole.finish().abs_rel, (1.0 + 0.0 + 1.0) / 3.0);
        assert_eq!(depth_range_label(), "0.1-100 m");
    }

    #[test]
    fn temporal_consistency_by_hand() {
        // 3x1 image. Flow moves every pixel one to the right; the last leaves the image.
        let prev = [1, 2, 3];
        let cur = [0, 1, 9];
        let flow = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
        // Pixel 0 -> 1: 1 == 1; pixel 1 -> 2: 2 != 9; pixel 2 leaves.
        close(
            temporal_consistency(&prev, &cur, &flow, None, 3, 1).unwrap(),
            0.5,
        );
        // Mark pixel 1 invalid: only pixel 0 counts.
        let valid = [true, false, true];
        close(
            temporal_consistency(&prev, &cur, &flow, Some(&valid), 3, 1).unwrap(),
            1.0,
        );
        let nan_flow = [f32::NAN; 6];
        assert_eq!(
            temporal_consistency(&prev, &cur, &nan_flow, None, 3, 1),
            None
        );
    }
}
