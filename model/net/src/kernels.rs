//! CPU kernels of the fast inference path ([`crate::fast`]): 3x3 / 1x1 convolutions as banded
//! sgemm (the `gemm` crate) with bias and activation fused, BatchNorm folded into the conv,
//! bilinear resize, 2x2 max pooling, adaptive average pooling, LSTM/linear layers, and a
//! vectorisable exp for the gates.
//!
//! A 3x3 conv with enough input channels runs as Winograd F(2x2, 3x3) (Lavin & Gray, 2016):
//! 16 multiplications per 2x2 output tile instead of 36, so its GEMMs do 2.25x less work than
//! im2col's. Thin inputs (the RGB encoder conv) keep im2col, where one GEMM with k = 9 cin
//! beats 16 GEMMs with k = cin.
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
/// Build it with [`Conv::new`], which prepares the Winograd filters.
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
    winograd: Option<Vec<f32>>,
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

/// Input channels from which a 3x3 conv runs as Winograd F(2x2, 3x3).
const WINOGRAD_MIN_CIN: usize = 16;

/// Floats of transformed input per Winograd band (`16 * cin * tiles`): 1 MiB, so the input
/// transform, its 16 GEMMs and the output transform stay within L2.
const WINOGRAD_BAND_FLOATS: usize = 1 << 18;

