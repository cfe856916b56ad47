//! The look of a town ([`TownStyle`]): its character ([`super::towns`]) with colours and a
//! sun drawn from the town's number, and the look of one sequence of it
//! ([`sequence_style`]), varied as CARLA's weather and time of day vary between recordings
//! and randomised further (light, weather, textures, camera height, pitch and field of view,
//! camera effects) so that CARLA's look is one more draw of the distribution. The held-out
//! family ([`StyleFamily::Heldout`], module `heldout`) keeps a sequence's layout and redraws
//! its look from palettes, textures and light that training never draws.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::color::{hsv, jitter, rgb};
use super::towns::{town_character, TimeOfDay};
use crate::carla;

pub(super) const CAMERA_HEIGHT: f64 = 1.7;

/// Which family of looks a sequence is drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StyleFamily {
    /// The CARLA-like looks training draws from.
    #[default]
    Carla,
    /// Palettes, textures and light no training sequence draws: a stand-in for a world the
    /// network never saw (module `heldout`).
    Heldout,
}

/// The look and layout of a town.
#[derive(Debug, Clone, PartialEq)]
pub struct TownStyle {
    pub family: StyleFamily,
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
    /// Probability that a building stands at the back of the sidewalk (set back < 0.6 m).
    pub flush_facade_prob: f64,
    pub tree_prob: f64,
    pub lanes_per_side: usize,
    pub parking: bool,
    pub curviness: f64,
    pub hill_amplitude: f64,
    pub yellow_center: bool,
    /// Colour of the sunlight and of the sky's ambient light (multipliers).
    pub sun_tint: [f32; 3],
    pub ambient_tint: [f32; 3],
    /// Cloud cover of the sky, 0..1.
    pub clouds: f32,
    /// Wetness of the ground, 0 (dry) to 1 (rain: dark road, puddles mirroring the sky).
    pub wet: f32,
    /// Strength of the street lamps' light (0 by day).
    pub street_lights: f32,
    /// Share of lit windows (night).
    pub lit_windows: f32,
    pub glass: [f32; 3],
    pub curb: [f32; 3],
    /// Probability of a tree in a pit at the curb, at each place along the street.
    pub street_tree_prob: f64,
    /// Bounds of the distance between those places, metres.
    pub street_tree_gap: (f64, f64),
    /// Bounds of a street tree's scale (1 is a tree of 5-8 m).
    pub street_tree_scale: (f64, f64),
    /// Probability of a hedge or low wall in front of a building.
    pub front_prob: f64,
    /// Probability that a plot is a park (trees, bushes, a fence) instead of a building.
    pub park_prob: f64,
    /// Mean distance between intersections, metres.
    pub crossing_spacing: f64,
    /// Camera height above the road (m), pitch (degrees, down negative) and the factor on
    /// the configured horizontal field of view.
    pub camera_height: f64,
    pub camera_pitch_deg: f64,
    pub hfov_scale: f64,
    /// The ego car's bonnet at the bottom of the image, in this colour.
    pub bonnet: Option<[f32; 3]>,
    /// Camera effects: exposure gain, noise sigma (0..1 units), vignetting strength, blur
    /// sigma (pixels at 512 wide), lens glare strength.
    pub exposure: f32,
    pub noise: f32,
    pub vignette: f32,
    pub blur: f32,
    pub glare: f32,
    /// Facade texture family: 0 plaster with framed windows, 1 brick, 2 glass curtain wall.
    pub facade_kinds: Vec<u8>,
    /// Seed of the held-out look's textures (0 in the CARLA family).
    pub texture_seed: u32,
}

