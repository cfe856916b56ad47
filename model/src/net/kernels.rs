//! CPU kernels of the fast inference path ([`super::fast`]): 3x3 / 1x1 convolutions as banded
//! im2col + sgemm (the `gemm` crate) with bias and activation fused, BatchNorm folded into the
//! conv, bilinear resize, 2x2 max pooling, adaptive average pooling, LSTM/linear layers.
//!
//! Why not burn-flex's own conv: it converts every input to NHWC single-threaded, multiplies
//! 512-pixel tiles (a small GEMM per tile), allocates per tile and adds the bias in a separate
//! pass; at 256x512 that is ~3x slower than PyTorch here. These kernels work on CHW planes of a
//! single image, build im2col for bands of whole rows with row copies, run one GEMM per band and
//! apply bias + activation while the band is in cache. Bands run in parallel on rayon.

use std::cell::RefCell;

use rayon::prelude::*;

/// Activation applied after a conv's bias.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    /// None.
    Identity,
    /// max(x, 0).
    Relu,
}

/// A convolution with square kernel 1 or 3 (stride 1, "same" padding), weights `[cout, cin*k*k]`.
#[derive(Clone, Debug)]
pub struct Conv {
    /// Output channels.
    pub cout: usize,
    /// Input channels.
    pub cin: usize,
    /// Kernel size (1 or 3).
    pub k: usize,
    /// Weights, row-major `[cout, cin, k, k]`.
    pub weight: Vec<f32>,
    /// Bias `[cout]`.
    pub bias: Vec<f32>,
}

/// A raw pointer that may be shared across rayon tasks writing disjoint ranges.
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl SendPtr {
    /// The pointer (a method, so closures capture the whole `Send` wrapper).
    fn get(self) -> *mut f32 {
        self.0
    }
}

