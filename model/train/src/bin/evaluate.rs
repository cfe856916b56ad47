//! `evaluate`: a trained network on a split, against trivial baselines.
//!
//! ```text
//! evaluate --data ROOT [--split test] [--weights PATH.bpk] --out DIR
//! ```
//! `--flow-source internal` gives the network flow estimated from the frames instead of the
//! dataset's. The weights default to the shipped ones (`model/weights/scenefilter_default.bpk`). DIR
//! receives `report.json`, `per_class_iou.md`, `trajectory.png` and `grid.png`.
//! `--rerun save:PATH.rrd` (or `connect[:URL]`) also logs the streamed first sequence to
//! Rerun: input, predicted and true segmentation and depth, both trajectories, per-frame
//! mIoU, AbsRel and position error (a build with `--features scenefilter-viz/rerun`).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use scenefilter_data::carla::Split;
use scenefilter_train::checkpoint::TrainerState;
use scenefilter_train::eval::{default_weights_path, evaluate, per_class_table, EvalOptions};
use scenefilter_train::log::{append_metrics, MetricsRow};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum SplitArg {
    Train,
    Validation,
    Test,
}

#[derive(Parser, Debug)]
#[command(about = "Evaluate SceneFilter weights on a split, with trivial baselines")]
struct Cli {
    /// Dataset root.
    #[arg(long)]
    data: PathBuf,
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Weights (.bpk) with their .config.json beside them (default: the shipped weights).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Load the weights into this network config instead of the one beside them.
    #[arg(long)]
    model_config: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Input size (default: the training run's, from <weights>.train.json, else 256x512).
    #[arg(long)]
    height: Option<usize>,
    #[arg(long)]
    width: Option<usize>,
    #[arg(long)]
    clip_frames: Option<usize>,
    #[arg(long)]
    clip_stride: Option<usize>,
    #[arg(long)]
    max_clips: Option<usize>,
    /// Evaluate on Corrupted CARLA.
    #[arg(long)]
    corrupted: bool,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Training clips the baselines' statistics come from.
    #[arg(long, default_value_t = 64)]
    stats_clips: usize,
    #[arg(long, default_value_t = 1)]
    batch_size: usize,
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// The clip shown in grid.png.
    #[arg(long, default_value_t = 0)]
    grid_clip: usize,
    /// Rerun log of the first sequence: off, save:PATH.rrd, connect or connect:URL.
    #[arg(long, default_value = "off", value_name = "SINK")]
    rerun: scenefilter_viz::RerunSink,
    /// Compute backend: cpu (default), wgpu or cuda (a build with that feature).
    #[arg(long, default_value = "cpu")]
    backend: scenefilter_net::device::BackendKind,
    /// Also add the model's scores as a row of this table (a run's `evaluations.csv`, which
    /// `train --plot RUN` draws), with the training epoch, steps and seconds of the checkpoint
    /// the weights come from (its `state.json`; zeros for weights outside a checkpoint).
    #[arg(long, requires = "label")]
    log: Option<PathBuf>,
    /// The test set's name in that row (`test_in_style`, `test_heldout`, ...).
    #[arg(long)]
    label: Option<String>,
    /// The flow the network sees: dataset (the flow files) or internal (estimated from the
    /// frames by scenefilter-flow, as the node's flow_source:=internal computes it).
    #[arg(long, value_enum, default_value = "dataset")]
    flow_source: scenefilter_train::flow_source::FlowSource,
}

/// The training position of the checkpoint holding `weights`, if it is one.
fn checkpoint_state(weights: &Path) -> Result<Option<TrainerState>> {
    let path = weights.with_file_name("state.json");
    if !path.is_file() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let state =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    Ok(Some(state))
}

fn main() -> Result<()> {
    // Before any other thread allocates: the step reuses its freed buffers (allocator.rs).
    scenefilter_net::allocator::keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "warn,scenefilter_train=info,scenefilter_viz=info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let split = match cli.split {
        SplitArg::Train => Split::Train,
        SplitArg::Validation => Split::Validation,
        SplitArg::Test => Split::Test,
    };
    let weights = cli.weights.clone().unwrap_or_else(default_weights_path);
    let options = EvalOptions {
        model_config: cli.model_config.clone(),
        height: cli.height,
        width: cli.width,
        clip_frames: cli.clip_frames,
        clip_stride: cli.clip_stride,
        max_clips: cli.max_clips,
        corrupted: cli.corrupted,
        seed: cli.seed,
        stats_clips: cli.stats_clips,
        batch_size: cli.batch_size,
        workers: cli.workers,
        grid_clip: cli.grid_clip,
        rerun: cli.rerun.clone(),
        backend: cli.backend,
        flow_source: cli.flow_source,
        ..EvalOptions::new(&cli.data, split, &weights, &cli.out)
    };
    let bar = indicatif::ProgressBar::new(0);
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "evaluating [{elapsed_precise}] {bar:25} {pos}/{len} clips (ETA {eta})",
        )
        .expect("a valid template"),
    );
    // Read before the evaluation so that a bad checkpoint fails before the long part.
    let state = match &cli.log {
        Some(_) => checkpoint_state(&weights)?,
        None => None,
    };
    let report = evaluate(&options, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| format!("evaluating {} on {}", weights.display(), cli.data.display()))?;
    bar.finish_and_clear();
    let f = |v: Option<f64>| v.map_or_else(|| "-".into(), |v| format!("{v:.4}"));
    println!("{}", per_class_table(&report.model));
    println!(
        "{:<16} {:>8} {:>8} {:>9} {:>10} {:>10} {:>8} {:>8} {:>11} {:>11} {:>9}",
        "", "mAcc", "mIoU", "pixacc", "AbsRel", "RMSE", "d1", "ATE", "RPE t", "RPE r deg", "TC"
    );
    let row = |name: &str, s: &scenefilter_train::eval::Summary| {
        println!(
            "{:<16} {:>8} {:>8} {:>9} {:>10} {:>10} {:>8} {:>8} {:>11} {:>11} {:>9}",
            name,
            f(s.macc),
            f(s.miou),
            f(s.pixel_acc),
            f(s.depth_abs_rel),
            f(s.depth_rmse),
            f(s.delta1),
            f(s.ate_m),
            f(s.rpe_trans_m),
            f(s.rpe_rot_deg),
            f(s.temporal_consistency)
        );
    };
    row("model", &report.model);
    for (name, s) in &report.baselines {
        row(name, s);
    }
    println!(
        "depth (AbsRel, RMSE, d1) over ground truth in {} (the range every scenefilter scorer uses)",
        scenefilter_data::metrics::depth_range_label()
    );
    println!(
        "beats the baselines: {:?}; {} clips in {:.1} s; report in {}",
        report.beats_baselines,
        report.model.clips,
        report.seconds,
        cli.out.join("report.json").display()
    );
    if let (Some(log), Some(label)) = (&cli.log, &cli.label) {
        let state = state.unwrap_or_default();
        let row = MetricsRow::from_summary(
            state.epoch,
            label,
            state.global_step,
            state.total_seconds,
            &report.model,
        );
        append_metrics(log, row)?;
        println!(
            "scores added to {} as {label}, step {}",
            log.display(),
            state.global_step
        );
    }
    Ok(())
}
