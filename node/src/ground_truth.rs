//! Scoring the node's outputs against ground truth, frame by frame and over a run: used by
//! the offline mode (ground truth read from the bag) and the live node (ground truth
//! subscribed, parameters `ground_truth_*_topic`).
//!
//! Ground truth (`/ground_truth/segmentation` mono8 class ids, `/ground_truth/depth` 32FC1
//! metres, `/ground_truth/odom` nav_msgs/Odometry) and predictions are paired by header
//! stamp, whichever comes first; each side waits (bounded, [`MAX_UNMATCHED`] stamps) for the
//! other. Every match gives that frame's score ([`FrameScores`]: mIoU, AbsRel, position
//! error) and adds to the run's totals and to its sequence's ([`Evaluator::finish`]: mIoU,
//! AbsRel, RMSE, ATE, overall and per sequence). A run falls into sequences where the
//! predictions' stamps jump or go back ([`SequenceSplitter`]); each sequence's trajectory is
//! scored from its own first pose, as its ground truth starts afresh. Depth counts over
//! [`DEPTH_RANGE`], as `evaluate` does.

use std::collections::BTreeMap;

use anyhow::Context as _;
use nalgebra::Isometry3;
use scenefilter_data::metrics::{
    ate, ConfusionMatrix, DepthAccumulator, SequenceSplitter, DEPTH_MAX_M, DEPTH_MIN_M,
};
use scenefilter_data::{palette, resize, DepthMap};
use scenefilter_msgs::image::{self, Float1Image, GrayImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;

use crate::lock::lock;
use crate::pipeline::FrameOutput;

pub const GT_SEGMENTATION: &str = "/ground_truth/segmentation";
pub const GT_DEPTH: &str = "/ground_truth/depth";
pub const GT_ODOM: &str = "/ground_truth/odom";

/// Depth range over which the depth metrics are taken (metres): the project's one range,
/// the same as `evaluate`'s ([`scenefilter_data::metrics::DEPTH_MIN_M`]).
pub const DEPTH_RANGE: (f64, f64) = (DEPTH_MIN_M, DEPTH_MAX_M);

/// Ground truth or predictions kept waiting for their partner, at most this many stamps.
pub const MAX_UNMATCHED: usize = 64;

/// Which ground truth a message is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TruthKind {
    Segmentation,
    Depth,
    Odom,
}

impl TruthKind {
    /// The kind of a bag topic of the standard names, `None` for any other topic.
    pub fn of_topic(name: &str) -> Option<Self> {
        match name {
            GT_SEGMENTATION => Some(TruthKind::Segmentation),
            GT_DEPTH => Some(TruthKind::Depth),
            GT_ODOM => Some(TruthKind::Odom),
            _ => None,
        }
    }
}

/// Metrics against the ground truth over a run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Metrics {
    pub segmentation_frames: u64,
    pub miou: Option<f64>,
    pub mean_accuracy: Option<f64>,
    pub pixel_accuracy: Option<f64>,
    pub depth_frames: u64,
    pub depth_abs_rel: Option<f64>,
    pub depth_rmse_m: Option<f64>,
    pub depth_delta1: Option<f64>,
    pub pose_frames: u64,
    pub ate_m: Option<f64>,
    /// The depth range counted, `(min, max]` metres.
    pub depth_range_m: [f64; 2],
    /// The same metrics per sequence, in stream order.
    pub sequences: Vec<SequenceMetrics>,
}

impl Metrics {
    /// The per-sequence metrics as a Markdown table ([`sequence_table`]).
    pub fn sequence_table(&self) -> String {
        sequence_table(&self.sequences, self.depth_range_m)
    }
}

/// Per-sequence metrics as a Markdown table (one row a sequence), with the depth range
/// (`(min, max]` metres) under it.
pub fn sequence_table(sequences: &[SequenceMetrics], depth_range_m: [f64; 2]) -> String {
    let f = |v: Option<f64>, digits: usize| v.map_or("n/a".to_owned(), |v| format!("{v:.digits$}"));
    let mut out = String::from(
            "| sequence | first stamp (s) | frames | mIoU | depth AbsRel | depth RMSE (m) | ATE (m) |\n\
             | --- | --- | --- | --- | --- | --- | --- |\n",
        );
    for (i, s) in sequences.iter().enumerate() {
        out.push_str(&format!(
            "| {} | {:.3} | {} | {} | {} | {} | {} |\n",
            i + 1,
            s.first_stamp_ns as f64 * 1e-9,
            s.frames,
            f(s.miou, 3),
            f(s.depth_abs_rel, 3),
            f(s.depth_rmse_m, 3),
            f(s.ate_m, 3),
        ));
    }
    out.push_str(&format!(
        "\ndepth metrics over ground truth in {}-{} m; ATE per sequence from its first pose\n",
        depth_range_m[0], depth_range_m[1]
    ));
    out
}

