//! A procedural generator of CARLA-like driving sequences with exact ground truth.
//!
//! Each sequence is a road (turns and hills) through a town: road with lane markings,
//! sidewalks with curbs, box buildings with windows, walls, fences, street-light poles,
//! traffic lights and signs, trees and bushes, terrain, sky, parked and moving vehicles and
//! pedestrians. A camera on a car drives the road; a quarter of the routes start straight,
//! the others open with a town bend or an intersection turn ([`Manoeuvre`]) placed so that
//! even a 20-frame sequence turns. A z-buffer rasteriser renders RGB, class
//! ids and planar depth; optical flow comes from each pixel's 3D point, the camera's motion
//! and the object's own motion, checked against the previous frame's depth buffer to mark
//! occlusions. Every town has its own character (palette, building heights, vegetation,
//! road layout, time of day, fog) derived from its number, and each sequence varies it
//! ([`sequence_style`]: time of day, sun, fog and colours), as CARLA recordings of one town
//! differ in weather. Everything is seeded: the same (seed, town, sequence) gives the same
//! bytes.
//!
//! Frames are written in the dataset layout read by [`crate::carla`]: `img_NNN.png`,
//! `segmentation_NNN.png` (tag = class + 1 in red), `depth_NNN.png` (CARLA's packing),
//! `flow_NNN.npy` (`[2,H,W]`), `meta.pkl` (a real pickle: CARLA left-handed camera-to-world
//! `extrinsics` as float64 numpy arrays, `intrinsics`, `fov`), plus `flow_valid_NNN.png`
//! (255 where the flow is valid, 0 where the point was occluded or out of view in the
//! previous frame; the reader ignores it unless asked).

use std::path::{Path, PathBuf};

use image::{GrayImage, Rgb, RgbImage};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::carla::{self, carla_to_rep103, encode_depth_rgb, Intrinsics, DEPTH_FAR_PLANE_M};
use crate::npy::{self, NpyDtype};
use crate::palette::{carla_tag_from_class, ids};
use crate::pickle::{self, NdArray, Value};
use crate::{DataError, DepthMap, FlowField};

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    pub width: usize,
    pub height: usize,
    pub frames: usize,
    /// Frames per second (the time step between frames).
    pub fps: f64,
    pub hfov_deg: f64,
    /// Element type of the flow files.
    pub flow_dtype: NpyDtype,
    /// Also write `flow_valid_NNN.png`.
    pub write_flow_valid: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            width: 1024,
            height: 512,
            frames: 20,
            fps: 10.0,
            hfov_deg: carla::DEFAULT_HFOV_DEG,
            flow_dtype: NpyDtype::F32,
            write_flow_valid: true,
        }
    }
}

/// One generated frame.
#[derive(Debug, Clone)]
pub struct SynthFrame {
    pub rgb: RgbImage,
    /// Row-major class ids.
    pub class_ids: Vec<u8>,
    pub depth: DepthMap,
    /// Flow from the previous frame (frame 0: from the camera's pose one step earlier).
    pub flow: FlowField,
    /// Per pixel: 1 where the flow's source point was visible in the previous frame.
    pub flow_valid: Vec<u8>,
    /// Per pixel: 1 on objects that move by themselves (vehicles, pedestrians).
    pub moving: Vec<u8>,
    /// Camera body pose (x forward, y left, z up) in the generator's right-handed world.
    pub camera_to_world: Isometry3<f64>,
}

/// A generated sequence.
#[derive(Debug, Clone)]
pub struct SynthSequence {
    pub town: u32,
    pub index: u32,
    pub frames: Vec<SynthFrame>,
    pub intrinsics: Intrinsics,
    /// Per frame, CARLA's left-handed camera-to-world matrix (what `meta.pkl` stores).
    pub extrinsics_carla: Vec<nalgebra::Matrix4<f64>>,
    /// The sequence's look: its town's, varied per sequence ([`sequence_style`]).
    pub style: TownStyle,
    /// What the ego car does at the start of the route.
    pub manoeuvre: Manoeuvre,
}

// ---------------------------------------------------------------------------------------
// Town looks

/// Time of day of a town.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeOfDay {
    Noon,
    Afternoon,
    Sunset,
    Dusk,
}

/// The look and layout of a town.
#[derive(Debug, Clone, PartialEq)]
pub struct TownStyle {
    pub name: String,
    pub time: TimeOfDay,
    pub weather: &'static str,
    pub sun_dir: [f64; 3],
    pub sun: f32,
    pub ambient: f32,
    pub sky_top: [f32; 3],
    pub sky_horizon: [f32; 3],
    pub fog_color: [f32; 3],
    /// Distance (m) at which fog hides 63 % of the colour.
    pub fog_distance: f32,
    pub road: [f32; 3],
    pub sidewalk: [f32; 3],
    pub terrain: [f32; 3],
    pub buildings: Vec<[f32; 3]>,
    pub wall: [f32; 3],
    pub foliage: [f32; 3],
    pub building_height: (f64, f64),
    pub building_prob: f64,
    pub tree_prob: f64,
    pub lanes_per_side: usize,
    pub parking: bool,
    pub curviness: f64,
    pub hill_amplitude: f64,
    pub yellow_center: bool,
}

fn rgb(r: u8, g: u8, b: u8) -> [f32; 3] {
    [r as f32 / 255.0, g as f32 / 255.0, b as f32 / 255.0]
}

fn jitter(rng: &mut ChaCha8Rng, c: [f32; 3], amount: f32) -> [f32; 3] {
    let k = 1.0 + rng.random_range(-amount..amount);
    c.map(|v| (v * k + rng.random_range(-amount..amount) * 0.3).clamp(0.0, 1.0))
}

