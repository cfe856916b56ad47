//! Offline mode, `perception_node --bag IN --out OUT`: the live node's pipeline over a
//! recorded bag without DDS, as fast as the network runs, every output topic written to
//! an MCAP bag. Camera and flow pair through the same [`Synchronizer`], its timeout on the
//! recorded clock (log times), and no frame is dropped for being late.
//!
//! With ground truth in the input (`/ground_truth/segmentation` mono8 class ids,
//! `/ground_truth/depth` 32FC1 metres, `/ground_truth/odom` nav_msgs/Odometry), matched to
//! the outputs by header stamp, it prints and saves mIoU, depth AbsRel and ATE.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use nalgebra::Isometry3;
use scenefilter_model::data::{palette, resize, DepthMap};
use scenefilter_model::metrics::{ate, ConfusionMatrix, DepthAccumulator};
use scenefilter_msgs::bag::{
    Bag, BagWriter, OnError, QosProfile, ReadOptions, TopicId, WriterOptions,
};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::image::{self, Float1Image, GrayImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;

use crate::diagnostics::{Diagnostics, Sources};
use crate::live::sync_config;
use crate::outputs::{self, Frames, ImageWants};
use crate::params::{CommandLine, NodeParams};
use crate::pipeline::{load_model, FrameOutput, Pipeline, PipelineConfig, ResetCause, Wants};
use crate::slot::SlotCounters;
use crate::sync::{Paired, Synchronizer};

pub const GT_SEGMENTATION: &str = "/ground_truth/segmentation";
pub const GT_DEPTH: &str = "/ground_truth/depth";
pub const GT_ODOM: &str = "/ground_truth/odom";

/// Depth range over which AbsRel is taken (metres; CARLA's far plane is 1000 m).
pub const DEPTH_RANGE: (f64, f64) = (1e-3, 1000.0);

/// Ground truth or predictions kept waiting for their partner, at most this many stamps.
const MAX_UNMATCHED: usize = 64;

/// What an offline run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub input: PathBuf,
    pub output: PathBuf,
    pub camera_frames: u64,
    pub flows: u64,
    pub frames_out: u64,
    pub rejected: BTreeMap<String, u64>,
    pub resets: BTreeMap<String, u64>,
    pub missing_flow_zero: u64,
    pub wall_s: f64,
    pub mean_step_ms: f64,
    pub metrics: Option<Metrics>,
    pub metrics_file: Option<PathBuf>,
}

/// Metrics against the bag's ground truth.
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
}

impl Summary {
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "offline: {} -> {}: {} camera frames, {} outputs in {:.1} s ({:.1} ms per step)",
            self.input.display(),
            self.output.display(),
            self.camera_frames,
            self.frames_out,
            self.wall_s,
            self.mean_step_ms
        );
        if !self.rejected.is_empty() {
            s.push_str(&format!("\nrejected: {:?}", self.rejected));
        }
        if !self.resets.is_empty() {
            s.push_str(&format!("\nresets: {:?}", self.resets));
        }
        if let Some(m) = &self.metrics {
            let f = |v: Option<f64>| v.map_or("n/a".to_owned(), |v| format!("{v:.4}"));
            s.push_str(&format!(
                "\nmetrics: mIoU {} ({} frames), depth AbsRel {} ({} frames), ATE {} m ({} poses)",
                f(m.miou),
                m.segmentation_frames,
                f(m.depth_abs_rel),
                m.depth_frames,
                f(m.ate_m),
                m.pose_frames
            ));
        }
        if let Some(p) = &self.metrics_file {
            s.push_str(&format!("\nmetrics saved to {}", p.display()));
        }
        s
    }
}

struct OutTopics {
    segmentation: TopicId,
    segmentation_color: TopicId,
    depth: TopicId,
    pose: TopicId,
    odom: TopicId,
    tf: TopicId,
    diagnostics: TopicId,
}

