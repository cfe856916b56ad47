//! `synth`: writes procedurally generated CARLA-like sequences in the dataset layout, or a
//! contact sheet (RGB | segmentation | depth | flow) of a sequence already on disk.
//!
//! ```text
//! synth --out DIR [--towns 1,2,10] [--sequences N] [--frames F] [--seed S] [--height H --width W]
//!       [--style carla|heldout] [--fixed-camera]
//! synth --contact-sheet SHEET.png --sequence DIR/Town03/seq_0000 [--max-frames 6] [--tile-width 256]
//! synth --grid GRID.png --out DIR ...  # RGB | segmentation of the middle frame of each sequence
//! synth --stats ROOT        # rotation per step per split and class shares beside CARLA's
//! ```
//!
//! `--style heldout` renders the same layouts (same seed, town, sequence) in the held-out
//! look: palettes, textures and light no `carla`-style sequence draws (a test town for "a
//! world the network never saw"; `scenefilter_data::synth` module `heldout`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use scenefilter_data::carla;
use scenefilter_data::npy::NpyDtype;
use scenefilter_data::synth::{self, SynthConfig};

#[derive(Parser, Debug)]
#[command(about = "Generate CARLA-like sequences with exact depth, segmentation, flow and poses")]
struct Args {
    /// Root of the dataset to write (TownXX/seq_NNNN below it).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Towns, comma separated (default: all of the splits: 1,2,3,4,5,6,7,10).
    #[arg(long, value_delimiter = ',')]
    towns: Option<Vec<u32>>,
    /// Sequences per town.
    #[arg(long, default_value_t = 1)]
    sequences: u32,
    /// Frames per sequence.
    #[arg(long, default_value_t = 20)]
    frames: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 512)]
    height: usize,
    #[arg(long, default_value_t = 1024)]
    width: usize,
    /// Write flow as float16 (half the disk) instead of float32.
    #[arg(long)]
    flow_f16: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Write a contact sheet PNG of `--sequence` (or of the first generated sequence).
    #[arg(long)]
    contact_sheet: Option<PathBuf>,
    /// The sequence directory for `--contact-sheet`.
    #[arg(long)]
    sequence: Option<PathBuf>,
    #[arg(long, default_value_t = 6)]
    max_frames: usize,
    #[arg(long, default_value_t = 256)]
    tile_width: usize,
    /// Print how much the camera turns, per split, and the class shares beside CARLA's, of
    /// the dataset under this root (after generating, when `--out` is given too).
    #[arg(long)]
    stats: Option<PathBuf>,
    /// The family of looks: `carla` (training's, randomised per sequence) or `heldout`
    /// (palettes, textures and light training never draws, for a test town).
    #[arg(long, value_enum, default_value_t = Style::Carla)]
    style: Style,
    /// Keep the camera at 1.7 m, level, at the CARLA field of view (no per-sequence draw).
    #[arg(long)]
    fixed_camera: bool,
    /// Write a picture grid (RGB | segmentation of each generated sequence's middle frame,
    /// at most 12 sequences) to this PNG.
    #[arg(long)]
    grid: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Style {
    Carla,
    Heldout,
}

