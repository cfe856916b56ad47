//! The training loop: epochs over the shuffled training split (the order a function of the
//! seed and the epoch), Adam steps on the weighted total loss, validation after every epoch,
//! `metrics.csv`, `steps.csv` and plots rewritten after every epoch, checkpoints every epoch
//! and every `checkpoint_every` steps, and a checkpoint when asked to stop (Ctrl-C).
//!
//! A run directory holds:
//! ```text
//! RUN/config.json                    the TrainConfig used
//! RUN/checkpoints/<name>/            model.bpk (+ model.config.json), optimizer.bpk, state.json
//! RUN/checkpoints/latest.json        which checkpoint --resume continues from
//! RUN/metrics.csv, RUN/steps.csv     one row per epoch and split / per step
//! RUN/plots/*.png                    loss curves train vs validation, mAcc/mIoU, depth, pose
//! RUN/weights/{last,best}.bpk        the weights after the last epoch / with the lowest
//!                                    validation loss, each with .config.json and .train.json
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use burn::optim::ModuleOptimizer;
use burn::prelude::*;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::batch::ClipPrediction;
use crate::checkpoint::{self, TrainerState};
use crate::config::TrainConfig;
use crate::data_parallel::DataParallel;
use crate::error::{io_error, Result, TrainError};
use crate::eval::accumulator::MetricsAccumulator;
use crate::eval::clips::{corruption_transform, run_model};
use crate::eval::driver::{split_name, train_config_path_for};
use crate::flow_source::with_estimated_flow;
use crate::log::{self, MetricsRow, StepRow, SPLIT_TRAIN, SPLIT_VALIDATION};
use crate::plots::{draw_evaluation_plot, draw_run_plots, draw_step_plot};
use scenefilter_data::augment::{augment_transform, AugmentConfig};
use scenefilter_data::carla::{ClipDataset, Split};
use scenefilter_data::loader::{shuffled_order, ClipLoader, LoaderConfig};
use scenefilter_net::fast_train::{FastTrainer, TrainClip};
use scenefilter_net::SceneFilter;

/// How a run is driven from outside.
#[derive(Clone, Debug, Default)]
pub struct RunControl {
    /// Set (by a Ctrl-C handler) to stop after the current step with a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// Stop with a checkpoint once this many steps are done in total.
    pub stop_after_steps: Option<u64>,
    /// Stop with a checkpoint after the first step that ends this long after this call
    /// started (a session's time budget; a run resumed later goes on from there).
    pub stop_after: Option<std::time::Duration>,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Devices already opened (plain or autodiff), used instead of opening `config.devices`:
    /// for programs that hold their devices, and tests (two replicas on the one CPU).
    pub devices: Option<Vec<Device>>,
}

