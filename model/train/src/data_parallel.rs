//! Data-parallel training over several devices, as burn-train's multi-device learner does it
//! (`MultiDeviceOptim::OptimMainDevice`): each device runs the forward pass and backward pass
//! of its own shard of the step's clips on a fork of the model, in a thread of its own; the
//! gradients move to the main device (the first) with burn's `GradientsParams::to_device`
//! and are summed by burn's `GradientsAccumulator`; the trainer's one Adam step on the main
//! device updates the model, which is forked out again at the next step.
//!
//! Each shard's loss is scaled by its share of the step's clips before `backward`, so the
//! summed gradient is the gradient of the clip-weighted mean loss, the convention of
//! PyTorch's DistributedDataParallel (gradients averaged over replicas). It equals one
//! device's gradient for the whole batch where the losses are per-clip means of equal
//! weight (depth, pose, and cross-entropy without class weights or ignored pixels) and the
//! network has no batch statistics; the segmentation decoder's BatchNorm takes its
//! statistics per shard, as DDP without SyncBatchNorm does.
//!
//! burn's collective path (`burn::tensor::distributed`: parameters marked distributed,
//! gradients all-reduced during `backward`) needs a backend with collectives; in burn 0.22.1
//! only CUDA has them (cubecl-cuda over NCCL; wgpu and the CPU backend refuse), so this
//! trainer uses the main-device path, which runs on every backend (`model/BACKENDS.md`).

use std::sync::mpsc;
use std::thread::JoinHandle;

use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::prelude::*;

use crate::batch::{make_batch, predictions};
use crate::error::{Result, TrainError};
use crate::eval::accumulator::MetricsAccumulator;
use scenefilter_data::carla::Clip;
use scenefilter_net::device::panic_message;
use scenefilter_net::loss::{LossConfig, LossValues};
use scenefilter_net::SceneFilter;

/// The devices of a data-parallel run, each with its worker thread; the first device is the
/// main one (the model, the optimizer state, validation and checkpoints live there).
///
/// The threads live as long as this value: burn's `RunningState` (BatchNorm's running
/// statistics) keeps one pending value per thread and averages them when a thread updates
/// again, so each device must keep its thread from step to step, as burn-train's workers do.
pub struct DataParallel {
    devices: Vec<Device>,
    workers: Vec<Worker>,
}

/// What the devices computed for one step.
pub struct StepGradients {
    /// The summed gradients, on the main device.
    pub grads: GradientsParams,
    /// The losses, each the clip-weighted mean of the shards' losses.
    pub losses: LossValues,
    /// The metrics of every clip of the step.
    pub metrics: MetricsAccumulator,
    /// Clips in the step.
    pub clips: usize,
}

impl DataParallel {
    /// Data parallelism over `devices` (autodiff devices; the first is the main one). The same
    /// device may appear twice (two replicas on one device: the CPU in tests).
    pub fn new(devices: Vec<Device>) -> Result<Self> {
        if devices.is_empty() {
            return Err(TrainError::Config {
                field: "devices".into(),
                reason: "data-parallel training needs at least one device".into(),
            });
        }
        let workers = devices
            .iter()
            .enumerate()
            .map(|(i, d)| Worker::spawn(i, d.clone()))
            .collect::<Result<_>>()?;
        Ok(Self { devices, workers })
    }

    /// The main device.
    pub fn main(&self) -> &Device {
        &self.devices[0]
    }

    /// Clips one step takes: `batch_size` per device.
    pub fn clips_per_step(&self, batch_size: usize) -> usize {
        batch_size * self.devices.len()
    }

