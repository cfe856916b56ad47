//! `bag_replay --info` and `--echo` (no DDS) on the bags Python `rosbags` wrote.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/bags")
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_bag_replay"))
        .args(args)
        .output()
        .expect("bag_replay runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn info_prints_what_ros2_bag_info_prints() {
    for (dir, storage) in [("mcap", "mcap"), ("sqlite3", "sqlite3")] {
        let bag = fixtures().join(dir);
        let (ok, out, err) = run(&["--info", bag.to_str().unwrap()]);
        assert!(ok, "{err}");
        assert!(
            out.contains(&format!("Storage id:        {storage}")),
            "{out}"
        );
        assert!(out.contains("Duration:          0.400000000s"), "{out}");
        assert!(
            out.contains(
                "Start:             Nov 14 2023 22:13:20.000000000 (1700000000.000000000)"
            ),
            "{out}"
        );
        assert!(out.contains("Messages:          20"), "{out}");
        assert!(
            out.contains("Topic: /ground_truth/odom | Type: nav_msgs/msg/Odometry | Count: 5 | Serialization Format: cdr"),
            "{out}"
        );
        assert_eq!(out.matches("Topic: ").count(), 4, "{out}");
    }
}

#[test]
fn echo_json_gives_the_recorded_values() {
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected.json")).unwrap())
            .unwrap();
    let bag = fixtures().join("sqlite3");
    let (ok, out, err) = run(&[
        "--echo",
        "/ground_truth/odom",
        bag.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    let lines: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 5);
    for (line, frame) in lines.iter().zip(expected["frames"].as_array().unwrap()) {
        assert_eq!(line["log_time_ns"], frame["stamp_ns"]);
        let p = &line["message"]["pose"]["pose"]["position"];
        let want = frame["odom_position"].as_array().unwrap();
        for (axis, w) in ["x", "y", "z"].iter().zip(want) {
            assert!(
                (p[axis].as_f64().unwrap() - w.as_f64().unwrap()).abs() < 1e-12,
                "{line}"
            );
        }
        assert_eq!(line["message"]["header"]["frame_id"], "odom");
    }
}

#[test]
fn echo_yaml_shortens_long_arrays_unless_full() {
    let bag = fixtures().join("mcap");
    let (ok, out, err) = run(&["--echo", "/camera/image_raw", bag.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(
        out.matches("\n---\n").count() + usize::from(out.starts_with("---\n")),
        5,
        "{out}"
    );
    assert!(out.contains("encoding: rgb8"), "{out}");
    assert!(out.contains("... (24576 elements)"), "{out}");
    let (ok, full, _) = run(&[
        "--echo",
        "/camera/image_raw",
        bag.to_str().unwrap(),
        "--full",
        "--json",
    ]);
    assert!(ok);
    let first: Value = serde_json::from_str(full.lines().next().unwrap()).unwrap();
    assert_eq!(
        first["message"]["data"].as_array().unwrap().len(),
        64 * 128 * 3
    );
}

#[test]
fn bad_inputs_fail_with_the_file_named() {
    let (ok, _, err) = run(&["--echo", "/nope", fixtures().join("mcap").to_str().unwrap()]);
    assert!(!ok && err.contains("no topic /nope"), "{err}");
    let tmp = tempfile::tempdir().unwrap();
    let junk = tmp.path().join("junk.db3");
    std::fs::write(&junk, b"not a database at all").unwrap();
    let (ok, _, err) = run(&["--info", junk.to_str().unwrap()]);
    assert!(!ok && err.contains("junk.db3"), "{err}");
    let (ok, _, err) = run(&["--info", tmp.path().join("missing").to_str().unwrap()]);
    assert!(!ok && err.contains("missing"), "{err}");
}
