//! Scoring a recorded run against the ground truth of its input bag: the demo's summary
//! table (frames in and out, latency, mIoU, depth AbsRel and RMSE, ATE), overall and per
//! sequence.
//!
//! The scoring is the node's own ([`crate::ground_truth::Evaluator`]): outputs and ground
//! truth are paired by header stamp, predictions are brought to the ground truth's
//! resolution, depth counts over the project's one range (0.1-100 m, as `evaluate`), and
//! the run falls into sequences where the output stamps jump or go back, each trajectory
//! scored from its own first pose.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Isometry3;
use scenefilter_msgs::bag::{Bag, BagError, ReadOptions};
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::image::{self, ImageError};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CompressedImage, Image};

use crate::ground_truth::{Evaluator, SequenceMetrics, TruthKind, DEPTH_RANGE};

/// The topics a run is scored on.
#[derive(Debug, Clone)]
pub struct SummaryTopics {
    pub camera: String,
    pub truth_segmentation: String,
    pub truth_depth: String,
    pub truth_odom: String,
    pub segmentation: String,
    pub depth: String,
    pub odom: String,
    pub diagnostics: String,
}

impl Default for SummaryTopics {
    fn default() -> Self {
        SummaryTopics {
            camera: "/camera/image_raw".into(),
            truth_segmentation: "/ground_truth/segmentation".into(),
            truth_depth: "/ground_truth/depth".into(),
            truth_odom: "/ground_truth/odom".into(),
            segmentation: "/scenefilter/segmentation".into(),
            depth: "/scenefilter/depth".into(),
            odom: "/scenefilter/odom".into(),
            diagnostics: "/diagnostics".into(),
        }
    }
}

/// The demo's summary.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RunSummary {
    pub input_frames: usize,
    pub output_frames: usize,
    pub scored_frames: usize,
    pub miou: Option<f64>,
    pub pixel_accuracy: Option<f64>,
    pub depth_abs_rel: Option<f64>,
    pub depth_rmse_m: Option<f64>,
    /// The depth range counted, `(min, max]` metres.
    pub depth_range_m: [f64; 2],
    pub ate_m: Option<f64>,
    /// The metrics of each sequence.
    pub sequences: Vec<SequenceMetrics>,
    /// Key/values of the last diagnostics message whose key names a latency.
    pub latency: Vec<(String, String)>,
}

#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    #[error(transparent)]
    Bag(#[from] BagError),
    #[error("ground truth: {0:#}")]
    Truth(anyhow::Error),
    #[error("{topic} at stamp {stamp_ns} ns: {source}")]
    Image {
        topic: String,
        stamp_ns: i64,
        source: ImageError,
    },
}

type Stamped<T> = BTreeMap<i64, T>;

fn read_topic<T: scenefilter_msgs::RosMessage>(
    bag: &Bag,
    topic: &str,
    stamp: impl Fn(&T) -> i64,
) -> Result<Stamped<T>, BagError> {
    let mut out = BTreeMap::new();
    if bag.topic(topic).is_none() {
        return Ok(out);
    }
    // Read only this topic: the bag's images are not decoded once per topic.
    let options = ReadOptions {
        topics: Some(vec![topic.to_owned()]),
        ..ReadOptions::default()
    };
    for msg in bag.messages(&options)? {
        let value: T = msg?.decode()?;
        out.insert(stamp(&value), value);
    }
    Ok(out)
}

fn image_stamp(img: &Image) -> i64 {
    img.header.stamp.to_nanos()
}

