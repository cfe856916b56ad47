//! Street furniture: street lamps with arms over the road (their lights are the scene's
//! lamps at dusk and night), traffic lights on poles and on arms at the intersections, signs,
//! bus stops, benches, bins and hydrants (Static), utility cabinets, planters and
//! advertising pillars (Other), guard rails along open roads.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::color::{jitter, rgb};
use super::mesh::Tex;
use super::route::{CURB_HEIGHT, ROAD_LIFT, SIDEWALK_WIDTH};
use super::scene::{Scene, SIDE_HALF};
use super::vegetation::bush;
use crate::palette::ids;

struct PropMats {
    pole: u32,
    light: u32,
    signs: [u32; 3],
    statics: [u32; 3],
    glass: u32,
    others: [u32; 3],
    rail: u32,
}

impl Scene {
    pub(super) fn build_props(&mut self, rng: &mut ChaCha8Rng) {
        let pole_color = jitter(rng, rgb(105, 105, 110), 0.2);
        let m = PropMats {
            pole: self.material(ids::POLE, pole_color, Tex::Grain, 0),
            light: self.material(ids::TRAFFIC_LIGHT, rgb(35, 35, 30), Tex::Plain, 0),
            signs: [rgb(200, 40, 35), rgb(30, 70, 170), rgb(225, 225, 220)]
                .map(|c| self.material(ids::TRAFFIC_SIGN, c, Tex::Plain, 0)),
            statics: [rgb(60, 70, 60), rgb(120, 85, 55), rgb(170, 40, 30)]
                .map(|c| self.material(ids::STATIC, jitter(rng, c, 0.15), Tex::Grain, 0)),
            glass: self.material(ids::STATIC, self.style.glass, Tex::Glass, 0),
            others: [rgb(150, 150, 140), rgb(90, 110, 95), rgb(180, 170, 150)]
                .map(|c| self.material(ids::OTHER, jitter(rng, c, 0.15), Tex::Grain, 0)),
            rail: self.material(ids::GUARD_RAIL, rgb(170, 170, 165), Tex::Grain, 0),
        };
        let (s_lo, s_hi) = (self.route.s_min + 10.0, self.route.s_max() - 5.0);
        for side in [-1.0f64, 1.0] {
            self.curb_poles(rng, side, s_lo, s_hi, &m);
            self.furniture(rng, side, s_lo, s_hi, &m);
            if self.style.building_prob < 0.5 {
                self.guard_rails(rng, side, s_lo, s_hi, &m);
            }
        }
        for c in self.crossings.clone() {
            self.intersection(rng, c, &m);
        }
    }

    /// Street lamps, signs and bare poles on the sidewalk's road edge.
    fn curb_poles(&mut self, rng: &mut ChaCha8Rng, side: f64, s_lo: f64, s_hi: f64, m: &PropMats) {
        let rh = self.road_half;
        let mut s = s_lo + rng.random_range(0.0..15.0);
        while s < s_hi {
            if self.crossing_overlap(s - 1.0, s + 1.0).is_some() {
                s += 6.0;
                continue;
            }
            let base = self
                .route
                .point(s, side * (rh + 0.45), ROAD_LIFT + CURB_HEIGHT - 0.05);
            let (_, th) = self.route.frame(s);
            match rng.random_range(0..10) {
                0..=5 => {
                    let h = rng.random_range(6.5..9.0);
                    self.statics.prism(base, 0.12, h, 6, m.pole);
                    // The arm reaches over the road; the lamp head hangs at its end.
                    let arm = rng.random_range(1.2..2.5);
                    let yaw = th + std::f64::consts::FRAC_PI_2 * -side;
                    let (sy, cy) = yaw.sin_cos();
                    let mid = base + Vector3::new(cy, sy, 0.0) * (arm / 2.0);
                    self.statics.cuboid(
                        mid + Vector3::new(0.0, 0.0, h - 0.15),
                        yaw,
                        arm,
                        0.1,
                        0.1,
                        m.pole,
                    );
                    let head = base + Vector3::new(cy, sy, 0.0) * arm;
                    self.statics.cuboid(
                        head + Vector3::new(0.0, 0.0, h - 0.35),
                        yaw,
                        0.6,
                        0.3,
                        0.2,
                        m.pole,
                    );
                    self.lamps.push(head + Vector3::new(0.0, 0.0, h - 0.4));
                }
                6..=8 => {
                    self.statics.prism(base, 0.05, 2.3, 5, m.pole);
                    let plate = m.signs[rng.random_range(0..3)];
                    self.statics.cuboid(
                        base + Vector3::new(0.0, 0.0, 2.1),
                        th,
                        0.05,
                        rng.random_range(0.6..0.9),
                        rng.random_range(0.6..0.9),
                        plate,
                    );
                }
                _ => self
                    .statics
                    .prism(base, 0.1, rng.random_range(3.0..5.0), 6, m.pole),
            }
            s += rng.random_range(14.0..30.0);
        }
    }

