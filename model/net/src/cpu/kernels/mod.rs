//! The CPU engine's kernels on CHW planes of one image: convolutions ([`conv`]: banded im2col
//! and Winograd F(2x2, 3x3) on sgemm, weight and input gradients), resampling and pooling with
//! their adjoints ([`maps`]), and here the shared arithmetic: the sgemm call, the vectorisable
//! `exp`, the sigmoid and tanh built on it, and the LSTM cell (one gate order, i, f, g, o, for
//! the ConvLSTM and the ego LSTM alike).

mod act;
pub mod conv;
pub mod maps;
mod matmul;
mod winograd;

use rayon::prelude::*;

pub use act::Act;
pub use conv::Conv;
use matmul::multiversion;
pub(crate) use matmul::sgemm;

/// `e^x` to ~1e-7 relative error for `x` in [-87, 88] (clamped outside), branch-free and with
/// no libm call, so loops over slices vectorise: `2^n e^r` with `n = round(x / ln 2)` by the
/// 1.5 * 2^23 rounding trick, `e^r` by its degree-6 Taylor polynomial on |r| <= ln 2 / 2.
#[inline(always)]
pub fn exp_approx(x: f32) -> f32 {
    const SHIFT: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = x * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    // ln 2 split in two, so n * LN2_HI is exact.
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    let exponent = (t.to_bits() as i32 - SHIFT.to_bits() as i32 + 127) << 23;
    p * f32::from_bits(exponent as u32)
}

/// Logistic sigmoid on [`exp_approx`] (within 1e-6 of the exact one).
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_approx(-x))
}

/// tanh on [`exp_approx`] (within 1e-6 of the exact one).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (1.0 + exp_approx(2.0 * x))
}

multiversion! {
    /// `e^clamp(x, lo, hi)` in place.
    fn exp_clamped(values: &mut [f32], lo: f32, hi: f32) {
        for v in values {
            *v = exp_approx(v.clamp(lo, hi));
        }
    }
}

/// `e^clamp(x, lo, hi)` in place, in parallel.
pub fn exp_clamped_in_place(values: &mut [f32], lo: f32, hi: f32) {
    values
        .par_chunks_mut(8192)
        .for_each(|chunk| exp_clamped(chunk, lo, hi));
}

/// Units per parallel chunk of the LSTM cell.
const CELL_CHUNK: usize = 4096;

multiversion! {
    /// The LSTM cell on a run of units: the gate pre-activations `i, f, g, o` become their
    /// activations in place, `c = f c_prev + i g`, `h = o tanh(c)`.
    fn cell_run(
        i: &mut [f32],
        f: &mut [f32],
        g: &mut [f32],
        o: &mut [f32],
        c_prev: &[f32],
        c: &mut [f32],
        h: &mut [f32],
    ) {
        let n = c.len();
        let (i, f, g, o, c_prev, h) = (&mut i[..n], &mut f[..n], &mut g[..n], &mut o[..n], &c_prev[..n], &mut h[..n]);
        for p in 0..n {
            (i[p], f[p], g[p], o[p]) = (sigmoid(i[p]), sigmoid(f[p]), tanh(g[p]), sigmoid(o[p]));
            c[p] = f[p] * c_prev[p] + i[p] * g[p];
            h[p] = o[p] * tanh(c[p]);
        }
    }
}

multiversion! {
    /// Backward of [`cell_run`] on a run of units: from the activations, the cell, the
    /// previous cell and the gradient of `h`, the gradient of the pre-activations into
    /// `di, df, dg, do_`; `dc` holds the gradient of `c` carried from the next step and leaves
    /// as the one of `c_prev`.
    fn cell_back_run(
        act: [&[f32]; 4],
        c: &[f32],
        c_prev: &[f32],
        dh: &[f32],
        dc: &mut [f32],
        di: &mut [f32],
        df: &mut [f32],
        dg: &mut [f32],
        do_: &mut [f32],
    ) {
        for j in 0..dc.len() {
            let (i, f, g, o) = (act[0][j], act[1][j], act[2][j], act[3][j]);
            let tc = tanh(c[j]);
            let d = dh[j] * o * (1.0 - tc * tc) + dc[j];
            di[j] = d * g * i * (1.0 - i);
            df[j] = d * c_prev[j] * f * (1.0 - f);
            dg[j] = d * i * (1.0 - g * g);
            do_[j] = dh[j] * tc * o * (1.0 - o);
            dc[j] = d * f;
        }
    }
}

/// The LSTM cell over `n` units in parallel: `a` `[4, n]` (i, f, g, o pre-activations, left
/// as activations), `c_prev` `[n]` into the new cell `c` and hidden `h`.
pub fn lstm_cell(a: &mut [f32], c_prev: &[f32], c: &mut [f32], h: &mut [f32]) {
    let n = c.len();
    assert!(a.len() == 4 * n && c_prev.len() == n && h.len() == n);
    let (ai, rest) = a.split_at_mut(n);
    let (af, rest) = rest.split_at_mut(n);
    let (ag, ao) = rest.split_at_mut(n);
    let ch = CELL_CHUNK;
    ai.par_chunks_mut(ch)
        .zip(af.par_chunks_mut(ch))
        .zip(ag.par_chunks_mut(ch))
        .zip(ao.par_chunks_mut(ch))
        .zip(c.par_chunks_mut(ch).zip(h.par_chunks_mut(ch)))
        .enumerate()
        .for_each(|(k, ((((i, f), g), o), (c, h)))| cell_run(i, f, g, o, &c_prev[k * ch..], c, h));
}

/// Backward of [`lstm_cell`]: the gradient of the pre-activations `[4, n]`; `dc` carries the
/// cell's gradient from the next step in and the previous cell's out.
pub fn lstm_cell_backward(
    a: &[f32],
    c: &[f32],
    c_prev: &[f32],
    dh: &[f32],
    dc: &mut [f32],
) -> Vec<f32> {
    let n = c.len();
    let mut da = vec![0.0f32; 4 * n];
    let (di, rest) = da.split_at_mut(n);
    let (df, rest) = rest.split_at_mut(n);
    let (dg, do_) = rest.split_at_mut(n);
    let ch = CELL_CHUNK;
    dc.par_chunks_mut(ch)
        .zip(di.par_chunks_mut(ch).zip(df.par_chunks_mut(ch)))
        .zip(dg.par_chunks_mut(ch).zip(do_.par_chunks_mut(ch)))
        .enumerate()
        .for_each(|(k, ((dc, (di, df)), (dg, do_)))| {
            let p = k * ch;
            let act = [&a[p..], &a[n + p..], &a[2 * n + p..], &a[3 * n + p..]];
            let (c, c_prev, dh) = (&c[p..], &c_prev[p..], &dh[p..]);
            cell_back_run(act, c, c_prev, dh, dc, di, df, dg, do_);
        });
    da
}

#[cfg(test)]
mod tests;
