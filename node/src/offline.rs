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
use scenefilter_msgs::bag::{
    Bag, BagError, BagMessage, BagWriter, OnError, QosProfile, ReadOptions, TopicId, WriterOptions,
};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::geometry_msgs::PoseStamped;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CompressedImage, Image};
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::RosMessage;

use crate::diagnostics::{Diagnostics, Sources};
use crate::ground_truth::{bounded, Evaluator, FrameScores};
use crate::live::sync_config;
use crate::outputs::{self, Frames, Kind, Output, OutputMessage, OutputSet, Sink, OUTPUTS};
use crate::params::{CommandLine, ImageTransport, NodeParams};
use crate::pipeline::{load_model, Pipeline, PipelineConfig, Wants};
use crate::slot::SlotCounters;
use crate::sync::{Paired, Synchronizer};
use crate::viz::{frame_log_with_camera, FrameLog, Visualizer};

pub use crate::ground_truth::{Metrics, DEPTH_RANGE, GT_DEPTH, GT_ODOM, GT_SEGMENTATION};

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
    /// Frames by the flow they ran with (`topic`, `internal`, `zero`).
    pub flow_sources: BTreeMap<String, u64>,
    pub wall_s: f64,
    pub mean_step_ms: f64,
    pub metrics: Option<Metrics>,
    pub metrics_file: Option<PathBuf>,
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
        s.push_str(&format!("\nflow sources: {:?}", self.flow_sources));
        if let Some(m) = &self.metrics {
            let f = |v: Option<f64>| v.map_or("n/a".to_owned(), |v| format!("{v:.4}"));
            s.push_str(&format!(
                "\nmetrics: mIoU {} ({} frames), depth AbsRel {} RMSE {} m ({} frames, truth in {}-{} m), ATE {} m ({} poses; sequences: {})",
                f(m.miou),
                m.segmentation_frames,
                f(m.depth_abs_rel),
                f(m.depth_rmse_m),
                m.depth_frames,
                m.depth_range_m[0],
                m.depth_range_m[1],
                f(m.ate_m),
                m.pose_frames,
                m.sequences.len()
            ));
            if m.sequences.len() > 1 {
                s.push('\n');
                s.push_str(&m.sequence_table());
            }
        }
        if let Some(p) = &self.metrics_file {
            s.push_str(&format!("\nmetrics saved to {}", p.display()));
        }
        s
    }
}

/// The output bag: one topic per row of [`OUTPUTS`].
struct BagSink {
    writer: BagWriter,
    topics: Vec<TopicId>,
}

impl BagSink {
    fn create(out: &Path, cl: &CommandLine, params: &NodeParams) -> anyhow::Result<BagSink> {
        let mut writer = BagWriter::create(out, WriterOptions::default())
            .with_context(|| format!("creating output bag {}", out.display()))?;
        let mut topics = Vec::with_capacity(OUTPUTS.len());
        for spec in &OUTPUTS {
            let qos = match spec.qos.of(params) {
                (true, depth) => QosProfile::reliable(depth as u32),
                (false, depth) => QosProfile::sensor_data(depth as u32),
            };
            let name = cl.resolve_topic((spec.topic)(params));
            topics.push(match spec.kind {
                Kind::Image => writer.add_topic_for::<Image>(&name, &[qos])?,
                Kind::PoseStamped => writer.add_topic_for::<PoseStamped>(&name, &[qos])?,
                Kind::Odometry => writer.add_topic_for::<Odometry>(&name, &[qos])?,
                Kind::TFMessage => writer.add_topic_for::<TFMessage>(&name, &[qos])?,
                Kind::DiagnosticArray => writer.add_topic_for::<DiagnosticArray>(&name, &[qos])?,
            });
        }
        Ok(BagSink { writer, topics })
    }
}

