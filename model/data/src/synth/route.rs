//! The road: a centreline over hilly terrain ([`Route`]), the opening curve that makes even a
//! short sequence turn ([`Curve`]), the [`Manoeuvre`] it stands for, and the road's widths.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::style::TownStyle;

pub(super) const LANE_WIDTH: f64 = 3.5;
pub(super) const PARKING_WIDTH: f64 = 2.3;
pub(super) const SIDEWALK_WIDTH: f64 = 3.0;
pub(super) const ROAD_LIFT: f64 = 0.04;
pub(super) const CURB_HEIGHT: f64 = 0.15;
pub(super) const ROUTE_STEP: f64 = 1.0;

/// What the ego car does in the first metres of its route, where a 20-frame sequence is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Manoeuvre {
    /// A straight road.
    Straight,
    /// A town bend: radius 40-150 m.
    Bend,
    /// A turn at an intersection: about 90 degrees at a radius just wide enough for the road.
    Turn,
}

/// The curve that the route starts with: it begins `start` metres along the route (the
/// camera starts at 0), turns by `angle` (rad, left positive) at curvature `kappa` (1/m,
/// signed), with linear curvature ramps of `ramp` metres at both ends (a clothoid, as roads
/// are built, so the yaw rate has no step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Curve {
    pub(super) start: f64,
    pub(super) kappa: f64,
    pub(super) angle: f64,
    pub(super) ramp: f64,
}

impl Curve {
    /// Arc length of the whole curve.
    pub(super) fn length(&self) -> f64 {
        self.angle.abs() / self.kappa.abs() + self.ramp
    }

    /// Curvature at arc length `s`: ramp up, hold, ramp down.
    pub(super) fn kappa_at(&self, s: f64) -> f64 {
        let u = s - self.start;
        let len = self.length();
        if u <= 0.0 || u >= len {
            0.0
        } else if u < self.ramp {
            self.kappa * u / self.ramp
        } else if u > len - self.ramp {
            self.kappa * (len - u) / self.ramp
        } else {
            self.kappa
        }
    }
}

/// A centreline sampled every metre over hilly terrain.
pub(super) struct Route {
    pub(super) xy: Vec<[f64; 2]>,
    pub(super) heading: Vec<f64>,
    /// Signed curvature (1/m, left positive) at each sample.
    pub(super) kappa: Vec<f64>,
    pub(super) s_min: f64,
    pub(super) hills: [f64; 8],
}

impl Route {
    /// A route of `length` metres past the camera: the opening `curve` (if any), then
    /// straights and bends drawn at the town's curviness.
    pub(super) fn new(
        rng: &mut ChaCha8Rng,
        length: f64,
        style: &TownStyle,
        curve: Option<Curve>,
    ) -> Route {
        let s_min = -40.0;
        let n = ((length - s_min) / ROUTE_STEP) as usize + 2;
        let mut xy = Vec::with_capacity(n);
        let mut heading = Vec::with_capacity(n);
        let mut kappas = Vec::with_capacity(n);
        let (mut x, mut y, mut th) = (0.0, 0.0, rng.random_range(0.0..std::f64::consts::TAU));
        // The random bends start after the opening curve, and not before 20 m: the camera
        // starts on a straight unless the opening curve says otherwise.
        let free_from = curve.map_or(20.0, |c| (c.start + c.length() + 15.0).max(20.0));
        let mut kappa = 0.0;
        let mut seg_left = 0.0;
        for i in 0..n {
            let s = s_min + i as f64 * ROUTE_STEP;
            if s >= free_from && seg_left <= 0.0 {
                seg_left = rng.random_range(30.0..110.0);
                kappa = if rng.random_bool(style.curviness) {
                    let r = rng.random_range(45.0..180.0);
                    if rng.random_bool(0.5) {
                        1.0 / r
                    } else {
                        -1.0 / r
                    }
                } else {
                    0.0
                };
            }
            let k = if s < free_from {
                curve.map_or(0.0, |c| c.kappa_at(s + 0.5 * ROUTE_STEP))
            } else {
                kappa
            };
            xy.push([x, y]);
            heading.push(th);
            kappas.push(k);
            th += k * ROUTE_STEP;
            x += th.cos() * ROUTE_STEP;
            y += th.sin() * ROUTE_STEP;
            if s >= free_from {
                seg_left -= ROUTE_STEP;
            }
        }
        let a = style.hill_amplitude;
        let hills = [
            a * rng.random_range(0.5..1.0),
            rng.random_range(120.0..260.0),
            rng.random_range(0.0..6.3),
            a * rng.random_range(0.2..0.5),
            rng.random_range(60.0..120.0),
            rng.random_range(0.0..6.3),
            rng.random_range(0.0..6.3),
            rng.random_range(0.0..6.3),
        ];
        Route {
            xy,
            heading,
            kappa: kappas,
            s_min,
            hills,
        }
    }

