//! Golden bytes: every message in `tests/fixtures/cdr/` (serialised by the Python
//! `rosbags` library with the Jazzy type store) decodes to the values of its JSON twin and
//! re-encodes to the very same bytes.

use std::path::PathBuf;

use scenefilter_msgs::{
    diagnostic_msgs::DiagnosticArray, geometry_msgs::PoseStamped, nav_msgs::Odometry,
    nav_msgs::Path, rosgraph_msgs::Clock, sensor_msgs::CameraInfo, sensor_msgs::Image,
    tf2_msgs::TFMessage, RosMessage,
};

fn fixture_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/cdr")
}

fn check<T: RosMessage + PartialEq + std::fmt::Debug>(name: &str) {
    let dir = fixture_dir();
    let bytes = std::fs::read(dir.join(format!("{name}.cdr"))).expect("fixture .cdr");
    let json: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join(format!("{name}.json"))).expect("fixture .json"),
    )
    .unwrap();
    assert_eq!(json["type"], T::type_name(), "{name}: type name");
    let expected: T =
        serde_json::from_value(json["value"].clone()).expect("JSON matches the Rust struct");

    let decoded: T = scenefilter_msgs::from_cdr(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(decoded, expected, "{name}: decoded values");

    let encoded = scenefilter_msgs::to_cdr(&expected).unwrap();
    assert_eq!(encoded.len(), bytes.len(), "{name}: encoded length");
    assert_eq!(encoded, bytes, "{name}: encoded bytes");
}

#[test]
fn camera_info() {
    check::<CameraInfo>("camera_info");
}

#[test]
fn clock() {
    check::<Clock>("clock");
}

#[test]
fn diagnostic_array() {
    check::<DiagnosticArray>("diagnostic_array");
}

#[test]
fn image_32fc1() {
    check::<Image>("image_32fc1");
}

#[test]
fn image_32fc2() {
    check::<Image>("image_32fc2");
}

#[test]
fn image_rgb8_padded() {
    check::<Image>("image_rgb8_padded");
}

#[test]
fn odometry() {
    check::<Odometry>("odometry");
}

#[test]
fn path() {
    check::<Path>("path");
}

#[test]
fn pose_stamped() {
    check::<PoseStamped>("pose_stamped");
}

#[test]
fn tf_message() {
    check::<TFMessage>("tf_message");
}

#[test]
fn every_fixture_is_covered() {
    let mut names: Vec<String> = std::fs::read_dir(fixture_dir())
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| n.strip_suffix(".cdr").map(str::to_owned))
        .collect();
    names.sort();
    let covered = [
        "camera_info",
        "clock",
        "diagnostic_array",
        "image_32fc1",
        "image_32fc2",
        "image_rgb8_padded",
        "odometry",
        "path",
        "pose_stamped",
        "tf_message",
    ];
    assert_eq!(names, covered, "a fixture was added without a golden test");
}

#[test]
fn decoded_rgb8_padded_image_honours_step() {
    let bytes = std::fs::read(fixture_dir().join("image_rgb8_padded.cdr")).unwrap();
    let img: Image = scenefilter_msgs::from_cdr(&bytes).unwrap();
    assert!(img.step > img.width * 3, "the fixture pads its rows");
    let rgb = scenefilter_msgs::image::to_rgb8(&img).unwrap();
    // Pixel (row 1, col 0) starts one step into the data, not 3*width bytes.
    let s = img.step as usize;
    assert_eq!(
        rgb.get_pixel(0, 1).0,
        [img.data[s], img.data[s + 1], img.data[s + 2]]
    );
}

#[test]
fn truncated_samples_are_errors_naming_the_type() {
    let bytes = std::fs::read(fixture_dir().join("odometry.cdr")).unwrap();
    for cut in [0, 3, 4, 20, bytes.len() / 2, bytes.len() - 8] {
        let err = scenefilter_msgs::from_cdr::<Odometry>(&bytes[..cut]).unwrap_err();
        assert!(err.to_string().contains("nav_msgs/msg/Odometry"), "{err}");
    }
    let mut bad = bytes.clone();
    bad[1] = 0x07;
    assert!(scenefilter_msgs::from_cdr::<Odometry>(&bad).is_err());
}