/// One stream segment's trajectory (a reset that restarts the world starts another).
#[derive(Default)]
struct Segment {
    estimated: Vec<Isometry3<f64>>,
    truth: Vec<Isometry3<f64>>,
}

/// What the network made of one frame: class ids, depth, pose.
type Prediction = (Option<GrayImage>, Option<Float1Image>, Isometry3<f64>);

#[derive(Default)]
struct Evaluation {
    confusion: Option<ConfusionMatrix>,
    seg_frames: u64,
    depth: Option<DepthAccumulator>,
    depth_frames: u64,
    segments: Vec<Segment>,
    gt_seg: BTreeMap<i64, GrayImage>,
    gt_depth: BTreeMap<i64, Float1Image>,
    gt_odom: BTreeMap<i64, Isometry3<f64>>,
    pred: BTreeMap<i64, Prediction>,
    any_truth: bool,
}

fn bounded<V>(map: &mut BTreeMap<i64, V>) {
    while map.len() > MAX_UNMATCHED {
        map.pop_first();
    }
}

impl Evaluation {
    /// The ground-truth pose of the latest stamp read so far.
    fn latest_truth_pose(&self) -> Option<(i64, Isometry3<f64>)> {
        self.gt_odom.last_key_value().map(|(s, p)| (*s, *p))
    }

    fn prediction(&mut self, out: &FrameOutput) {
        if out.reset == Some(ResetCause::StampBackwards) || self.segments.is_empty() {
            self.segments.push(Segment::default());
        }
        self.pred.insert(
            out.stamp_ns,
            (out.class_ids.clone(), out.depth.clone(), out.pose),
        );
        bounded(&mut self.pred);
        self.match_stamp(out.stamp_ns);
    }

    fn match_stamp(&mut self, stamp: i64) {
        let Some((ids, depth, pose)) = self.pred.get(&stamp) else {
            return;
        };
        if let (Some(ids), Some(truth)) = (ids, self.gt_seg.remove(&stamp)) {
            let pred = resize::nearest(
                ids.as_raw(),
                ids.width() as usize,
                ids.height() as usize,
                truth.width() as usize,
                truth.height() as usize,
            );
            self.confusion
                .get_or_insert_with(|| ConfusionMatrix::new(palette::NUM_CLASSES))
                .add(truth.as_raw(), &pred, None);
            self.seg_frames += 1;
        }
        if let (Some(d), Some(truth)) = (depth, self.gt_depth.remove(&stamp)) {
            let pred = resize::depth_aware(
                &DepthMap {
                    width: d.width() as usize,
                    height: d.height() as usize,
                    data: d.as_raw().clone(),
                },
                truth.width() as usize,
                truth.height() as usize,
            );
            self.depth
                .get_or_insert_with(|| DepthAccumulator::new(DEPTH_RANGE.0, DEPTH_RANGE.1))
                .add(truth.as_raw(), &pred);
            self.depth_frames += 1;
        }
        if let Some(truth) = self.gt_odom.remove(&stamp) {
            if let Some(seg) = self.segments.last_mut() {
                seg.estimated.push(*pose);
                seg.truth.push(truth);
            }
        }
        // The prediction stays (bounded) until the other ground-truth topics of its stamp came.
    }

    fn truth(&mut self, msg: &scenefilter_msgs::bag::BagMessage) -> anyhow::Result<()> {
        let name = msg.topic.name.as_str();
        let stamp;
        match name {
            GT_SEGMENTATION => {
                let img: Image = msg.decode()?;
                stamp = img.header.stamp.to_nanos();
                let ids = image::to_mono8(&img).with_context(|| format!("{name} at {stamp} ns"))?;
                self.gt_seg.insert(stamp, ids);
                bounded(&mut self.gt_seg);
            }
            GT_DEPTH => {
                let img: Image = msg.decode()?;
                stamp = img.header.stamp.to_nanos();
                let d = image::to_float1(&img).with_context(|| format!("{name} at {stamp} ns"))?;
                self.gt_depth.insert(stamp, d);
                bounded(&mut self.gt_depth);
            }
            GT_ODOM => {
                let odom: Odometry = msg.decode()?;
                stamp = odom.header.stamp.to_nanos();
                let pose =
                    Isometry3::try_from(&odom).with_context(|| format!("{name} at {stamp} ns"))?;
                self.gt_odom.insert(stamp, pose);
                bounded(&mut self.gt_odom);
            }
            _ => return Ok(()),
        }
        self.any_truth = true;
        self.match_stamp(stamp);
        Ok(())
    }