thread_local! {
    static COL: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Output pixels per GEMM band: large enough for an efficient GEMM, small enough that the
/// im2col band stays near the caches.
const BAND_PIXELS: usize = 2048;

impl Conv {
    /// Folds an inference-mode BatchNorm (per channel `gamma`, `beta`, running mean, var, eps)
    /// that follows this conv into its weights and bias.
    pub fn fold_batch_norm(
        &mut self,
        gamma: &[f32],
        beta: &[f32],
        mean: &[f32],
        var: &[f32],
        eps: f32,
    ) {
        let per_out = self.cin * self.k * self.k;
        for o in 0..self.cout {
            let scale = gamma[o] / (var[o] + eps).sqrt();
            for w in &mut self.weight[o * per_out..(o + 1) * per_out] {
                *w *= scale;
            }
            self.bias[o] = (self.bias[o] - mean[o]) * scale + beta[o];
        }
    }

    /// `out[cout, h*w] = act(conv(concat(inputs)) + bias)`. `inputs` are CHW planes of the
    /// same `h x w` whose channels add up to `cin` (concatenation without a copy).
    pub fn forward(&self, inputs: &[&[f32]], h: usize, w: usize, act: Act, out: &mut [f32]) {
        let hw = h * w;
        assert_eq!(out.len(), self.cout * hw);
        let channels: usize = inputs.iter().map(|x| x.len() / hw).sum();
        assert_eq!(
            channels, self.cin,
            "conv inputs have {channels} channels, not {}",
            self.cin
        );
        let rows_per_band = (BAND_PIXELS / w).clamp(1, h);
        // Keep at least two bands per thread so both cores have work.
        let threads = rayon::current_num_threads().max(1);
        let rows_per_band = rows_per_band.min(h.div_ceil(2 * threads)).max(1);
        let bands = h.div_ceil(rows_per_band);
        let out_ptr = SendPtr(out.as_mut_ptr());
        let kk = self.cin * self.k * self.k;
        (0..bands).into_par_iter().for_each(|band| {
            let y0 = band * rows_per_band;
            let y1 = (y0 + rows_per_band).min(h);
            let n = (y1 - y0) * w;
            let dst = unsafe { out_ptr.get().add(y0 * w) };
            if self.k == 1 {
                // The input band is already [cin, n] with row stride hw: no im2col.
                let mut offset = 0;
                for input in inputs {
                    let c = input.len() / hw;
                    unsafe {
                        gemm::gemm(
                            self.cout,
                            n,
                            c,
                            dst,
                            1,
                            hw as isize,
                            offset > 0,
                            self.weight.as_ptr().add(offset),
                            1,
                            kk as isize,
                            input.as_ptr().add(y0 * w),
                            1,
                            hw as isize,
                            1.0,
                            1.0,
                            false,
                            false,
                            false,
                            gemm::Parallelism::None,
                        );
                    }
                    offset += c;
                }
            } else {
                COL.with(|col| {
                    let mut col = col.borrow_mut();
                    col.resize(kk * n, 0.0);
                    im2col_3x3_band(inputs, h, w, y0, y1, &mut col);
                    unsafe {
                        gemm::gemm(
                            self.cout,
                            n,
                            kk,
                            dst,
                            1,
                            hw as isize,
                            false,
                            self.weight.as_ptr(),
                            1,
                            kk as isize,
                            col.as_ptr(),
                            1,
                            n as isize,
                            0.0,
                            1.0,
                            false,
                            false,
                            false,
                            gemm::Parallelism::None,
                        );
                    }
                });
            }
            for o in 0..self.cout {
                let b = self.bias[o];
                let row = unsafe { std::slice::from_raw_parts_mut(dst.add(o * hw), n) };
                match act {
                    Act::Identity => row.iter_mut().for_each(|v| *v += b),
                    Act::Relu => row.iter_mut().for_each(|v| *v = (*v + b).max(0.0)),
                }
            }
        });
    }
}

/// im2col of output rows `y0..y1` for a 3x3, pad 1 conv: `col[(c*9 + ky*3 + kx), j]`, `j` over
/// the band's pixels, built from shifted row copies.
fn im2col_3x3_band(inputs: &[&[f32]], h: usize, w: usize, y0: usize, y1: usize, col: &mut [f32]) {
    let hw = h * w;
    let n = (y1 - y0) * w;
    let mut c_global = 0;
    for input in inputs {
        let channels = input.len() / hw;
        for c in 0..channels {
            let plane = &input[c * hw..(c + 1) * hw];
            for ky in 0..3 {
                for kx in 0..3 {
                    let dst = &mut col[((c_global + c) * 9 + ky * 3 + kx) * n..][..n];
                    for y in y0..y1 {
                        let d = &mut dst[(y - y0) * w..(y - y0 + 1) * w];
                        let sy = y as isize + ky as isize - 1;
                        if sy < 0 || sy >= h as isize {
                            d.fill(0.0);
                            continue;
                        }
                        let s = &plane[sy as usize * w..(sy as usize + 1) * w];
                        match kx {
                            0 => {
                                d[0] = 0.0;
                                d[1..].copy_from_slice(&s[..w - 1]);
                            }
                            1 => d.copy_from_slice(s),
                            _ => {
                                d[..w - 1].copy_from_slice(&s[1..]);
                                d[w - 1] = 0.0;
                            }
                        }
                    }
                }
            }
        }
        c_global += channels;
    }
}

/// Bilinear resize of CHW `input` (`h x w`) to `oh x ow` with half-pixel centres
/// (align_corners false), the same arithmetic as burn-flex and PyTorch.
pub fn resize_bilinear(
    input: &[f32],
    channels: usize,
    h: usize,
    w: usize,
    oh: usize,
    ow: usize,
) -> Vec<f32> {
    let map = |out: usize, inp: usize, size: usize| {
        let ratio = inp as f64 / size as f64;
        let s = (out as f64 + 0.5) * ratio - 0.5;
        let lo = s.floor().max(0.0) as usize;
        let hi = (lo + 1).min(inp - 1);
        let weight = (s - lo as f64).max(0.0) as f32;
        (lo, hi, weight)
    };
    let xs: Vec<(usize, usize, f32)> = (0..ow).map(|x| map(x, w, ow)).collect();
    let ys: Vec<(usize, usize, f32)> = (0..oh).map(|y| map(y, h, oh)).collect();
    let mut out = vec![0.0f32; channels * oh * ow];
    out.par_chunks_mut(oh * ow)
        .enumerate()
        .for_each(|(c, dst)| {
            let plane = &input[c * h * w..(c + 1) * h * w];
            for (oy, &(y0, y1, wy)) in ys.iter().enumerate() {
                let r0 = &plane[y0 * w..(y0 + 1) * w];
                let r1 = &plane[y1 * w..(y1 + 1) * w];
                let d = &mut dst[oy * ow..(oy + 1) * ow];
                for (v, &(x0, x1, wx)) in d.iter_mut().zip(&xs) {
                    let (a, b, c2, e) = (r0[x0], r0[x1], r1[x0], r1[x1]);
                    *v = a * (1.0 - wx) * (1.0 - wy)
                        + b * wx * (1.0 - wy)
                        + c2 * (1.0 - wx) * wy
                        + e * wx * wy;
                }
            }
        });
    out
}

/// 2x2 max pooling, stride 2 (floor), of CHW `input`.
pub fn max_pool_2x2(input: &[f32], channels: usize, h: usize, w: usize) -> Vec<f32> {
    let (oh, ow) = (h / 2, w / 2);
    let mut out = vec![0.0f32; channels * oh * ow];
    out.par_chunks_mut(oh * ow)
        .enumerate()
        .for_each(|(c, dst)| {
            let plane = &input[c * h * w..(c + 1) * h * w];
            for y in 0..oh {
                let r0 = &plane[2 * y * w..];
                let r1 = &plane[(2 * y + 1) * w..];
                for x in 0..ow {
                    dst[y * ow + x] = r0[2 * x]
                        .max(r0[2 * x + 1])
                        .max(r1[2 * x])
                        .max(r1[2 * x + 1]);
                }
            }
        });
    out
}

/// Adaptive average pooling of CHW `input` to `size x size` (PyTorch's bins:
/// `floor(i*in/out) .. ceil((i+1)*in/out)`), flattened `[c, size, size]`.
pub fn adaptive_avg_pool(
    input: &[f32],
    channels: usize,
    h: usize,
    w: usize,
    size: usize,
) -> Vec<f32> {
    let bins = |i: usize, inp: usize| (i * inp / size, ((i + 1) * inp).div_ceil(size));
    let mut out = vec![0.0f32; channels * size * size];
    for c in 0..channels {
        let plane = &input[c * h * w..(c + 1) * h * w];
        for i in 0..size {
            let (ys, ye) = bins(i, h);
            for j in 0..size {
                let (xs, xe) = bins(j, w);
                let mut sum = 0.0f32;
                for y in ys..ye {
                    sum += plane[y * w + xs..y * w + xe].iter().sum::<f32>();
                }
                out[(c * size + i) * size + j] = sum / ((ye - ys) * (xe - xs)) as f32;
            }
        }
    }
    out
}

/// A linear layer in burn's layout: `y = x W + b`, `W` row-major `[in, out]`.
#[derive(Clone, Debug)]
pub struct Dense {
    /// Input size.
    pub d_in: usize,
    /// Output size.
    pub d_out: usize,
    /// `[in, out]`.
    pub weight: Vec<f32>,
    /// `[out]` (zeros when the layer has no bias).
    pub bias: Vec<f32>,
}

impl Dense {
    /// `y = x W + b` for one vector.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut y = self.bias.clone();
        for (i, &xi) in x.iter().enumerate() {
            if xi == 0.0 {
                continue;
            }
            let row = &self.weight[i * self.d_out..(i + 1) * self.d_out];
            for (yo, &wv) in y.iter_mut().zip(row) {
                *yo += xi * wv;
            }
        }
        y
    }
}