/// One sequence's metrics (see [`SequenceSplitter`] for where a sequence starts).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SequenceMetrics {
    /// Stamp of the sequence's first prediction, nanoseconds.
    pub first_stamp_ns: i64,
    pub frames: u64,
    pub segmentation_frames: u64,
    pub miou: Option<f64>,
    pub pixel_accuracy: Option<f64>,
    pub depth_frames: u64,
    pub depth_abs_rel: Option<f64>,
    pub depth_rmse_m: Option<f64>,
    pub pose_frames: u64,
    pub ate_m: Option<f64>,
}

/// One frame's score against its ground truth: one field per ground truth matched (a
/// frame's ground-truth topics may match at different times).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameScores {
    pub stamp_ns: i64,
    pub miou: Option<f64>,
    pub abs_rel: Option<f64>,
    /// Distance between the predicted and the true position, both relative to the first
    /// matched pose of the stream segment (the per-frame term of ATE), metres.
    pub position_error_m: Option<f64>,
    /// The ground-truth pose matched (in the odom frame of the ground truth), with
    /// `position_error_m`.
    pub truth_pose: Option<Isometry3<f64>>,
}

impl FrameScores {
    /// As Rerun scalars: `miou`, `abs_rel`, `position_error_m` (logged as `metrics/NAME`).
    pub fn scalars(&self) -> Vec<(String, f64)> {
        [
            ("miou", self.miou),
            ("abs_rel", self.abs_rel),
            ("position_error_m", self.position_error_m),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k.to_owned(), v)))
        .collect()
    }

    fn is_empty(&self) -> bool {
        self.miou.is_none() && self.abs_rel.is_none() && self.position_error_m.is_none()
    }
}

/// One sequence's totals.
struct Sequence {
    first_stamp_ns: i64,
    frames: u64,
    confusion: ConfusionMatrix,
    seg_frames: u64,
    depth: DepthAccumulator,
    depth_frames: u64,
    estimated: Vec<Isometry3<f64>>,
    truth: Vec<Isometry3<f64>>,
}

impl Sequence {
    fn new(first_stamp_ns: i64) -> Self {
        Sequence {
            first_stamp_ns,
            frames: 0,
            confusion: ConfusionMatrix::new(palette::NUM_CLASSES),
            seg_frames: 0,
            depth: DepthAccumulator::new(DEPTH_RANGE.0, DEPTH_RANGE.1),
            depth_frames: 0,
            estimated: Vec::new(),
            truth: Vec::new(),
        }
    }

    /// ATE with both trajectories relative to the sequence's first matched pose, and its
    /// sum of squares.
    fn ate(&self) -> Option<(f64, f64)> {
        if self.truth.is_empty() {
            return None;
        }
        let e0 = self.estimated[0].inverse();
        let t0 = self.truth[0].inverse();
        let est: Vec<_> = self.estimated.iter().map(|p| e0 * p).collect();
        let tru: Vec<_> = self.truth.iter().map(|p| t0 * p).collect();
        let e = ate(&est, &tru);
        Some((e, e * e * est.len() as f64))
    }
}

/// What the network made of one frame: class ids, depth, pose, and the frame's sequence.
struct Prediction {
    class_ids: Option<GrayImage>,
    depth: Option<Float1Image>,
    pose: Option<Isometry3<f64>>,
    sequence: usize,
}

/// Pairs predictions with ground truth by stamp and scores them.
#[derive(Default)]
pub struct Evaluator {
    sequences: Vec<Sequence>,
    splitter: SequenceSplitter,
    gt_seg: BTreeMap<i64, GrayImage>,
    gt_depth: BTreeMap<i64, Float1Image>,
    gt_odom: BTreeMap<i64, Isometry3<f64>>,
    pred: BTreeMap<i64, Prediction>,
    any_truth: bool,
}

/// Keeps at most [`MAX_UNMATCHED`] entries, dropping the oldest.
pub fn bounded<V>(map: &mut BTreeMap<i64, V>) {
    while map.len() > MAX_UNMATCHED {
        map.pop_first();
    }
}

