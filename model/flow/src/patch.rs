//! DIS's patch step on one pyramid level: the inverse search (each patch of the current
//! frame finds its displacement into the previous frame by inverse-compositional
//! Gauss-Newton on a mean-normalised SSD, which tolerates a brightness change between the
//! frames) and the densification (each pixel a weighted mean of the patches covering it).
//!
//! The cost is in sampling the previous frame under a displaced patch. A patch moves by one
//! displacement, so its bilinear weights are the same for every pixel: the interior of the
//! frame is sampled row by row with those weights (the loop vectorises). The frame is
//! padded with replicated pixels ([`Padded`]), so only a patch displaced past the padding
//! is sampled pixel by pixel with clamping.

use rayon::prelude::*;

use crate::image::{Field, Gray};
use crate::DisConfig;

/// The images of one level: `i0` the current frame (the template side), `i1` the previous
/// one, and `i0`'s gradients.
pub struct Images<'a> {
    pub i0: &'a Gray,
    pub i1: &'a Padded,
    pub gx: &'a [f32],
    pub gy: &'a [f32],
}

/// The previous frame with a border of `pad` replicated pixels, so that a patch displaced
/// a little past the edge still takes the fast path: sampling it at (x + pad, y + pad)
/// equals sampling the frame at (x, y) with coordinates clamped, anywhere.
pub struct Padded {
    img: Gray,
    pad: usize,
}

impl Padded {
    pub fn new(frame: &Gray, pad: usize) -> Padded {
        let (w, h) = (frame.width, frame.height);
        let pw = w + 2 * pad;
        let mut data = vec![0f32; pw * (h + 2 * pad)];
        data.par_chunks_mut(pw).enumerate().for_each(|(y, row)| {
            let src = &frame.data[y.saturating_sub(pad).min(h - 1) * w..][..w];
            row[..pad].fill(src[0]);
            row[pad..pad + w].copy_from_slice(src);
            row[pad + w..].fill(src[w - 1]);
        });
        let img = Gray {
            width: pw,
            height: h + 2 * pad,
            data,
        };
        Padded { img, pad }
    }

    /// Where pixel (x, y) of the frame displaced by `d` is in the padded image.
    fn at(&self, x: usize, y: usize, d: (f32, f32)) -> (f32, f32) {
        let p = self.pad as f32;
        (x as f32 + p + d.0, y as f32 + p + d.1)
    }

    /// The block of `cols` x `rows` pixels at (x, y) of the frame displaced by `d`: its
    /// top-left pixel in the padded image and its bilinear weights, when the block and its
    /// right and bottom neighbours lie inside the padded image (else `None`: sample it
    /// clamped).
    fn inside(
        &self,
        (x, y): (usize, usize),
        d: (f32, f32),
        (cols, rows): (usize, usize),
    ) -> Option<(usize, usize, f32, f32)> {
        let (sx, sy) = self.at(x, y, d);
        // False for a NaN displacement too.
        if !(sx >= 0.0 && sy >= 0.0) {
            return None;
        }
        // Non-negative: truncation is the floor.
        let (ix, iy) = (sx as usize, sy as usize);
        (ix + cols < self.img.width && iy + rows < self.img.height).then_some((
            ix,
            iy,
            sx - ix as f32,
            sy - iy as f32,
        ))
    }
}

/// Patch displacements on a grid: patch (i, j) covers rows `ys[i]..ys[i]+size`, columns
/// `xs[j]..xs[j]+size`.
#[derive(Debug, Clone)]
pub struct Patches {
    pub size: usize,
    pub xs: Vec<usize>,
    pub ys: Vec<usize>,
    /// Row-major over (i, j): (du, dv).
    pub d: Vec<(f32, f32)>,
}

/// Patch origins along a side of `len` pixels: every `stride`, plus one flush with the end
/// so that every pixel is covered.
fn positions(len: usize, size: usize, stride: usize) -> Vec<usize> {
    let last = len - size;
    let mut v: Vec<usize> = (0..=last).step_by(stride.max(1)).collect();
    if v.last() != Some(&last) {
        v.push(last);
    }
    v
}

