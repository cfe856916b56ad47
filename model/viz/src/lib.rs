//! Rerun visualisation of a scenefilter stream: the camera in the odom frame with its
//! pinhole, the RGB input, the segmentation and depth outputs and their ground truth, the
//! predicted and ground-truth trajectories, and per-frame scalars, on the `ros_time` and
//! `frame` timelines. Plain data in ([`FrameLog`]), no ROS types: the node, `bag_replay`
//! and `evaluate` all log through it.
//!
//! | entity | what |
//! | --- | --- |
//! | `world` | ViewCoordinates FLU (REP-103), the AnnotationContext of the 22 classes (static) |
//! | `world/camera` | Transform3D in the odom frame (the predicted pose, else the ground truth), Pinhole |
//! | `world/camera/image` | Image, RGB |
//! | `world/camera/segmentation`, `world/camera/depth` | SegmentationImage, DepthImage (metres): predictions |
//! | `world/camera/ground_truth/segmentation`, `.../depth` | the same for the ground truth |
//! | `flow` | Image, RGB: the optical flow the network ran with, on the colour wheel, at the model's input size (a 2D view: not under the camera's pinhole, whose size is the outputs') |
//! | `world/trajectory/predicted`, `world/trajectory/ground_truth` | LineStrips3D, growing |
//! | `metrics/NAME` | Scalars |
//!
//! Logging never blocks the caller: frames go through a bounded queue to a logging thread
//! that owns the rerun `RecordingStream`; when the queue is full the frame is dropped and
//! counted, and the first drop is reported once. Built without the `rerun` cargo feature,
//! [`Visualizer::start`] refuses every sink but `off` with an error that says how to
//! enable it.
//!
//! Without the `rerun` feature the crate needs only std, nalgebra, thiserror and tracing (the
//! class palette of scenefilter-data comes with the feature), so the `params` fuzz target and
//! other light users depend on it cheaply.

use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

use nalgebra::Isometry3;

/// The viewer's default gRPC endpoint (`rerun --serve` / the native viewer).
pub const DEFAULT_VIEWER_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Whether this build logs to Rerun (the `rerun` cargo feature); without it every sink
/// but `off` is refused ([`VizError::NotBuilt`]).
pub const BUILT: bool = cfg!(feature = "rerun");

/// How long the end of a run waits for a connected viewer to take the rest of the log.
pub const CONNECT_FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// Frames queued for the logging thread before new ones are dropped.
pub const QUEUE_FRAMES: usize = 8;

/// Where the log goes: `off`, `save:PATH.rrd`, or `connect[:URL]` (a running viewer).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum RerunSink {
    #[default]
    Off,
    Save(PathBuf),
    Connect(String),
}

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("--rerun {0:?}: expected off, save:PATH.rrd, connect or connect:URL")]
    BadSink(String),
    #[error(
        "--rerun: this binary was built without rerun support; rebuild with \
         `--features scenefilter-node/rerun` (or scenefilter-viz/rerun)"
    )]
    NotBuilt,
    #[error("rerun {sink:?}: {message}")]
    Rerun { sink: RerunSink, message: String },
}

impl FromStr for RerunSink {
    type Err = VizError;
    fn from_str(s: &str) -> Result<Self, VizError> {
        match s {
            "off" | "" => Ok(RerunSink::Off),
            "connect" => Ok(RerunSink::Connect(DEFAULT_VIEWER_URL.to_owned())),
            _ => {
                if let Some(path) = s.strip_prefix("save:").filter(|p| !p.is_empty()) {
                    Ok(RerunSink::Save(PathBuf::from(path)))
                } else if let Some(url) = s.strip_prefix("connect:").filter(|u| !u.is_empty()) {
                    Ok(RerunSink::Connect(url.to_owned()))
                } else {
                    Err(VizError::BadSink(s.to_owned()))
                }
            }
        }
    }
}

/// A row-major image of `width` x `height` pixels with `T` values per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane<T> {
    pub width: u32,
    pub height: u32,
    pub data: Vec<T>,
}

/// Pinhole intrinsics in pixels of an image of `width` x `height`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

