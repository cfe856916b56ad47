//! `bag_replay --rerun`: a bag as Rerun shows it. The camera image (`/camera/image_raw`, or
//! its image_transport twin `/camera/image_raw/compressed`, JPEG or PNG, when the bag has
//! only that), the ground-truth segmentation and depth (`/ground_truth/segmentation`,
//! `/ground_truth/depth`) where the bag has them, the camera pose and the ground-truth
//! trajectory from `/ground_truth/odom`
//! (or, without it, `/tf` transforms to `camera_link`), and the pinhole of
//! `/camera/camera_info` (else the default field of view), on the `frame` and `ros_time`
//! timelines ([`scenefilter_viz`]).
//!
//! Messages are gathered by header stamp into one [`FrameLog`] a frame, given out once every
//! topic the bag has for that stamp came (or, for stamps some topic never reaches, when
//! [`MAX_PENDING`] newer stamps are waiting). Two ways in: [`view_bag`] reads the bag with
//! no DDS at all; [`ReplayTap`] rides along a DDS replay without ever slowing it (bounded,
//! drops counted).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;

use anyhow::Context as _;
use nalgebra::Isometry3;
use scenefilter_msgs::bag::{Bag, BagMessage, OnError, ReadOptions};
use scenefilter_msgs::image;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use scenefilter_msgs::tf2_msgs::TFMessage;

use crate::ground_truth::{GT_DEPTH, GT_ODOM, GT_SEGMENTATION};
use crate::viz::{FrameLog, Pinhole, Plane, RerunSink, Visualizer, DEFAULT_FOV_DEG};

pub const CAMERA: &str = "/camera/image_raw";
/// The camera as image_transport's `compressed` transport (JPEG or PNG), read when the bag
/// has it and no raw camera.
pub const CAMERA_COMPRESSED: &str = "/camera/image_raw/compressed";
pub const CAMERA_INFO: &str = "/camera/camera_info";
pub const TF: &str = "/tf";
/// The child frame whose `/tf` transforms place the camera when there is no odometry.
pub const CAMERA_FRAME: &str = "camera_link";

/// Stamps waiting for their other topics, at most.
pub const MAX_PENDING: usize = 16;

/// Messages queued between a DDS replay and the Rerun thread before new ones are dropped.
pub const TAP_QUEUE: usize = 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    Camera,
    Segmentation,
    Depth,
    Pose,
}

/// Gathers a bag's messages into frames.
pub struct BagView {
    /// The parts every frame gets, from the topics the bag has.
    parts: Vec<Part>,
    /// The raw camera, or its compressed twin when the bag has only that.
    camera_topic: &'static str,
    pose_topic: Option<&'static str>,
    pending: BTreeMap<i64, (FrameLog, Vec<Part>)>,
    camera: Option<Pinhole>,
    next_frame: u64,
    /// Messages that did not decode (reported once a topic).
    pub undecodable: BTreeMap<String, u64>,
}

impl BagView {
    /// A view of the topics `bag` has.
    pub fn new(bag: &Bag) -> Self {
        let has = |t: &str| bag.topic(t).is_some();
        let pose_topic = if has(GT_ODOM) {
            Some(GT_ODOM)
        } else if has(TF) {
            Some(TF)
        } else {
            None
        };
        let mut parts = Vec::new();
        let camera_topic = if !has(CAMERA) && has(CAMERA_COMPRESSED) {
            CAMERA_COMPRESSED
        } else {
            CAMERA
        };
        for (topic, part) in [
            (camera_topic, Part::Camera),
            (GT_SEGMENTATION, Part::Segmentation),
            (GT_DEPTH, Part::Depth),
        ] {
            if has(topic) {
                parts.push(part);
            }
        }
        if pose_topic.is_some() {
            parts.push(Part::Pose);
        }
        BagView {
            parts,
            camera_topic,
            pose_topic,
            pending: BTreeMap::new(),
            camera: None,
            next_frame: 0,
            undecodable: BTreeMap::new(),
        }
    }

    /// The topics the view reads.
    pub fn topics(&self) -> Vec<String> {
        let mut t = vec![self.camera_topic.to_owned(), CAMERA_INFO.to_owned()];
        for (topic, part) in [
            (GT_SEGMENTATION, Part::Segmentation),
            (GT_DEPTH, Part::Depth),
        ] {
            if self.parts.contains(&part) {
                t.push(topic.to_owned());
            }
        }
        t.extend(self.pose_topic.map(str::to_owned));
        t
    }