impl Evaluator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether any ground truth came.
    pub fn has_truth(&self) -> bool {
        self.any_truth
    }

    /// A processed frame; scores it against ground truth already there.
    pub fn prediction(&mut self, out: &FrameOutput) -> Option<FrameScores> {
        self.predicted(
            out.stamp_ns,
            out.class_ids.clone(),
            out.depth.clone(),
            Some(out.pose),
        )
    }

    /// A prediction given by its parts (as a recorded run holds them), frames in stream
    /// order; scores it against ground truth already there.
    pub fn predicted(
        &mut self,
        stamp_ns: i64,
        class_ids: Option<GrayImage>,
        depth: Option<Float1Image>,
        pose: Option<Isometry3<f64>>,
    ) -> Option<FrameScores> {
        if self.splitter.starts_sequence(stamp_ns) || self.sequences.is_empty() {
            self.sequences.push(Sequence::new(stamp_ns));
        }
        let sequence = self.sequences.len() - 1;
        self.sequences[sequence].frames += 1;
        self.pred.insert(
            stamp_ns,
            Prediction {
                class_ids,
                depth,
                pose,
                sequence,
            },
        );
        bounded(&mut self.pred);
        self.match_stamp(stamp_ns)
    }

    /// A ground-truth image or odometry of `kind`; scores the prediction of its stamp if
    /// that came already. Errors name the topic kind and stamp.
    pub fn truth_image(
        &mut self,
        kind: TruthKind,
        img: &Image,
    ) -> anyhow::Result<Option<FrameScores>> {
        let stamp = img.header.stamp.to_nanos();
        match kind {
            TruthKind::Segmentation => {
                let ids = image::to_mono8(img)
                    .with_context(|| format!("{GT_SEGMENTATION} at {stamp} ns"))?;
                self.gt_seg.insert(stamp, ids);
                bounded(&mut self.gt_seg);
            }
            TruthKind::Depth => {
                let d =
                    image::to_float1(img).with_context(|| format!("{GT_DEPTH} at {stamp} ns"))?;
                self.gt_depth.insert(stamp, d);
                bounded(&mut self.gt_depth);
            }
            TruthKind::Odom => anyhow::bail!("{GT_ODOM} is nav_msgs/Odometry, not an image"),
        }
        self.any_truth = true;
        Ok(self.match_stamp(stamp))
    }

    /// A ground-truth odometry (the camera's pose in the odom frame).
    pub fn truth_odom(&mut self, odom: &Odometry) -> anyhow::Result<Option<FrameScores>> {
        let stamp = odom.header.stamp.to_nanos();
        let pose = Isometry3::try_from(odom).with_context(|| format!("{GT_ODOM} at {stamp} ns"))?;
        self.gt_odom.insert(stamp, pose);
        bounded(&mut self.gt_odom);
        self.any_truth = true;
        Ok(self.match_stamp(stamp))
    }

    /// A bag message: ground truth when its topic is one of the standard names, else
    /// ignored (`Ok(None)`).
    pub fn bag_message(
        &mut self,
        msg: &scenefilter_msgs::bag::BagMessage,
    ) -> anyhow::Result<Option<FrameScores>> {
        match TruthKind::of_topic(&msg.topic.name) {
            None => Ok(None),
            Some(TruthKind::Odom) => self.truth_odom(&msg.decode()?),
            Some(kind) => self.truth_image(kind, &msg.decode()?),
        }
    }

    fn match_stamp(&mut self, stamp: i64) -> Option<FrameScores> {
        let p = self.pred.get(&stamp)?;
        let seq = &mut self.sequences[p.sequence];
        let mut scores = FrameScores {
            stamp_ns: stamp,
            ..Default::default()
        };
        if let Some(ids) = &p.class_ids {
            if let Some(truth) = self.gt_seg.remove(&stamp) {
                let pred = resize::nearest(
                    ids.as_raw(),
                    ids.width() as usize,
                    ids.height() as usize,
                    truth.width() as usize,
                    truth.height() as usize,
                );
                let mut frame = ConfusionMatrix::new(palette::NUM_CLASSES);
                frame.add(truth.as_raw(), &pred, None);
                scores.miou = Some(frame.mean_iou());
                seq.confusion.merge(&frame);
                seq.seg_frames += 1;
            }
        }
        if let Some(d) = &p.depth {
            if let Some(truth) = self.gt_depth.remove(&stamp) {
                let pred = resize::depth_aware(
                    &DepthMap {
                        width: d.width() as usize,
                        height: d.height() as usize,
                        data: d.as_raw().clone(),
                    },
                    truth.width() as usize,
                    truth.height() as usize,
                );
                let mut frame = DepthAccumulator::new(DEPTH_RANGE.0, DEPTH_RANGE.1);
                frame.add(truth.as_raw(), &pred);
                if frame.finish().count > 0 {
                    scores.abs_rel = Some(frame.finish().abs_rel);
                }
                seq.depth.merge(&frame);
                seq.depth_frames += 1;
            }
        }
        if let Some(pose) = p.pose {
            if let Some(truth) = self.gt_odom.remove(&stamp) {
                seq.estimated.push(pose);
                seq.truth.push(truth);
                let e = seq.estimated[0].inverse() * pose;
                let t = seq.truth[0].inverse() * truth;
                scores.position_error_m =
                    Some((e.translation.vector - t.translation.vector).norm());
                scores.truth_pose = Some(truth);
            }
        }
        // The prediction stays (bounded) until the other ground-truth topics of its stamp came.
        (!scores.is_empty()).then_some(scores)
    }

    /// The run's metrics, overall and per sequence; `None` when no ground truth came.
    pub fn finish(&self) -> Option<Metrics> {
        if !self.any_truth {
            return None;
        }
        let mut confusion = ConfusionMatrix::new(palette::NUM_CLASSES);
        let mut depth = DepthAccumulator::new(DEPTH_RANGE.0, DEPTH_RANGE.1);
        let (mut seg_frames, mut depth_frames) = (0, 0);
        let (mut sq_sum, mut n) = (0.0, 0usize);
        let mut sequences = Vec::new();
        for seq in &self.sequences {
            confusion.merge(&seq.confusion);
            depth.merge(&seq.depth);
            seg_frames += seq.seg_frames;
            depth_frames += seq.depth_frames;
            let ate = seq.ate();
            if let Some((_, sq)) = ate {
                sq_sum += sq;
                n += seq.truth.len();
            }
            let d = seq.depth.finish();
            sequences.push(SequenceMetrics {
                first_stamp_ns: seq.first_stamp_ns,
                frames: seq.frames,
                segmentation_frames: seq.seg_frames,
                miou: (seq.seg_frames > 0).then(|| seq.confusion.mean_iou()),
                pixel_accuracy: (seq.seg_frames > 0).then(|| seq.confusion.pixel_accuracy()),
                depth_frames: seq.depth_frames,
                depth_abs_rel: (seq.depth_frames > 0).then_some(d.abs_rel),
                depth_rmse_m: (seq.depth_frames > 0).then_some(d.rmse),
                pose_frames: seq.truth.len() as u64,
                ate_m: ate.map(|(e, _)| e),
            });
        }
        let d = depth.finish();
        Some(Metrics {
            segmentation_frames: seg_frames,
            miou: (seg_frames > 0).then(|| confusion.mean_iou()),
            mean_accuracy: (seg_frames > 0).then(|| confusion.mean_accuracy()),
            pixel_accuracy: (seg_frames > 0).then(|| confusion.pixel_accuracy()),
            depth_frames,
            depth_abs_rel: (depth_frames > 0).then_some(d.abs_rel),
            depth_rmse_m: (depth_frames > 0).then_some(d.rmse),
            depth_delta1: (depth_frames > 0).then_some(d.delta1),
            pose_frames: n as u64,
            ate_m: (n > 0).then(|| (sq_sum / n as f64).sqrt()),
            depth_range_m: [DEPTH_RANGE.0, DEPTH_RANGE.1],
            sequences,
        })
    }
}