/// Prints, per split, how much the camera of the sequences under `root` turns.
fn print_rotation_stats(root: &std::path::Path) -> Result<()> {
    use scenefilter_data::carla::{ExtrinsicsConvention, Split};
    println!("| split | sequences | steps | rotation/step mean | p90 | RMS (zero-motion RPE r) | turning > 10 deg | speed |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for split in [Split::Train, Split::Validation, Split::Test] {
        let mut trajectories = Vec::new();
        for info in carla::list_sequences(root, split.towns(), &[])
            .with_context(|| format!("listing {}", root.display()))?
        {
            let meta = carla::read_meta(&carla::meta_path(&info.dir), 0, 0)?;
            trajectories.push(carla::odom_poses(
                &meta.extrinsics,
                ExtrinsicsConvention::CameraToWorld,
            ));
        }
        if trajectories.is_empty() {
            continue;
        }
        let s = synth::RotationStats::of_trajectories(&trajectories, SynthConfig::default().fps);
        println!(
            "| {split:?} | {} | {} | {:.2} deg | {:.2} deg | {:.2} deg | {:.0} % | {:.1} m/s |",
            s.sequences,
            s.steps,
            s.mean_deg,
            s.p90_deg,
            s.rms_deg,
            100.0 * s.turning_share,
            s.mean_speed
        );
    }
    let shares = synth::ClassShares::of_dataset(root, &carla::all_towns())
        .with_context(|| format!("reading the segmentation under {}", root.display()))?;
    println!(
        "\nclass shares of {} pixels under {}:\n\n{}",
        shares.total(),
        root.display(),
        shares.table()
    );
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("thread pool")?;
    }
    let mut first_dir = None;
    if let Some(out) = &args.out {
        if args.frames == 0 || args.height < 8 || args.width < 8 {
            bail!("--frames must be positive and --height/--width at least 8");
        }
        let towns = args.towns.clone().unwrap_or_else(carla::all_towns);
        let cfg = SynthConfig {
            width: args.width,
            height: args.height,
            frames: args.frames,
            flow_dtype: if args.flow_f16 {
                NpyDtype::F16
            } else {
                NpyDtype::F32
            },
            style: match args.style {
                Style::Carla => synth::StyleFamily::Carla,
                Style::Heldout => synth::StyleFamily::Heldout,
            },
            randomise_camera: !args.fixed_camera,
            ..SynthConfig::default()
        };
        let total = towns.len() * args.sequences as usize;
        let done = AtomicUsize::new(0);
        let start = Instant::now();
        let progress = || {
            let d = done.fetch_add(1, Ordering::Relaxed) + 1;
            eprint!(
                "\r{d}/{total} sequences ({:.1} s)",
                start.elapsed().as_secs_f64()
            );
        };
        let dirs = synth::generate_dataset(out, &towns, args.sequences, args.seed, &cfg, &progress)
            .with_context(|| format!("writing {}", out.display()))?;
        let secs = start.elapsed().as_secs_f64();
        eprintln!();
        println!(
            "wrote {} sequences x {} frames at {}x{} in {:.1} s ({:.1} frames/s) under {}",
            dirs.len(),
            args.frames,
            args.width,
            args.height,
            secs,
            (dirs.len() * args.frames) as f64 / secs,
            out.display()
        );
        if let Some(grid) = &args.grid {
            let seqs = dirs
                .iter()
                .take(12)
                .map(|d| {
                    carla::read_sequence(d, None)
                        .with_context(|| format!("reading {}", d.display()))
                })
                .collect::<Result<Vec<_>>>()?;
            synth::sequence_grid(&seqs, 384)
                .save(grid)
                .with_context(|| format!("writing {}", grid.display()))?;
            println!(
                "picture grid of {} sequences written to {}",
                seqs.len(),
                grid.display()
            );
        }
        first_dir = dirs.into_iter().next();
    }
    if let Some(root) = &args.stats {
        print_rotation_stats(root)?;
    }
    if let Some(sheet_path) = &args.contact_sheet {
        let dir = args
            .sequence
            .clone()
            .or(first_dir)
            .context("--contact-sheet needs --sequence DIR (or --out to generate one)")?;
        let seq = carla::read_sequence(&dir, None)
            .with_context(|| format!("reading {}", dir.display()))?;
        let sheet = synth::contact_sheet(&seq, args.max_frames, args.tile_width);
        sheet
            .save(sheet_path)
            .with_context(|| format!("writing {}", sheet_path.display()))?;
        println!(
            "contact sheet of {} written to {}",
            dir.display(),
            sheet_path.display()
        );
    } else if args.out.is_none() && args.stats.is_none() {
        bail!("nothing to do: give --out DIR, --stats ROOT and/or --contact-sheet PATH");
    }
    Ok(())
}
