//! Shared helpers of scenefilter's end-to-end tests (the tests themselves are in
//! `tests/tests/`): locating fixtures, and keeping every DDS participant inside a private
//! network namespace on loopback, as the project's network rule requires.

pub mod bags;
pub mod graph;
pub mod procs;

use std::net::Ipv4Addr;
use std::path::PathBuf;

pub use scenefilter_node::netns::NETNS_MARKER;

/// The test data under `tests/fixtures/` (written by independent tools; see its README.md).
pub fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// Ensures the calling test runs in a private network namespace whose only interface is
/// `lo`. Returns `true` when the caller is already inside one and should run its body.
/// Otherwise re-runs exactly this test of the current test binary under `unshare -n`,
/// asserts that it passed, and returns `false` (the caller then returns).
///
/// `test_path` is the test's path inside its binary, e.g. `image_and_odometry_over_loopback`.
pub fn in_private_netns(test_path: &str) -> bool {
    if scenefilter_node::netns::inside() {
        return true;
    }
    let exe = std::env::current_exe().expect("test binary path");
    // --include-ignored: an ignored test that the caller asked for (`--ignored`) must
    // run inside too, not be filtered out there and pass vacuously.
    let args = [
        test_path,
        "--exact",
        "--nocapture",
        "--test-threads=1",
        "--include-ignored",
    ];
    let status = scenefilter_node::netns::command(&exe, args)
        .status()
        .expect("cannot run `unshare -n` (needs root and util-linux)");
    assert!(
        status.success(),
        "{test_path} failed inside its private network namespace: {status}"
    );
    false
}

/// A ros2-client context on `domain` whose participant speaks only on 127.0.0.1.
pub fn loopback_context(domain: u16) -> ros2_client::Context {
    let dp = rustdds::DomainParticipantBuilder::new(domain)
        .with_only_networks([Ipv4Addr::LOCALHOST])
        .build()
        .expect("DDS participant on loopback");
    ros2_client::Context::from_domain_participant(dp).expect("ros2-client context")
}