/// One patch: its origin, template, centred gradients and inverse Hessian.
struct Template {
    x0: usize,
    y0: usize,
    t: Vec<f32>,
    cgx: Vec<f32>,
    cgy: Vec<f32>,
    /// Inverse of the 2x2 Gauss-Newton Hessian (xx, xy, yy); `None` when flat.
    hinv: Option<(f32, f32, f32)>,
}

fn template(im: &Images, x0: usize, y0: usize, size: usize) -> Template {
    let n = size * size;
    let (mut t, mut cgx, mut cgy) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let w = im.i0.width;
    for y in y0..y0 + size {
        let row = y * w;
        t.extend_from_slice(&im.i0.data[row + x0..row + x0 + size]);
        cgx.extend_from_slice(&im.gx[row + x0..row + x0 + size]);
        cgy.extend_from_slice(&im.gy[row + x0..row + x0 + size]);
    }
    let (mx, my) = (
        cgx.iter().sum::<f32>() / n as f32,
        cgy.iter().sum::<f32>() / n as f32,
    );
    let (mut hxx, mut hxy, mut hyy) = (0f32, 0f32, 0f32);
    for k in 0..n {
        cgx[k] -= mx;
        cgy[k] -= my;
        hxx += cgx[k] * cgx[k];
        hxy += cgx[k] * cgy[k];
        hyy += cgy[k] * cgy[k];
    }
    // A little damping keeps patches along an edge from sliding along it.
    let damp = 1e-3 * (hxx + hyy) + 1e-2;
    let (hxx, hyy) = (hxx + damp, hyy + damp);
    let det = hxx * hyy - hxy * hxy;
    let hinv = (det > 1e-6).then(|| (hyy / det, -hxy / det, hxx / det));
    Template {
        x0,
        y0,
        t,
        cgx,
        cgy,
        hinv,
    }
}

/// The mean-normalised SSD of the template against `i1` displaced by `d`, and the
/// Gauss-Newton right-hand side. The gradients are centred, so the residuals' mean drops
/// out of the right-hand side and only the SSD needs it.
fn evaluate(i1: &Padded, tpl: &Template, size: usize, d: (f32, f32), buf: &mut [f32]) -> Eval {
    match (i1.inside((tpl.x0, tpl.y0), d, (size, size)), size) {
        (Some(at), 8) => inside::<8>(i1, tpl, at),
        (Some(at), 12) => inside::<12>(i1, tpl, at),
        _ => evaluate_clamped(i1, tpl, size, d, buf),
    }
}

/// [`evaluate_inside`], with AVX2 and FMA where the CPU has them for the patch side of
/// every preset, 8: the workspace builds for generic x86-64, where the loop vectorises
/// to SSE2 only, and poorly.
fn inside<const S: usize>(i1: &Padded, tpl: &Template, at: (usize, usize, f32, f32)) -> Eval {
    #[cfg(target_arch = "x86_64")]
    if S == 8
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
    {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { evaluate_inside8_avx2(i1, tpl, at) };
    }
    evaluate_inside::<S>(i1, tpl, at)
}

/// [`evaluate_inside`] for 8 x 8 patches, one row a vector.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn evaluate_inside8_avx2(
    i1: &Padded,
    tpl: &Template,
    (ix, iy, ax, ay): (usize, usize, f32, f32),
) -> Eval {
    use std::arch::x86_64::*;
    let w = i1.img.width;
    // The reads below: rows iy..=iy+8, columns ix..=ix+8 (`Padded::inside` puts them in
    // the padded image), and 64 values of each template array.
    assert!((iy + 8) * w + ix + 9 <= i1.img.data.len() && ix + 8 < w);
    assert!(tpl.t.len() == 64 && tpl.cgx.len() == 64 && tpl.cgy.len() == 64);
    let (vax, vay) = (_mm256_set1_ps(ax), _mm256_set1_ps(ay));
    let (mut sum, mut sq) = (_mm256_setzero_ps(), _mm256_setzero_ps());
    let (mut bx, mut by) = (_mm256_setzero_ps(), _mm256_setzero_ps());
    for r in 0..8 {
        let top = i1.img.data.as_ptr().add((iy + r) * w + ix);
        let bottom = top.add(w);
        let (a, b) = (_mm256_loadu_ps(top), _mm256_loadu_ps(top.add(1)));
        let (c, d) = (_mm256_loadu_ps(bottom), _mm256_loadu_ps(bottom.add(1)));
        let upper = _mm256_fmadd_ps(vax, _mm256_sub_ps(b, a), a);
        let lower = _mm256_fmadd_ps(vax, _mm256_sub_ps(d, c), c);
        let v = _mm256_fmadd_ps(vay, _mm256_sub_ps(lower, upper), upper);
        let e = _mm256_sub_ps(v, _mm256_loadu_ps(tpl.t.as_ptr().add(8 * r)));
        sum = _mm256_add_ps(sum, e);
        sq = _mm256_fmadd_ps(e, e, sq);
        bx = _mm256_fmadd_ps(_mm256_loadu_ps(tpl.cgx.as_ptr().add(8 * r)), e, bx);
        by = _mm256_fmadd_ps(_mm256_loadu_ps(tpl.cgy.as_ptr().add(8 * r)), e, by);
    }
    let total = |v: __m256| {
        let mut lanes = [0f32; 8];
        _mm256_storeu_ps(lanes.as_mut_ptr(), v);
        lanes.iter().sum::<f32>()
    };
    finish(total(sum), total(sq), total(bx), total(by), 64)
}

