//! rosgraph_msgs: `Clock`, published on `/clock` for nodes that use simulated time.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::Time;
use crate::schema::ros_message;

/// rosgraph_msgs/Clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}

ros_message!(
    Clock,
    "rosgraph_msgs",
    "Clock",
    "builtin_interfaces/Time clock\n",
    [Time]
);
