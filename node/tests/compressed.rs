//! image_transport's `compressed` camera offline: an MCAP bag of JPEG and PNG
//! sensor_msgs/CompressedImage frames written by Python (Pillow, rosbags) runs through
//! `perception_node --bag IN --out OUT --image-transport compressed`, one output per frame,
//! a JPEG cut short counted as a rejection; and `carla_to_bag --compressed` makes a bag the
//! node and `run_summary` read the same way.

use std::path::{Path, PathBuf};
use std::process::Command;

use scenefilter_msgs::bag::Bag;
use scenefilter_msgs::sensor_msgs::{CompressedImage, Image};
use serde_json::Value;

fn python_writer() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/python/compressed_bag.py")
}

fn ok(cmd: &mut Command, what: &str) -> (String, String) {
    let out = cmd.output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "{what}:\n{stdout}\n{stderr}");
    (stdout, stderr)
}

/// Runs the node offline; its summary (metrics.json, written when the bag has ground truth).
fn offline(input: &Path, out: &Path, extra: &[&str]) -> Option<Value> {
    ok(
        Command::new(env!("CARGO_BIN_EXE_perception_node"))
            .arg("--bag")
            .arg(input)
            .arg("--out")
            .arg(out)
            .args(extra),
        "perception_node --bag",
    );
    let text = std::fs::read_to_string(out.join("metrics.json")).ok()?;
    Some(serde_json::from_str(&text).unwrap())
}

fn output_stamps(out: &Path, topic: &str) -> Vec<i64> {
    Bag::open(out)
        .unwrap()
        .read_all()
        .unwrap()
        .iter()
        .filter(|m| m.topic.name == topic)
        .map(|m| m.decode::<Image>().unwrap().header.stamp.to_nanos())
        .collect()
}

#[test]
fn jpeg_and_png_frames_from_python_give_one_output_each() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let (printed, _) = ok(
        Command::new("python3")
            .arg(python_writer())
            .arg(&input)
            .args(["--frames", "6", "--truncated"]),
        "compressed_bag.py (needs rosbags, numpy and Pillow: tests/requirements.txt)",
    );
    let written: Value = serde_json::from_str(printed.trim()).unwrap();
    let frames = written["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 7);
    let formats: Vec<&str> = frames
        .iter()
        .map(|f| f["format"].as_str().unwrap())
        .collect();
    assert!(formats.contains(&"png") && formats.contains(&"rgb8; jpeg compressed bgr8"));
    let good: Vec<i64> = frames[..6]
        .iter()
        .map(|f| f["stamp_ns"].as_i64().unwrap())
        .collect();

    let out = dir.path().join("out");
    offline(&input, &out, &["--image-transport", "compressed"]);
    for topic in ["/scenefilter/segmentation", "/scenefilter/depth"] {
        assert_eq!(output_stamps(&out, topic), good, "{topic}");
    }
    // The truncated JPEG is a counted rejection in the last diagnostics report.
    let bag = Bag::open(&out).unwrap();
    let last = bag
        .read_all()
        .unwrap()
        .into_iter()
        .rfind(|m| m.topic.name == "/diagnostics")
        .expect("diagnostics");
    let text = serde_json::to_string(
        &last
            .decode::<scenefilter_msgs::diagnostic_msgs::DiagnosticArray>()
            .unwrap(),
    )
    .unwrap();
    assert!(text.contains("camera_compressed_undecodable"), "{text}");

    // Read as raw, the bag has no camera: the error says which transport would read it.
    let run = Command::new(env!("CARGO_BIN_EXE_perception_node"))
        .arg("--bag")
        .arg(&input)
        .arg("--out")
        .arg(dir.path().join("raw_out"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("--image-transport compressed"), "{err}");
}

#[test]
fn carla_to_bag_compressed_runs_through_the_node_and_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/carla");
    let input = dir.path().join("in");
    ok(
        Command::new(env!("CARGO_BIN_EXE_carla_to_bag"))
            .arg(&fixture)
            .arg(&input)
            .arg("--compressed"),
        "carla_to_bag --compressed",
    );
    let bag = Bag::open(&input).unwrap();
    assert!(bag.topic("/camera/image_raw").is_none());
    let jpegs: Vec<CompressedImage> = bag
        .read_all()
        .unwrap()
        .iter()
        .filter(|m| m.topic.name == "/camera/image_raw/compressed")
        .map(|m| m.decode().unwrap())
        .collect();
    assert_eq!(jpegs.len(), 3);
    for j in &jpegs {
        let img = scenefilter_msgs::compressed::decode(j).unwrap();
        assert_eq!((img.width, img.height), (1024, 512));
    }

    let out = dir.path().join("out");
    let metrics = offline(&input, &out, &["--image-transport", "compressed"]).unwrap();
    assert_eq!(metrics["frames_out"], 3, "{metrics}");
    let stamps: Vec<i64> = jpegs.iter().map(|j| j.header.stamp.to_nanos()).collect();
    assert_eq!(output_stamps(&out, "/scenefilter/depth"), stamps);
    let (table, _) = ok(
        Command::new(env!("CARGO_BIN_EXE_run_summary"))
            .arg("--truth")
            .arg(&input)
            .arg("--outputs")
            .arg(&out),
        "run_summary",
    );
    assert!(table.contains("| frames in | 3 |"), "{table}");
    assert!(table.contains("| frames scored | 3 |"), "{table}");
}