/// [`evaluate`] for a patch of side `S` inside the frame: sampled row by row with the
/// patch's one set of bilinear weights, the sums in `S` lanes (floating-point sums are not
/// reassociated by the compiler, so the lanes are what lets the loop vectorise).
fn evaluate_inside<const S: usize>(
    i1: &Padded,
    tpl: &Template,
    (ix, iy, ax, ay): (usize, usize, f32, f32),
) -> Eval {
    let (w, data) = (i1.img.width, &i1.img.data);
    let (mut sum, mut sq, mut bx, mut by) = ([0f32; S], [0f32; S], [0f32; S], [0f32; S]);
    for r in 0..S {
        // Each row and the same row one pixel to the right, as slices of S: two plain
        // loads a row.
        let (top, bottom) = ((iy + r) * w + ix, (iy + r + 1) * w + ix);
        let (a, b) = (&data[top..][..S], &data[top + 1..][..S]);
        let (c_, d_) = (&data[bottom..][..S], &data[bottom + 1..][..S]);
        let t = &tpl.t[r * S..][..S];
        let (gx, gy) = (&tpl.cgx[r * S..][..S], &tpl.cgy[r * S..][..S]);
        for c in 0..S {
            let upper = a[c] + ax * (b[c] - a[c]);
            let lower = c_[c] + ax * (d_[c] - c_[c]);
            let e = upper + ay * (lower - upper) - t[c];
            sum[c] += e;
            sq[c] += e * e;
            bx[c] += gx[c] * e;
            by[c] += gy[c] * e;
        }
    }
    let total = |a: [f32; S]| a.iter().sum::<f32>();
    finish(total(sum), total(sq), total(bx), total(by), S * S)
}

/// [`evaluate`] for any patch, clamped at the border: the patch's one set of bilinear
/// weights on taps clamped to the frame, which is what clamping each coordinate gives.
fn evaluate_clamped(
    i1: &Padded,
    tpl: &Template,
    size: usize,
    d: (f32, f32),
    buf: &mut [f32],
) -> Eval {
    let (sx, sy) = i1.at(tpl.x0, tpl.y0, d);
    if !(sx.is_finite() && sy.is_finite()) {
        return Eval {
            ssd: f32::INFINITY,
            bx: 0.0,
            by: 0.0,
        };
    }
    let (fx, fy) = (sx.floor(), sy.floor());
    let (ax, ay) = (sx - fx, sy - fy);
    let tap = |origin: f32, k: usize, len: usize| {
        (origin + k as f32).clamp(0.0, (len - 1) as f32) as usize
    };
    let (w, h, data) = (i1.img.width, i1.img.height, &i1.img.data);
    for (r, row) in buf.chunks_exact_mut(size).enumerate() {
        let (y0, y1) = (tap(fy, r, h), tap(fy, r + 1, h));
        for (c, o) in row.iter_mut().enumerate() {
            let (x0, x1) = (tap(fx, c, w), tap(fx, c + 1, w));
            let (a, b) = (data[y0 * w + x0], data[y0 * w + x1]);
            let (p, q) = (data[y1 * w + x0], data[y1 * w + x1]);
            let upper = a + ax * (b - a);
            let lower = p + ax * (q - p);
            *o = upper + ay * (lower - upper);
        }
    }
    let (mut sum, mut sq, mut bx, mut by) = (0f32, 0f32, 0f32, 0f32);
    for (((&v, &t), &gx), &gy) in buf.iter().zip(&tpl.t).zip(&tpl.cgx).zip(&tpl.cgy) {
        let e = v - t;
        sum += e;
        sq += e * e;
        bx += gx * e;
        by += gy * e;
    }
    finish(sum, sq, bx, by, buf.len())
}

