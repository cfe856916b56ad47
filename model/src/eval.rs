//! Evaluation of a trained network on a split: every metric of the model issue (pixel
//! accuracy, mAcc, per-class and mean IoU; depth AbsRel, SqRel, RMSE, RMSE(log), delta<1.25^k;
//! ATE and RPE of the composed trajectory; temporal consistency of segmentation), the same
//! metrics for trivial baselines (majority class, mean depth, zero motion), a JSON report, a
//! top-view trajectory plot and a PNG grid (input, ground-truth and predicted segmentation,
//! ground-truth and predicted depth) of a clip's frames.
//!
//! The metric functions are `crate::metrics`'; this module accumulates them over clips in a
//! form that can be saved inside a training checkpoint ([`MetricsAccumulator`]), so a resumed
//! epoch reports exactly what an uninterrupted one would.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::carla::{Clip, ClipDataset, Split};
use crate::data::corrupt::{corrupt_clip, CorruptionConfig};
use crate::data::loader::{ClipLoader, ClipTransform, LoaderConfig};
use crate::data::palette::{class_name, colorize, NUM_CLASSES};
use crate::data::resize;
use crate::data::synth::read_flow_valid;
use crate::loss::{LossConfig, LossValues};
use crate::metrics::{ate, rpe, temporal_consistency, ConfusionMatrix, DepthAccumulator};
use crate::net::SceneFilter;
use crate::pose::compose_trajectory;
use crate::train::batch::{make_batch, predictions, ClipPrediction};
use crate::train::plots::{line_chart, Series, TRAIN_COLOR, VALIDATION_COLOR};
use crate::train::{io_error, Result, TrainError};

/// Depth metrics count pixels whose truth lies in `(DEPTH_EVAL_MIN_M, DEPTH_EVAL_MAX_M]`: the
/// project's one range ([`crate::metrics::DEPTH_MIN_M`]), which the node's scoring and
/// `run_summary` use too.
pub const DEPTH_EVAL_MIN_M: f64 = crate::metrics::DEPTH_MIN_M;
/// Upper end of the depth evaluation range, metres.
pub const DEPTH_EVAL_MAX_M: f64 = crate::metrics::DEPTH_MAX_M;

/// Metric sums over clips, serialisable (it lives in training checkpoints). Each task is
/// optional: a baseline that predicts only depth reports only depth.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct MetricsAccumulator {
    /// Clips added.
    pub clips: usize,
    /// Confusion counts `truth * n + pred` (empty until segmentation is added).
    pub confusion: Vec<u64>,
    /// Classes of the confusion matrix.
    pub num_classes: usize,
    /// Pixel-weighted sums of abs_rel, sq_rel, rmse^2, rmse_log^2, delta1..3.
    pub depth_sums: [f64; 7],
    /// Depth pixels counted.
    pub depth_count: u64,
    /// Sum over clips of ATE^2 x poses, and the poses counted.
    pub ate_sq_sum: f64,
    pub ate_count: u64,
    /// Sums over clips of RPE^2 x steps (translation, rotation in rad), and the steps.
    pub rpe_trans_sq_sum: f64,
    pub rpe_rot_sq_sum: f64,
    pub rpe_count: u64,
    /// Sum of per-frame-pair temporal consistencies, and the pairs counted.
    pub temporal_sum: f64,
    pub temporal_count: u64,
    /// Clip-weighted sums of the losses, and the clips counted.
    pub loss_sums: [f64; 4],
    pub loss_clips: u64,
}

/// Per-class segmentation scores.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ClassScore {
    /// Class id (0..22).
    pub id: usize,
    /// CARLA's name of the class.
    pub name: String,
    /// IoU; `None` when the class is absent from truth and prediction.
    pub iou: Option<f64>,
    /// Accuracy (recall); `None` when absent from the truth.
    pub accuracy: Option<f64>,
    /// Ground-truth pixels of the class.
    pub truth_pixels: u64,
}

/// The metrics of a split, with the report's key names.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub clips: usize,
    pub macc: Option<f64>,
    pub miou: Option<f64>,
    pub pixel_acc: Option<f64>,
    pub depth_abs_rel: Option<f64>,
    pub depth_sq_rel: Option<f64>,
    pub depth_rmse: Option<f64>,
    pub depth_rmse_log: Option<f64>,
    pub delta1: Option<f64>,
    pub delta2: Option<f64>,
    pub delta3: Option<f64>,
    pub ate_m: Option<f64>,
    pub rpe_trans_m: Option<f64>,
    pub rpe_rot_deg: Option<f64>,
    pub temporal_consistency: Option<f64>,
    pub loss_total: Option<f64>,
    pub loss_segmentation: Option<f64>,
    pub loss_depth: Option<f64>,
    pub loss_pose: Option<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub per_class: Vec<ClassScore>,
}

impl Summary {
    /// A value by its report key (`macc`, `depth_rmse`, `loss_total`, ...).
    pub fn value(&self, key: &str) -> Option<f64> {
        match key {
            "macc" => self.macc,
            "miou" => self.miou,
            "pixel_acc" => self.pixel_acc,
            "depth_abs_rel" => self.depth_abs_rel,
            "depth_sq_rel" => self.depth_sq_rel,
            "depth_rmse" => self.depth_rmse,
            "depth_rmse_log" => self.depth_rmse_log,
            "delta1" => self.delta1,
            "delta2" => self.delta2,
            "delta3" => self.delta3,
            "ate_m" => self.ate_m,
            "rpe_trans_m" => self.rpe_trans_m,
            "rpe_rot_deg" => self.rpe_rot_deg,
            "temporal_consistency" => self.temporal_consistency,
            "loss_total" => self.loss_total,
            "loss_segmentation" => self.loss_segmentation,
            "loss_depth" => self.loss_depth,
            "loss_pose" => self.loss_pose,
            _ => None,
        }
    }
}

