//! The ROS 2 context every scenefilter process starts with: domain from `ROS_DOMAIN_ID`,
//! and the DDS participant kept on 127.0.0.1 unless the user opts out.
//!
//! ros2-client's `Context::new()` ignores `ROS_DOMAIN_ID` and multicasts discovery on
//! every interface; this module reads the ROS variables itself and builds the participant
//! with `with_only_networks([127.0.0.1])` whenever the traffic must stay on this machine:
//! `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` (Jazzy), `ROS_LOCALHOST_ONLY=1` (Humble), or
//! neither variable set (scenefilter's own default, so a test or a demo never reaches the
//! LAN by accident). `SCENEFILTER_ALLOW_NETWORK=1` or [`RosEnv::allow_network`] opts out.

use std::net::Ipv4Addr;

use ros2_client::{Context, MessageTypeName, Node, NodeName, NodeOptions};
use scenefilter_msgs::RosMessage;

/// Opting out of scenefilter's localhost-only default.
pub const ALLOW_NETWORK_VAR: &str = "SCENEFILTER_ALLOW_NETWORK";

/// Why a context could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RosContextError {
    #[error("ROS_DOMAIN_ID=`{0}` is not a domain id (an integer 0 to 232)")]
    DomainId(String),
    #[error(
        "ROS_AUTOMATIC_DISCOVERY_RANGE=`{0}` is not one of LOCALHOST, SUBNET, OFF, SYSTEM_DEFAULT"
    )]
    DiscoveryRange(String),
    #[error("cannot create the DDS participant on domain {domain}: {message}")]
    Participant { domain: u16, message: String },
    #[error("cannot create node `{name}`: {message}")]
    Node { name: String, message: String },
}

/// The ROS environment of this process, as it bears on the DDS participant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosEnv {
    pub domain_id: u16,
    /// Keep the participant on 127.0.0.1.
    pub localhost_only: bool,
}

impl RosEnv {
    /// Reads `ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE`, `ROS_LOCALHOST_ONLY` and
    /// `SCENEFILTER_ALLOW_NETWORK` from the environment.
    pub fn from_env() -> Result<Self, RosContextError> {
        Self::from_vars(|name| std::env::var(name).ok())
    }

    /// [`RosEnv::from_env`] with the variables looked up by `get` (for tests).
    pub fn from_vars(get: impl Fn(&str) -> Option<String>) -> Result<Self, RosContextError> {
        let domain_id = match get("ROS_DOMAIN_ID").map(|s| s.trim().to_owned()) {
            None => 0,
            Some(s) if s.is_empty() => 0,
            Some(s) => match s.parse::<u16>() {
                Ok(n) if n <= 232 => n,
                _ => return Err(RosContextError::DomainId(s)),
            },
        };
        let range = get("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .map(|s| s.trim().to_ascii_uppercase())
            .filter(|s| !s.is_empty());
        let localhost_var = get("ROS_LOCALHOST_ONLY").map(|s| s.trim() == "1");
        let allow_network = get(ALLOW_NETWORK_VAR).is_some_and(|s| s.trim() == "1");
        let localhost_only = match range.as_deref() {
            Some("LOCALHOST") | Some("OFF") => true,
            Some("SUBNET") => false,
            Some("SYSTEM_DEFAULT") => localhost_var.unwrap_or(!allow_network),
            Some(other) => return Err(RosContextError::DiscoveryRange(other.to_owned())),
            None => match localhost_var {
                Some(true) => true,
                // ROS_LOCALHOST_ONLY=0 asks for the network explicitly.
                Some(false) => false,
                None => !allow_network,
            },
        };
        Ok(RosEnv {
            domain_id,
            localhost_only,
        })
    }

    /// Lets the participant use every interface (the `--allow-network` flag).
    pub fn allow_network(mut self) -> Self {
        self.localhost_only = false;
        self
    }

    /// Overrides the domain (a `--domain-id` flag).
    pub fn with_domain(mut self, domain_id: u16) -> Self {
        self.domain_id = domain_id;
        self
    }

    /// Creates the ros2-client context.
    pub fn context(&self) -> Result<Context, RosContextError> {
        let mut builder = rustdds::DomainParticipantBuilder::new(self.domain_id);
        if self.localhost_only {
            builder = builder.with_only_networks([Ipv4Addr::LOCALHOST]);
        }
        let participant = builder.build().map_err(|e| RosContextError::Participant {
            domain: self.domain_id,
            message: e.to_string(),
        })?;
        Context::from_domain_participant(participant).map_err(|e| RosContextError::Participant {
            domain: self.domain_id,
            message: e.to_string(),
        })
    }
}

/// Creates a node `/namespace/name` and spawns its spinner (discovery, parameter
/// services, `/clock` for `use_sim_time`) on the current tokio runtime.
pub fn start_node(
    context: &Context,
    namespace: &str,
    name: &str,
    options: NodeOptions,
) -> Result<Node, RosContextError> {
    let full = format!("{namespace}/{name}");
    let node_error = |message: String| RosContextError::Node {
        name: full.clone(),
        message,
    };
    let node_name = NodeName::new(namespace, name).map_err(|e| node_error(format!("{e:?}")))?;
    let mut node = context
        .new_node(node_name, options)
        .map_err(|e| node_error(format!("{e:?}")))?;
    let spinner = node.spinner().map_err(|e| node_error(format!("{e:?}")))?;
    tokio::spawn(spinner.spin());
    Ok(node)
}

/// The DDS type name of message type `T` (`sensor_msgs::msg::dds_::Image_`, from its
/// package and name).
pub fn type_name<T: RosMessage>() -> MessageTypeName {
    MessageTypeName::new(T::PACKAGE, T::NAME)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(vars: &[(&str, &str)]) -> Result<RosEnv, RosContextError> {
        let vars: Vec<(String, String)> = vars
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        RosEnv::from_vars(|name| vars.iter().find(|(k, _)| k == name).map(|(_, v)| v.clone()))
    }

    #[test]
    fn localhost_unless_asked_otherwise() {
        assert_eq!(
            env(&[]).unwrap(),
            RosEnv {
                domain_id: 0,
                localhost_only: true
            }
        );
        assert!(!env(&[(ALLOW_NETWORK_VAR, "1")]).unwrap().localhost_only);
        assert!(
            env(&[("ROS_LOCALHOST_ONLY", "1"), (ALLOW_NETWORK_VAR, "1")])
                .unwrap()
                .localhost_only
        );
        assert!(
            env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost")])
                .unwrap()
                .localhost_only
        );
        assert!(
            !env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")])
                .unwrap()
                .localhost_only
        );
        assert!(!env(&[("ROS_LOCALHOST_ONLY", "0")]).unwrap().localhost_only);
        assert!(!env(&[]).unwrap().allow_network().localhost_only);
    }

    #[test]
    fn domain_id_is_read_and_checked() {
        assert_eq!(env(&[("ROS_DOMAIN_ID", "42")]).unwrap().domain_id, 42);
        assert!(matches!(
            env(&[("ROS_DOMAIN_ID", "300")]),
            Err(RosContextError::DomainId(_))
        ));
        assert!(matches!(
            env(&[("ROS_DOMAIN_ID", "x")]),
            Err(RosContextError::DomainId(_))
        ));
        assert!(env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "everywhere")]).is_err());
    }
}
