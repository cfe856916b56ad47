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
pub mod lifecycle_msgs;
pub mod nav_msgs;
pub mod rosgraph_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod tf2_msgs;

mod message_types;
mod ros_message;
mod schema;

pub use cdr::{from_cdr, to_cdr, CdrError};
pub use ros_message::RosMessage;
