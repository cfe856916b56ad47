//! Light of a frame: the sun's shadow map (casters projected along the sun onto the ground
//! plane, keeping the highest; a point is in shadow where a caster above it shares its
//! projection) and the street lamps near the camera.
//!
//! The map is axis-aligned in the world and its origin snaps to whole texels, so the
//! shadows of static things stay put from frame to frame (their flow stays exact); only
//! the shadows of moving things move.

use nalgebra::{Isometry3, Vector3};

use super::render::FrameGeometry;
use super::scene::Scene;

/// Ground metres the shadow map covers, centred ahead of the camera.
const EXTENT: f64 = 110.0;

pub(super) struct ShadowMap {
    n: usize,
    texel: f64,
    x0: f64,
    y0: f64,
    /// Horizontal shift of the projection per metre of height.
    slope: [f64; 2],
    top: Vec<f32>,
}

impl ShadowMap {
    /// The shadow map of `geo` for a camera at `cam`; `None` when the sun gives no shadows
    /// (night, or below 20 degrees: low suns cast shadows too long for the map to rasterise
    /// at speed).
    pub(super) fn build(
        scene: &Scene,
        geo: &FrameGeometry,
        cam: &Isometry3<f64>,
        width: usize,
    ) -> Option<ShadowMap> {
        let st = &scene.style;
        let sun = Vector3::new(st.sun_dir[0], st.sun_dir[1], st.sun_dir[2]).normalize();
        if st.sun < 0.15 || sun.z < 0.34 {
            return None;
        }
        let n = (width / 2).clamp(128, 384);
        let texel = EXTENT / n as f64;
        let fwd = cam.rotation * Vector3::x();
        let c = cam.translation.vector + fwd * (EXTENT * 0.35);
        let snap = |v: f64| (v / texel).floor() * texel - EXTENT / 2.0;
        let mut map = ShadowMap {
            n,
            texel,
            x0: snap(c.x),
            y0: snap(c.y),
            slope: [sun.x / sun.z, sun.y / sun.z],
            top: vec![f32::NEG_INFINITY; n * n],
        };
        for t in &geo.tris {
            if scene.materials[t.material as usize].caster {
                map.draw(&t.v);
            }
        }
        Some(map)
    }

    /// Map coordinates (texels) of a world point projected along the sun.
    fn project(&self, p: &Vector3<f64>) -> (f64, f64) {
        (
            (p.x - p.z * self.slope[0] - self.x0) / self.texel,
            (p.y - p.z * self.slope[1] - self.y0) / self.texel,
        )
    }

    fn draw(&mut self, v: &[Vector3<f64>; 3]) {
        let q = v.map(|p| self.project(&p));
        let z = v.map(|p| p.z);
        let n = self.n as f64;
        let min_x = q.iter().map(|a| a.0).fold(f64::INFINITY, f64::min);
        let max_x = q.iter().map(|a| a.0).fold(f64::NEG_INFINITY, f64::max);
        let min_y = q.iter().map(|a| a.1).fold(f64::INFINITY, f64::min);
        let max_y = q.iter().map(|a| a.1).fold(f64::NEG_INFINITY, f64::max);
        if max_x < 0.0 || max_y < 0.0 || min_x >= n || min_y >= n {
            return;
        }
        let area = (q[1].0 - q[0].0) * (q[2].1 - q[0].1) - (q[2].0 - q[0].0) * (q[1].1 - q[0].1);
        if area.abs() < 1e-9 {
            return;
        }
        let inv = 1.0 / area;
        let x0 = (min_x - 0.5).ceil().max(0.0) as usize;
        let x1 = (max_x - 0.5).floor().min(n - 1.0);
        let y0 = (min_y - 0.5).ceil().max(0.0) as usize;
        let y1 = (max_y - 0.5).floor().min(n - 1.0);
        if x1 < x0 as f64 || y1 < y0 as f64 {
            return;
        }
        for py in y0..=y1 as usize {
            let cy = py as f64 + 0.5;
            for px in x0..=x1 as usize {
                let cx = px as f64 + 0.5;
                let w0 = ((q[1].0 - cx) * (q[2].1 - cy) - (q[2].0 - cx) * (q[1].1 - cy)) * inv;
                let w1 = ((q[2].0 - cx) * (q[0].1 - cy) - (q[0].0 - cx) * (q[2].1 - cy)) * inv;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let h = (w0 * z[0] + w1 * z[1] + w2 * z[2]) as f32;
                let i = py * self.n + px;
                if h > self.top[i] {
                    self.top[i] = h;
                }
            }
        }
    }

    /// How much sun reaches `p` (0 in shadow, 1 lit), filtered over the 2x2 nearest
    /// texels; `bias` (m) keeps a lit surface from shadowing itself.
    pub(super) fn lit(&self, p: &Vector3<f64>, bias: f64) -> f32 {
        let (u, v) = self.project(p);
        let (fu, fv) = (u - 0.5, v - 0.5);
        let (iu, iv) = (fu.floor(), fv.floor());
        let (wu, wv) = ((fu - iu) as f32, (fv - iv) as f32);
        let mut lit = 0.0;
        for (dy, wy) in [(0, 1.0 - wv), (1, wv)] {
            for (dx, wx) in [(0, 1.0 - wu), (1, wu)] {
                let (x, y) = (iu as i64 + dx, iv as i64 + dy);
                let open = if x < 0 || y < 0 || x >= self.n as i64 || y >= self.n as i64 {
                    true
                } else {
                    (self.top[y as usize * self.n + x as usize] as f64) <= p.z + bias
                };
                if open {
                    lit += wx * wy;
                }
            }
        }
        lit
    }

    /// The bias for a surface whose normal makes `cos` with the sun.
    pub(super) fn bias(&self, cos: f64) -> f64 {
        let cos = cos.clamp(0.15, 1.0);
        0.06 + 1.5 * self.texel * (1.0 - cos * cos).sqrt() / cos
    }
}

/// The street lamps within 60 m of the camera.
pub(super) fn lamps_near(scene: &Scene, cam: &Isometry3<f64>) -> Vec<Vector3<f64>> {
    if scene.style.street_lights <= 0.0 {
        return Vec::new();
    }
    let c = cam.translation.vector;
    scene
        .lamps
        .iter()
        .filter(|l| (*l - c).norm() < 60.0)
        .copied()
        .collect()
}