    /// Whether `topic` is one the view reads.
    pub fn wants(&self, topic: &str) -> bool {
        topic == self.camera_topic
            || topic == CAMERA_INFO
            || (topic == GT_SEGMENTATION && self.parts.contains(&Part::Segmentation))
            || (topic == GT_DEPTH && self.parts.contains(&Part::Depth))
            || Some(topic) == self.pose_topic
    }

    /// Whether the frames carry a ground-truth pose.
    pub fn has_pose(&self) -> bool {
        self.pose_topic.is_some()
    }

    /// Takes one message; returns the frames it completed (oldest first).
    pub fn push(&mut self, msg: &BagMessage) -> Vec<FrameLog> {
        let topic = msg.topic.name.as_str();
        match self.decode(msg) {
            Ok(items) => {
                for (stamp, part, fill) in items {
                    self.add(stamp, part, fill);
                }
            }
            Err(e) => {
                let n = self.undecodable.entry(topic.to_owned()).or_insert(0);
                if *n == 0 {
                    tracing::warn!("{topic}: {e:#} (further errors on it are counted)");
                }
                *n += 1;
            }
        }
        self.ready()
    }

    /// The frames still waiting, complete or not.
    pub fn finish(&mut self) -> Vec<FrameLog> {
        let stamps: Vec<i64> = self.pending.keys().copied().collect();
        stamps.into_iter().filter_map(|s| self.emit(s)).collect()
    }

    #[allow(clippy::type_complexity)]
    fn decode(&mut self, msg: &BagMessage) -> anyhow::Result<Vec<(i64, Part, Fill)>> {
        let topic = msg.topic.name.as_str();
        Ok(match topic {
            CAMERA_INFO => {
                let info: CameraInfo = msg.decode()?;
                if let Some(p) = crate::viz::pinhole_of(&info) {
                    self.camera = Some(p);
                }
                Vec::new()
            }
            CAMERA_COMPRESSED if self.camera_topic == CAMERA_COMPRESSED => {
                let c: CompressedImage = msg.decode()?;
                let rgb = scenefilter_msgs::compressed::decode_rgb8(&c)?;
                let plane = Plane {
                    width: rgb.width(),
                    height: rgb.height(),
                    data: rgb.into_raw(),
                };
                vec![(c.header.stamp.to_nanos(), Part::Camera, Fill::Rgb(plane))]
            }
            CAMERA => {
                let img: Image = msg.decode()?;
                let rgb = image::to_rgb8(&img)?;
                let plane = Plane {
                    width: rgb.width(),
                    height: rgb.height(),
                    data: rgb.into_raw(),
                };
                vec![(img.header.stamp.to_nanos(), Part::Camera, Fill::Rgb(plane))]
            }
            GT_SEGMENTATION => {
                let img: Image = msg.decode()?;
                let ids = image::to_mono8(&img)?;
                let plane = Plane {
                    width: ids.width(),
                    height: ids.height(),
                    data: ids.into_raw(),
                };
                vec![(
                    img.header.stamp.to_nanos(),
                    Part::Segmentation,
                    Fill::Segmentation(plane),
                )]
            }
            GT_DEPTH => {
                let img: Image = msg.decode()?;
                let d = image::to_float1(&img)?;
                let plane = Plane {
                    width: d.width(),
                    height: d.height(),
                    data: d.into_raw(),
                };
                vec![(img.header.stamp.to_nanos(), Part::Depth, Fill::Depth(plane))]
            }
            GT_ODOM => {
                let odom: Odometry = msg.decode()?;
                let pose = Isometry3::try_from(&odom)?;
                vec![(odom.header.stamp.to_nanos(), Part::Pose, Fill::Pose(pose))]
            }
            TF => {
                let tf: TFMessage = msg.decode()?;
                let mut out = Vec::new();
                for t in tf
                    .transforms
                    .iter()
                    .filter(|t| t.child_frame_id == CAMERA_FRAME)
                {
                    let pose = Isometry3::try_from(&t.transform)?;
                    out.push((t.header.stamp.to_nanos(), Part::Pose, Fill::Pose(pose)));
                }
                out
            }
            _ => Vec::new(),
        })
    }

