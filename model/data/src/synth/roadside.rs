//! The plots along the road: buildings (facades with storeys, windows, shop fronts; varied
//! heights, setbacks, a set-back upper block), front gardens (hedges, low walls, fences),
//! parks (trees, bushes, a fence), open plots (walls or fences with trees), and street trees
//! in pits at the curb between the road and the buildings. Plots leave the intersections
//! free.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::color::rgb;
use super::mesh::Tex;
use super::route::{CURB_HEIGHT, ROAD_LIFT, SIDEWALK_WIDTH};
use super::scene::{Scene, CORNER, SIDE_HALF};
use super::vegetation::{bush, tree};
use crate::palette::ids;

/// Materials shared by the plots of a scene.
struct PlotMats {
    wall: u32,
    fence: u32,
    bench: u32,
}

impl Scene {
    pub(super) fn build_roadside(&mut self, rng: &mut ChaCha8Rng) {
        let mats = PlotMats {
            wall: self.material(ids::WALL, self.style.wall, Tex::Wall, 0),
            fence: self.material(ids::FENCE, rgb(95, 85, 75), Tex::Fence, 0),
            bench: self.material(ids::STATIC, rgb(120, 85, 55), Tex::Grain, 0),
        };
        let (s_lo, s_hi) = (self.route.s_min + 10.0, self.route.s_max() - 5.0);
        for side in [-1.0f64, 1.0] {
            let mut s = s_lo + rng.random_range(0.0..6.0);
            while s < s_hi {
                let len = rng.random_range(8.0..22.0);
                if let Some(c) = self.crossing_overlap(s - 1.0, s + len + 1.0) {
                    s = c + SIDE_HALF + CORNER + 1.5;
                    continue;
                }
                if rng.random_bool(self.style.park_prob) {
                    self.park(rng, s, len, side, &mats);
                } else if rng.random_bool(self.style.building_prob) {
                    self.building(rng, s, len, side, &mats);
                } else {
                    self.open_plot(rng, s, len, side, &mats);
                }
                s += len + rng.random_range(0.0..4.0);
            }
            self.street_trees(rng, side, s_lo, s_hi);
        }
    }

    /// The intersection whose side road or corners meet `[s0, s1]`.
    pub(super) fn crossing_overlap(&self, s0: f64, s1: f64) -> Option<f64> {
        let reach = SIDE_HALF + CORNER;
        self.crossings
            .iter()
            .copied()
            .find(|&c| s0 < c + reach && s1 > c - reach)
    }

    fn walk_out(&self) -> f64 {
        self.road_half + SIDEWALK_WIDTH
    }

    fn building(&mut self, rng: &mut ChaCha8Rng, s: f64, len: f64, side: f64, mats: &PlotMats) {
        let walk_out = self.walk_out();
        let depth = rng.random_range(8.0..16.0);
        let setback = if rng.random_bool(self.style.flush_facade_prob) {
            rng.random_range(0.0..0.6)
        } else {
            rng.random_range(1.5..6.0)
        };
        let (lo, hi) = self.style.building_height;
        let h = rng.random_range(lo..hi);
        let near = walk_out + setback;
        if !self
            .route
            .clear_of_road(s, s + len, side, near, near + depth, setback.max(0.3))
        {
            return;
        }
        let (_, th) = self.route.frame(s + len / 2.0);
        let mut base = self
            .route
            .point(s + len / 2.0, side * (near + depth / 2.0), 0.0);
        let ground = base.z;
        base.z -= 1.5;
        let k = rng.random_range(0..self.style.buildings.len());
        let kind = self.style.facade_kinds[k % self.style.facade_kinds.len()];
        let shop = (rng.random_bool(0.5) && setback < 3.0) as u8;
        let storey = rng.random_range(2.9..3.6) as f32;
        let bay = rng.random_range(2.2..3.6) as f32;
        let params = [ground as f32, storey, bay, (kind + 4 * shop) as f32];
        let m = self.material_with(
            ids::BUILDING,
            self.style.buildings[k],
            Tex::Building,
            0,
            params,
            true,
        );
        self.statics.cuboid(base, th, len, depth, h + 1.5, m);
        // A set-back upper block on some tall buildings.
        if h > 14.0 && rng.random_bool(0.4) {
            let top = base + Vector3::new(0.0, 0.0, h + 1.5);
            let (dl, dd) = (len * rng.random_range(0.5..0.85), depth * 0.6);
            let h2 = rng.random_range(3.0..0.5 * h);
            self.statics.cuboid(top, th, dl, dd, h2, m);
        }
        if setback > 1.2 && rng.random_bool(self.style.front_prob) {
            self.front_garden(rng, s, len, side, mats);
        }
    }