    /// The largest curvature towards side `side` (+1 left, -1 right) over `[s0, s1]`:
    /// positive when that side is the inside of a bend there.
    pub(super) fn inner_curvature(&self, s0: f64, s1: f64, side: f64) -> f64 {
        let last = self.kappa.len() - 1;
        let i0 = (((s0 - self.s_min) / ROUTE_STEP).floor().max(0.0) as usize).min(last);
        let i1 = (((s1 - self.s_min) / ROUTE_STEP).ceil().max(0.0) as usize).min(last);
        self.kappa[i0..=i1]
            .iter()
            .map(|k| k * side)
            .fold(0.0, f64::max)
    }

    /// Whether a straight object spanning `[s0, s1]` along the route, from lateral distance
    /// `near` to `far` on side `side`, stays clear of the road: on the inside of a bend a
    /// straight box bulges towards the road by its sagitta, and past the bend's centre the
    /// offset curve folds over itself.
    pub(super) fn clear_of_road(
        &self,
        s0: f64,
        s1: f64,
        side: f64,
        near: f64,
        far: f64,
        gap: f64,
    ) -> bool {
        let k = self.inner_curvature(s0 - 2.0, s1 + 2.0, side);
        if k <= 1e-9 {
            return true;
        }
        let radius = 1.0 / k;
        let near_radius = radius - near;
        if radius - far < 2.0 || near_radius <= 0.0 {
            return false;
        }
        let half = 0.5 * (s1 - s0);
        half * half / (2.0 * near_radius) < gap
    }

    pub(super) fn s_max(&self) -> f64 {
        self.s_min + (self.xy.len() - 2) as f64 * ROUTE_STEP
    }

    /// Terrain height at a world position (smooth rolling hills).
    pub(super) fn ground(&self, x: f64, y: f64) -> f64 {
        let h = &self.hills;
        h[0] * (x / h[1] + h[2]).sin() * (y / h[1] * 0.8 + h[6]).cos()
            + h[3] * ((x + 0.6 * y) / h[4] + h[5]).sin()
            + 0.2 * h[3] * ((y - 0.4 * x) / 37.0 + h[7]).sin()
    }

    /// Centreline point and heading at arc length `s`.
    pub(super) fn frame(&self, s: f64) -> ([f64; 2], f64) {
        let f = ((s - self.s_min) / ROUTE_STEP).clamp(0.0, (self.xy.len() - 2) as f64);
        let i = f.floor() as usize;
        let w = f - i as f64;
        let a = self.xy[i];
        let b = self.xy[i + 1];
        let th = self.heading[i] + (self.heading[i + 1] - self.heading[i]) * w;
        ([a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w], th)
    }

    /// World point at arc length `s`, lateral offset `d` (left positive), `lift` above ground.
    pub(super) fn point(&self, s: f64, d: f64, lift: f64) -> Vector3<f64> {
        let (c, th) = self.frame(s);
        let x = c[0] - th.sin() * d;
        let y = c[1] + th.cos() * d;
        Vector3::new(x, y, self.ground(x, y) + lift)
    }

    /// Pose on the road at `s`, `d` facing along the road (or against it), pitched with the
    /// slope; `height` above the road surface.
    pub(super) fn pose(&self, s: f64, d: f64, height: f64, backwards: bool) -> Isometry3<f64> {
        let p = self.point(s, d, ROAD_LIFT + height);
        let (_, th) = self.frame(s);
        let ahead = self.point(s + 1.0, d, 0.0).z - self.point(s - 1.0, d, 0.0).z;
        let pitch = -(ahead / 2.0).atan();
        let yaw = if backwards {
            th + std::f64::consts::PI
        } else {
            th
        };
        let pitch = if backwards { -pitch } else { pitch };
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
        Isometry3::from_parts(Translation3::from(p), rot)
    }
}