/// The look of a town: fixed character per CARLA town number, varied by a town seed.
pub fn town_style(town: u32) -> TownStyle {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5ce7_e000 + town as u64);
    let t = town_character(town, &mut rng);
    let (elev, sun, ambient) = sun_of(t.time);
    let az = rng.random_range(0.0..std::f64::consts::TAU);
    let (se, ce) = elev.to_radians().sin_cos();
    let warm = matches!(t.time, TimeOfDay::Sunset | TimeOfDay::Dusk);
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
        family: StyleFamily::Carla,
        name: carla::town_dir_name(town),
        time: t.time,
        weather: t.weather,
        sun_dir: [ce * az.cos(), ce * az.sin(), se],
        sun,
        ambient,
        sky_top: t.sky_top,
        sky_horizon: t.sky_horizon,
        fog_color: t.sky_horizon,
        fog_distance: t.fog_distance,
        road: tint(jitter(&mut rng, rgb(85, 85, 90), 0.1)),
        sidewalk: tint(jitter(&mut rng, rgb(175, 170, 165), 0.1)),
        terrain: tint(jitter(&mut rng, rgb(110, 130, 70), 0.15)),
        buildings,
        wall: jitter(&mut rng, rgb(160, 150, 140), 0.15),
        foliage: jitter(&mut rng, rgb(60, 105, 40), 0.2),
        building_height: t.building_height,
        building_prob: t.building_prob,
        flush_facade_prob: 0.4,
        tree_prob: t.tree_prob,
        lanes_per_side: t.lanes_per_side,
        parking: t.parking,
        curviness: t.curviness,
        hill_amplitude: t.hill_amplitude,
        yellow_center: t.yellow_center,
        sun_tint: if warm { [1.1, 0.9, 0.75] } else { [1.0; 3] },
        ambient_tint: [1.0; 3],
        clouds: if t.weather.contains("Cloudy") || t.weather.contains("Rain") {
            0.7
        } else {
            0.25
        },
        wet: if t.weather.contains("Wet") || t.weather.contains("Rain") {
            0.6
        } else {
            0.0
        },
        street_lights: if t.time == TimeOfDay::Dusk { 0.5 } else { 0.0 },
        lit_windows: if t.time == TimeOfDay::Dusk { 0.3 } else { 0.0 },
        glass: jitter(&mut rng, rgb(70, 85, 100), 0.1),
        curb: jitter(&mut rng, rgb(150, 150, 145), 0.08),
        street_tree_prob: (t.tree_prob * 1.1).min(0.85),
        street_tree_gap: (7.0, 14.0),
        street_tree_scale: (0.8, 1.2),
        front_prob: 0.45,
        park_prob: (0.6 * t.tree_prob * (1.0 - t.building_prob) + 0.08).min(0.5),
        crossing_spacing: if t.building_prob > 0.6 { 90.0 } else { 160.0 },
        camera_height: CAMERA_HEIGHT,
        camera_pitch_deg: 0.0,
        hfov_scale: 1.0,
        bonnet: None,
        exposure: 1.0,
        noise: 0.0,
        vignette: 0.0,
        blur: 0.0,
        glare: 0.0,
        facade_kinds: vec![0, 1, 0, 2],
        texture_seed: 0,
    }
}

/// Sun elevation (degrees), sun and ambient light of a time of day.
pub(super) fn sun_of(time: TimeOfDay) -> (f64, f32, f32) {
    match time {
        TimeOfDay::Noon => (60.0, 0.85, 0.45),
        TimeOfDay::Afternoon => (35.0, 0.6, 0.55),
        TimeOfDay::Sunset => (10.0, 0.75, 0.35),
        TimeOfDay::Dusk => (4.0, 0.35, 0.3),
        // The moon: faint and bluish (see `sequence_style`).
        TimeOfDay::Night => (35.0, 0.08, 0.1),
    }
}

