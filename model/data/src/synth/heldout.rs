//! The held-out style family: a sequence's layout (road, plots, traffic, camera) kept, its
//! look redrawn from palettes, textures and light that no training sequence draws. It is
//! the measurable stand-in for "a world the network never saw".
//!
//! What differs from the CARLA family ([`super::style::sequence_style`]):
//! - palette: saturated pastel facades (pink, teal, ochre, lavender, orange) where training
//!   draws greys and beiges; autumn foliage (orange, red, yellow) where training draws
//!   greens; straw-coloured terrain; red-brick sidewalks; violet-grey asphalt; blue walls;
//!   green mirrored glass;
//! - textures: cobbled road, herringbone brick sidewalks, facades of horizontal window
//!   ribbons ([`super::textures`] reads `texture_seed != 0`);
//! - light: a violet-grey or green-yellow sky and a cool or magenta light tint (training
//!   draws neutral to warm), noon or afternoon only.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::color::{jitter, rgb};
use super::style::{sequence_style, StyleFamily, TownStyle};
use super::towns::TimeOfDay;

/// The look of one sequence in `family`: [`sequence_style`] (which draws the layout's share
/// of `rng` the same way in both families), then, for the held-out family, its look redrawn
/// from a generator of its own ([`heldout_look`]).
pub fn sequence_style_in(town: u32, family: StyleFamily, rng: &mut ChaCha8Rng) -> TownStyle {
    let mut st = sequence_style(town, rng);
    let look_seed: u64 = rng.random();
    if family == StyleFamily::Heldout {
        heldout_look(&mut st, &mut ChaCha8Rng::seed_from_u64(look_seed));
    }
    st
}

/// Redraws the look of `st` (colours, textures, light) in the held-out family.
pub(super) fn heldout_look(st: &mut TownStyle, rng: &mut ChaCha8Rng) {
    st.family = StyleFamily::Heldout;
    let pick = |rng: &mut ChaCha8Rng, set: &[[f32; 3]], amount: f32| {
        let c = set[rng.random_range(0..set.len())];
        jitter(rng, c, amount)
    };
    let facades = [
        rgb(230, 150, 170),
        rgb(110, 200, 190),
        rgb(235, 200, 90),
        rgb(170, 140, 220),
        rgb(245, 160, 100),
        rgb(150, 210, 120),
    ];
    st.buildings = (0..4).map(|_| pick(rng, &facades, 0.08)).collect();
    let foliage = [rgb(200, 95, 30), rgb(210, 160, 40), rgb(160, 50, 40)];
    st.foliage = pick(rng, &foliage, 0.1);
    st.terrain = jitter(rng, rgb(195, 175, 105), 0.08);
    st.road = jitter(rng, rgb(88, 75, 95), 0.06);
    st.sidewalk = jitter(rng, rgb(165, 85, 70), 0.08);
    st.curb = jitter(rng, rgb(120, 120, 150), 0.08);
    st.wall = jitter(rng, rgb(80, 100, 170), 0.1);
    st.glass = jitter(rng, rgb(110, 170, 140), 0.08);
    st.facade_kinds = vec![3; 4];
    st.texture_seed = rng.random_range(1..u32::MAX);
    let violet = rng.random_bool(0.5);
    let (top, horizon) = if violet {
        (rgb(140, 125, 175), rgb(225, 200, 215))
    } else {
        (rgb(110, 150, 120), rgb(230, 225, 160))
    };
    st.sky_top = jitter(rng, top, 0.05);
    st.sky_horizon = jitter(rng, horizon, 0.05);
    st.fog_color = st.sky_horizon;
    st.sun_tint = if violet {
        [1.12, 0.85, 1.15]
    } else {
        [0.85, 1.0, 1.2]
    };
    st.ambient_tint = if violet {
        [1.05, 0.9, 1.1]
    } else {
        [0.9, 1.05, 1.05]
    };
    if !matches!(st.time, TimeOfDay::Noon | TimeOfDay::Afternoon) {
        st.time = TimeOfDay::Afternoon;
        st.sun = 0.7;
        st.ambient = 0.5;
    }
    st.street_lights = 0.0;
    st.lit_windows = 0.0;
    st.weather = "Heldout";
}