impl Sink for BagSink {
    type Error = BagError;
    fn send(&mut self, output: Output, msg: OutputMessage, log_ns: u64) -> Result<(), BagError> {
        let topic = self.topics[output as usize];
        match &msg {
            OutputMessage::Image(m) => self.writer.write(topic, log_ns, m),
            OutputMessage::PoseStamped(m) => self.writer.write(topic, log_ns, m),
            OutputMessage::Odometry(m) => self.writer.write(topic, log_ns, m),
            OutputMessage::TFMessage(m) => self.writer.write(topic, log_ns, m),
            OutputMessage::DiagnosticArray(m) => self.writer.write(topic, log_ns, m),
        }
    }
}

/// The state of an offline run between the bag's messages.
struct Offline<'a> {
    params: &'a NodeParams,
    camera_topic: String,
    flow_topic: String,
    compressed: bool,
    pipeline: Pipeline,
    sync: Synchronizer<Image, Image>,
    sink: BagSink,
    frames: Frames,
    diagnostics: Diagnostics,
    evaluation: Evaluator,
    viz: Option<Visualizer>,
    step_total: Duration,
    /// The log time of each camera frame waiting for its flow, by stamp.
    log_of_camera: BTreeMap<i64, u64>,
    logged_frames: u64,
    /// Frame index of each logged stamp, for the per-frame scores that come later.
    frame_of_stamp: BTreeMap<i64, u64>,
}

impl<'a> Offline<'a> {
    fn new(
        cl: &CommandLine,
        params: &'a NodeParams,
        camera_topic: String,
        out: &Path,
    ) -> anyhow::Result<Self> {
        let (model, _) = load_model(params)?;
        Ok(Offline {
            params,
            camera_topic,
            // flow_source internal: the bag's flow topic, if any, is not read.
            flow_topic: if params.runtime.flow_source.uses_topic() {
                cl.resolve_topic(&params.flow_topic)
            } else {
                String::new()
            },
            compressed: params.image_transport == ImageTransport::Compressed,
            pipeline: Pipeline::new(model, PipelineConfig::from_params(params))
                .with_warn_interval(Duration::from_secs_f64(params.warn_interval)),
            sync: Synchronizer::new(sync_config(&params.runtime)),
            sink: BagSink::create(out, cl, params)?,
            frames: Frames::from_params(params),
            diagnostics: Diagnostics::new(
                format!("{}: perception", cl.node_name),
                cl.fully_qualified_name(),
            ),
            evaluation: Evaluator::new(),
            viz: Visualizer::start(&params.rerun, "scenefilter").context("rerun")?,
            step_total: Duration::ZERO,
            log_of_camera: BTreeMap::new(),
            logged_frames: 0,
            frame_of_stamp: BTreeMap::new(),
        })
    }

    /// A message of the input bag: camera and flow go to the synchroniser, ground truth to
    /// the evaluation. Returns the pairs ready to run, `None` for a counted rejection.
    fn receive(
        &mut self,
        msg: &BagMessage,
        now: Instant,
    ) -> anyhow::Result<Option<Vec<Paired<Image, Image>>>> {
        let name = msg.topic.name.as_str();
        let is_camera = name == self.camera_topic;
        if !is_camera && name != self.flow_topic {
            let scores = self.evaluation.bag_message(msg)?;
            self.log_scores(scores);
            return Ok(Some(self.sync.poll(now)));
        }
        let undecodable = if is_camera {
            "camera_undecodable"
        } else {
            "flow_undecodable"
        };
        let img = match decode_image(msg, self.compressed && is_camera, undecodable) {
            Ok(img) => img,
            Err(cause) => {
                self.pipeline.count_reject(cause);
                return Ok(None);
            }
        };
        let stamp = img.header.stamp.to_nanos();
        Ok(Some(if is_camera {
            self.diagnostics.input();
            self.log_of_camera.insert(stamp, msg.log_time_ns);
            bounded(&mut self.log_of_camera);
            self.sync.push_camera(stamp, img, now)
        } else {
            self.sync.push_flow(stamp, img, now)
        }))
    }

