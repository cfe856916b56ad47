//! `carla_to_bag`: converts sequences of the CARLA layout (`ROOT/TownXX/seq_NNNN/...`) into
//! a Jazzy MCAP bag that `bag_replay` or `ros2 bag play` replays into the node; the topics
//! and stamps are described in `scenefilter_node::carla_bag`.
//!
//! ```text
//! carla_to_bag ROOT OUT_BAG_DIR [--towns 1,3] [--sequences 0-4] [--frames 6] [--fps 10]
//! ```
//!
//! `--no-flow` writes no `/camera/optical_flow` (a camera-only bag). `--compressed` writes the camera as image_transport's `compressed` transport instead: JPEG
//! `sensor_msgs/CompressedImage` on `/camera/image_raw/compressed` (`--jpeg-quality`).

use std::path::PathBuf;

use clap::Parser;
use scenefilter_data::carla::ExtrinsicsConvention;
use scenefilter_node::carla_bag::{self, parse_compression, parse_ranges};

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
    /// Write no /camera/optical_flow: a camera-only bag, as most recordings are (the node
    /// computes the flow itself with flow_source auto or internal).
    #[arg(long)]
    no_flow: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let opts = carla_bag::Options {
        root: args.root,
        out: args.out_bag_dir,
        towns: args.towns,
        sequences: args.sequences.as_deref().map(parse_ranges).transpose()?,
        frames: args.frames,
        fps: args.fps,
        gap_s: args.gap,
        start_time_s: args.start_time,
        convention: if args.world_to_camera {
            ExtrinsicsConvention::WorldToCamera
        } else {
            ExtrinsicsConvention::CameraToWorld
        },
        compression: parse_compression(&args.compression)?,
        jpeg_quality: args.compressed.then_some(args.jpeg_quality),
        no_flow: args.no_flow,
    };
    let r = carla_bag::convert(&opts)?;
    eprintln!(
        "[carla_to_bag] {}: {} sequences, {} frames, {} messages, {:.3} s of bag time, in {:.1} s",
        opts.out.display(),
        r.sequences,
        r.frames,
        r.metadata.message_count,
        r.metadata.duration.nanoseconds as f64 / 1e9,
        r.elapsed_s
    );
    Ok(())
}