fn finish(sum: f32, sq: f32, bx: f32, by: f32, n: usize) -> Eval {
    Eval {
        ssd: (sq - sum * sum / n as f32).max(0.0),
        bx,
        by,
    }
}

#[derive(Clone, Copy, Debug)]
struct Eval {
    ssd: f32,
    bx: f32,
    by: f32,
}

/// A patch's displacement and its SSD.
#[derive(Clone, Copy)]
struct Found {
    d: (f32, f32),
    ssd: f32,
}

/// Gauss-Newton from `start` (with its evaluation); the best displacement seen, never
/// worse than `start`.
fn descend(
    i1: &Padded,
    tpl: &Template,
    size: usize,
    (start, mut e): (Found, Eval),
    iterations: usize,
    buf: &mut [f32],
) -> Found {
    let Some((ixx, ixy, iyy)) = tpl.hinv else {
        return start;
    };
    let mut best = start;
    let mut d = start.d;
    for _ in 0..iterations {
        let (sx, sy) = (ixx * e.bx + ixy * e.by, ixy * e.bx + iyy * e.by);
        d = (d.0 - sx, d.1 - sy);
        e = evaluate(i1, tpl, size, d, buf);
        if e.ssd < best.ssd {
            best = Found { d, ssd: e.ssd };
        }
        if sx * sx + sy * sy < 1e-4 {
            break;
        }
    }
    // A patch that wandered further than its own size has lost its way.
    let (ex, ey) = (best.d.0 - start.d.0, best.d.1 - start.d.1);
    if ex * ex + ey * ey > (size * size) as f32 {
        return start;
    }
    best
}

/// The best of `candidates` by SSD (the first on a tie), with its evaluation.
fn best_candidate(
    i1: &Padded,
    tpl: &Template,
    size: usize,
    candidates: &[(f32, f32)],
    buf: &mut [f32],
) -> (Found, Eval) {
    let mut best = (
        Found {
            d: candidates[0],
            ssd: f32::INFINITY,
        },
        Eval {
            ssd: f32::INFINITY,
            bx: 0.0,
            by: 0.0,
        },
    );
    for &c in candidates {
        let e = evaluate(i1, tpl, size, c, buf);
        if e.ssd < best.0.ssd {
            best = (Found { d: c, ssd: e.ssd }, e);
        }
    }
    best
}

/// The inverse search over all patches of the level; `prior` is the coarser level's
/// estimate (upsampled), `guess` an outside initial guess, both at this level's size.
pub fn inverse_search(
    im: &Images,
    prior: &Field,
    guess: Option<&Field>,
    cfg: &DisConfig,
) -> Patches {
    let (w, h) = (im.i0.width, im.i0.height);
    let size = cfg.patch_size.min(w).min(h).max(1);
    let stride = cfg.patch_stride.clamp(1, size);
    let xs = positions(w, size, stride);
    let ys = positions(h, size, stride);
    let (nx, ny) = (xs.len(), ys.len());
    let templates: Vec<Template> = (0..ny * nx)
        .into_par_iter()
        .map(|k| template(im, xs[k % nx], ys[k / nx], size))
        .collect();
    let centre = (size as f32 - 1.0) * 0.5;
    let buffer = || vec![0f32; size * size];
    let mut found: Vec<Found> = templates
        .par_iter()
        .map_init(buffer, |buf, tpl| {
            let (cx, cy) = (tpl.x0 as f32 + centre, tpl.y0 as f32 + centre);
            let mut cands = [prior.sample(cx, cy); 2];
            let n = match guess {
                Some(g) => {
                    cands[1] = g.sample(cx, cy);
                    2
                }
                None => 1,
            };
            let start = best_candidate(im.i1, tpl, size, &cands[..n], buf);
            descend(im.i1, tpl, size, start, cfg.gd_iterations, buf)
        })
        .collect();
    propagate(im.i1, &templates, (nx, ny), size, cfg, &mut found);
    Patches {
        size,
        xs,
        ys,
        d: found.into_iter().map(|f| f.d).collect(),
    }
}

