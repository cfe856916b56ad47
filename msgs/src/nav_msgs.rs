//! nav_msgs: `Odometry` and `Path`.

use serde::{Deserialize, Serialize};

use crate::geometry_msgs::{PoseStamped, PoseWithCovariance, TwistWithCovariance};
use crate::schema::ros_message;
use crate::std_msgs::Header;

/// nav_msgs/Odometry: the pose of `child_frame_id` in `header.frame_id`, and its twist in
/// `child_frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// nav_msgs/Path.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}

ros_message!(
    Odometry,
    "nav_msgs",
    "Odometry",
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    [Header, PoseWithCovariance, TwistWithCovariance]
);
ros_message!(
    Path,
    "nav_msgs",
    "Path",
    "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    [Header, PoseStamped]
);