impl MetricsAccumulator {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one clip's label maps (`[T,H,W]` ids, any length as long as both agree).
    pub fn add_segmentation(&mut self, truth: &[u8], pred: &[u8]) {
        if self.confusion.is_empty() {
            self.num_classes = NUM_CLASSES;
            self.confusion = vec![0; NUM_CLASSES * NUM_CLASSES];
        }
        let mut m = ConfusionMatrix::new(self.num_classes);
        m.add(truth, pred, None);
        let n = self.num_classes;
        for t in 0..n {
            for p in 0..n {
                self.confusion[t * n + p] += m.count(t, p);
            }
        }
    }

    /// Adds one clip's depth maps (metres).
    pub fn add_depth(&mut self, truth: &[f32], pred: &[f32]) {
        let mut acc = DepthAccumulator::standard();
        acc.add(truth, pred);
        let m = acc.finish();
        let n = m.count as f64;
        let s = &mut self.depth_sums;
        s[0] += m.abs_rel * n;
        s[1] += m.sq_rel * n;
        s[2] += m.rmse * m.rmse * n;
        s[3] += m.rmse_log * m.rmse_log * n;
        s[4] += m.delta1 * n;
        s[5] += m.delta2 * n;
        s[6] += m.delta3 * n;
        self.depth_count += m.count;
    }

    /// Adds one clip's trajectory: the predicted relative motions composed from identity
    /// against the true poses (anchored at the clip's first frame).
    pub fn add_trajectory(&mut self, truth: &[nalgebra::Isometry3<f64>], motion: &[[f32; 6]]) {
        let estimated = compose_trajectory(motion);
        let a = ate(&estimated, truth);
        self.ate_sq_sum += a * a * truth.len() as f64;
        self.ate_count += truth.len() as u64;
        let r = rpe(&estimated, truth);
        self.rpe_trans_sq_sum += r.translation_rmse.powi(2) * r.steps as f64;
        self.rpe_rot_sq_sum += r.rotation_rmse.powi(2) * r.steps as f64;
        self.rpe_count += r.steps as u64;
    }

    /// Adds the temporal consistency of predicted labels `[T,H,W]` under the clip's flows
    /// `[T,2,H,W]` (the data module's convention: `flow_t` on frame t's grid points back to
    /// frame t-1), on pixels marked valid (`valid[t]`, when given).
    pub fn add_temporal(
        &mut self,
        labels: &[u8],
        flows: &[f32],
        valid: Option<&[Vec<bool>]>,
        frames: usize,
        height: usize,
        width: usize,
    ) {
        let n = height * width;
        for t in 1..frames {
            let current = &labels[t * n..(t + 1) * n];
            let previous = &labels[(t - 1) * n..t * n];
            // temporal_consistency follows a flow from its first map into its second: frame
            // t's pixels, moved by -flow_t, land on frame t-1.
            let backward: Vec<f32> = flows[t * 2 * n..(t + 1) * 2 * n]
                .iter()
                .map(|v| -v)
                .collect();
            let mask = valid.and_then(|v| v.get(t)).map(|m| m.as_slice());
            if let Some(c) = temporal_consistency(current, previous, &backward, mask, width, height)
            {
                self.temporal_sum += c;
                self.temporal_count += 1;
            }
        }
    }

    /// Adds a batch's losses, weighted by its clips.
    pub fn add_losses(&mut self, losses: LossValues, clips: usize) {
        let v = [losses.total, losses.segmentation, losses.depth, losses.pose];
        for (s, x) in self.loss_sums.iter_mut().zip(v) {
            *s += f64::from(x) * clips as f64;
        }
        self.loss_clips += clips as u64;
    }

    /// Adds every task of one clip's prediction.
    pub fn add_clip(&mut self, clip: &Clip, pred: &ClipPrediction, valid: Option<&[Vec<bool>]>) {
        self.add_segmentation(&clip.class_ids, &pred.class_ids);
        self.add_depth(&clip.depth_m, &pred.depth_m);
        self.add_trajectory(&clip.poses, &pred.motion);
        self.add_temporal(
            &pred.class_ids,
            &clip.flows,
            valid,
            clip.frames,
            clip.height,
            clip.width,
        );
        self.clips += 1;
    }

    /// Adds another accumulator.
    pub fn merge(&mut self, other: &MetricsAccumulator) {
        if !other.confusion.is_empty() {
            if self.confusion.is_empty() {
                self.num_classes = other.num_classes;
                self.confusion = vec![0; other.confusion.len()];
            }
            for (a, b) in self.confusion.iter_mut().zip(&other.confusion) {
                *a += b;
            }
        }
        for (a, b) in self.depth_sums.iter_mut().zip(other.depth_sums) {
            *a += b;
        }
        self.depth_count += other.depth_count;
        self.ate_sq_sum += other.ate_sq_sum;
        self.ate_count += other.ate_count;
        self.rpe_trans_sq_sum += other.rpe_trans_sq_sum;
        self.rpe_rot_sq_sum += other.rpe_rot_sq_sum;
        self.rpe_count += other.rpe_count;
        self.temporal_sum += other.temporal_sum;
        self.temporal_count += other.temporal_count;
        for (a, b) in self.loss_sums.iter_mut().zip(other.loss_sums) {
            *a += b;
        }
        self.loss_clips += other.loss_clips;
        self.clips += other.clips;
    }