/// Everything known about one frame; absent parts are not logged.
#[derive(Debug, Clone, Default)]
pub struct FrameLog {
    pub frame_index: u64,
    /// The frame's ROS header stamp, in nanoseconds since the epoch.
    pub stamp_ns: i64,
    /// RGB input, 3 bytes a pixel.
    pub rgb: Option<Plane<u8>>,
    /// Predicted class ids.
    pub segmentation: Option<Plane<u8>>,
    /// Predicted depth in metres.
    pub depth_m: Option<Plane<f32>>,
    /// The optical flow the network ran with, as RGB on the colour wheel.
    pub flow_rgb: Option<Plane<u8>>,
    /// Ground-truth class ids.
    pub ground_truth_segmentation: Option<Plane<u8>>,
    /// Ground-truth depth in metres.
    pub ground_truth_depth_m: Option<Plane<f32>>,
    pub camera: Option<Pinhole>,
    /// Predicted camera pose in the odom frame (REP-103).
    pub pose: Option<Isometry3<f64>>,
    /// Ground-truth camera pose in the same frame, where known. It places `world/camera`
    /// when there is no predicted pose (a bag looked at without the network).
    pub ground_truth_pose: Option<Isometry3<f64>>,
    /// Named scalars (latency_ms, dropped, miou, abs_rel, position_error_m, ...), logged
    /// under `metrics/NAME`.
    pub scalars: Vec<(String, f64)>,
}

impl Pinhole {
    /// A pinhole of `fov_x_deg` horizontal field of view, centred, square pixels.
    pub fn with_fov(width: u32, height: u32, fov_x_deg: f64) -> Self {
        let f = width as f64 / 2.0 / (fov_x_deg.to_radians() / 2.0).tan();
        Pinhole {
            fx: f,
            fy: f,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            width,
            height,
        }
    }

    /// The same camera seen at another resolution (intrinsics scaled).
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let (sx, sy) = (
            width as f64 / self.width.max(1) as f64,
            height as f64 / self.height.max(1) as f64,
        );
        Pinhole {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            width,
            height,
        }
    }
}

/// The default field of view of the camera when no camera_info says otherwise (CARLA's).
pub const DEFAULT_FOV_DEG: f64 = 90.0;

/// What the logging thread did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VizStats {
    pub logged: u64,
    pub dropped: u64,
}

/// A bounded, non-blocking front to a rerun recording.
pub struct Visualizer {
    queue: SyncSender<FrameLog>,
    dropped: Arc<AtomicU64>,
    warned: AtomicBool,
    worker: JoinHandle<Result<u64, VizError>>,
}

impl Visualizer {
    /// Opens the sink and starts the logging thread; `Ok(None)` for [`RerunSink::Off`].
    pub fn start(
        sink: &RerunSink,
        application_id: &'static str,
    ) -> Result<Option<Visualizer>, VizError> {
        if *sink == RerunSink::Off {
            return Ok(None);
        }
        let recording = backend::open(sink, application_id)?;
        let (queue, frames) = sync_channel::<FrameLog>(QUEUE_FRAMES);
        let worker = std::thread::Builder::new()
            .name("rerun-log".into())
            .spawn({
                let sink = sink.clone();
                move || backend::run(recording, frames, sink)
            })
            .map_err(|e| VizError::Rerun {
                sink: sink.clone(),
                message: e.to_string(),
            })?;
        Ok(Some(Visualizer {
            queue,
            dropped: Arc::default(),
            warned: AtomicBool::new(false),
            worker,
        }))
    }

    /// Queues a frame; returns `false` (and counts a drop) when the queue is full.
    pub fn log(&self, frame: FrameLog) -> bool {
        match self.queue.try_send(frame) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                if !self.warned.swap(true, Ordering::Relaxed) {
                    tracing::warn!(
                        "rerun logging cannot keep up (viewer slow or gone): dropping frames from the log, \
                         the node itself is unaffected"
                    );
                }
                false
            }
        }
    }

    /// Queues a frame, waiting for room (for offline runs, where nothing is real-time).
    pub fn log_waiting(&self, frame: FrameLog) {
        if self.queue.send(frame).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Frames dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Logs what is queued, flushes the sink and stops the thread.
    pub fn finish(self) -> Result<VizStats, VizError> {
        let dropped = self.dropped();
        drop(self.queue);
        let logged = self.worker.join().map_err(|_| VizError::Rerun {
            sink: RerunSink::Off,
            message: "logging thread panicked".into(),
        })??;
        Ok(VizStats { logged, dropped })
    }
}