    fn add(&mut self, stamp: i64, part: Part, fill: Fill) {
        let (log, have) = self.pending.entry(stamp).or_insert_with(|| {
            (
                FrameLog {
                    stamp_ns: stamp,
                    ..Default::default()
                },
                Vec::new(),
            )
        });
        match fill {
            Fill::Rgb(p) => log.rgb = Some(p),
            Fill::Segmentation(p) => log.ground_truth_segmentation = Some(p),
            Fill::Depth(p) => log.ground_truth_depth_m = Some(p),
            Fill::Pose(p) => log.ground_truth_pose = Some(p),
        }
        if !have.contains(&part) {
            have.push(part);
        }
    }

    fn ready(&mut self) -> Vec<FrameLog> {
        let complete: Vec<i64> = self
            .pending
            .iter()
            .filter(|(_, (_, have))| self.parts.iter().all(|p| have.contains(p)))
            .map(|(s, _)| *s)
            .collect();
        let mut out: Vec<FrameLog> = Vec::new();
        // Older incomplete stamps go first, so frames come out in stamp order.
        if let Some(&last) = complete.last() {
            let older: Vec<i64> = self.pending.range(..last).map(|(s, _)| *s).collect();
            for s in older {
                out.extend(self.emit(s));
            }
            out.extend(self.emit(last));
        }
        while self.pending.len() > MAX_PENDING {
            let s = *self.pending.keys().next().expect("not empty");
            out.extend(self.emit(s));
        }
        out
    }

    fn emit(&mut self, stamp: i64) -> Option<FrameLog> {
        let (mut log, _) = self.pending.remove(&stamp)?;
        log.frame_index = self.next_frame;
        self.next_frame += 1;
        let size = log
            .rgb
            .as_ref()
            .map(|p| (p.width, p.height))
            .or_else(|| {
                log.ground_truth_segmentation
                    .as_ref()
                    .map(|p| (p.width, p.height))
            })
            .or_else(|| {
                log.ground_truth_depth_m
                    .as_ref()
                    .map(|p| (p.width, p.height))
            });
        if let Some((w, h)) = size {
            log.camera = Some(match &self.camera {
                Some(c) => c.scaled_to(w, h),
                None => Pinhole::with_fov(w, h, DEFAULT_FOV_DEG),
            });
        }
        Some(log)
    }
}

enum Fill {
    Rgb(Plane<u8>),
    Segmentation(Plane<u8>),
    Depth(Plane<f32>),
    Pose(Isometry3<f64>),
}

/// What a bag view logged.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ViewStats {
    /// Messages read for the view.
    pub messages: u64,
    /// Messages a DDS replay went on without (the tap's queue was full).
    pub tap_dropped: u64,
    /// Frames logged, and frames the logging thread dropped.
    pub logged: u64,
    pub log_dropped: u64,
}

impl std::fmt::Display for ViewStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rerun: {} frames logged from {} messages ({} messages skipped to keep up with the replay, {} frames dropped by the log)",
            self.logged, self.messages, self.tap_dropped, self.log_dropped
        )
    }
}

/// Reads every frame of `bag` (from `start_ns`) into `sink`, with no DDS: as fast as the
/// logging goes, nothing dropped.
pub fn view_bag(bag: &Bag, sink: &RerunSink, start_ns: Option<u64>) -> anyhow::Result<ViewStats> {
    let mut view = BagView::new(bag);
    let viz = Visualizer::start(sink, "scenefilter_bag")
        .context("rerun")?
        .context("--rerun off: nothing to log")?;
    let options = ReadOptions {
        topics: Some(view.topics()),
        start_ns,
        end_ns: None,
        on_error: OnError::SkipRest,
    };
    let mut stats = ViewStats::default();
    let mut messages = bag.messages(&options)?;
    for msg in messages.by_ref() {
        let msg = msg?;
        stats.messages += 1;
        for frame in view.push(&msg) {
            viz.log_waiting(frame);
        }
    }
    for problem in messages.problems() {
        tracing::warn!("{}: {problem}", bag.path().display());
    }
    for frame in view.finish() {
        viz.log_waiting(frame);
    }
    let v = viz.finish().context("rerun")?;
    stats.logged = v.logged;
    stats.log_dropped = v.dropped;
    Ok(stats)
}

