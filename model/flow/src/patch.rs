//! DIS's patch step on one pyramid level: the inverse search (each patch of the current
//! frame finds its displacement into the previous frame by inverse-compositional
//! Gauss-Newton on a mean-normalised SSD, which tolerates a brightness change between the
//! frames) and the densification (each pixel a weighted mean of the patches covering it).

use rayon::prelude::*;

use crate::image::{Field, Gray};
use crate::DisConfig;

/// The images of one level: `i0` the current frame (the template side), `i1` the previous
/// one, and `i0`'s gradients.
pub struct Images<'a> {
    pub i0: &'a Gray,
    pub i1: &'a Gray,
    pub gx: &'a [f32],
    pub gy: &'a [f32],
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

/// One patch's template, centred gradients and inverse Hessian.
struct Template {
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
    Template { t, cgx, cgy, hinv }
}

/// Mean-normalised residuals of the patch at (x0, y0) displaced by `d` into `i1`, and
/// their SSD.
fn residuals(
    im: &Images,
    tpl: &Template,
    x0: usize,
    y0: usize,
    size: usize,
    d: (f32, f32),
    r: &mut [f32],
) -> f32 {
    let mut k = 0;
    let mut sum = 0f32;
    for y in y0..y0 + size {
        let sy = y as f32 + d.1;
        for x in x0..x0 + size {
            let e = im.i1.sample(x as f32 + d.0, sy) - tpl.t[k];
            r[k] = e;
            sum += e;
            k += 1;
        }
    }
    let mean = sum / r.len() as f32;
    let mut ssd = 0f32;
    for e in r.iter_mut() {
        *e -= mean;
        ssd += *e * *e;
    }
    ssd
}

/// Gauss-Newton from the best of the candidates; the best displacement seen. With
/// `keep_first`, a first candidate that stays the best is returned as it is (a propagation
/// pass: the patch has converged there already).
fn search_patch(
    im: &Images,
    (x0, y0): (usize, usize),
    size: usize,
    candidates: &[(f32, f32)],
    iterations: usize,
    keep_first: bool,
) -> (f32, f32) {
    let tpl = template(im, x0, y0, size);
    let mut r = vec![0f32; size * size];
    let (mut best, mut best_ssd, mut best_index) = (candidates[0], f32::INFINITY, 0);
    for (k, &c) in candidates.iter().enumerate() {
        let ssd = residuals(im, &tpl, x0, y0, size, c, &mut r);
        if ssd < best_ssd {
            (best, best_ssd, best_index) = (c, ssd, k);
        }
    }
    if keep_first && best_index == 0 {
        return best;
    }
    let Some((ixx, ixy, iyy)) = tpl.hinv else {
        return best;
    };
    let start = best;
    let mut d = best;
    residuals(im, &tpl, x0, y0, size, d, &mut r);
    for _ in 0..iterations {
        let (mut bx, mut by) = (0f32, 0f32);
        for ((gx, gy), e) in tpl.cgx.iter().zip(&tpl.cgy).zip(&r) {
            bx += gx * e;
            by += gy * e;
        }
        let (sx, sy) = (ixx * bx + ixy * by, ixy * bx + iyy * by);
        d = (d.0 - sx, d.1 - sy);
        let ssd = residuals(im, &tpl, x0, y0, size, d, &mut r);
        if ssd < best_ssd {
            (best, best_ssd) = (d, ssd);
        }
        if sx * sx + sy * sy < 1e-4 {
            break;
        }
    }
    // A patch that wandered further than its own size has lost its way.
    let (ex, ey) = (best.0 - start.0, best.1 - start.1);
    if ex * ex + ey * ey > (size * size) as f32 {
        return start;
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
    let centre = (size as f32 - 1.0) * 0.5;
    let (nx, ny) = (xs.len(), ys.len());
    let mut d: Vec<(f32, f32)> = (0..ny * nx)
        .into_par_iter()
        .map(|k| {
            let (x0, y0) = (xs[k % nx], ys[k / nx]);
            let (cx, cy) = (x0 as f32 + centre, y0 as f32 + centre);
            let mut cands = vec![prior.sample(cx, cy)];
            if let Some(g) = guess {
                cands.push(g.sample(cx, cy));
            }
            search_patch(im, (x0, y0), size, &cands, cfg.gd_iterations, false)
        })
        .collect();
    // Spatial propagation: each patch also tries its four neighbours' displacements, so
    // a patch that found the motion hands it to weakly textured neighbours. (DIS sweeps
    // the patches in order for this; each pass here reads the last pass's results, which
    // runs in parallel and propagates one patch per pass.)
    for _ in 0..cfg.propagation_passes {
        let last = d.clone();
        d = (0..ny * nx)
            .into_par_iter()
            .map(|k| {
                let (i, j) = (k / nx, k % nx);
                let mut cands = vec![last[k]];
                if j > 0 {
                    cands.push(last[k - 1]);
                }
                if j + 1 < nx {
                    cands.push(last[k + 1]);
                }
                if i > 0 {
                    cands.push(last[k - nx]);
                }
                if i + 1 < ny {
                    cands.push(last[k + nx]);
                }
                search_patch(
                    im,
                    (xs[j], ys[i]),
                    size,
                    &cands,
                    cfg.gd_iterations / 2,
                    true,
                )
            })
            .collect();
    }
    Patches { size, xs, ys, d }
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
pub fn densify(i0: &Gray, i1: &Gray, p: &Patches) -> Field {
    let (w, h) = (i0.width, i0.height);
    let cols = cover(w, &p.xs, p.size);
    let rows = cover(h, &p.ys, p.size);
    let nx = p.xs.len();
    let mut out = Field::zeros(w, h);
    out.u
        .par_chunks_mut(w)
        .zip(out.v.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (ru, rv))| {
            let (ia, ib) = rows[y];
            for x in 0..w {
                let (ja, jb) = cols[x];
                let i0v = i0.at(x, y);
                let (mut su, mut sv, mut sw) = (0f32, 0f32, 0f32);
                for i in ia..ib {
                    for j in ja..jb {
                        let (du, dv) = p.d[i * nx + j];
                        let e = (i1.sample(x as f32 + du, y as f32 + dv) - i0v).abs();
                        let wgt = 1.0 / e.max(1.0);
                        su += wgt * du;
                        sv += wgt * dv;
                        sw += wgt;
                    }
                }
                if sw > 0.0 {
                    ru[x] = su / sw;
                    rv[x] = sv / sw;
                }
            }
        });
    out
}
