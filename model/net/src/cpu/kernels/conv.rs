//! 3x3 / 1x1 convolutions (stride 1, "same" padding) on CHW planes of one image: the forward as
//! banded im2col + sgemm with bias and activation fused while the band is in cache, or
//! Winograd ([`super::winograd`]) for 3x3 convs with enough input channels; the weight
//! gradient of a 3x3 conv as Winograd's adjoint, of a 1x1 conv as one sgemm; the input gradient as the conv of the transposed, flipped
//! kernel. Inputs are given as a list of planes whose channels add up (concatenation without a
//! copy). Bands run in parallel on rayon.
//!
//! Why not burn-flex's own conv: it converts every input to NHWC single-threaded, multiplies
//! 512-pixel tiles (a small GEMM per tile), allocates per tile and adds the bias in a separate
//! pass; at 256x512 that is ~3x slower than PyTorch here.

use std::cell::RefCell;

use rayon::prelude::*;

use super::act::Act;
use super::matmul::{sgemm, SendPtr};
use super::winograd;

/// A convolution with square kernel 1 or 3, weights `[cout, cin*k*k]`. Build it with
/// [`Conv::new`], which prepares the Winograd filters.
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
    /// Winograd-transformed filters `[16, cout, cin]`, for 3x3 convs that use them.
    pub(super) winograd: Option<Vec<f32>>,
}

