//! The scene of a sequence: the route, the ground (road, markings, sidewalks, terrain), the
//! roadside (buildings, walls, fences, poles, lights, signs, vegetation), the traffic (parked
//! and moving vehicles, pedestrians) and the ego camera's path.

use nalgebra::{Isometry3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::color::rgb;
use super::config::SynthConfig;
use super::mesh::{Material, Mesh, Tex, Tri};
use super::route::{
    Curve, Manoeuvre, Route, CAMERA_HEIGHT, CURB_HEIGHT, LANE_WIDTH, PARKING_WIDTH, ROAD_LIFT,
    ROUTE_STEP, SIDEWALK_WIDTH,
};
use super::style::TownStyle;
use crate::palette::ids;

/// Something that moves by itself: a mesh in its own frame and a path on the road.
pub(super) struct Mover {
    pub(super) local: Mesh,
    pub(super) s0: f64,
    pub(super) d: f64,
    pub(super) speed: f64,
    pub(super) backwards: bool,
    pub(super) lift: f64,
}

impl Mover {
    pub(super) fn pose(&self, route: &Route, time: f64) -> Isometry3<f64> {
        let s = self.s0
            + if self.backwards {
                -self.speed * time
            } else {
                self.speed * time
            };
        route.pose(s, self.d, self.lift, self.backwards)
    }
}

pub(super) struct Scene {
    pub(super) route: Route,
    pub(super) statics: Mesh,
    pub(super) movers: Vec<Mover>,
    pub(super) materials: Vec<Material>,
    pub(super) style: TownStyle,
    pub(super) noise_seed: u32,
    pub(super) ego_s0: f64,
    pub(super) ego_d: f64,
    pub(super) ego_speed: f64,
    pub(super) road_half: f64,
    pub(super) manoeuvre: Manoeuvre,
    pub(super) curve: Option<Curve>,
}

impl Scene {
    pub(super) fn material(&mut self, class: u8, color: [f32; 3], tex: Tex, object: u16) -> u32 {
        self.materials.push(Material {
            class,
            color,
            tex,
            object,
        });
        (self.materials.len() - 1) as u32
    }

    pub(super) fn build(rng: &mut ChaCha8Rng, style: TownStyle, cfg: &SynthConfig) -> Scene {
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

    pub(super) fn build_ground(&mut self) {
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
    pub(super) fn opening_curve_centre(&self) -> Option<([f64; 2], f64)> {
        let curve = self.curve?;
        let radius = 1.0 / curve.kappa.abs();
        if radius > 70.0 / 0.92 {
            return None;
        }
        let mid = curve.start + 0.5 * curve.length();
        let p = self.route.point(mid, curve.kappa.signum() * radius, 0.0);
        Some(([p.x, p.y], radius - self.road_half - 0.5))
    }

    pub(super) fn build_roadside(&mut self, rng: &mut ChaCha8Rng) {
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

    pub(super) fn build_traffic(&mut self, rng: &mut ChaCha8Rng, travel: f64) {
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

    pub(super) fn camera_pose(&self, time: f64) -> Isometry3<f64> {
        self.route.pose(
            self.ego_s0 + self.ego_speed * time,
            self.ego_d,
            CAMERA_HEIGHT,
            false,
        )
    }
}
