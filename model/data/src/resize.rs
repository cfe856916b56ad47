//! Resizing of planar images to the model's input size: bilinear for colour and flow
//! (pixel centres aligned as PyTorch's `align_corners=False`, no antialiasing, as the PyTorch
//! original's `F.interpolate` does, see `model/NETWORK.md`), nearest for class ids, and a
//! depth-aware filter for depth.

use crate::{DepthMap, FlowField};

/// Source coordinate taps for one output axis: (index0, index1, weight of index1).
fn bilinear_taps(src: usize, dst: usize) -> Vec<(usize, usize, f32)> {
    let scale = src as f32 / dst as f32;
    (0..dst)
        .map(|d| {
            let s = ((d as f32 + 0.5) * scale - 0.5).max(0.0);
            let i0 = (s.floor() as usize).min(src - 1);
            let i1 = (i0 + 1).min(src - 1);
            (i0, i1, s - i0 as f32)
        })
        .collect()
}

/// Nearest source index per output index, as PyTorch's `mode="nearest"` (floor(d * scale)).
fn nearest_taps(src: usize, dst: usize) -> Vec<usize> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|d| ((d as f64 * scale).floor() as usize).min(src - 1))
        .collect()
}

/// Bilinear resize of one row-major plane.
pub fn bilinear(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(dw * dh);
    bilinear_into(
        &mut out,
        (sw, sh),
        (dw, dh),
        |y| &src[y * sw..(y + 1) * sw],
        |r, x| r[x],
    );
    out
}

/// Appends the `dw` x `dh` bilinear resize of a `sw` x `sh` image to `out`: `row(y)` is
/// where row `y` starts, `at(row, x)` the value of column `x` in it. The same size is a
/// plain copy of the values.
fn bilinear_into<'a, R: ?Sized + 'a>(
    out: &mut Vec<f32>,
    (sw, sh): (usize, usize),
    (dw, dh): (usize, usize),
    row: impl Fn(usize) -> &'a R,
    at: impl Fn(&R, usize) -> f32,
) {
    if sw == dw && sh == dh {
        for y in 0..sh {
            let r = row(y);
            out.extend((0..sw).map(|x| at(r, x)));
        }
        return;
    }
    let xs = bilinear_taps(sw, dw);
    for (y0, y1, wy) in bilinear_taps(sh, dh) {
        let (r0, r1) = (row(y0), row(y1));
        for &(x0, x1, wx) in &xs {
            let top = at(r0, x0) + (at(r0, x1) - at(r0, x0)) * wx;
            let bottom = at(r1, x0) + (at(r1, x1) - at(r1, x0)) * wx;
            out.push(top + (bottom - top) * wy);
        }
    }
}

/// Nearest-neighbour resize of one row-major plane of any copyable values.
pub fn nearest<T: Copy>(src: &[T], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<T> {
    if sw == dw && sh == dh {
        return src.to_vec();
    }
    let xs = nearest_taps(sw, dw);
    let ys = nearest_taps(sh, dh);
    let mut out = Vec::with_capacity(dw * dh);
    for &y in &ys {
        let row = &src[y * sw..(y + 1) * sw];
        out.extend(xs.iter().map(|&x| row[x]));
    }
    out
}

/// Relative spread of the four bilinear taps above which depth is not blended.
pub const DEPTH_EDGE_RATIO: f32 = 0.05;

/// Depth-aware resize: bilinear where the four source depths agree within
/// [`DEPTH_EDGE_RATIO`] (smooth surfaces), otherwise the nearest tap, so no depth is
/// invented between a foreground object and the background behind it.
pub fn depth_aware(depth: &DepthMap, dw: usize, dh: usize) -> Vec<f32> {
    let (sw, sh) = (depth.width, depth.height);
    if sw == dw && sh == dh {
        return depth.data.clone();
    }
    let src = &depth.data;
    let xs = bilinear_taps(sw, dw);
    let ys = bilinear_taps(sh, dh);
    let mut out = Vec::with_capacity(dw * dh);
    for &(y0, y1, wy) in &ys {
        for &(x0, x1, wx) in &xs {
            let a = src[y0 * sw + x0];
            let b = src[y0 * sw + x1];
            let c = src[y1 * sw + x0];
            let d = src[y1 * sw + x1];
            let lo = a.min(b).min(c).min(d);
            let hi = a.max(b).max(c).max(d);
            if hi - lo <= DEPTH_EDGE_RATIO * lo {
                let top = a + (b - a) * wx;
                let bottom = c + (d - c) * wx;
                out.push(top + (bottom - top) * wy);
            } else {
                let near_x = wx >= 0.5;
                let near_y = wy >= 0.5;
                out.push(match (near_y, near_x) {
                    (false, false) => a,
                    (false, true) => b,
                    (true, false) => c,
                    (true, true) => d,
                });
            }
        }
    }
    out
}

/// Where 8-bit colour pixels lie in a buffer: bytes from one row to the next (padding
/// included), bytes from one pixel to the next, and the offsets of red, green and blue
/// within a pixel (so BGR, RGBA and BGRA are read in place).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interleaved {
    pub row_stride: usize,
    pub pixel_stride: usize,
    pub rgb_offsets: [usize; 3],
}

