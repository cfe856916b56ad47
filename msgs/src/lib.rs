//! scenefilter-msgs: the ROS 2 (Jazzy) message types scenefilter speaks, laid out exactly as
//! ROS 2 puts them on the wire (CDR), with their `ros2msg` schema texts, conversions to
//! `image` buffers and nalgebra, and rosbag2 files (MCAP and sqlite3).
//!
//! Every type implements [`RosMessage`], which names it the way ROS does
//! (`sensor_msgs/msg/Image`) and carries the definition text rosbag2 and MCAP store.

pub mod bag;
pub mod builtin_interfaces;
pub mod cdr;
pub mod compressed;
pub mod diagnostic_msgs;
pub mod geometry;
pub mod geometry_msgs;
pub mod image;
pub mod nav_msgs;
pub mod rosgraph_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod tf2_msgs;

mod ros_message;
mod schema;

pub use cdr::{from_cdr, to_cdr, CdrError};
pub use ros_message::RosMessage;

/// Calls `$m!(args..., [type, type, ...])` with every message type this crate defines, in
/// a fixed order (that of [`bag::decode::known_types`]): the one list that the by-name
/// decoder, the tools and the `cdr` fuzz target all dispatch on.
#[macro_export]
macro_rules! for_each_message_type {
    ($m:ident $(, $arg:expr)*) => {
        $m! { $($arg,)* [
            $crate::builtin_interfaces::Time,
            $crate::builtin_interfaces::Duration,
            $crate::std_msgs::Header,
            $crate::sensor_msgs::Image,
            $crate::sensor_msgs::CameraInfo,
            $crate::sensor_msgs::RegionOfInterest,
            $crate::geometry_msgs::Vector3,
            $crate::geometry_msgs::Point,
            $crate::geometry_msgs::Quaternion,
            $crate::geometry_msgs::Pose,
            $crate::geometry_msgs::PoseStamped,
            $crate::geometry_msgs::PoseWithCovariance,
            $crate::geometry_msgs::Twist,
            $crate::geometry_msgs::TwistWithCovariance,
            $crate::geometry_msgs::Transform,
            $crate::geometry_msgs::TransformStamped,
            $crate::nav_msgs::Odometry,
            $crate::nav_msgs::Path,
            $crate::tf2_msgs::TFMessage,
            $crate::rosgraph_msgs::Clock,
            $crate::diagnostic_msgs::KeyValue,
            $crate::diagnostic_msgs::DiagnosticStatus,
            $crate::diagnostic_msgs::DiagnosticArray,
            $crate::sensor_msgs::CompressedImage,
        ] }
    };
}