    /// Runs the pipeline on each pair and writes what it yields.
    fn process(&mut self, pairs: Vec<Paired<Image, Image>>) -> anyhow::Result<()> {
        for pair in pairs {
            let log_ns = self.log_of_camera.remove(&pair.stamp_ns).unwrap_or(0);
            let Ok(out) = self
                .pipeline
                .process(&pair.camera, pair.flow.as_ref(), Wants::ALL)
            else {
                continue; // counted by the pipeline
            };
            self.step_total += out.step_time;
            let scores = self.evaluation.prediction(&out);
            let publish_tf = self.params.runtime.publish_tf;
            let all = OutputSet::ALL;
            let delivery = outputs::deliver(
                &mut self.sink,
                &out,
                &self.frames,
                all,
                all,
                publish_tf,
                log_ns,
            )?;
            if let Some(e) = delivery.error {
                return Err(e.into());
            }
            self.diagnostics.output(Duration::ZERO, out.step_time);
            if let Some(viz) = &self.viz {
                let mut log = frame_log_with_camera(&out, self.logged_frames, &pair.camera);
                if let Some(scores) = &scores {
                    log.scalars.extend(scores.scalars());
                    log.ground_truth_pose = scores.truth_pose;
                }
                // Offline nothing is real-time: wait for room instead of dropping.
                viz.log_waiting(log);
                self.frame_of_stamp.insert(out.stamp_ns, self.logged_frames);
                bounded(&mut self.frame_of_stamp);
                self.logged_frames += 1;
            }
        }
        Ok(())
    }

    /// Logs the scores of a ground-truth message that came after its frame.
    fn log_scores(&self, scores: Option<FrameScores>) {
        let (Some(viz), Some(scores)) = (&self.viz, scores) else {
            return;
        };
        viz.log_waiting(FrameLog {
            frame_index: self
                .frame_of_stamp
                .get(&scores.stamp_ns)
                .copied()
                .unwrap_or(0),
            stamp_ns: scores.stamp_ns,
            scalars: scores.scalars(),
            ground_truth_pose: scores.truth_pose,
            ..Default::default()
        });
    }

    /// What the run did (`wall_s` is left to the caller).
    fn summary(&self, input: &Path, out: &Path) -> Summary {
        let counters = self.pipeline.counters();
        let sync_counters = self.sync.counters();
        let names = |m: &BTreeMap<&'static str, u64>| -> BTreeMap<String, u64> {
            m.iter().map(|(k, v)| (k.to_string(), *v)).collect()
        };
        Summary {
            input: input.to_owned(),
            output: out.to_owned(),
            camera_frames: sync_counters.cameras,
            flows: sync_counters.flows,
            frames_out: counters.processed,
            rejected: names(&counters.rejected),
            resets: names(&counters.resets),
            missing_flow_zero: sync_counters.missing_flow_zero,
            flow_sources: names(&counters.flow_sources),
            wall_s: 0.0,
            mean_step_ms: self.step_total.as_secs_f64() * 1e3 / counters.processed.max(1) as f64,
            metrics: self.evaluation.finish(),
            metrics_file: None,
        }
    }

    /// Writes a `/diagnostics` report at log time `ns`.
    fn report(&mut self, ns: u64) -> anyhow::Result<()> {
        let report = self.diagnostics.report(
            Time::from_nanos(ns as i64).unwrap_or_default(),
            &Sources {
                sync: self.sync.counters(),
                slot: SlotCounters::default(),
                pipeline: self.pipeline.counters().clone(),
                unsubscribed_skips: 0,
                unread_state_skips: 0,
            },
        );
        let msg = OutputMessage::DiagnosticArray(report);
        Ok(self.sink.send(Output::Diagnostics, msg, ns)?)
    }
}

