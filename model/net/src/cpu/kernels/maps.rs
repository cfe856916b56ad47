//! Resampling and pooling of CHW planes, each with its adjoint: bilinear resize (half-pixel
//! centres, as burn-flex and PyTorch), 2x2 max pooling (with its arg-max for the backward,
//! through the ReLU before it), adaptive average pooling (PyTorch's bins), and the ReLU mask.

use rayon::prelude::*;

/// Source pixels and weight of each output coordinate of a bilinear resize from `inp` to `size`
/// samples (align_corners false).
fn bilinear_map(inp: usize, size: usize) -> Vec<(usize, usize, f32)> {
    let ratio = inp as f64 / size as f64;
    (0..size)
        .map(|out| {
            let s = (out as f64 + 0.5) * ratio - 0.5;
            let lo = s.floor().max(0.0) as usize;
            let hi = (lo + 1).min(inp - 1);
            (lo, hi, (s - lo as f64).max(0.0) as f32)
        })
        .collect()
}

/// Bilinear resize of CHW `input` (`h x w`) to `oh x ow`.
pub fn resize_bilinear(
    input: &[f32],
    c: usize,
    [h, w]: [usize; 2],
    [oh, ow]: [usize; 2],
) -> Vec<f32> {
    let (xs, ys) = (bilinear_map(w, ow), bilinear_map(h, oh));
    let mut out = vec![0.0f32; c * oh * ow];
    out.par_chunks_mut(oh * ow)
        .enumerate()
        .for_each(|(c, dst)| {
            let plane = &input[c * h * w..(c + 1) * h * w];
            for (oy, &(y0, y1, wy)) in ys.iter().enumerate() {
                let (r0, r1) = (&plane[y0 * w..(y0 + 1) * w], &plane[y1 * w..(y1 + 1) * w]);
                let d = &mut dst[oy * ow..(oy + 1) * ow];
                for (v, &(x0, x1, wx)) in d.iter_mut().zip(&xs) {
                    *v = r0[x0] * (1.0 - wx) * (1.0 - wy)
                        + r0[x1] * wx * (1.0 - wy)
                        + r1[x0] * (1.0 - wx) * wy
                        + r1[x1] * wx * wy;
                }
            }
        });
    out
}

/// Adjoint of [`resize_bilinear`]: the gradient `[c, oh, ow]` of the output back to `[c, h, w]`.
pub fn resize_bilinear_backward(
    g: &[f32],
    c: usize,
    [h, w]: [usize; 2],
    [oh, ow]: [usize; 2],
) -> Vec<f32> {
    let (xs, ys) = (bilinear_map(w, ow), bilinear_map(h, oh));
    let mut out = vec![0.0f32; c * h * w];
    out.par_chunks_mut(h * w).enumerate().for_each(|(c, dst)| {
        let src = &g[c * oh * ow..(c + 1) * oh * ow];
        for (oy, &(y0, y1, wy)) in ys.iter().enumerate() {
            for (&v, &(x0, x1, wx)) in src[oy * ow..(oy + 1) * ow].iter().zip(&xs) {
                dst[y0 * w + x0] += v * (1.0 - wx) * (1.0 - wy);
                dst[y0 * w + x1] += v * wx * (1.0 - wy);
                dst[y1 * w + x0] += v * (1.0 - wx) * wy;
                dst[y1 * w + x1] += v * wx * wy;
            }
        }
    });
    out
}

/// 2x2 max pooling, stride 2 (floor), of CHW `input`, with the position (0..4, row-major in
/// the window) of each maximum (the first one on ties), for the backward.
pub fn max_pool_2x2(input: &[f32], c: usize, h: usize, w: usize) -> (Vec<f32>, Vec<u8>) {
    let (oh, ow) = (h / 2, w / 2);
    let mut out = vec![0.0f32; c * oh * ow];
    let mut arg = vec![0u8; c * oh * ow];
    let chunks = out.par_chunks_mut(oh * ow).zip(arg.par_chunks_mut(oh * ow));
    chunks.enumerate().for_each(|(c, (dst, idx))| {
        let plane = &input[c * h * w..(c + 1) * h * w];
        for y in 0..oh {
            let (r0, r1) = (&plane[2 * y * w..], &plane[(2 * y + 1) * w..]);
            for x in 0..ow {
                let cand = [r0[2 * x], r0[2 * x + 1], r1[2 * x], r1[2 * x + 1]];
                let (mut best, mut bi) = (cand[0], 0u8);
                for (i, &v) in cand.iter().enumerate().skip(1) {
                    if v > best {
                        (best, bi) = (v, i as u8);
                    }
                }
                dst[y * ow + x] = best;
                idx[y * ow + x] = bi;
            }
        }
    });
    (out, arg)
}

/// Backward of ReLU followed by 2x2 max pooling: the pooled gradient `g` goes to the arg-max
/// of each window where the pooled output (the ReLU output there) is positive.
pub fn relu_pool_backward(
    g: &[f32],
    pooled: &[f32],
    arg: &[u8],
    c: usize,
    h: usize,
    w: usize,
) -> Vec<f32> {
    let (oh, ow) = (h / 2, w / 2);
    let mut out = vec![0.0f32; c * h * w];
    out.par_chunks_mut(h * w).enumerate().for_each(|(c, dst)| {
        for y in 0..oh {
            for x in 0..ow {
                let i = c * oh * ow + y * ow + x;
                if pooled[i] > 0.0 {
                    let a = arg[i] as usize;
                    dst[(2 * y + a / 2) * w + 2 * x + a % 2] = g[i];
                }
            }
        }
    });
    out
}

/// `g *= (y > 0)`: the ReLU backward from its output `y`.
pub fn relu_backward(g: &mut [f32], y: &[f32]) {
    g.par_chunks_mut(8192)
        .zip(y.par_chunks(8192))
        .for_each(|(g, y)| {
            for (g, &y) in g.iter_mut().zip(y) {
                if y <= 0.0 {
                    *g = 0.0;
                }
            }
        });
}

/// PyTorch's adaptive-pooling bins along one axis: `floor(i*in/out) .. ceil((i+1)*in/out)`.
fn bins(i: usize, inp: usize, size: usize) -> (usize, usize) {
    (i * inp / size, ((i + 1) * inp).div_ceil(size))
}

/// Adaptive average pooling of CHW `input` to `size x size`, flattened `[c, size, size]`; with
/// `grad`, the adjoint instead: `input` is the gradient `[c, size, size]`, the result `[c, h, w]`.
pub fn adaptive_avg_pool(
    input: &[f32],
    c: usize,
    [h, w]: [usize; 2],
    size: usize,
    grad: bool,
) -> Vec<f32> {
    let mut out = vec![0.0f32; if grad { c * h * w } else { c * size * size }];
    for ch in 0..c {
        for i in 0..size {
            let (ys, ye) = bins(i, h, size);
            for j in 0..size {
                let (xs, xe) = bins(j, w, size);
                let (cell, area) = ((ch * size + i) * size + j, ((ye - ys) * (xe - xs)) as f32);
                let rows = (ys..ye).map(|y| ch * h * w + y * w);
                if grad {
                    let v = input[cell] / area;
                    rows.for_each(|r| out[r + xs..r + xe].iter_mut().for_each(|p| *p += v));
                } else {
                    out[cell] = rows
                        .map(|r| input[r + xs..r + xe].iter().sum::<f32>())
                        .sum::<f32>()
                        / area;
                }
            }
        }
    }
    out
}
