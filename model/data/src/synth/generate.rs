//! A whole sequence: the seeded scene, rendered frame after frame.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::config::{SynthConfig, SynthSequence};
use super::frame::{finish_frame, render_frame};
use super::heldout::sequence_style_in;
use super::scene::Scene;
use super::style::{steady, CAMERA_HEIGHT};
use crate::carla::{carla_to_rep103, Intrinsics};

pub(super) fn sequence_seed(seed: u64, town: u32, index: u32) -> u64 {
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
    let mut style = sequence_style_in(town, cfg.style, &mut rng);
    if !cfg.camera_effects {
        steady(&mut style);
    }
    if !cfg.randomise_camera {
        style.camera_height = CAMERA_HEIGHT;
        style.camera_pitch_deg = 0.0;
    }
    let scene = Scene::build(&mut rng, style.clone(), cfg);
    let hfov = if cfg.randomise_camera {
        cfg.hfov_deg * style.hfov_scale
    } else {
        cfg.hfov_deg
    };
    let k = Intrinsics::from_hfov(cfg.width, cfg.height, hfov);
    let dt = 1.0 / cfg.fps;
    let mut prev = render_frame(&scene, k, -dt);
    let mut frames = Vec::with_capacity(cfg.frames);
    for t in 0..cfg.frames {
        let cur = render_frame(&scene, k, t as f64 * dt);
        frames.push(finish_frame(&scene, &cur, &prev, t as u32));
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
        hfov_deg: hfov,
    }
}
