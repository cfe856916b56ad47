//! Vegetation: trees with irregular canopies of several lumps (broadleaf and conifer),
//! bushes and hedges, all labelled Vegetation.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::color::jitter;
use super::mesh::{Mesh, Tex};
use super::scene::Scene;
use crate::palette::ids;

/// The two materials of a tree.
#[derive(Clone, Copy)]
pub(super) struct TreeMats {
    pub(super) trunk: u32,
    pub(super) leaves: u32,
}

impl Scene {
    /// Materials for a group of plants: the town's foliage colour varied a little.
    pub(super) fn tree_mats(&mut self, rng: &mut ChaCha8Rng) -> TreeMats {
        let leaves = jitter(rng, self.style.foliage, 0.12);
        let bark = jitter(rng, [0.33, 0.27, 0.2], 0.15);
        TreeMats {
            trunk: self.material(ids::VEGETATION, bark, Tex::Grain, 0),
            leaves: self.material(ids::VEGETATION, leaves, Tex::Foliage, 0),
        }
    }
}

/// A tree on `base`: a trunk and a canopy of 3-6 irregular lumps (broadleaf) or a narrowing
/// stack (conifer, one in five); `scale` 1 is a street tree of 5-8 m.
pub(super) fn tree(
    mesh: &mut Mesh,
    rng: &mut ChaCha8Rng,
    base: Vector3<f64>,
    scale: f64,
    mats: TreeMats,
) {
    let trunk_h = rng.random_range(2.2..3.8) * scale;
    let r = rng.random_range(1.8..3.0) * scale;
    mesh.prism(base, 0.12 + 0.06 * scale, trunk_h + r * 0.5, 6, mats.trunk);
    let seed: u32 = rng.random();
    if rng.random_bool(0.2) {
        for k in 0..3 {
            let f = 1.0 - 0.3 * k as f64;
            let c = base + Vector3::new(0.0, 0.0, trunk_h + r * (0.4 + 0.9 * k as f64));
            mesh.blob(c, r * f * 0.8, r * 0.8, 0.25, seed ^ k, mats.leaves);
        }
        return;
    }
    let lumps = rng.random_range(3..7);
    let top = base + Vector3::new(0.0, 0.0, trunk_h + r * 0.8);
    mesh.blob(top, r * 0.85, r * 0.7, 0.3, seed, mats.leaves);
    for k in 1..lumps {
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let off = r * rng.random_range(0.35..0.7);
        let c = top
            + Vector3::new(
                off * a.cos(),
                off * a.sin(),
                r * rng.random_range(-0.35..0.35),
            );
        let rk = r * rng.random_range(0.45..0.7);
        mesh.blob(c, rk, rk * 0.85, 0.3, seed ^ (k as u32 * 77), mats.leaves);
    }
}

/// A bush of one or two lumps of radius about `r` on `base`.
pub(super) fn bush(mesh: &mut Mesh, rng: &mut ChaCha8Rng, base: Vector3<f64>, r: f64, leaves: u32) {
    let seed: u32 = rng.random();
    mesh.blob(
        base + Vector3::new(0.0, 0.0, r * 0.6),
        r,
        r * 0.75,
        0.3,
        seed,
        leaves,
    );
    if rng.random_bool(0.5) {
        let c = base + Vector3::new(r * 0.6, r * 0.4, r * 0.45);
        mesh.blob(c, r * 0.7, r * 0.55, 0.3, seed ^ 5, leaves);
    }
}
