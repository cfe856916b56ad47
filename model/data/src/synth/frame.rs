//! One frame from two renderings: the RGB image (shaded with the frame's shadows and lamps,
//! then the camera effects), class ids and depth of the current pose, and optical flow from
//! each pixel's 3D point back into the previous one, checked against the previous depth
//! buffer for occlusions.

use image::{Rgb, RgbImage};
use nalgebra::Point3;

use super::config::SynthFrame;
use super::effects;
use super::light::{lamps_near, ShadowMap};
use super::render::{frame_geometry, render, Camera, FrameGeometry, Raster, NEAR, SKY};
use super::scene::Scene;
use super::shade::{shade, sky_color, FrameLight};
use crate::carla::{Intrinsics, DEPTH_FAR_PLANE_M};
use crate::palette::ids;
use crate::{DepthMap, FlowField};

/// Everything rendered for one camera pose, before flow.
pub(super) struct Rendered {
    pub(super) raster: Raster,
    pub(super) camera: Camera,
    pub(super) geo: FrameGeometry,
}

pub(super) fn render_frame(scene: &Scene, k: Intrinsics, time: f64) -> Rendered {
    let camera = Camera::new(k, scene.camera_pose(time));
    let geo = frame_geometry(scene, time);
    let raster = render(&camera, &geo, k.width, k.height);
    Rendered {
        raster,
        camera,
        geo,
    }
}

pub(super) fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Frame `frame` from the renderings of its pose (`cur`) and the previous one (`prev`).
pub(super) fn finish_frame(
    scene: &Scene,
    cur: &Rendered,
    prev: &Rendered,
    frame: u32,
) -> SynthFrame {
    let (w, h) = (cur.raster.w, cur.raster.h);
    let n = w * h;
    let mut linear = vec![[0f32; 3]; n];
    let light = FrameLight {
        shadows: ShadowMap::build(scene, &cur.geo, &cur.camera.pose, w),
        lamps: lamps_near(scene, &cur.camera.pose),
        eye: cur.camera.pose.translation.vector,
    };
    let mut class_ids = vec![0u8; n];
    let mut depth = vec![0f32; n];
    let mut flow = vec![0f32; 2 * n];
    let mut valid = vec![0u8; n];
    let mut moving = vec![0u8; n];
    let cam = &cur.camera;
    let pcam = &prev.camera;
    for py in 0..h {
        for px in 0..w {
            let i = py * w + px;
            let (u, v) = (px as f64 + 0.5, py as f64 + 0.5);
            let ray = cam.ray(u, v);
            let ti = cur.raster.tri[i];
            let (color, class, prev_uvz) = if ti == SKY {
                let dir_world = cam.pose.rotation * ray;
                let dir_prev = pcam.inv.rotation * dir_world;
                let pv = if dir_prev.x > 1e-6 {
                    Some(pcam.project_cam(&dir_prev)).map(|(a, b, _)| (a, b, f64::INFINITY))
                } else {
                    None
                };
                depth[i] = DEPTH_FAR_PLANE_M;
                (
                    sky_color(&scene.style, &dir_world, scene.noise_seed),
                    ids::SKY,
                    pv,
                )
            } else {
                let tri = &cur.geo.tris[ti as usize];
                let mat = &scene.materials[tri.material as usize];
                let z = cur.raster.depth[i] as f64;
                depth[i] = z as f32;
                let world = (cam.pose * Point3::from(ray * z)).coords;
                let mut normal = (tri.v[1] - tri.v[0])
                    .cross(&(tri.v[2] - tri.v[0]))
                    .normalize();
                if normal.dot(&(cam.pose.translation.vector - world)) < 0.0 {
                    normal = -normal;
                }
                let sh = shade(
                    scene,
                    &light,
                    mat,
                    &world,
                    &normal,
                    cur.raster.attr[i],
                    ray.norm() * z,
                );
                let world_prev = if mat.object > 0 {
                    moving[i] = 1;
                    let o = mat.object as usize - 1;
                    prev.geo.mover_poses[o]
                        * (cur.geo.mover_poses[o].inverse() * Point3::from(world))
                } else {
                    Point3::from(world)
                };
                let pc = pcam.inv * world_prev;
                let pv = if pc.x > NEAR {
                    Some(pcam.project_cam(&pc.coords))
                } else {
                    None
                };
                (sh.color, sh.class, pv)
            };
            linear[i] = color;
            class_ids[i] = class;
            if let Some((pu, pv, pz)) = prev_uvz {
                flow[i] = (u - pu) as f32;
                flow[n + i] = (v - pv) as f32;
                // Visible in the previous frame: inside it, and its depth there is this point's.
                let (qx, qy) = (pu.floor(), pv.floor());
                if qx >= 0.0 && qy >= 0.0 && (qx as usize) < w && (qy as usize) < h {
                    let j = qy as usize * w + qx as usize;
                    let ok = if pz.is_infinite() {
                        prev.raster.tri[j] == SKY
                    } else {
                        let dz = (prev.raster.depth[j] as f64 - pz).abs();
                        dz <= 0.03 * pz + 0.05
                    };
                    valid[i] = ok as u8;
                }
            }
        }
    }
    effects::apply(
        &mut linear,
        w,
        h,
        &scene.style,
        cam,
        frame,
        scene.noise_seed,
    );
    let rgb_img = RgbImage::from_fn(w as u32, h as u32, |x, y| {
        Rgb(linear[y as usize * w + x as usize].map(to_u8))
    });
    SynthFrame {
        rgb: rgb_img,
        class_ids,
        depth: DepthMap {
            width: w,
            height: h,
            data: depth,
        },
        flow: FlowField {
            width: w,
            height: h,
            data: flow,
        },
        flow_valid: valid,
        moving,
        camera_to_world: cam.pose,
    }
}