    /// The confusion matrix of everything added so far.
    pub fn confusion_matrix(&self) -> ConfusionMatrix {
        let n = self.num_classes;
        let mut m = ConfusionMatrix::new(n);
        // ConfusionMatrix is built from label maps: feed each cell's count as a run of pairs.
        const CHUNK: u64 = 1 << 20;
        for t in 0..n {
            for p in 0..n {
                let mut left = self.confusion[t * n + p];
                while left > 0 {
                    let k = left.min(CHUNK) as usize;
                    m.add(&vec![t as u8; k], &vec![p as u8; k], None);
                    left -= k as u64;
                }
            }
        }
        m
    }

    /// The metrics so far; tasks never added are `None`.
    pub fn finish(&self) -> Summary {
        let mut s = Summary {
            clips: self.clips,
            ..Summary::default()
        };
        if !self.confusion.is_empty() {
            let m = self.confusion_matrix();
            s.pixel_acc = Some(m.pixel_accuracy());
            s.macc = Some(m.mean_accuracy());
            s.miou = Some(m.mean_iou());
            let ious = m.per_class_iou();
            let accs = m.per_class_accuracy();
            s.per_class = (0..m.num_classes())
                .map(|c| ClassScore {
                    id: c,
                    name: class_name(c as u8).unwrap_or("?").to_string(),
                    iou: ious[c],
                    accuracy: accs[c],
                    truth_pixels: (0..m.num_classes()).map(|p| m.count(c, p)).sum(),
                })
                .collect();
        }
        if self.depth_count > 0 {
            let n = self.depth_count as f64;
            let d = self.depth_sums;
            s.depth_abs_rel = Some(d[0] / n);
            s.depth_sq_rel = Some(d[1] / n);
            s.depth_rmse = Some((d[2] / n).sqrt());
            s.depth_rmse_log = Some((d[3] / n).sqrt());
            s.delta1 = Some(d[4] / n);
            s.delta2 = Some(d[5] / n);
            s.delta3 = Some(d[6] / n);
        }
        if self.ate_count > 0 {
            s.ate_m = Some((self.ate_sq_sum / self.ate_count as f64).sqrt());
        }
        if self.rpe_count > 0 {
            s.rpe_trans_m = Some((self.rpe_trans_sq_sum / self.rpe_count as f64).sqrt());
            s.rpe_rot_deg = Some(
                (self.rpe_rot_sq_sum / self.rpe_count as f64)
                    .sqrt()
                    .to_degrees(),
            );
        }
        if self.temporal_count > 0 {
            s.temporal_consistency = Some(self.temporal_sum / self.temporal_count as f64);
        }
        if self.loss_clips > 0 {
            let n = self.loss_clips as f64;
            s.loss_total = Some(self.loss_sums[0] / n);
            s.loss_segmentation = Some(self.loss_sums[1] / n);
            s.loss_depth = Some(self.loss_sums[2] / n);
            s.loss_pose = Some(self.loss_sums[3] / n);
        }
        s
    }
}

/// The loader transform of Corrupted CARLA (`None` for Base CARLA).
pub fn corruption_transform(corrupted: bool, seed: u64) -> Option<ClipTransform> {
    corrupted.then(|| {
        let cfg = CorruptionConfig::default();
        Arc::new(move |clip: &mut Clip, _index: usize| {
            corrupt_clip(clip, &cfg, seed);
        }) as ClipTransform
    })
}

/// The flow validity masks of a clip's frames at the clip's size, where the dataset has them
/// (generated sequences do; the real dataset does not).
pub fn flow_valid_masks(dataset: &ClipDataset, index: usize) -> Result<Option<Vec<Vec<bool>>>> {
    let Some(r) = dataset.clips.get(index) else {
        return Ok(None);
    };
    let dir = &dataset.sequences[r.sequence].dir;
    let (h, w) = (dataset.config.height, dataset.config.width);
    let mut masks = Vec::with_capacity(dataset.config.frames);
    for f in r.start..r.start + dataset.config.frames {
        let Some(img) = read_flow_valid(dir, f)? else {
            return Ok(None);
        };
        let (sw, sh) = (img.width() as usize, img.height() as usize);
        let small = resize::nearest(img.as_raw(), sw, sh, w, h);
        masks.push(small.into_iter().map(|v| v > 0).collect());
    }
    Ok(Some(masks))
}

/// Runs `model` (inference mode) over the clips `order` of `dataset` in batches, adding
/// losses and metrics to an accumulator; `on_batch` sees the clips done so far.
#[allow(clippy::too_many_arguments)]
pub fn run_model(
    model: &SceneFilter,
    dataset: Arc<ClipDataset>,
    order: Vec<usize>,
    loss: &LossConfig,
    transform: Option<ClipTransform>,
    batch_size: usize,
    workers: usize,
    with_valid_masks: bool,
    device: &Device,
    mut on_batch: impl FnMut(usize),
) -> Result<MetricsAccumulator> {
    let mut acc = MetricsAccumulator::new();
    let indices = order.clone();
    let loader = ClipLoader::new(
        dataset.clone(),
        order,
        LoaderConfig {
            workers,
            prefetch: 2,
            transform,
        },
    );
    let mut pending: Vec<(usize, Clip)> = Vec::with_capacity(batch_size);
    let mut done = 0;
    let mut positions = indices.into_iter();
    let flush = |pending: &mut Vec<(usize, Clip)>, acc: &mut MetricsAccumulator| -> Result<()> {
        if pending.is_empty() {
            return Ok(());
        }
        let clips: Vec<Clip> = pending.iter().map(|(_, c)| c.clone()).collect();
        let batch = make_batch(&clips, device)?;
        let out = model.forward_sequence(batch.frames, batch.flows)?;
        let losses = loss.compute(&out, &batch.targets)?.values();
        acc.add_losses(losses, clips.len());
        for ((index, clip), pred) in pending.iter().zip(predictions(&out)) {
            let valid = if with_valid_masks {
                flow_valid_masks(&dataset, *index)?
            } else {
                None
            };
            acc.add_clip(clip, &pred, valid.as_deref());
        }
        pending.clear();
        Ok(())
    };
    for item in loader {
        let clip = item?;
        let index = positions.next().unwrap_or(0);
        pending.push((index, clip));
        if pending.len() == batch_size {
            done += pending.len();
            flush(&mut pending, &mut acc)?;
            on_batch(done);
        }
    }
    done += pending.len();
    flush(&mut pending, &mut acc)?;
    on_batch(done);
    Ok(acc)
}

