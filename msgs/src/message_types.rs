//! The one list of the message types this crate defines (exported at the crate root as
//! [`for_each_message_type!`](crate::for_each_message_type)).

/// Calls `$m!(args..., [type, type, ...])` with every message type this crate defines, in
/// a fixed order (that of [`crate::bag::decode::known_types`]): the one list that the by-name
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
            $crate::lifecycle_msgs::State,
            $crate::lifecycle_msgs::Transition,
            $crate::lifecycle_msgs::TransitionDescription,
            $crate::lifecycle_msgs::TransitionEvent,
        ] }
    };
}