    /// A hedge, low wall or fence along the sidewalk's outer edge.
    fn front_garden(&mut self, rng: &mut ChaCha8Rng, s: f64, len: f64, side: f64, m: &PlotMats) {
        let d = side * (self.walk_out() + 0.45);
        if !self
            .route
            .clear_of_road(s, s + len, side, d.abs() - 0.4, d.abs() + 0.4, 0.2)
        {
            return;
        }
        let (_, th) = self.route.frame(s + len / 2.0);
        let mut base = self.route.point(s + len / 2.0, d, 0.0);
        base.z -= 0.3;
        let (mat, thick, h) = match rng.random_range(0..3) {
            0 => {
                let leaves = self.tree_mats(rng).leaves;
                (leaves, 0.8, rng.random_range(0.8..1.6))
            }
            1 => (m.wall, 0.3, rng.random_range(0.5..1.3)),
            _ => (m.fence, 0.06, rng.random_range(1.0..1.7)),
        };
        self.statics
            .cuboid(base, th, len - 0.5, thick, h + 0.3, mat);
    }

    fn park(&mut self, rng: &mut ChaCha8Rng, s: f64, len: f64, side: f64, mats: &PlotMats) {
        let walk_out = self.walk_out();
        let tm = self.tree_mats(rng);
        let fence_clear = self
            .route
            .clear_of_road(s, s + len, side, walk_out, walk_out + 0.6, 0.2);
        if fence_clear && rng.random_bool(0.6) {
            let (_, th) = self.route.frame(s + len / 2.0);
            let mut base = self
                .route
                .point(s + len / 2.0, side * (walk_out + 0.3), 0.0);
            base.z -= 0.3;
            let (mat, thick, h) = if rng.random_bool(0.5) {
                (mats.fence, 0.06, rng.random_range(1.0..1.6))
            } else {
                (tm.leaves, 0.8, rng.random_range(0.9..1.5))
            };
            self.statics.cuboid(base, th, len, thick, h + 0.3, mat);
        }
        let n = rng.random_range(2..5);
        for _ in 0..n {
            let t = s + rng.random_range(1.0..len.max(1.5));
            let off = rng.random_range(3.0..14.0);
            if !self.route.clear_of_road(
                t - 3.0,
                t + 3.0,
                side,
                walk_out + off - 3.0,
                walk_out + off + 3.0,
                1.0,
            ) {
                continue;
            }
            let base = self.route.point(t, side * (walk_out + off), -0.2);
            let scale = rng.random_range(0.9..1.5);
            tree(&mut self.statics, rng, base, scale, tm);
        }
        for _ in 0..rng.random_range(1..4) {
            let t = s + rng.random_range(0.5..len.max(1.0));
            let off = rng.random_range(1.2..4.0);
            if self.route.clear_of_road(
                t - 1.0,
                t + 1.0,
                side,
                walk_out + off - 1.0,
                walk_out + off + 1.0,
                0.5,
            ) {
                let base = self.route.point(t, side * (walk_out + off), -0.1);
                let r = rng.random_range(0.5..1.2);
                bush(&mut self.statics, rng, base, r, tm.leaves);
            }
        }
        if rng.random_bool(0.4) {
            // A bench facing the road just inside the park.
            let t = s + len / 2.0;
            let (_, th) = self.route.frame(t);
            let base = self.route.point(t, side * (walk_out + 1.2), 0.0);
            self.statics.cuboid(base, th, 1.8, 0.5, 0.45, mats.bench);
            let back = self.route.point(t, side * (walk_out + 1.45), 0.45);
            self.statics.cuboid(back, th, 1.8, 0.08, 0.45, mats.bench);
        }
    }

