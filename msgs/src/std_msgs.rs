//! std_msgs: `Header`, the stamp and frame of every stamped message.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::Time;
use crate::schema::ros_message;

/// std_msgs/Header.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Self {
        Self {
            stamp,
            frame_id: frame_id.into(),
        }
    }
}

ros_message!(
    Header,
    "std_msgs",
    "Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
    [Time]
);
