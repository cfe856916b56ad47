//! QoS overrides as rclcpp (Jazzy) names them: `qos_overrides./TOPIC.publisher.POLICY` and
//! `qos_overrides./TOPIC.subscription.POLICY`, POLICY one of `reliability` (`reliable`,
//! `best_effort`), `history` (`keep_last`, `keep_all`), `depth` (an integer) and
//! `durability` (`volatile`, `transient_local`); TOPIC is the fully resolved name. Like
//! rclcpp's, they are read at start-up and read-only while the node runs.

use std::collections::BTreeMap;

use super::value::{ParamError, ParamSet, ParamValue};

pub use super::qos_names::{name, parse_name, Policy, Role};

/// The policies one override sets (`None`: the node's own choice).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QosOverride {
    pub reliable: Option<bool>,
    pub keep_all: Option<bool>,
    pub depth: Option<usize>,
    pub transient_local: Option<bool>,
}

/// Every override given, by topic and role.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct QosOverrides(BTreeMap<(String, Role), QosOverride>);

fn choice(name: &str, value: &str, yes: &str, no: &str) -> Result<bool, ParamError> {
    match value {
        v if v == yes => Ok(true),
        v if v == no => Ok(false),
        other => Err(ParamError::Invalid {
            name: name.to_owned(),
            reason: format!("`{other}` is not {yes} or {no}"),
        }),
    }
}

impl QosOverrides {
    /// The overrides in `p`, each value checked.
    pub fn from_set(p: &ParamSet) -> Result<Self, ParamError> {
        let mut all = BTreeMap::new();
        for (name, value) in p.iter() {
            let Some((topic, role, policy)) = parse_name(name) else {
                continue;
            };
            let o: &mut QosOverride = all.entry((topic.to_owned(), role)).or_default();
            match (policy, value) {
                (Policy::Depth, ParamValue::Int(d)) if (1..=10_000).contains(d) => {
                    o.depth = Some(*d as usize)
                }
                (Policy::Depth, v) => {
                    return Err(ParamError::Invalid {
                        name: name.clone(),
                        reason: format!("{v} is not in 1..=10000"),
                    })
                }
                (Policy::Reliability, ParamValue::Str(v)) => {
                    o.reliable = Some(choice(name, v, "reliable", "best_effort")?)
                }
                (Policy::History, ParamValue::Str(v)) => {
                    o.keep_all = Some(choice(name, v, "keep_all", "keep_last")?)
                }
                (Policy::Durability, ParamValue::Str(v)) => {
                    o.transient_local = Some(choice(name, v, "transient_local", "volatile")?)
                }
                (_, v) => {
                    return Err(ParamError::Type {
                        name: name.clone(),
                        expected: "string",
                        value: v.to_string(),
                    })
                }
            }
        }
        Ok(QosOverrides(all))
    }

    /// The override of `topic`'s `role`, if any.
    pub fn get(&self, topic: &str, role: Role) -> QosOverride {
        self.0
            .get(&(topic.to_owned(), role))
            .copied()
            .unwrap_or_default()
    }

    /// The topics and roles overridden.
    pub fn keys(&self) -> impl Iterator<Item = (&str, Role)> {
        self.0.keys().map(|(t, r)| (t.as_str(), *r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_as_rclcpp_spells_them() {
        let n = name("/scenefilter/depth", Role::Publisher, Policy::Reliability);
        assert_eq!(n, "qos_overrides./scenefilter/depth.publisher.reliability");
        assert_eq!(
            parse_name(&n),
            Some(("/scenefilter/depth", Role::Publisher, Policy::Reliability))
        );
        assert_eq!(
            parse_name("qos_overrides./camera/image_raw.subscription.depth"),
            Some(("/camera/image_raw", Role::Subscription, Policy::Depth))
        );
        assert_eq!(parse_name("qos_overrides./a.reader.depth"), None);
        assert_eq!(parse_name("qos_overrides./a.publisher.lifespan"), None);
        assert_eq!(parse_name("qos_overrides.a.publisher.depth"), None);
        assert_eq!(parse_name("sync_slop"), None);
    }

    #[test]
    fn values_are_checked() {
        let mut p = ParamSet::default();
        let n = name("/scenefilter/depth", Role::Publisher, Policy::Reliability);
        p.set(&n, ParamValue::Str("reliable".into())).unwrap();
        let d = name("/scenefilter/depth", Role::Publisher, Policy::Depth);
        p.set(&d, ParamValue::Int(3)).unwrap();
        let o = QosOverrides::from_set(&p).unwrap();
        let got = o.get("/scenefilter/depth", Role::Publisher);
        assert_eq!(
            (got.reliable, got.depth, got.keep_all),
            (Some(true), Some(3), None)
        );
        p.set(&n, ParamValue::Str("sometimes".into())).unwrap();
        let e = QosOverrides::from_set(&p).unwrap_err().to_string();
        assert!(e.contains("reliability") && e.contains("sometimes"), "{e}");
        assert!(p.set(&d, ParamValue::Str("x".into())).is_err());
    }
}
