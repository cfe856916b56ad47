//! Winograd F(2x2, 3x3) (Lavin & Gray, 2016) for 3x3 convs with enough input channels: 16
//! multiplications per 2x2 output tile instead of 36, so its GEMMs do 2.25x less work than
//! im2col's: the filter transform, the input transform of bands of 2-row tile strips, the 16
//! GEMMs `[cout, cin] x [cin, tiles]` and the output transform with bias and activation fused.

use std::cell::RefCell;

use rayon::prelude::*;

use super::act::Act;
use super::matmul::{multiversion, sgemm, SendPtr};

/// Floats of transformed input per Winograd band (`16 * cin * tiles`): 1 MiB, so the input
/// transform, its 16 GEMMs and the output transform stay within L2.
const WINOGRAD_BAND_FLOATS: usize = 1 << 18;

thread_local! {
    /// Transformed input `[16, cin, tiles]`, GEMM products `[16, cout, tiles]` and four padded
    /// input rows, per rayon thread.
    static WINO: RefCell<(Vec<f32>, Vec<f32>, Vec<f32>)> =
        const { RefCell::new((Vec::new(), Vec::new(), Vec::new())) };
}

/// Winograd F(2x2, 3x3) filter transform `U = G g G^T` of every `(cout, cin)` 3x3 kernel,
/// stored `[16, cout, cin]` so each of the 16 GEMMs reads one row-major `[cout, cin]` matrix.
pub(super) fn filters(weight: &[f32], cout: usize, cin: usize) -> Vec<f32> {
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

/// `out[cout, h*w] = act(conv(concat(inputs)) + bias)` from the transformed filters `u`
/// `[16, cout, cin]`.
#[allow(clippy::too_many_arguments)]
pub(super) fn forward(
    u: &[f32],
    [cout, cin]: [usize; 2],
    bias: &[f32],
    inputs: &[&[f32]],
    h: usize,
    w: usize,
    act: Act,
    out: &mut [f32],
) {
    let hw = h * w;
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
                // SAFETY: the buffers hold [16, cout, n], [16, cout, cin] and [16, cin, n].
                unsafe {
                    sgemm(
                        [cout, n, cin],
                        m.as_mut_ptr().add(xi * cout * n),
                        1,
                        n as isize,
                        false,
                        (u.as_ptr().add(xi * cout * cin), 1, cin as isize),
                        (v.as_ptr().add(xi * cin * n), 1, n as isize),
                        false,
                    );
                }
            }
            // Rows 2*s0 .. 2*s1 of every output plane belong to this band alone.
            let y0 = 2 * s0;
            let y1 = (2 * s1).min(h);
            for (o, &b) in bias.iter().enumerate() {
                // SAFETY: as said, no other band writes these rows.
                let plane = unsafe {
                    std::slice::from_raw_parts_mut(
                        out_ptr.get().add(o * hw + y0 * w),
                        (y1 - y0) * w,
                    )
                };
                winograd_output_transform(m, o, cout, n, w, b, act, plane, scratch);
            }
        });
    });
}

/// The rows of `A` (4x2) in Winograd F(2x2, 3x3)'s output transform `A^T m A`.
const A: [[f32; 2]; 4] = [[1.0, 0.0], [1.0, 1.0], [1.0, -1.0], [0.0, -1.0]];

/// `dst = p x + q y`: a row of [`A`] applied to two runs.
#[inline(always)]
fn a_row(dst: &mut [f32], x: &[f32], y: &[f32], [p, q]: [f32; 2]) {
    for ((d, &x), &y) in dst.iter_mut().zip(x).zip(y) {
        *d = p * x + q * y;
    }
}