/// Sky colours (zenith, horizon) and CARLA weather name of a time of day.
fn sky_of(time: TimeOfDay) -> ([f32; 3], [f32; 3], &'static str) {
    match time {
        TimeOfDay::Noon => (rgb(70, 130, 205), rgb(190, 210, 232), "ClearNoon"),
        TimeOfDay::Afternoon => (rgb(125, 135, 150), rgb(190, 195, 200), "CloudyNoon"),
        TimeOfDay::Sunset => (rgb(60, 80, 150), rgb(240, 170, 110), "ClearSunset"),
        TimeOfDay::Dusk => (rgb(40, 50, 100), rgb(210, 140, 120), "ClearSunset"),
        TimeOfDay::Night => (rgb(8, 10, 22), rgb(40, 38, 50), "ClearNight"),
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
            TimeOfDay::Night,
        ][rng.random_range(0..5)];
        if time != st.time {
            let (top, horizon, weather) = sky_of(time);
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
            st.sun_tint = if warm(time) {
                [1.1, 0.9, 0.75]
            } else {
                [1.0; 3]
            };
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
    randomise(&mut st, rng);
    widen_city(&mut st, rng);
    st
}

/// Wider than the town's own character, so that CARLA's streets are inside the
/// distribution: blocks 1.4-2.8x taller, denser and mostly flush with the sidewalk, and more
/// street trees, on most sequences larger and closer together (CARLA's frames are 31 %
/// building, 14 % vegetation and 8 % sky; the town characters alone gave 15 % building and
/// 22 % sky), and on some sequences facade, glass, foliage and asphalt colours drawn from
/// ranges wider than the town's palette (muted facades of any hue, pale mirrored glass,
/// yellow- to blue-green leaves, asphalt from near black to pale grey).
fn widen_city(st: &mut TownStyle, rng: &mut ChaCha8Rng) {
    let taller = rng.random_range(1.4..2.8);
    st.building_height = (st.building_height.0 * taller, st.building_height.1 * taller);
    st.building_prob = (st.building_prob * rng.random_range(1.2..1.5)).min(0.95);
    st.park_prob *= rng.random_range(0.4..1.0);
    st.street_tree_prob = (st.street_tree_prob + rng.random_range(0.1..0.4)).min(0.9);
    if rng.random_bool(0.6) {
        // Avenues of large trees, closer together, their canopies over the road and in front
        // of the upper storeys.
        let lo = rng.random_range(1.0..1.3);
        st.street_tree_scale = (lo, lo + rng.random_range(0.2..0.5));
        st.street_tree_gap = (rng.random_range(5.0..7.0), rng.random_range(8.0..11.0));
    }
    st.flush_facade_prob = rng.random_range(0.5..0.9);
    if rng.random_bool(0.4) {
        for c in st.buildings.iter_mut() {
            let hue = rng.random_range(0.0..360.0);
            *c = hsv(hue, rng.random_range(0.0..0.4), rng.random_range(0.3..0.92));
        }
    }
    if rng.random_bool(0.35) {
        // Curtain walls of pale glass that mirror the sky.
        let hue = rng.random_range(180.0..225.0);
        st.glass = hsv(hue, rng.random_range(0.1..0.4), rng.random_range(0.45..0.8));
        st.facade_kinds[rng.random_range(0..4)] = 2;
    }
    if rng.random_bool(0.4) {
        let hue = rng.random_range(65.0..150.0);
        st.foliage = hsv(hue, rng.random_range(0.3..0.75), rng.random_range(0.2..0.6));
    }
    if rng.random_bool(0.5) {
        let v = rng.random_range(0.55f32..1.45);
        st.road = st.road.map(|c| (c * v).clamp(0.0, 1.0));
        st.sidewalk = jitter(rng, st.sidewalk, 0.2);
    }
}

/// Domain randomisation beyond CARLA's weathers: light colour, clouds, rain, night lights,
/// facade textures, vegetation density, the camera's mounting and optics, camera effects.
fn randomise(st: &mut TownStyle, rng: &mut ChaCha8Rng) {
    let warmth = rng.random_range(-0.08f32..0.08);
    st.sun_tint = [
        st.sun_tint[0] * (1.0 + warmth),
        st.sun_tint[1],
        st.sun_tint[2] * (1.0 - warmth),
    ];
    st.ambient_tint = [1.0 - 0.5 * warmth, 1.0, 1.0 + 0.5 * warmth];
    st.clouds = (st.clouds + rng.random_range(-0.3f32..0.4)).clamp(0.0, 1.0);
    if rng.random_bool(0.2) {
        // Rain: wet road, overcast light, nearer fog.
        st.wet = rng.random_range(0.5..1.0);
        st.clouds = st.clouds.max(0.7);
        st.sun *= 0.45;
        st.ambient *= 1.1;
        st.fog_distance = st.fog_distance.min(rng.random_range(200.0..500.0));
        st.weather = "WetCloudyNoon";
    } else if rng.random_bool(0.15) {
        st.wet = rng.random_range(0.2..0.6);
    }
    if rng.random_bool(0.08) {
        st.fog_distance = rng.random_range(60.0..150.0);
    }
    if st.time == TimeOfDay::Night {
        st.sun_tint = [0.7, 0.8, 1.1];
        st.fog_color = st.sky_horizon;
        st.street_lights = rng.random_range(0.8..1.2);
        st.lit_windows = rng.random_range(0.2..0.5);
    } else if st.time == TimeOfDay::Dusk {
        st.street_lights = rng.random_range(0.3..0.7);
        st.lit_windows = rng.random_range(0.1..0.3);
    }
    st.glass = jitter(rng, st.glass, 0.15);
    st.curb = jitter(rng, st.curb, 0.08);
    st.facade_kinds = (0..4).map(|_| rng.random_range(0..3)).collect();
    st.street_tree_prob = (st.street_tree_prob * rng.random_range(0.7..1.3)).clamp(0.1, 0.9);
    st.front_prob = rng.random_range(0.25..0.7);
    st.park_prob = (st.park_prob * rng.random_range(0.6..1.5)).min(0.5);
    st.camera_height = rng.random_range(1.4..2.4);
    st.camera_pitch_deg = rng.random_range(-6.0..2.0);
    st.hfov_scale = rng.random_range(0.85..1.12);
    st.bonnet = rng
        .random_bool(0.35)
        .then(|| jitter(rng, rgb(40, 60, 120), 0.5));
    st.exposure = rng.random_range(0.85..1.2);
    st.noise = if rng.random_bool(0.5) {
        rng.random_range(0.0..0.02)
    } else {
        0.0
    };
    st.vignette = rng.random_range(0.0..0.35);
    st.blur = if rng.random_bool(0.3) {
        rng.random_range(0.3..1.0)
    } else {
        0.0
    };
    st.glare = rng.random_range(0.0..0.6);
}

/// Turns off what changes a pixel's colour between frames although its surface stays
/// (camera noise, vignetting, glare, the view-dependent mirror of a wet road), for tests
/// that warp one frame onto the next.
pub(super) fn steady(st: &mut TownStyle) {
    st.wet = 0.0;
    st.noise = 0.0;
    st.vignette = 0.0;
    st.glare = 0.0;
}
