//! `bench_loader`: clips per second from the CARLA reader, directly and through the
//! prefetching loader (with and without on-the-fly corruption).
//!
//! ```text
//! bench_loader [--root DIR] [--towns 1,2] [--sequences 8] [--native-height 512 --native-width 1024]
//! ```
//! Without `--root` it first generates a dataset with `synth` at the native size in a
//! temporary directory (removed afterwards) and also reports the generator's speed.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use scenefilter_data::carla::{ClipConfig, ClipDataset};
use scenefilter_data::corrupt::{self, CorruptionConfig};
use scenefilter_data::loader::{ClipLoader, ClipTransform, LoaderConfig};
use scenefilter_data::synth::{self, SynthConfig};

#[derive(Parser, Debug)]
struct Args {
    /// An existing dataset root; generated when absent.
    #[arg(long)]
    root: Option<PathBuf>,
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    towns: Vec<u32>,
    /// Sequences per town to generate.
    #[arg(long, default_value_t = 8)]
    sequences: u32,
    #[arg(long, default_value_t = 512)]
    native_height: usize,
    #[arg(long, default_value_t = 1024)]
    native_width: usize,
    /// Loader worker counts to try.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    workers: Vec<usize>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let generated = args.root.is_none();
    let root = match &args.root {
        Some(r) => r.clone(),
        None => {
            let dir = std::env::temp_dir()
                .join(format!("scenefilter-bench-loader-{}", std::process::id()));
            let cfg = SynthConfig {
                width: args.native_width,
                height: args.native_height,
                frames: 6,
                ..SynthConfig::default()
            };
            let t = Instant::now();
            let dirs = synth::generate_dataset(&dir, &args.towns, args.sequences, 0, &cfg, &|| {})
                .context("generating")?;
            let secs = t.elapsed().as_secs_f64();
            println!(
                "synth: {} sequences x 6 frames at {}x{} in {secs:.2} s: {:.2} clips/s, {:.1} frames/s ({} threads)",
                dirs.len(),
                args.native_width,
                args.native_height,
                dirs.len() as f64 / secs,
                dirs.len() as f64 * 6.0 / secs,
                rayon::current_num_threads()
            );
            dir
        }
    };
    let ds = Arc::new(
        ClipDataset::new(&root, &args.towns, ClipConfig::default()).context("listing clips")?,
    );
    anyhow::ensure!(!ds.is_empty(), "no clips under {}", root.display());
    println!("{} clips of 6 frames, resized to 256x512", ds.len());

    let t = Instant::now();
    for i in 0..ds.len() {
        ds.get(i)?;
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "direct get, 1 thread: {:.2} clips/s",
        ds.len() as f64 / secs
    );

    for &workers in &args.workers {
        for corrupted in [false, true] {
            let transform: Option<ClipTransform> = corrupted.then(|| {
                let cfg = CorruptionConfig::default();
                Arc::new(move |clip: &mut _, _: usize| {
                    corrupt::corrupt_clip(clip, &cfg, 0);
                }) as ClipTransform
            });
            let t = Instant::now();
            let mut n = 0;
            for clip in ClipLoader::sequential(
                ds.clone(),
                LoaderConfig {
                    workers,
                    prefetch: 2,
                    transform,
                },
            ) {
                clip?;
                n += 1;
            }
            let secs = t.elapsed().as_secs_f64();
            println!(
                "loader, {workers} workers{}: {:.2} clips/s",
                if corrupted { ", corrupted" } else { "" },
                n as f64 / secs
            );
        }
    }
    if generated {
        std::fs::remove_dir_all(&root).with_context(|| format!("removing {}", root.display()))?;
    }
    Ok(())
}