/// Scores the outputs recorded in `outputs` against the ground truth in `input`.
pub fn summarise(
    input: &Path,
    outputs: &Path,
    topics: &SummaryTopics,
) -> Result<RunSummary, SummaryError> {
    let input = Bag::open(input)?;
    let outputs = Bag::open(outputs)?;
    // The camera's frames, raw or as image_transport's compressed twin.
    let compressed = format!("{}/compressed", topics.camera);
    let frames: Vec<i64> = if input.topic(&topics.camera).is_none() {
        read_topic::<CompressedImage>(&input, &compressed, |c| c.header.stamp.to_nanos())?
            .into_keys()
            .collect()
    } else {
        read_topic::<Image>(&input, &topics.camera, image_stamp)?
            .into_keys()
            .collect()
    };
    let truth_seg = read_topic::<Image>(&input, &topics.truth_segmentation, image_stamp)?;
    let truth_depth = read_topic::<Image>(&input, &topics.truth_depth, image_stamp)?;
    let truth_odom =
        read_topic::<Odometry>(&input, &topics.truth_odom, |o| o.header.stamp.to_nanos())?;
    let seg = read_topic::<Image>(&outputs, &topics.segmentation, image_stamp)?;
    let depth = read_topic::<Image>(&outputs, &topics.depth, image_stamp)?;
    let odom = read_topic::<Odometry>(&outputs, &topics.odom, |o| o.header.stamp.to_nanos())?;
    let diagnostics = read_topic::<DiagnosticArray>(&outputs, &topics.diagnostics, |d| {
        d.header.stamp.to_nanos()
    })?;

    let img_err = |topic: &str, stamp_ns: i64| {
        let topic = topic.to_owned();
        move |source| SummaryError::Image {
            topic,
            stamp_ns,
            source,
        }
    };

    // Every output stamp in order, each fed with its ground truth so that the evaluator's
    // bounded waiting never drops a frame.
    let mut stamps: Vec<i64> = seg
        .keys()
        .chain(depth.keys())
        .chain(odom.keys())
        .copied()
        .collect();
    stamps.sort_unstable();
    stamps.dedup();
    let mut evaluator = Evaluator::new();
    for stamp in stamps {
        let ids = seg
            .get(&stamp)
            .map(|p| image::to_mono8(p).map_err(img_err(&topics.segmentation, stamp)))
            .transpose()?;
        let d = depth
            .get(&stamp)
            .map(|p| image::to_float1(p).map_err(img_err(&topics.depth, stamp)))
            .transpose()?;
        let pose = odom.get(&stamp).and_then(|o| Isometry3::try_from(o).ok());
        evaluator.predicted(stamp, ids, d, pose);
        if let Some(t) = truth_seg.get(&stamp) {
            evaluator
                .truth_image(TruthKind::Segmentation, t)
                .map_err(SummaryError::Truth)?;
        }
        if let Some(t) = truth_depth.get(&stamp) {
            evaluator
                .truth_image(TruthKind::Depth, t)
                .map_err(SummaryError::Truth)?;
        }
        if let Some(t) = truth_odom.get(&stamp) {
            // A ground-truth pose that is no rigid motion is left out, as before.
            if Isometry3::try_from(t).is_ok() {
                evaluator.truth_odom(t).map_err(SummaryError::Truth)?;
            }
        }
    }
    let metrics = evaluator.finish();
    // The last report that saw frames (a report over an idle window has no latencies).
    let latency = diagnostics
        .values()
        .rev()
        .map(|d| {
            d.status
                .iter()
                .flat_map(|s| s.values.iter())
                .filter(|kv| kv.key.contains("latency"))
                .map(|kv| (kv.key.clone(), kv.value.clone()))
                .collect::<Vec<_>>()
        })
        .find(|kv| !kv.is_empty())
        .unwrap_or_default();
    let m = metrics.as_ref();
    Ok(RunSummary {
        input_frames: frames.len(),
        output_frames: odom.len().max(seg.len()),
        scored_frames: m.map_or(0, |m| m.segmentation_frames as usize),
        miou: m.and_then(|m| m.miou),
        pixel_accuracy: m.and_then(|m| m.pixel_accuracy),
        depth_abs_rel: m.and_then(|m| m.depth_abs_rel),
        depth_rmse_m: m.and_then(|m| m.depth_rmse_m),
        depth_range_m: [DEPTH_RANGE.0, DEPTH_RANGE.1],
        ate_m: m.and_then(|m| (m.pose_frames > 1).then_some(m.ate_m).flatten()),
        sequences: m.map(|m| m.sequences.clone()).unwrap_or_default(),
        latency,
    })
}

impl RunSummary {
    /// The summary as a two-column Markdown table.
    pub fn table(&self) -> String {
        let f =
            |v: Option<f64>, digits: usize| v.map_or("n/a".to_owned(), |v| format!("{v:.digits$}"));
        let mut rows = vec![
            ("frames in".to_owned(), self.input_frames.to_string()),
            ("frames out".to_owned(), self.output_frames.to_string()),
            ("frames scored".to_owned(), self.scored_frames.to_string()),
            ("mIoU".to_owned(), f(self.miou, 3)),
            ("pixel accuracy".to_owned(), f(self.pixel_accuracy, 3)),
            ("depth AbsRel".to_owned(), f(self.depth_abs_rel, 3)),
            ("depth RMSE (m)".to_owned(), f(self.depth_rmse_m, 3)),
            (
                "depth range (truth)".to_owned(),
                format!("{}-{} m", self.depth_range_m[0], self.depth_range_m[1]),
            ),
            ("ATE (m)".to_owned(), f(self.ate_m, 3)),
            ("sequences".to_owned(), self.sequences.len().to_string()),
        ];
        rows.extend(self.latency.iter().map(|(k, v)| (k.clone(), v.clone())));
        let mut out = String::from("| metric | value |\n| --- | --- |\n");
        for (k, v) in rows {
            out.push_str(&format!("| {k} | {v} |\n"));
        }
        if !self.sequences.is_empty() {
            out.push_str(
                "\nPer sequence (the overall ATE is the RMS over every sequence's poses):\n\n",
            );
            out.push_str(&crate::ground_truth::sequence_table(
                &self.sequences,
                self.depth_range_m,
            ));
        }
        out
    }
}
