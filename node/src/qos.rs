//! The DDS QoS profiles of scenefilter's topics, built in one place: reliable or best
//! effort, keep last `depth`, volatile.

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

/// Reliable (else best effort), keep last `depth`, volatile.
pub fn profile(reliable: bool, depth: usize) -> QosProfile {
    let base = QosProfile::publisher_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth });
    if reliable {
        base.reliability_reliable(WhenFull::DEFAULT)
    } else {
        base.reliability_best_effort()
    }
}

/// Reliable, keep last `depth`, volatile.
pub fn reliable(depth: usize) -> QosProfile {
    profile(true, depth)
}