    /// Benches, bins, hydrants, bus stops (Static) and cabinets, planters, pillars (Other)
    /// at the sidewalk's outer edge.
    fn furniture(&mut self, rng: &mut ChaCha8Rng, side: f64, s_lo: f64, s_hi: f64, m: &PropMats) {
        let out = self.road_half + SIDEWALK_WIDTH;
        let lift = ROAD_LIFT + CURB_HEIGHT - 0.02;
        let mut s = s_lo + rng.random_range(0.0..10.0);
        while s < s_hi {
            let gap = rng.random_range(6.0..16.0);
            if self.crossing_overlap(s - 2.0, s + 2.0).is_some()
                || !self
                    .route
                    .clear_of_road(s - 2.0, s + 2.0, side, out - 1.5, out, 0.2)
            {
                s += gap;
                continue;
            }
            let (_, th) = self.route.frame(s);
            let at = |d: f64| self.route.point(s, side * d, lift);
            match rng.random_range(0..12) {
                0 | 1 => {
                    let b = at(out - 0.5);
                    self.statics.cuboid(b, th, 1.8, 0.5, 0.45, m.statics[1]);
                    self.statics.cuboid(
                        at(out - 0.25) + Vector3::new(0.0, 0.0, 0.45),
                        th,
                        1.8,
                        0.08,
                        0.45,
                        m.statics[1],
                    );
                }
                2 | 3 => self
                    .statics
                    .prism(at(out - 0.4), 0.28, 0.95, 8, m.statics[0]),
                4 => self
                    .statics
                    .prism(at(self.road_half + 0.7), 0.14, 0.7, 6, m.statics[2]),
                5 => {
                    // A bus stop: posts, a glass back wall and a roof.
                    let back = at(out - 0.2);
                    self.statics.cuboid(back, th, 4.0, 0.06, 2.4, m.glass);
                    for k in [-1.9, 1.9] {
                        let post = self.route.point(s + k, side * (out - 1.5), lift);
                        self.statics.prism(post, 0.05, 2.5, 5, m.statics[0]);
                    }
                    let roof = at(out - 0.8) + Vector3::new(0.0, 0.0, 2.5);
                    self.statics.cuboid(roof, th, 4.2, 1.6, 0.12, m.statics[0]);
                }
                6 | 7 => {
                    let b = at(out - 0.4);
                    self.statics.cuboid(
                        b,
                        th,
                        rng.random_range(0.8..1.6),
                        0.5,
                        rng.random_range(1.0..1.6),
                        m.others[0],
                    );
                }
                8 | 9 => {
                    let b = at(out - 0.6);
                    self.statics.cuboid(b, th, 1.8, 0.8, 0.6, m.others[1]);
                    let leaves = self.tree_mats(rng).leaves;
                    bush(
                        &mut self.statics,
                        rng,
                        b + Vector3::new(0.0, 0.0, 0.5),
                        0.6,
                        leaves,
                    );
                }
                10 => self.statics.prism(at(out - 0.7), 0.6, 2.8, 10, m.others[2]),
                _ => {}
            }
            s += gap;
        }
    }

    /// Guard rails along stretches of an open road, on the sidewalk's road edge.
    fn guard_rails(&mut self, rng: &mut ChaCha8Rng, side: f64, s_lo: f64, s_hi: f64, m: &PropMats) {
        let d = side * (self.road_half + 0.3);
        let mut s = s_lo + rng.random_range(0.0..40.0);
        while s < s_hi {
            let len = rng.random_range(20.0..60.0);
            if rng.random_bool(0.5) {
                let mut t = s;
                while t < (s + len).min(s_hi) {
                    if self.crossing_overlap(t - 1.0, t + 3.0).is_none() {
                        let (_, th) = self.route.frame(t + 1.0);
                        let lift = ROAD_LIFT + CURB_HEIGHT;
                        let rail = self.route.point(t + 1.0, d, lift + 0.45);
                        self.statics.cuboid(rail, th, 2.05, 0.08, 0.32, m.rail);
                        let post = self.route.point(t, d - side * 0.1, lift);
                        self.statics.cuboid(post, th, 0.1, 0.1, 0.75, m.rail);
                    }
                    t += 2.0;
                }
            }
            s += len + rng.random_range(10.0..40.0);
        }
    }

    /// Traffic lights at the four corners of an intersection (arms over the road on the
    /// approach corners) and a sign at each side road.
    fn intersection(&mut self, rng: &mut ChaCha8Rng, c: f64, m: &PropMats) {
        let rh = self.road_half;
        let lift = ROAD_LIFT + CURB_HEIGHT - 0.05;
        for (ds, side) in [(-1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (1.0, -1.0)] {
            let s = c + ds * (SIDE_HALF + 1.2);
            let base = self.route.point(s, side * (rh + 0.5), lift);
            let (_, th) = self.route.frame(s);
            let approach = ds == side;
            if approach {
                let h = rng.random_range(5.0..6.5);
                self.statics.prism(base, 0.15, h, 8, m.pole);
                let arm = rh * rng.random_range(0.5..0.9);
                let yaw = th + std::f64::consts::FRAC_PI_2 * -side;
                let (sy, cy) = yaw.sin_cos();
                let dir = Vector3::new(cy, sy, 0.0);
                self.statics.cuboid(
                    base + dir * (arm / 2.0) + Vector3::new(0.0, 0.0, h - 0.3),
                    yaw,
                    arm,
                    0.14,
                    0.14,
                    m.pole,
                );
                for k in [0.55, 1.0] {
                    let head = base + dir * (arm * k) + Vector3::new(0.0, 0.0, h - 1.4);
                    self.statics.cuboid(head, th, 0.35, 0.35, 1.05, m.light);
                }
            } else {
                self.statics.prism(base, 0.1, 3.0, 6, m.pole);
                self.statics.cuboid(
                    base + Vector3::new(0.0, 0.0, 3.0),
                    th,
                    0.35,
                    0.35,
                    1.0,
                    m.light,
                );
            }
            let sign = self
                .route
                .point(c + ds * (SIDE_HALF + 2.5), side * (rh + 2.4), lift);
            self.statics.prism(sign, 0.05, 2.4, 5, m.pole);
            let plate = m.signs[rng.random_range(0..3)];
            self.statics.cuboid(
                sign + Vector3::new(0.0, 0.0, 2.2),
                th + 1.5,
                0.05,
                0.75,
                0.75,
                plate,
            );
        }
    }
}