thread_local! {
    static COL: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Output pixels per GEMM band: large enough for an efficient GEMM, small enough that the
/// im2col band stays near the caches.
const BAND_PIXELS: usize = 2048;

/// Input channels from which a 3x3 conv runs as Winograd F(2x2, 3x3) (thin inputs, the RGB
/// conv, keep im2col: one GEMM with k = 9 cin beats 16 GEMMs with k = cin).
const WINOGRAD_MIN_CIN: usize = 16;

/// Groups of bands the weight gradient is split into (a constant, for determinism).
const GRAD_GROUPS: usize = 8;

impl Conv {
    /// A conv from its weights `[cout, cin, k, k]` and bias `[cout]`.
    pub fn new(cout: usize, cin: usize, k: usize, weight: Vec<f32>, bias: Vec<f32>) -> Self {
        assert_eq!(weight.len(), cout * cin * k * k, "conv weight length");
        assert_eq!(bias.len(), cout, "conv bias length");
        let mut conv = Conv {
            cout,
            cin,
            k,
            weight,
            bias,
            winograd: None,
        };
        conv.prepare();
        conv
    }

    /// The conv that gives the gradient of the first `channels` input channels from the
    /// output's gradient: the transposed kernel, flipped, `[channels, cout, k, k]`, no bias.
    pub fn input_grad_conv(&self, channels: usize) -> Conv {
        let kk = self.k * self.k;
        let mut wt = vec![0.0f32; channels * self.cout * kk];
        for co in 0..self.cout {
            for ci in 0..channels {
                for j in 0..kk {
                    // Flip the kernel: (ky, kx) -> (k-1-ky, k-1-kx) is j -> kk-1-j.
                    wt[(ci * self.cout + co) * kk + (kk - 1 - j)] =
                        self.weight[(co * self.cin + ci) * kk + j];
                }
            }
        }
        Conv::new(channels, self.cout, self.k, wt, vec![0.0; channels])
    }

    /// Turns Winograd off (every 3x3 conv as im2col), or back on where it applies: for
    /// comparisons; both compute the same conv.
    pub fn set_winograd(&mut self, on: bool) {
        if on {
            self.prepare();
        } else {
            self.winograd = None;
        }
    }

    /// Recomputes what is derived from the weights.
    fn prepare(&mut self) {
        self.winograd = (self.k == 3 && self.cin >= WINOGRAD_MIN_CIN)
            .then(|| winograd::filters(&self.weight, self.cout, self.cin));
    }

    /// Folds an inference-mode BatchNorm (per channel `gamma`, `beta`, running mean, var, eps)
    /// that follows this conv into its weights and bias.
    pub fn fold_batch_norm(&mut self, [gamma, beta, mean, var]: [&[f32]; 4], eps: f32) {
        let per_out = self.cin * self.k * self.k;
        for o in 0..self.cout {
            let scale = gamma[o] / (var[o] + eps).sqrt();
            for w in &mut self.weight[o * per_out..(o + 1) * per_out] {
                *w *= scale;
            }
            self.bias[o] = (self.bias[o] - mean[o]) * scale + beta[o];
        }
        self.prepare();
    }

    /// Rows per band of a plane `h x w` (at least two bands per thread so both cores work).
    fn rows_per_band(h: usize, w: usize) -> usize {
        let threads = rayon::current_num_threads().max(1);
        (BAND_PIXELS / w)
            .clamp(1, h)
            .min(h.div_ceil(2 * threads))
            .max(1)
    }

    /// `out[cout, h*w] = act(conv(concat(inputs)) + bias)`. `inputs` are CHW planes of the
    /// same `h x w` whose channels add up to `cin`.
    pub fn forward(&self, inputs: &[&[f32]], h: usize, w: usize, act: Act, out: &mut [f32]) {
        let hw = h * w;
        assert_eq!(out.len(), self.cout * hw);
        let channels: usize = inputs.iter().map(|x| x.len() / hw).sum();
        assert_eq!(channels, self.cin, "conv inputs have {channels} channels");
        if let Some(u) = &self.winograd {
            let sizes = [self.cout, self.cin];
            return winograd::forward(u, sizes, &self.bias, inputs, h, w, act, out);
        }
        let rows_per_band = Self::rows_per_band(h, w);
        let bands = h.div_ceil(rows_per_band);
        let out_ptr = SendPtr(out.as_mut_ptr());
        let kk = self.cin * self.k * self.k;
        (0..bands).into_par_iter().for_each(|band| {
            let y0 = band * rows_per_band;
            let y1 = (y0 + rows_per_band).min(h);
            let n = (y1 - y0) * w;
            // SAFETY: rows y0..y1 of every output plane belong to this band alone.
            let dst = unsafe { out_ptr.get().add(y0 * w) };
            let lhs = |offset: usize| (self.weight[offset..].as_ptr(), 1, kk as isize);
            if self.k == 1 {
                // The input band is already [cin, n] with row stride hw: no im2col.
                let mut offset = 0;
                for input in inputs {
                    let rhs = (input[y0 * w..].as_ptr(), 1, hw as isize);
                    let c = input.len() / hw;
                    // SAFETY: dst covers [cout, n] at row stride hw.
                    unsafe {
                        sgemm(
                            [self.cout, n, c],
                            dst,
                            1,
                            hw as isize,
                            offset > 0,
                            lhs(offset),
                            rhs,
                            false,
                        )
                    };
                    offset += c;
                }
            } else {
                COL.with(|col| {
                    let mut col = col.borrow_mut();
                    col.resize(kk * n, 0.0);
                    im2col_3x3_band(inputs, h, w, y0, y1, &mut col);
                    let rhs = (col.as_ptr(), 1, n as isize);
                    // SAFETY: as above; col holds [kk, n].
                    unsafe {
                        sgemm(
                            [self.cout, n, kk],
                            dst,
                            1,
                            hw as isize,
                            false,
                            lhs(0),
                            rhs,
                            false,
                        )
                    };
                });
            }
            for (o, &b) in self.bias.iter().enumerate() {
                // SAFETY: as above.
                let row = unsafe { std::slice::from_raw_parts_mut(dst.add(o * hw), n) };
                match act {
                    Act::Identity => row.iter_mut().for_each(|v| *v += b),
                    Act::Relu => row.iter_mut().for_each(|v| *v = (*v + b).max(0.0)),
                }
            }
        });
    }

    /// `act(conv(concat(inputs)) + bias)` as a new `[cout, h*w]` buffer.
    pub fn run(&self, inputs: &[&[f32]], h: usize, w: usize, act: Act) -> Vec<f32> {
        let mut out = vec![0.0f32; self.cout * h * w];
        self.forward(inputs, h, w, act, &mut out);
        out
    }

    /// Adds the weight gradient (`gy . im2col(inputs)^T`) to `dw` `[cout, cin*k*k]` and, when
    /// given, the bias gradient (the sum of `gy` per channel) to `db`.
    pub fn weight_grad(
        &self,
        inputs: &[&[f32]],
        h: usize,
        w: usize,
        gy: &[f32],
        dw: &mut [f32],
        db: Option<&mut [f32]>,
    ) {
        let (cout, k, hw) = (self.cout, self.k, h * w);
        let kk = self.cin * k * k;
        assert!(gy.len() == cout * hw && dw.len() == cout * kk);
        if let Some(db) = db {
            db.par_iter_mut().enumerate().for_each(|(o, d)| {
                *d += gy[o * hw..(o + 1) * hw]
                    .iter()
                    .map(|&v| v as f64)
                    .sum::<f64>() as f32;
            });
        }
        if k == 3 {
            return winograd::weight_grad(inputs, [cout, self.cin], h, w, gy, dw, GRAD_GROUPS);
        }
        // A 1x1 conv: dW = gy . x^T over bands of rows, in a fixed number of groups summed in
        // order, so the result does not depend on the thread schedule.
        let rows = (BAND_PIXELS / w).clamp(1, h);
        let bands = h.div_ceil(rows);
        let groups = bands.min(GRAD_GROUPS);
        let per_group = bands.div_ceil(groups);
        let partials: Vec<Vec<f32>> = (0..groups)
            .into_par_iter()
            .map(|group| {
                let mut acc = vec![0.0f32; cout * kk];
                for band in group * per_group..((group + 1) * per_group).min(bands) {
                    let (y0, y1) = (band * rows, (band * rows + rows).min(h));
                    let lhs = (gy[y0 * w..].as_ptr(), 1, hw as isize);
                    let mut offset = 0;
                    for input in inputs {
                        let c = input.len() / hw;
                        let rhs = (input[y0 * w..].as_ptr(), hw as isize, 1);
                        let dst = acc[offset..].as_mut_ptr();
                        // SAFETY: acc holds [cout, kk]; the operands [cout, n], [n, c].
                        unsafe {
                            sgemm(
                                [cout, c, (y1 - y0) * w],
                                dst,
                                1,
                                kk as isize,
                                true,
                                lhs,
                                rhs,
                                false,
                            )
                        };
                        offset += c;
                    }
                }
                acc
            })
            .collect();
        for p in &partials {
            dw.iter_mut().zip(p).for_each(|(d, p)| *d += p);
        }
    }
}

/// im2col of output rows `y0..y1` for a 3x3, pad 1 conv: `col[(c*9 + ky*3 + kx), j]`, `j` over
/// the band's pixels, built from shifted row copies.
fn im2col_3x3_band(inputs: &[&[f32]], h: usize, w: usize, y0: usize, y1: usize, col: &mut [f32]) {
    let hw = h * w;
    let n = (y1 - y0) * w;
    let planes = inputs.iter().flat_map(|x| x.chunks_exact(hw));
    for (c, plane) in planes.enumerate() {
        for ky in 0..3 {
            for kx in 0..3 {
                let dst = &mut col[(c * 9 + ky * 3 + kx) * n..][..n];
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
}
