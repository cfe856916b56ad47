//! Pictures of sequences for a human: the flow colour wheel, a contact sheet of a sequence
//! and a grid of several sequences.

use image::{Rgb, RgbImage};

use super::color::hsv;
use super::frame::to_u8;
use crate::carla::{self, DEPTH_FAR_PLANE_M};

/// Colour of a flow vector on the usual colour wheel (hue = direction, saturation =
/// magnitude relative to `max_mag`).
pub fn flow_color(u: f32, v: f32, max_mag: f32) -> [u8; 3] {
    let mag = (u * u + v * v).sqrt() / max_mag.max(1e-6);
    hsv(v.atan2(u).to_degrees(), mag.min(1.0), 1.0).map(to_u8)
}

/// The colour scale of a flow picture: the 98th percentile of `mags`, at least 1 px, so a
/// few huge vectors near the camera do not wash out the rest.
fn flow_scale(mut mags: Vec<f32>) -> f32 {
    let k = mags.len() * 98 / 100;
    if k >= mags.len() {
        return 1.0;
    }
    mags.select_nth_unstable_by(k, f32::total_cmp).1.max(1.0)
}

/// Planar flow (`u` then `v` planes, pixels) as interleaved RGB on the colour wheel of
/// [`flow_color`], scaled to its own 98th-percentile magnitude.
pub fn flow_rgb(u: &[f32], v: &[f32]) -> Vec<u8> {
    let max = flow_scale(u.iter().zip(v).map(|(a, b)| a.hypot(*b)).collect());
    u.iter()
        .zip(v)
        .flat_map(|(&a, &b)| flow_color(a, b, max))
        .collect()
}

/// A contact sheet of a sequence read by [`carla::read_sequence`]: one row per frame
/// (at most `max_frames`), columns RGB | segmentation (CARLA palette) | depth (log scale,
/// near bright) | flow (colour wheel), each tile `tile_width` wide.
pub fn contact_sheet(seq: &carla::Sequence, max_frames: usize, tile_width: usize) -> RgbImage {
    let (h, w) = seq.size();
    let tw = tile_width.max(8);
    let th = (h * tw / w).max(1);
    let rows = seq.frames.len().min(max_frames.max(1));
    let gap = 2;
    let mut sheet = RgbImage::from_pixel(
        (4 * tw + 3 * gap) as u32,
        (rows * th + (rows.saturating_sub(1)) * gap) as u32,
        Rgb([255, 255, 255]),
    );
    let max_flow = flow_scale(
        seq.frames
            .iter()
            .flat_map(|f| {
                let n = f.flow.width * f.flow.height;
                (0..n)
                    .step_by(7)
                    .map(move |i| f.flow.data[i].hypot(f.flow.data[n + i]))
            })
            .collect(),
    );
    for (r, f) in seq.frames.iter().take(rows).enumerate() {
        for y in 0..th {
            for x in 0..tw {
                let (sx, sy) = (x * w / tw, y * h / th);
                let i = sy * w + sx;
                let d = f.depth.data[i].max(0.1);
                let dv = 1.0 - (d.ln() - 0.1f32.ln()) / (DEPTH_FAR_PLANE_M.ln() - 0.1f32.ln());
                let tiles = [
                    f.rgb.get_pixel(sx as u32, sy as u32).0,
                    crate::palette::class_color(f.class_ids.as_raw()[i]),
                    [to_u8(dv); 3],
                    flow_color(f.flow.u(sy, sx), f.flow.v(sy, sx), max_flow),
                ];
                for (c, px) in tiles.iter().enumerate() {
                    sheet.put_pixel(
                        (c * (tw + gap) + x) as u32,
                        (r * (th + gap) + y) as u32,
                        Rgb(*px),
                    );
                }
            }
        }
    }
    sheet
}

/// A picture grid of sequences: one row each, RGB | segmentation (CARLA palette) of the
/// middle frame, tiles `tile_width` wide.
pub fn sequence_grid(seqs: &[carla::Sequence], tile_width: usize) -> RgbImage {
    let tw = tile_width.max(8);
    let th = seqs
        .first()
        .map(|s| {
            let (h, w) = s.size();
            (h * tw / w).max(1)
        })
        .unwrap_or(1);
    let gap = 2;
    let rows = seqs.len().max(1);
    let mut sheet = RgbImage::from_pixel(
        (2 * tw + gap) as u32,
        (rows * th + (rows - 1) * gap) as u32,
        Rgb([255, 255, 255]),
    );
    for (r, seq) in seqs.iter().enumerate() {
        let Some(f) = seq.frames.get(seq.frames.len() / 2) else {
            continue;
        };
        let (h, w) = seq.size();
        for y in 0..th {
            for x in 0..tw {
                let (sx, sy) = (x * w / tw, (y * h / th).min(h - 1));
                let id = f.class_ids.as_raw()[sy * w + sx];
                let tiles = [
                    f.rgb.get_pixel(sx as u32, sy as u32).0,
                    crate::palette::class_color(id),
                ];
                for (c, px) in tiles.iter().enumerate() {
                    sheet.put_pixel(
                        (c * (tw + gap) + x) as u32,
                        (r * (th + gap) + y) as u32,
                        Rgb(*px),
                    );
                }
            }
        }
    }
    sheet
}
