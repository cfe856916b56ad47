//! The trait every message type of the crate implements.

/// A ROS 2 message type: its name as ROS spells it and its `.msg` definition.
pub trait RosMessage: serde::Serialize + serde::de::DeserializeOwned {
    /// The package, e.g. `sensor_msgs`.
    const PACKAGE: &'static str;
    /// The type's short name, e.g. `Image`.
    const NAME: &'static str;

    /// The full ROS 2 name, `sensor_msgs/msg/Image`, as rosbag2 metadata writes it.
    fn type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }

    /// The `ros2msg` schema text: this type's `.msg` text, then each type it depends on
    /// after a line of 80 `=` and `MSG: pkg/Type`, as MCAP and rosbag2 store it.
    fn definition() -> String;
}