/// The live node's ground truth: subscriptions to the `ground_truth_*_topic` parameters
/// that are set (none by default), an [`Evaluator`] fed by them and by the inference
/// thread, and the per-frame scores for the Rerun log.
pub struct LiveTruth {
    evaluator: std::sync::Mutex<Evaluator>,
    /// Scores that came with late ground truth, waiting for the inference thread.
    late: std::sync::Mutex<Vec<FrameScores>>,
    /// Frame index of each recent logged stamp.
    frames: std::sync::Mutex<BTreeMap<i64, u64>>,
    images: Vec<(TruthKind, String, ros2_client::Subscription<Image>)>,
    odom: Option<(String, ros2_client::Subscription<Odometry>)>,
}

impl LiveTruth {
    /// Subscribes the ground-truth topics the parameters name (best effort, so any
    /// publisher matches). With none named, [`LiveTruth::receive`] never returns and
    /// [`LiveTruth::frame`] returns nothing.
    pub fn subscribe(
        node: &mut ros2_client::Node,
        cl: &crate::params::CommandLine,
        params: &crate::params::NodeParams,
    ) -> anyhow::Result<LiveTruth> {
        use scenefilter_msgs::RosMessage;
        let qos = crate::qos::sensor_data(10);
        let topic = |node: &mut ros2_client::Node, name: &str, package: &str, type_name: &str| {
            let resolved = cl.resolve_topic(name);
            let ros_name = ros2_client::Name::parse(&resolved)
                .map_err(|e| anyhow::anyhow!("topic `{resolved}` (from `{name}`): {e:?}"))?;
            let t = node
                .create_topic(
                    &ros_name,
                    ros2_client::MessageTypeName::new(package, type_name),
                    &qos,
                )
                .map_err(|e| anyhow::anyhow!("topic `{resolved}`: {e:?}"))?;
            tracing::info!("ground truth from {resolved}");
            anyhow::Ok((t, resolved))
        };
        let mut images = Vec::new();
        for (kind, name) in [
            (
                TruthKind::Segmentation,
                &params.ground_truth_segmentation_topic,
            ),
            (TruthKind::Depth, &params.ground_truth_depth_topic),
        ] {
            if name.is_empty() {
                continue;
            }
            let (t, resolved) = topic(node, name, Image::PACKAGE, Image::NAME)?;
            let sub = node
                .create_subscription::<Image>(&t, None)
                .map_err(|e| anyhow::anyhow!("subscribe {resolved}: {e:?}"))?;
            images.push((kind, resolved, sub));
        }
        let odom = if params.ground_truth_odom_topic.is_empty() {
            None
        } else {
            let (t, resolved) = topic(
                node,
                &params.ground_truth_odom_topic,
                Odometry::PACKAGE,
                Odometry::NAME,
            )?;
            let sub = node
                .create_subscription::<Odometry>(&t, None)
                .map_err(|e| anyhow::anyhow!("subscribe {resolved}: {e:?}"))?;
            Some((resolved, sub))
        };
        Ok(LiveTruth {
            evaluator: Default::default(),
            late: Default::default(),
            frames: Default::default(),
            images,
            odom,
        })
    }

