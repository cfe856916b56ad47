//! Shading: seeded value noise, light (sky, sun with shadows, street lamps, reflections of
//! the sky on wet and glazed surfaces), fog and the sky with its clouds and sun. The
//! textures themselves are [`super::textures`].

use nalgebra::Vector3;

use super::light::ShadowMap;
use super::mesh::Material;
use super::noise::{noise2, smooth_band};
use super::scene::Scene;
use super::style::TownStyle;
use super::textures::surface;
use super::towns::TimeOfDay;

pub(super) struct Shaded {
    pub(super) color: [f32; 3],
    pub(super) class: u8,
}

/// What lights a frame: the shadow map, the lamps near the camera, the camera's position.
pub(super) struct FrameLight {
    pub(super) shadows: Option<ShadowMap>,
    pub(super) lamps: Vec<Vector3<f64>>,
    pub(super) eye: Vector3<f64>,
}

/// The colour and class of a surface point: its texture ([`surface`]) lit by the sky, the
/// sun (with shadows) and the street lamps, mirroring the sky where wet or glazed, in fog.
pub(super) fn shade(
    scene: &Scene,
    light: &FrameLight,
    m: &Material,
    world: &Vector3<f64>,
    normal: &Vector3<f64>,
    attr: [f32; 2],
    dist: f64,
) -> Shaded {
    let st = &scene.style;
    let surf = surface(scene, m, world, normal, attr);
    let sun = Vector3::new(st.sun_dir[0], st.sun_dir[1], st.sun_dir[2]);
    let cos = normal.dot(&sun);
    let mut direct = st.sun * cos.max(0.0) as f32;
    if direct > 0.0 {
        if let Some(map) = &light.shadows {
            direct *= map.lit(world, map.bias(cos));
        }
    }
    // The sky lights upward faces more than downward ones.
    let sky = st.ambient * (0.8 + 0.2 * normal.z as f32);
    let mut lamp = 0.0f32;
    for l in &light.lamps {
        let to = l - world;
        let d2 = to.norm_squared();
        if d2 < 900.0 {
            let facing = (normal.dot(&to) / d2.sqrt()).max(0.15) as f32;
            lamp += st.street_lights * 5.0 * facing / (d2 as f32 + 6.0);
        }
    }
    const LAMP: [f32; 3] = [1.0, 0.78, 0.5];
    let view = (world - light.eye).normalize();
    let mirror = if surf.mirror > 0.0 {
        let r = view - normal * (2.0 * view.dot(normal));
        let fresnel = 0.35 + 0.65 * (1.0 - view.dot(normal).abs() as f32).powi(3);
        Some((sky_color(st, &r, scene.noise_seed), surf.mirror * fresnel))
    } else {
        None
    };
    let fog = 1.0 - (-(dist as f32) / st.fog_distance).exp();
    let mut out = [0f32; 3];
    for c in 0..3 {
        let mut lit = surf.color[c]
            * (sky * st.ambient_tint[c] + direct * st.sun_tint[c] + lamp * LAMP[c])
            + surf.emit[c] * st.lit_windows.max(0.0).sqrt();
        if let Some((r, k)) = mirror {
            lit += (r[c] - lit) * k.min(1.0);
        }
        out[c] = lit + (st.fog_color[c] - lit) * fog;
    }
    Shaded {
        color: out,
        class: surf.class,
    }
}

/// The sky in world direction `dir_world`: a gradient from the horizon to the zenith,
/// clouds drawn at the style's cover, the sun's glow and disc.
pub(super) fn sky_color(style: &TownStyle, dir_world: &Vector3<f64>, seed: u32) -> [f32; 3] {
    let d = dir_world.normalize();
    let elev = d.z.max(0.0).sqrt() as f32;
    let sun = Vector3::new(style.sun_dir[0], style.sun_dir[1], style.sun_dir[2]);
    let cos = d.dot(&sun).max(0.0) as f32;
    let day = style.time != TimeOfDay::Night;
    let glow = if day { cos.powi(16) * 0.35 } else { 0.0 };
    let mut c = [0, 1, 2]
        .map(|c| style.sky_horizon[c] + (style.sky_top[c] - style.sky_horizon[c]) * elev + glow);
    if d.z > 0.01 && style.clouds > 0.0 {
        let (u, v) = (d.x / (d.z + 0.1), d.y / (d.z + 0.1));
        let n =
            0.65 * noise2(u * 1.2, v * 1.2, seed ^ 51) + 0.35 * noise2(u * 3.1, v * 3.1, seed ^ 53);
        let cover = smooth_band(n as f64, 1.05 - style.clouds as f64, 9.0, 0.25);
        let bright = (style.ambient + 0.6 * style.sun).min(1.1);
        let cloud = [0.93, 0.93, 0.95].map(|v| v * bright * (0.8 + 0.2 * n));
        let fade = (d.z as f32 * 6.0).min(1.0);
        for i in 0..3 {
            c[i] += (cloud[i] - c[i]) * cover * 0.9 * fade;
        }
    }
    if day && cos > 0.9995 {
        c = [1.0; 3];
    }
    c.map(|v| v.clamp(0.0, 1.0))
}
