//! The `.rrd` that [`scenefilter_node::viz::Visualizer`] writes holds the entities and
//! component types the README promises, as read back by an independent reader: the
//! `rerun-sdk` Python package of the same minor version (tests/python/check_rrd.py): a
//! recording written directly, an offline node run, `bag_replay --rerun` and
//! `evaluate --rerun`.
#![cfg(feature = "rerun")]

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Isometry3, Vector3};
use scenefilter_node::viz::{FrameLog, Pinhole, Plane, RerunSink, Visualizer};

#[test]
fn saved_recording_holds_every_entity() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.rrd");
    let viz = Visualizer::start(&RerunSink::Save(path.clone()), "scenefilter_test")
        .unwrap()
        .unwrap();
    let (w, h) = (16u32, 8u32);
    let frames = 6u64;
    for i in 0..frames {
        let frame = FrameLog {
            frame_index: i,
            stamp_ns: 1_700_000_000_000_000_000 + i as i64 * 100_000_000,
            rgb: Some(Plane {
                width: w,
                height: h,
                data: vec![i as u8; (w * h * 3) as usize],
            }),
            segmentation: Some(Plane {
                width: w,
                height: h,
                data: (0..w * h).map(|p| (p % 22) as u8).collect(),
            }),
            depth_m: Some(Plane {
                width: w,
                height: h,
                data: vec![5.0 + i as f32; (w * h) as usize],
            }),
            flow_rgb: Some(Plane {
                width: 2 * w,
                height: 2 * h,
                data: vec![200; (4 * w * h * 3) as usize],
            }),
            ground_truth_segmentation: Some(Plane {
                width: w,
                height: h,
                data: (0..w * h).map(|p| ((p + i as u32) % 22) as u8).collect(),
            }),
            ground_truth_depth_m: Some(Plane {
                width: w,
                height: h,
                data: vec![6.0; (w * h) as usize],
            }),
            camera: Some(Pinhole {
                fx: 8.0,
                fy: 8.0,
                cx: 8.0,
                cy: 4.0,
                width: w,
                height: h,
            }),
            pose: Some(Isometry3::new(
                Vector3::new(i as f64, 0.0, 0.0),
                Vector3::new(0.0, 0.0, 0.01 * i as f64),
            )),
            ground_truth_pose: Some(Isometry3::translation(i as f64 * 1.1, 0.0, 0.0)),
            scalars: vec![
                ("latency_ms".into(), 10.0 + i as f64),
                ("dropped".into(), 0.0),
                ("miou".into(), 0.5),
                ("abs_rel".into(), 0.1),
                ("position_error_m".into(), 0.1 * i as f64),
            ],
        };
        // The queue holds a few frames; wait for room rather than count drops here.
        while !viz.log(frame.clone()) {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }
    let stats = viz.finish().unwrap();
    assert_eq!(stats.logged, frames);

    let checker = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/python/check_rrd.py");
    let out = Command::new("python3")
        .args([
            checker,
            path.to_str().unwrap(),
            &frames.to_string(),
            "--ground-truth",
            "--ground-truth-images",
            "--ground-truth-scalars",
            "--flow",
        ])
        .output()
        .expect("python3 (with rerun-sdk==0.36.*, see tests/requirements.txt)");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check_rrd.py failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("ok /world/camera/depth: 6 rows"), "{text}");
    assert!(
        text.contains("ok /world/camera/ground_truth/segmentation: 6 rows"),
        "{text}"
    );
    assert!(text.contains("ok pinhole [(16.0, 8.0)]"), "{text}");
    assert!(text.contains("ok /flow: 6 rows"), "{text}");
}

#[test]
fn a_full_queue_drops_and_counts_instead_of_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let viz = Visualizer::start(
        &RerunSink::Save(dir.path().join("burst.rrd")),
        "scenefilter_test",
    )
    .unwrap()
    .unwrap();
    let big = Plane {
        width: 512,
        height: 256,
        data: vec![0u8; 512 * 256 * 3],
    };
    let mut accepted = 0u64;
    let burst = 200u64;
    for i in 0..burst {
        let frame = FrameLog {
            frame_index: i,
            rgb: Some(big.clone()),
            ..Default::default()
        };
        if viz.log(frame) {
            accepted += 1;
        }
    }
    assert_eq!(accepted + viz.dropped(), burst);
    let stats = viz.finish().unwrap();
    assert_eq!(stats.logged, accepted);
    assert_eq!(stats.logged + stats.dropped, burst);
}