    /// Whether any ground-truth topic is subscribed.
    pub fn is_on(&self) -> bool {
        !self.images.is_empty() || self.odom.is_some()
    }

    fn late_scores(&self, scores: anyhow::Result<Option<FrameScores>>, warn: &mut bool) {
        match scores {
            Ok(Some(s)) => {
                let mut late = lock(&self.late);
                late.push(s);
                let excess = late.len().saturating_sub(MAX_UNMATCHED);
                late.drain(..excess);
            }
            Ok(None) => {}
            Err(e) => {
                if !std::mem::replace(warn, true) {
                    tracing::warn!("ground truth: {e:#} (further errors not reported)");
                }
            }
        }
    }

    /// Receives the ground truth until the subscriptions end (never, with none).
    pub async fn receive(&self) {
        use futures::StreamExt;
        let image_loops = self.images.iter().map(|(kind, _, sub)| async move {
            let mut stream = std::pin::pin!(sub.async_stream());
            let mut warned = false;
            while let Some(item) = stream.next().await {
                if let Ok((img, _)) = item {
                    let scores = lock(&self.evaluator).truth_image(*kind, &img);
                    self.late_scores(scores, &mut warned);
                }
            }
        });
        let odom_loop = async {
            let Some((_, sub)) = &self.odom else {
                return futures::future::pending::<()>().await;
            };
            let mut stream = std::pin::pin!(sub.async_stream());
            let mut warned = false;
            while let Some(item) = stream.next().await {
                if let Ok((odom, _)) = item {
                    let scores = lock(&self.evaluator).truth_odom(&odom);
                    self.late_scores(scores, &mut warned);
                }
            }
            futures::future::pending::<()>().await
        };
        let images = async {
            futures::future::join_all(image_loops).await;
            futures::future::pending::<()>().await
        };
        futures::future::join(images, odom_loop).await;
    }

