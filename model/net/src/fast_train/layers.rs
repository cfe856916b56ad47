//! Forward and backward of each layer kind on CHW planes of one frame: 3x3 / 1x1 convolutions
//! (forward and input gradient on the Winograd / im2col kernels of [`crate::kernels`],
//! weight gradient as banded im2col + sgemm), 2x2 max pooling with its arg-max, bilinear x2
//! upsampling's adjoint, adaptive average pooling's adjoint, training-mode BatchNorm over a
//! clip, and linear layers on a few rows.

use rayon::prelude::*;

use crate::kernels::{im2col_3x3_band, resize_bilinear, Act, Conv};

/// Output pixels per band of the weight-gradient GEMMs.
const GRAD_BAND_PIXELS: usize = 2048;

/// Groups of bands the weight gradient is split into (a constant, for determinism).
const GRAD_GROUPS: usize = 8;

/// A conv prepared for one training step: the forward conv and the conv that gives the
/// gradient of its first `grad_channels` input channels (the transposed, flipped kernel).
#[derive(Clone, Debug)]
pub struct TrainConv {
    /// The forward conv (weights `[cout, cin, k, k]`).
    pub forward: Conv,
    /// `d input = transposed(d output)`, absent when no input gradient is needed.
    pub transposed: Option<Conv>,
}

impl TrainConv {
    /// From weights `[cout, cin, k, k]` and bias; `grad_channels` of the input (the first
    /// ones) need a gradient (0: none).
    pub fn new(
        cout: usize,
        cin: usize,
        k: usize,
        weight: &[f32],
        bias: &[f32],
        grad_channels: usize,
    ) -> Self {
        let forward = Conv::new(cout, cin, k, weight.to_vec(), bias.to_vec());
        let transposed = (grad_channels > 0).then(|| {
            let kk = k * k;
            let mut wt = vec![0.0f32; grad_channels * cout * kk];
            for co in 0..cout {
                for ci in 0..grad_channels {
                    for j in 0..kk {
                        // Flip the kernel: (ky, kx) -> (k-1-ky, k-1-kx) is j -> kk-1-j.
                        wt[(ci * cout + co) * kk + (kk - 1 - j)] = weight[(co * cin + ci) * kk + j];
                    }
                }
            }
            Conv::new(grad_channels, cout, k, wt, vec![0.0; grad_channels])
        });
        Self {
            forward,
            transposed,
        }
    }

    /// Output channels.
    pub fn cout(&self) -> usize {
        self.forward.cout
    }

    /// `act(conv(concat(inputs)) + b)` as a new `[cout, h*w]` buffer.
    pub fn run(&self, inputs: &[&[f32]], h: usize, w: usize, act: Act) -> Vec<f32> {
        let mut out = vec![0.0f32; self.forward.cout * h * w];
        self.forward.forward(inputs, h, w, act, &mut out);
        out
    }

    /// Gradient of the first `grad_channels` input channels from the output gradient `gy`.
    pub fn input_grad(&self, gy: &[f32], h: usize, w: usize) -> Vec<f32> {
        let t = self
            .transposed
            .as_ref()
            .expect("an input gradient was asked of a conv built without one");
        let mut dx = vec![0.0f32; t.cout * h * w];
        t.forward(&[gy], h, w, Act::Identity, &mut dx);
        dx
    }