/// The camera topic of `params` in `bag`, or an error that lists the bag's topics.
fn camera_topic(
    bag: &Bag,
    input: &Path,
    cl: &CommandLine,
    params: &NodeParams,
) -> anyhow::Result<String> {
    let camera_topic = params
        .image_transport
        .topic(&cl.resolve_topic(&params.camera_topic));
    if bag.topic(&camera_topic).is_some() {
        return Ok(camera_topic);
    }
    let compressed = params.image_transport == ImageTransport::Compressed;
    let names: Vec<&str> = bag.topics().iter().map(|t| t.name.as_str()).collect();
    let hint = if !compressed && bag.topic(&format!("{camera_topic}/compressed")).is_some() {
        " or read its compressed twin with --image-transport compressed"
    } else {
        ""
    };
    anyhow::bail!(
        "bag {} has no camera topic {camera_topic} (topics: {names:?}); remap with -r {camera_topic}:=NAME{hint}",
        input.display()
    )
}

/// A camera or flow message as an image; `Err(cause)` for a counted rejection, `undecodable`
/// for bad CDR.
fn decode_image(
    msg: &BagMessage,
    compressed: bool,
    undecodable: &'static str,
) -> Result<Image, &'static str> {
    if compressed {
        // image_transport's compressed camera: a bad or truncated file is a counted
        // rejection, as bad CDR is.
        let c = msg.decode::<CompressedImage>().map_err(|e| {
            tracing::warn!("{e}");
            undecodable
        })?;
        return scenefilter_msgs::compressed::decode(&c).map_err(|e| {
            let stamp = c.header.stamp.to_nanos();
            tracing::warn!("{} at {stamp} ns: {e}", msg.topic.name);
            "camera_compressed_undecodable"
        });
    }
    msg.decode::<Image>().map_err(|e| {
        tracing::warn!("{e}");
        undecodable
    })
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
    let mut run = Offline::new(cl, params, camera_topic(&bag, input, cl, params)?, out)?;
    let period_ns = (params.diagnostics_period * 1e9) as u64;
    let mut next_report_ns: Option<u64> = None;
    // The recorded clock drives the synchroniser's timeout.
    let clock_base = Instant::now();
    let mut first_log_ns: Option<u64> = None;

    let options = ReadOptions {
        on_error: OnError::SkipRest,
        ..Default::default()
    };
    let mut messages = bag.messages(&options)?;
    for msg in messages.by_ref() {
        let msg = msg?;
        let first = *first_log_ns.get_or_insert(msg.log_time_ns);
        let now = clock_base + Duration::from_nanos(msg.log_time_ns.saturating_sub(first));
        let Some(pairs) = run
            .receive(&msg, now)
            .with_context(|| format!("ground truth in {}", input.display()))?
        else {
            continue; // a counted rejection
        };
        run.process(pairs)?;
        let due = *next_report_ns.get_or_insert(msg.log_time_ns + period_ns);
        if msg.log_time_ns >= due {
            next_report_ns = Some(msg.log_time_ns + period_ns);
            run.report(msg.log_time_ns)?;
        }
    }
    for problem in messages.problems() {
        tracing::warn!("input bag: {problem}");
    }
    let rest = run.sync.flush();
    run.process(rest)?;
    if let Some(viz) = run.viz.take() {
        let stats = viz.finish().context("rerun")?;
        tracing::info!("rerun: {} frames logged", stats.logged);
    }
    run.report(bag.end_ns())?;
    let mut summary = run.summary(input, out);
    run.sink
        .writer
        .finish()
        .context("finishing the output bag")?;
    summary.wall_s = wall.elapsed().as_secs_f64();
    if summary.metrics.is_some() {
        let path = cl
            .metrics
            .clone()
            .unwrap_or_else(|| out.join("metrics.json"));
        summary.metrics_file = Some(path.clone());
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(&path, json)
            .with_context(|| format!("writing metrics to {}", path.display()))?;
    }
    Ok(summary)
}

/// `Image`'s ROS type name, for callers that check the output bag.
pub fn image_type() -> String {
    Image::type_name()
}
