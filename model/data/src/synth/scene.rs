//! The scene of a sequence: the route, its intersections, the ground (road, side roads,
//! sidewalks with curbs, terrain) and the ego camera's path. The roadside is laid out by
//! [`super::roadside`] (plots: buildings, parks, front gardens), [`super::props`] (street
//! furniture) and [`super::vegetation`]; the traffic by [`super::traffic`].

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::config::SynthConfig;
use super::mesh::{Material, Mesh, Tex, Tri};
use super::route::{
    Curve, Manoeuvre, Route, CURB_HEIGHT, LANE_WIDTH, PARKING_WIDTH, ROAD_LIFT, ROUTE_STEP,
    SIDEWALK_WIDTH,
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
    /// Sideways speed (m/s, left positive): pedestrians on a crossing; they face the way
    /// they walk.
    pub(super) lateral: f64,
}

impl Mover {
    pub(super) fn pose(&self, route: &Route, time: f64) -> Isometry3<f64> {
        let s = self.s0
            + if self.backwards {
                -self.speed * time
            } else {
                self.speed * time
            };
        let pose = route.pose(s, self.d + self.lateral * time, self.lift, self.backwards);
        if self.lateral == 0.0 {
            pose
        } else {
            let turn = std::f64::consts::FRAC_PI_2 * self.lateral.signum();
            pose * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn)
        }
    }
}

/// Half the width of a side road at an intersection, metres.
pub(super) const SIDE_HALF: f64 = 4.0;
/// Width of the sidewalk corners beside a side road.
pub(super) const CORNER: f64 = 4.0;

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
    /// Arc lengths of the intersections' centres (side roads cross there).
    pub(super) crossings: Vec<f64>,
    /// Street lamps' light positions (they light the scene at dusk and night).
    pub(super) lamps: Vec<Vector3<f64>>,
}

impl Scene {
    pub(super) fn material(&mut self, class: u8, color: [f32; 3], tex: Tex, object: u16) -> u32 {
        let caster = !matches!(tex, Tex::Road | Tex::Sidewalk | Tex::Terrain);
        self.material_with(class, color, tex, object, [0.0; 4], caster)
    }

    pub(super) fn material_with(
        &mut self,
        class: u8,
        color: [f32; 3],
        tex: Tex,
        object: u16,
        params: [f32; 4],
        caster: bool,
    ) -> u32 {
        self.materials.push(Material {
            class,
            color,
            tex,
            object,
            params,
            caster,
        });
        (self.materials.len() - 1) as u32
    }