    /// Adds the weight gradient `gy . im2col(inputs)^T` to `dw` `[cout, cin*k*k]` and the
    /// bias gradient (sum of `gy` per channel) to `db`.
    pub fn weight_grad(
        &self,
        inputs: &[&[f32]],
        h: usize,
        w: usize,
        gy: &[f32],
        dw: &mut [f32],
        db: &mut [f32],
    ) {
        let (cout, k, cin) = (self.forward.cout, self.forward.k, self.forward.cin);
        let hw = h * w;
        let kk = cin * k * k;
        assert_eq!(gy.len(), cout * hw);
        assert_eq!(dw.len(), cout * kk);
        let rows = (GRAD_BAND_PIXELS / w).clamp(1, h);
        let bands = h.div_ceil(rows);
        // A fixed number of groups of consecutive bands, each summed in order, then the
        // groups in order: the result does not depend on the thread schedule (a resumed run
        // repeats an uninterrupted one bit for bit).
        let groups = bands.min(GRAD_GROUPS);
        let per_group = bands.div_ceil(groups);
        let partials: Vec<Vec<f32>> = (0..groups)
            .into_par_iter()
            .map(|group| {
                let mut acc = vec![0.0f32; cout * kk];
                let mut col = Vec::<f32>::new();
                for band in group * per_group..((group + 1) * per_group).min(bands) {
                    let y0 = band * rows;
                    let y1 = (y0 + rows).min(h);
                    let n = (y1 - y0) * w;
                    let lhs = unsafe { gy.as_ptr().add(y0 * w) };
                    if k == 1 {
                        let mut offset = 0;
                        for input in inputs {
                            let c = input.len() / hw;
                            unsafe {
                                gemm::gemm(
                                    cout,
                                    c,
                                    n,
                                    acc.as_mut_ptr().add(offset),
                                    1,
                                    kk as isize,
                                    true,
                                    lhs,
                                    1,
                                    hw as isize,
                                    input.as_ptr().add(y0 * w),
                                    hw as isize,
                                    1,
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
                        col.resize(kk * n, 0.0);
                        im2col_3x3_band(inputs, h, w, y0, y1, &mut col);
                        unsafe {
                            gemm::gemm(
                                cout,
                                kk,
                                n,
                                acc.as_mut_ptr(),
                                1,
                                kk as isize,
                                true,
                                lhs,
                                1,
                                hw as isize,
                                col.as_ptr(),
                                n as isize,
                                1,
                                1.0,
                                1.0,
                                false,
                                false,
                                false,
                                gemm::Parallelism::None,
                            );
                        }
                    }
                }
                acc
            })
            .collect();
        let mut partial = vec![0.0f32; cout * kk];
        for p in &partials {
            partial.iter_mut().zip(p).for_each(|(x, y)| *x += y);
        }
        dw.iter_mut().zip(&partial).for_each(|(d, p)| *d += p);
        db.par_iter_mut().enumerate().for_each(|(o, d)| {
            *d += gy[o * hw..(o + 1) * hw]
                .iter()
                .map(|&v| v as f64)
                .sum::<f64>() as f32;
        });
    }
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

/// 2x2 max pooling (stride 2, floor) of CHW `input`, with the position (0..4, row-major in the
/// window) of each maximum (the first one on ties).
pub fn max_pool_2x2_arg(input: &[f32], channels: usize, h: usize, w: usize) -> (Vec<f32>, Vec<u8>) {
    let (oh, ow) = (h / 2, w / 2);
    let mut out = vec![0.0f32; channels * oh * ow];
    let mut arg = vec![0u8; channels * oh * ow];
    out.par_chunks_mut(oh * ow)
        .zip(arg.par_chunks_mut(oh * ow))
        .enumerate()
        .for_each(|(c, (dst, idx))| {
            let plane = &input[c * h * w..(c + 1) * h * w];
            for y in 0..oh {
                let r0 = &plane[2 * y * w..];
                let r1 = &plane[(2 * y + 1) * w..];
                for x in 0..ow {
                    let cand = [r0[2 * x], r0[2 * x + 1], r1[2 * x], r1[2 * x + 1]];
                    let (mut best, mut bi) = (cand[0], 0u8);
                    for (i, &v) in cand.iter().enumerate().skip(1) {
                        if v > best {
                            best = v;
                            bi = i as u8;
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
    channels: usize,
    h: usize,
    w: usize,
) -> Vec<f32> {
    let (oh, ow) = (h / 2, w / 2);
    let mut out = vec![0.0f32; channels * h * w];
    out.par_chunks_mut(h * w).enumerate().for_each(|(c, dst)| {
        let base = c * oh * ow;
        for y in 0..oh {
            for x in 0..ow {
                let i = base + y * ow + x;
                if pooled[i] > 0.0 {
                    let a = arg[i] as usize;
                    dst[(2 * y + a / 2) * w + 2 * x + a % 2] = g[i];
                }
            }
        }
    });
    out
}

/// The bilinear x2 upsampling (half-pixel centres) of CHW `x`.
pub fn upsample2x(x: &[f32], channels: usize, h: usize, w: usize) -> Vec<f32> {
    resize_bilinear(x, channels, h, w, 2 * h, 2 * w)
}

/// Source pixels and weight of each output coordinate of a bilinear resize (as
/// `kernels::resize_bilinear`).
fn bilinear_map(inp: usize, size: usize) -> Vec<(usize, usize, f32)> {
    (0..size)
        .map(|out| {
            let ratio = inp as f64 / size as f64;
            let s = (out as f64 + 0.5) * ratio - 0.5;
            let lo = s.floor().max(0.0) as usize;
            let hi = (lo + 1).min(inp - 1);
            let weight = (s - lo as f64).max(0.0) as f32;
            (lo, hi, weight)
        })
        .collect()
}

/// Adjoint of [`upsample2x`]: the gradient `[c, 2h, 2w]` of the output back to `[c, h, w]`.
pub fn upsample2x_backward(g: &[f32], channels: usize, h: usize, w: usize) -> Vec<f32> {
    let (oh, ow) = (2 * h, 2 * w);
    let xs = bilinear_map(w, ow);
    let ys = bilinear_map(h, oh);
    let mut out = vec![0.0f32; channels * h * w];
    out.par_chunks_mut(h * w).enumerate().for_each(|(c, dst)| {
        let src = &g[c * oh * ow..(c + 1) * oh * ow];
        for (oy, &(y0, y1, wy)) in ys.iter().enumerate() {
            let row = &src[oy * ow..(oy + 1) * ow];
            for (ox, &(x0, x1, wx)) in xs.iter().enumerate() {
                let v = row[ox];
                dst[y0 * w + x0] += v * (1.0 - wx) * (1.0 - wy);
                dst[y0 * w + x1] += v * wx * (1.0 - wy);
                dst[y1 * w + x0] += v * (1.0 - wx) * wy;
                dst[y1 * w + x1] += v * wx * wy;
            }
        }
    });
    out
}

/// PyTorch's adaptive-pooling bins along one axis.
fn bins(i: usize, inp: usize, size: usize) -> (usize, usize) {
    (i * inp / size, ((i + 1) * inp).div_ceil(size))
}

/// Adjoint of `kernels::adaptive_avg_pool`: `g` `[c, size, size]` back to `[c, h, w]`.
pub fn adaptive_avg_pool_backward(
    g: &[f32],
    channels: usize,
    h: usize,
    w: usize,
    size: usize,
) -> Vec<f32> {
    let mut out = vec![0.0f32; channels * h * w];
    for c in 0..channels {
        let plane = &mut out[c * h * w..(c + 1) * h * w];
        for i in 0..size {
            let (ys, ye) = bins(i, h, size);
            for j in 0..size {
                let (xs, xe) = bins(j, w, size);
                let v = g[(c * size + i) * size + j] / ((ye - ys) * (xe - xs)) as f32;
                for y in ys..ye {
                    plane[y * w + xs..y * w + xe]
                        .iter_mut()
                        .for_each(|p| *p += v);
                }
            }
        }
    }
    out
}

/// Training-mode BatchNorm of a clip's conv outputs `z[t]` (`[c, hw]` each): batch mean and
/// biased variance per channel over every frame and pixel (as burn's `batch_norm_train` on
/// `[T, C, H, W]`), then `relu(gamma * xhat + beta)`. Returns `xhat` per frame (kept for the
/// backward), overwrites `z` with the ReLU output, and gives the mean and variance for the
/// running statistics.
pub fn batch_norm_relu_train(
    z: &mut [Vec<f32>],
    channels: usize,
    gamma: &[f32],
    beta: &[f32],
    eps: f64,
) -> (Vec<Vec<f32>>, Vec<f32>, Vec<f32>) {
    let hw = z[0].len() / channels;
    let n = (z.len() * hw) as f64;
    let stats: Vec<(f64, f64)> = (0..channels)
        .into_par_iter()
        .map(|c| {
            let sum: f64 = z
                .iter()
                .map(|f| {
                    f[c * hw..(c + 1) * hw]
                        .iter()
                        .map(|&v| v as f64)
                        .sum::<f64>()
                })
                .sum();
            let mean = sum / n;
            let sq: f64 = z
                .iter()
                .map(|f| {
                    f[c * hw..(c + 1) * hw]
                        .iter()
                        .map(|&v| (v as f64 - mean).powi(2))
                        .sum::<f64>()
                })
                .sum();
            (mean, sq / n)
        })
        .collect();
    let mut xhat: Vec<Vec<f32>> = z.iter().map(|f| vec![0.0f32; f.len()]).collect();
    for (frame, xh) in z.iter_mut().zip(xhat.iter_mut()) {
        frame
            .par_chunks_mut(hw)
            .zip(xh.par_chunks_mut(hw))
            .enumerate()
            .for_each(|(c, (zc, xc))| {
                let (mean, var) = stats[c];
                let inv = (1.0 / (var + eps).sqrt()) as f32;
                let mean = mean as f32;
                for (zv, xv) in zc.iter_mut().zip(xc.iter_mut()) {
                    let x = (*zv - mean) * inv;
                    *xv = x;
                    *zv = (gamma[c] * x + beta[c]).max(0.0);
                }
            });
    }
    let mean = stats.iter().map(|s| s.0 as f32).collect();
    let var = stats.iter().map(|s| s.1 as f32).collect();
    (xhat, mean, var)
}

/// Backward of [`batch_norm_relu_train`]: from the gradient `g[t]` of the ReLU output (already
/// masked by the ReLU) to the gradient of `z` in place; adds `d gamma`, `d beta`.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_backward(
    g: &mut [Vec<f32>],
    xhat: &[Vec<f32>],
    channels: usize,
    gamma: &[f32],
    var: &[f32],
    eps: f64,
    dgamma: &mut [f32],
    dbeta: &mut [f32],
) {
    let hw = g[0].len() / channels;
    let n = (g.len() * hw) as f64;
    let sums: Vec<(f64, f64)> = (0..channels)
        .into_par_iter()
        .map(|c| {
            let mut sg = 0.0f64;
            let mut sgx = 0.0f64;
            for (gf, xf) in g.iter().zip(xhat) {
                for (&gv, &xv) in gf[c * hw..(c + 1) * hw]
                    .iter()
                    .zip(&xf[c * hw..(c + 1) * hw])
                {
                    sg += gv as f64;
                    sgx += (gv * xv) as f64;
                }
            }
            (sg, sgx)
        })
        .collect();
    for c in 0..channels {
        dbeta[c] += sums[c].0 as f32;
        dgamma[c] += sums[c].1 as f32;
    }
    for (gf, xf) in g.iter_mut().zip(xhat) {
        gf.par_chunks_mut(hw)
            .zip(xf.par_chunks(hw))
            .enumerate()
            .for_each(|(c, (gc, xc))| {
                let scale = gamma[c] / ((var[c] as f64 + eps).sqrt() as f32);
                let mg = (sums[c].0 / n) as f32;
                let mgx = (sums[c].1 / n) as f32;
                for (gv, &xv) in gc.iter_mut().zip(xc) {
                    *gv = scale * (*gv - mg - xv * mgx);
                }
            });
    }
}

/// `y[r] = x[r] W + b` for `rows` rows; `W` is `[d_in, d_out]` (burn's layout).
pub fn dense_forward(x: &[f32], rows: usize, weight: &[f32], bias: &[f32]) -> Vec<f32> {
    let d_out = bias.len();
    let d_in = x.len() / rows;
    let mut y = vec![0.0f32; rows * d_out];
    y.par_chunks_mut(d_out).enumerate().for_each(|(r, yr)| {
        yr.copy_from_slice(bias);
        for (i, &xi) in x[r * d_in..(r + 1) * d_in].iter().enumerate() {
            if xi != 0.0 {
                let wr = &weight[i * d_out..(i + 1) * d_out];
                yr.iter_mut().zip(wr).for_each(|(y, &w)| *y += xi * w);
            }
        }
    });
    y
}

/// Backward of [`dense_forward`]: adds `x^T gy` to `dw`, `sum gy` to `db`, and returns
/// `gy W^T` when `want_dx`.
pub fn dense_backward(
    x: &[f32],
    rows: usize,
    weight: &[f32],
    gy: &[f32],
    dw: &mut [f32],
    db: &mut [f32],
    want_dx: bool,
) -> Option<Vec<f32>> {
    let d_out = db.len();
    let d_in = x.len() / rows;
    dw.par_chunks_mut(d_out).enumerate().for_each(|(i, dwr)| {
        for r in 0..rows {
            let xi = x[r * d_in + i];
            if xi != 0.0 {
                let g = &gy[r * d_out..(r + 1) * d_out];
                dwr.iter_mut().zip(g).for_each(|(d, &g)| *d += xi * g);
            }
        }
    });
    for r in 0..rows {
        db.iter_mut()
            .zip(&gy[r * d_out..(r + 1) * d_out])
            .for_each(|(d, &g)| *d += g);
    }
    want_dx.then(|| {
        let mut dx = vec![0.0f32; rows * d_in];
        dx.par_chunks_mut(d_in).enumerate().for_each(|(r, dxr)| {
            let g = &gy[r * d_out..(r + 1) * d_out];
            for (i, d) in dxr.iter_mut().enumerate() {
                let wr = &weight[i * d_out..(i + 1) * d_out];
                *d = wr.iter().zip(g).map(|(&w, &g)| w * g).sum();
            }
        });
        dx
    })
}

/// Logistic sigmoid (exact, as burn's).
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}
