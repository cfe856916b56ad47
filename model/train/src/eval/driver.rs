//! The evaluation driver: [`evaluate`] runs trained weights over a split and writes the JSON
//! report (the model's metrics, the baselines', whether it beats them), the per-class table,
//! the picture grid and the trajectory plot.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::accumulator::{per_class_table, Summary, DEPTH_EVAL_MAX_M, DEPTH_EVAL_MIN_M};
use super::baselines::{baseline_stats, baseline_summaries, beats_baselines, BaselineStats};
use super::clips::{corruption_transform, run_model};
use super::pictures::{write_grid, write_trajectory_plot};
use super::rerun::log_sequence;
use crate::batch::{make_batch, predictions};
use crate::error::{io_error, Result, TrainError};
use crate::flow_source::{with_estimated_flow, FlowSource};
use scenefilter_data::carla::{ClipDataset, Split};
use scenefilter_data::loader::ClipTransform;
use scenefilter_data::metrics::{ate, rpe};
use scenefilter_data::pose::compose_trajectory;
use scenefilter_net::loss::LossConfig;
use scenefilter_net::SceneFilter;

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
    pub rerun: scenefilter_viz::RerunSink,
    /// The compute backend the network runs on (burn's forward; the CPU by default).
    pub backend: scenefilter_net::device::BackendKind,
    /// The flow the network sees: the dataset's, or estimated from the frames.
    pub flow_source: FlowSource,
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
            rerun: scenefilter_viz::RerunSink::Off,
            backend: scenefilter_net::device::BackendKind::Cpu,
            flow_source: FlowSource::Dataset,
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
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/scenefilter_default.bpk")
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
    /// The flow the network saw.
    #[serde(default)]
    pub flow_source: FlowSource,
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

/// Evaluates `options.weights` on a split; writes `report.json`, `per_class_iou.md`,
/// `trajectory.png` and `grid.png` into `options.out`.
pub fn evaluate(options: &EvalOptions, mut progress: impl FnMut(usize, usize)) -> Result<Report> {
    let started = Instant::now();
    if options.rerun != scenefilter_viz::RerunSink::Off && !scenefilter_viz::BUILT {
        // Refused before the evaluation, not after it.
        return Err(TrainError::Plot {
            path: PathBuf::from("--rerun"),
            reason: scenefilter_viz::VizError::NotBuilt.to_string(),
        });
    }
    let device = options
        .backend
        .device()
        .map_err(scenefilter_net::error::ModelError::from)?;
    if !options.weights.is_file() {
        return Err(io_error(
            &options.weights,
            std::io::Error::new(std::io::ErrorKind::NotFound, "weights file not found"),
        ));
    }
    let (model, _config) = match &options.model_config {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| io_error(path, e))?;
            let config: scenefilter_net::SceneFilterConfig =
                serde_json::from_str(&text).map_err(|source| TrainError::Json {
                    path: path.clone(),
                    source,
                })?;
            let m = scenefilter_net::weights::load_with_config(&config, &options.weights, &device)?;
            (m, config)
        }
        None => scenefilter_net::weights::load(&options.weights, &device)?,
    };
    let model = model.valid();
    let trained = {
        let p = train_config_path_for(&options.weights);
        if p.is_file() {
            Some(crate::config::TrainConfig::load(&p)?)
        } else {
            None
        }
    };
    let height = options
        .height
        .or(trained.as_ref().map(|t| t.height))
        .unwrap_or(scenefilter_data::carla::MODEL_HEIGHT);
    let width = options
        .width
        .or(trained.as_ref().map(|t| t.width))
        .unwrap_or(scenefilter_data::carla::MODEL_WIDTH);
    let frames = options
        .clip_frames
        .or(trained.as_ref().map(|t| t.clip_frames))
        .unwrap_or(scenefilter_data::carla::DEFAULT_CLIP_FRAMES);
    let stride = options
        .clip_stride
        .or(trained.as_ref().map(|t| t.clip_stride))
        .unwrap_or(20);
    let loss = trained
        .as_ref()
        .map(|t| t.loss.clone())
        .unwrap_or_else(LossConfig::new);
    let clip_config = scenefilter_data::carla::ClipConfig {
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
    let internal_fraction = match options.flow_source {
        FlowSource::Dataset => 0.0,
        FlowSource::Internal => 1.0,
    };
    let transform = with_estimated_flow(
        corruption_transform(options.corrupted, options.seed),
        internal_fraction,
        options.seed,
    );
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
    let baselines = baseline_summaries(&dataset, &stats)?;
    let beats = beats_baselines(&summary, &baselines);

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
        flow_source: options.flow_source,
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

/// Streams the first sequence of `dataset` (all its frames) through the network and plots the
/// composed trajectory against the truth, top view (forward up, left to the left).
fn sequence_trajectory(
    model: &SceneFilter,
    dataset: &ClipDataset,
    path: &Path,
    device: &Device,
    transform: &Option<ClipTransform>,
    rerun: &scenefilter_viz::RerunSink,
) -> Result<Option<SequenceTrajectory>> {
    let Some(seq) = dataset.sequences.first() else {
        return Ok(None);
    };
    let config = scenefilter_data::carla::ClipConfig {
        frames: seq.num_frames,
        stride: seq.num_frames,
        ..dataset.config.clone()
    };
    let whole = ClipDataset {
        config,
        sequences: vec![seq.clone()],
        clips: vec![scenefilter_data::carla::ClipRef {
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
    write_trajectory_plot(
        path,
        &format!("{} trajectory, top view", seq.key),
        &clip.poses,
        &estimated,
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
