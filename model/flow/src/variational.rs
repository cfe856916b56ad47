//! DIS's variational refinement of a dense field on one level: the increment (du, dv)
//! minimising a brightness-constancy term, a gradient-constancy term and a smoothness term,
//! each under the Charbonnier penalty sqrt(x^2 + eps^2), linearised around the current
//! field and solved by fixed-point iterations (weights re-computed) of red-black SOR.
//! Images are in 0..255, as in OpenCV's implementation, whose weights (alpha 20, gamma 10,
//! delta 5) are the defaults.

use rayon::prelude::*;

use crate::image::{gradients, Field, Gray};

/// Settings of the refinement.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineConfig {
    /// Outer iterations (the robust weights re-computed); 0 turns refinement off.
    pub fixed_point_iterations: usize,
    /// Red-black SOR sweeps per outer iteration.
    pub sor_iterations: usize,
    /// Smoothness weight.
    pub alpha: f32,
    /// Gradient-constancy weight.
    pub gamma: f32,
    /// Brightness-constancy weight.
    pub delta: f32,
    /// SOR relaxation factor (1..2).
    pub omega: f32,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            fixed_point_iterations: 5,
            sor_iterations: 5,
            alpha: 20.0,
            gamma: 10.0,
            delta: 5.0,
            omega: 1.6,
        }
    }
}

const EPS_SQ: f32 = 1e-6;

/// Per-pixel derivatives of the pair, linearised at the current field.
struct Terms {
    ix: Vec<f32>,
    iy: Vec<f32>,
    iz: Vec<f32>,
    ixx: Vec<f32>,
    ixy: Vec<f32>,
    iyy: Vec<f32>,
    ixz: Vec<f32>,
    iyz: Vec<f32>,
}

fn terms(i0: &Gray, i1: &Gray, d: &Field) -> Terms {
    let (w, h) = (i0.width, i0.height);
    let mut warped = vec![0f32; w * h];
    warped.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let i = y * w + x;
            *o = i1.sample(x as f32 + d.u[i], y as f32 + d.v[i]);
        }
    });
    let (ax, ay) = gradients(&i0.data, w, h);
    let (bx, by) = gradients(&warped, w, h);
    let (axx, axy) = gradients(&ax, w, h);
    let (_, ayy) = gradients(&ay, w, h);
    let (bxx, bxy) = gradients(&bx, w, h);
    let (_, byy) = gradients(&by, w, h);
    let mean = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| 0.5 * (p + q))
            .collect::<Vec<f32>>()
    };
    let diff = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(p, q)| q - p).collect::<Vec<f32>>();
    Terms {
        ix: mean(&ax, &bx),
        iy: mean(&ay, &by),
        iz: diff(&i0.data, &warped),
        ixx: mean(&axx, &bxx),
        ixy: mean(&axy, &bxy),
        iyy: mean(&ayy, &byy),
        ixz: diff(&ax, &bx),
        iyz: diff(&ay, &by),
    }
}

/// The data term's normal equations at each pixel: A = [a11 a12; a12 a22], b.
struct Normal {
    a11: Vec<f32>,
    a12: Vec<f32>,
    a22: Vec<f32>,
    b1: Vec<f32>,
    b2: Vec<f32>,
}

fn normal_equations(t: &Terms, du: &[f32], dv: &[f32], cfg: &RefineConfig) -> Normal {
    let n = du.len();
    let rows: Vec<[f32; 5]> = (0..n)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (du[i], dv[i]);
            let ri = t.ix[i] * x + t.iy[i] * y + t.iz[i];
            let ai = cfg.delta * 0.5 / (ri * ri + EPS_SQ).sqrt();
            let gx = t.ixx[i] * x + t.ixy[i] * y + t.ixz[i];
            let gy = t.ixy[i] * x + t.iyy[i] * y + t.iyz[i];
            let ag = cfg.gamma * 0.5 / (gx * gx + gy * gy + EPS_SQ).sqrt();
            let (xx, xy, yy) = (t.ixx[i], t.ixy[i], t.iyy[i]);
            [
                ai * t.ix[i] * t.ix[i] + ag * (xx * xx + xy * xy),
                ai * t.ix[i] * t.iy[i] + ag * (xx * xy + xy * yy),
                ai * t.iy[i] * t.iy[i] + ag * (xy * xy + yy * yy),
                ai * t.ix[i] * t.iz[i] + ag * (xx * t.ixz[i] + xy * t.iyz[i]),
                ai * t.iy[i] * t.iz[i] + ag * (xy * t.ixz[i] + yy * t.iyz[i]),
            ]
        })
        .collect();
    let col = |k: usize| rows.iter().map(|r| r[k]).collect::<Vec<f32>>();
    Normal {
        a11: col(0),
        a12: col(1),
        a22: col(2),
        b1: col(3),
        b2: col(4),
    }
}