/// The look of a town: fixed character per CARLA town number, varied by a town seed.
pub fn town_style(town: u32) -> TownStyle {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5ce7_e000 + town as u64);
    // (time, weather, sky top, horizon, building height range, building prob, tree prob,
    //  lanes, parking, curviness, hills, yellow centre line, fog distance)
    let (time, weather, top, horizon, bh, bp, tp, lanes, parking, curvy, hills, yellow, fog) =
        match town {
            1 => (
                TimeOfDay::Noon,
                "ClearNoon",
                rgb(70, 130, 200),
                rgb(190, 210, 230),
                (6.0, 14.0),
                0.8,
                0.5,
                1,
                true,
                0.3,
                1.0,
                true,
                900.0,
            ),
            2 => (
                TimeOfDay::Afternoon,
                "CloudyNoon",
                rgb(130, 145, 165),
                rgb(200, 205, 210),
                (5.0, 12.0),
                0.8,
                0.6,
                1,
                true,
                0.35,
                1.0,
                false,
                600.0,
            ),
            3 => (
                TimeOfDay::Noon,
                "ClearNoon",
                rgb(60, 120, 210),
                rgb(180, 205, 235),
                (10.0, 40.0),
                0.9,
                0.25,
                2,
                true,
                0.4,
                4.0,
                true,
                1200.0,
            ),
            4 => (
                TimeOfDay::Sunset,
                "ClearSunset",
                rgb(60, 80, 150),
                rgb(240, 170, 110),
                (5.0, 15.0),
                0.3,
                0.7,
                2,
                false,
                0.6,
                8.0,
                true,
                1000.0,
            ),
            5 => (
                TimeOfDay::Afternoon,
                "WetCloudyNoon",
                rgb(110, 120, 140),
                rgb(170, 175, 185),
                (8.0, 25.0),
                0.9,
                0.3,
                2,
                true,
                0.2,
                1.5,
                false,
                450.0,
            ),
            6 => (
                TimeOfDay::Noon,
                "ClearNoon",
                rgb(80, 140, 215),
                rgb(200, 220, 240),
                (4.0, 10.0),
                0.35,
                0.4,
                2,
                false,
                0.25,
                0.5,
                true,
                1500.0,
            ),
            7 => (
                TimeOfDay::Afternoon,
                "SoftRainNoon",
                rgb(120, 130, 130),
                rgb(180, 185, 180),
                (4.0, 9.0),
                0.35,
                0.9,
                1,
                false,
                0.7,
                6.0,
                false,
                300.0,
            ),
            10 => (
                TimeOfDay::Dusk,
                "ClearSunset",
                rgb(40, 50, 100),
                rgb(210, 140, 120),
                (15.0, 45.0),
                0.95,
                0.3,
                2,
                true,
                0.3,
                1.0,
                true,
                800.0,
            ),
            _ => {
                let t = [TimeOfDay::Noon, TimeOfDay::Afternoon, TimeOfDay::Sunset]
                    [rng.random_range(0..3)];
                (
                    t,
                    "ClearNoon",
                    rgb(70, 130, 200),
                    rgb(190, 210, 230),
                    (5.0, 25.0),
                    0.7,
                    0.5,
                    1 + rng.random_range(0..2),
                    true,
                    0.4,
                    3.0,
                    rng.random_bool(0.5),
                    800.0,
                )
            }
        };
    let (elev, sun, ambient) = sun_of(time);
    let az = rng.random_range(0.0..std::f64::consts::TAU);
    let (se, ce) = elev.to_radians().sin_cos();
    let warm = matches!(time, TimeOfDay::Sunset | TimeOfDay::Dusk);
    let base_buildings = [
        rgb(150, 140, 130),
        rgb(180, 170, 150),
        rgb(120, 110, 105),
        rgb(200, 195, 185),
        rgb(140, 150, 160),
        rgb(170, 120, 100),
    ];
    let buildings = (0..4)
        .map(|_| {
            let pick = base_buildings[rng.random_range(0..base_buildings.len())];
            jitter(&mut rng, pick, 0.12)
        })
        .collect();
    let tint = |c: [f32; 3]| {
        if warm {
            [c[0] * 1.05, c[1] * 0.92, c[2] * 0.85]
        } else {
            c
        }
    };
    TownStyle {
        name: carla::town_dir_name(town),
        time,
        weather,
        sun_dir: [ce * az.cos(), ce * az.sin(), se],
        sun,
        ambient,
        sky_top: top,
        sky_horizon: horizon,
        fog_color: horizon,
        fog_distance: fog,
        road: tint(jitter(&mut rng, rgb(85, 85, 90), 0.1)),
        sidewalk: tint(jitter(&mut rng, rgb(175, 170, 165), 0.1)),
        terrain: tint(jitter(&mut rng, rgb(110, 130, 70), 0.15)),
        buildings,
        wall: jitter(&mut rng, rgb(160, 150, 140), 0.15),
        foliage: jitter(&mut rng, rgb(60, 105, 40), 0.2),
        building_height: bh,
        building_prob: bp,
        tree_prob: tp,
        lanes_per_side: lanes,
        parking,
        curviness: curvy,
        hill_amplitude: hills,
        yellow_center: yellow,
    }
}

/// Sun elevation (degrees), sun and ambient light of a time of day.
fn sun_of(time: TimeOfDay) -> (f64, f32, f32) {
    match time {
        TimeOfDay::Noon => (60.0, 0.85, 0.45),
        TimeOfDay::Afternoon => (35.0, 0.6, 0.55),
        TimeOfDay::Sunset => (10.0, 0.75, 0.35),
        TimeOfDay::Dusk => (4.0, 0.35, 0.3),
    }
}

/// The look of one sequence: its town's character, varied as CARLA's weather and time of day
/// vary between recordings of a town. Half the sequences keep the town's time of day, the
/// others draw one of the four; the sun's direction and strength, the fog, the sky and every
/// surface colour are jittered. So each training town is seen at noon, in the afternoon, at
/// sunset and at dusk, and no look of the test town is new to a network trained on the
/// others (domain randomisation; the test town itself is never trained on).
pub fn sequence_style(town: u32, rng: &mut ChaCha8Rng) -> TownStyle {
    let mut st = town_style(town);
    if rng.random_bool(0.5) {
        let time = [
            TimeOfDay::Noon,
            TimeOfDay::Afternoon,
            TimeOfDay::Sunset,
            TimeOfDay::Dusk,
        ][rng.random_range(0..4)];
        if time != st.time {
            let (top, horizon, weather) = match time {
                TimeOfDay::Noon => (rgb(70, 130, 205), rgb(190, 210, 232), "ClearNoon"),
                TimeOfDay::Afternoon => (rgb(125, 135, 150), rgb(190, 195, 200), "CloudyNoon"),
                TimeOfDay::Sunset => (rgb(60, 80, 150), rgb(240, 170, 110), "ClearSunset"),
                TimeOfDay::Dusk => (rgb(40, 50, 100), rgb(210, 140, 120), "ClearSunset"),
            };
            let warm = |t: TimeOfDay| matches!(t, TimeOfDay::Sunset | TimeOfDay::Dusk);
            // Undo or apply the warm tint that town_style bakes into the ground colours.
            let tint: [f32; 3] = match (warm(st.time), warm(time)) {
                (false, true) => [1.05, 0.92, 0.85],
                (true, false) => [1.0 / 1.05, 1.0 / 0.92, 1.0 / 0.85],
                _ => [1.0; 3],
            };
            for c in [&mut st.road, &mut st.sidewalk, &mut st.terrain] {
                *c = [0, 1, 2].map(|i| (c[i] * tint[i]).clamp(0.0, 1.0));
            }
            st.time = time;
            st.weather = weather;
            st.sky_top = top;
            st.sky_horizon = horizon;
            let (_, sun, ambient) = sun_of(time);
            st.sun = sun;
            st.ambient = ambient;
        }
    }
    let (elev, _, _) = sun_of(st.time);
    let elev = (elev + rng.random_range(-5.0..5.0)).clamp(2.0, 80.0);
    let az = rng.random_range(0.0..std::f64::consts::TAU);
    let (se, ce) = elev.to_radians().sin_cos();
    st.sun_dir = [ce * az.cos(), ce * az.sin(), se];
    st.sun *= rng.random_range(0.75..1.25);
    st.ambient *= rng.random_range(0.8..1.2);
    st.sky_top = jitter(rng, st.sky_top, 0.1);
    st.sky_horizon = jitter(rng, st.sky_horizon, 0.1);
    st.fog_color = st.sky_horizon;
    st.fog_distance = (st.fog_distance * rng.random_range(-0.8f32..0.8).exp()).clamp(200.0, 2000.0);
    for c in [
        &mut st.road,
        &mut st.sidewalk,
        &mut st.terrain,
        &mut st.wall,
        &mut st.foliage,
    ] {
        *c = jitter(rng, *c, 0.12);
    }
    for c in st.buildings.iter_mut() {
        *c = jitter(rng, *c, 0.12);
    }
    st
}

// ---------------------------------------------------------------------------------------
// The road

const LANE_WIDTH: f64 = 3.5;
const PARKING_WIDTH: f64 = 2.3;
const SIDEWALK_WIDTH: f64 = 3.0;
const ROAD_LIFT: f64 = 0.04;
const CURB_HEIGHT: f64 = 0.15;
const CAMERA_HEIGHT: f64 = 1.7;
const ROUTE_STEP: f64 = 1.0;

/// What the ego car does in the first metres of its route, where a 20-frame sequence is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Manoeuvre {
    /// A straight road.
    Straight,
    /// A town bend: radius 40-150 m.
    Bend,
    /// A turn at an intersection: about 90 degrees at a radius just wide enough for the road.
    Turn,
}

/// The curve that the route starts with: it begins `start` metres along the route (the
/// camera starts at 0), turns by `angle` (rad, left positive) at curvature `kappa` (1/m,
/// signed), with linear curvature ramps of `ramp` metres at both ends (a clothoid, as roads
/// are built, so the yaw rate has no step).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Curve {
    start: f64,
    kappa: f64,
    angle: f64,
    ramp: f64,
}

