//! Camera effects on a rendered frame (linear [0,1] RGB, row-major): lens glare around the
//! sun, exposure, vignetting, a slight blur and sensor noise, each at the sequence's
//! strength ([`super::style::TownStyle`]). The noise is seeded by the frame.

use nalgebra::Vector3;

use super::noise::hash3;
use super::render::Camera;
use super::style::TownStyle;

/// Applies the style's camera effects to `img` (`w` x `h`) of frame `frame`.
pub(super) fn apply(
    img: &mut [[f32; 3]],
    w: usize,
    h: usize,
    st: &TownStyle,
    cam: &Camera,
    frame: u32,
    seed: u32,
) {
    glare(img, w, h, st, cam);
    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let r2max = cx * cx + cy * cy;
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
            let v = 1.0 - st.vignette * (dx * dx + dy * dy) / r2max;
            let p = &mut img[y * w + x];
            *p = p.map(|c| c * st.exposure * v);
        }
    }
    if st.blur > 0.0 {
        blur(img, w, h, st.blur * w as f32 / 512.0);
    }
    if st.noise > 0.0 {
        for (i, p) in img.iter_mut().enumerate() {
            // A sum of three uniforms: close to Gaussian, unit variance.
            let u = |k: i64| hash3(i as i64, frame as i64, k, seed ^ 0x6e01) - 0.5;
            let luma = (u(0) + u(1) + u(2)) * 2.0;
            for (c, v) in p.iter_mut().enumerate() {
                let chroma = u(3 + c as i64) * 0.7;
                *v += st.noise * (luma + chroma);
            }
        }
    }
}

/// A halo and a horizontal streak around the sun's position when it is in front of the
/// camera (also just outside the image).
fn glare(img: &mut [[f32; 3]], w: usize, h: usize, st: &TownStyle, cam: &Camera) {
    if st.glare <= 0.0 || st.sun < 0.3 {
        return;
    }
    let sun = Vector3::new(st.sun_dir[0], st.sun_dir[1], st.sun_dir[2]);
    let s = cam.inv.rotation * sun;
    if s.x < 0.2 {
        return;
    }
    let (u, v, _) = cam.project_cam(&s);
    let scale = w as f32 * 0.12;
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = ((x as f64 + 0.5 - u) as f32, (y as f64 + 0.5 - v) as f32);
            let r = (dx * dx + dy * dy).sqrt() / scale;
            let halo = (-r).exp() * 0.5;
            let streak = (-(dy.abs() / (scale * 0.05))).exp() * (-r * 0.3).exp() * 0.25;
            let g = st.glare * (halo + streak);
            let p = &mut img[y * w + x];
            for (v, tint) in p.iter_mut().zip(st.sun_tint) {
                *v += g * tint.min(1.2);
            }
        }
    }
}

/// A separable Gaussian blur of `sigma` pixels (edges clamped).
fn blur(img: &mut [[f32; 3]], w: usize, h: usize, sigma: f32) {
    let r = (2.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / norm).collect();
    let tap = |src: &[[f32; 3]], at: &dyn Fn(i64) -> usize| {
        let mut acc = [0f32; 3];
        for (j, kv) in k.iter().enumerate() {
            let p = src[at(j as i64 - r)];
            for c in 0..3 {
                acc[c] += kv * p[c];
            }
        }
        acc
    };
    let mut tmp = vec![[0f32; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let at = |o: i64| y * w + (x as i64 + o).clamp(0, w as i64 - 1) as usize;
            tmp[y * w + x] = tap(img, &at);
        }
    }
    for y in 0..h {
        for x in 0..w {
            let at = |o: i64| (y as i64 + o).clamp(0, h as i64 - 1) as usize * w + x;
            img[y * w + x] = tap(&tmp, &at);
        }
    }
}