/// Statistics of a split for the trivial baselines.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct BaselineStats {
    /// The most frequent class.
    pub majority_class: u8,
    /// Mean depth of pixels in the evaluation range, metres.
    pub mean_depth_m: f32,
    /// Where the statistics come from (`train` split or, without one, the evaluated split).
    pub source: String,
    /// Clips they were computed on.
    pub clips: usize,
}

/// Majority class and mean depth over `max_clips` clips spread evenly over `dataset`.
pub fn baseline_stats(
    dataset: &ClipDataset,
    max_clips: usize,
    source: &str,
) -> Result<BaselineStats> {
    let mut counts = [0u64; 256];
    let (mut depth_sum, mut depth_n) = (0f64, 0u64);
    let n = dataset.len().min(max_clips);
    // Clips spread evenly over the split, so every town counts.
    for k in 0..n {
        let clip = dataset.get(k * dataset.len() / n)?;
        for &c in &clip.class_ids {
            counts[c as usize] += 1;
        }
        for &d in &clip.depth_m {
            let d = f64::from(d);
            if d > DEPTH_EVAL_MIN_M && d <= DEPTH_EVAL_MAX_M {
                depth_sum += d;
                depth_n += 1;
            }
        }
    }
    let majority_class = (0..256).max_by_key(|&c| counts[c]).unwrap_or(0) as u8;
    Ok(BaselineStats {
        majority_class,
        mean_depth_m: (depth_sum / depth_n.max(1) as f64) as f32,
        source: source.to_string(),
        clips: n,
    })
}

/// Options of [`evaluate`].
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Dataset root.
    pub data: PathBuf,
    /// Split to evaluate.
    pub split: Split,
    /// Weights file (`.bpk`, config beside it).
    pub weights: PathBuf,
    /// A network config to load the weights into instead of the one beside them.
    pub model_config: Option<PathBuf>,
    /// Output directory (report.json and pictures).
    pub out: PathBuf,
    /// Input size; `None`: the training run's (`<weights>.train.json`), else 256x512.
    pub height: Option<usize>,
    pub width: Option<usize>,
    /// Frames per clip and stride; `None`: the training run's, else 6 and 20.
    pub clip_frames: Option<usize>,
    pub clip_stride: Option<usize>,
    /// Evaluate at most this many clips.
    pub max_clips: Option<usize>,
    /// Evaluate on Corrupted CARLA (seeded by `seed`).
    pub corrupted: bool,
    pub seed: u64,
    /// Clips of the train split for the baselines' statistics.
    pub stats_clips: usize,
    /// Clips per forward pass.
    pub batch_size: usize,
    /// Decoding threads.
    pub workers: usize,
    /// Which clip the picture grid shows.
    pub grid_clip: usize,
    /// Where the Rerun log of the streamed first sequence goes (off by default): images,
    /// segmentation and depth (predicted and true), both trajectories, per-frame metrics.
    pub rerun: crate::viz::RerunSink,
    /// The compute backend the network runs on (burn's forward; the CPU by default).
    pub backend: crate::device::BackendKind,
}

impl EvalOptions {
    /// Options with the defaults for `weights` on `split` of `data`, writing to `out`.
    pub fn new(
        data: impl Into<PathBuf>,
        split: Split,
        weights: impl Into<PathBuf>,
        out: impl Into<PathBuf>,
    ) -> Self {
        Self {
            data: data.into(),
            split,
            weights: weights.into(),
            model_config: None,
            out: out.into(),
            height: None,
            width: None,
            clip_frames: None,
            clip_stride: None,
            max_clips: None,
            corrupted: false,
            seed: 0,
            stats_clips: 64,
            batch_size: 1,
            workers: 2,
            grid_clip: 0,
            rerun: crate::viz::RerunSink::Off,
            backend: crate::device::BackendKind::Cpu,
        }
    }
}

/// The name of a split in files and on the command line.
pub fn split_name(split: Split) -> &'static str {
    match split {
        Split::Train => "train",
        Split::Validation => "validation",
        Split::Test => "test",
    }
}

/// Where a training run writes its config beside weights `w`: `<stem>.train.json`.
pub fn train_config_path_for(weights: &Path) -> PathBuf {
    weights.with_extension("train.json")
}

/// The weights shipped with the crate (the node's default model).
pub fn default_weights_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/scenefilter_default.bpk")
}

