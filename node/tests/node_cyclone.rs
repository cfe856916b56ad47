//! Interop with an independent DDS implementation: Cyclone DDS (the Python `cyclonedds`
//! package, tests/requirements.txt) publishes bgr8 camera frames and 32FC2 flow with ROS 2
//! type names and sensor-data QoS to `perception_node`, subscribes to its segmentation,
//! colour, depth and odometry, and checks stamps, encodings, sizes and frame ids
//! (`tests/interop/cyclone_peer.py`). Runs in a private network namespace on loopback.

use std::path::PathBuf;
use std::process::{Command, Stdio};

use scenefilter_tests::in_private_netns;

const DOMAIN: u16 = 78;

#[test]
fn node_talks_to_cyclone_dds() {
    if !in_private_netns("node_talks_to_cyclone_dds") {
        return;
    }
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = manifest.join("../tests/fixtures/dds/cyclone-loopback.xml");
    let config = config
        .canonicalize()
        .unwrap_or_else(|e| panic!("{}: {e}", config.display()));
    let import = Command::new("python3")
        .args(["-c", "import cyclonedds"])
        .status()
        .expect("python3");
    assert!(
        import.success(),
        "python3 cannot import cyclonedds: pip install -r tests/requirements.txt"
    );

    let mut node = Command::new(env!("CARGO_BIN_EXE_perception_node"))
        .args([
            "--random-weights",
            "--input-width",
            "64",
            "--input-height",
            "32",
            "--flow-timeout",
            "0.3",
            "--output-size",
            "input",
        ])
        .env("ROS_DOMAIN_ID", DOMAIN.to_string())
        .stdout(Stdio::null())
        .spawn()
        .expect("start perception_node");
    let peer = Command::new("python3")
        .arg(manifest.join("tests/interop/cyclone_peer.py"))
        .args(["5", "96", "48"])
        .env("ROS_DOMAIN_ID", DOMAIN.to_string())
        .env("CYCLONEDDS_URI", format!("file://{}", config.display()))
        .output()
        .expect("run the cyclonedds peer");
    let _ = Command::new("kill")
        .args(["-INT", &node.id().to_string()])
        .status();
    let node_status = node.wait().unwrap();
    let stdout = String::from_utf8_lossy(&peer.stdout);
    let stderr = String::from_utf8_lossy(&peer.stderr);
    assert!(
        peer.status.success(),
        "cyclone peer failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("\"problems\": []"), "{stdout}");
    assert!(stdout.contains("\"odom\": 5"), "{stdout}");
    assert!(
        node_status.success(),
        "perception_node exit on SIGINT: {node_status}"
    );
}
