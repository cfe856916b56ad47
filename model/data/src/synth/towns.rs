//! The character of each CARLA town the generator imitates (Town01-07 and Town10; any other
//! number gets a character drawn from its seeded generator): time of day, weather preset,
//! sky, building heights and density, vegetation, road layout, hills and fog.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::color::rgb;

/// Time of day of a town.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeOfDay {
    Noon,
    Afternoon,
    Sunset,
    Dusk,
    /// Night: a faint moon, lit street lamps and windows.
    Night,
}

/// What distinguishes a town before [`town_style`](super::style::town_style) draws its colours
/// and its sun.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct TownCharacter {
    pub(super) time: TimeOfDay,
    /// CARLA's weather preset of the town's recordings.
    pub(super) weather: &'static str,
    /// Sky colour at the zenith.
    pub(super) sky_top: [f32; 3],
    /// Sky colour at the horizon (and the fog's).
    pub(super) sky_horizon: [f32; 3],
    /// Range of building heights, metres.
    pub(super) building_height: (f64, f64),
    /// Probability of a building on a roadside plot.
    pub(super) building_prob: f64,
    /// Probability of a tree on a roadside plot.
    pub(super) tree_prob: f64,
    pub(super) lanes_per_side: usize,
    /// Parking lanes beside the driving lanes.
    pub(super) parking: bool,
    /// Probability that a stretch of road bends.
    pub(super) curviness: f64,
    /// Height of the rolling hills, metres.
    pub(super) hill_amplitude: f64,
    /// A yellow (not white) centre line.
    pub(super) yellow_center: bool,
    /// Distance (m) at which fog hides 63 % of the colour.
    pub(super) fog_distance: f32,
}

/// The character of `town`. Only towns without a fixed character draw from `rng` (time of day,
/// lanes and centre line, in that order).
pub(super) fn town_character(town: u32, rng: &mut ChaCha8Rng) -> TownCharacter {
    match town {
        1 => TownCharacter {
            time: TimeOfDay::Noon,
            weather: "ClearNoon",
            sky_top: rgb(70, 130, 200),
            sky_horizon: rgb(190, 210, 230),
            building_height: (6.0, 14.0),
            building_prob: 0.8,
            tree_prob: 0.5,
            lanes_per_side: 1,
            parking: true,
            curviness: 0.3,
            hill_amplitude: 1.0,
            yellow_center: true,
            fog_distance: 900.0,
        },
        2 => TownCharacter {
            time: TimeOfDay::Afternoon,
            weather: "CloudyNoon",
            sky_top: rgb(130, 145, 165),
            sky_horizon: rgb(200, 205, 210),
            building_height: (5.0, 12.0),
            building_prob: 0.8,
            tree_prob: 0.6,
            lanes_per_side: 1,
            parking: true,
            curviness: 0.35,
            hill_amplitude: 1.0,
            yellow_center: false,
            fog_distance: 600.0,
        },
        3 => TownCharacter {
            time: TimeOfDay::Noon,
            weather: "ClearNoon",
            sky_top: rgb(60, 120, 210),
            sky_horizon: rgb(180, 205, 235),
            building_height: (10.0, 40.0),
            building_prob: 0.9,
            tree_prob: 0.25,
            lanes_per_side: 2,
            parking: true,
            curviness: 0.4,
            hill_amplitude: 4.0,
            yellow_center: true,
            fog_distance: 1200.0,
        },
        4 => TownCharacter {
            time: TimeOfDay::Sunset,
            weather: "ClearSunset",
            sky_top: rgb(60, 80, 150),
            sky_horizon: rgb(240, 170, 110),
            building_height: (5.0, 15.0),
            building_prob: 0.3,
            tree_prob: 0.7,
            lanes_per_side: 2,
            parking: false,
            curviness: 0.6,
            hill_amplitude: 8.0,
            yellow_center: true,
            fog_distance: 1000.0,
        },
        5 => TownCharacter {
            time: TimeOfDay::Afternoon,
            weather: "WetCloudyNoon",
            sky_top: rgb(110, 120, 140),
            sky_horizon: rgb(170, 175, 185),
            building_height: (8.0, 25.0),
            building_prob: 0.9,
            tree_prob: 0.3,
            lanes_per_side: 2,
            parking: true,
            curviness: 0.2,
            hill_amplitude: 1.5,
            yellow_center: false,
            fog_distance: 450.0,
        },
        6 => TownCharacter {
            time: TimeOfDay::Noon,
            weather: "ClearNoon",
            sky_top: rgb(80, 140, 215),
            sky_horizon: rgb(200, 220, 240),
            building_height: (4.0, 10.0),
            building_prob: 0.35,
            tree_prob: 0.4,
            lanes_per_side: 2,
            parking: false,
            curviness: 0.25,
            hill_amplitude: 0.5,
            yellow_center: true,
            fog_distance: 1500.0,
        },
        7 => TownCharacter {
            time: TimeOfDay::Afternoon,
            weather: "SoftRainNoon",
            sky_top: rgb(120, 130, 130),
            sky_horizon: rgb(180, 185, 180),
            building_height: (4.0, 9.0),
            building_prob: 0.35,
            tree_prob: 0.9,
            lanes_per_side: 1,
            parking: false,
            curviness: 0.7,
            hill_amplitude: 6.0,
            yellow_center: false,
            fog_distance: 300.0,
        },
        10 => TownCharacter {
            time: TimeOfDay::Dusk,
            weather: "ClearSunset",
            sky_top: rgb(40, 50, 100),
            sky_horizon: rgb(210, 140, 120),
            building_height: (15.0, 45.0),
            building_prob: 0.95,
            tree_prob: 0.3,
            lanes_per_side: 2,
            parking: true,
            curviness: 0.3,
            hill_amplitude: 1.0,
            yellow_center: true,
            fog_distance: 800.0,
        },
        _ => {
            let time =
                [TimeOfDay::Noon, TimeOfDay::Afternoon, TimeOfDay::Sunset][rng.random_range(0..3)];
            TownCharacter {
                time,
                weather: "ClearNoon",
                sky_top: rgb(70, 130, 200),
                sky_horizon: rgb(190, 210, 230),
                building_height: (5.0, 25.0),
                building_prob: 0.7,
                tree_prob: 0.5,
                lanes_per_side: 1 + rng.random_range(0..2),
                parking: true,
                curviness: 0.4,
                hill_amplitude: 3.0,
                yellow_center: rng.random_bool(0.5),
                fog_distance: 800.0,
            }
        }
    }
}
