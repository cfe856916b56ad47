//! `train`: trains SceneFilter in one of its three regimes (pretrain, finetune,
//! e2e), or resumes a run.
//!
//! ```text
//! train pretrain --data ROOT --out RUN [--config FILE.json] [--corrupted] [--epochs N] ...
//! train finetune --data ROOT --out RUN2 --init RUN/weights/last.bpk ...
//! train e2e --corrupted --data ROOT --out RUN3 ...
//! train --resume RUN [--epochs N] [--data ROOT] [--max-minutes M]
//! train --plot RUN
//! ```
//! Ctrl-C, `--max-steps` or `--max-minutes` stop after the current step with a checkpoint
//! (`--resume` continues from it); a second Ctrl-C exits at once. `--plot` redraws a run's
//! figures from its CSV tables.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::Parser;
use scenefilter_train::config::{Regime, TrainArgs, TrainConfig};
use scenefilter_train::trainer::{self, RunControl, RunOutcome};

#[derive(Parser, Debug)]
#[command(about = "Train SceneFilter (pretrain, finetune or e2e) on Base or Corrupted CARLA")]
struct Cli {
    /// pretrain | finetune | e2e (not needed with --resume, or when --config names it).
    #[arg(value_enum)]
    regime: Option<Regime>,
    /// Run directory to create (config, checkpoints, metrics.csv, plots, weights).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its latest checkpoint.
    #[arg(long, conflicts_with = "out")]
    resume: Option<PathBuf>,
    /// A TrainConfig JSON; options given on the command line override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Redraw RUN/plots/ from the run's CSV tables, and exit.
    #[arg(long, conflicts_with_all = ["out", "resume"])]
    plot: Option<PathBuf>,
    /// Stop (with a checkpoint) after this many steps in total.
    #[arg(long)]
    max_steps: Option<u64>,
    /// Stop (with a checkpoint) after the first step that ends this many minutes after the
    /// start of this command: one session's share of a long run.
    #[arg(long)]
    max_minutes: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    overrides: TrainArgs,
}

fn main() -> Result<()> {
    // Before any other thread allocates: the step reuses its freed buffers (allocator.rs).
    scenefilter_net::allocator::keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if let Some(run) = &cli.plot {
        for path in trainer::redraw_plots(run)? {
            println!("{}", path.display());
        }
        return Ok(());
    }
    let stop_after = match cli.max_minutes {
        Some(m) if !(m.is_finite() && m >= 0.0) => {
            bail!("--max-minutes must be a number of minutes >= 0, got {m}")
        }
        m => m.map(|m| std::time::Duration::from_secs_f64(m * 60.0)),
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                eprintln!("\nsecond Ctrl-C: exiting without a checkpoint");
                std::process::exit(130);
            }
            eprintln!("\nCtrl-C: stopping after this step with a checkpoint (again to exit now)");
        })
        .context("installing the Ctrl-C handler")?;
    }
    let control = RunControl {
        stop,
        stop_after_steps: cli.max_steps,
        stop_after,
        progress: !cli.quiet,
        devices: None,
    };
    let started = std::time::Instant::now();
    let (run, outcome) = if let Some(run) = &cli.resume {
        let options = trainer::ResumeOptions {
            epochs: cli.overrides.epochs,
            data: cli.overrides.data.clone(),
        };
        let outcome = trainer::resume(run, &options, &control)
            .with_context(|| format!("resuming {}", run.display()))?;
        (run.clone(), outcome)
    } else {
        let Some(run) = &cli.out else {
            bail!("give --out RUN for a new run or --resume RUN");
        };
        let base = match &cli.config {
            Some(path) => TrainConfig::load(path)?,
            None => {
                let regime = cli
                    .regime
                    .context("name the regime (pretrain, finetune or e2e) or give --config")?;
                let data = cli
                    .overrides
                    .data
                    .clone()
                    .context("--data ROOT is required")?;
                TrainConfig::new(regime, data)
            }
        };
        let mut config = cli.overrides.apply(base)?;
        if let Some(regime) = cli.regime {
            config.regime = regime;
        }
        let outcome = trainer::start(run, config, &control)
            .with_context(|| format!("training into {}", run.display()))?;
        (run.clone(), outcome)
    };
    let secs = started.elapsed().as_secs_f64();
    // Training throughput from the step times (the first step, with its warm-up, left out).
    let rows = scenefilter_train::log::read_steps(&run.join("steps.csv"))?;
    if rows.len() > 1 {
        let timed = &rows[1..];
        let clips: usize = timed.iter().map(|r| r.clips).sum();
        let seconds: f64 = timed.iter().map(|r| r.seconds).sum();
        let mut times: Vec<f64> = timed.iter().map(|r| r.seconds).collect();
        times.sort_by(f64::total_cmp);
        println!(
            "training throughput: {:.3} clips/s ({} steps after the first, median {:.3} s per \
             step, backend {})",
            clips as f64 / seconds,
            timed.len(),
            times[times.len() / 2],
            scenefilter_net::backend::backend_name()
        );
    }
    match outcome {
        RunOutcome::Finished { steps } => println!(
            "finished: {steps} steps, {secs:.1} s this session; weights in {}",
            run.join("weights").display()
        ),
        RunOutcome::Stopped { checkpoint, steps } => println!(
            "stopped after {steps} steps ({secs:.1} s this session); checkpoint {}; continue with \
             `train --resume {}`",
            checkpoint.display(),
            run.display()
        ),
    }
    Ok(())
}
