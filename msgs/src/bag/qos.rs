//! The QoS profiles rosbag2 records for each topic (`offered_qos_profiles`), with the
//! policy values as rmw numbers them.
//!
//! Version 9 `metadata.yaml` (Jazzy) stores them as a YAML list with lower-case names
//! (`keep_last`, `reliable`, ...); older versions and the MCAP channel metadata store a
//! YAML *string*, with either the names or rmw's integers. [`QosProfile`] reads every
//! form and writes the Jazzy one.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The four policy enums: each variant with the lower-case name Jazzy writes, in rmw's
/// order, so a variant's rmw integer is its position.
macro_rules! policy_enums {
    ($($(#[$doc:meta])* $name:ident { $($variant:ident $text:literal),* $(,)? })*) => {$(
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($variant),* }

        impl $name {
            const ALL: &'static [$name] = &[$($name::$variant),*];
            /// The rmw integer of this value.
            pub fn as_int(self) -> u8 { self as u8 }
            /// The lower-case name Jazzy writes.
            pub fn as_str(self) -> &'static str { match self { $($name::$variant => $text),* } }
            fn from_int(n: i64) -> Option<Self> {
                usize::try_from(n).ok().and_then(|i| Self::ALL.get(i).copied())
            }
            fn from_name(s: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|v| v.as_str().eq_ignore_ascii_case(s))
            }
        }

        impl Serialize for $name {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.as_str())
            }
        }

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                #[derive(Deserialize)]
                #[serde(untagged)]
                enum IntOrName { Int(i64), Name(String) }
                let value = IntOrName::deserialize(d)?;
                let parsed = match &value {
                    IntOrName::Int(n) => $name::from_int(*n),
                    IntOrName::Name(s) => $name::from_name(s),
                };
                parsed.ok_or_else(|| {
                    let shown = match value { IntOrName::Int(n) => n.to_string(), IntOrName::Name(s) => s };
                    serde::de::Error::custom(format!(
                        concat!("unknown ", stringify!($name), " `{}`"), shown))
                })
            }
        }
    )*};
}

policy_enums! {
    /// History policy.
    History {
        SystemDefault "system_default", KeepLast "keep_last", KeepAll "keep_all", Unknown "unknown",
    }
    /// Reliability policy.
    Reliability {
        SystemDefault "system_default", Reliable "reliable", BestEffort "best_effort",
        Unknown "unknown", BestAvailable "best_available",
    }
    /// Durability policy.
    Durability {
        SystemDefault "system_default", TransientLocal "transient_local", Volatile "volatile",
        Unknown "unknown", BestAvailable "best_available",
    }
    /// Liveliness policy.
    Liveliness {
        SystemDefault "system_default", Automatic "automatic", ManualByNode "manual_by_node",
        ManualByTopic "manual_by_topic", Unknown "unknown", BestAvailable "best_available",
    }
}

/// A QoS duration as rmw writes it: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct QosDuration {
    pub sec: i64,
    pub nsec: u64,
}

impl QosDuration {
    /// `RMW_DURATION_INFINITE` as Jazzy's recorder writes it (i64::MAX nanoseconds).
    pub const INFINITE: QosDuration = QosDuration {
        sec: 9_223_372_036,
        nsec: 854_775_807,
    };
    /// "Unspecified" (0, 0): the middleware default.
    pub const UNSPECIFIED: QosDuration = QosDuration { sec: 0, nsec: 0 };

    /// True for zero (unspecified) or the infinite marker: no limit in either case.
    pub fn is_unlimited(&self) -> bool {
        *self == Self::UNSPECIFIED || *self == Self::INFINITE
    }

    /// As a std duration, `None` when unlimited.
    pub fn as_std(&self) -> Option<std::time::Duration> {
        if self.is_unlimited() || self.sec < 0 {
            None
        } else {
            Some(
                std::time::Duration::new(self.sec as u64, 0)
                    + std::time::Duration::from_nanos(self.nsec),
            )
        }
    }
}

/// One offered QoS profile of a recorded publisher.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct QosProfile {
    pub history: History,
    pub depth: u32,
    pub reliability: Reliability,
    pub durability: Durability,
    pub deadline: QosDuration,
    pub lifespan: QosDuration,
    pub liveliness: Liveliness,
    pub liveliness_lease_duration: QosDuration,
    pub avoid_ros_namespace_conventions: bool,
}

