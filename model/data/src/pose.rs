//! 6-DoF relative camera motion <-> nalgebra `Isometry3`, and trajectory composition.
//!
//! A relative motion `[tx, ty, tz, rx, ry, rz]` is the pose of camera t expressed in camera
//! t-1's frame: translation in metres, rotation as an axis-angle vector in radians (direction
//! = axis, norm = angle). A trajectory starts at the identity and composes on the right:
//! `P_0 = I`, `P_t = P_{t-1} * T_{t-1,t}`. The network predicts these relative motions; this
//! module turns them into absolute poses (and absolute ground truth back into targets).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Relative motion `[tx, ty, tz, rx, ry, rz]` -> isometry.
pub fn isometry_from_motion(motion: [f32; 6]) -> Isometry3<f64> {
    let m = motion.map(f64::from);
    Isometry3::from_parts(
        Translation3::new(m[0], m[1], m[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(m[3], m[4], m[5])),
    )
}

/// Isometry -> relative motion `[tx, ty, tz, rx, ry, rz]` (rotation angle in [0, pi]).
pub fn motion_from_isometry(iso: &Isometry3<f64>) -> [f32; 6] {
    let t = iso.translation.vector;
    let r = iso.rotation.scaled_axis();
    [t.x, t.y, t.z, r.x, r.y, r.z].map(|v| v as f32)
}

/// Composes relative motions into absolute poses. `motions[0]` is the first frame's own
/// motion, which is identity by construction and ignored: the trajectory starts at identity.
pub fn compose_trajectory(motions: &[[f32; 6]]) -> Vec<Isometry3<f64>> {
    let mut poses = Vec::with_capacity(motions.len());
    let mut current = Isometry3::identity();
    for (i, m) in motions.iter().enumerate() {
        if i > 0 {
            current *= isometry_from_motion(*m);
        }
        poses.push(current);
    }
    poses
}

/// The relative motions between consecutive absolute poses (the network's targets): entry 0 is
/// identity (zeros), entry t is `P_{t-1}^-1 * P_t`.
pub fn relative_motions(poses: &[Isometry3<f64>]) -> Vec<[f32; 6]> {
    let mut out = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        if i == 0 {
            out.push([0.0; 6]);
        } else {
            out.push(motion_from_isometry(&(poses[i - 1].inverse() * p)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn motion_round_trips_through_isometry() {
        let m = [0.5, -1.0, 2.0, 0.1, -0.2, 0.3];
        let back = motion_from_isometry(&isometry_from_motion(m));
        for (a, b) in m.iter().zip(back) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn trajectory_starts_at_identity_and_composes_in_the_moving_frame() {
        // Frame 1: move 1 m along x. Frame 2: turn 90 degrees about z, then move 1 m along the
        // (new) x, which is the world's y.
        let motions = [
            [9.0, 9.0, 9.0, 0.0, 0.0, 0.0], // ignored: the first frame is identity
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, FRAC_PI_2 as f32],
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ];
        let poses = compose_trajectory(&motions);
        assert_eq!(poses[0], Isometry3::identity());
        let p = poses[3].translation.vector;
        assert!((p - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-6, "{p:?}");
        assert!((poses[3].rotation.angle() - FRAC_PI_2).abs() < 1e-6);
    }

    #[test]
    fn relative_motions_invert_composition() {
        let motions = vec![
            [0.0; 6],
            [0.3, 0.1, -0.2, 0.01, 0.02, -0.03],
            [1.0, 0.0, 0.5, -0.1, 0.2, 0.05],
        ];
        let poses = compose_trajectory(&motions);
        let back = relative_motions(&poses);
        for (a, b) in motions.iter().flatten().zip(back.iter().flatten()) {
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
    }
}