/// The JSON report of [`evaluate`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    #[serde(flatten)]
    pub model: Summary,
    pub split: String,
    pub data: PathBuf,
    pub weights: PathBuf,
    pub height: usize,
    pub width: usize,
    pub clip_frames: usize,
    pub corrupted: bool,
    pub backend: String,
    pub seconds: f64,
    pub depth_eval_range_m: [f64; 2],
    pub baseline_stats: BaselineStats,
    pub baselines: std::collections::BTreeMap<String, Summary>,
    /// Whether the model beats every baseline on each task (all of that task's headline
    /// metrics: mAcc, mIoU, pixel accuracy; AbsRel, RMSE, delta1; ATE, RPE t, RPE r).
    pub beats_baselines: std::collections::BTreeMap<String, bool>,
    /// The whole first sequence streamed through the network (the trajectory plot).
    pub sequence_trajectory: Option<SequenceTrajectory>,
}

/// A whole sequence's trajectory, predicted against ground truth.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SequenceTrajectory {
    pub sequence: String,
    pub frames: usize,
    pub ate_m: f64,
    pub rpe_trans_m: f64,
    pub rpe_rot_deg: f64,
    pub zero_motion_ate_m: f64,
}

fn better(model: Option<f64>, baseline: Option<f64>, higher_is_better: bool) -> bool {
    match (model, baseline) {
        (Some(m), Some(b)) => {
            if higher_is_better {
                m > b
            } else {
                m < b
            }
        }
        _ => false,
    }
}

/// Evaluates `options.weights` on a split; writes `report.json`, `per_class_iou.md`,
/// `trajectory.png` and `grid.png` into `options.out`.
pub fn evaluate(options: &EvalOptions, mut progress: impl FnMut(usize, usize)) -> Result<Report> {
    let started = Instant::now();
    if options.rerun != crate::viz::RerunSink::Off && !crate::viz::BUILT {
        // Refused before the evaluation, not after it.
        return Err(TrainError::Plot {
            path: PathBuf::from("--rerun"),
            reason: crate::viz::VizError::NotBuilt.to_string(),
        });
    }
    let device = options
        .backend
        .device()
        .map_err(crate::error::ModelError::from)?;
    if !options.weights.is_file() {
        return Err(io_error(
            &options.weights,
            std::io::Error::new(std::io::ErrorKind::NotFound, "weights file not found"),
        ));
    }
    let (model, _config) = match &options.model_config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
            let config: crate::net::SceneFilterConfig =
                serde_json::from_str(&text).map_err(|source| TrainError::Json {
                    path: path.clone(),
                    source,
                })?;
            let m = crate::weights::load_with_config(&config, &options.weights, &device)?;
            (m, config)
        }
        None => crate::weights::load(&options.weights, &device)?,
    };
    let model = model.valid();
    let trained = {
        let p = train_config_path_for(&options.weights);
        if p.is_file() {
            Some(crate::train::config::TrainConfig::load(&p)?)
        } else {
            None
        }
    };
    let height = options
        .height
        .or(trained.as_ref().map(|t| t.height))
        .unwrap_or(crate::data::carla::MODEL_HEIGHT);
    let width = options
        .width
        .or(trained.as_ref().map(|t| t.width))
        .unwrap_or(crate::data::carla::MODEL_WIDTH);
    let frames = options
        .clip_frames
        .or(trained.as_ref().map(|t| t.clip_frames))
        .unwrap_or(crate::data::carla::DEFAULT_CLIP_FRAMES);
    let stride = options
        .clip_stride
        .or(trained.as_ref().map(|t| t.clip_stride))
        .unwrap_or(20);
    let loss = trained
        .as_ref()
        .map(|t| t.loss.clone())
        .unwrap_or_else(LossConfig::new);
    let clip_config = crate::data::carla::ClipConfig {
        frames,
        stride,
        height,
        width,
        ..Default::default()
    };
    let mut dataset = ClipDataset::for_split(&options.data, options.split, clip_config.clone())?;
    if let Some(n) = options.max_clips {
        dataset.clips.truncate(n);
    }
    if dataset.is_empty() {
        return Err(TrainError::EmptySplit {
            root: options.data.clone(),
            split: split_name(options.split).into(),
            towns: options.split.towns().to_vec(),
            frames,
        });
    }
    std::fs::create_dir_all(&options.out).map_err(|e| io_error(&options.out, e))?;
    let dataset = Arc::new(dataset);
    let total = dataset.len();
    let transform = corruption_transform(options.corrupted, options.seed);
    let acc = run_model(
        &model,
        dataset.clone(),
        (0..total).collect(),
        &loss,
        transform.clone(),
        options.batch_size.max(1),
        options.workers,
        true,
        &device,
        |done| progress(done, total),
    )?;
    let summary = acc.finish();

    // Baselines: statistics from the training split where there is one.
    let train_set = ClipDataset::for_split(&options.data, Split::Train, clip_config.clone())
        .ok()
        .filter(|d| !d.is_empty());
    let stats = match &train_set {
        Some(t) => baseline_stats(t, options.stats_clips, "train")?,
        None => baseline_stats(&dataset, options.stats_clips, split_name(options.split))?,
    };
    let mut majority = MetricsAccumulator::new();
    let mut mean_depth = MetricsAccumulator::new();
    let mut zero_motion = MetricsAccumulator::new();
    for i in 0..total {
        let clip = dataset.get(i)?;
        let n = clip.class_ids.len();
        let constant = vec![stats.majority_class; n];
        majority.add_segmentation(&clip.class_ids, &constant);
        let valid = flow_valid_masks(&dataset, i)?;
        majority.add_temporal(
            &constant,
            &clip.flows,
            valid.as_deref(),
            clip.frames,
            clip.height,
            clip.width,
        );
        majority.clips += 1;
        mean_depth.add_depth(&clip.depth_m, &vec![stats.mean_depth_m; n]);
        mean_depth.clips += 1;
        zero_motion.add_trajectory(&clip.poses, &vec![[0.0; 6]; clip.frames]);
        zero_motion.clips += 1;
    }
    let mut baselines = std::collections::BTreeMap::new();
    let mut majority_summary = majority.finish();
    majority_summary.per_class.clear();
    baselines.insert("majority_class".to_string(), majority_summary);
    baselines.insert("mean_depth".to_string(), mean_depth.finish());
    baselines.insert("zero_motion".to_string(), zero_motion.finish());

    let mut beats = std::collections::BTreeMap::new();
    let m = &summary;
    let maj = &baselines["majority_class"];
    beats.insert(
        "segmentation".to_string(),
        better(m.macc, maj.macc, true)
            && better(m.miou, maj.miou, true)
            && better(m.pixel_acc, maj.pixel_acc, true),
    );
    let md = &baselines["mean_depth"];
    beats.insert(
        "depth".to_string(),
        better(m.depth_abs_rel, md.depth_abs_rel, false)
            && better(m.depth_rmse, md.depth_rmse, false)
            && better(m.delta1, md.delta1, true),
    );
    let zm = &baselines["zero_motion"];
    beats.insert(
        "pose".to_string(),
        better(m.ate_m, zm.ate_m, false)
            && better(m.rpe_trans_m, zm.rpe_trans_m, false)
            && better(m.rpe_rot_deg, zm.rpe_rot_deg, false),
    );

    // Pictures: a clip's grid and the first sequence's whole trajectory.
    let grid_index = options.grid_clip.min(total - 1);
    let mut grid_clip = dataset.get(grid_index)?;
    if let Some(t) = &transform {
        t(&mut grid_clip, grid_index);
    }
    let batch = make_batch(std::slice::from_ref(&grid_clip), &device)?;
    let out = model.forward_sequence(batch.frames, batch.flows)?;
    let pred = predictions(&out).remove(0);
    write_grid(&options.out.join("grid.png"), &grid_clip, &pred)?;
    let sequence_trajectory = sequence_trajectory(
        &model,
        &dataset,
        &options.out.join("trajectory.png"),
        &device,
        &transform,
        &options.rerun,
    )?;

    let report = Report {
        model: summary,
        split: split_name(options.split).into(),
        data: options.data.clone(),
        weights: options.weights.clone(),
        height,
        width,
        clip_frames: frames,
        corrupted: options.corrupted,
        backend: options.backend.describe(),
        seconds: started.elapsed().as_secs_f64(),
        depth_eval_range_m: [DEPTH_EVAL_MIN_M, DEPTH_EVAL_MAX_M],
        baseline_stats: stats,
        baselines,
        beats_baselines: beats,
        sequence_trajectory,
    };
    let report_path = options.out.join("report.json");
    let text = serde_json::to_string_pretty(&report).map_err(|source| TrainError::Json {
        path: report_path.clone(),
        source,
    })?;
    std::fs::write(&report_path, text).map_err(|e| io_error(&report_path, e))?;
    let table_path = options.out.join("per_class_iou.md");
    std::fs::write(&table_path, per_class_table(&report.model))
        .map_err(|e| io_error(&table_path, e))?;
    Ok(report)
}

