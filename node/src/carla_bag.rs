//! CARLA-layout sequences (`ROOT/TownXX/seq_NNNN/...`) to a Jazzy MCAP bag that
//! `bag_replay` or `ros2 bag play` replays into the node (the `carla_to_bag` binary).
//!
//! Frames are stamped at `fps`. Sequences follow each other `gap_s` apart: far more than
//! any sensible `reset_gap` of the node (1 s by default), so the node always resets its state
//! at a sequence boundary, and far more than the 5 frame steps at which the scorers
//! (`run_summary`, the node's own scoring) start a new sequence, whose trajectory they score
//! from its own first pose (every sequence's ground truth starts at the identity). A replay
//! idles through the gap.
//!
//! Topics, per frame: `/camera/image_raw` (rgb8, native size; or JPEG
//! `sensor_msgs/CompressedImage` on `/camera/image_raw/compressed`), `/camera/optical_flow`
//! (32FC2: u, v in pixels, flow from the previous frame; none with `no_flow`), `/camera/camera_info`
//! (intrinsics from `meta.pkl`, else a 90 degree horizontal field of view),
//! `/ground_truth/segmentation` (mono8 class ids after the id-1 shift),
//! `/ground_truth/depth` (32FC1, metres), `/ground_truth/odom`
//! (nav_msgs/Odometry, `odom` -> `camera_link`, REP-103, frame 0 of each sequence at the
//! identity), `/tf` (the same transform) and, once, `/tf_static` (`camera_link` ->
//! `camera_optical_frame`). Poses come from the dataset module's one CARLA-to-REP-103
//! conversion (`scenefilter_data::carla::odom_poses`).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context as _};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use scenefilter_data::carla::{self, ExtrinsicsConvention, FrameData, Intrinsics};
use scenefilter_msgs::bag::{
    BagMetadata, BagWriter, Compression, QosProfile, TopicId, WriterOptions,
};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::geometry_msgs::TransformStamped;
use scenefilter_msgs::image::{self, Float1Image, FlowImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;

pub const ODOM_FRAME: &str = "odom";
pub const BODY_FRAME: &str = "camera_link";
pub const OPTICAL_FRAME: &str = "camera_optical_frame";

/// What to convert and how.
#[derive(Debug, Clone)]
pub struct Options {
    /// Dataset root (holding Town01, Town03, ...).
    pub root: PathBuf,
    /// The bag directory to create (must not exist).
    pub out: PathBuf,
    /// Towns (default: every town).
    pub towns: Option<Vec<u32>>,
    /// Inclusive ranges of sequence indices (default: all).
    pub sequences: Option<Vec<(u32, u32)>>,
    /// Frames per sequence, from the first (default: all).
    pub frames: Option<usize>,
    pub fps: f64,
    /// Seconds between the last frame of a sequence and the first of the next.
    pub gap_s: f64,
    /// Stamp of the first frame, seconds since the epoch.
    pub start_time_s: f64,
    pub convention: ExtrinsicsConvention,
    pub compression: Compression,
    /// `Some(quality)`: the camera goes out as JPEG CompressedImage.
    pub jpeg_quality: Option<u8>,
    /// Write no `/camera/optical_flow` (a camera-only bag, as most recordings are).
    pub no_flow: bool,
}

/// What a conversion wrote.
#[derive(Debug, Clone)]
pub struct Report {
    pub sequences: usize,
    pub frames: usize,
    pub metadata: BagMetadata,
    pub elapsed_s: f64,
}

/// `0-4,7` to the inclusive ranges it names.
pub fn parse_ranges(text: &str) -> anyhow::Result<Vec<(u32, u32)>> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let a: u32 = a
            .parse()
            .with_context(|| format!("--sequences: `{part}` is not N or N-M"))?;
        let b: u32 = b
            .parse()
            .with_context(|| format!("--sequences: `{part}` is not N or N-M"))?;
        if b < a {
            bail!("--sequences: `{part}` runs backwards");
        }
        out.push((a, b));
    }
    if out.is_empty() {
        bail!("--sequences: empty");
    }
    Ok(out)
}

/// `zstd`, `lz4` or `none`.
pub fn parse_compression(text: &str) -> anyhow::Result<Compression> {
    Ok(match text {
        "zstd" => Compression::Zstd,
        "lz4" => Compression::Lz4,
        "none" => Compression::None,
        other => bail!("--compression `{other}`: one of zstd, lz4, none"),
    })
}

/// The rotation from the REP-103 body (x forward, y left, z up) to the optical frame
/// (z forward, x right, y down).
pub fn body_to_optical() -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(
        -std::f64::consts::FRAC_PI_2,
        0.0,
        -std::f64::consts::FRAC_PI_2,
    )
}

