//! The DDS QoS profiles of scenefilter's topics, built in one place: reliable or best
//! effort, keep last `depth` (or all), volatile (or transient local), and the
//! `qos_overrides.` parameters applied over them.

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

use crate::params::qos_overrides::Policy;
use crate::params::{ParamValue, QosOverride};

/// The policies scenefilter sets on a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub reliable: bool,
    pub depth: usize,
    pub keep_all: bool,
    pub transient_local: bool,
}

impl Qos {
    /// Reliable (else best effort), keep last `depth`, volatile.
    pub fn new(reliable: bool, depth: usize) -> Qos {
        Qos {
            reliable,
            depth,
            keep_all: false,
            transient_local: false,
        }
    }

    /// With the policies `o` sets.
    pub fn with(self, o: QosOverride) -> Qos {
        Qos {
            reliable: o.reliable.unwrap_or(self.reliable),
            depth: o.depth.unwrap_or(self.depth),
            keep_all: o.keep_all.unwrap_or(self.keep_all),
            transient_local: o.transient_local.unwrap_or(self.transient_local),
        }
    }

    pub fn profile(self) -> QosProfile {
        let history = if self.keep_all {
            History::KeepAll
        } else {
            History::KeepLast { depth: self.depth }
        };
        let durability = if self.transient_local {
            Durability::TransientLocal
        } else {
            Durability::Volatile
        };
        let base = QosProfile::publisher_default()
            .durability(durability)
            .history(history);
        if self.reliable {
            base.reliability_reliable(WhenFull::DEFAULT)
        } else {
            base.reliability_best_effort()
        }
    }

    /// Each overridable policy's value, as its `qos_overrides.` parameter shows it.
    pub fn values(self) -> [(Policy, ParamValue); 4] {
        let s = |v: &str| ParamValue::Str(v.to_owned());
        [
            (
                Policy::Reliability,
                s(if self.reliable {
                    "reliable"
                } else {
                    "best_effort"
                }),
            ),
            (
                Policy::History,
                s(if self.keep_all {
                    "keep_all"
                } else {
                    "keep_last"
                }),
            ),
            (Policy::Depth, ParamValue::Int(self.depth as i64)),
            (
                Policy::Durability,
                s(if self.transient_local {
                    "transient_local"
                } else {
                    "volatile"
                }),
            ),
        ]
    }
}

/// Reliable (else best effort), keep last `depth`, volatile.
pub fn profile(reliable: bool, depth: usize) -> QosProfile {
    Qos::new(reliable, depth).profile()
}

/// Reliable, keep last `depth`, volatile.
pub fn reliable(depth: usize) -> QosProfile {
    profile(true, depth)
}

/// Best effort, keep last `depth`, volatile: ROS 2's sensor-data profile.
pub fn sensor_data(depth: usize) -> QosProfile {
    profile(false, depth)
}