/// Spatial propagation: each patch also tries its four neighbours' displacements, so a
/// patch that found the motion hands it to weakly textured neighbours. (DIS sweeps the
/// patches in order for this; each pass here reads the last pass's results, which runs in
/// parallel and propagates one patch per pass.) A neighbour that did not change in the
/// last pass was tried then already and lost, so only changed ones are tried: a pass
/// costs as much as the motion still spreading, and the passes stop when nothing moves.
fn propagate(
    i1: &Padded,
    templates: &[Template],
    (nx, ny): (usize, usize),
    size: usize,
    cfg: &DisConfig,
    found: &mut Vec<Found>,
) {
    let mut changed = vec![true; nx * ny];
    for _ in 0..cfg.propagation_passes {
        let last = std::mem::take(found);
        let next: Vec<(Found, bool)> = (0..nx * ny)
            .into_par_iter()
            .map_init(
                || vec![0f32; size * size],
                |buf, k| {
                    let (i, j) = (k / nx, k % nx);
                    let neighbours = [
                        (j > 0).then(|| k - 1),
                        (j + 1 < nx).then(|| k + 1),
                        (i > 0).then(|| k - nx),
                        (i + 1 < ny).then(|| k + nx),
                    ];
                    let own = last[k];
                    let mut best: Option<(Found, Eval)> = None;
                    for m in neighbours.into_iter().flatten().filter(|&m| changed[m]) {
                        let d = last[m].d;
                        let e = evaluate(i1, &templates[k], size, d, buf);
                        let to_beat = best.as_ref().map_or(own.ssd, |b| b.0.ssd);
                        if e.ssd < to_beat {
                            best = Some((Found { d, ssd: e.ssd }, e));
                        }
                    }
                    match best {
                        // Its own displacement stays the best: it has converged there.
                        None => (own, false),
                        Some(start) => {
                            let r =
                                descend(i1, &templates[k], size, start, cfg.gd_iterations / 2, buf);
                            (r, r.d != own.d)
                        }
                    }
                },
            )
            .collect();
        changed = next.iter().map(|&(_, c)| c).collect();
        *found = next.into_iter().map(|(f, _)| f).collect();
        if !changed.contains(&true) {
            break;
        }
    }
}

/// For each index along a side, the range of patch indices covering it.
fn cover(len: usize, starts: &[usize], size: usize) -> Vec<(usize, usize)> {
    (0..len)
        .map(|p| {
            let a = starts.partition_point(|&s| s + size <= p);
            let b = starts.partition_point(|&s| s <= p);
            (a, b)
        })
        .collect()
}

/// The dense field: each pixel the mean of the displacements of the patches covering it,
/// each weighted by 1 / max(1, |photometric error of that displacement at the pixel|).
/// Rows run in parallel; along a row, each covering patch adds its row segment, sampled
/// with the patch's one set of bilinear weights.
pub fn densify(i0: &Gray, i1: &Padded, p: &Patches) -> Field {
    let (w, h) = (i0.width, i0.height);
    let rows = cover(h, &p.ys, p.size);
    let nx = p.xs.len();
    let mut out = Field::zeros(w, h);
    out.u
        .par_chunks_mut(w)
        .zip(out.v.par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            || vec![0f32; w],
            |sw, (y, (ru, rv))| {
                sw.fill(0.0);
                let i0_row = &i0.data[y * w..][..w];
                let (ia, ib) = rows[y];
                for i in ia..ib {
                    for (j, &x0) in p.xs.iter().enumerate() {
                        let span = x0..x0 + p.size;
                        let segment = Segment {
                            u: &mut ru[span.clone()],
                            v: &mut rv[span.clone()],
                            w: &mut sw[span.clone()],
                        };
                        add_segment(i1, &i0_row[span], (x0, y), p.d[i * nx + j], segment);
                    }
                }
                for ((u, v), &s) in ru.iter_mut().zip(rv.iter_mut()).zip(sw.iter()) {
                    if s > 0.0 {
                        *u /= s;
                        *v /= s;
                    }
                }
            },
        );
    out
}

