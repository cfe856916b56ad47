//! Scoring a recorded run against the ground truth of its input bag: the demo's summary
//! table (frames in and out, latency, mIoU, depth AbsRel, ATE).
//!
//! Outputs and ground truth are paired by header stamp. Where the output resolution
//! differs from the ground truth's, the ground truth is sampled at the nearest pixel of
//! each output pixel, so the score is taken at the resolution the node published.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Isometry3;
use scenefilter_model::data::palette::NUM_CLASSES;
use scenefilter_model::metrics::{ate, ConfusionMatrix, DepthAccumulator};
use scenefilter_msgs::bag::{Bag, BagError, ReadOptions};
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::image::{self, ImageError};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;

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
    pub ate_m: Option<f64>,
    /// Key/values of the last diagnostics message whose key names a latency.
    pub latency: Vec<(String, String)>,
}

#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    #[error(transparent)]
    Bag(#[from] BagError),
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

/// Samples `truth` (w x h values) at the nearest pixel of each pixel of an `ow` x `oh` grid.
fn sample_nearest<T: Copy>(truth: &[T], w: usize, h: usize, ow: usize, oh: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(ow * oh);
    for y in 0..oh {
        let sy = ((y as f64 + 0.5) * h as f64 / oh as f64) as usize;
        for x in 0..ow {
            let sx = ((x as f64 + 0.5) * w as f64 / ow as f64) as usize;
            out.push(truth[sy.min(h - 1) * w + sx.min(w - 1)]);
        }
    }
    out
}

/// Scores the outputs recorded in `outputs` against the ground truth in `input`.
pub fn summarise(
    input: &Path,
    outputs: &Path,
    topics: &SummaryTopics,
) -> Result<RunSummary, SummaryError> {
    let input = Bag::open(input)?;
    let outputs = Bag::open(outputs)?;
    let frames = read_topic::<Image>(&input, &topics.camera, image_stamp)?;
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

    let mut confusion = ConfusionMatrix::new(NUM_CLASSES);
    let mut scored = 0usize;
    for (stamp, pred) in &seg {
        let Some(truth) = truth_seg.get(stamp) else {
            continue;
        };
        let p = image::to_mono8(pred).map_err(img_err(&topics.segmentation, *stamp))?;
        let t = image::to_mono8(truth).map_err(img_err(&topics.truth_segmentation, *stamp))?;
        let (ow, oh) = (p.width() as usize, p.height() as usize);
        let t = sample_nearest(t.as_raw(), t.width() as usize, t.height() as usize, ow, oh);
        confusion.add(&t, p.as_raw(), None);
        scored += 1;
    }
    let mut depth_acc = DepthAccumulator::new(1e-3, 1000.0);
    let mut depth_frames = 0usize;
    for (stamp, pred) in &depth {
        let Some(truth) = truth_depth.get(stamp) else {
            continue;
        };
        let p = image::to_float1(pred).map_err(img_err(&topics.depth, *stamp))?;
        let t = image::to_float1(truth).map_err(img_err(&topics.truth_depth, *stamp))?;
        let (ow, oh) = (p.width() as usize, p.height() as usize);
        let t = sample_nearest(t.as_raw(), t.width() as usize, t.height() as usize, ow, oh);
        depth_acc.add(&t, p.as_raw());
        depth_frames += 1;
    }
    let mut est = Vec::new();
    let mut gt = Vec::new();
    for (stamp, o) in &odom {
        let (Some(t), Ok(e)) = (truth_odom.get(stamp), Isometry3::try_from(o)) else {
            continue;
        };
        if let Ok(t) = Isometry3::try_from(t) {
            est.push(e);
            gt.push(t);
        }
    }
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
    Ok(RunSummary {
        input_frames: frames.len(),
        output_frames: odom.len().max(seg.len()),
        scored_frames: scored,
        miou: (scored > 0).then(|| confusion.mean_iou()),
        pixel_accuracy: (scored > 0).then(|| confusion.pixel_accuracy()),
        depth_abs_rel: (depth_frames > 0).then(|| depth_acc.finish().abs_rel),
        ate_m: (est.len() > 1).then(|| ate(&est, &gt)),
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
            ("ATE (m)".to_owned(), f(self.ate_m, 3)),
        ];
        rows.extend(self.latency.iter().map(|(k, v)| (k.clone(), v.clone())));
        let mut out = String::from("| metric | value |\n| --- | --- |\n");
        for (k, v) in rows {
            out.push_str(&format!("| {k} | {v} |\n"));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::sample_nearest;

    #[test]
    fn nearest_sampling_halves_and_keeps() {
        let truth: Vec<u8> = (0..16).collect(); // 4x4
                                                // Each output pixel takes the input pixel under its centre.
        assert_eq!(sample_nearest(&truth, 4, 4, 2, 2), vec![5, 7, 13, 15]);
        assert_eq!(sample_nearest(&truth, 4, 4, 4, 4), truth);
    }
}
