//! The names of QoS override parameters, as rclcpp (Jazzy) spells them:
//! `qos_overrides./TOPIC.publisher.POLICY` and `qos_overrides./TOPIC.subscription.POLICY`.
//! Only the grammar: what the values mean is `qos_overrides`.

const PREFIX: &str = "qos_overrides.";

/// Which end of a topic an override is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    Publisher,
    Subscription,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Publisher => "publisher",
            Role::Subscription => "subscription",
        }
    }
}

/// A QoS policy that can be overridden.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    Reliability,
    History,
    Depth,
    Durability,
}

impl Policy {
    pub const ALL: [Policy; 4] = [
        Policy::Reliability,
        Policy::History,
        Policy::Depth,
        Policy::Durability,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Policy::Reliability => "reliability",
            Policy::History => "history",
            Policy::Depth => "depth",
            Policy::Durability => "durability",
        }
    }
}

/// The parameter name of `policy` of `topic`'s `role`.
pub fn name(topic: &str, role: Role, policy: Policy) -> String {
    format!("{PREFIX}{topic}.{}.{}", role.as_str(), policy.as_str())
}

/// `(topic, role, policy)` of a `qos_overrides.` parameter name; `None` for any other.
pub fn parse_name(name: &str) -> Option<(&str, Role, Policy)> {
    let rest = name.strip_prefix(PREFIX)?;
    let (rest, policy) = rest.rsplit_once('.')?;
    let (topic, role) = rest.rsplit_once('.')?;
    let role = match role {
        "publisher" => Role::Publisher,
        "subscription" => Role::Subscription,
        _ => return None,
    };
    let policy = Policy::ALL.into_iter().find(|p| p.as_str() == policy)?;
    topic.starts_with('/').then_some((topic, role, policy))
}