impl Interleaved {
    /// Packed RGB rows of `width` pixels.
    pub fn rgb8(width: usize) -> Self {
        Interleaved {
            row_stride: 3 * width,
            pixel_stride: 3,
            rgb_offsets: [0, 1, 2],
        }
    }

    /// The bytes a `sw` x `sh` image of this layout needs.
    pub fn bytes_needed(&self, sw: usize, sh: usize) -> usize {
        match (sw, sh) {
            (0, _) | (_, 0) => 0,
            _ => (sh - 1) * self.row_stride + (sw - 1) * self.pixel_stride + 3,
        }
    }
}

/// Interleaved RGB bytes to planar `[3,H,W]` floats in [0,1], resized bilinearly.
pub fn rgb_to_planar(rgb: &[u8], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    interleaved_to_planar(rgb, Interleaved::rgb8(sw), (sw, sh), (dw, dh))
}

/// 8-bit colour pixels laid out as `layout` says to planar RGB `[3,H,W]` floats in [0,1],
/// resized bilinearly straight from the buffer: only the taps are read and converted, no
/// full-size copy is made. Equal, value for value, to converting each channel to a float
/// plane and resizing it with [`bilinear`].
///
/// Panics if `bytes` is shorter than [`Interleaved::bytes_needed`].
pub fn interleaved_to_planar(
    bytes: &[u8],
    layout: Interleaved,
    (sw, sh): (usize, usize),
    (dw, dh): (usize, usize),
) -> Vec<f32> {
    assert!(
        bytes.len() >= layout.bytes_needed(sw, sh),
        "{} bytes hold no {sw}x{sh} image of {layout:?}",
        bytes.len()
    );
    let mut out = Vec::with_capacity(3 * dw * dh);
    for offset in layout.rgb_offsets {
        let row = |y: usize| &bytes[y * layout.row_stride + offset..];
        let at = |r: &[u8], x: usize| r[x * layout.pixel_stride] as f32 / 255.0;
        bilinear_into(&mut out, (sw, sh), (dw, dh), row, at);
    }
    out
}

