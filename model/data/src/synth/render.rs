//! Rendering: a z-buffer rasteriser of the scene's triangles for one camera pose (class ids,
//! planar depth, surface attributes per pixel), with clipping at the near plane.

use nalgebra::{Isometry3, Point3, Vector3};

use super::mesh::Tri;
use super::scene::Scene;
use crate::carla::Intrinsics;

pub(super) const NEAR: f64 = 0.05;
pub(super) const SKY: u32 = u32::MAX;

pub(super) struct Raster {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) depth: Vec<f32>,
    pub(super) tri: Vec<u32>,
    pub(super) attr: Vec<[f32; 2]>,
}

pub(super) struct Camera {
    pub(super) k: Intrinsics,
    pub(super) pose: Isometry3<f64>,
    pub(super) inv: Isometry3<f64>,
}

impl Camera {
    pub(super) fn new(k: Intrinsics, pose: Isometry3<f64>) -> Self {
        Camera {
            k,
            pose,
            inv: pose.inverse(),
        }
    }

    /// Projects a camera-frame point: (u, v, depth) in continuous pixel coordinates.
    pub(super) fn project_cam(&self, p: &Vector3<f64>) -> (f64, f64, f64) {
        (
            self.k.cx - self.k.fx * p.y / p.x,
            self.k.cy - self.k.fy * p.z / p.x,
            p.x,
        )
    }

    /// Camera-frame direction through continuous pixel coordinates (u, v), with x = 1.
    pub(super) fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new(
            1.0,
            -(u - self.k.cx) / self.k.fx,
            -(v - self.k.cy) / self.k.fy,
        )
    }
}

/// A triangle transformed to the camera frame, before clipping.
pub(super) struct CamTri {
    pub(super) p: [Vector3<f64>; 3],
    pub(super) attr: [[f32; 2]; 3],
    pub(super) index: u32,
}

/// A clipped triangle: camera-frame vertices and their attributes.
pub(super) type ClippedTri = ([Vector3<f64>; 3], [[f32; 2]; 3]);

pub(super) fn clip_near(t: &CamTri) -> Vec<ClippedTri> {
    let inside: Vec<bool> = t.p.iter().map(|p| p.x >= NEAR).collect();
    let n_in = inside.iter().filter(|&&b| b).count();
    if n_in == 3 {
        return vec![(t.p, t.attr)];
    }
    if n_in == 0 {
        return vec![];
    }
    // Sutherland-Hodgman against x = NEAR.
    let mut poly: Vec<(Vector3<f64>, [f32; 2])> = Vec::with_capacity(4);
    for i in 0..3 {
        let j = (i + 1) % 3;
        let (a, b) = (t.p[i], t.p[j]);
        let (aa, ba) = (t.attr[i], t.attr[j]);
        if inside[i] {
            poly.push((a, aa));
        }
        if inside[i] != inside[j] {
            let f = (NEAR - a.x) / (b.x - a.x);
            let p = a + (b - a) * f;
            let at = [
                aa[0] + (ba[0] - aa[0]) * f as f32,
                aa[1] + (ba[1] - aa[1]) * f as f32,
            ];
            poly.push((p, at));
        }
    }
    (1..poly.len() - 1)
        .map(|k| {
            (
                [poly[0].0, poly[k].0, poly[k + 1].0],
                [poly[0].1, poly[k].1, poly[k + 1].1],
            )
        })
        .collect()
}

impl Raster {
    pub(super) fn new(w: usize, h: usize) -> Self {
        Raster {
            w,
            h,
            depth: vec![f32::INFINITY; w * h],
            tri: vec![SKY; w * h],
            attr: vec![[0.0; 2]; w * h],
        }
    }