#[cfg(feature = "rerun")]
mod backend {
    use std::sync::mpsc::Receiver;

    use rerun::{
        AnnotationContext, ChannelDatatype, DepthImage, Image, LineStrips3D, RecordingStream,
        RecordingStreamBuilder, Rgba32, Scalars, SegmentationImage, Transform3D,
    };
    use scenefilter_data::palette::CLASSES;

    use super::{FrameLog, RerunSink, VizError};

    /// Trajectory points kept for the growing line strips (older ones are thinned out).
    const MAX_TRAJECTORY_POINTS: usize = 4096;

    pub fn open(
        sink: &RerunSink,
        application_id: &'static str,
    ) -> Result<RecordingStream, VizError> {
        let builder = RecordingStreamBuilder::new(application_id);
        let rec = match sink {
            RerunSink::Off => unreachable!("Visualizer::start returns early for Off"),
            RerunSink::Save(path) => builder.save(path),
            RerunSink::Connect(url) => builder.connect_grpc_opts(url.clone()),
        };
        let rec = rec.map_err(|e| VizError::Rerun {
            sink: sink.clone(),
            message: e.to_string(),
        })?;
        let classes: Vec<(u16, &str, Rgba32)> = CLASSES
            .iter()
            .map(|c| {
                (
                    c.id as u16,
                    c.name,
                    Rgba32::from_rgb(c.color[0], c.color[1], c.color[2]),
                )
            })
            .collect();
        let err = |e: rerun::RecordingStreamError| VizError::Rerun {
            sink: sink.clone(),
            message: e.to_string(),
        };
        // On `world`, so it applies to every segmentation below it (prediction and truth).
        rec.log_static("world", &AnnotationContext::new(classes))
            .map_err(err)?;
        // REP-103: x forward, y left, z up.
        rec.log_static("world", &rerun::ViewCoordinates::FLU())
            .map_err(err)?;
        Ok(rec)
    }

    fn thin(points: &mut Vec<[f32; 3]>) {
        if points.len() > MAX_TRAJECTORY_POINTS {
            *points = points.iter().step_by(2).copied().collect();
        }
    }