/// The weighted sums of one row segment of the dense field.
struct Segment<'a> {
    u: &'a mut [f32],
    v: &'a mut [f32],
    w: &'a mut [f32],
}

/// Adds one patch's displacement `d` to the pixels `x0..` of row `y`, each weighted by how
/// well it explains the pixel (`i0_row`: the current frame there).
fn add_segment(i1: &Padded, i0_row: &[f32], (x0, y): (usize, usize), d: (f32, f32), s: Segment) {
    let n = i0_row.len();
    let (sx, sy) = i1.at(x0, y, d);
    let mut add = |k: usize, value: f32| {
        let wgt = 1.0 / (value - i0_row[k]).abs().max(1.0);
        s.u[k] += wgt * d.0;
        s.v[k] += wgt * d.1;
        s.w[k] += wgt;
    };
    let Some((ix, iy, ax, ay)) = i1.inside((x0, y), d, (n, 1)) else {
        for k in 0..n {
            add(k, i1.img.sample(sx + k as f32, sy));
        }
        return;
    };
    let (w, data) = (i1.img.width, &i1.img.data);
    let (top, bottom) = (iy * w + ix, (iy + 1) * w + ix);
    let (a, b) = (&data[top..][..n], &data[top + 1..][..n]);
    let (c, e) = (&data[bottom..][..n], &data[bottom + 1..][..n]);
    for k in 0..n {
        let upper = a[k] + ax * (b[k] - a[k]);
        let lower = c[k] + ax * (e[k] - c[k]);
        add(k, upper + ay * (lower - upper));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: usize, h: usize) -> Gray {
        Gray::from_fn(w, h, |x, y| {
            100.0 + 50.0 * (0.37 * x).sin() * (0.29 * y).cos() + 0.5 * x
        })
    }

    #[test]
    fn padded_sampling_is_clamped_sampling() {
        let f = frame(23, 17);
        let p = Padded::new(&f, 5);
        for &(x, y) in &[(0usize, 0usize), (22, 16), (3, 9), (22, 0)] {
            for &d in &[
                (-7.3f32, 2.5f32),
                (4.75, -9.1),
                (0.0, 0.0),
                (-2.2, -2.2),
                (30.0, 1.0),
            ] {
                let (sx, sy) = p.at(x, y, d);
                let (a, b) = (
                    p.img.sample(sx, sy),
                    f.sample(x as f32 + d.0, y as f32 + d.1),
                );
                assert!((a - b).abs() < 1e-3, "({x},{y}) + {d:?}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn every_evaluation_path_agrees() {
        let (i0, i1) = (frame(40, 32), frame(40, 32));
        let (gx, gy) = i0.gradients();
        let padded = Padded::new(&i1, 24);
        let im = Images {
            i0: &i0,
            i1: &padded,
            gx: &gx,
            gy: &gy,
        };
        let mut buf = vec![0f32; 64];
        for &(x0, y0) in &[(0usize, 0usize), (16, 12), (32, 24)] {
            let tpl = template(&im, x0, y0, 8);
            for &d in &[(0.3f32, -0.6f32), (-3.25, 2.5), (1.5, 1.5), (-30.0, 0.5)] {
                let clamped = evaluate_clamped(&padded, &tpl, 8, d, &mut buf);
                let fast = evaluate(&padded, &tpl, 8, d, &mut buf);
                let generic = match padded.inside((x0, y0), d, (8, 8)) {
                    Some(at) => evaluate_inside::<8>(&padded, &tpl, at),
                    None => clamped,
                };
                for e in [fast, generic] {
                    let close = |a: f32, b: f32| (a - b).abs() <= 1e-3 * (1.0 + b.abs());
                    assert!(
                        close(e.ssd, clamped.ssd)
                            && close(e.bx, clamped.bx)
                            && close(e.by, clamped.by),
                        "patch ({x0},{y0}) + {d:?}"
                    );
                }
            }
        }
    }
}