    /// A processed frame (logged to Rerun as `frame_index`): scores it and returns the
    /// scores that are ready, as scalar-only Rerun frames (this frame's, and earlier
    /// frames' whose ground truth came late). Nothing when no topic is subscribed.
    pub fn frame(&self, out: &FrameOutput, frame_index: u64) -> Vec<crate::viz::FrameLog> {
        if !self.is_on() {
            return Vec::new();
        }
        let now = lock(&self.evaluator).prediction(out);
        let mut frames = lock(&self.frames);
        frames.insert(out.stamp_ns, frame_index);
        bounded(&mut frames);
        let mut scores = std::mem::take(&mut *lock(&self.late));
        scores.extend(now);
        scores
            .into_iter()
            .map(|s| crate::viz::FrameLog {
                frame_index: frames.get(&s.stamp_ns).copied().unwrap_or(frame_index),
                stamp_ns: s.stamp_ns,
                scalars: s.scalars(),
                ground_truth_pose: s.truth_pose,
                ..Default::default()
            })
            .collect()
    }

    /// The run's metrics so far, `None` without ground truth.
    pub fn metrics(&self) -> Option<Metrics> {
        lock(&self.evaluator).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::FlowUse;
    use scenefilter_msgs::builtin_interfaces::Time;
    use scenefilter_msgs::std_msgs::Header;
    use std::time::Duration;

    fn output(stamp_ns: i64, ids: [u8; 4], depth: [f32; 4], x: f64) -> FrameOutput {
        FrameOutput {
            header: Header::new(Time::from_nanos(stamp_ns).unwrap(), "cam"),
            stamp_ns,
            input_size: (2, 2),
            reset: None,
            flow: FlowUse::Zero,
            flow_used: None,
            class_ids: Some(GrayImage::from_raw(2, 2, ids.to_vec()).unwrap()),
            depth: Some(Float1Image::from_raw(2, 2, depth.to_vec()).unwrap()),
            pose: Isometry3::translation(x, 0.0, 0.0),
            relative: Isometry3::identity(),
            dt: 0.1,
            frame_in_stream: 1,
            step_time: Duration::ZERO,
            other_time: Duration::ZERO,
        }
    }

    fn truth_seg(stamp_ns: i64, ids: [u8; 4]) -> Image {
        scenefilter_msgs::image::from_mono8(
            Header::new(Time::from_nanos(stamp_ns).unwrap(), "cam"),
            &GrayImage::from_raw(2, 2, ids.to_vec()).unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn pairs_by_stamp_whichever_comes_first() {
        let mut e = Evaluator::new();
        // Frame 1: prediction first, then its truth (a perfect segmentation).
        assert_eq!(
            e.prediction(&output(100, [1, 1, 2, 2], [5.0; 4], 0.0)),
            None
        );
        let s = e.truth_image(TruthKind::Segmentation, &truth_seg(100, [1, 1, 2, 2]));
        let s = s.unwrap().unwrap();
        assert_eq!((s.stamp_ns, s.miou), (100, Some(1.0)));
        assert_eq!((s.abs_rel, s.position_error_m), (None, None));
        // Frame 2: truth first (half the pixels wrong), then the prediction.
        assert_eq!(
            e.truth_image(TruthKind::Segmentation, &truth_seg(200, [1, 1, 1, 1]))
                .unwrap(),
            None
        );
        let s = e
            .prediction(&output(200, [1, 1, 2, 2], [5.0; 4], 1.0))
            .unwrap();
        // Class 1: IoU 2/4; class 2: no truth, predicted twice: IoU 0.
        assert_eq!(s.miou, Some(0.25));
        // Truth of a stamp never predicted waits, and is never scored.
        assert_eq!(
            e.truth_image(TruthKind::Segmentation, &truth_seg(300, [0; 4]))
                .unwrap(),
            None
        );
        let m = e.finish().unwrap();
        assert_eq!(m.segmentation_frames, 2);
        assert_eq!(m.pose_frames, 0);
        assert!(m.ate_m.is_none());
    }

    #[test]
    fn scores_say_what_they_hold_and_bad_truth_is_named() {
        let s = FrameScores {
            stamp_ns: 1,
            miou: Some(0.5),
            position_error_m: Some(0.2),
            ..Default::default()
        };
        let names: Vec<String> = s.scalars().into_iter().map(|(k, _)| k).collect();
        assert_eq!(names, ["miou", "position_error_m"]);
        let mut e = Evaluator::new();
        let mut depth_as_seg = truth_seg(5, [0; 4]);
        depth_as_seg.encoding = "32FC1".into();
        let err = e
            .truth_image(TruthKind::Segmentation, &depth_as_seg)
            .unwrap_err();
        assert!(format!("{err:#}").contains(GT_SEGMENTATION), "{err:#}");
        assert!(!e.has_truth());
    }
}