/// ROS's K uses pixel-centre coordinates (column i at x = i); the dataset's intrinsics
/// put column i's centre at i + 0.5, hence the half-pixel shift of the principal point.
pub fn camera_info(header: &Header, k: &Intrinsics) -> CameraInfo {
    CameraInfo::pinhole(
        header.clone(),
        k.width as u32,
        k.height as u32,
        k.fx,
        k.fy,
        k.cx - 0.5,
        k.cy - 0.5,
    )
}

/// Linear and angular velocity in the body frame from the motion since the previous frame.
pub fn twist_between(
    prev: Option<&Isometry3<f64>>,
    cur: &Isometry3<f64>,
    fps: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let Some(prev) = prev else {
        return (Vector3::zeros(), Vector3::zeros());
    };
    let motion = prev.inverse() * cur;
    (
        motion.translation.vector * fps,
        motion.rotation.scaled_axis() * fps,
    )
}

/// The bag's topics.
struct Topics {
    image: TopicId,
    jpeg_quality: Option<u8>,
    /// `None`: a camera-only bag.
    flow: Option<TopicId>,
    info: TopicId,
    seg: TopicId,
    depth: TopicId,
    odom: TopicId,
    tf: TopicId,
}

impl Topics {
    fn add(w: &mut BagWriter, jpeg_quality: Option<u8>, flow: bool) -> anyhow::Result<Topics> {
        let qos = [QosProfile::reliable(10)];
        Ok(Topics {
            image: match jpeg_quality {
                Some(_) => {
                    w.add_topic_for::<CompressedImage>("/camera/image_raw/compressed", &qos)?
                }
                None => w.add_topic_for::<Image>("/camera/image_raw", &qos)?,
            },
            jpeg_quality,
            flow: match flow {
                true => Some(w.add_topic_for::<Image>("/camera/optical_flow", &qos)?),
                false => None,
            },
            info: w.add_topic_for::<CameraInfo>("/camera/camera_info", &qos)?,
            seg: w.add_topic_for::<Image>("/ground_truth/segmentation", &qos)?,
            depth: w.add_topic_for::<Image>("/ground_truth/depth", &qos)?,
            odom: w.add_topic_for::<Odometry>("/ground_truth/odom", &qos)?,
            tf: w.add_topic_for::<TFMessage>("/tf", &[QosProfile::reliable(100)])?,
        })
    }
}

fn to_time(ns: u64) -> anyhow::Result<Time> {
    Time::from_nanos(ns as i64).map_err(|e| anyhow::anyhow!("stamp {ns} ns: {e}"))
}

/// The flow, planar `[2, H, W]`, as interleaved (u, v) per pixel.
fn flow_image(frame: &FrameData) -> anyhow::Result<FlowImage> {
    let (width, height) = (frame.rgb.width() as usize, frame.rgb.height() as usize);
    let plane = width * height;
    let f = &frame.flow;
    if f.width != width || f.height != height || f.data.len() != 2 * plane {
        bail!(
            "flow is {}x{}, the image {width}x{height}",
            f.width,
            f.height
        );
    }
    FlowImage::from_raw(width as u32, height as u32, f.interleaved()).context("flow buffer")
}

fn depth_image(frame: &FrameData) -> anyhow::Result<Float1Image> {
    let d = &frame.depth;
    Float1Image::from_raw(d.width as u32, d.height as u32, d.data.clone()).with_context(|| {
        format!(
            "depth of {}x{} holds {} values",
            d.width,
            d.height,
            d.data.len()
        )
    })
}

fn write_frame(
    w: &mut BagWriter,
    t: &Topics,
    ns: u64,
    frame: &FrameData,
    k: &Intrinsics,
    pose: &Isometry3<f64>,
    (linear, angular): (Vector3<f64>, Vector3<f64>),
) -> anyhow::Result<()> {
    let stamp = to_time(ns)?;
    let optical = Header::new(stamp, OPTICAL_FRAME);
    match t.jpeg_quality {
        Some(quality) => {
            let jpeg =
                scenefilter_msgs::compressed::encode_jpeg(optical.clone(), &frame.rgb, quality)?;
            w.write(t.image, ns, &jpeg)?;
        }
        None => w.write(t.image, ns, &image::from_rgb8(optical.clone(), &frame.rgb)?)?,
    }
    if let Some(topic) = t.flow {
        let flow = image::from_flow(optical.clone(), &flow_image(frame)?)?;
        w.write(topic, ns, &flow)?;
    }
    w.write(t.info, ns, &camera_info(&optical, k))?;
    w.write(
        t.seg,
        ns,
        &image::from_mono8(optical.clone(), &frame.class_ids)?,
    )?;
    w.write(
        t.depth,
        ns,
        &image::from_float1(optical, &depth_image(frame)?)?,
    )?;

    let odom_header = Header::new(stamp, ODOM_FRAME);
    let odom = Odometry::from_isometry(odom_header.clone(), BODY_FRAME, pose, linear, angular);
    w.write(t.odom, ns, &odom)?;
    let tf = TFMessage {
        transforms: vec![TransformStamped::from_isometry(
            odom_header,
            BODY_FRAME,
            pose,
        )],
    };
    w.write(t.tf, ns, &tf)?;
    Ok(())
}