    pub(super) fn draw(&mut self, cam: &Camera, t: &CamTri) {
        for (p, attr) in clip_near(t) {
            let s: Vec<(f64, f64, f64)> = p.iter().map(|q| cam.project_cam(q)).collect();
            let (w, h) = (self.w as f64, self.h as f64);
            let min_x = s.iter().map(|q| q.0).fold(f64::INFINITY, f64::min);
            let max_x = s.iter().map(|q| q.0).fold(f64::NEG_INFINITY, f64::max);
            let min_y = s.iter().map(|q| q.1).fold(f64::INFINITY, f64::min);
            let max_y = s.iter().map(|q| q.1).fold(f64::NEG_INFINITY, f64::max);
            if max_x < 0.0 || max_y < 0.0 || min_x > w || min_y > h {
                continue;
            }
            let area =
                (s[1].0 - s[0].0) * (s[2].1 - s[0].1) - (s[2].0 - s[0].0) * (s[1].1 - s[0].1);
            if area.abs() < 1e-12 {
                continue;
            }
            let x0 = (min_x - 0.5).ceil().max(0.0) as usize;
            let x1 = ((max_x - 0.5).floor().min(w - 1.0)) as i64;
            let y0 = (min_y - 0.5).ceil().max(0.0) as usize;
            let y1 = ((max_y - 0.5).floor().min(h - 1.0)) as i64;
            if x1 < x0 as i64 || y1 < y0 as i64 {
                continue;
            }
            let inv_z = [1.0 / s[0].2, 1.0 / s[1].2, 1.0 / s[2].2];
            let inv_area = 1.0 / area;
            for py in y0..=(y1 as usize) {
                let cy = py as f64 + 0.5;
                for px in x0..=(x1 as usize) {
                    let cx = px as f64 + 0.5;
                    let w0 =
                        ((s[1].0 - cx) * (s[2].1 - cy) - (s[2].0 - cx) * (s[1].1 - cy)) * inv_area;
                    let w1 =
                        ((s[2].0 - cx) * (s[0].1 - cy) - (s[0].0 - cx) * (s[2].1 - cy)) * inv_area;
                    let w2 = 1.0 - w0 - w1;
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    let iz = w0 * inv_z[0] + w1 * inv_z[1] + w2 * inv_z[2];
                    let z = (1.0 / iz) as f32;
                    let i = py * self.w + px;
                    if z < self.depth[i] {
                        self.depth[i] = z;
                        self.tri[i] = t.index;
                        let f = |k: usize| {
                            ((w0 * attr[0][k] as f64 * inv_z[0]
                                + w1 * attr[1][k] as f64 * inv_z[1]
                                + w2 * attr[2][k] as f64 * inv_z[2])
                                / iz) as f32
                        };
                        self.attr[i] = [f(0), f(1)];
                    }
                }
            }
        }
    }
}

/// A frame's triangles in world coordinates with their materials, plus per-object poses.
pub(super) struct FrameGeometry {
    pub(super) tris: Vec<Tri>,
    pub(super) mover_poses: Vec<Isometry3<f64>>,
}

pub(super) fn frame_geometry(scene: &Scene, time: f64) -> FrameGeometry {
    let mut tris = scene.statics.tris.clone();
    let mut mover_poses = Vec::with_capacity(scene.movers.len());
    for m in &scene.movers {
        let pose = m.pose(&scene.route, time);
        for t in &m.local.tris {
            let v = t.v.map(|p| (pose * Point3::from(p)).coords);
            tris.push(Tri {
                v,
                attr: t.attr,
                material: t.material,
            });
        }
        mover_poses.push(pose);
    }
    FrameGeometry { tris, mover_poses }
}

pub(super) fn render(cam: &Camera, geo: &FrameGeometry, w: usize, h: usize) -> Raster {
    let mut r = Raster::new(w, h);
    let max_dist = 600.0;
    for (i, t) in geo.tris.iter().enumerate() {
        let p = t.v.map(|v| cam.inv * Point3::from(v)).map(|q| q.coords);
        if p.iter().all(|q| q.x < NEAR) || p.iter().all(|q| q.x > max_dist) {
            continue;
        }
        // Off to one side of the view: all three beyond the same side plane.
        let tx = (cam.k.width as f64 / 2.0) / cam.k.fx * 1.05;
        let ty = (cam.k.height as f64 / 2.0) / cam.k.fy * 1.05;
        if p.iter().all(|q| q.y > q.x * tx + 0.01)
            || p.iter().all(|q| -q.y > q.x * tx + 0.01)
            || p.iter().all(|q| q.z > q.x * ty + 0.01)
            || p.iter().all(|q| -q.z > q.x * ty + 0.01)
        {
            continue;
        }
        r.draw(
            cam,
            &CamTri {
                p,
                attr: t.attr,
                index: i as u32,
            },
        );
    }
    r
}
