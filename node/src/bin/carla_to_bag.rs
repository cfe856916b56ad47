//! `carla_to_bag`: converts sequences of the CARLA layout (`ROOT/TownXX/seq_NNNN/...`) into
//! a Jazzy MCAP bag that `bag_replay` or `ros2 bag play` replays into the node.
//!
//! ```text
//! carla_to_bag ROOT OUT_BAG_DIR [--towns 1,3] [--sequences 0-4] [--frames 6] [--fps 10]
//! ```
//!
//! `--compressed` writes the camera as image_transport's `compressed` transport instead: JPEG
//! `sensor_msgs/CompressedImage` on `/camera/image_raw/compressed` (`--jpeg-quality`).
//!
//! Frames are stamped at `--fps`. Sequences follow each other with a `--gap` of 10 s
//! by default: far more than any sensible `reset_gap` of the node (1 s by default), so the
//! node always resets its state at a sequence boundary, and far more than the 5 frame steps
//! at which the scorers (`run_summary`, the node's own scoring) start a new sequence, whose
//! trajectory they score from its own first pose (every sequence's ground truth starts at the
//! identity). A replay idles through the gap.
//!
//! Topics, per frame: `/camera/image_raw` (rgb8, native size), `/camera/optical_flow`
//! (32FC2: u, v in pixels, flow from the previous frame), `/camera/camera_info`
//! (intrinsics from `meta.pkl`, else a 90 degree horizontal field of view),
//! `/ground_truth/segmentation` (mono8 class ids after the id-1 shift),
//! `/ground_truth/depth` (32FC1, metres), `/ground_truth/odom`
//! (nav_msgs/Odometry, `odom` -> `camera_link`, REP-103, frame 0 of each sequence at the
//! identity), `/tf` (the same transform) and `/tf_static` (`camera_link` ->
//! `camera_optical_frame`). Poses come from the dataset module's one CARLA-to-REP-103
//! conversion (`scenefilter_data::carla::odom_poses`).

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context as _};
use clap::Parser;
use nalgebra::{Isometry3, UnitQuaternion};
use scenefilter_data::carla::{self, ExtrinsicsConvention, FrameData, Intrinsics};
use scenefilter_msgs::bag::{BagWriter, Compression, QosProfile, TopicId, WriterOptions};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::geometry_msgs::{
    Point, Pose, Quaternion, Transform, TransformStamped, Twist, Vector3,
};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;

const ODOM_FRAME: &str = "odom";
const BODY_FRAME: &str = "camera_link";
const OPTICAL_FRAME: &str = "camera_optical_frame";

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Convert CARLA-layout sequences into a ROS 2 Jazzy MCAP bag"
)]
struct Args {
    /// Dataset root (holding Town01, Town03, ...).
    root: PathBuf,
    /// The bag directory to create (must not exist).
    out_bag_dir: PathBuf,
    /// Towns, e.g. `1,3` (default: every town under ROOT).
    #[arg(long, value_delimiter = ',')]
    towns: Option<Vec<u32>>,
    /// Sequence indices, e.g. `0-4` or `0-4,7` (default: all).
    #[arg(long)]
    sequences: Option<String>,
    /// Frames per sequence, from the first (default: all).
    #[arg(long)]
    frames: Option<usize>,
    /// Frame rate the frames are stamped at.
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Seconds between the last frame of a sequence and the first of the next: keep it well
    /// above the node's `reset_gap` (1 s by default), or the node carries its state from one
    /// sequence into the next.
    #[arg(long, default_value_t = 10.0)]
    gap: f64,
    /// Stamp of the first frame, seconds since the epoch.
    #[arg(long, default_value_t = 1_700_000_000.0)]
    start_time: f64,
    /// The stored extrinsics are world-to-camera (default: camera-to-world, as CARLA's
    /// `Transform.get_matrix()` gives).
    #[arg(long)]
    world_to_camera: bool,
    /// Chunk compression: zstd, lz4 or none.
    #[arg(long, default_value = "zstd")]
    compression: String,
    /// Write the camera as image_transport's `compressed` transport (JPEG
    /// sensor_msgs/CompressedImage on /camera/image_raw/compressed) instead of raw images;
    /// the node reads it with `--image-transport compressed`.
    #[arg(long)]
    compressed: bool,
    /// With --compressed: JPEG quality, 1-100.
    #[arg(long, default_value_t = 90, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
}

