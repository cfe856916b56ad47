//! scenefilter-node: the ROS 2 side of scenefilter: the shared ROS context set-up, bag
//! replay over DDS, and the bag tools the binaries in `src/bin/` are built from.

pub mod bag_tools;
pub mod bag_view;
pub mod carla_bag;
pub mod logging;
pub mod netns;
pub mod raw_cdr;
pub mod replay;
pub mod ros_context;
pub mod viz;

// The perception node.
pub mod diagnostics;
pub mod ground_truth;
pub mod live;
pub mod lock;
pub mod offline;
pub mod outputs;
pub mod params;
pub mod pipeline;
pub mod prepare;
pub mod qos;
pub mod reject;
pub mod slot;
pub mod summary;
pub mod sync;