impl Curve {
    /// Arc length of the whole curve.
    fn length(&self) -> f64 {
        self.angle.abs() / self.kappa.abs() + self.ramp
    }

    /// Curvature at arc length `s`: ramp up, hold, ramp down.
    fn kappa_at(&self, s: f64) -> f64 {
        let u = s - self.start;
        let len = self.length();
        if u <= 0.0 || u >= len {
            0.0
        } else if u < self.ramp {
            self.kappa * u / self.ramp
        } else if u > len - self.ramp {
            self.kappa * (len - u) / self.ramp
        } else {
            self.kappa
        }
    }
}

/// A centreline sampled every metre over hilly terrain.
struct Route {
    xy: Vec<[f64; 2]>,
    heading: Vec<f64>,
    /// Signed curvature (1/m, left positive) at each sample.
    kappa: Vec<f64>,
    s_min: f64,
    hills: [f64; 8],
}

impl Route {
    /// A route of `length` metres past the camera: the opening `curve` (if any), then
    /// straights and bends drawn at the town's curviness.
    fn new(rng: &mut ChaCha8Rng, length: f64, style: &TownStyle, curve: Option<Curve>) -> Route {
        let s_min = -40.0;
        let n = ((length - s_min) / ROUTE_STEP) as usize + 2;
        let mut xy = Vec::with_capacity(n);
        let mut heading = Vec::with_capacity(n);
        let mut kappas = Vec::with_capacity(n);
        let (mut x, mut y, mut th) = (0.0, 0.0, rng.random_range(0.0..std::f64::consts::TAU));
        // The random bends start after the opening curve, and not before 20 m: the camera
        // starts on a straight unless the opening curve says otherwise.
        let free_from = curve.map_or(20.0, |c| (c.start + c.length() + 15.0).max(20.0));
        let mut kappa = 0.0;
        let mut seg_left = 0.0;
        for i in 0..n {
            let s = s_min + i as f64 * ROUTE_STEP;
            if s >= free_from && seg_left <= 0.0 {
                seg_left = rng.random_range(30.0..110.0);
                kappa = if rng.random_bool(style.curviness) {
                    let r = rng.random_range(45.0..180.0);
                    if rng.random_bool(0.5) {
                        1.0 / r
                    } else {
                        -1.0 / r
                    }
                } else {
                    0.0
                };
            }
            let k = if s < free_from {
                curve.map_or(0.0, |c| c.kappa_at(s + 0.5 * ROUTE_STEP))
            } else {
                kappa
            };
            xy.push([x, y]);
            heading.push(th);
            kappas.push(k);
            th += k * ROUTE_STEP;
            x += th.cos() * ROUTE_STEP;
            y += th.sin() * ROUTE_STEP;
            if s >= free_from {
                seg_left -= ROUTE_STEP;
            }
        }
        let a = style.hill_amplitude;
        let hills = [
            a * rng.random_range(0.5..1.0),
            rng.random_range(120.0..260.0),
            rng.random_range(0.0..6.3),
            a * rng.random_range(0.2..0.5),
            rng.random_range(60.0..120.0),
            rng.random_range(0.0..6.3),
            rng.random_range(0.0..6.3),
            rng.random_range(0.0..6.3),
        ];
        Route {
            xy,
            heading,
            kappa: kappas,
            s_min,
            hills,
        }
    }

    /// The largest curvature towards side `side` (+1 left, -1 right) over `[s0, s1]`:
    /// positive when that side is the inside of a bend there.
    fn inner_curvature(&self, s0: f64, s1: f64, side: f64) -> f64 {
        let last = self.kappa.len() - 1;
        let i0 = (((s0 - self.s_min) / ROUTE_STEP).floor().max(0.0) as usize).min(last);
        let i1 = (((s1 - self.s_min) / ROUTE_STEP).ceil().max(0.0) as usize).min(last);
        self.kappa[i0..=i1]
            .iter()
            .map(|k| k * side)
            .fold(0.0, f64::max)
    }

    /// Whether a straight object spanning `[s0, s1]` along the route, from lateral distance
    /// `near` to `far` on side `side`, stays clear of the road: on the inside of a bend a
    /// straight box bulges towards the road by its sagitta, and past the bend's centre the
    /// offset curve folds over itself.
    fn clear_of_road(&self, s0: f64, s1: f64, side: f64, near: f64, far: f64, gap: f64) -> bool {
        let k = self.inner_curvature(s0 - 2.0, s1 + 2.0, side);
        if k <= 1e-9 {
            return true;
        }
        let radius = 1.0 / k;
        let near_radius = radius - near;
        if radius - far < 2.0 || near_radius <= 0.0 {
            return false;
        }
        let half = 0.5 * (s1 - s0);
        half * half / (2.0 * near_radius) < gap
    }

    fn s_max(&self) -> f64 {
        self.s_min + (self.xy.len() - 2) as f64 * ROUTE_STEP
    }

    /// Terrain height at a world position (smooth rolling hills).
    fn ground(&self, x: f64, y: f64) -> f64 {
        let h = &self.hills;
        h[0] * (x / h[1] + h[2]).sin() * (y / h[1] * 0.8 + h[6]).cos()
            + h[3] * ((x + 0.6 * y) / h[4] + h[5]).sin()
            + 0.2 * h[3] * ((y - 0.4 * x) / 37.0 + h[7]).sin()
    }

    /// Centreline point and heading at arc length `s`.
    fn frame(&self, s: f64) -> ([f64; 2], f64) {
        let f = ((s - self.s_min) / ROUTE_STEP).clamp(0.0, (self.xy.len() - 2) as f64);
        let i = f.floor() as usize;
        let w = f - i as f64;
        let a = self.xy[i];
        let b = self.xy[i + 1];
        let th = self.heading[i] + (self.heading[i + 1] - self.heading[i]) * w;
        ([a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w], th)
    }

    /// World point at arc length `s`, lateral offset `d` (left positive), `lift` above ground.
    fn point(&self, s: f64, d: f64, lift: f64) -> Vector3<f64> {
        let (c, th) = self.frame(s);
        let x = c[0] - th.sin() * d;
        let y = c[1] + th.cos() * d;
        Vector3::new(x, y, self.ground(x, y) + lift)
    }

    /// Pose on the road at `s`, `d` facing along the road (or against it), pitched with the
    /// slope; `height` above the road surface.
    fn pose(&self, s: f64, d: f64, height: f64, backwards: bool) -> Isometry3<f64> {
        let p = self.point(s, d, ROAD_LIFT + height);
        let (_, th) = self.frame(s);
        let ahead = self.point(s + 1.0, d, 0.0).z - self.point(s - 1.0, d, 0.0).z;
        let pitch = -(ahead / 2.0).atan();
        let yaw = if backwards {
            th + std::f64::consts::PI
        } else {
            th
        };
        let pitch = if backwards { -pitch } else { pitch };
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
        Isometry3::from_parts(Translation3::from(p), rot)
    }
}

// ---------------------------------------------------------------------------------------
// Geometry

/// How a surface is textured.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Tex {
    Plain,
    /// The road ribbon: attributes are (s, d).
    Road,
    Sidewalk,
    Terrain,
    Building,
    Wall,
    Fence,
    Foliage,
}

#[derive(Debug, Clone, Copy)]
struct Material {
    class: u8,
    color: [f32; 3],
    tex: Tex,
    /// Index of the moving object + 1, 0 when static.
    object: u16,
}

#[derive(Debug, Clone, Copy)]
struct Tri {
    v: [Vector3<f64>; 3],
    attr: [[f32; 2]; 3],
    material: u32,
}

#[derive(Default)]
struct Mesh {
    tris: Vec<Tri>,
}

impl Mesh {
    fn tri(&mut self, a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>, material: u32) {
        self.tris.push(Tri {
            v: [a, b, c],
            attr: [[0.0; 2]; 3],
            material,
        });
    }

