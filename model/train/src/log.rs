//! The run's tables: `metrics.csv`, one row per epoch and split (every loss, pixel accuracy,
//! mAcc, mIoU, depth and trajectory metrics), and `steps.csv`, one row per optimiser step
//! (the training losses, the curve `--resume` must continue exactly). Empty cells are values
//! that were not measured. Both are rewritten whole (through a temporary file), so a crash
//! never leaves half a table.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{io_error, Result, TrainError};
use crate::eval::accumulator::Summary;
use scenefilter_net::loss::LossValues;

/// Split names in the tables.
pub const SPLIT_TRAIN: &str = "train";
pub const SPLIT_VALIDATION: &str = "validation";

/// The columns of `metrics.csv` after `epoch,split,steps,clips,seconds`.
pub const METRIC_COLUMNS: [&str; 14] = [
    "loss_total",
    "loss_segmentation",
    "loss_depth",
    "loss_pose",
    "pixel_acc",
    "macc",
    "miou",
    "depth_abs_rel",
    "depth_rmse",
    "delta1",
    "ate_m",
    "rpe_trans_m",
    "rpe_rot_deg",
    "temporal_consistency",
];

/// One row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricsRow {
    /// 0-based epoch.
    pub epoch: usize,
    /// `train` or `validation`.
    pub split: String,
    /// Optimiser steps done when the row was written.
    pub steps: u64,
    /// Clips the row's figures come from.
    pub clips: usize,
    /// Wall time of the epoch (train) or of the validation pass, seconds.
    pub seconds: f64,
    /// Values in [`METRIC_COLUMNS`] order.
    pub values: Vec<Option<f64>>,
}

impl MetricsRow {
    /// A row from a summary of the metrics.
    pub fn from_summary(epoch: usize, split: &str, steps: u64, seconds: f64, s: &Summary) -> Self {
        let values = METRIC_COLUMNS
            .iter()
            .map(|c| s.value(c))
            .collect::<Vec<_>>();
        Self {
            epoch,
            split: split.into(),
            steps,
            clips: s.clips,
            seconds,
            values,
        }
    }

    /// The value of `column`, if measured.
    pub fn value(&self, column: &str) -> Option<f64> {
        let i = METRIC_COLUMNS.iter().position(|c| *c == column)?;
        self.values.get(i).copied().flatten()
    }
}

fn cell(v: Option<f64>) -> String {
    v.map_or_else(String::new, |v| format!("{v:.6}"))
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, text).map_err(|e| io_error(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_error(path, e))
}

/// The evaluations of a run's checkpoints on test sets (`evaluate --log`), beside
/// `metrics.csv` and in its format: `split` names the test set, `epoch`, `steps` and
/// `seconds` are the checkpoint's (its training epoch, steps and seconds).
pub const EVALUATIONS_FILE: &str = "evaluations.csv";

/// Adds `row` to the table at `path` (created if missing), rewritten atomically.
pub fn append_metrics(path: &Path, row: MetricsRow) -> Result<()> {
    let mut rows = read_metrics(path)?;
    rows.push(row);
    write_metrics(path, &rows)
}

/// Writes `rows` as `metrics.csv` at `path`.
pub fn write_metrics(path: &Path, rows: &[MetricsRow]) -> Result<()> {
    let mut text = String::from("epoch,split,steps,clips,seconds");
    for c in METRIC_COLUMNS {
        text.push(',');
        text.push_str(c);
    }
    text.push('\n');
    for r in rows {
        let _ = write!(
            text,
            "{},{},{},{},{:.3}",
            r.epoch, r.split, r.steps, r.clips, r.seconds
        );
        for v in &r.values {
            text.push(',');
            text.push_str(&cell(*v));
        }
        text.push('\n');
    }
    write_atomic(path, &text)
}

fn parse_error(path: &Path, line: usize, what: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: format!("line {line}: {what}"),
    }
}