    pub fn run(
        rec: RecordingStream,
        frames: Receiver<FrameLog>,
        sink: RerunSink,
    ) -> Result<u64, VizError> {
        let mut predicted: Vec<[f32; 3]> = Vec::new();
        let mut truth: Vec<[f32; 3]> = Vec::new();
        let mut logged = 0u64;
        let err = |e: rerun::RecordingStreamError| VizError::Rerun {
            sink: RerunSink::Off,
            message: e.to_string(),
        };
        for f in frames {
            rec.set_time_sequence("frame", f.frame_index as i64);
            rec.set_timestamp_nanos_since_epoch("ros_time", f.stamp_ns);
            if let Some(pose) = f.pose.as_ref().or(f.ground_truth_pose.as_ref()) {
                let t = pose.translation.vector.cast::<f32>();
                let q = pose.rotation;
                let rotation =
                    rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]);
                rec.log(
                    "world/camera",
                    &Transform3D::from_translation_rotation([t.x, t.y, t.z], rotation),
                )
                .map_err(err)?;
            }
            if let Some(pose) = &f.pose {
                let t = pose.translation.vector.cast::<f32>();
                predicted.push([t.x, t.y, t.z]);
                thin(&mut predicted);
                rec.log(
                    "world/trajectory/predicted",
                    &LineStrips3D::new([predicted.clone()]),
                )
                .map_err(err)?;
            }
            if let Some(gt) = &f.ground_truth_pose {
                let t = gt.translation.vector.cast::<f32>();
                truth.push([t.x, t.y, t.z]);
                thin(&mut truth);
                rec.log(
                    "world/trajectory/ground_truth",
                    &LineStrips3D::new([truth.clone()])
                        .with_colors([Rgba32::from_rgb(40, 200, 80)]),
                )
                .map_err(err)?;
            }
            if let Some(cam) = &f.camera {
                // The pinhole hangs on camera_link (x forward, y left, z up), not on the
                // optical frame, so it is told the camera looks along its x axis.
                rec.log(
                    "world/camera",
                    &rerun::Pinhole::from_focal_length_and_resolution(
                        [cam.fx as f32, cam.fy as f32],
                        [cam.width as f32, cam.height as f32],
                    )
                    .with_principal_point([cam.cx as f32, cam.cy as f32])
                    .with_camera_xyz(rerun::components::ViewCoordinates::FLU),
                )
                .map_err(err)?;
            }
            for (path, rgb) in [("world/camera/image", f.rgb), ("flow", f.flow_rgb)] {
                if let Some(rgb) = rgb {
                    rec.log(path, &Image::from_rgb24(rgb.data, [rgb.width, rgb.height]))
                        .map_err(err)?;
                }
            }
            for (path, seg) in [
                ("world/camera/segmentation", f.segmentation),
                (
                    "world/camera/ground_truth/segmentation",
                    f.ground_truth_segmentation,
                ),
            ] {
                if let Some(seg) = seg {
                    let format = rerun::datatypes::ImageFormat::segmentation(
                        [seg.width, seg.height],
                        ChannelDatatype::U8,
                    );
                    rec.log(path, &SegmentationImage::new(seg.data, format))
                        .map_err(err)?;
                }
            }
            for (path, depth) in [
                ("world/camera/depth", f.depth_m),
                ("world/camera/ground_truth/depth", f.ground_truth_depth_m),
            ] {
                if let Some(depth) = depth {
                    let bytes: Vec<u8> = depth.data.iter().flat_map(|v| v.to_le_bytes()).collect();
                    let image = DepthImage::from_data_type_and_bytes(
                        bytes,
                        [depth.width, depth.height],
                        ChannelDatatype::F32,
                    )
                    .with_meter(1.0);
                    rec.log(path, &image).map_err(err)?;
                }
            }
            for (name, value) in &f.scalars {
                rec.log(format!("metrics/{name}"), &Scalars::single(*value))
                    .map_err(err)?;
            }
            logged += 1;
        }
        match &sink {
            // A viewer that went away must not hold up the end of the run.
            RerunSink::Connect(url) => {
                if let Err(e) = rec.flush_with_timeout(super::CONNECT_FLUSH_TIMEOUT) {
                    tracing::warn!(
                        "rerun {url}: the viewer did not take the whole log ({e}); the run is unaffected"
                    );
                }
            }
            _ => rec.flush_blocking().map_err(|e| VizError::Rerun {
                sink: sink.clone(),
                message: e.to_string(),
            })?,
        }
        Ok(logged)
    }
}

#[cfg(not(feature = "rerun"))]
mod backend {
    use std::sync::mpsc::Receiver;

    use super::{FrameLog, RerunSink, VizError};

    pub enum Never {}

    pub fn open(_sink: &RerunSink, _application_id: &'static str) -> Result<Never, VizError> {
        Err(VizError::NotBuilt)
    }

    pub fn run(
        never: Never,
        _frames: Receiver<FrameLog>,
        _sink: RerunSink,
    ) -> Result<u64, VizError> {
        match never {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinks_parse_like_the_command_line_says() {
        assert_eq!("off".parse::<RerunSink>().unwrap(), RerunSink::Off);
        assert_eq!(
            "save:out/run.rrd".parse::<RerunSink>().unwrap(),
            RerunSink::Save("out/run.rrd".into())
        );
        assert_eq!(
            "connect".parse::<RerunSink>().unwrap(),
            RerunSink::Connect(DEFAULT_VIEWER_URL.into())
        );
        assert_eq!(
            "connect:rerun+http://127.0.0.1:9000/proxy"
                .parse::<RerunSink>()
                .unwrap(),
            RerunSink::Connect("rerun+http://127.0.0.1:9000/proxy".into())
        );
        for bad in ["save:", "connect:", "file.rrd", "on"] {
            let err = bad.parse::<RerunSink>().unwrap_err();
            assert!(err.to_string().contains(bad), "{err}");
        }
    }

    #[test]
    fn pinholes_scale_with_the_image() {
        let p = Pinhole::with_fov(128, 64, 90.0);
        assert!((p.fx - 64.0).abs() < 1e-9 && (p.cy - 32.0).abs() < 1e-9);
        let q = p.scaled_to(256, 128);
        assert!((q.fx - 128.0).abs() < 1e-9 && (q.cx - 128.0).abs() < 1e-9);
        assert_eq!((q.width, q.height), (256, 128));
    }

    #[test]
    fn off_starts_nothing() {
        assert!(Visualizer::start(&RerunSink::Off, "test")
            .unwrap()
            .is_none());
    }
}