    fn quad(
        &mut self,
        a: Vector3<f64>,
        b: Vector3<f64>,
        c: Vector3<f64>,
        d: Vector3<f64>,
        material: u32,
    ) {
        self.tri(a, b, c, material);
        self.tri(a, c, d, material);
    }

    /// A box standing on `base` (centre of its bottom face), `yaw` about z.
    fn cuboid(
        &mut self,
        base: Vector3<f64>,
        yaw: f64,
        length: f64,
        width: f64,
        height: f64,
        material: u32,
    ) {
        let (s, c) = yaw.sin_cos();
        let fwd = Vector3::new(c, s, 0.0) * (length / 2.0);
        let left = Vector3::new(-s, c, 0.0) * (width / 2.0);
        let up = Vector3::new(0.0, 0.0, height);
        let b = [
            base + fwd + left,
            base - fwd + left,
            base - fwd - left,
            base + fwd - left,
        ];
        let t = b.map(|p| p + up);
        self.quad(b[0], b[1], b[2], b[3], material);
        self.quad(t[0], t[1], t[2], t[3], material);
        for i in 0..4 {
            let j = (i + 1) % 4;
            self.quad(b[i], b[j], t[j], t[i], material);
        }
    }

    /// A vertical prism (pole, trunk) with `sides` faces.
    fn prism(&mut self, base: Vector3<f64>, radius: f64, height: f64, sides: usize, material: u32) {
        let ring = |z: f64| -> Vec<Vector3<f64>> {
            (0..sides)
                .map(|k| {
                    let a = k as f64 / sides as f64 * std::f64::consts::TAU;
                    base + Vector3::new(radius * a.cos(), radius * a.sin(), z)
                })
                .collect()
        };
        let (lo, hi) = (ring(0.0), ring(height));
        for k in 0..sides {
            let j = (k + 1) % sides;
            self.quad(lo[k], lo[j], hi[j], hi[k], material);
        }
        for k in 1..sides - 1 {
            self.tri(hi[0], hi[k], hi[k + 1], material);
        }
    }

    /// An octahedron crown (trees, bushes) centred at `c`.
    fn crown(&mut self, c: Vector3<f64>, rx: f64, rz: f64, material: u32) {
        let pts = [
            c + Vector3::new(rx, 0.0, 0.0),
            c + Vector3::new(0.0, rx, 0.0),
            c + Vector3::new(-rx, 0.0, 0.0),
            c + Vector3::new(0.0, -rx, 0.0),
        ];
        let top = c + Vector3::new(0.0, 0.0, rz);
        let bottom = c - Vector3::new(0.0, 0.0, rz * 0.6);
        for k in 0..4 {
            let j = (k + 1) % 4;
            self.tri(pts[k], pts[j], top, material);
            self.tri(pts[k], pts[j], bottom, material);
        }
    }
}

/// Something that moves by itself: a mesh in its own frame and a path on the road.
struct Mover {
    local: Mesh,
    s0: f64,
    d: f64,
    speed: f64,
    backwards: bool,
    lift: f64,
}

impl Mover {
    fn pose(&self, route: &Route, time: f64) -> Isometry3<f64> {
        let s = self.s0
            + if self.backwards {
                -self.speed * time
            } else {
                self.speed * time
            };
        route.pose(s, self.d, self.lift, self.backwards)
    }
}

struct Scene {
    route: Route,
    statics: Mesh,
    movers: Vec<Mover>,
    materials: Vec<Material>,
    style: TownStyle,
    noise_seed: u32,
    ego_s0: f64,
    ego_d: f64,
    ego_speed: f64,
    road_half: f64,
    manoeuvre: Manoeuvre,
    curve: Option<Curve>,
}

impl Scene {
    fn material(&mut self, class: u8, color: [f32; 3], tex: Tex, object: u16) -> u32 {
        self.materials.push(Material {
            class,
            color,
            tex,
            object,
        });
        (self.materials.len() - 1) as u32
    }

    fn build(rng: &mut ChaCha8Rng, style: TownStyle, cfg: &SynthConfig) -> Scene {
        let dt = 1.0 / cfg.fps;
        let lanes = style.lanes_per_side as f64;
        let road_half = lanes * LANE_WIDTH + if style.parking { PARKING_WIDTH } else { 0.3 };
        let manoeuvre = match rng.random_range(0..100) {
            0..25 => Manoeuvre::Straight,
            25..60 => Manoeuvre::Bend,
            _ => Manoeuvre::Turn,
        };
        // A car slows down to turn at an intersection: 4-8 m/s at a radius of 13-25 m is
        // 10-35 degrees/s of yaw; town bends at 6-12 m/s are 2-17 degrees/s.
        let (ego_speed, radius, angle) = match manoeuvre {
            Manoeuvre::Straight => (rng.random_range(6.0..12.0), f64::INFINITY, 0.0),
            Manoeuvre::Bend => (
                rng.random_range(6.0..12.0),
                rng.random_range(40.0..150.0),
                rng.random_range(0.35..1.2),
            ),
            Manoeuvre::Turn => {
                let min = road_half + SIDEWALK_WIDTH + 1.0;
                (
                    rng.random_range(4.0..8.0),
                    rng.random_range(min..min + 12.0),
                    rng.random_range(1.35..1.75),
                )
            }
        };
        let travel = ego_speed * dt * (cfg.frames as f64 + 1.0);
        let curve = (manoeuvre != Manoeuvre::Straight).then(|| {
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            // Starts a little before the camera or within the first 70 % of a 20-frame drive,
            // so the sequence sees the turn's start, middle or end.
            let drive = ego_speed * dt * 21.0;
            Curve {
                start: rng.random_range(-0.5 * radius * angle..0.7 * drive),
                kappa: sign / radius,
                angle: sign * angle,
                ramp: (0.25 * radius * angle).min(8.0),
            }
        });
        let view = 260.0;
        let route = Route::new(rng, 5.0 + travel + view, &style, curve);
        let mut scene = Scene {
            route,
            statics: Mesh::default(),
            movers: Vec::new(),
            materials: Vec::new(),
            noise_seed: rng.random(),
            ego_s0: 0.0,
            ego_d: -(lanes - 0.5) * LANE_WIDTH,
            ego_speed,
            road_half,
            manoeuvre,
            curve,
            style,
        };
        scene.build_ground();
        scene.build_roadside(rng);
        scene.build_traffic(rng, travel);
        scene
    }