thread_local! {
    /// Transformed input `[16, cin, tiles]`, GEMM products `[16, cout, tiles]` and four padded
    /// input rows, per rayon thread.
    static WINO: RefCell<(Vec<f32>, Vec<f32>, Vec<f32>)> =
        const { RefCell::new((Vec::new(), Vec::new(), Vec::new())) };
}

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
            .then(|| winograd_filters(&self.weight, self.cout, self.cin));
    }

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
        self.prepare();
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
        if let Some(u) = &self.winograd {
            self.forward_winograd(u, inputs, h, w, act, out);
            return;
        }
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
    /// [`Conv::forward`] as Winograd F(2x2, 3x3): bands of 2-row tile strips, each with an
    /// input transform, 16 GEMMs `[cout, cin] x [cin, tiles]` and an output transform that
    /// adds the bias and applies `act`.
    fn forward_winograd(
        &self,
        u: &[f32],
        inputs: &[&[f32]],
        h: usize,
        w: usize,
        act: Act,
        out: &mut [f32],
    ) {
        let (cin, cout, hw) = (self.cin, self.cout, h * w);
        let tiles_w = w.div_ceil(2);
        let strips = h.div_ceil(2);
        let threads = rayon::current_num_threads().max(1);
        let strips_per_band = (WINOGRAD_BAND_FLOATS / (16 * cin * tiles_w))
            .clamp(1, strips)
            .min(strips.div_ceil(2 * threads))
            .max(1);
        let bands = strips.div_ceil(strips_per_band);
        let out_ptr = SendPtr(out.as_mut_ptr());
        (0..bands).into_par_iter().for_each(|band| {
            let s0 = band * strips_per_band;
            let s1 = (s0 + strips_per_band).min(strips);
            let n = (s1 - s0) * tiles_w;
            WINO.with(|bufs| {
                let (v, m, scratch) = &mut *bufs.borrow_mut();
                v.resize(16 * cin * n, 0.0);
                m.resize(16 * cout * n, 0.0);
                winograd_input_transform(inputs, h, w, s0, s1, v, scratch);
                for xi in 0..16 {
                    unsafe {
                        gemm::gemm(
                            cout,
                            n,
                            cin,
                            m.as_mut_ptr().add(xi * cout * n),
                            1,
                            n as isize,
                            false,
                            u.as_ptr().add(xi * cout * cin),
                            1,
                            cin as isize,
                            v.as_ptr().add(xi * cin * n),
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
                }
                // Rows 2*s0 .. 2*s1 of every output plane belong to this band alone.
                let y0 = 2 * s0;
                let y1 = (2 * s1).min(h);
                for o in 0..cout {
                    let plane = unsafe {
                        std::slice::from_raw_parts_mut(
                            out_ptr.get().add(o * hw + y0 * w),
                            (y1 - y0) * w,
                        )
                    };
                    winograd_output_transform(m, o, cout, n, w, self.bias[o], act, plane, scratch);
                }
            });
        });
    }
}

/// Winograd F(2x2, 3x3) filter transform `U = G g G^T` of every `(cout, cin)` 3x3 kernel,
/// stored `[16, cout, cin]` so each of the 16 GEMMs reads one row-major `[cout, cin]` matrix.
fn winograd_filters(weight: &[f32], cout: usize, cin: usize) -> Vec<f32> {
    let mut u = vec![0.0f32; 16 * cout * cin];
    for o in 0..cout {
        for c in 0..cin {
            let g = &weight[(o * cin + c) * 9..][..9];
            // G g: [4, 3], column by column.
            let mut t = [[0.0f32; 3]; 4];
            for kx in 0..3 {
                let (g0, g1, g2) = (g[kx], g[3 + kx], g[6 + kx]);
                t[0][kx] = g0;
                t[1][kx] = 0.5 * (g0 + g1 + g2);
                t[2][kx] = 0.5 * (g0 - g1 + g2);
                t[3][kx] = g2;
            }
            // (G g) G^T: [4, 4].
            for (i, [a0, a1, a2]) in t.into_iter().enumerate() {
                let row = [a0, 0.5 * (a0 + a1 + a2), 0.5 * (a0 - a1 + a2), a2];
                for (j, value) in row.into_iter().enumerate() {
                    u[((i * 4 + j) * cout + o) * cin + c] = value;
                }
            }
        }
    }
    u
}

/// Defines `fn $name` with `$body` compiled three ways, AVX-512, AVX2 + FMA and baseline
/// x86-64, picked at run time: the workspace builds for generic x86-64, where these
/// arithmetic loops only vectorise to SSE2.
macro_rules! multiversion {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        fn $name($($arg: $ty),*) {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn generic($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512($($arg: $ty),*) {
                    generic($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) {
                    generic($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features the function was compiled for.
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            generic($($arg),*)
        }
    };
}

multiversion! {
    /// Input transform `B^T d B` of the 4x4 tiles of strips `s0..s1` (tile `(s, t)` reads
    /// input rows `2s-1 .. 2s+3` and columns `2t-1 .. 2t+3`, zero outside), into
    /// `v[16, cin, tiles]`.
    fn winograd_input_transform(
        inputs: &[&[f32]],
        h: usize,
        w: usize,
        s0: usize,
        s1: usize,
        v: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        let hw = h * w;
        let tw = w.div_ceil(2);
        let n = (s1 - s0) * tw;
        let cin: usize = inputs.iter().map(|x| x.len() / hw).sum();
        // Each of the tile's 4 input rows split into its even and odd padded columns (padded
        // column p is input column p - 1), so tile t reads e[t], o[t], e[t+1], o[t+1]: contiguous
        // loads instead of stride-2 gathers. Then the rows' B^T combinations, split the same way.
        let len = tw + 1;
        scratch.resize(16 * len, 0.0);
        let (split, combined) = scratch.split_at_mut(8 * len);
        let mut c_global = 0;
        for input in inputs {
            for c in 0..input.len() / hw {
                let plane = &input[c * hw..(c + 1) * hw];
                for s in s0..s1 {
                    for (i, eo) in split.chunks_exact_mut(2 * len).enumerate() {
                        let (e, o) = eo.split_at_mut(len);
                        let y = (2 * s + i) as isize - 1;
                        if !(0..h as isize).contains(&y) {
                            e.fill(0.0);
                            o.fill(0.0);
                            continue;
                        }
                        let row = &plane[y as usize * w..][..w];
                        e[0] = 0.0;
                        for ((pair, od), ev) in row.chunks_exact(2).zip(o.iter_mut()).zip(&mut e[1..]) {
                            *od = pair[0];
                            *ev = pair[1];
                        }
                        let full = w / 2;
                        if w % 2 == 1 {
                            o[full] = row[w - 1];
                            e[full + 1..].fill(0.0);
                            o[full + 1..].fill(0.0);
                        } else {
                            e[full + 1..].fill(0.0);
                            o[full..].fill(0.0);
                        }
                    }
                    let rows: [&[f32]; 8] = std::array::from_fn(|k| &split[k * len..(k + 1) * len]);
                    for (k, t) in combined.chunks_exact_mut(len).enumerate() {
                        // Even/odd halves of B^T rows: r0 - r2, r1 + r2, r2 - r1, r1 - r3.
                        let (half, which) = (k % 2, k / 2);
                        let r = |i: usize| rows[2 * i + half];
                        let (a, b, sign) = match which {
                            0 => (r(0), r(2), -1.0),
                            1 => (r(1), r(2), 1.0),
                            2 => (r(2), r(1), -1.0),
                            _ => (r(1), r(3), -1.0),
                        };
                        for ((t, &a), &b) in t.iter_mut().zip(a).zip(b) {
                            *t = a + sign * b;
                        }
                    }
                    let base = (s - s0) * tw;
                    for i in 0..4 {
                        let e = &combined[2 * i * len..][..len];
                        let o = &combined[(2 * i + 1) * len..][..len];
                        let (e0, e1, o0, o1) = (&e[..tw], &e[1..], &o[..tw], &o[1..]);
                        for j in 0..4 {
                            let dst = &mut v[((i * 4 + j) * cin + c_global + c) * n + base..][..tw];
                            // B^T across the tile's columns: a0 - a2, a1 + a2, a2 - a1, a1 - a3
                            // with a = (e[t], o[t], e[t+1], o[t+1]).
                            let (a, b, sign) = match j {
                                0 => (e0, e1, -1.0),
                                1 => (o0, e1, 1.0),
                                2 => (e1, o0, -1.0),
                                _ => (o0, o1, -1.0),
                            };
                            for ((d, &a), &b) in dst.iter_mut().zip(a).zip(b) {
                                *d = a + sign * b;
                            }
                        }
                    }
                }
            }
            c_global += input.len() / hw;
        }
    }
}

multiversion! {
    /// Output transform `A^T m A` of output channel `o` from the GEMM products
    /// `m[16, cout, tiles]` into `plane` (the band's rows of that channel, `w` wide), with
    /// bias and activation.
    fn winograd_output_transform(
        m: &[f32],
        o: usize,
        cout: usize,
        n: usize,
        w: usize,
        bias: f32,
        act: Act,
        plane: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        let tw = w.div_ceil(2);
        scratch.resize(10 * tw, 0.0);
        let (sums, pair) = scratch.split_at_mut(8 * tw);
        let (even, odd) = pair.split_at_mut(tw);
        let relu = act == Act::Relu;
        for (strip, row_pair) in plane.chunks_mut(2 * w).enumerate() {
            let mk: [&[f32]; 16] = std::array::from_fn(|k| &m[(k * cout + o) * n + strip * tw..][..tw]);
            // A^T m: rows m0 + m1 + m2 and m1 - m2 - m3 of the 4x4 products, per column j.
            for (k, dst) in sums.chunks_exact_mut(tw).enumerate() {
                let (row, j) = (k / 4, k % 4);
                let (a, b, c) = (mk[j], mk[4 + j], mk[8 + j]);
                if row == 0 {
                    for (((d, &a), &b), &c) in dst.iter_mut().zip(a).zip(b).zip(c) {
                        *d = a + b + c;
                    }
                } else {
                    let c3 = mk[12 + j];
                    for (((d, &b), &c), &c3) in dst.iter_mut().zip(b).zip(c).zip(c3) {
                        *d = b - c - c3;
                    }
                }
            }
            let (top, bottom) = row_pair.split_at_mut(w.min(row_pair.len()));
            for (row, out) in [top, bottom].into_iter().enumerate() {
                if out.is_empty() {
                    continue;
                }
                let sj = |j: usize| &sums[(4 * row + j) * tw..][..tw];
                let (s0, s1, s2, s3) = (sj(0), sj(1), sj(2), sj(3));
                // (A^T m) A: columns s0 + s1 + s2 and s1 - s2 - s3, plus bias, then activation.
                for ((((e, od), &a), &b), (&c, &d)) in even
                    .iter_mut()
                    .zip(odd.iter_mut())
                    .zip(s0)
                    .zip(s1)
                    .zip(s2.iter().zip(s3))
                {
                    let (x0, x1) = (a + b + c + bias, b - c - d + bias);
                    (*e, *od) = if relu {
                        (x0.max(0.0), x1.max(0.0))
                    } else {
                        (x0, x1)
                    };
                }
                for ((px, &e), &od) in out.chunks_exact_mut(2).zip(&*even).zip(&*odd) {
                    px[0] = e;
                    px[1] = od;
                }
                if w % 2 == 1 {
                    out[w - 1] = even[tw - 1];
                }
            }
        }
    }
}

/// im2col of output rows `y0..y1` for a 3x3, pad 1 conv: `col[(c*9 + ky*3 + kx), j]`, `j` over
/// the band's pixels, built from shifted row copies.
pub(crate) fn im2col_3x3_band(
    inputs: &[&[f32]],
    h: usize,
    w: usize,
    y0: usize,
    y1: usize,
    col: &mut [f32],
) {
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

#[inline(always)]
fn sigmoid_approx(x: f32) -> f32 {
    1.0 / (1.0 + exp_approx(-x))
}

#[inline(always)]
fn tanh_approx(x: f32) -> f32 {
    1.0 - 2.0 / (1.0 + exp_approx(2.0 * x))
}

multiversion! {
    /// The ConvLSTM cell on a run of pixels: from the gate pre-activations `i, f, g, o` and
    /// the previous cell, `c = sigmoid(f) c_prev + sigmoid(i) tanh(g)` and
    /// `h = sigmoid(o) tanh(c)`.
    fn conv_lstm_cell(
        i: &[f32],
        f: &[f32],
        g: &[f32],
        o: &[f32],
        c_prev: &[f32],
        h: &mut [f32],
        c: &mut [f32],
    ) {
        let n = h.len();
        let (i, f, g, o, c_prev, c) = (
            &i[..n],
            &f[..n],
            &g[..n],
            &o[..n],
            &c_prev[..n],
            &mut c[..n],
        );
        for p in 0..n {
            let cell = sigmoid_approx(f[p]) * c_prev[p] + sigmoid_approx(i[p]) * tanh_approx(g[p]);
            c[p] = cell;
            h[p] = sigmoid_approx(o[p]) * tanh_approx(cell);
        }
    }
}

/// [`conv_lstm_cell`] over whole planes of `pixels`, in parallel: `gates` is `[4, hidden,
/// pixels]` (i, f, g, o), the states `[hidden, pixels]`.
pub fn conv_lstm_update(gates: &[f32], c_prev: &[f32], h: &mut [f32], c: &mut [f32]) {
    let plane = h.len();
    assert!(gates.len() == 4 * plane && c_prev.len() == plane && c.len() == plane);
    let chunk = plane
        .div_ceil(4 * rayon::current_num_threads().max(1))
        .max(1024);
    h.par_chunks_mut(chunk)
        .zip(c.par_chunks_mut(chunk))
        .enumerate()
        .for_each(|(ci, (h, c))| {
            let at = |k: usize| &gates[k * plane + ci * chunk..];
            let c_prev = &c_prev[ci * chunk..];
            conv_lstm_cell(at(0), at(1), at(2), at(3), c_prev, h, c);
        });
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
            let conv = Conv::new(
                cout,
                cin,
                k,
                pseudo_random(cout * cin * k * k, 1),
                pseudo_random(cout, 2),
            );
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
    fn winograd_conv_matches_direct_conv_on_odd_sizes_and_split_inputs() {
        for (cin, cout, h, w) in [
            (16, 5, 9, 13),
            (24, 33, 8, 16),
            (20, 7, 1, 1),
            (17, 3, 2, 7),
        ] {
            let mut conv = Conv::new(
                cout,
                cin,
                3,
                pseudo_random(cout * cin * 9, 4),
                pseudo_random(cout, 5),
            );
            assert!(conv.winograd.is_some(), "{cin} input channels use Winograd");
            let x = pseudo_random(cin * h * w, 6);
            let expected = reference_conv(&conv, &x, h, w);
            let mut out = vec![f32::NAN; cout * h * w];
            let split = 7 * h * w;
            conv.forward(&[&x[..split], &x[split..]], h, w, Act::Identity, &mut out);
            for (i, (a, b)) in out.iter().zip(&expected).enumerate() {
                assert!((a - b).abs() < 1e-4, "{cin}x{h}x{w} at {i}: {a} vs {b}");
            }
            conv.forward(&[&x], h, w, Act::Relu, &mut out);
            for (a, b) in out.iter().zip(&expected) {
                assert!((a - b.max(0.0)).abs() < 1e-4);
            }
            // Folding a BatchNorm re-derives the Winograd filters from the new weights.
            conv.fold_batch_norm(
                &vec![2.0; cout],
                &vec![0.5; cout],
                &vec![0.0; cout],
                &vec![1.0; cout],
                0.0,
            );
            let expected = reference_conv(&conv, &x, h, w);
            conv.forward(&[&x], h, w, Act::Identity, &mut out);
            for (a, b) in out.iter().zip(&expected) {
                assert!((a - b).abs() < 1e-4, "after folding: {a} vs {b}");
            }
        }
    }

    #[test]
    fn exp_and_gates_match_std_to_float_precision() {
        // The clamp range, [-87, 88].
        for k in -1930..=1950 {
            let x = k as f32 * 0.045;
            let (e, want) = (exp_approx(x), x.exp());
            assert!(
                ((e - want) / want).abs() < 5e-7,
                "exp({x}) = {e}, not {want}"
            );
            assert!(
                (sigmoid_approx(x) - sigmoid(x)).abs() < 1e-6,
                "sigmoid({x})"
            );
            assert!((tanh_approx(x) - x.tanh()).abs() < 1e-6, "tanh({x})");
        }
        assert!((exp_approx(-1e9) / (-87.0f32).exp() - 1.0).abs() < 5e-7);
        assert!(exp_approx(f32::INFINITY).is_finite());
        // The parallel cell update against the scalar formula.
        let plane = 3000;
        let gates = pseudo_random(4 * plane, 7)
            .iter()
            .map(|v| 8.0 * v)
            .collect::<Vec<_>>();
        let c_prev = pseudo_random(plane, 8);
        let (mut h, mut c) = (vec![0.0; plane], vec![0.0; plane]);
        conv_lstm_update(&gates, &c_prev, &mut h, &mut c);
        for p in 0..plane {
            let g = |k: usize| gates[k * plane + p];
            let cell = sigmoid(g(1)) * c_prev[p] + sigmoid(g(0)) * g(2).tanh();
            assert!(
                (c[p] - cell).abs() < 1e-5 && (h[p] - sigmoid(g(3)) * cell.tanh()).abs() < 1e-5
            );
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
