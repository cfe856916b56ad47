//! The perception node's parameters: their names, defaults and types; the command line
//! (`--ros-args -p name:=value -r from:=to --params-file F` as rclcpp reads them, plus
//! plain `--name value` flags), ROS 2 YAML parameter files (`node: {ros__parameters: ..}`,
//! wildcards `/**` and `*`), topic name resolution (`~/x`, relative, absolute, remaps), and
//! the typed [`NodeParams`] the rest of the node reads.
//!
//! Sources apply in command-line order over the defaults, as rclcpp applies them, so a
//! later `-p` overrides an earlier `--params-file` and vice versa.
//!
//!
//! The files, by role: [`value`] (values, the declared parameters, the current set),
//! [`yaml`] (parameter files), [`command_line`], [`names`] (name resolution) and [`typed`]
//! (the checked [`NodeParams`]). They use serde_yaml, serde_json and the Rerun sink type of
//! `scenefilter_viz` only, so the `params` fuzz target compiles this folder without
//! burn or DDS.

pub mod command_line;
pub mod names;
pub mod qos_names;
pub mod qos_overrides;
pub mod typed;
pub mod value;
pub mod yaml;

pub use command_line::{CommandLine, DEFAULT_NODE_NAME};
pub use names::resolve_name;
pub use qos_overrides::{QosOverride, QosOverrides};
pub use typed::{
    shipped_weights, trained_input_size, Backend, DepthEncoding, FlowPreset, FlowSource,
    ImageTransport, Inference, MissingFlow, NodeParams, OutputSize, RuntimeParams, WeightsSource,
    WEIGHTS_ENV,
};
pub use value::{specs, ParamError, ParamSet, ParamSpec, ParamValue};
pub use yaml::node_key_matches;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_documented() {
        let cl = CommandLine::parse(Vec::<String>::new()).unwrap();
        let p = cl.node_params().unwrap();
        assert_eq!(cl.fully_qualified_name(), "/scenefilter");
        assert_eq!(cl.resolve_topic(&p.depth_topic), "/scenefilter/depth");
        assert_eq!(p.runtime.missing_flow, MissingFlow::Zero);
        assert!(!p.image_reliable);
        assert!(CommandLine::help_text("ndarray").contains("sync_slop"));
        assert_eq!(p.image_transport, ImageTransport::Raw);
    }

    #[test]
    fn image_transport_names_the_camera_topic() {
        let cl = CommandLine::parse(["--image-transport", "compressed"].map(String::from)).unwrap();
        let p = cl.node_params().unwrap();
        assert_eq!(p.image_transport, ImageTransport::Compressed);
        assert_eq!(
            p.image_transport.topic(&cl.resolve_topic(&p.camera_topic)),
            "/camera/image_raw/compressed"
        );
        let bad = CommandLine::parse(["--image-transport", "theora"].map(String::from)).unwrap();
        assert!(bad.node_params().is_err());
    }

    #[test]
    fn glob_keys() {
        assert!(node_key_matches("/**", "/a/b/scenefilter"));
        assert!(node_key_matches("scenefilter", "/scenefilter"));
        assert!(!node_key_matches("scenefilter", "/ns/scenefilter"));
        assert!(node_key_matches("/ns/*", "/ns/scenefilter"));
        assert!(node_key_matches("/**/scenefilter", "/x/y/scenefilter"));
        assert!(!node_key_matches("/**/other", "/x/y/scenefilter"));
    }
}
