//! The traffic: vehicles of several body shapes (saloon, hatchback, SUV, van, truck, bus)
//! and colours parked along the curb and driving both ways, pedestrians with legs, arms and
//! heads walking or standing on the sidewalks and walking over the crossings, and the ego
//! car's bonnet. Each is a [`Mover`] with its own motion, so its flow is exact.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::color::{jitter, rgb};
use super::mesh::{Mesh, Tex};
use super::route::{CURB_HEIGHT, LANE_WIDTH, PARKING_WIDTH, SIDEWALK_WIDTH};
use super::scene::{Mover, Scene, SIDE_HALF};
use crate::palette::ids;

const CAR_COLORS: [[u8; 3]; 10] = [
    [200, 30, 30],
    [30, 60, 160],
    [230, 230, 230],
    [25, 25, 25],
    [120, 120, 125],
    [200, 160, 40],
    [170, 175, 180],
    [60, 90, 60],
    [110, 30, 40],
    [240, 240, 235],
];

impl Scene {
    /// A vehicle's mesh in its own frame (x forward, z up, on the road at z = 0).
    fn vehicle_mesh(&mut self, rng: &mut ChaCha8Rng, object: u16) -> Mesh {
        let c = CAR_COLORS[rng.random_range(0..CAR_COLORS.len())];
        let paint = self.material(
            ids::VEHICLES,
            jitter(rng, rgb(c[0], c[1], c[2]), 0.08),
            Tex::Plain,
            object,
        );
        let glass = self.material(ids::VEHICLES, self.style.glass, Tex::Glass, object);
        let tyre = self.material(ids::VEHICLES, rgb(20, 20, 22), Tex::Plain, object);
        let mut m = Mesh::default();
        let o = Vector3::zeros();
        // (length, width, body height, cabin from, cabin to, cabin height, bottom clearance)
        let (len, wid, body, c0, c1, cab, lift) = match rng.random_range(0..10) {
            0..=3 => (
                rng.random_range(4.3..4.9),
                1.8,
                0.75,
                -0.35,
                0.15,
                0.55,
                0.3,
            ),
            4..=5 => (rng.random_range(3.6..4.1), 1.75, 0.8, -0.45, 0.1, 0.6, 0.3),
            6..=7 => (rng.random_range(4.4..4.9), 1.9, 0.95, -0.45, 0.2, 0.65, 0.4),
            8 => (rng.random_range(4.8..5.4), 2.0, 1.1, -0.5, 0.38, 0.9, 0.35),
            _ => {
                // A truck (cab and cargo box) or a bus (one tall box with a window band).
                let long = rng.random_range(7.0..11.0);
                let h = rng.random_range(2.6..3.2);
                m.cuboid(Vector3::new(0.0, 0.0, 0.4), 0.0, long, 2.5, h, paint);
                m.cuboid(
                    Vector3::new(0.0, 0.0, 0.4 + h * 0.55),
                    0.0,
                    long + 0.02,
                    2.52,
                    h * 0.3,
                    glass,
                );
                for x in [-0.35 * long, 0.35 * long] {
                    for y in [-1.05, 1.05] {
                        m.cuboid(Vector3::new(x, y, 0.0), 0.0, 1.0, 0.3, 1.0, tyre);
                    }
                }
                return m;
            }
        };
        let hl = len / 2.0;
        m.hull(
            o + Vector3::new(0.0, 0.0, lift),
            0.0,
            [-hl, hl, wid / 2.0],
            [-hl + 0.1, hl - 0.25, wid / 2.0 - 0.05],
            body,
            paint,
        );
        m.hull(
            Vector3::new(0.0, 0.0, lift + body),
            0.0,
            [c0 * len, c1 * len + 0.6, wid / 2.0 - 0.1],
            [c0 * len + 0.25, c1 * len, wid / 2.0 - 0.25],
            cab,
            glass,
        );
        for x in [-0.32 * len, 0.32 * len] {
            for y in [-(wid / 2.0 - 0.15), wid / 2.0 - 0.15] {
                m.cuboid(Vector3::new(x, y, 0.0), 0.0, 0.65, 0.28, 0.65, tyre);
            }
        }
        m
    }

    fn add_vehicle(&mut self, rng: &mut ChaCha8Rng, s0: f64, d: f64, speed: f64, backwards: bool) {
        let object = (self.movers.len() + 1) as u16;
        let local = self.vehicle_mesh(rng, object);
        self.movers.push(Mover {
            local,
            s0,
            d,
            speed,
            backwards,
            lift: 0.0,
            lateral: 0.0,
        });
    }