impl RunControl {
    /// Whether the run should stop now, `global_step` steps done, this session started at
    /// `session`.
    fn stop_requested(&self, global_step: u64, session: Instant) -> bool {
        self.stop.load(Ordering::SeqCst)
            || self.stop_after_steps.is_some_and(|n| global_step >= n)
            || self.stop_after.is_some_and(|d| session.elapsed() >= d)
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RunOutcome {
    /// Every epoch done; the weights are in `RUN/weights/`.
    Finished {
        /// Steps done in total.
        steps: u64,
    },
    /// Stopped early with a checkpoint to resume from.
    Stopped {
        /// The checkpoint written.
        checkpoint: PathBuf,
        /// Steps done in total.
        steps: u64,
    },
}

/// Held while a run seeds the device and draws its initial weights (see [`start`]).
static SEEDED_INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The config file of run `run`.
pub fn config_path(run: &Path) -> PathBuf {
    run.join("config.json")
}

fn open_split(config: &TrainConfig, split: Split, max: Option<usize>) -> Result<ClipDataset> {
    let mut ds = ClipDataset::for_split(&config.data, split, config.clip_config()?)?;
    if let Some(n) = max {
        ds.clips.truncate(n);
    }
    if ds.is_empty() {
        return Err(TrainError::EmptySplit {
            root: config.data.clone(),
            split: split_name(split).into(),
            towns: split.towns().to_vec(),
            frames: config.clip_frames,
        });
    }
    Ok(ds)
}

/// Starts a new run in directory `run` (which must not hold a run already).
pub fn start(run: &Path, config: TrainConfig, control: &RunControl) -> Result<RunOutcome> {
    config.validate()?;
    for existing in [config_path(run), checkpoint::checkpoints_dir(run)] {
        if existing.exists() {
            return Err(TrainError::RunExists {
                path: run.to_path_buf(),
                what: existing.display().to_string(),
            });
        }
    }
    // Everything that can fail on input is checked before the first file is written.
    let train = open_split(&config, Split::Train, config.max_train_clips)?;
    let validation = open_split(&config, Split::Validation, config.max_val_clips)?;
    let devices = open_devices(&config, control)?;
    let device = devices[0].clone();
    let model = {
        // burn draws every initial weight from the device's one generator: seeding and
        // drawing under one lock keeps runs started together in one process (tests) from
        // taking each other's numbers.
        let _drawing = SEEDED_INIT.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(config.seed);
        match &config.init_from {
            Some(path) => {
                scenefilter_net::weights::load_with_config(&config.model_config(), path, &device)?
            }
            None => config.model_config().init(&device)?,
        }
    };
    std::fs::create_dir_all(run).map_err(|e| io_error(run, e))?;
    config.save(&config_path(run))?;
    let optimizer = checkpoint::make_optimizer(&config);
    train_loop(
        run,
        &config,
        model,
        optimizer,
        None,
        TrainerState::default(),
        Vec::new(),
        Vec::new(),
        train,
        validation,
        devices,
        control,
    )
}

/// What a resumed run may change; everything else is the run's own `config.json`.
#[derive(Clone, Debug, Default)]
pub struct ResumeOptions {
    /// Passes over the training split (to train longer than first planned).
    pub epochs: Option<usize>,
    /// Where the dataset is now: a run carried to another machine or session, its data
    /// regenerated there from the same recipe (the clip order depends only on the seed, the
    /// epoch and the clips found).
    pub data: Option<PathBuf>,
}

/// Continues run `run` from its latest checkpoint, with `options` applied to its config (and
/// saved there).
pub fn resume(run: &Path, options: &ResumeOptions, control: &RunControl) -> Result<RunOutcome> {
    let mut config = TrainConfig::load(&config_path(run))?;
    if let Some(e) = options.epochs {
        config.epochs = e;
    }
    if let Some(data) = &options.data {
        config.data = data.clone();
    }
    config.validate()?;
    let train = open_split(&config, Split::Train, config.max_train_clips)?;
    let validation = open_split(&config, Split::Validation, config.max_val_clips)?;
    let devices = open_devices(&config, control)?;
    let dir = checkpoint::latest(run)?;
    let loaded = checkpoint::load(&dir, &config, &devices[0])?;
    let state = loaded.state;
    // Rows written after the checkpoint (a crash between checkpoints) are dropped: the
    // resumed run writes them again.
    let metrics: Vec<MetricsRow> = log::read_metrics(&run.join("metrics.csv"))?
        .into_iter()
        .filter(|r| r.epoch < state.epoch)
        .collect();
    let steps: Vec<StepRow> = log::read_steps(&run.join("steps.csv"))?
        .into_iter()
        .filter(|r| r.step <= state.global_step)
        .collect();
    if options.epochs.is_some() || options.data.is_some() {
        config.save(&config_path(run))?;
    }
    train_loop(
        run,
        &config,
        loaded.model,
        loaded.optimizer,
        loaded.fast_adam,
        state,
        metrics,
        steps,
        train,
        validation,
        devices,
        control,
    )
}

/// Draws the figures of run `run` again from its tables into `RUN/plots/`: the epoch curves
/// (`metrics.csv`), the step curve (`steps.csv`, `training_steps.png`) and, where the run has
/// them, its test-set evaluations (`evaluations.csv`, `evaluations.png`). Returns the files.
pub fn redraw_plots(run: &Path) -> Result<Vec<PathBuf>> {
    let dir = run.join("plots");
    let metrics = log::read_metrics(&run.join("metrics.csv"))?;
    let mut written = if metrics.is_empty() {
        std::fs::create_dir_all(&dir).map_err(|e| io_error(&dir, e))?;
        Vec::new()
    } else {
        draw_run_plots(&metrics, &dir)?
    };
    let steps = log::read_steps(&run.join("steps.csv"))?;
    if !steps.is_empty() {
        let path = dir.join("training_steps.png");
        draw_step_plot(&steps, &path)?;
        written.push(path);
    }
    let evaluations = log::read_metrics(&run.join(log::EVALUATIONS_FILE))?;
    if !evaluations.is_empty() {
        let path = dir.join("evaluations.png");
        draw_evaluation_plot(&evaluations, &path)?;
        written.push(path);
    }
    if written.is_empty() {
        return Err(TrainError::Config {
            field: "plot".into(),
            reason: format!(
                "{} holds no metrics.csv, steps.csv or {}",
                run.display(),
                log::EVALUATIONS_FILE
            ),
        });
    }
    Ok(written)
}

/// The autodiff devices `config.devices` of `config.backend` (the CPU by default), the main
/// one first, or those `control` holds.
fn open_devices(config: &TrainConfig, control: &RunControl) -> Result<Vec<Device>> {
    if let Some(devices) = &control.devices {
        if devices.len() != config.devices.len() {
            return Err(TrainError::Config {
                field: "devices".into(),
                reason: format!(
                    "the config names {} device(s) but {} were given",
                    config.devices.len(),
                    devices.len()
                ),
            });
        }
        return Ok(devices.iter().map(|d| d.clone().autodiff()).collect());
    }
    let kind = config.backend_kind()?;
    config
        .devices
        .iter()
        .map(|&index| {
            let device = kind
                .device_at(index)
                .map_err(scenefilter_net::error::ModelError::from)?;
            tracing::info!("backend {} device {index}: {device:?}", kind.describe());
            Ok(device.autodiff())
        })
        .collect()
}

fn progress_bar(control: &RunControl, len: u64, epoch: usize, epochs: usize) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(
        Some(len),
        if control.progress {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:25.cyan/blue} {pos}/{len} steps ({per_sec}, ETA {eta}) {msg}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("epoch {}/{}", epoch + 1, epochs));
    bar
}

/// The fast training step for `config`'s run, or `None` where it does not apply (the burn
/// step, a batch of several clips, transposed-conv upsampling: said once in the log).
/// `adam` restores its moments from a checkpoint; a resumed run without them (`steps_done`
/// > 0) stays on the burn step.
fn fast_trainer(
    config: &TrainConfig,
    model: &SceneFilter,
    adam: Option<&[u8]>,
    steps_done: u64,
) -> Result<Option<FastTrainer>> {
    if !config.fast_step {
        return Ok(None);
    }
    if adam.is_none() && steps_done > 0 {
        // A checkpoint of the burn step (a run started before the fast step existed, or with
        // --burn-step): its Adam moments are burn's, so it continues on burn to stay exact.
        tracing::info!("the checkpoint holds burn's Adam state: continuing with the burn step");
        return Ok(None);
    }
    if config.batch_size != 1 {
        tracing::warn!(
            "the fast training step takes one clip per step; batch size {}: burn autodiff step",
            config.batch_size
        );
        return Ok(None);
    }
    let mut trainer = match FastTrainer::new(model, config.loss.clone(), config.adam_epsilon as f32)
    {
        Ok(t) => t,
        Err(e) => {
            tracing::warn!("{e}: burn autodiff step");
            return Ok(None);
        }
    };
    if let Some(bytes) = adam {
        trainer
            .load_adam_bytes(bytes)
            .map_err(|reason| TrainError::Checkpoint {
                path: PathBuf::from(checkpoint::FAST_ADAM_FILE),
                reason,
            })?;
    }
    Ok(Some(trainer))
}

/// One fast step on `clip`: the losses and the step's metrics.
fn fast_step(
    trainer: &mut FastTrainer,
    clip: &scenefilter_data::carla::Clip,
    lr: f64,
) -> Result<(scenefilter_net::loss::LossValues, MetricsAccumulator)> {
    let pose: Vec<f32> = clip
        .relative_motion_6dof()
        .iter()
        .flat_map(|m| m.iter().map(|&v| v as f32))
        .collect();
    let view = TrainClip {
        frames: clip.frames,
        height: clip.height,
        width: clip.width,
        images: &clip.images,
        flows: &clip.flows,
        class_ids: &clip.class_ids,
        depth: &clip.depth_m,
        pose: &pose,
    };
    let (values, out) = trainer.step_with_outputs(&view, lr, true)?;
    let pred = ClipPrediction {
        frames: clip.frames,
        height: clip.height,
        width: clip.width,
        class_ids: out.class_ids,
        depth_m: out.depth_m,
        motion: out.pose,
    };
    let mut metrics = MetricsAccumulator::new();
    metrics.add_clip(clip, &pred, None);
    metrics.add_losses(values, 1);
    Ok((values, metrics))
}

/// A non-finite loss stops the run (the last checkpoint is intact).
fn check_finite(
    values: scenefilter_net::loss::LossValues,
    state: &TrainerState,
    epoch: usize,
) -> Result<()> {
    if values.total.is_finite() {
        return Ok(());
    }
    Err(TrainError::Config {
        field: "lr".into(),
        reason: format!(
            "the loss became {} at step {} (epoch {}): lower the learning rate; the last \
             checkpoint is intact",
            values.total,
            state.global_step + 1,
            epoch + 1
        ),
    })
}

/// Saves the weights of `model` as `RUN/weights/<name>.bpk` with the network config and the
/// training config beside them.
fn save_weights(run: &Path, name: &str, config: &TrainConfig, model: &SceneFilter) -> Result<()> {
    let dir = run.join("weights");
    std::fs::create_dir_all(&dir).map_err(|e| io_error(&dir, e))?;
    let path = dir.join(format!("{name}.bpk"));
    // The network as it streams: with its filters (a pretrain run's weights are the start of
    // a finetune run, which uses them).
    scenefilter_net::weights::save(model, &config.model_config(), &path)?;
    config.save(&train_config_path_for(&path))
}

#[allow(clippy::too_many_arguments)]
fn train_loop(
    run: &Path,
    config: &TrainConfig,
    mut model: SceneFilter,
    mut optimizer: ModuleOptimizer,
    fast_adam: Option<Vec<u8>>,
    mut state: TrainerState,
    mut metrics: Vec<MetricsRow>,
    mut steps: Vec<StepRow>,
    train: ClipDataset,
    validation: ClipDataset,
    devices: Vec<Device>,
    control: &RunControl,
) -> Result<RunOutcome> {
    let session = Instant::now();
    let train = Arc::new(train);
    let validation = Arc::new(validation);
    let transform = with_estimated_flow(
        corruption_transform(config.corrupted, config.seed),
        config.internal_flow_fraction,
        config.seed,
    );
    let steps_path = run.join("steps.csv");
    let metrics_path = run.join("metrics.csv");
    let batch_size = config.batch_size;
    let main_device = devices[0].clone();
    let mut fast = fast_trainer(config, &model, fast_adam.as_deref(), state.global_step)?;
    // The burn step: `batch_size` clips on each device per step (one device: plain training).
    let parallel = match fast {
        Some(_) => None,
        None => Some(DataParallel::new(devices)?),
    };
    let clips_per_step = match &parallel {
        Some(p) => p.clips_per_step(batch_size),
        None => batch_size,
    };
    // The fast step keeps the weights in its own buffers: `sync` writes them into the module
    // before anything reads it (checkpoints, validation, saved weights).
    let sync = |model: SceneFilter, fast: &Option<FastTrainer>| match fast {
        Some(f) => f.write_into(model),
        None => model,
    };
    let checkpoint_now = |model: &SceneFilter,
                          optimizer: &ModuleOptimizer,
                          fast: &Option<FastTrainer>,
                          state: &TrainerState,
                          steps: &[StepRow],
                          name: &str|
     -> Result<PathBuf> {
        log::write_steps(&steps_path, steps)?;
        let fast_adam = fast.as_ref().map(|f| f.adam_bytes());
        checkpoint::save(
            run,
            name,
            config,
            model,
            optimizer,
            fast_adam.as_deref(),
            state,
        )
    };
    while state.epoch < config.epochs {
        let epoch = state.epoch;
        let order = shuffled_order(train.len(), config.seed, epoch as u64);
        let remaining: Vec<usize> = order[state.position.min(order.len())..].to_vec();
        let total_steps = train.len().div_ceil(clips_per_step) as u64;
        let bar = progress_bar(control, total_steps, epoch, config.epochs);
        bar.set_position(state.position.div_ceil(clips_per_step) as u64);
        let loader = ClipLoader::new(
            train.clone(),
            remaining,
            LoaderConfig {
                workers: config.workers,
                prefetch: 2,
                // Training clips get the photometric augmentation of this epoch (when on);
                // validation sees the plain (or corrupted) clips.
                transform: if config.augment {
                    Some(augment_transform(
                        transform.clone(),
                        AugmentConfig::default(),
                        config.seed,
                        epoch as u64,
                    ))
                } else {
                    transform.clone()
                },
            },
        );
        let mut clips = Vec::with_capacity(clips_per_step);
        let mut loader = loader.peekable();
        let mut since = Instant::now();
        while let Some(item) = loader.next() {
            clips.push(item?);
            if clips.len() < clips_per_step && loader.peek().is_some() {
                continue;
            }
            let clips_done = clips.len();
            let (values, step_metrics) = match (fast.as_mut(), &parallel) {
                (Some(trainer), _) => {
                    let done = fast_step(trainer, &clips[0], config.lr)?;
                    check_finite(done.0, &state, epoch)?;
                    done
                }
                (None, Some(parallel)) => {
                    let step = parallel.gradients(
                        &model,
                        &config.loss,
                        std::mem::take(&mut clips),
                        batch_size,
                    )?;
                    check_finite(step.losses, &state, epoch)?;
                    model = optimizer.step(config.lr, model, step.grads);
                    (step.losses, step.metrics)
                }
                (None, None) => unreachable!("the burn step always has its devices"),
            };
            state.train_metrics.merge(&step_metrics);
            state.position += clips_done;
            state.global_step += 1;
            let now = Instant::now();
            let dt = now.duration_since(since).as_secs_f64();
            since = now;
            state.epoch_seconds += dt;
            state.total_seconds += dt;
            steps.push(StepRow {
                step: state.global_step,
                epoch,
                losses: values,
                clips: clips_done,
                seconds: dt,
            });
            clips.clear();
            bar.inc(1);
            bar.set_message(format!(
                "loss {:.3} (seg {:.3} depth {:.3} pose {:.4}) {:.2} clips/s",
                values.total,
                values.segmentation,
                values.depth,
                values.pose,
                clips_done as f64 / dt.max(1e-9)
            ));

            let stop_requested = control.stop_requested(state.global_step, session);
            let more_in_epoch = state.position < train.len();
            if stop_requested && more_in_epoch {
                let name = format!("step_{:08}", state.global_step);
                model = sync(model, &fast);
                let dir = checkpoint_now(&model, &optimizer, &fast, &state, &steps, &name)?;
                bar.abandon_with_message(format!("stopped; checkpoint {}", dir.display()));
                return Ok(RunOutcome::Stopped {
                    checkpoint: dir,
                    steps: state.global_step,
                });
            }
            if config.checkpoint_every > 0
                && state
                    .global_step
                    .is_multiple_of(config.checkpoint_every as u64)
                && more_in_epoch
            {
                let name = format!("step_{:08}", state.global_step);
                model = sync(model, &fast);
                checkpoint_now(&model, &optimizer, &fast, &state, &steps, &name)?;
                checkpoint::prune_step_checkpoints(run, config.keep_step_checkpoints, &name)?;
            }
        }
        bar.finish();
        model = sync(model, &fast);
        tracing::info!(
            "epoch {}/{}: {:.2} clips/s ({} step)",
            epoch + 1,
            config.epochs,
            state.position as f64 / state.epoch_seconds.max(1e-9),
            if fast.is_some() { "fast" } else { "burn" }
        );

        // Validation.
        let started = Instant::now();
        let valid_model = model.valid();
        let plain = main_device.clone().without_autodiff();
        let val = run_model(
            &valid_model,
            validation.clone(),
            (0..validation.len()).collect(),
            &config.loss,
            transform.clone(),
            batch_size,
            config.workers,
            false,
            &plain,
            |_| {},
        )?;
        let val_seconds = started.elapsed().as_secs_f64();
        state.total_seconds += val_seconds;
        let train_summary = state.train_metrics.finish();
        let val_summary = val.finish();
        metrics.push(MetricsRow::from_summary(
            epoch,
            SPLIT_TRAIN,
            state.global_step,
            state.epoch_seconds,
            &train_summary,
        ));
        metrics.push(MetricsRow::from_summary(
            epoch,
            SPLIT_VALIDATION,
            state.global_step,
            val_seconds,
            &val_summary,
        ));
        tracing::info!(
            "epoch {}/{}: train loss {:.4}, validation loss {:.4}, validation mIoU {:.3}",
            epoch + 1,
            config.epochs,
            train_summary.loss_total.unwrap_or(f64::NAN),
            val_summary.loss_total.unwrap_or(f64::NAN),
            val_summary.miou.unwrap_or(f64::NAN),
        );
        log::write_metrics(&metrics_path, &metrics)?;
        if let Err(e) = draw_run_plots(&metrics, &run.join("plots")) {
            // A picture that cannot be drawn must not stop the training.
            tracing::warn!("{e}");
        }
        save_weights(run, "last", config, &model)?;
        let val_loss = val_summary.loss_total.unwrap_or(f64::INFINITY);
        if state
            .best_validation
            .is_none_or(|(best, _)| val_loss < best)
        {
            state.best_validation = Some((val_loss, epoch));
            save_weights(run, "best", config, &model)?;
        }
        state.epoch += 1;
        state.position = 0;
        state.epoch_seconds = 0.0;
        state.train_metrics = MetricsAccumulator::new();
        let name = format!("epoch_{:04}", state.epoch);
        checkpoint_now(&model, &optimizer, &fast, &state, &steps, &name)?;
        let stop_requested = control.stop_requested(state.global_step, session);
        if stop_requested && state.epoch < config.epochs {
            return Ok(RunOutcome::Stopped {
                checkpoint: checkpoint::checkpoints_dir(run).join(name),
                steps: state.global_step,
            });
        }
    }
    Ok(RunOutcome::Finished {
        steps: state.global_step,
    })
}
