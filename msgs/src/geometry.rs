//! geometry_msgs <-> nalgebra: `Pose`, `Transform` and `Odometry` as `Isometry3<f64>`.
//!
//! Going from a message, a quaternion must be finite and of non-zero norm; it is then
//! normalised (ROS publishers often send slightly denormalised quaternions).

use nalgebra::{
    Isometry3, Quaternion as NaQuaternion, Translation3, UnitQuaternion, Vector3 as NaVector3,
};

use crate::geometry_msgs::{
    Point, Pose, PoseWithCovariance, Quaternion, Transform, TransformStamped, Twist,
    TwistWithCovariance, Vector3,
};
use crate::nav_msgs::Odometry;
use crate::std_msgs::Header;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    #[error("{field}: quaternion ({x}, {y}, {z}, {w}) is not finite or has zero norm")]
    BadQuaternion {
        field: &'static str,
        x: f64,
        y: f64,
        z: f64,
        w: f64,
    },
    #[error("{field}: position or translation is not finite")]
    NotFinite { field: &'static str },
}

fn unit_quaternion(
    q: &Quaternion,
    field: &'static str,
) -> Result<UnitQuaternion<f64>, GeometryError> {
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if !n.is_finite() || n < 1e-12 {
        return Err(GeometryError::BadQuaternion {
            field,
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        });
    }
    Ok(UnitQuaternion::from_quaternion(NaQuaternion::new(
        q.w, q.x, q.y, q.z,
    )))
}

fn translation(
    x: f64,
    y: f64,
    z: f64,
    field: &'static str,
) -> Result<Translation3<f64>, GeometryError> {
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        return Err(GeometryError::NotFinite { field });
    }
    Ok(Translation3::new(x, y, z))
}

impl From<UnitQuaternion<f64>> for Quaternion {
    fn from(q: UnitQuaternion<f64>) -> Self {
        Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }
    }
}

impl From<NaVector3<f64>> for Vector3 {
    fn from(v: NaVector3<f64>) -> Self {
        Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<Vector3> for NaVector3<f64> {
    fn from(v: Vector3) -> Self {
        NaVector3::new(v.x, v.y, v.z)
    }
}

impl From<&Isometry3<f64>> for Pose {
    fn from(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        Pose {
            position: Point {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: iso.rotation.into(),
        }
    }
}

impl TryFrom<&Pose> for Isometry3<f64> {
    type Error = GeometryError;
    fn try_from(p: &Pose) -> Result<Self, GeometryError> {
        let t = translation(p.position.x, p.position.y, p.position.z, "pose.position")?;
        let r = unit_quaternion(&p.orientation, "pose.orientation")?;
        Ok(Isometry3::from_parts(t, r))
    }
}

impl From<&Isometry3<f64>> for Transform {
    fn from(iso: &Isometry3<f64>) -> Self {
        Transform {
            translation: iso.translation.vector.into(),
            rotation: iso.rotation.into(),
        }
    }
}

impl TryFrom<&Transform> for Isometry3<f64> {
    type Error = GeometryError;
    fn try_from(tf: &Transform) -> Result<Self, GeometryError> {
        let v = tf.translation;
        let t = translation(v.x, v.y, v.z, "transform.translation")?;
        let r = unit_quaternion(&tf.rotation, "transform.rotation")?;
        Ok(Isometry3::from_parts(t, r))
    }
}

impl TryFrom<&Odometry> for Isometry3<f64> {
    type Error = GeometryError;
    /// The pose of `child_frame_id` in `header.frame_id`.
    fn try_from(odom: &Odometry) -> Result<Self, GeometryError> {
        Isometry3::try_from(&odom.pose.pose)
    }
}

impl Odometry {
    /// Odometry of `child_frame_id` at `pose` in `header.frame_id`, moving with
    /// `linear` (m/s) and `angular` (rad/s) velocity expressed in the child frame.
    /// Covariances are left at zero (unknown).
    pub fn from_isometry(
        header: Header,
        child_frame_id: impl Into<String>,
        pose: &Isometry3<f64>,
        linear: NaVector3<f64>,
        angular: NaVector3<f64>,
    ) -> Self {
        Odometry {
            header,
            child_frame_id: child_frame_id.into(),
            pose: PoseWithCovariance {
                pose: pose.into(),
                ..Default::default()
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: linear.into(),
                    angular: angular.into(),
                },
                ..Default::default()
            },
        }
    }
}

impl TransformStamped {
    /// The transform that places `child_frame_id` at `pose` in `header.frame_id`.
    pub fn from_isometry(
        header: Header,
        child_frame_id: impl Into<String>,
        pose: &Isometry3<f64>,
    ) -> Self {
        TransformStamped {
            header,
            child_frame_id: child_frame_id.into(),
            transform: pose.into(),
        }
    }
}