/// Logistic sigmoid.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct 3x3 convolution, the reference.
    fn reference_conv(conv: &Conv, x: &[f32], h: usize, w: usize) -> Vec<f32> {
        let mut out = vec![0.0; conv.cout * h * w];
        let p = conv.k as isize / 2;
        for o in 0..conv.cout {
            for y in 0..h {
                for xx in 0..w {
                    let mut s = conv.bias[o];
                    for c in 0..conv.cin {
                        for ky in 0..conv.k {
                            for kx in 0..conv.k {
                                let sy = y as isize + ky as isize - p;
                                let sx = xx as isize + kx as isize - p;
                                if sy < 0 || sx < 0 || sy >= h as isize || sx >= w as isize {
                                    continue;
                                }
                                s += conv.weight[((o * conv.cin + c) * conv.k + ky) * conv.k + kx]
                                    * x[(c * h + sy as usize) * w + sx as usize];
                            }
                        }
                    }
                    out[(o * h + y) * w + xx] = s;
                }
            }
        }
        out
    }

    fn pseudo_random(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(1664525).wrapping_add(1013904223);
                (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
            })
            .collect()
    }

    #[test]
    fn banded_conv_matches_direct_conv_with_split_inputs() {
        for k in [1, 3] {
            let (cin, cout, h, w) = (5, 7, 9, 13);
            let conv = Conv {
                cout,
                cin,
                k,
                weight: pseudo_random(cout * cin * k * k, 1),
                bias: pseudo_random(cout, 2),
            };
            let x = pseudo_random(cin * h * w, 3);
            let expected = reference_conv(&conv, &x, h, w);
            let mut out = vec![0.0; cout * h * w];
            // Concatenation of a 2-channel and a 3-channel input.
            conv.forward(
                &[&x[..2 * h * w], &x[2 * h * w..]],
                h,
                w,
                Act::Identity,
                &mut out,
            );
            for (a, b) in out.iter().zip(&expected) {
                assert!((a - b).abs() < 1e-4, "k={k}: {a} vs {b}");
            }
            conv.forward(&[&x], h, w, Act::Relu, &mut out);
            for (a, b) in out.iter().zip(&expected) {
                assert!((a - b.max(0.0)).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn pooling_by_hand() {
        let x = [1.0, 5.0, 2.0, 0.0, 3.0, 4.0, 8.0, 1.0];
        assert_eq!(max_pool_2x2(&x, 1, 2, 4), vec![5.0, 8.0]);
        assert_eq!(adaptive_avg_pool(&x, 1, 2, 4, 1), vec![3.0]);
        assert_eq!(
            resize_bilinear(&[0.0, 1.0], 1, 1, 2, 1, 4),
            vec![0.0, 0.25, 0.75, 1.0]
        );
    }
}