    /// A plot without a building: maybe a wall or fence at the sidewalk, trees and bushes.
    fn open_plot(&mut self, rng: &mut ChaCha8Rng, s: f64, len: f64, side: f64, m: &PlotMats) {
        let walk_out = self.walk_out();
        let wall_clear =
            self.route
                .clear_of_road(s, s + len, side, walk_out + 0.2, walk_out + 0.6, 0.2);
        if rng.random_bool(0.65) && wall_clear {
            let (mat, thick, h) = if rng.random_bool(0.5) {
                (m.wall, 0.3, rng.random_range(1.0..2.5))
            } else {
                (m.fence, 0.08, rng.random_range(1.0..1.8))
            };
            let (_, th) = self.route.frame(s + len / 2.0);
            let mut base = self
                .route
                .point(s + len / 2.0, side * (walk_out + 0.4), 0.0);
            base.z -= 0.3;
            self.statics.cuboid(base, th, len, thick, h + 0.3, mat);
        }
        let tm = self.tree_mats(rng);
        let mut t = s;
        while t < s + len {
            let off = rng.random_range(2.0..12.0);
            let clear = self.route.clear_of_road(
                t - 3.0,
                t + 3.0,
                side,
                walk_out + off - 3.0,
                walk_out + off + 3.0,
                1.0,
            );
            if clear && rng.random_bool(self.style.tree_prob) {
                let base = self.route.point(t, side * (walk_out + off), -0.2);
                let scale = rng.random_range(0.8..1.4);
                tree(&mut self.statics, rng, base, scale, tm);
            } else if clear && rng.random_bool(0.5) {
                let base = self.route.point(t, side * (walk_out + off.min(4.0)), -0.1);
                let r = rng.random_range(0.5..1.2);
                bush(&mut self.statics, rng, base, r, tm.leaves);
            }
            t += rng.random_range(4.0..9.0);
        }
    }

    /// Trees in pits at the curb: between the road and the buildings, their canopies over
    /// the sidewalk and the parking lane.
    fn street_trees(&mut self, rng: &mut ChaCha8Rng, side: f64, s_lo: f64, s_hi: f64) {
        let tm = self.tree_mats(rng);
        let pit = self.material(ids::TERRAIN, self.style.terrain, Tex::Terrain, 0);
        let d = side * (self.road_half + 1.1);
        let mut s = s_lo + rng.random_range(0.0..8.0);
        while s < s_hi {
            let (gap_lo, gap_hi) = self.style.street_tree_gap;
            let gap = rng.random_range(gap_lo..gap_hi);
            if self.crossing_overlap(s - 3.0, s + 3.0).is_some()
                || !rng.random_bool(self.style.street_tree_prob)
                || !self.route.clear_of_road(
                    s - 2.0,
                    s + 2.0,
                    side,
                    d.abs() - 1.0,
                    d.abs() + 4.0,
                    0.5,
                )
            {
                s += gap;
                continue;
            }
            let (_, th) = self.route.frame(s);
            let base = self.route.point(s, d, ROAD_LIFT + CURB_HEIGHT);
            self.statics
                .cuboid(base - Vector3::new(0.0, 0.0, 0.01), th, 1.1, 1.1, 0.02, pit);
            let (scale_lo, scale_hi) = self.style.street_tree_scale;
            let scale = rng.random_range(scale_lo..scale_hi);
            tree(&mut self.statics, rng, base, scale, tm);
            s += gap;
        }
    }
}