#[test]
fn offline_run_writes_a_recording_with_every_entity() {
    let dir = tempfile::tempdir().unwrap();
    let bag = fixture_bag(dir.path());
    let rrd = dir.path().join("run.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_perception_node"))
        .args([
            "--bag",
            bag.to_str().unwrap(),
            "--out",
            dir.path().join("out").to_str().unwrap(),
        ])
        .args([
            "--random-weights",
            "true",
            "--rerun",
            &format!("save:{}", rrd.display()),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = check_rrd(&rrd, 3, &["--ground-truth", "--ground-truth-scalars"]);
    assert!(
        text.contains("ok /world/camera/segmentation: 3 rows"),
        "{text}"
    );
    assert!(text.contains("ok /metrics/miou: 3 values"), "{text}");
}

/// Runs tests/python/check_rrd.py on `rrd`; returns its report, failing the test on a
/// failed check.
fn check_rrd(rrd: &Path, min_frames: usize, flags: &[&str]) -> String {
    let checker = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/python/check_rrd.py");
    let check = Command::new("python3")
        .arg(checker)
        .arg(rrd)
        .arg(min_frames.to_string())
        .args(flags)
        .output()
        .expect("python3 (with rerun-sdk==0.36.*, see tests/requirements.txt)");
    let text = String::from_utf8_lossy(&check.stdout).into_owned();
    assert!(
        check.status.success(),
        "check_rrd.py {} failed:\n{text}\n{}",
        rrd.display(),
        String::from_utf8_lossy(&check.stderr)
    );
    text
}

fn fixture_bag(dir: &Path) -> PathBuf {
    let bag = dir.join("bag");
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/carla");
    let out = Command::new(env!("CARGO_BIN_EXE_carla_to_bag"))
        .arg(fixture)
        .arg(&bag)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    bag
}

#[test]
fn bag_replay_logs_a_bag_without_dds() {
    let dir = tempfile::tempdir().unwrap();
    let bag = fixture_bag(dir.path());
    let rrd = dir.path().join("bag.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_bag_replay"))
        .arg(&bag)
        .args([
            "--rerun",
            &format!("save:{}", rrd.display()),
            "--no-publish",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("rerun: 3 frames logged"), "{err}");
    let text = check_rrd(
        &rrd,
        3,
        &["--no-prediction", "--ground-truth", "--ground-truth-images"],
    );
    assert!(
        text.contains("ok /world/camera/ground_truth/depth: 3 rows"),
        "{text}"
    );
    // The pinhole is the bag's camera_info, at the image's size.
    assert!(text.contains("ok pinhole"), "{text}");
}

#[test]
fn evaluate_logs_its_predictions() {
    let dir = tempfile::tempdir().unwrap();
    let bins = Path::new(env!("CARGO_BIN_EXE_perception_node"))
        .parent()
        .unwrap();
    let data = dir.path().join("data");
    let synth = Command::new(bins.join("synth"))
        .arg("--out")
        .arg(&data)
        .args(["--towns", "10", "--sequences", "1", "--frames", "6"])
        .args(["--height", "64", "--width", "128", "--seed", "3"])
        .output()
        .expect("synth (built by a --workspace build)");
    assert!(
        synth.status.success(),
        "{}",
        String::from_utf8_lossy(&synth.stderr)
    );
    let rrd = dir.path().join("eval.rrd");
    let out = Command::new(bins.join("evaluate"))
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(dir.path().join("eval"))
        .args([
            "--split",
            "test",
            "--clip-frames",
            "3",
            "--clip-stride",
            "3",
        ])
        .args(["--stats-clips", "1", "--workers", "1"])
        .args(["--rerun", &format!("save:{}", rrd.display())])
        .output()
        .expect("evaluate (built by a --workspace build)");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = check_rrd(
        &rrd,
        6,
        &[
            "--ground-truth",
            "--ground-truth-images",
            "--ground-truth-scalars",
        ],
    );
    assert!(
        text.contains("ok /world/trajectory/predicted: 6 rows"),
        "{text}"
    );
}

#[test]
fn bag_replay_logs_while_it_replays_over_dds() {
    if !scenefilter_tests::in_private_netns("bag_replay_logs_while_it_replays_over_dds") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let bag = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/bags/mcap");
    let rrd = dir.path().join("replayed.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_bag_replay"))
        .arg(bag)
        .args(["--rate", "4", "--quiet", "--domain-id", "61"])
        .args(["--rerun", &format!("save:{}", rrd.display())])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // The replay itself is whole; the log says what it skipped to keep up (normally nothing).
    assert!(err.contains("published 20 messages"), "{err}");
    let logged: u64 = err
        .split("rerun: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no rerun line:\n{err}"));
    assert!((1..=5).contains(&logged), "{err}");
    check_rrd(&rrd, 1, &["--no-prediction", "--ground-truth"]);
}

#[test]
fn an_absent_viewer_neither_blocks_nor_fails_the_run() {
    // Nothing listens on this port: the viewer is absent from the start.
    let viz = Visualizer::start(
        &RerunSink::Connect("rerun+http://127.0.0.1:9/proxy".into()),
        "scenefilter_test",
    )
    .unwrap()
    .unwrap();
    let started = std::time::Instant::now();
    for i in 0..50u64 {
        viz.log(FrameLog {
            frame_index: i,
            rgb: Some(Plane {
                width: 64,
                height: 32,
                data: vec![0u8; 64 * 32 * 3],
            }),
            ..Default::default()
        });
    }
    let stats = viz
        .finish()
        .expect("an absent viewer is not an error of the run");
    assert_eq!(stats.logged + stats.dropped, 50);
    // Generous: the end waits at most CONNECT_FLUSH_TIMEOUT (5 s) for the viewer.
    assert!(
        started.elapsed() < std::time::Duration::from_secs(60),
        "{:?}",
        started.elapsed()
    );
}