impl QosProfile {
    /// What a default rclcpp publisher offers (reliable, volatile, keep last 10), as the
    /// recorder reports it.
    pub fn reliable(depth: u32) -> Self {
        QosProfile {
            history: History::KeepLast,
            depth,
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            deadline: QosDuration::INFINITE,
            lifespan: QosDuration::INFINITE,
            liveliness: Liveliness::Automatic,
            liveliness_lease_duration: QosDuration::INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }

    /// ROS 2's sensor-data profile: best effort, keep last `depth`.
    pub fn sensor_data(depth: u32) -> Self {
        QosProfile {
            reliability: Reliability::BestEffort,
            ..Self::reliable(depth)
        }
    }

    /// A latched publisher (`/tf_static`): reliable, transient local, keep last 1.
    pub fn latched() -> Self {
        QosProfile {
            durability: Durability::TransientLocal,
            ..Self::reliable(1)
        }
    }
}

/// Parses `offered_qos_profiles` given as a YAML string (MCAP channel metadata, sqlite3
/// `topics` rows, metadata.yaml before version 9). An empty string is no profiles.
pub fn parse_qos_text(text: &str) -> Result<Vec<QosProfile>, String> {
    if text.trim().is_empty() {
        return Ok(Vec::new());
    }
    let parsed: Option<Vec<QosProfile>> =
        serde_yaml::from_str(text).map_err(|e| format!("offered_qos_profiles: {e}"))?;
    Ok(parsed.unwrap_or_default())
}

/// Writes profiles as the YAML string that goes into MCAP channel metadata (Jazzy form:
/// a block list with lower-case names; empty string for none).
pub fn qos_to_text(profiles: &[QosProfile]) -> String {
    if profiles.is_empty() {
        return String::new();
    }
    // Serialising plain structs to a String cannot fail.
    serde_yaml::to_string(profiles)
        .unwrap_or_default()
        .trim_end()
        .to_owned()
}

/// `offered_qos_profiles` as it may appear in metadata.yaml: a list (v9) or a YAML string
/// (v4-v8). Always written as a list.
pub(crate) mod list_or_text {
    use super::*;

    pub fn serialize<S: Serializer>(v: &[QosProfile], s: S) -> Result<S::Ok, S::Error> {
        v.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<QosProfile>, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum ListOrText {
            List(Vec<QosProfile>),
            Text(String),
        }
        match Option::<ListOrText>::deserialize(d)? {
            None => Ok(Vec::new()),
            Some(ListOrText::List(v)) => Ok(v),
            Some(ListOrText::Text(t)) => parse_qos_text(&t).map_err(serde::de::Error::custom),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_integer_and_named_forms_alike() {
        let ints = "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 2\n  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false\n";
        let parsed = parse_qos_text(ints).unwrap();
        assert_eq!(parsed.len(), 1);
        assert_eq!(parsed[0].history, History::KeepLast);
        assert_eq!(parsed[0].reliability, Reliability::BestEffort);
        assert_eq!(parsed[0].depth, 5);
        let text = qos_to_text(&parsed);
        assert!(text.contains("reliability: best_effort"), "{text}");
        assert_eq!(parse_qos_text(&text).unwrap(), parsed);
    }

    #[test]
    fn rmw_integers_are_the_positions() {
        assert_eq!(History::KeepAll.as_int(), 2);
        assert_eq!(Reliability::BestAvailable.as_int(), 4);
        assert_eq!(Durability::Volatile.as_int(), 2);
        assert_eq!(Liveliness::ManualByTopic.as_int(), 3);
        assert_eq!(Liveliness::from_int(5), Some(Liveliness::BestAvailable));
        assert_eq!(Liveliness::from_int(6), None);
        assert_eq!(History::from_int(-1), None);
        assert_eq!(
            Durability::from_name("Transient_Local"),
            Some(Durability::TransientLocal)
        );
    }

    #[test]
    fn rejects_unknown_policy_names() {
        let bad = "- history: sometimes\n  depth: 5\n  reliability: 2\n  durability: 2\n  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false\n";
        let err = parse_qos_text(bad).unwrap_err();
        assert!(err.contains("sometimes"), "{err}");
        assert!(parse_qos_text("").unwrap().is_empty());
    }
}
