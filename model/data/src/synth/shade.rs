//! Shading: seeded value noise, the surface textures (road markings, sidewalk slabs,
//! windows, foliage), sunlight, fog and the sky.

use nalgebra::Vector3;

use super::color::rgb;
use super::mesh::{Material, Tex};
use super::route::LANE_WIDTH;
use super::scene::Scene;
use super::style::TownStyle;
use super::towns::TimeOfDay;
use crate::palette::ids;

// Smooth value noise on a lattice, seeded; deterministic across platforms.
pub(super) fn hash3(x: i64, y: i64, z: i64, seed: u32) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ seed as u64;
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

pub(super) fn noise2(x: f64, y: f64, seed: u32) -> f32 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    let (fx, fy) = ((x - xf) as f32, (y - yf) as f32);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let a = hash3(xi, yi, 0, seed);
    let b = hash3(xi + 1, yi, 0, seed);
    let c = hash3(xi, yi + 1, 0, seed);
    let d = hash3(xi + 1, yi + 1, 0, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

pub(super) fn smooth_band(x: f64, lo: f64, hi: f64, soft: f64) -> f32 {
    let a = ((x - lo) / soft + 0.5).clamp(0.0, 1.0);
    let b = ((hi - x) / soft + 0.5).clamp(0.0, 1.0);
    (a.min(b)) as f32
}

pub(super) struct Shaded {
    pub(super) color: [f32; 3],
    pub(super) class: u8,
}

pub(super) fn shade(
    scene: &Scene,
    m: &Material,
    world: &Vector3<f64>,
    normal: &Vector3<f64>,
    attr: [f32; 2],
    dist: f64,
) -> Shaded {
    let st = &scene.style;
    let seed = scene.noise_seed;
    let mut color = m.color;
    let mut class = m.class;
    let mut k = 1.0f32;
    match m.tex {
        Tex::Plain => {}
        Tex::Road => {
            let (s, d) = (attr[0] as f64, attr[1] as f64);
            k = 0.92
                + 0.1 * noise2(world.x * 1.5, world.y * 1.5, seed)
                + 0.06 * noise2(world.x * 0.2, world.y * 0.2, seed ^ 7);
            let lanes = st.lanes_per_side as f64;
            let half_w = 0.08;
            let mut line = None;
            if d.abs() < half_w * 1.01 * if st.yellow_center { 2.5 } else { 1.0 } {
                if st.yellow_center {
                    if (d.abs() - 0.12).abs() < half_w {
                        line = Some(rgb(220, 180, 40));
                    }
                } else if (s / 3.0).rem_euclid(2.0) < 1.0 {
                    line = Some(rgb(230, 230, 225));
                }
            }
            for k_lane in 1..(lanes as usize) {
                let off = k_lane as f64 * LANE_WIDTH;
                if (d.abs() - off).abs() < half_w && (s / 3.0).rem_euclid(2.0) < 1.0 {
                    line = Some(rgb(230, 230, 225));
                }
            }
            if (d.abs() - lanes * LANE_WIDTH).abs() < half_w && st.parking {
                line = Some(rgb(230, 230, 225));
            }
            if let Some(c) = line {
                color = c;
                class = ids::ROAD_LINE;
                k = 0.95 + 0.05 * k;
            }
        }
        Tex::Sidewalk => {
            let (s, d) = (attr[0] as f64, attr[1] as f64);
            let grout = 1.0
                - 0.25
                    * (1.0
                        - smooth_band(s.rem_euclid(1.5), 0.06, 1.44, 0.05)
                            * smooth_band(d.abs().rem_euclid(1.5), 0.06, 1.44, 0.05));
            k = grout * (0.93 + 0.1 * noise2(world.x * 0.8, world.y * 0.8, seed ^ 3));
        }
        Tex::Terrain => {
            k = 0.75
                + 0.3 * noise2(world.x * 0.25, world.y * 0.25, seed ^ 11)
                + 0.15 * noise2(world.x * 1.3, world.y * 1.3, seed ^ 13);
        }
        Tex::Building | Tex::Wall | Tex::Fence | Tex::Foliage => {
            let tangent = Vector3::new(-normal.y, normal.x, 0.0);
            let along = if tangent.norm() > 0.3 {
                world.dot(&tangent.normalize())
            } else {
                world.x + world.y
            };
            match m.tex {
                Tex::Building if normal.z.abs() < 0.5 => {
                    let fz = (world.z + 100.0).rem_euclid(3.2);
                    let fa = along.rem_euclid(3.0);
                    let win = smooth_band(fz, 1.0, 2.5, 0.1) * smooth_band(fa, 0.7, 2.3, 0.1);
                    let glass = rgb(60, 75, 95);
                    color = [0, 1, 2].map(|c| color[c] + (glass[c] - color[c]) * win);
                    k = 0.95 + 0.08 * noise2(along * 0.7, world.z * 0.7, seed ^ 17);
                }
                Tex::Wall => {
                    let row = ((world.z + 100.0) / 0.25).floor();
                    let brick = smooth_band((along + row * 0.4).rem_euclid(0.8), 0.03, 0.77, 0.03)
                        * smooth_band((world.z + 100.0).rem_euclid(0.25), 0.02, 0.23, 0.02);
                    k = 0.8 + 0.2 * brick;
                }
                Tex::Fence => {
                    k = 0.7 + 0.3 * smooth_band(along.rem_euclid(0.3), 0.04, 0.26, 0.03);
                }
                Tex::Foliage => {
                    k = 0.7 + 0.45 * noise2(along * 1.2, world.z * 1.2, seed ^ 19);
                }
                _ => {}
            }
        }
    }
    let sun = Vector3::new(st.sun_dir[0], st.sun_dir[1], st.sun_dir[2]);
    let lambert = normal.dot(&sun).max(0.0) as f32;
    let light = st.ambient + st.sun * lambert;
    let fog = 1.0 - (-(dist as f32) / st.fog_distance).exp();
    let warm = matches!(st.time, TimeOfDay::Sunset | TimeOfDay::Dusk);
    let sun_tint = if warm {
        [1.1, 0.9, 0.75]
    } else {
        [1.0, 1.0, 1.0]
    };
    let mut out = [0f32; 3];
    for c in 0..3 {
        let lit = color[c] * k * (st.ambient + (light - st.ambient) * sun_tint[c]);
        out[c] = lit + (st.fog_color[c] - lit) * fog;
    }
    Shaded { color: out, class }
}

pub(super) fn sky_color(style: &TownStyle, dir_world: &Vector3<f64>) -> [f32; 3] {
    let d = dir_world.normalize();
    let elev = d.z.max(0.0).sqrt() as f32;
    let sun = Vector3::new(style.sun_dir[0], style.sun_dir[1], style.sun_dir[2]);
    let glow = (d.dot(&sun).max(0.0) as f32).powi(16) * 0.35;
    [0, 1, 2].map(|c| {
        (style.sky_horizon[c] + (style.sky_top[c] - style.sky_horizon[c]) * elev + glow)
            .clamp(0.0, 1.0)
    })
}
