//! Topics of the live node, created under their resolved and remapped names: the inputs'
//! and the outputs' alike.

use ros2_client::{MessageTypeName, Name, Node, QosProfile};

use crate::params::CommandLine;

/// Creates topic `name` (resolved and remapped as the command line says).
pub(super) fn topic(
    node: &mut Node,
    cl: &CommandLine,
    name: &str,
    type_name: MessageTypeName,
    q: &QosProfile,
) -> anyhow::Result<(rustdds::Topic, String)> {
    let resolved = cl.resolve_topic(name);
    let ros_name = Name::parse(&resolved)
        .map_err(|e| anyhow::anyhow!("topic `{resolved}` (from `{name}`): {e:?}"))?;
    let t = node
        .create_topic(&ros_name, type_name, q)
        .map_err(|e| anyhow::anyhow!("topic `{resolved}`: {e:?}"))?;
    Ok((t, resolved))
}