multiversion! {
    /// The output gradient's 2x2 tiles of strips `s0..s1` transformed by `A g A^T` (4x4, zero
    /// outside the plane), into `u[16, cout, tiles]`: each tile row split into its even and odd
    /// columns first, so every step is a contiguous run; `A g` once per row of `A`, then its
    /// columns.
    fn grad_transform(
        gy: &[f32],
        cout: usize,
        h: usize,
        w: usize,
        s0: usize,
        s1: usize,
        u: &mut [f32],
        scratch: &mut Vec<f32>,
    ) {
        let (tw, hw) = (w.div_ceil(2), h * w);
        let n = (s1 - s0) * tw;
        scratch.resize(12 * tw, 0.0);
        let (split, rows) = scratch.split_at_mut(4 * tw);
        for o in 0..cout {
            for s in s0..s1 {
                for (k, eo) in split.chunks_exact_mut(2 * tw).enumerate() {
                    let (e, od) = eo.split_at_mut(tw);
                    if 2 * s + k >= h {
                        e.fill(0.0);
                        od.fill(0.0);
                        continue;
                    }
                    let row = &gy[o * hw + (2 * s + k) * w..][..w];
                    for ((pair, e), od) in row.chunks_exact(2).zip(e.iter_mut()).zip(od.iter_mut()) {
                        (*e, *od) = (pair[0], pair[1]);
                    }
                    if w % 2 == 1 {
                        (e[tw - 1], od[tw - 1]) = (row[w - 1], 0.0);
                    }
                }
                let (r0, r1) = split.split_at(2 * tw);
                let ((e0, o0), (e1, o1)) = (r0.split_at(tw), r1.split_at(tw));
                // Row i of A g: (a, b) = p (e0, o0) + q (e1, o1), even and odd columns.
                for (ab, pq) in rows.chunks_exact_mut(2 * tw).zip(A) {
                    let (a, b) = ab.split_at_mut(tw);
                    a_row(a, e0, e1, pq);
                    a_row(b, o0, o1, pq);
                }
                let base = (s - s0) * tw;
                for (i, ab) in rows.chunks_exact(2 * tw).enumerate() {
                    let (a, b) = ab.split_at(tw);
                    for (j, xy) in A.into_iter().enumerate() {
                        let dst = &mut u[((i * 4 + j) * cout + o) * n + base..][..tw];
                        a_row(dst, a, b, xy);
                    }
                }
            }
        }
    }
}

/// Adds the weight gradient of a 3x3 conv (weights `[cout, cin, 3, 3]`) to `dw`, as the adjoint
/// of Winograd F(2x2, 3x3): `dW = G^T [sum over tiles (A g A^T) . (B^T d B)] G`, the input
/// transform the forward's, per band 16 GEMMs `[cout, tiles] x [tiles, cin]`. Bands are summed
/// in a fixed number of groups, in order, so the result does not depend on the schedule.
#[allow(clippy::too_many_arguments)]
pub(super) fn weight_grad(
    inputs: &[&[f32]],
    [cout, cin]: [usize; 2],
    h: usize,
    w: usize,
    gy: &[f32],
    dw: &mut [f32],
    groups: usize,
) {
    let (tw, strips) = (w.div_ceil(2), h.div_ceil(2));
    let per_band = (WINOGRAD_BAND_FLOATS / (16 * (cin + cout) * tw)).clamp(1, strips);
    let bands = strips.div_ceil(per_band);
    let groups = bands.min(groups);
    let per_group = bands.div_ceil(groups);
    let partials: Vec<Vec<f32>> = (0..groups)
        .into_par_iter()
        .map(|group| {
            let mut acc = vec![0.0f32; 16 * cout * cin];
            let (mut v, mut u) = (Vec::new(), Vec::new());
            let (mut scratch, mut rows) = (Vec::new(), Vec::new());
            for band in group * per_group..((group + 1) * per_group).min(bands) {
                let (s0, s1) = (band * per_band, (band * per_band + per_band).min(strips));
                let n = (s1 - s0) * tw;
                v.resize(16 * cin * n, 0.0);
                u.resize(16 * cout * n, 0.0);
                winograd_input_transform(inputs, h, w, s0, s1, &mut v, &mut scratch);
                grad_transform(gy, cout, h, w, s0, s1, &mut u, &mut rows);
                for xi in 0..16 {
                    let lhs = (u[xi * cout * n..].as_ptr(), 1, n as isize);
                    let rhs = (v[xi * cin * n..].as_ptr(), n as isize, 1);
                    let dst = acc[xi * cout * cin..].as_mut_ptr();
                    // SAFETY: acc holds [16, cout, cin], u [16, cout, n], v [16, cin, n].
                    unsafe { sgemm([cout, cin, n], dst, 1, cin as isize, true, lhs, rhs, false) };
                }
            }
            acc
        })
        .collect();
    let mut m = vec![0.0f32; 16 * cout * cin];
    for p in &partials {
        m.iter_mut().zip(p).for_each(|(m, p)| *m += p);
    }
    // G^T m G per (cout, cin): G^T rows (1, .5, .5, 0), (0, .5, -.5, 0), (0, .5, .5, 1).
    let gt = |a: [f32; 4]| {
        [
            a[0] + 0.5 * (a[1] + a[2]),
            0.5 * (a[1] - a[2]),
            0.5 * (a[1] + a[2]) + a[3],
        ]
    };
    for (oc, d) in dw.chunks_exact_mut(9).enumerate() {
        let mk = |i: usize, j: usize| m[(i * 4 + j) * cout * cin + oc];
        let cols: [[f32; 3]; 4] =
            std::array::from_fn(|j| gt([mk(0, j), mk(1, j), mk(2, j), mk(3, j)]));
        for ky in 0..3 {
            let row = gt([cols[0][ky], cols[1][ky], cols[2][ky], cols[3][ky]]);
            for kx in 0..3 {
                d[ky * 3 + kx] += row[kx];
            }
        }
    }
}