/// `0-4,7` to the set of indices it names.
fn parse_ranges(text: &str) -> anyhow::Result<Vec<(u32, u32)>> {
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

struct Topics {
    image: TopicId,
    /// `Some(quality)`: the camera goes out as JPEG CompressedImage.
    jpeg_quality: Option<u8>,
    flow: TopicId,
    info: TopicId,
    seg: TopicId,
    depth: TopicId,
    odom: TopicId,
    tf: TopicId,
}

fn to_time(ns: u64) -> anyhow::Result<Time> {
    Time::from_nanos(ns as i64).map_err(|e| anyhow::anyhow!("stamp {ns} ns: {e}"))
}

fn pose_msg(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    Pose {
        position: Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

fn image_msg(
    header: &Header,
    width: usize,
    height: usize,
    encoding: &str,
    step: usize,
    data: Vec<u8>,
) -> Image {
    Image {
        header: header.clone(),
        height: height as u32,
        width: width as u32,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: step as u32,
        data,
    }
}

/// ROS's K uses pixel-centre coordinates (column i at x = i); the dataset's intrinsics
/// put column i's centre at i + 0.5, hence the half-pixel shift of the principal point.
fn camera_info(header: &Header, k: &Intrinsics) -> CameraInfo {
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

fn write_frame(
    w: &mut BagWriter,
    t: &Topics,
    ns: u64,
    frame: &FrameData,
    k: &Intrinsics,
    pose: &Isometry3<f64>,
    twist: Twist,
) -> anyhow::Result<()> {
    let stamp = to_time(ns)?;
    let optical = Header::new(stamp, OPTICAL_FRAME);
    let (width, height) = (frame.rgb.width() as usize, frame.rgb.height() as usize);

    if let Some(quality) = t.jpeg_quality {
        let jpeg = scenefilter_msgs::compressed::encode_jpeg(optical.clone(), &frame.rgb, quality)?;
        w.write(t.image, ns, &jpeg)?;
    } else {
        let rgb = image_msg(
            &optical,
            width,
            height,
            "rgb8",
            width * 3,
            frame.rgb.as_raw().clone(),
        );
        w.write(t.image, ns, &rgb)?;
    }

    // Planar [2,H,W] to interleaved (u, v) per pixel, little-endian floats.
    let plane = width * height;
    let f = &frame.flow;
    if f.width != width || f.height != height || f.data.len() != 2 * plane {
        bail!(
            "flow is {}x{}, the image {width}x{height}",
            f.width,
            f.height
        );
    }
    let mut flow = Vec::with_capacity(plane * 8);
    for i in 0..plane {
        flow.extend_from_slice(&f.data[i].to_le_bytes());
        flow.extend_from_slice(&f.data[plane + i].to_le_bytes());
    }
    w.write(
        t.flow,
        ns,
        &image_msg(&optical, width, height, "32FC2", width * 8, flow),
    )?;
    w.write(t.info, ns, &camera_info(&optical, k))?;

    let seg = image_msg(
        &optical,
        width,
        height,
        "mono8",
        width,
        frame.class_ids.as_raw().clone(),
    );
    w.write(t.seg, ns, &seg)?;
    let depth: Vec<u8> = frame
        .depth
        .data
        .iter()
        .flat_map(|d| d.to_le_bytes())
        .collect();
    w.write(
        t.depth,
        ns,
        &image_msg(&optical, width, height, "32FC1", width * 4, depth),
    )?;

    let mut odom = Odometry {
        header: Header::new(stamp, ODOM_FRAME),
        child_frame_id: BODY_FRAME.into(),
        ..Default::default()
    };
    odom.pose.pose = pose_msg(pose);
    odom.twist.twist = twist;
    w.write(t.odom, ns, &odom)?;
    let p = pose_msg(pose);
    let tf = TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(stamp, ODOM_FRAME),
            child_frame_id: BODY_FRAME.into(),
            transform: Transform {
                translation: Vector3 {
                    x: p.position.x,
                    y: p.position.y,
                    z: p.position.z,
                },
                rotation: p.orientation,
            },
        }],
    };
    w.write(t.tf, ns, &tf)?;
    Ok(())
}

/// Velocity in the body frame from the motion since the previous frame.
fn twist_between(prev: Option<&Isometry3<f64>>, cur: &Isometry3<f64>, fps: f64) -> Twist {
    let Some(prev) = prev else {
        return Twist::default();
    };
    let motion = prev.inverse() * cur;
    let v = motion.translation.vector * fps;
    let w = motion.rotation.scaled_axis() * fps;
    Twist {
        linear: Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        },
        angular: Vector3 {
            x: w.x,
            y: w.y,
            z: w.z,
        },
    }
}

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

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if !(args.fps.is_finite() && args.fps > 0.0) {
        bail!("--fps must be positive, not {}", args.fps);
    }
    let negative_or_nan = |v: f64| !v.is_finite() || v < 0.0;
    if negative_or_nan(args.gap) || negative_or_nan(args.start_time) {
        bail!("--gap and --start-time must be non-negative seconds");
    }
    let compression = match args.compression.as_str() {
        "zstd" => Compression::Zstd,
        "lz4" => Compression::Lz4,
        "none" => Compression::None,
        other => bail!("--compression `{other}`: one of zstd, lz4, none"),
    };
    let convention = if args.world_to_camera {
        ExtrinsicsConvention::WorldToCamera
    } else {
        ExtrinsicsConvention::CameraToWorld
    };
    let towns = args.towns.clone().unwrap_or_else(carla::all_towns);
    let ranges = args.sequences.as_deref().map(parse_ranges).transpose()?;
    let mut sequences = carla::list_sequences(&args.root, &towns, &[])?;
    if let Some(r) = &ranges {
        sequences.retain(|s| r.iter().any(|(a, b)| (*a..=*b).contains(&s.key.index)));
    }
    if sequences.is_empty() {
        bail!(
            "{}: no sequences of towns {towns:?} match",
            args.root.display()
        );
    }
    let frames_of = |n: usize| args.frames.map_or(n, |f| f.min(n));
    let total: usize = sequences.iter().map(|s| frames_of(s.num_frames)).sum();

    let mut w = BagWriter::create(
        &args.out_bag_dir,
        WriterOptions {
            compression,
            ..Default::default()
        },
    )?;
    let camera_qos = [QosProfile::reliable(10)];
    let topics = Topics {
        image: if args.compressed {
            w.add_topic_for::<CompressedImage>("/camera/image_raw/compressed", &camera_qos)?
        } else {
            w.add_topic_for::<Image>("/camera/image_raw", &camera_qos)?
        },
        jpeg_quality: args.compressed.then_some(args.jpeg_quality),
        flow: w.add_topic_for::<Image>("/camera/optical_flow", &camera_qos)?,
        info: w.add_topic_for::<CameraInfo>("/camera/camera_info", &camera_qos)?,
        seg: w.add_topic_for::<Image>("/ground_truth/segmentation", &camera_qos)?,
        depth: w.add_topic_for::<Image>("/ground_truth/depth", &camera_qos)?,
        odom: w.add_topic_for::<Odometry>("/ground_truth/odom", &camera_qos)?,
        tf: w.add_topic_for::<TFMessage>("/tf", &[QosProfile::reliable(100)])?,
    };
    let tf_static = w.add_topic_for::<TFMessage>("/tf_static", &[QosProfile::latched()])?;

    let period_ns = (1e9 / args.fps).round() as u64;
    let gap_ns = (args.gap * 1e9).round() as u64;
    let mut ns = (args.start_time * 1e9).round() as u64;
    // REP-103 body (x forward, y left, z up) to the optical frame (z forward, x right, y down).
    let optical = UnitQuaternion::from_euler_angles(
        -std::f64::consts::FRAC_PI_2,
        0.0,
        -std::f64::consts::FRAC_PI_2,
    );
    let static_tf = TFMessage {
        transforms: vec![TransformStamped {
            header: Header::new(to_time(ns)?, BODY_FRAME),
            child_frame_id: OPTICAL_FRAME.into(),
            transform: Transform {
                translation: Vector3::default(),
                rotation: Quaternion {
                    x: optical.i,
                    y: optical.j,
                    z: optical.k,
                    w: optical.w,
                },
            },
        }],
    };
    w.write(tf_static, ns, &static_tf)?;

    // A progress bar redrawn in place is for a terminal; a log gets the closing line only.
    let show_progress = std::io::stderr().is_terminal();
    let started = Instant::now();
    let mut done = 0;
    for (si, s) in sequences.iter().enumerate() {
        let n = frames_of(s.num_frames);
        let seq = carla::read_sequence(&s.dir, Some(0..n))?;
        let poses = carla::odom_poses(&seq.extrinsics, convention);
        if si > 0 {
            ns += gap_ns;
        }
        for (i, frame) in seq.frames.iter().enumerate() {
            let twist = twist_between(i.checked_sub(1).map(|p| &poses[p]), &poses[i], args.fps);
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
    let meta = w.finish()?;
    if show_progress {
        eprintln!();
    }
    eprintln!(
        "[carla_to_bag] {}: {} sequences, {done} frames, {} messages, {:.3} s of bag time, in {:.1} s",
        args.out_bag_dir.display(),
        sequences.len(),
        meta.message_count,
        meta.duration.nanoseconds as f64 / 1e9,
        started.elapsed().as_secs_f64()
    );
    Ok(())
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
        let optical = UnitQuaternion::from_euler_angles(
            -std::f64::consts::FRAC_PI_2,
            0.0,
            -std::f64::consts::FRAC_PI_2,
        );
        // The optical z axis (forward) is the body's x, optical x (right) is body -y.
        let z = optical * nalgebra::Vector3::z();
        let x = optical * nalgebra::Vector3::x();
        assert!((z - nalgebra::Vector3::x()).norm() < 1e-12, "{z}");
        assert!((x + nalgebra::Vector3::y()).norm() < 1e-12, "{x}");
    }
}