    fn finish(&self) -> Option<Metrics> {
        if !self.any_truth {
            return None;
        }
        let (mut sq_sum, mut n) = (0.0, 0usize);
        for seg in &self.segments {
            if seg.truth.is_empty() {
                continue;
            }
            // Both trajectories relative to the segment's first matched pose.
            let e0 = seg.estimated[0].inverse();
            let t0 = seg.truth[0].inverse();
            let est: Vec<_> = seg.estimated.iter().map(|p| e0 * p).collect();
            let tru: Vec<_> = seg.truth.iter().map(|p| t0 * p).collect();
            let e = ate(&est, &tru);
            sq_sum += e * e * est.len() as f64;
            n += est.len();
        }
        let depth = self.depth.as_ref().map(|d| d.finish());
        Some(Metrics {
            segmentation_frames: self.seg_frames,
            miou: self.confusion.as_ref().map(|c| c.mean_iou()),
            mean_accuracy: self.confusion.as_ref().map(|c| c.mean_accuracy()),
            pixel_accuracy: self.confusion.as_ref().map(|c| c.pixel_accuracy()),
            depth_frames: self.depth_frames,
            depth_abs_rel: depth.map(|d| d.abs_rel),
            depth_rmse_m: depth.map(|d| d.rmse),
            depth_delta1: depth.map(|d| d.delta1),
            pose_frames: n as u64,
            ate_m: (n > 0).then(|| (sq_sum / n as f64).sqrt()),
        })
    }
}

