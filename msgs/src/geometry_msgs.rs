//! geometry_msgs: points, vectors, quaternions, poses, twists and transforms, with the
//! covariance arrays ROS sends as fixed `float64[36]` (no length prefix on the wire).

use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

use crate::schema::ros_message;
use crate::std_msgs::Header;

/// A 6x6 row-major covariance over (x, y, z, rot x, rot y, rot z).
pub type Covariance = [f64; 36];

/// geometry_msgs/Vector3.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// geometry_msgs/Point.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// geometry_msgs/Quaternion (x, y, z, w); the ROS default is the identity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// geometry_msgs/Pose.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// geometry_msgs/PoseStamped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// geometry_msgs/PoseWithCovariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    #[serde(with = "BigArray")]
    pub covariance: Covariance,
}

/// geometry_msgs/Twist: linear (m/s) and angular (rad/s) velocity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// geometry_msgs/TwistWithCovariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    #[serde(with = "BigArray")]
    pub covariance: Covariance,
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        Self {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

/// geometry_msgs/Transform.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// geometry_msgs/TransformStamped: `header.frame_id` is the parent, `child_frame_id` the
/// frame the transform moves into it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

const XYZ: &str = "float64 x\nfloat64 y\nfloat64 z\n";

ros_message!(Vector3, "geometry_msgs", "Vector3", XYZ, []);
ros_message!(Point, "geometry_msgs", "Point", XYZ, []);
ros_message!(
    Quaternion,
    "geometry_msgs",
    "Quaternion",
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    []
);
ros_message!(
    Pose,
    "geometry_msgs",
    "Pose",
    "Point position\nQuaternion orientation\n",
    [Point, Quaternion]
);
ros_message!(
    PoseStamped,
    "geometry_msgs",
    "PoseStamped",
    "std_msgs/Header header\nPose pose\n",
    [Header, Pose]
);
ros_message!(
    PoseWithCovariance,
    "geometry_msgs",
    "PoseWithCovariance",
    "Pose pose\nfloat64[36] covariance\n",
    [Pose]
);
ros_message!(
    Twist,
    "geometry_msgs",
    "Twist",
    "Vector3 linear\nVector3 angular\n",
    [Vector3]
);
ros_message!(
    TwistWithCovariance,
    "geometry_msgs",
    "TwistWithCovariance",
    "Twist twist\nfloat64[36] covariance\n",
    [Twist]
);
ros_message!(
    Transform,
    "geometry_msgs",
    "Transform",
    "Vector3 translation\nQuaternion rotation\n",
    [Vector3, Quaternion]
);
ros_message!(
    TransformStamped,
    "geometry_msgs",
    "TransformStamped",
    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    [Header, Transform]
);