    /// A pedestrian's mesh: legs, torso, arms, head.
    fn pedestrian_mesh(&mut self, rng: &mut ChaCha8Rng, object: u16) -> Mesh {
        let clothes = [
            rgb(40, 40, 90),
            rgb(150, 30, 30),
            rgb(60, 60, 60),
            rgb(200, 190, 160),
            rgb(40, 110, 60),
            rgb(220, 220, 215),
            rgb(90, 60, 40),
        ];
        let skins = [
            rgb(230, 190, 160),
            rgb(190, 140, 100),
            rgb(120, 80, 55),
            rgb(80, 55, 40),
        ];
        let mut pick = |set: &[[f32; 3]]| set[rng.random_range(0..set.len())];
        let (shirt, trousers, skin) = (pick(&clothes), pick(&clothes), pick(&skins));
        let shirt = self.material(ids::PEDESTRIAN, shirt, Tex::Plain, object);
        let trousers = self.material(ids::PEDESTRIAN, trousers, Tex::Plain, object);
        let skin = self.material(ids::PEDESTRIAN, skin, Tex::Plain, object);
        let k = rng.random_range(0.9..1.1);
        let mut m = Mesh::default();
        for y in [-0.1, 0.1] {
            m.cuboid(
                Vector3::new(0.0, y * k, 0.0),
                0.0,
                0.18 * k,
                0.15 * k,
                0.85 * k,
                trousers,
            );
        }
        m.cuboid(
            Vector3::new(0.0, 0.0, 0.85 * k),
            0.0,
            0.26 * k,
            0.42 * k,
            0.62 * k,
            shirt,
        );
        for y in [-0.26, 0.26] {
            m.cuboid(
                Vector3::new(0.0, y * k, 0.8 * k),
                0.0,
                0.12 * k,
                0.1 * k,
                0.65 * k,
                shirt,
            );
        }
        m.cuboid(
            Vector3::new(0.0, 0.0, 1.48 * k),
            0.0,
            0.2 * k,
            0.18 * k,
            0.24 * k,
            skin,
        );
        m
    }

    pub(super) fn build_traffic(&mut self, rng: &mut ChaCha8Rng, travel: f64) {
        let rh = self.road_half;
        let lanes = self.style.lanes_per_side as f64;
        let (s_lo, s_hi) = (self.route.s_min + 15.0, self.route.s_max() - 10.0);
        // Parked cars along the curb, not in the intersections.
        if self.style.parking {
            for side in [-1.0, 1.0] {
                let mut s = s_lo + rng.random_range(0.0..8.0);
                while s < s_hi {
                    if rng.random_bool(0.5) && self.crossing_overlap(s - 3.0, s + 3.0).is_none() {
                        let d = side * (rh - PARKING_WIDTH / 2.0);
                        self.add_vehicle(rng, s, d, 0.0, side > 0.0);
                    }
                    s += rng.random_range(5.5..12.0);
                }
            }
        }
        // Oncoming traffic in the left lanes, and cars ahead in the ego lane.
        for _ in 0..rng.random_range(2..8) {
            let lane = rng.random_range(0..self.style.lanes_per_side) as f64;
            let s0 = rng.random_range(20.0..s_hi);
            let speed = rng.random_range(5.0..13.0);
            self.add_vehicle(rng, s0, (lane + 0.5) * LANE_WIDTH, speed, true);
        }
        for _ in 0..rng.random_range(0..3) {
            let s0 = rng.random_range(18.0 + travel..(60.0 + travel).min(s_hi));
            let speed = self.ego_speed + rng.random_range(-1.0..2.0);
            self.add_vehicle(rng, s0, self.ego_d, speed, false);
        }
        if lanes > 1.0 {
            for _ in 0..rng.random_range(0..3) {
                let s0 = rng.random_range(12.0..(80.0 + travel).min(s_hi));
                let speed = self.ego_speed + rng.random_range(-3.0..3.0);
                self.add_vehicle(rng, s0, -(lanes - 1.5) * LANE_WIDTH, speed, false);
            }
        }
        self.pedestrians(rng, travel, s_hi);
        if let Some(color) = self.style.bonnet {
            self.bonnet(color);
        }
    }

    fn pedestrians(&mut self, rng: &mut ChaCha8Rng, travel: f64, s_hi: f64) {
        let rh = self.road_half;
        for _ in 0..rng.random_range(4..18) {
            let object = (self.movers.len() + 1) as u16;
            let local = self.pedestrian_mesh(rng, object);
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
                lateral: 0.0,
            });
        }
        // People on the crossings: from one curb towards the other.
        for c in self.crossings.clone() {
            for ds in [-1.0, 1.0] {
                if !rng.random_bool(0.5) {
                    continue;
                }
                let object = (self.movers.len() + 1) as u16;
                let local = self.pedestrian_mesh(rng, object);
                let lateral =
                    rng.random_range(0.9..1.6) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                self.movers.push(Mover {
                    local,
                    s0: c + ds * (SIDE_HALF + 2.5) + rng.random_range(-1.0..1.0),
                    d: rng.random_range(-rh..rh),
                    speed: 0.0,
                    backwards: false,
                    lift: 0.0,
                    lateral,
                });
            }
        }
    }

    /// The ego car's bonnet below the camera, moving with it (labelled Vehicles, as CARLA
    /// labels it).
    fn bonnet(&mut self, color: [f32; 3]) {
        let object = (self.movers.len() + 1) as u16;
        let paint = self.material(ids::VEHICLES, color, Tex::Plain, object);
        let mut local = Mesh::default();
        // Its front edge 0.6 m below the camera and 1.8 m ahead: 18 degrees down, in view
        // at every drawn field of view and pitch.
        let top = self.style.camera_height - 0.6;
        local.hull(
            Vector3::new(0.0, 0.0, 0.3),
            0.0,
            [-1.0, 2.2, 0.95],
            [-1.0, 1.8, 0.75],
            top - 0.3,
            paint,
        );
        self.movers.push(Mover {
            local,
            s0: self.ego_s0,
            d: self.ego_d,
            speed: self.ego_speed,
            backwards: false,
            lift: 0.0,
            lateral: 0.0,
        });
    }
}