    fn build_ground(&mut self) {
        let road = self.material(ids::ROAD, self.style.road, Tex::Road, 0);
        let sidewalk = self.material(ids::SIDEWALK, self.style.sidewalk, Tex::Sidewalk, 0);
        let terrain = self.material(ids::TERRAIN, self.style.terrain, Tex::Terrain, 0);
        let rh = self.road_half;
        let (s0, s1) = (self.route.s_min, self.route.s_max());
        let r = &self.route;
        let mut mesh = Mesh::default();
        let road_d = [-rh, -rh / 2.0, 0.0, rh / 2.0, rh];
        let mut s = s0;
        while s + ROUTE_STEP <= s1 {
            let s2 = s + 2.0 * ROUTE_STEP;
            for w in road_d.windows(2) {
                let p = [
                    r.point(s, w[0], ROAD_LIFT),
                    r.point(s2, w[0], ROAD_LIFT),
                    r.point(s2, w[1], ROAD_LIFT),
                    r.point(s, w[1], ROAD_LIFT),
                ];
                let a = [
                    [s as f32, w[0] as f32],
                    [s2 as f32, w[0] as f32],
                    [s2 as f32, w[1] as f32],
                    [s as f32, w[1] as f32],
                ];
                mesh.tris.push(Tri {
                    v: [p[0], p[1], p[2]],
                    attr: [a[0], a[1], a[2]],
                    material: road,
                });
                mesh.tris.push(Tri {
                    v: [p[0], p[2], p[3]],
                    attr: [a[0], a[2], a[3]],
                    material: road,
                });
            }
            for side in [-1.0, 1.0] {
                let (di, do_) = (side * rh, side * (rh + SIDEWALK_WIDTH));
                let lift = ROAD_LIFT + CURB_HEIGHT;
                // Curb face, then the sidewalk top; attributes carry (s, d) for the tiles.
                let cf = [
                    r.point(s, di, ROAD_LIFT),
                    r.point(s2, di, ROAD_LIFT),
                    r.point(s2, di, lift),
                    r.point(s, di, lift),
                ];
                mesh.quad(cf[0], cf[1], cf[2], cf[3], sidewalk);
                let p = [
                    r.point(s, di, lift),
                    r.point(s2, di, lift),
                    r.point(s2, do_, lift),
                    r.point(s, do_, lift),
                ];
                let a = [
                    [s as f32, di as f32],
                    [s2 as f32, di as f32],
                    [s2 as f32, do_ as f32],
                    [s as f32, do_ as f32],
                ];
                mesh.tris.push(Tri {
                    v: [p[0], p[1], p[2]],
                    attr: [a[0], a[1], a[2]],
                    material: sidewalk,
                });
                mesh.tris.push(Tri {
                    v: [p[0], p[2], p[3]],
                    attr: [a[0], a[2], a[3]],
                    material: sidewalk,
                });
                // Terrain out to 70 m in steps, never folding over itself on tight bends.
                // On the inside of a bend the strips stop short of the bend's centre.
                let inner = r.inner_curvature(s - 2.0, s2 + 2.0, side);
                let limit = if inner > 1e-9 { 0.92 / inner } else { f64::MAX };
                let mut d_prev = rh + SIDEWALK_WIDTH;
                for d_next in [rh + SIDEWALK_WIDTH + 6.0, 30.0, 50.0, 70.0] {
                    let d_next = d_next.min(limit);
                    if d_next <= d_prev {
                        break;
                    }
                    let (a, b) = (side * d_prev, side * d_next);
                    let q = [
                        r.point(s, a, 0.0),
                        r.point(s2, a, 0.0),
                        r.point(s2, b, 0.0),
                        r.point(s, b, 0.0),
                    ];
                    mesh.quad(q[0], q[1], q[2], q[3], terrain);
                    d_prev = d_next;
                }
            }
            s = s2;
        }
        // The ground inside the opening curve, where the strips above stop: a disc around
        // the bend's centre, under the road's inner edge.
        if let Some((centre, radius)) = self.opening_curve_centre() {
            let n = 32;
            let rim: Vec<Vector3<f64>> = (0..=n)
                .map(|i| {
                    let a = i as f64 / n as f64 * std::f64::consts::TAU;
                    let (x, y) = (centre[0] + radius * a.cos(), centre[1] + radius * a.sin());
                    Vector3::new(x, y, r.ground(x, y))
                })
                .collect();
            let c = Vector3::new(centre[0], centre[1], r.ground(centre[0], centre[1]));
            for w in rim.windows(2) {
                mesh.tri(c, w[0], w[1], terrain);
            }
        }
        self.statics.tris.extend(mesh.tris);
    }

    /// Centre (x, y) and clear radius of the opening curve's inside, for a curve tight
    /// enough that the terrain strips leave its centre open.
    fn opening_curve_centre(&self) -> Option<([f64; 2], f64)> {
        let curve = self.curve?;
        let radius = 1.0 / curve.kappa.abs();
        if radius > 70.0 / 0.92 {
            return None;
        }
        let mid = curve.start + 0.5 * curve.length();
        let p = self.route.point(mid, curve.kappa.signum() * radius, 0.0);
        Some(([p.x, p.y], radius - self.road_half - 0.5))
    }

    fn build_roadside(&mut self, rng: &mut ChaCha8Rng) {
        let rh = self.road_half;
        let style = self.style.clone();
        let pole_mat = self.material(ids::POLE, rgb(110, 110, 115), Tex::Plain, 0);
        let light_mat = self.material(ids::TRAFFIC_LIGHT, rgb(40, 40, 35), Tex::Plain, 0);
        let sign_mat = self.material(ids::TRAFFIC_SIGN, rgb(200, 40, 35), Tex::Plain, 0);
        let wall_mat = self.material(ids::WALL, style.wall, Tex::Wall, 0);
        let fence_mat = self.material(ids::FENCE, rgb(95, 80, 65), Tex::Fence, 0);
        let trunk_mat = self.material(ids::VEGETATION, rgb(90, 70, 50), Tex::Plain, 0);
        let leaf_mat = self.material(ids::VEGETATION, style.foliage, Tex::Foliage, 0);
        let building_mats: Vec<u32> = style
            .buildings
            .iter()
            .map(|&c| self.material(ids::BUILDING, c, Tex::Building, 0))
            .collect();
        let (s_lo, s_hi) = (self.route.s_min + 10.0, self.route.s_max() - 5.0);
        let walk_out = rh + SIDEWALK_WIDTH;
        for side in [-1.0f64, 1.0] {
            // Buildings (or walls/fences and trees where there is none) along the block.
            let mut s = s_lo + rng.random_range(0.0..10.0);
            while s < s_hi {
                let len = rng.random_range(8.0..22.0);
                if rng.random_bool(style.building_prob) {
                    let depth = rng.random_range(8.0..16.0);
                    let setback = rng.random_range(1.5..5.0);
                    let h = rng.random_range(style.building_height.0..style.building_height.1);
                    let d = side * (walk_out + setback + depth / 2.0);
                    let near = walk_out + setback;
                    if !self
                        .route
                        .clear_of_road(s, s + len, side, near, near + depth, setback)
                    {
                        s += len + rng.random_range(0.0..6.0);
                        continue;
                    }
                    let (_, th) = self.route.frame(s + len / 2.0);
                    let mut base = self.route.point(s + len / 2.0, d, 0.0);
                    base.z -= 1.5;
                    let m = building_mats[rng.random_range(0..building_mats.len())];
                    self.statics.cuboid(base, th, len, depth, h + 1.5, m);
                } else {
                    let wall_clear = self.route.clear_of_road(
                        s,
                        s + len,
                        side,
                        walk_out + 0.2,
                        walk_out + 0.6,
                        0.2,
                    );
                    if rng.random_bool(0.6) && wall_clear {
                        let (mat, thick, h) = if rng.random_bool(0.5) {
                            (wall_mat, 0.3, rng.random_range(1.0..2.5))
                        } else {
                            (fence_mat, 0.08, rng.random_range(1.0..1.8))
                        };
                        let d = side * (walk_out + 0.4);
                        let (_, th) = self.route.frame(s + len / 2.0);
                        let mut base = self.route.point(s + len / 2.0, d, 0.0);
                        base.z -= 0.3;
                        self.statics.cuboid(base, th, len, thick, h + 0.3, mat);
                    }
                    let mut t = s;
                    while t < s + len {
                        let off = rng.random_range(2.0..12.0);
                        let tree_clear = self.route.clear_of_road(
                            t - 3.0,
                            t + 3.0,
                            side,
                            walk_out + off - 3.0,
                            walk_out + off + 3.0,
                            1.0,
                        );
                        if !tree_clear {
                            t += rng.random_range(4.0..9.0);
                            continue;
                        }
                        if rng.random_bool(style.tree_prob) {
                            let d = side * (walk_out + off);
                            let base = self.route.point(t, d, -0.2);
                            let h = rng.random_range(2.0..4.0);
                            self.statics.prism(base, 0.2, h + 0.5, 5, trunk_mat);
                            let r = rng.random_range(1.5..3.0);
                            self.statics.crown(
                                base + Vector3::new(0.0, 0.0, h + r * 0.6),
                                r,
                                r * 1.2,
                                leaf_mat,
                            );
                        } else if rng.random_bool(0.3) {
                            let d = side * (walk_out + rng.random_range(1.0..4.0));
                            let base = self.route.point(t, d, -0.1);
                            let r = rng.random_range(0.5..1.1);
                            self.statics.crown(
                                base + Vector3::new(0.0, 0.0, r * 0.5),
                                r,
                                r * 0.8,
                                leaf_mat,
                            );
                        }
                        t += rng.random_range(4.0..9.0);
                    }
                }
                s += len + rng.random_range(0.0..6.0);
            }
            // Street lights, traffic lights and signs on the sidewalk's road edge.
            let mut s = s_lo + rng.random_range(0.0..20.0);
            while s < s_hi {
                let d = side * (rh + 0.5);
                let base = self.route.point(s, d, ROAD_LIFT + CURB_HEIGHT - 0.05);
                match rng.random_range(0..10) {
                    0..=5 => {
                        self.statics
                            .prism(base, 0.12, rng.random_range(6.0..8.0), 6, pole_mat)
                    }
                    6..=7 => {
                        self.statics.prism(base, 0.1, 3.2, 6, pole_mat);
                        let (_, th) = self.route.frame(s);
                        self.statics.cuboid(
                            base + Vector3::new(0.0, 0.0, 3.2),
                            th,
                            0.35,
                            0.35,
                            1.0,
                            light_mat,
                        );
                    }
                    _ => {
                        self.statics.prism(base, 0.05, 2.2, 5, pole_mat);
                        let (_, th) = self.route.frame(s);
                        self.statics.cuboid(
                            base + Vector3::new(0.0, 0.0, 2.2),
                            th,
                            0.06,
                            0.75,
                            0.75,
                            sign_mat,
                        );
                    }
                }
                s += rng.random_range(18.0..40.0);
            }
        }
    }