    /// The intersection whose side road or corners cover arc length `s`, within `margin`.
    pub(super) fn crossing_near(&self, s: f64, margin: f64) -> Option<f64> {
        self.crossings
            .iter()
            .copied()
            .find(|c| (s - c).abs() <= SIDE_HALF + margin)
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
            crossings: Vec::new(),
            lamps: Vec::new(),
        };
        scene.place_crossings(rng);
        scene.build_ground();
        scene.build_roadside(rng);
        scene.build_props(rng);
        scene.build_traffic(rng, travel);
        scene
    }

    /// Intersections on straight stretches, their edges on the ground's 2 m grid so that
    /// the side roads replace whole ground segments.
    fn place_crossings(&mut self, rng: &mut ChaCha8Rng) {
        let (lo, hi) = (self.route.s_min + 30.0, self.route.s_max() - 30.0);
        let mut s = lo + rng.random_range(0.0..0.8) * self.style.crossing_spacing;
        while s < hi {
            let edge = self.route.s_min + 2.0 * ((s - SIDE_HALF - self.route.s_min) / 2.0).round();
            let c = edge + SIDE_HALF;
            let straight = self.route.inner_curvature(c - 25.0, c + 25.0, 1.0) < 1e-9
                && self.route.inner_curvature(c - 25.0, c + 25.0, -1.0) < 1e-9;
            if straight && c > 8.0 {
                self.crossings.push(c);
                s += self.style.crossing_spacing * rng.random_range(0.6..1.4);
            } else {
                s += 15.0;
            }
        }
    }

    pub(super) fn build_ground(&mut self) {
        let road = self.material(ids::ROAD, self.style.road, Tex::Road, 0);
        let sidewalk = self.material(ids::SIDEWALK, self.style.sidewalk, Tex::Sidewalk, 0);
        let curb = self.material_with(
            ids::SIDEWALK,
            self.style.curb,
            Tex::Grain,
            0,
            [0.0; 4],
            false,
        );
        let terrain = self.material(ids::TERRAIN, self.style.terrain, Tex::Terrain, 0);
        let rh = self.road_half;
        let (s0, s1) = (self.route.s_min, self.route.s_max());
        let mut mesh = Mesh::default();
        let lift = ROAD_LIFT + CURB_HEIGHT;
        let mut s = s0;
        while s + ROUTE_STEP <= s1 {
            let s2 = s + 2.0 * ROUTE_STEP;
            let mid = 0.5 * (s + s2);
            let junction = self.crossings.iter().any(|c| (mid - c).abs() < SIDE_HALF);
            let corner = self.crossings.iter().find_map(|&c| {
                let u = (mid - c).abs();
                (u > SIDE_HALF && u < SIDE_HALF + CORNER).then_some(c)
            });
            let r = &self.route;
            for w in [-rh, -rh / 2.0, 0.0, rh / 2.0, rh].windows(2) {
                strip(&mut mesh, r, s, s2, w[0], w[1], ROAD_LIFT, road, true);
            }
            for side in [-1.0, 1.0] {
                let di = side * rh;
                if junction {
                    // The side road, out to where the terrain ends.
                    for (a, b) in [(rh, 30.0), (30.0, 70.0)] {
                        strip(
                            &mut mesh,
                            r,
                            s,
                            s2,
                            side * a,
                            side * b,
                            ROAD_LIFT,
                            road,
                            true,
                        );
                    }
                    continue;
                }
                // Curb face, then the sidewalk top; attributes carry (s, d) for the tiles.
                let cf = [
                    r.point(s, di, ROAD_LIFT),
                    r.point(s2, di, ROAD_LIFT),
                    r.point(s2, di, lift),
                    r.point(s, di, lift),
                ];
                mesh.quad(cf[0], cf[1], cf[2], cf[3], curb);
                strip(
                    &mut mesh,
                    r,
                    s,
                    s2,
                    di,
                    side * (rh + 0.25),
                    lift,
                    curb,
                    false,
                );
                let walk_end = if corner.is_some() {
                    40.0
                } else {
                    rh + SIDEWALK_WIDTH
                };
                strip(
                    &mut mesh,
                    r,
                    s,
                    s2,
                    side * (rh + 0.25),
                    side * walk_end,
                    lift,
                    sidewalk,
                    true,
                );
                if let Some(c) = corner {
                    // The corner's curb face along the side road.
                    let e = if mid < c { s2 } else { s };
                    let q = [
                        r.point(e, di, ROAD_LIFT),
                        r.point(e, side * walk_end, ROAD_LIFT),
                        r.point(e, side * walk_end, lift),
                        r.point(e, di, lift),
                    ];
                    mesh.quad(q[0], q[1], q[2], q[3], curb);
                }
                // Terrain out to 70 m in steps, never folding over itself on tight bends.
                // On the inside of a bend the strips stop short of the bend's centre.
                let inner = r.inner_curvature(s - 2.0, s2 + 2.0, side);
                let limit = if inner > 1e-9 { 0.92 / inner } else { f64::MAX };
                let mut d_prev = walk_end;
                for d_next in [rh + SIDEWALK_WIDTH + 6.0, 30.0, 50.0, 70.0] {
                    let d_next = d_next.min(limit);
                    if d_next <= d_prev {
                        continue;
                    }
                    strip(
                        &mut mesh,
                        r,
                        s,
                        s2,
                        side * d_prev,
                        side * d_next,
                        0.0,
                        terrain,
                        true,
                    );
                    d_prev = d_next;
                }
            }
            s = s2;
        }
        // The ground inside the opening curve, where the strips above stop: a disc around
        // the bend's centre, under the road's inner edge.
        let r = &self.route;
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

    /// The camera's pose: on the ego car at the sequence's mounting height, pitched.
    pub(super) fn camera_pose(&self, time: f64) -> Isometry3<f64> {
        self.ego_pose(time, self.style.camera_height)
            * UnitQuaternion::from_axis_angle(
                &Vector3::y_axis(),
                -self.style.camera_pitch_deg.to_radians(),
            )
    }

    /// A point of the ego car `height` above its road contact, rigid with the car: on a
    /// slope it tilts with the car, so the camera and the bonnet keep their relative pose.
    pub(super) fn ego_pose(&self, time: f64, height: f64) -> Isometry3<f64> {
        let on_road = self
            .route
            .pose(self.ego_s0 + self.ego_speed * time, self.ego_d, 0.0, false);
        on_road * Translation3::new(0.0, 0.0, height)
    }
}

/// A ground strip from `s` to `s2` between lateral offsets `d0` and `d1` at `lift` above the
/// ground; with `attr`, its vertices carry (s, d) for the road and sidewalk textures.
#[allow(clippy::too_many_arguments)]
fn strip(
    mesh: &mut Mesh,
    r: &Route,
    s: f64,
    s2: f64,
    d0: f64,
    d1: f64,
    lift: f64,
    material: u32,
    attr: bool,
) {
    let p = [
        r.point(s, d0, lift),
        r.point(s2, d0, lift),
        r.point(s2, d1, lift),
        r.point(s, d1, lift),
    ];
    let a = if attr {
        [
            [s as f32, d0 as f32],
            [s2 as f32, d0 as f32],
            [s2 as f32, d1 as f32],
            [s as f32, d1 as f32],
        ]
    } else {
        [[0.0; 2]; 4]
    };
    mesh.tris.push(Tri {
        v: [p[0], p[1], p[2]],
        attr: [a[0], a[1], a[2]],
        material,
    });
    mesh.tris.push(Tri {
        v: [p[0], p[2], p[3]],
        attr: [a[0], a[2], a[3]],
        material,
    });
}