/// A progress bar redrawn in place on stderr.
fn progress(done: usize, total: usize, started: Instant, what: &str) {
    let width = 30;
    let filled = (done * width).checked_div(total).unwrap_or(width);
    let rate = done as f64 / started.elapsed().as_secs_f64().max(1e-6);
    let eta = if rate > 0.0 {
        (total - done) as f64 / rate
    } else {
        0.0
    };
    eprint!(
        "\r[{}{}] {done}/{total} frames, {rate:.1} frames/s, ETA {eta:.0} s  {what:<24}",
        "#".repeat(filled),
        ".".repeat(width - filled)
    );
    let _ = std::io::stderr().flush();
}

/// Converts the sequences `opts` names into the bag `opts.out`.
pub fn convert(opts: &Options) -> anyhow::Result<Report> {
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        bail!("--fps must be positive, not {}", opts.fps);
    }
    let negative_or_nan = |v: f64| !v.is_finite() || v < 0.0;
    if negative_or_nan(opts.gap_s) || negative_or_nan(opts.start_time_s) {
        bail!("--gap and --start-time must be non-negative seconds");
    }
    let towns = opts.towns.clone().unwrap_or_else(carla::all_towns);
    let mut sequences = carla::list_sequences(&opts.root, &towns, &[])?;
    if let Some(r) = &opts.sequences {
        sequences.retain(|s| r.iter().any(|(a, b)| (*a..=*b).contains(&s.key.index)));
    }
    if sequences.is_empty() {
        bail!(
            "{}: no sequences of towns {towns:?} match",
            opts.root.display()
        );
    }
    let frames_of = |n: usize| opts.frames.map_or(n, |f| f.min(n));
    let total: usize = sequences.iter().map(|s| frames_of(s.num_frames)).sum();

    let options = WriterOptions {
        compression: opts.compression,
        ..Default::default()
    };
    let mut w = BagWriter::create(&opts.out, options)?;
    let topics = Topics::add(&mut w, opts.jpeg_quality, !opts.no_flow)?;
    let tf_static = w.add_topic_for::<TFMessage>("/tf_static", &[QosProfile::latched()])?;

    let period_ns = (1e9 / opts.fps).round() as u64;
    let gap_ns = (opts.gap_s * 1e9).round() as u64;
    let mut ns = (opts.start_time_s * 1e9).round() as u64;
    let optical = Isometry3::from_parts(Translation3::identity(), body_to_optical());
    let static_tf = TFMessage {
        transforms: vec![TransformStamped::from_isometry(
            Header::new(to_time(ns)?, BODY_FRAME),
            OPTICAL_FRAME,
            &optical,
        )],
    };
    w.write(tf_static, ns, &static_tf)?;

    // A progress bar redrawn in place is for a terminal; a log gets the closing line only.
    let show_progress = std::io::stderr().is_terminal();
    let started = Instant::now();
    let mut done = 0;
    for (si, s) in sequences.iter().enumerate() {
        let n = frames_of(s.num_frames);
        let seq = carla::read_sequence(&s.dir, Some(0..n))?;
        let poses = carla::odom_poses(&seq.extrinsics, opts.convention);
        if si > 0 {
            ns += gap_ns;
        }
        for (i, frame) in seq.frames.iter().enumerate() {
            let twist = twist_between(i.checked_sub(1).map(|p| &poses[p]), &poses[i], opts.fps);
            write_frame(
                &mut w,
                &topics,
                ns,
                frame,
                &seq.intrinsics,
                &poses[i],
                twist,
            )
            .with_context(|| format!("{}: frame {i}", s.dir.display()))?;
            done += 1;
            if show_progress {
                progress(done, total, started, &s.key.to_string());
            }
            if i + 1 < seq.frames.len() {
                ns += period_ns;
            }
        }
    }
    let metadata = w.finish()?;
    if show_progress {
        eprintln!();
    }
    Ok(Report {
        sequences: sequences.len(),
        frames: done,
        metadata,
        elapsed_s: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_ranges_parse() {
        assert_eq!(parse_ranges("0-4,7").unwrap(), vec![(0, 4), (7, 7)]);
        assert!(parse_ranges("4-0").is_err());
        assert!(parse_ranges("a").is_err());
    }

    #[test]
    fn optical_frame_looks_along_body_x() {
        let optical = body_to_optical();
        // The optical z axis (forward) is the body's x, optical x (right) is body -y.
        let z = optical * nalgebra::Vector3::z();
        let x = optical * nalgebra::Vector3::x();
        assert!((z - nalgebra::Vector3::x()).norm() < 1e-12, "{z}");
        assert!((x + nalgebra::Vector3::y()).norm() < 1e-12, "{x}");
    }
}