/// The nice value of `bag_replay`'s Rerun threads (the replay runs at the process's).
pub const LOG_NICE: i32 = 10;

/// Lowers the calling thread's priority by [`LOG_NICE`] (Linux: per thread, inherited by
/// the threads it starts); best effort.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority on the calling thread (who = 0) has no memory effects.
    unsafe {
        let now = libc::getpriority(libc::PRIO_PROCESS, 0);
        libc::setpriority(libc::PRIO_PROCESS, 0, now + LOG_NICE);
    }
}

/// A view that rides along a DDS replay: [`ReplayTap::offer`] is called on the replay
/// thread for every message and never waits (a message that finds the queue full is
/// skipped and counted); a thread of its own decodes and logs.
pub struct ReplayTap {
    queue: SyncSender<BagMessage>,
    queued: Arc<AtomicUsize>,
    dropped: AtomicU64,
    topics: Vec<String>,
    worker: JoinHandle<anyhow::Result<(u64, crate::viz::VizStats)>>,
}

impl ReplayTap {
    /// Starts the Rerun sink and the view's thread for `bag`. The thread, and the Rerun
    /// threads it starts, run at a lower priority ([`LOG_NICE`]) than the replay, so on a
    /// busy machine the replay gets the CPU first.
    pub fn start(bag: &Bag, sink: &RerunSink) -> anyhow::Result<ReplayTap> {
        let mut view = BagView::new(bag);
        let topics = view.topics();
        let (queue, rx): (SyncSender<BagMessage>, Receiver<BagMessage>) = sync_channel(TAP_QUEUE);
        let queued = Arc::new(AtomicUsize::new(0));
        let (started_tx, started_rx) = sync_channel::<anyhow::Result<()>>(1);
        let sink = sink.clone();
        let worker = {
            let queued = queued.clone();
            std::thread::Builder::new()
                .name("rerun-bag".into())
                .spawn(move || {
                    lower_priority();
                    let viz = match Visualizer::start(&sink, "scenefilter_bag") {
                        Ok(Some(viz)) => {
                            let _ = started_tx.send(Ok(()));
                            viz
                        }
                        Ok(None) => {
                            let _ = started_tx
                                .send(Err(anyhow::anyhow!("--rerun off: nothing to log")));
                            return Ok((0, Default::default()));
                        }
                        Err(e) => {
                            let _ = started_tx.send(Err(anyhow::Error::new(e).context("rerun")));
                            return Ok((0, Default::default()));
                        }
                    };
                    let mut messages = 0u64;
                    for msg in rx {
                        queued.fetch_sub(1, Ordering::AcqRel);
                        messages += 1;
                        for frame in view.push(&msg) {
                            viz.log(frame);
                        }
                    }
                    for frame in view.finish() {
                        viz.log(frame);
                    }
                    Ok((messages, viz.finish()?))
                })
                .context("starting the rerun thread")?
        };
        started_rx
            .recv()
            .map_err(|_| anyhow::anyhow!("the rerun thread ended at start"))??;
        Ok(ReplayTap {
            queue,
            queued,
            dropped: AtomicU64::new(0),
            topics,
            worker,
        })
    }

    /// Hands a message to the view without waiting; `false` when it was skipped.
    pub fn offer(&self, msg: &BagMessage) -> bool {
        if !self.topics.iter().any(|t| *t == msg.topic.name) {
            return true;
        }
        // Check for room before copying the message: a full queue costs the replay nothing.
        if self.queued.load(Ordering::Acquire) >= TAP_QUEUE {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        self.queued.fetch_add(1, Ordering::AcqRel);
        if self.queue.try_send(msg.clone()).is_err() {
            self.queued.fetch_sub(1, Ordering::AcqRel);
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        true
    }

    /// Logs what is queued, flushes the sink and stops the thread.
    pub fn finish(self) -> anyhow::Result<ViewStats> {
        let tap_dropped = self.dropped.load(Ordering::Relaxed);
        drop(self.queue);
        let (messages, v) = self
            .worker
            .join()
            .map_err(|_| anyhow::anyhow!("the rerun thread panicked"))??;
        Ok(ViewStats {
            messages,
            tap_dropped,
            logged: v.logged,
            log_dropped: v.dropped,
        })
    }
}
