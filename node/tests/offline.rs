//! Offline mode over a bag made from the CARLA-layout fixture by `carla_to_bag`: every
//! output topic is written for every frame with the input stamps, and the metrics against
//! the bag's ground truth are printed and saved; a camera-only bag runs on internal flow.

use std::process::Command;

use scenefilter_msgs::bag::Bag;
use scenefilter_msgs::sensor_msgs::Image;

/// `carla_to_bag` on the fixture's first 4 frames (with `extra` flags) into `input`.
fn convert_fixture(input: &std::path::Path, extra: &[&str]) {
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/carla");
    let made = Command::new(env!("CARGO_BIN_EXE_carla_to_bag"))
        .arg(&fixture)
        .arg(input)
        .args(["--frames", "4"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
}

/// `perception_node --bag input --out out` on a small random network; its stdout.
fn run_offline(input: &std::path::Path, out: &std::path::Path) -> String {
    let run = Command::new(env!("CARGO_BIN_EXE_perception_node"))
        .arg("--bag")
        .arg(input)
        .arg("--out")
        .arg(out)
        .args([
            "--random-weights",
            "--input-width",
            "128",
            "--input-height",
            "64",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    stdout
}

#[test]
fn offline_bag_to_bag_with_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let out = dir.path().join("out");
    convert_fixture(&input, &[]);
    let stdout = run_offline(&input, &out);
    assert!(
        stdout.contains("mIoU") && stdout.contains("ATE"),
        "{stdout}"
    );

    let in_bag = Bag::open(&input).unwrap();
    let cameras: Vec<Image> = in_bag
        .read_all()
        .unwrap()
        .iter()
        .filter(|m| m.topic.name == "/camera/image_raw")
        .map(|m| m.decode().unwrap())
        .collect();
    assert!(!cameras.is_empty());
    let bag = Bag::open(&out).unwrap();
    let msgs = bag.read_all().unwrap();
    for (topic, enc) in [
        ("/scenefilter/segmentation", "mono8"),
        ("/scenefilter/segmentation/color", "rgb8"),
        ("/scenefilter/depth", "32FC1"),
    ] {
        let imgs: Vec<Image> = msgs
            .iter()
            .filter(|m| m.topic.name == topic)
            .map(|m| m.decode().unwrap())
            .collect();
        assert_eq!(imgs.len(), cameras.len(), "{topic}");
        for (img, cam) in imgs.iter().zip(&cameras) {
            assert_eq!(img.header.stamp, cam.header.stamp);
            assert_eq!(
                (img.encoding.as_str(), img.width, img.height),
                (enc, 128, 64)
            );
        }
    }
    for topic in [
        "/scenefilter/pose",
        "/scenefilter/odom",
        "/tf",
        "/diagnostics",
    ] {
        assert!(
            msgs.iter().any(|m| m.topic.name == topic),
            "{topic} missing"
        );
    }
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let m = &metrics["metrics"];
    assert_eq!(m["segmentation_frames"], cameras.len());
    assert_eq!(m["depth_frames"], cameras.len());
    assert_eq!(m["pose_frames"], cameras.len());
    assert!(m["miou"].as_f64().unwrap() >= 0.0 && m["depth_abs_rel"].as_f64().unwrap() > 0.0);
    assert!(m["ate_m"].as_f64().unwrap().is_finite());
}

/// A camera-only bag (`carla_to_bag --no-flow`, as most recordings are) through the node
/// with the default `flow_source` auto: one output per frame, the flow computed from the
/// previous frame (the first frame of the sequence on zero flow), the source reported in
/// `/diagnostics` and in the summary.
#[test]
fn camera_only_bag_runs_on_internal_flow() {
    use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let out = dir.path().join("out");
    convert_fixture(&input, &["--no-flow"]);
    let in_bag = Bag::open(&input).unwrap();
    assert!(
        in_bag.topic("/camera/optical_flow").is_none(),
        "a camera-only bag"
    );
    let cameras = in_bag
        .read_all()
        .unwrap()
        .iter()
        .filter(|m| m.topic.name == "/camera/image_raw")
        .count();
    assert!(cameras >= 2, "{cameras} camera frames");
    let stdout = run_offline(&input, &out);
    let msgs = Bag::open(&out).unwrap().read_all().unwrap();
    let odoms = msgs
        .iter()
        .filter(|m| m.topic.name == "/scenefilter/odom")
        .count();
    assert_eq!(odoms, cameras, "one output per camera frame");
    let last: DiagnosticArray = msgs
        .iter()
        .rev()
        .find(|m| m.topic.name == "/diagnostics")
        .unwrap()
        .decode()
        .unwrap();
    let value = |k: &str| scenefilter_node::diagnostics::value(&last, k).map(str::to_owned);
    assert_eq!(value("flow_source").as_deref(), Some("internal"));
    let internal: usize = value("flow_source.internal").unwrap().parse().unwrap();
    let zero: usize = value("flow_source.zero").unwrap().parse().unwrap();
    // One zero-flow frame at the start of each sequence, every other frame internal.
    assert_eq!(internal + zero, cameras);
    assert!(
        zero >= 1 && internal >= cameras - zero && internal > 0,
        "{internal} {zero}"
    );
    assert!(
        stdout.contains("flow sources") && stdout.contains("internal"),
        "{stdout}"
    );
}