/// The per-class IoU table as Markdown.
pub fn per_class_table(s: &Summary) -> String {
    let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{:.3}", v));
    let mut text = String::from(
        "| id | class | IoU | accuracy | truth pixels |\n| --- | --- | --- | --- | --- |\n",
    );
    for c in &s.per_class {
        text.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            c.id,
            c.name,
            f(c.iou),
            f(c.accuracy),
            c.truth_pixels
        ));
    }
    text.push_str(&format!(
        "| | **mean** | **{}** | **{}** | |\n",
        f(s.miou),
        f(s.macc)
    ));
    text
}

/// Streams the first sequence of `dataset` (all its frames) through the network and plots the
/// composed trajectory against the truth, top view (forward up, left to the left).
fn sequence_trajectory(
    model: &SceneFilter,
    dataset: &ClipDataset,
    path: &Path,
    device: &Device,
    transform: &Option<ClipTransform>,
    rerun: &crate::viz::RerunSink,
) -> Result<Option<SequenceTrajectory>> {
    let Some(seq) = dataset.sequences.first() else {
        return Ok(None);
    };
    let config = crate::data::carla::ClipConfig {
        frames: seq.num_frames,
        stride: seq.num_frames,
        ..dataset.config.clone()
    };
    let whole = ClipDataset {
        config,
        sequences: vec![seq.clone()],
        clips: vec![crate::data::carla::ClipRef {
            sequence: 0,
            start: 0,
        }],
    };
    let mut clip = whole.get(0)?;
    if let Some(t) = transform {
        t(&mut clip, 0);
    }
    let batch = make_batch(std::slice::from_ref(&clip), device)?;
    let out = model.forward_sequence(batch.frames, batch.flows)?;
    let pred = predictions(&out).remove(0);
    let estimated = compose_trajectory(&pred.motion);
    log_sequence(rerun, &clip, &pred, &estimated)?;
    let r = rpe(&estimated, &clip.poses);
    let zero = vec![nalgebra::Isometry3::identity(); clip.poses.len()];
    let top = |poses: &[nalgebra::Isometry3<f64>]| -> Vec<(f64, f64)> {
        // REP-103: x forward, y left. Top view with forward up and right to the right.
        poses
            .iter()
            .map(|p| (-p.translation.vector.y, p.translation.vector.x))
            .collect()
    };
    line_chart(
        path,
        &format!("{} trajectory, top view", seq.key),
        "right (m)",
        "forward (m)",
        &[
            Series {
                name: "ground truth".into(),
                color: TRAIN_COLOR,
                points: top(&clip.poses),
                dots: true,
            },
            Series {
                name: "predicted".into(),
                color: VALIDATION_COLOR,
                points: top(&estimated),
                dots: true,
            },
        ],
        (560, 560),
        true,
    )?;
    Ok(Some(SequenceTrajectory {
        sequence: seq.key.to_string(),
        frames: clip.frames,
        ate_m: ate(&estimated, &clip.poses),
        rpe_trans_m: r.translation_rmse,
        rpe_rot_deg: r.rotation_rmse.to_degrees(),
        zero_motion_ate_m: ate(&zero, &clip.poses),
    }))
}