/// Smoothness weight of each pixel's forward differences of (u + du, v + dv).
fn smoothness(d: &Field, du: &[f32], dv: &[f32], alpha: f32) -> Vec<f32> {
    let (w, h) = (d.width, d.height);
    let mut s = vec![0f32; w * h];
    s.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let i = y * w + x;
            let (u, v) = (d.u[i] + du[i], d.v[i] + dv[i]);
            let (mut g, mut e) = (0f32, 0f32);
            if x + 1 < w {
                g = d.u[i + 1] + du[i + 1] - u;
                e = d.v[i + 1] + dv[i + 1] - v;
            }
            let (mut gy, mut ey) = (0f32, 0f32);
            if y + 1 < h {
                gy = d.u[i + w] + du[i + w] - u;
                ey = d.v[i + w] + dv[i + w] - v;
            }
            *o = alpha * 0.5 / (g * g + e * e + gy * gy + ey * ey + EPS_SQ).sqrt();
        }
    });
    s
}

/// One half-sweep of red-black SOR over the pixels with (x + y) % 2 == colour, reading
/// `du`, `dv` and writing the new values into `nu`, `nv` (the other colour copied).
#[allow(clippy::too_many_arguments)]
fn half_sweep(
    d: &Field,
    eq: &Normal,
    s: &[f32],
    du: &[f32],
    dv: &[f32],
    nu: &mut [f32],
    nv: &mut [f32],
    colour: usize,
    omega: f32,
) {
    let (w, h) = (d.width, d.height);
    nu.par_chunks_mut(w)
        .zip(nv.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (ru, rv))| {
            for x in 0..w {
                let i = y * w + x;
                if (x + y) % 2 != colour {
                    ru[x] = du[i];
                    rv[x] = dv[i];
                    continue;
                }
                let (mut sw, mut su, mut sv) = (0f32, 0f32, 0f32);
                let mut add = |j: usize, wgt: f32| {
                    sw += wgt;
                    su += wgt * (d.u[j] + du[j] - d.u[i]);
                    sv += wgt * (d.v[j] + dv[j] - d.v[i]);
                };
                if x > 0 {
                    add(i - 1, s[i - 1]);
                }
                if x + 1 < w {
                    add(i + 1, s[i]);
                }
                if y > 0 {
                    add(i - w, s[i - w]);
                }
                if y + 1 < h {
                    add(i + w, s[i]);
                }
                let new_u = (su - eq.b1[i] - eq.a12[i] * dv[i]) / (eq.a11[i] + sw);
                let u = (1.0 - omega) * du[i] + omega * new_u;
                let new_v = (sv - eq.b2[i] - eq.a12[i] * u) / (eq.a22[i] + sw);
                ru[x] = u;
                rv[x] = (1.0 - omega) * dv[i] + omega * new_v;
            }
        });
}

/// Refines `d` in place (`i0` the current frame, `i1` the previous one, at this level).
pub fn refine(i0: &Gray, i1: &Gray, d: &mut Field, cfg: &RefineConfig) {
    if cfg.fixed_point_iterations == 0 {
        return;
    }
    let n = d.width * d.height;
    let t = terms(i0, i1, d);
    let (mut du, mut dv) = (vec![0f32; n], vec![0f32; n]);
    let (mut nu, mut nv) = (vec![0f32; n], vec![0f32; n]);
    for _ in 0..cfg.fixed_point_iterations {
        let eq = normal_equations(&t, &du, &dv, cfg);
        let s = smoothness(d, &du, &dv, cfg.alpha);
        for _ in 0..cfg.sor_iterations {
            for colour in 0..2 {
                half_sweep(d, &eq, &s, &du, &dv, &mut nu, &mut nv, colour, cfg.omega);
                std::mem::swap(&mut du, &mut nu);
                std::mem::swap(&mut dv, &mut nv);
            }
        }
    }
    for i in 0..n {
        d.u[i] += du[i];
        d.v[i] += dv[i];
    }
}
