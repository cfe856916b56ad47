//! Logging of the scenefilter binaries: one set-up, so that every tool is quiet in the same
//! way. Logs go to stderr, in colour only when stderr is a terminal. `RUST_LOG` (the
//! `tracing` filter syntax) replaces the default filter whole.
//!
//! By default scenefilter's own crates log at the level the binary asks for, and the
//! dependencies only what means something to a user:
//! - RustDDS not at all: its warnings and errors are routine on start and stop ("No
//!   locators for RtpsReaderProxy" while discovery settles, a warning per datagram over
//!   1500 bytes, errors for sockets closed at shutdown). `RUST_LOG=info,rustdds=warn` shows
//!   them.
//! - ros2-client from warnings up, but not its "ROS_DISTRO is not set" warning: nothing
//!   here needs a ROS installation, so an unset `ROS_DISTRO` is the normal case.
//! - Rerun's chunk store not below errors: its "out-of-order timelines" warnings are about
//!   the store's performance, not about the user's data.
//! - everything else from warnings up.

use std::io::IsTerminal;

/// scenefilter's own `tracing` targets: the library crates and the binaries.
const OWN_TARGETS: &[&str] = &[
    "scenefilter_node",
    "scenefilter_net",
    "scenefilter_data",
    "scenefilter_viz",
    "scenefilter_msgs",
    "perception_node",
    "bag_replay",
    "bag_record",
    "carla_to_bag",
    "run_summary",
    "bench_node",
    "bench_replay",
];

/// The filter used when `RUST_LOG` is not set: scenefilter's own targets at `own_level`
/// (`info`, `warn`, ...), dependencies as the module documentation says.
pub fn default_filter(own_level: &str) -> String {
    let mut f = String::from("warn,rustdds=off,ros2_client::distributions=error,re_chunk=error");
    for t in OWN_TARGETS {
        f.push_str(&format!(",{t}={own_level}"));
    }
    f
}

/// Installs the global subscriber: `RUST_LOG` when set and valid, else
/// [`default_filter`]`(own_level)`; stderr; ANSI colours only on a terminal.
pub fn init(own_level: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter(own_level)));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_filter_parses_and_names_every_own_target() {
        let f = default_filter("info");
        assert!(tracing_subscriber::EnvFilter::try_new(&f).is_ok(), "{f}");
        assert!(f.starts_with("warn,rustdds=off,"), "{f}");
        assert!(f.contains(",perception_node=info"), "{f}");
        assert!(f.contains(",scenefilter_node=info"), "{f}");
    }
}
