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
    Bag, BagWriter, OnError, QosProfile, ReadOptions, TopicId, WriterOptions,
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
use crate::outputs::{self, Frames, ImageWants};
use crate::params::{CommandLine, NodeParams};
use crate::pipeline::{load_model, Pipeline, PipelineConfig, Wants};
use crate::slot::SlotCounters;
use crate::sync::{Paired, Synchronizer};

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

struct OutTopics {
    segmentation: TopicId,
    segmentation_color: TopicId,
    depth: TopicId,
    pose: TopicId,
    odom: TopicId,
    tf: TopicId,
    diagnostics: TopicId,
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
    let camera_topic = params
        .image_transport
        .topic(&cl.resolve_topic(&params.camera_topic));
    let compressed = params.image_transport == crate::params::ImageTransport::Compressed;
    let flow_topic = cl.resolve_topic(&params.flow_topic);
    if bag.topic(&camera_topic).is_none() {
        let names: Vec<&str> = bag.topics().iter().map(|t| t.name.as_str()).collect();
        let hint = if !compressed && bag.topic(&format!("{camera_topic}/compressed")).is_some() {
            " or read its compressed twin with --image-transport compressed"
        } else {
            ""
        };
        anyhow::bail!(
            "bag {} has no camera topic {camera_topic} (topics: {names:?}); remap with -r {camera_topic}:=NAME{hint}",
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
    let mut evaluation = Evaluator::new();
    let mut step_total = Duration::ZERO;
    let period_ns = (params.diagnostics_period * 1e9) as u64;
    let mut next_report_ns: Option<u64> = None;

    // The recorded clock drives the synchroniser's timeout.
    let clock_base = Instant::now();
    let mut first_log_ns: Option<u64> = None;
    let mut log_of_camera: BTreeMap<i64, u64> = BTreeMap::new();

    let viz = crate::viz::Visualizer::start(&params.rerun, "scenefilter").context("rerun")?;
    let mut logged_frames = 0u64;
    // Frame index of each logged stamp, for the per-frame scores that come later.
    let mut frame_of_stamp: BTreeMap<i64, u64> = BTreeMap::new();
    let log_scores = |viz: &Option<crate::viz::Visualizer>,
                      frame_of_stamp: &BTreeMap<i64, u64>,
                      scores: Option<FrameScores>| {
        let (Some(viz), Some(scores)) = (viz, scores) else {
            return;
        };
        viz.log_waiting(crate::viz::FrameLog {
            frame_index: frame_of_stamp.get(&scores.stamp_ns).copied().unwrap_or(0),
            stamp_ns: scores.stamp_ns,
            scalars: scores.scalars(),
            ground_truth_pose: scores.truth_pose,
            ..Default::default()
        });
    };
    let mut process = |pairs: Vec<Paired<Image, Image>>,
                       pipeline: &mut Pipeline,
                       writer: &mut BagWriter,
                       diagnostics: &mut Diagnostics,
                       evaluation: &mut Evaluator,
                       log_of_camera: &mut BTreeMap<i64, u64>,
                       frame_of_stamp: &mut BTreeMap<i64, u64>|
     -> anyhow::Result<()> {
        for pair in pairs {
            let log_ns = log_of_camera.remove(&pair.stamp_ns).unwrap_or(0);
            let Ok(out) = pipeline.process(&pair.camera, pair.flow.as_ref(), Wants::ALL) else {
                continue; // counted by the pipeline
            };
            step_total += out.step_time;
            let scores = evaluation.prediction(&out);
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
                if let Some(scores) = &scores {
                    log.scalars.extend(scores.scalars());
                    log.ground_truth_pose = scores.truth_pose;
                }
                // Offline nothing is real-time: wait for room instead of dropping.
                viz.log_waiting(log);
                frame_of_stamp.insert(out.stamp_ns, logged_frames);
                bounded(frame_of_stamp);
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
            let decoded = if compressed && name == camera_topic {
                // image_transport's compressed camera: a bad or truncated file is a
                // counted rejection, as bad CDR is.
                match msg.decode::<CompressedImage>() {
                    Ok(c) => match scenefilter_msgs::compressed::decode(&c) {
                        Ok(img) => Ok(img),
                        Err(e) => {
                            pipeline.count_reject("camera_compressed_undecodable");
                            tracing::warn!(
                                "{camera_topic} at {} ns: {e}",
                                c.header.stamp.to_nanos()
                            );
                            continue;
                        }
                    },
                    Err(e) => Err(e),
                }
            } else {
                msg.decode::<Image>()
            };
            let img: Image = match decoded {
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
            let scores = evaluation
                .bag_message(&msg)
                .with_context(|| format!("ground truth in {}", input.display()))?;
            log_scores(&viz, &frame_of_stamp, scores);
            sync.poll(now)
        };
        process(
            pairs,
            &mut pipeline,
            &mut writer,
            &mut diagnostics,
            &mut evaluation,
            &mut log_of_camera,
            &mut frame_of_stamp,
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
                    unread_state_skips: 0,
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
        &mut frame_of_stamp,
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
            unread_state_skips: 0,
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