    /// The gradients of one training step on `clips` (at most
    /// [`clips_per_step`](Self::clips_per_step)): shard `i`, clips `i * batch_size ..`, runs
    /// forward and backward on device `i` (all devices in parallel; a short last step leaves
    /// the last devices idle), and the shards' gradients are summed on the main device, ready
    /// for one `ModuleOptimizer::step` on `model`.
    pub fn gradients(
        &self,
        model: &SceneFilter,
        loss: &LossConfig,
        clips: Vec<Clip>,
        batch_size: usize,
    ) -> Result<StepGradients> {
        let total = clips.len();
        let batch_size = batch_size.max(1);
        if total == 0 || total > self.clips_per_step(batch_size) {
            return Err(TrainError::Config {
                field: "devices".into(),
                reason: format!(
                    "a step on {} device(s) takes 1 to {} clips ({batch_size} per device), not {total}",
                    self.devices.len(),
                    self.clips_per_step(batch_size)
                ),
            });
        }
        let mut clips = clips.into_iter();
        let mut busy = Vec::new();
        for (worker, device) in self.workers.iter().zip(&self.devices) {
            let shard: Vec<Clip> = clips.by_ref().take(batch_size).collect();
            if shard.is_empty() {
                break;
            }
            let job = Job {
                replica: model.clone().fork(device),
                loss: loss.clone(),
                share: shard.len() as f64 / total as f64,
                shard,
            };
            worker.send(job)?;
            busy.push(worker);
        }
        // Every busy worker answers before any error is returned, so none is left mid-step.
        let results: Vec<Result<ShardResult>> = busy.iter().map(|w| w.receive()).collect();
        let mut accumulator = GradientsAccumulator::<SceneFilter>::new();
        let mut metrics = MetricsAccumulator::new();
        let mut losses = LossValues {
            total: 0.0,
            segmentation: 0.0,
            depth: 0.0,
            pose: 0.0,
        };
        for result in results {
            let shard = result?;
            let w = shard.clips as f32 / total as f32;
            losses.total += w * shard.losses.total;
            losses.segmentation += w * shard.losses.segmentation;
            losses.depth += w * shard.losses.depth;
            losses.pose += w * shard.losses.pose;
            metrics.merge(&shard.metrics);
            accumulator.accumulate(model, shard.grads.to_device(self.main(), model));
        }
        Ok(StepGradients {
            grads: accumulator.grads(),
            losses,
            metrics,
            clips: total,
        })
    }
}

/// A device's share of a step.
struct Job {
    replica: SceneFilter,
    loss: LossConfig,
    shard: Vec<Clip>,
    share: f64,
}

/// What a device sends back.
struct ShardResult {
    clips: usize,
    losses: LossValues,
    metrics: MetricsAccumulator,
    grads: GradientsParams,
}

/// One device's thread: takes [`Job`]s, answers each with its [`ShardResult`].
struct Worker {
    index: usize,
    jobs: Option<mpsc::Sender<Job>>,
    results: mpsc::Receiver<Result<ShardResult>>,
    thread: Option<JoinHandle<()>>,
}

impl Worker {
    fn spawn(index: usize, device: Device) -> Result<Self> {
        let (jobs, job_rx) = mpsc::channel::<Job>();
        let (result_tx, results) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name(format!("train-device-{index}"))
            .spawn(move || {
                for job in job_rx {
                    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        shard_step(job, &device)
                    }))
                    .unwrap_or_else(|panic| {
                        Err(TrainError::Config {
                            field: "devices".into(),
                            reason: format!(
                                "training on device {index} panicked: {}",
                                panic_message(panic.as_ref())
                            ),
                        })
                    });
                    if result_tx.send(outcome).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| TrainError::Config {
                field: "devices".into(),
                reason: format!("cannot start the thread of device {index}: {e}"),
            })?;
        Ok(Self {
            index,
            jobs: Some(jobs),
            results,
            thread: Some(thread),
        })
    }

    fn gone(&self) -> TrainError {
        TrainError::Config {
            field: "devices".into(),
            reason: format!("the thread of device {} has stopped", self.index),
        }
    }

    fn send(&self, job: Job) -> Result<()> {
        match &self.jobs {
            Some(jobs) => jobs.send(job).map_err(|_| self.gone()),
            None => Err(self.gone()),
        }
    }

    fn receive(&self) -> Result<ShardResult> {
        self.results.recv().map_err(|_| self.gone())?
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        // Closing the job channel ends the thread's loop.
        self.jobs.take();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Forward and backward of the job's shard on `device`, the loss scaled by its share.
fn shard_step(job: Job, device: &Device) -> Result<ShardResult> {
    let Job {
        replica,
        loss,
        shard,
        share,
    } = job;
    let batch = make_batch(&shard, device)?;
    let out = replica.forward_sequence(batch.frames, batch.flows)?;
    let losses = loss.compute(&out, &batch.targets)?;
    let values = losses.values();
    let mut metrics = MetricsAccumulator::new();
    for (clip, pred) in shard.iter().zip(predictions(&out)) {
        metrics.add_clip(clip, &pred, None);
    }
    metrics.add_losses(values, shard.len());
    let grads = GradientsParams::from_grads((losses.total * share).backward(), &replica);
    Ok(ShardResult {
        clips: shard.len(),
        losses: values,
        metrics,
        grads,
    })
}
