//! Evaluation of a trained network on a split: every metric the project reports (pixel
//! accuracy, mAcc, per-class and mean IoU; depth AbsRel, SqRel, RMSE, RMSE(log), delta<1.25^k;
//! ATE and RPE of the composed trajectory; temporal consistency of segmentation), the same
//! metrics for trivial baselines (majority class, mean depth, zero motion), a JSON report, a
//! top-view trajectory plot and a PNG grid (input, ground-truth and predicted segmentation,
//! ground-truth and predicted depth) of a clip's frames.
//!
//! The metric functions are `scenefilter_data::metrics`'; this module accumulates them over
//! clips in a form that can be saved inside a training checkpoint ([`MetricsAccumulator`]), so
//! a resumed epoch reports exactly what an uninterrupted one would.
//!
//! - [`accumulator`]: [`MetricsAccumulator`], [`Summary`], the per-class table;
//! - [`clips`]: the network run over a dataset's clips ([`run_model`]);
//! - [`baselines`]: the trivial baselines and whether the model beats them;
//! - [`pictures`]: the picture grid and the trajectory plot;
//! - [`rerun`]: the streamed sequence logged to Rerun;
//! - [`driver`]: [`evaluate`], its options and report.

pub mod accumulator;
pub mod baselines;
pub mod clips;
pub mod driver;
pub mod pictures;
pub mod rerun;

pub use accumulator::{
    frame_metrics, per_class_table, ClassScore, MetricsAccumulator, Summary, DEPTH_EVAL_MAX_M,
    DEPTH_EVAL_MIN_M,
};
pub use baselines::{baseline_stats, BaselineStats};
pub use clips::{corruption_transform, flow_valid_masks, run_model};
pub use driver::{
    default_weights_path, evaluate, split_name, train_config_path_for, EvalOptions, Report,
    SequenceTrajectory,
};
pub use pictures::write_grid;