    fn build_traffic(&mut self, rng: &mut ChaCha8Rng, travel: f64) {
        let rh = self.road_half;
        let lanes = self.style.lanes_per_side as f64;
        let car_colors = [
            rgb(200, 30, 30),
            rgb(30, 60, 160),
            rgb(230, 230, 230),
            rgb(25, 25, 25),
            rgb(120, 120, 125),
            rgb(200, 160, 40),
        ];
        let (s_lo, s_hi) = (self.route.s_min + 15.0, self.route.s_max() - 10.0);
        let add_car = |scene: &mut Scene,
                       rng: &mut ChaCha8Rng,
                       s0: f64,
                       d: f64,
                       speed: f64,
                       backwards: bool| {
            let object = (scene.movers.len() + 1) as u16;
            let color = car_colors[rng.random_range(0..car_colors.len())];
            let body = scene.material(ids::VEHICLES, color, Tex::Plain, object);
            let glass = scene.material(
                ids::VEHICLES,
                [color[0] * 0.4, color[1] * 0.4, color[2] * 0.45],
                Tex::Plain,
                object,
            );
            let (len, wid) = (rng.random_range(3.9..4.9), rng.random_range(1.75..2.0));
            let mut local = Mesh::default();
            local.cuboid(Vector3::new(0.0, 0.0, 0.25), 0.0, len, wid, 0.9, body);
            local.cuboid(
                Vector3::new(-0.2, 0.0, 1.15),
                0.0,
                len * 0.55,
                wid * 0.9,
                0.55,
                glass,
            );
            scene.movers.push(Mover {
                local,
                s0,
                d,
                speed,
                backwards,
                lift: 0.0,
            });
        };
        // Parked cars along the curb.
        if self.style.parking {
            for side in [-1.0, 1.0] {
                let mut s = s_lo + rng.random_range(0.0..8.0);
                while s < s_hi {
                    if rng.random_bool(0.45) {
                        add_car(
                            self,
                            rng,
                            s,
                            side * (rh - PARKING_WIDTH / 2.0),
                            0.0,
                            side > 0.0,
                        );
                    }
                    s += rng.random_range(6.0..14.0);
                }
            }
        }
        // Oncoming traffic in the left lanes, and cars ahead in the ego lane.
        for _ in 0..rng.random_range(2..7) {
            let lane = rng.random_range(0..self.style.lanes_per_side) as f64;
            let s0 = rng.random_range(20.0..s_hi);
            let speed = rng.random_range(5.0..13.0);
            add_car(self, rng, s0, (lane + 0.5) * LANE_WIDTH, speed, true);
        }
        for _ in 0..rng.random_range(0..3) {
            let s0 = rng.random_range(18.0 + travel..(60.0 + travel).min(s_hi));
            let speed = self.ego_speed + rng.random_range(-1.0..2.0);
            add_car(self, rng, s0, self.ego_d, speed, false);
        }
        if lanes > 1.0 {
            for _ in 0..rng.random_range(0..3) {
                let s0 = rng.random_range(12.0..(80.0 + travel).min(s_hi));
                let speed = self.ego_speed + rng.random_range(-3.0..3.0);
                add_car(self, rng, s0, -(lanes - 1.5) * LANE_WIDTH, speed, false);
            }
        }
        // Pedestrians on the sidewalks, walking or standing.
        let clothes = [
            rgb(40, 40, 90),
            rgb(150, 30, 30),
            rgb(60, 60, 60),
            rgb(200, 190, 160),
            rgb(40, 110, 60),
        ];
        for _ in 0..rng.random_range(3..14) {
            let object = (self.movers.len() + 1) as u16;
            let body = self.material(
                ids::PEDESTRIAN,
                clothes[rng.random_range(0..clothes.len())],
                Tex::Plain,
                object,
            );
            let skin = self.material(ids::PEDESTRIAN, rgb(200, 160, 130), Tex::Plain, object);
            let mut local = Mesh::default();
            local.cuboid(Vector3::zeros(), 0.0, 0.3, 0.45, 1.5, body);
            local.cuboid(Vector3::new(0.0, 0.0, 1.5), 0.0, 0.22, 0.2, 0.24, skin);
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let d = side * (rh + rng.random_range(0.6..SIDEWALK_WIDTH - 0.4));
            let speed = if rng.random_bool(0.7) {
                rng.random_range(0.8..1.7)
            } else {
                0.0
            };
            self.movers.push(Mover {
                local,
                s0: rng.random_range(5.0..(120.0 + travel).min(s_hi)),
                d,
                speed,
                backwards: rng.random_bool(0.5),
                lift: CURB_HEIGHT,
            });
        }
    }

    fn camera_pose(&self, time: f64) -> Isometry3<f64> {
        self.route.pose(
            self.ego_s0 + self.ego_speed * time,
            self.ego_d,
            CAMERA_HEIGHT,
            false,
        )
    }
}

// ---------------------------------------------------------------------------------------
// Rendering

const NEAR: f64 = 0.05;
const SKY: u32 = u32::MAX;

struct Raster {
    w: usize,
    h: usize,
    depth: Vec<f32>,
    tri: Vec<u32>,
    attr: Vec<[f32; 2]>,
}

struct Camera {
    k: Intrinsics,
    pose: Isometry3<f64>,
    inv: Isometry3<f64>,
}

impl Camera {
    fn new(k: Intrinsics, pose: Isometry3<f64>) -> Self {
        Camera {
            k,
            pose,
            inv: pose.inverse(),
        }
    }

    /// Projects a camera-frame point: (u, v, depth) in continuous pixel coordinates.
    fn project_cam(&self, p: &Vector3<f64>) -> (f64, f64, f64) {
        (
            self.k.cx - self.k.fx * p.y / p.x,
            self.k.cy - self.k.fy * p.z / p.x,
            p.x,
        )
    }

    /// Camera-frame direction through continuous pixel coordinates (u, v), with x = 1.
    fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new(
            1.0,
            -(u - self.k.cx) / self.k.fx,
            -(v - self.k.cy) / self.k.fy,
        )
    }
}

/// A triangle transformed to the camera frame, before clipping.
struct CamTri {
    p: [Vector3<f64>; 3],
    attr: [[f32; 2]; 3],
    index: u32,
}

