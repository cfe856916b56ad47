//! The look of a town ([`TownStyle`]): its character ([`super::towns`]) with colours and a
//! sun drawn from the town's number, and the look of one sequence of it
//! ([`sequence_style`]), varied as CARLA's weather and time of day vary between recordings.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::color::{jitter, rgb};
use super::towns::{town_character, TimeOfDay};
use crate::carla;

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
        tree_prob: t.tree_prob,
        lanes_per_side: t.lanes_per_side,
        parking: t.parking,
        curviness: t.curviness,
        hill_amplitude: t.hill_amplitude,
        yellow_center: t.yellow_center,
    }
}

/// Sun elevation (degrees), sun and ambient light of a time of day.
pub(super) fn sun_of(time: TimeOfDay) -> (f64, f32, f32) {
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
