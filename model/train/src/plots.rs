//! PNG figures with plotters (bitmap backend drawn into a buffer, saved with `image`): the
//! training curves of a run, regenerated from `metrics.csv` after every epoch, and the line
//! charts `eval` draws (trajectories). Text uses DejaVu Sans Mono, shipped in `model/assets`
//! (Bitstream Vera licence, see `DejaVuSansMono.LICENSE`), so no system font is needed.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::{Result, TrainError};
use crate::log::{MetricsRow, StepRow, SPLIT_TRAIN, SPLIT_VALIDATION};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The font is compiled in and known to parse; a failure would only lose the text.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One line of a chart.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Line colour.
    pub color: RGBColor,
    /// Points (x, y); non-finite points are left out.
    pub points: Vec<(f64, f64)>,
    /// Also mark each point with a dot.
    pub dots: bool,
}

/// Colours of train and validation curves and of extra lines.
pub const TRAIN_COLOR: RGBColor = RGBColor(31, 119, 180);
pub const VALIDATION_COLOR: RGBColor = RGBColor(214, 39, 40);
pub const EXTRA_COLORS: [RGBColor; 4] = [
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn plot_error(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Plot {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn range(values: impl Iterator<Item = f64>, pad_frac: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let d = lo.abs().max(1.0) * 0.05;
        return (lo - d, hi + d);
    }
    let pad = (hi - lo) * pad_frac;
    (lo - pad, hi + pad)
}

/// Draws `series` as a line chart of `size` pixels into the PNG `path`. With `equal_axes`
/// both axes get the same scale (top-view trajectories).
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    size: (u32, u32),
    equal_axes: bool,
) -> Result<()> {
    register_font();
    let (w, h) = size;
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
        let points = || series.iter().flat_map(|s| s.points.iter().copied());
        let (mut x0, mut x1) = range(points().map(|p| p.0), 0.03);
        let (mut y0, mut y1) = range(points().map(|p| p.1), 0.08);
        if equal_axes {
            // Same metres per pixel on both axes: widen the narrower range.
            let plot_w = f64::from(w) - 80.0;
            let plot_h = f64::from(h) - 90.0;
            let per_px = ((x1 - x0) / plot_w).max((y1 - y0) / plot_h);
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            x0 = cx - per_px * plot_w / 2.0;
            x1 = cx + per_px * plot_w / 2.0;
            y0 = cy - per_px * plot_h / 2.0;
            y1 = cy + per_px * plot_h / 2.0;
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_error(path, e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| plot_error(path, e))?;
        for s in series {
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            let color = s.color;
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(|e| plot_error(path, e))?
                .label(s.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
            if s.dots {
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                    .map_err(|e| plot_error(path, e))?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(|e| plot_error(path, e))?;
        root.present().map_err(|e| plot_error(path, e))?;
    }
    let image = image::RgbImage::from_raw(w, h, buffer)
        .ok_or_else(|| plot_error(path, "buffer does not match the picture size"))?;
    image.save(path).map_err(|e| plot_error(path, e))
}

/// The figures of a run drawn from its metrics rows, as `(file name, title, y label,
/// columns)`: the segmentation, depth, pose and total loss curves, train against
/// validation, and mAcc/mIoU, plus depth and trajectory errors.
const FIGURES: [(&str, &str, &str, &[&str]); 7] = [
    (
        "loss_segmentation.png",
        "Segmentation loss (cross-entropy)",
        "loss",
        &["loss_segmentation"],
    ),
    (
        "loss_depth.png",
        "Depth loss (log-depth L1)",
        "loss",
        &["loss_depth"],
    ),
    (
        "loss_pose.png",
        "Pose loss (relative motion MSE)",
        "loss",
        &["loss_pose"],
    ),
    (
        "loss_total.png",
        "Total loss (weighted sum)",
        "loss",
        &["loss_total"],
    ),
    (
        "macc_miou.png",
        "Segmentation: mAcc and mIoU",
        "fraction",
        &["macc", "miou"],
    ),
    (
        "depth_metrics.png",
        "Depth: AbsRel and delta<1.25",
        "value",
        &["depth_abs_rel", "delta1"],
    ),
    (
        "pose_metrics.png",
        "Trajectory: ATE and RPE (translation)",
        "metres",
        &["ate_m", "rpe_trans_m"],
    ),
];

/// Draws every figure of a run from `rows` into `dir`; returns the files written.
pub fn draw_run_plots(rows: &[MetricsRow], dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| crate::error::io_error(dir, e))?;
    let mut written = Vec::new();
    for (file, title, y_label, columns) in FIGURES {
        let mut series = Vec::new();
        for (ci, column) in columns.iter().enumerate() {
            for (split, base_color) in [
                (SPLIT_TRAIN, TRAIN_COLOR),
                (SPLIT_VALIDATION, VALIDATION_COLOR),
            ] {
                let color = if ci == 0 {
                    base_color
                } else {
                    EXTRA_COLORS[(ci - 1) * 2 + usize::from(split == SPLIT_VALIDATION)]
                };
                let points: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| r.split == split)
                    .filter_map(|r| r.value(column).map(|v| ((r.epoch + 1) as f64, v)))
                    .collect();
                if !points.is_empty() {
                    let name = if columns.len() > 1 {
                        format!("{column} ({split})")
                    } else {
                        split.to_string()
                    };
                    series.push(Series {
                        name,
                        color,
                        points,
                        dots: true,
                    });
                }
            }
        }
        let path = dir.join(file);
        line_chart(&path, title, "epoch", y_label, &series, (640, 400), false)?;
        written.push(path);
    }
    Ok(written)
}

/// Reads one loss of a step.
type LossOf = fn(&StepRow) -> f32;

/// Steps averaged in each point of [`draw_step_plot`].
pub const STEP_PLOT_WINDOW: usize = 50;

/// The training losses of every step against the training hours before it, each point the
/// mean of [`STEP_PLOT_WINDOW`] consecutive steps: the curve of a run whose epochs are too
/// long to draw one point each.
pub fn draw_step_plot(steps: &[StepRow], path: &Path) -> Result<()> {
    let mut hours = 0.0;
    let elapsed: Vec<f64> = steps
        .iter()
        .map(|r| {
            hours += r.seconds / 3600.0;
            hours
        })
        .collect();
    let losses: [(&str, LossOf); 4] = [
        ("total", |r| r.losses.total),
        ("segmentation", |r| r.losses.segmentation),
        ("depth", |r| r.losses.depth),
        ("pose", |r| r.losses.pose),
    ];
    let colors = [
        TRAIN_COLOR,
        EXTRA_COLORS[0],
        EXTRA_COLORS[1],
        EXTRA_COLORS[2],
    ];
    let series: Vec<Series> = losses
        .iter()
        .zip(colors)
        .map(|((name, loss), color)| Series {
            name: (*name).into(),
            color,
            points: steps
                .chunks(STEP_PLOT_WINDOW)
                .zip(elapsed.chunks(STEP_PLOT_WINDOW))
                .map(|(rows, t)| {
                    let mean =
                        rows.iter().map(|r| f64::from(loss(r))).sum::<f64>() / rows.len() as f64;
                    (t[t.len() - 1], mean)
                })
                .collect(),
            dots: false,
        })
        .collect();
    let title = format!("Training losses, mean of {STEP_PLOT_WINDOW} steps");
    line_chart(
        path,
        &title,
        "training hours",
        "loss",
        &series,
        (720, 420),
        false,
    )
}

/// The metrics of `rows` (`evaluations.csv`: one row per evaluation of a checkpoint, `split`
/// naming the test set) against the training hours of the checkpoint: mIoU, pixel accuracy
/// and depth AbsRel, one line per test set and metric.
pub fn draw_evaluation_plot(rows: &[MetricsRow], path: &Path) -> Result<()> {
    let mut sets: Vec<&str> = rows.iter().map(|r| r.split.as_str()).collect();
    sets.sort_unstable();
    sets.dedup();
    let palette = [
        TRAIN_COLOR,
        VALIDATION_COLOR,
        EXTRA_COLORS[0],
        EXTRA_COLORS[1],
    ];
    let mut series = Vec::new();
    for (si, set) in sets.iter().enumerate() {
        for (mi, metric) in ["miou", "pixel_acc", "depth_abs_rel"].iter().enumerate() {
            let mut points: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.split == *set)
                .filter_map(|r| r.value(metric).map(|v| (r.seconds / 3600.0, v)))
                .collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            if points.is_empty() {
                continue;
            }
            let base = palette[si % palette.len()];
            // One hue per test set, darker for each further metric.
            let shade = |c: u8| (f64::from(c) * (1.0 - 0.3 * mi as f64)) as u8;
            series.push(Series {
                name: format!("{metric} ({set})"),
                color: RGBColor(shade(base.0), shade(base.1), shade(base.2)),
                points,
                dots: true,
            });
        }
    }
    line_chart(
        path,
        "Test sets: mIoU, pixel accuracy, AbsRel",
        "training hours",
        "value",
        &series,
        (720, 420),
        false,
    )
}