/// Bilinear resize of a flow field, u scaled by `dw/sw` and v by `dh/sh` so the vectors
/// stay in pixels of the new size.
pub fn flow(flow: &FlowField, dw: usize, dh: usize) -> FlowField {
    let (sw, sh) = (flow.width, flow.height);
    let n = sw * sh;
    let su = dw as f32 / sw as f32;
    let sv = dh as f32 / sh as f32;
    let mut data = bilinear(&flow.data[..n], sw, sh, dw, dh);
    data.iter_mut().for_each(|u| *u *= su);
    let mut v = bilinear(&flow.data[n..], sw, sh, dw, dh);
    v.iter_mut().for_each(|x| *x *= sv);
    data.extend(v);
    FlowField {
        width: dw,
        height: dh,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference: each channel a float plane, resized with `bilinear`.
    fn planes_then_bilinear(rgb: &[u8], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
        (0..3)
            .flat_map(|c| {
                let plane: Vec<f32> = rgb.chunks_exact(3).map(|p| p[c] as f32 / 255.0).collect();
                bilinear(&plane, sw, sh, dw, dh)
            })
            .collect()
    }

    #[test]
    fn interleaved_reads_in_place_what_planes_give() {
        let (sw, sh) = (37, 23);
        let rgb: Vec<u8> = (0..sw * sh * 3).map(|i| (i * 97 % 251) as u8).collect();
        // The same pixels as BGRA rows padded to 160 bytes.
        let stride = 160;
        let mut bgra = vec![0xAAu8; stride * sh];
        for (i, p) in rgb.chunks_exact(3).enumerate() {
            let at = (i / sw) * stride + (i % sw) * 4;
            bgra[at..at + 4].copy_from_slice(&[p[2], p[1], p[0], 255]);
        }
        let layout = Interleaved {
            row_stride: stride,
            pixel_stride: 4,
            rgb_offsets: [2, 1, 0],
        };
        for (dw, dh) in [(16, 8), (37, 23), (64, 40), (5, 31)] {
            let want = planes_then_bilinear(&rgb, sw, sh, dw, dh);
            assert_eq!(
                rgb_to_planar(&rgb, sw, sh, dw, dh),
                want,
                "rgb8 to {dw}x{dh}"
            );
            let got = interleaved_to_planar(&bgra, layout, (sw, sh), (dw, dh));
            assert_eq!(got, want, "padded bgra8 to {dw}x{dh}");
        }
    }

    #[test]
    #[should_panic(expected = "hold no")]
    fn interleaved_refuses_a_short_buffer() {
        interleaved_to_planar(&[0; 10], Interleaved::rgb8(2), (2, 2), (1, 1));
    }

    #[test]
    fn bilinear_halving_averages_pairs() {
        // PyTorch bilinear, align_corners=False, 4 -> 2 samples at 0.5 and 2.5.
        let src = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(bilinear(&src, 4, 1, 2, 1), vec![0.5, 2.5]);
        // Upsampling 2 -> 4 clamps at the borders: 0, 0.25, 0.75, 1.
        assert_eq!(
            bilinear(&[0.0, 1.0], 2, 1, 4, 1),
            vec![0.0, 0.25, 0.75, 1.0]
        );
    }

    #[test]
    fn nearest_takes_floor_of_scaled_index() {
        assert_eq!(nearest(&[1u8, 2, 3, 4], 4, 1, 2, 1), vec![1, 3]);
        assert_eq!(nearest(&[1u8, 2], 2, 1, 4, 1), vec![1, 1, 2, 2]);
    }

    #[test]
    fn depth_edges_are_not_blended() {
        let depth = DepthMap {
            width: 4,
            height: 1,
            data: vec![10.0, 10.2, 50.0, 50.0],
        };
        let out = depth_aware(&depth, 2, 1);
        assert!((out[0] - 10.1).abs() < 1e-5, "smooth: blended {out:?}");
        assert_eq!(out[1], 50.0, "an edge pair keeps a real depth");
        let depth = DepthMap {
            width: 2,
            height: 1,
            data: vec![10.0, 50.0],
        };
        let out = depth_aware(&depth, 4, 1);
        assert!(out.iter().all(|d| *d == 10.0 || *d == 50.0), "{out:?}");
    }

    #[test]
    fn flow_vectors_scale_with_the_image() {
        let f = FlowField {
            width: 4,
            height: 2,
            data: [vec![2.0; 8], vec![-4.0; 8]].concat(),
        };
        let r = flow(&f, 2, 1);
        assert_eq!(r.data, vec![1.0, 1.0, -2.0, -2.0]);
    }
}