/// A clipped triangle: camera-frame vertices and their attributes.
type ClippedTri = ([Vector3<f64>; 3], [[f32; 2]; 3]);

fn clip_near(t: &CamTri) -> Vec<ClippedTri> {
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
    fn new(w: usize, h: usize) -> Self {
        Raster {
            w,
            h,
            depth: vec![f32::INFINITY; w * h],
            tri: vec![SKY; w * h],
            attr: vec![[0.0; 2]; w * h],
        }
    }

    fn draw(&mut self, cam: &Camera, t: &CamTri) {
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
struct FrameGeometry {
    tris: Vec<Tri>,
    mover_poses: Vec<Isometry3<f64>>,
}

fn frame_geometry(scene: &Scene, time: f64) -> FrameGeometry {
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

fn render(cam: &Camera, geo: &FrameGeometry, w: usize, h: usize) -> Raster {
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

// Smooth value noise on a lattice, seeded; deterministic across platforms.
fn hash3(x: i64, y: i64, z: i64, seed: u32) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ seed as u64;
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

fn noise2(x: f64, y: f64, seed: u32) -> f32 {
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

fn smooth_band(x: f64, lo: f64, hi: f64, soft: f64) -> f32 {
    let a = ((x - lo) / soft + 0.5).clamp(0.0, 1.0);
    let b = ((hi - x) / soft + 0.5).clamp(0.0, 1.0);
    (a.min(b)) as f32
}

struct Shaded {
    color: [f32; 3],
    class: u8,
}

fn shade(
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

fn sky_color(style: &TownStyle, dir_world: &Vector3<f64>) -> [f32; 3] {
    let d = dir_world.normalize();
    let elev = d.z.max(0.0).sqrt() as f32;
    let sun = Vector3::new(style.sun_dir[0], style.sun_dir[1], style.sun_dir[2]);
    let glow = (d.dot(&sun).max(0.0) as f32).powi(16) * 0.35;
    [0, 1, 2].map(|c| {
        (style.sky_horizon[c] + (style.sky_top[c] - style.sky_horizon[c]) * elev + glow)
            .clamp(0.0, 1.0)
    })
}

/// Everything rendered for one camera pose, before flow.
struct Rendered {
    raster: Raster,
    camera: Camera,
    geo: FrameGeometry,
}

fn render_frame(scene: &Scene, k: Intrinsics, time: f64) -> Rendered {
    let camera = Camera::new(k, scene.camera_pose(time));
    let geo = frame_geometry(scene, time);
    let raster = render(&camera, &geo, k.width, k.height);
    Rendered {
        raster,
        camera,
        geo,
    }
}

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

fn finish_frame(scene: &Scene, cur: &Rendered, prev: &Rendered) -> SynthFrame {
    let (w, h) = (cur.raster.w, cur.raster.h);
    let n = w * h;
    let mut rgb_img = RgbImage::new(w as u32, h as u32);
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
                (sky_color(&scene.style, &dir_world), ids::SKY, pv)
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
            rgb_img.put_pixel(px as u32, py as u32, Rgb(color.map(to_u8)));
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

fn sequence_seed(seed: u64, town: u32, index: u32) -> u64 {
    let mut h = seed ^ 0x5eed_0000_0000_0000;
    for v in [town as u64, index as u64] {
        h = (h ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        h ^= h >> 29;
    }
    h
}

/// Generates sequence `index` of `town` for `seed`.
pub fn generate_sequence(town: u32, index: u32, seed: u64, cfg: &SynthConfig) -> SynthSequence {
    let mut rng = ChaCha8Rng::seed_from_u64(sequence_seed(seed, town, index));
    let style = sequence_style(town, &mut rng);
    let scene = Scene::build(&mut rng, style.clone(), cfg);
    let k = Intrinsics::from_hfov(cfg.width, cfg.height, cfg.hfov_deg);
    let dt = 1.0 / cfg.fps;
    let mut prev = render_frame(&scene, k, -dt);
    let mut frames = Vec::with_capacity(cfg.frames);
    for t in 0..cfg.frames {
        let cur = render_frame(&scene, k, t as f64 * dt);
        frames.push(finish_frame(&scene, &cur, &prev));
        prev = cur;
    }
    // The generator's world and camera body are right-handed REP-103 frames; the same
    // conjugation (its own inverse) gives CARLA's left-handed matrices.
    let extrinsics_carla = frames
        .iter()
        .map(|f| carla_to_rep103(&f.camera_to_world.to_homogeneous()))
        .collect();
    SynthSequence {
        town,
        index,
        frames,
        intrinsics: k,
        extrinsics_carla,
        style,
        manoeuvre: scene.manoeuvre,
    }
}

fn png_error(path: &Path, e: image::ImageError) -> DataError {
    DataError::Image {
        path: path.to_path_buf(),
        source: e,
    }
}

fn write_png_rgb(path: &Path, w: u32, h: u32, data: &[u8]) -> Result<(), DataError> {
    let file = std::fs::File::create(path).map_err(|e| DataError::io(path, e))?;
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    image::ImageEncoder::write_image(enc, data, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| png_error(path, e))
}

fn write_png_gray(path: &Path, w: u32, h: u32, data: &[u8]) -> Result<(), DataError> {
    let file = std::fs::File::create(path).map_err(|e| DataError::io(path, e))?;
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    );
    image::ImageEncoder::write_image(enc, data, w, h, image::ExtendedColorType::L8)
        .map_err(|e| png_error(path, e))
}

/// Path of a generated frame's flow validity mask.
pub fn flow_valid_path(dir: &Path, frame: usize) -> PathBuf {
    dir.join(format!("flow_valid_{frame:03}.png"))
}

/// Reads a `flow_valid_NNN.png` mask if the sequence has one (generated sequences do).
pub fn read_flow_valid(dir: &Path, frame: usize) -> Result<Option<GrayImage>, DataError> {
    let p = flow_valid_path(dir, frame);
    if !p.is_file() {
        return Ok(None);
    }
    let bytes = std::fs::read(&p).map_err(|e| DataError::io(&p, e))?;
    let img = image::load_from_memory(&bytes).map_err(|e| png_error(&p, e))?;
    Ok(Some(img.into_luma8()))
}

/// Writes a sequence in the dataset layout under `root`; returns its directory.
pub fn write_sequence(
    seq: &SynthSequence,
    root: &Path,
    cfg: &SynthConfig,
) -> Result<PathBuf, DataError> {
    let dir = root
        .join(carla::town_dir_name(seq.town))
        .join(carla::sequence_dir_name(seq.index));
    std::fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
    let (w, h) = (seq.intrinsics.width as u32, seq.intrinsics.height as u32);
    for (t, f) in seq.frames.iter().enumerate() {
        write_png_rgb(&carla::image_path(&dir, t), w, h, f.rgb.as_raw())?;
        let seg: Vec<u8> = f
            .class_ids
            .iter()
            .flat_map(|&c| [carla_tag_from_class(c), 0, 0])
            .collect();
        write_png_rgb(&carla::segmentation_path(&dir, t), w, h, &seg)?;
        let depth: Vec<u8> = f
            .depth
            .data
            .iter()
            .flat_map(|&d| encode_depth_rgb(d))
            .collect();
        write_png_rgb(&carla::depth_path(&dir, t), w, h, &depth)?;
        npy::write_flow_npy(&carla::flow_npy_path(&dir, t), &f.flow, cfg.flow_dtype)?;
        if cfg.write_flow_valid {
            let mask: Vec<u8> = f.flow_valid.iter().map(|&v| v * 255).collect();
            write_png_gray(&flow_valid_path(&dir, t), w, h, &mask)?;
        }
    }
    let k = seq.intrinsics;
    let meta = Value::Dict(vec![
        (
            Value::Str("extrinsics".into()),
            Value::List(
                seq.extrinsics_carla
                    .iter()
                    .map(|m| {
                        Value::Array(NdArray::f64(
                            vec![4, 4],
                            m.transpose().iter().copied().collect(),
                        ))
                    })
                    .collect(),
            ),
        ),
        (
            Value::Str("intrinsics".into()),
            Value::Array(NdArray::f64(
                vec![3, 3],
                k.matrix().transpose().iter().copied().collect(),
            )),
        ),
        (Value::Str("fov".into()), Value::Float(cfg.hfov_deg)),
        (Value::Str("fps".into()), Value::Float(cfg.fps)),
        (
            Value::Str("town".into()),
            Value::Str(seq.style.name.clone()),
        ),
        (
            Value::Str("weather".into()),
            Value::Str(seq.style.weather.into()),
        ),
        (
            Value::Str("generator".into()),
            Value::Str("scenefilter synth".into()),
        ),
    ]);
    let mp = carla::meta_path(&dir);
    std::fs::write(&mp, pickle::to_bytes(&meta)).map_err(|e| DataError::io(&mp, e))?;
    Ok(dir)
}

/// Generates and writes sequences `0..sequences` of each town, in parallel (rayon);
/// `progress` is called after each sequence. Returns the sequence directories.
pub fn generate_dataset(
    root: &Path,
    towns: &[u32],
    sequences: u32,
    seed: u64,
    cfg: &SynthConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<PathBuf>, DataError> {
    use rayon::prelude::*;
    let jobs: Vec<(u32, u32)> = towns
        .iter()
        .flat_map(|&t| (0..sequences).map(move |i| (t, i)))
        .collect();
    jobs.par_iter()
        .map(|&(town, index)| {
            let seq = generate_sequence(town, index, seed, cfg);
            let dir = write_sequence(&seq, root, cfg)?;
            progress();
            Ok(dir)
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// Motion statistics

/// How much a set of sequences turns: what a pose network can learn rotation from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RotationStats {
    pub sequences: usize,
    /// Frame-to-frame steps counted.
    pub steps: usize,
    /// Mean rotation per step, degrees.
    pub mean_deg: f64,
    /// 90th percentile of the rotation per step, degrees.
    pub p90_deg: f64,
    /// Root mean square of the rotation per step, degrees: the rotational RPE of predicting
    /// no motion.
    pub rms_deg: f64,
    /// Share of sequences whose heading turns by more than 10 degrees from first to last frame.
    pub turning_share: f64,
    /// Mean speed, m/s (translation per step times `fps`).
    pub mean_speed: f64,
}

impl RotationStats {
    /// Statistics of camera trajectories (one `Vec` of poses per sequence, frame 0 first).
    pub fn of_trajectories(trajectories: &[Vec<Isometry3<f64>>], fps: f64) -> RotationStats {
        let mut steps = Vec::new();
        let mut metres = 0.0;
        let mut turning = 0;
        for poses in trajectories {
            for w in poses.windows(2) {
                let m = w[0].inverse() * w[1];
                steps.push(m.rotation.angle().to_degrees());
                metres += m.translation.vector.norm();
            }
            if let (Some(a), Some(b)) = (poses.first(), poses.last()) {
                if (a.inverse() * b).rotation.angle().to_degrees() > 10.0 {
                    turning += 1;
                }
            }
        }
        let n = steps.len().max(1) as f64;
        let mut sorted = steps.clone();
        sorted.sort_by(f64::total_cmp);
        RotationStats {
            sequences: trajectories.len(),
            steps: steps.len(),
            mean_deg: steps.iter().sum::<f64>() / n,
            p90_deg: sorted.get(sorted.len() * 9 / 10).copied().unwrap_or(0.0),
            rms_deg: (steps.iter().map(|a| a * a).sum::<f64>() / n).sqrt(),
            turning_share: turning as f64 / trajectories.len().max(1) as f64,
            mean_speed: metres / n * fps,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Pictures

/// Colour of a flow vector on the usual colour wheel (hue = direction, saturation =
/// magnitude relative to `max_mag`).
pub fn flow_color(u: f32, v: f32, max_mag: f32) -> [u8; 3] {
    let mag = (u * u + v * v).sqrt() / max_mag.max(1e-6);
    let hue = (v.atan2(u) / std::f32::consts::TAU + 1.0).rem_euclid(1.0) * 6.0;
    let s = mag.min(1.0);
    let c = s;
    let x = c * (1.0 - ((hue % 2.0) - 1.0).abs());
    let (r, g, b) = match hue as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = 1.0 - s;
    [r + m, g + m, b + m].map(to_u8)
}

/// A contact sheet of a sequence read by [`carla::read_sequence`]: one row per frame
/// (at most `max_frames`), columns RGB | segmentation (CARLA palette) | depth (log scale,
/// near bright) | flow (colour wheel), each tile `tile_width` wide.
pub fn contact_sheet(seq: &carla::Sequence, max_frames: usize, tile_width: usize) -> RgbImage {
    let (h, w) = seq.size();
    let tw = tile_width.max(8);
    let th = (h * tw / w).max(1);
    let rows = seq.frames.len().min(max_frames.max(1));
    let gap = 2;
    let mut sheet = RgbImage::from_pixel(
        (4 * tw + 3 * gap) as u32,
        (rows * th + (rows.saturating_sub(1)) * gap) as u32,
        Rgb([255, 255, 255]),
    );
    // Colour scale: the 98th percentile of flow magnitudes, so a few huge vectors near the
    // camera do not wash out the rest.
    let mut mags: Vec<f32> = seq
        .frames
        .iter()
        .flat_map(|f| {
            let n = f.flow.width * f.flow.height;
            (0..n)
                .step_by(7)
                .map(move |i| f.flow.data[i].hypot(f.flow.data[n + i]))
        })
        .collect();
    mags.sort_by(f32::total_cmp);
    let max_flow = mags
        .get(mags.len() * 98 / 100)
        .copied()
        .unwrap_or(1.0)
        .max(1.0);
    for (r, f) in seq.frames.iter().take(rows).enumerate() {
        for y in 0..th {
            for x in 0..tw {
                let (sx, sy) = (x * w / tw, y * h / th);
                let i = sy * w + sx;
                let d = f.depth.data[i].max(0.1);
                let dv = 1.0 - (d.ln() - 0.1f32.ln()) / (DEPTH_FAR_PLANE_M.ln() - 0.1f32.ln());
                let tiles = [
                    f.rgb.get_pixel(sx as u32, sy as u32).0,
                    crate::palette::class_color(f.class_ids.as_raw()[i]),
                    [to_u8(dv); 3],
                    flow_color(f.flow.u(sy, sx), f.flow.v(sy, sx), max_flow),
                ];
                for (c, px) in tiles.iter().enumerate() {
                    sheet.put_pixel(
                        (c * (tw + gap) + x) as u32,
                        (r * (th + gap) + y) as u32,
                        Rgb(*px),
                    );
                }
            }
        }
    }
    sheet
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn towns_look_different() {
        let a = town_style(1);
        let b = town_style(10);
        assert_ne!(a.sky_top, b.sky_top);
        assert_ne!(a.time, b.time);
        assert_eq!(town_style(3), town_style(3));
    }

    #[test]
    fn flow_wheel() {
        assert_eq!(flow_color(0.0, 0.0, 1.0), [255, 255, 255]);
        assert_eq!(flow_color(1.0, 0.0, 1.0), [255, 0, 0]);
    }

    #[test]
    fn near_clipping_keeps_the_visible_part() {
        let t = CamTri {
            p: [
                Vector3::new(-1.0, 0.0, 0.0),
                Vector3::new(1.0, 1.0, 0.0),
                Vector3::new(1.0, -1.0, 0.0),
            ],
            attr: [[0.0; 2]; 3],
            index: 0,
        };
        let parts = clip_near(&t);
        assert_eq!(parts.len(), 2);
        assert!(parts
            .iter()
            .all(|(p, _)| p.iter().all(|q| q.x >= NEAR - 1e-12)));
    }
}