/// Frames of the streamed sequence a second apart on `ros_time` at this rate (the dataset
/// has no clock; CARLA records at 10 Hz).
const LOG_FPS: f64 = 10.0;

/// One frame's metrics against its truth: mIoU, AbsRel and the position error (metres,
/// both trajectories anchored at the sequence's first frame).
pub fn frame_metrics(
    truth_ids: &[u8],
    pred_ids: &[u8],
    truth_depth: &[f32],
    pred_depth: &[f32],
    truth_pose: &nalgebra::Isometry3<f64>,
    pose: &nalgebra::Isometry3<f64>,
) -> [(&'static str, Option<f64>); 3] {
    let mut c = ConfusionMatrix::new(NUM_CLASSES);
    c.add(truth_ids, pred_ids, None);
    let mut d = DepthAccumulator::standard();
    d.add(truth_depth, pred_depth);
    let depth = d.finish();
    [
        ("miou", Some(c.mean_iou())),
        ("abs_rel", (depth.count > 0).then_some(depth.abs_rel)),
        (
            "position_error_m",
            Some((pose.translation.vector - truth_pose.translation.vector).norm()),
        ),
    ]
}

/// Logs a streamed clip to Rerun (nothing for [`crate::viz::RerunSink::Off`]).
fn log_sequence(
    sink: &crate::viz::RerunSink,
    clip: &Clip,
    pred: &ClipPrediction,
    estimated: &[nalgebra::Isometry3<f64>],
) -> Result<()> {
    use crate::viz::{FrameLog, Pinhole, Plane, Visualizer};
    let viz_err = |e: crate::viz::VizError| TrainError::Plot {
        path: PathBuf::from("--rerun"),
        reason: e.to_string(),
    };
    let Some(viz) = Visualizer::start(sink, "scenefilter_evaluate").map_err(viz_err)? else {
        return Ok(());
    };
    let (h, w) = (clip.height, clip.width);
    let n = h * w;
    let plane = |data| Plane {
        width: w as u32,
        height: h as u32,
        data,
    };
    let k = &clip.intrinsics;
    let camera = Pinhole {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        width: k.width as u32,
        height: k.height as u32,
    }
    .scaled_to(w as u32, h as u32);
    for (f, pose) in estimated.iter().enumerate().take(clip.frames) {
        let px = f * n..(f + 1) * n;
        let rgb: Vec<u8> = (0..n)
            .flat_map(|i| {
                (0..3).map(move |c| {
                    (clip.images[f * 3 * n + c * n + i].clamp(0.0, 1.0) * 255.0).round() as u8
                })
            })
            .collect();
        let metrics = frame_metrics(
            &clip.class_ids[px.clone()],
            &pred.class_ids[px.clone()],
            &clip.depth_m[px.clone()],
            &pred.depth_m[px.clone()],
            &clip.poses[f],
            pose,
        );
        viz.log_waiting(FrameLog {
            frame_index: f as u64,
            stamp_ns: (f as f64 / LOG_FPS * 1e9) as i64,
            rgb: Some(plane(rgb)),
            segmentation: Some(plane(pred.class_ids[px.clone()].to_vec())),
            depth_m: Some(Plane {
                width: w as u32,
                height: h as u32,
                data: pred.depth_m[px.clone()].to_vec(),
            }),
            ground_truth_segmentation: Some(plane(clip.class_ids[px.clone()].to_vec())),
            ground_truth_depth_m: Some(Plane {
                width: w as u32,
                height: h as u32,
                data: clip.depth_m[px].to_vec(),
            }),
            camera: Some(camera),
            pose: Some(*pose),
            ground_truth_pose: Some(clip.poses[f]),
            scalars: metrics
                .iter()
                .filter_map(|(k, v)| v.map(|v| (k.to_string(), v)))
                .collect(),
        });
    }
    let stats = viz.finish().map_err(viz_err)?;
    tracing::info!("rerun: {} frames of {} logged", stats.logged, clip.key);
    Ok(())
}

/// Depth as grey levels on a log scale shared by truth and prediction (near is bright).
fn depth_to_gray(depth: &[f32], lo: f32, hi: f32) -> Vec<u8> {
    let (l0, l1) = (lo.max(1e-3).ln(), hi.max(lo * 1.01).ln());
    depth
        .iter()
        .flat_map(|&d| {
            let t = ((d.clamp(lo, hi).ln() - l0) / (l1 - l0)).clamp(0.0, 1.0);
            let v = (255.0 * (1.0 - t)).round() as u8;
            [v, v, v]
        })
        .collect()
}

/// The picture grid: one row per frame; columns input, truth segmentation, predicted
/// segmentation, truth depth, predicted depth.
pub fn write_grid(path: &Path, clip: &Clip, pred: &ClipPrediction) -> Result<()> {
    let (t, h, w) = (clip.frames, clip.height, clip.width);
    let gap = 2;
    let cols = 5;
    let (gw, gh) = (cols * w + (cols - 1) * gap, t * h + (t - 1) * gap);
    let mut grid = image::RgbImage::from_pixel(gw as u32, gh as u32, image::Rgb([255, 255, 255]));
    let n = h * w;
    let (lo, hi) = (1.0f32, DEPTH_EVAL_MAX_M as f32);
    for f in 0..t {
        let rgb: Vec<u8> = (0..n)
            .flat_map(|i| {
                (0..3).map(move |c| {
                    (clip.images[f * 3 * n + c * n + i].clamp(0.0, 1.0) * 255.0).round() as u8
                })
            })
            .collect();
        let tiles = [
            rgb,
            colorize(&clip.class_ids[f * n..(f + 1) * n]),
            colorize(&pred.class_ids[f * n..(f + 1) * n]),
            depth_to_gray(&clip.depth_m[f * n..(f + 1) * n], lo, hi),
            depth_to_gray(&pred.depth_m[f * n..(f + 1) * n], lo, hi),
        ];
        for (c, tile) in tiles.iter().enumerate() {
            let (x0, y0) = (c * (w + gap), f * (h + gap));
            for y in 0..h {
                for x in 0..w {
                    let i = (y * w + x) * 3;
                    grid.put_pixel(
                        (x0 + x) as u32,
                        (y0 + y) as u32,
                        image::Rgb([tile[i], tile[i + 1], tile[i + 2]]),
                    );
                }
            }
        }
    }
    grid.save(path).map_err(|e| TrainError::Plot {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accumulated_metrics_equal_the_metrics_of_the_whole() {
        // Two "clips" of segmentation and depth added separately must give the metrics of
        // both at once.
        let t1 = [0u8, 1, 1, 2];
        let p1 = [0u8, 1, 2, 2];
        let t2 = [2u8, 2, 0, 0];
        let p2 = [2u8, 0, 0, 1];
        let mut acc = MetricsAccumulator::new();
        acc.add_segmentation(&t1, &p1);
        acc.add_segmentation(&t2, &p2);
        let mut whole = ConfusionMatrix::new(NUM_CLASSES);
        whole.add(&[t1, t2].concat(), &[p1, p2].concat(), None);
        let s = acc.finish();
        assert_eq!(s.miou, Some(whole.mean_iou()));
        assert_eq!(s.macc, Some(whole.mean_accuracy()));
        assert_eq!(s.pixel_acc, Some(5.0 / 8.0));
        let d1 = [1.0f32, 2.0, 500.0];
        let e1 = [1.5f32, 2.0, 1.0];
        let d2 = [4.0f32, 8.0];
        let e2 = [4.0f32, 4.0];
        acc.add_depth(&d1, &e1);
        acc.add_depth(&d2, &e2);
        let mut dw = DepthAccumulator::new(DEPTH_EVAL_MIN_M, DEPTH_EVAL_MAX_M);
        dw.add(&[&d1[..], &d2[..]].concat(), &[&e1[..], &e2[..]].concat());
        let w = dw.finish();
        let s = acc.finish();
        assert_eq!(w.count, 4, "500 m is outside the evaluation range");
        assert!((s.depth_abs_rel.unwrap() - w.abs_rel).abs() < 1e-12);
        assert!((s.depth_rmse.unwrap() - w.rmse).abs() < 1e-12);
        assert!((s.delta1.unwrap() - w.delta1).abs() < 1e-12);
        // Serialises (it lives in checkpoints) and reads back equal.
        let back: MetricsAccumulator =
            serde_json::from_str(&serde_json::to_string(&acc).unwrap()).unwrap();
        assert_eq!(back, acc);
    }

    #[test]
    fn zero_motion_against_a_straight_drive() {
        let truth: Vec<_> = (0..3)
            .map(|i| nalgebra::Isometry3::translation(i as f64, 0.0, 0.0))
            .collect();
        let mut acc = MetricsAccumulator::new();
        acc.add_trajectory(&truth, &[[0.0; 6]; 3]);
        let s = acc.finish();
        // Positions 0, 1, 2 against 0: RMSE sqrt(5/3); every step misses 1 m.
        assert!((s.ate_m.unwrap() - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((s.rpe_trans_m.unwrap() - 1.0).abs() < 1e-12);
        let mut exact = MetricsAccumulator::new();
        exact.add_trajectory(
            &truth,
            &[
                [0.0; 6],
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ],
        );
        assert!(exact.finish().ate_m.unwrap() < 1e-12);
    }

    #[test]
    fn temporal_consistency_follows_the_flow_back() {
        // 1x4 frames: labels shift one pixel right between frames, and the flow says so.
        let labels = [0u8, 1, 2, 3, 9, 0, 1, 2];
        let mut flows = vec![0.0f32; 2 * 2 * 4];
        for x in 0..4 {
            flows[2 * 4 + x] = 1.0; // frame 1: u = +1
        }
        let mut acc = MetricsAccumulator::new();
        acc.add_temporal(&labels, &flows, None, 2, 1, 4);
        // Pixel 0 of frame 1 points outside; pixels 1..3 find their labels: 3 of 3.
        assert_eq!(acc.finish().temporal_consistency, Some(1.0));
    }
}
