//! The evaluation's pictures: the grid of a clip's frames (input, ground-truth and predicted
//! segmentation, ground-truth and predicted depth) and the top-view trajectory plot.

use std::path::Path;

use nalgebra::Isometry3;

use super::accumulator::DEPTH_EVAL_MAX_M;
use crate::batch::ClipPrediction;
use crate::error::{Result, TrainError};
use crate::plots::{line_chart, Series, TRAIN_COLOR, VALIDATION_COLOR};
use scenefilter_data::carla::Clip;
use scenefilter_data::palette::colorize;

/// A trajectory against the truth, top view (forward up, left to the left), as a PNG.
pub fn write_trajectory_plot(
    path: &Path,
    title: &str,
    truth: &[Isometry3<f64>],
    estimated: &[Isometry3<f64>],
) -> Result<()> {
    let top = |poses: &[Isometry3<f64>]| -> Vec<(f64, f64)> {
        // REP-103: x forward, y left. Top view with forward up and right to the right.
        poses
            .iter()
            .map(|p| (-p.translation.vector.y, p.translation.vector.x))
            .collect()
    };
    line_chart(
        path,
        title,
        "right (m)",
        "forward (m)",
        &[
            Series {
                name: "ground truth".into(),
                color: TRAIN_COLOR,
                points: top(truth),
                dots: true,
            },
            Series {
                name: "predicted".into(),
                color: VALIDATION_COLOR,
                points: top(estimated),
                dots: true,
            },
        ],
        (560, 560),
        true,
    )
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