/// Runs the pipeline over `input`, writing the outputs to the new bag directory `out`.
pub fn run(
    cl: &CommandLine,
    params: &NodeParams,
    input: &Path,
    out: &Path,
) -> anyhow::Result<Summary> {
    let wall = Instant::now();
    let bag = Bag::open(input).with_context(|| format!("opening bag {}", input.display()))?;
    let camera_topic = cl.resolve_topic(&params.camera_topic);
    let flow_topic = cl.resolve_topic(&params.flow_topic);
    if bag.topic(&camera_topic).is_none() {
        let names: Vec<&str> = bag.topics().iter().map(|t| t.name.as_str()).collect();
        anyhow::bail!(
            "bag {} has no camera topic {camera_topic} (topics: {names:?}); remap with -r {camera_topic}:=NAME",
            input.display()
        );
    }
    let (model, _) = load_model(params)?;
    let mut pipeline = Pipeline::new(model, PipelineConfig::from_params(params))
        .with_warn_interval(Duration::from_secs_f64(params.warn_interval));
    let mut sync: Synchronizer<Image, Image> = Synchronizer::new(sync_config(&params.runtime));

    let mut writer = BagWriter::create(out, WriterOptions::default())
        .with_context(|| format!("creating output bag {}", out.display()))?;
    let image_qos = if params.image_reliable {
        QosProfile::reliable(params.image_qos_depth as u32)
    } else {
        QosProfile::sensor_data(params.image_qos_depth as u32)
    };
    let state_qos = QosProfile::reliable(params.state_qos_depth as u32);
    let topics = OutTopics {
        segmentation: writer.add_topic_for::<Image>(
            &cl.resolve_topic(&params.segmentation_topic),
            std::slice::from_ref(&image_qos),
        )?,
        segmentation_color: writer.add_topic_for::<Image>(
            &cl.resolve_topic(&params.segmentation_color_topic),
            std::slice::from_ref(&image_qos),
        )?,
        depth: writer
            .add_topic_for::<Image>(&cl.resolve_topic(&params.depth_topic), &[image_qos])?,
        pose: writer.add_topic_for::<PoseStamped>(
            &cl.resolve_topic(&params.pose_topic),
            std::slice::from_ref(&state_qos),
        )?,
        odom: writer.add_topic_for::<Odometry>(
            &cl.resolve_topic(&params.odom_topic),
            std::slice::from_ref(&state_qos),
        )?,
        tf: writer.add_topic_for::<TFMessage>(
            &cl.resolve_topic(&params.tf_topic),
            std::slice::from_ref(&state_qos),
        )?,
        diagnostics: writer.add_topic_for::<DiagnosticArray>(
            &cl.resolve_topic(&params.diagnostics_topic),
            &[state_qos],
        )?,
    };
    let frames = Frames {
        odom: params.odom_frame.clone(),
        camera: params.camera_frame.clone(),
    };
    let mut diagnostics = Diagnostics::new(
        format!("{}: perception", cl.node_name),
        cl.fully_qualified_name(),
    );
    let mut evaluation = Evaluation::default();
    let mut step_total = Duration::ZERO;
    let period_ns = (params.diagnostics_period * 1e9) as u64;
    let mut next_report_ns: Option<u64> = None;

    // The recorded clock drives the synchroniser's timeout.
    let clock_base = Instant::now();
    let mut first_log_ns: Option<u64> = None;
    let mut log_of_camera: BTreeMap<i64, u64> = BTreeMap::new();

    let viz = crate::viz::Visualizer::start(&params.rerun, "scenefilter").context("rerun")?;
    let mut logged_frames = 0u64;
    let mut last_truth_logged: Option<i64> = None;
    let mut process = |pairs: Vec<Paired<Image, Image>>,
                       pipeline: &mut Pipeline,
                       writer: &mut BagWriter,
                       diagnostics: &mut Diagnostics,
                       evaluation: &mut Evaluation,
                       log_of_camera: &mut BTreeMap<i64, u64>|
     -> anyhow::Result<()> {
        for pair in pairs {
            let log_ns = log_of_camera.remove(&pair.stamp_ns).unwrap_or(0);
            let Ok(out) = pipeline.process(&pair.camera, pair.flow.as_ref(), Wants::ALL) else {
                continue; // counted by the pipeline
            };
            step_total += out.step_time;
            evaluation.prediction(&out);
            let msgs = outputs::build(&out, &frames, ImageWants::ALL)?;
            if let Some(m) = &msgs.segmentation {
                writer.write(topics.segmentation, log_ns, m)?;
            }
            if let Some(m) = &msgs.segmentation_color {
                writer.write(topics.segmentation_color, log_ns, m)?;
            }
            if let Some(m) = &msgs.depth {
                writer.write(topics.depth, log_ns, m)?;
            }
            writer.write(topics.pose, log_ns, &msgs.pose)?;
            writer.write(topics.odom, log_ns, &msgs.odom)?;
            if params.runtime.publish_tf {
                writer.write(topics.tf, log_ns, &msgs.tf)?;
            }
            diagnostics.output(Duration::ZERO, out.step_time);
            if let Some(viz) = &viz {
                let mut log = crate::viz::frame_log_with_camera(&out, logged_frames, &pair.camera);
                // Ground truth may follow the camera in the bag: log the newest pose read.
                if let Some((stamp, pose)) = evaluation.latest_truth_pose() {
                    if last_truth_logged != Some(stamp) {
                        last_truth_logged = Some(stamp);
                        log.ground_truth_pose = Some(pose);
                    }
                }
                // Offline nothing is real-time: wait for room instead of dropping.
                viz.log_waiting(log);
                logged_frames += 1;
            }
        }
        Ok(())
    };

    let options = ReadOptions {
        on_error: OnError::SkipRest,
        ..Default::default()
    };
    let mut messages = bag.messages(&options)?;
    for msg in messages.by_ref() {
        let msg = msg?;
        let first = *first_log_ns.get_or_insert(msg.log_time_ns);
        let now = clock_base + Duration::from_nanos(msg.log_time_ns.saturating_sub(first));
        let name = msg.topic.name.as_str();
        let pairs = if name == camera_topic || name == flow_topic {
            let img: Image = match msg.decode() {
                Ok(img) => img,
                Err(e) => {
                    let cause = if name == camera_topic {
                        "camera_undecodable"
                    } else {
                        "flow_undecodable"
                    };
                    pipeline.count_reject(cause);
                    tracing::warn!("{e}");
                    continue;
                }
            };
            let stamp = img.header.stamp.to_nanos();
            if name == camera_topic {
                diagnostics.input();
                log_of_camera.insert(stamp, msg.log_time_ns);
                bounded(&mut log_of_camera);
                sync.push_camera(stamp, img, now)
            } else {
                sync.push_flow(stamp, img, now)
            }
        } else {
            evaluation
                .truth(&msg)
                .with_context(|| format!("ground truth in {}", input.display()))?;
            sync.poll(now)
        };
        process(
            pairs,
            &mut pipeline,
            &mut writer,
            &mut diagnostics,
            &mut evaluation,
            &mut log_of_camera,
        )?;
        let due = *next_report_ns.get_or_insert(msg.log_time_ns + period_ns);
        if msg.log_time_ns >= due {
            next_report_ns = Some(msg.log_time_ns + period_ns);
            let report = diagnostics.report(
                Time::from_nanos(msg.log_time_ns as i64).unwrap_or_default(),
                &Sources {
                    sync: sync.counters(),
                    slot: SlotCounters::default(),
                    pipeline: pipeline.counters().clone(),
                    unsubscribed_skips: 0,
                },
            );
            writer.write(topics.diagnostics, msg.log_time_ns, &report)?;
        }
    }
    for problem in messages.problems() {
        tracing::warn!("input bag: {problem}");
    }
    let rest = sync.flush();
    process(
        rest,
        &mut pipeline,
        &mut writer,
        &mut diagnostics,
        &mut evaluation,
        &mut log_of_camera,
    )?;
    if let Some(viz) = viz {
        let stats = viz.finish().context("rerun")?;
        tracing::info!("rerun: {} frames logged", stats.logged);
    }
    let end_ns = bag.end_ns();
    let report = diagnostics.report(
        Time::from_nanos(end_ns as i64).unwrap_or_default(),
        &Sources {
            sync: sync.counters(),
            slot: SlotCounters::default(),
            pipeline: pipeline.counters().clone(),
            unsubscribed_skips: 0,
        },
    );
    writer.write(topics.diagnostics, end_ns, &report)?;
    writer.finish().context("finishing the output bag")?;

    let counters = pipeline.counters();
    let sync_counters = sync.counters();
    let metrics = evaluation.finish();
    let mut summary = Summary {
        input: input.to_owned(),
        output: out.to_owned(),
        camera_frames: sync_counters.cameras,
        flows: sync_counters.flows,
        frames_out: counters.processed,
        rejected: counters
            .rejected
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
        resets: counters
            .resets
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
        missing_flow_zero: sync_counters.missing_flow_zero,
        wall_s: wall.elapsed().as_secs_f64(),
        mean_step_ms: step_total.as_secs_f64() * 1e3 / counters.processed.max(1) as f64,
        metrics,
        metrics_file: None,
    };
    let metrics_path = cl
        .metrics
        .clone()
        .unwrap_or_else(|| out.join("metrics.json"));
    if summary.metrics.is_some() {
        summary.metrics_file = Some(metrics_path.clone());
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(&metrics_path, json)
            .with_context(|| format!("writing metrics to {}", metrics_path.display()))?;
    }
    Ok(summary)
}

/// `Image`'s ROS type name, for callers that check the output bag.
pub fn image_type() -> String {
    Image::type_name()
}