/// Reads a `metrics.csv` written by [`write_metrics`] (a missing file is an empty table).
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_error(path, e)),
    };
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != 5 + METRIC_COLUMNS.len() {
            return Err(parse_error(path, i + 1, "wrong number of columns"));
        }
        let num = |s: &str| -> Result<Option<f64>> {
            if s.is_empty() {
                Ok(None)
            } else {
                s.parse::<f64>()
                    .map(Some)
                    .map_err(|e| parse_error(path, i + 1, e))
            }
        };
        rows.push(MetricsRow {
            epoch: cells[0].parse().map_err(|e| parse_error(path, i + 1, e))?,
            split: cells[1].to_string(),
            steps: cells[2].parse().map_err(|e| parse_error(path, i + 1, e))?,
            clips: cells[3].parse().map_err(|e| parse_error(path, i + 1, e))?,
            seconds: num(cells[4])?.unwrap_or(0.0),
            values: cells[5..]
                .iter()
                .map(|c| num(c))
                .collect::<Result<Vec<_>>>()?,
        });
    }
    Ok(rows)
}

/// One row of `steps.csv`: the training losses of one optimiser step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRow {
    /// 1-based global step.
    pub step: u64,
    /// 0-based epoch.
    pub epoch: usize,
    /// The step's losses.
    pub losses: LossValues,
    /// Clips in the step.
    pub clips: usize,
    /// Wall time of the step (loading wait, forward, backward, update), seconds.
    pub seconds: f64,
}

/// Writes `rows` as `steps.csv`.
pub fn write_steps(path: &Path, rows: &[StepRow]) -> Result<()> {
    let mut text = String::from(
        "step,epoch,loss_total,loss_segmentation,loss_depth,loss_pose,clips,seconds\n",
    );
    for r in rows {
        let l = r.losses;
        let _ = writeln!(
            text,
            "{},{},{:.8},{:.8},{:.8},{:.8},{},{:.4}",
            r.step, r.epoch, l.total, l.segmentation, l.depth, l.pose, r.clips, r.seconds
        );
    }
    write_atomic(path, &text)
}

/// Reads a `steps.csv` written by [`write_steps`] (a missing file is an empty table).
pub fn read_steps(path: &Path) -> Result<Vec<StepRow>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_error(path, e)),
    };
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let c: Vec<&str> = line.split(',').collect();
        if c.len() != 8 {
            return Err(parse_error(path, i + 1, "wrong number of columns"));
        }
        let f = |s: &str| s.parse::<f32>().map_err(|e| parse_error(path, i + 1, e));
        rows.push(StepRow {
            step: c[0].parse().map_err(|e| parse_error(path, i + 1, e))?,
            epoch: c[1].parse().map_err(|e| parse_error(path, i + 1, e))?,
            losses: LossValues {
                total: f(c[2])?,
                segmentation: f(c[3])?,
                depth: f(c[4])?,
                pose: f(c[5])?,
            },
            clips: c[6].parse().map_err(|e| parse_error(path, i + 1, e))?,
            seconds: c[7].parse().map_err(|e| parse_error(path, i + 1, e))?,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut values = vec![None; METRIC_COLUMNS.len()];
        values[0] = Some(1.5);
        values[5] = Some(0.25);
        let rows = vec![MetricsRow {
            epoch: 2,
            split: SPLIT_VALIDATION.into(),
            steps: 30,
            clips: 4,
            seconds: 1.25,
            values,
        }];
        let p = dir.path().join("metrics.csv");
        write_metrics(&p, &rows).unwrap();
        let back = read_metrics(&p).unwrap();
        assert_eq!(back, rows);
        assert_eq!(back[0].value("macc"), Some(0.25));
        assert_eq!(back[0].value("miou"), None);
        let steps = vec![StepRow {
            step: 1,
            epoch: 0,
            losses: LossValues {
                total: 3.5,
                segmentation: 2.0,
                depth: 1.0,
                pose: 0.5,
            },
            clips: 1,
            seconds: 0.5,
        }];
        let p = dir.path().join("steps.csv");
        write_steps(&p, &steps).unwrap();
        assert_eq!(read_steps(&p).unwrap(), steps);
        assert!(read_steps(&dir.path().join("none.csv")).unwrap().is_empty());
    }
}
