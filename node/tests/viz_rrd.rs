//! The `.rrd` that [`scenefilter_node::viz::Visualizer`] writes holds the entities and
//! component types the README promises, as read back by an independent reader: the
//! `rerun-sdk` Python package of the same minor version (tests/python/check_rrd.py).
#![cfg(feature = "rerun")]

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
    let bag = dir.path().join("bag");
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/fixtures/carla");
    let status = Command::new(env!("CARGO_BIN_EXE_carla_to_bag"))
        .arg(fixture)
        .arg(&bag)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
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
    let checker = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/python/check_rrd.py");
    let check = Command::new("python3")
        .args([checker, rrd.to_str().unwrap(), "3"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "check_rrd.py failed:\n{text}");
    assert!(
        text.contains("ok /world/camera/segmentation: 3 rows"),
        "{text}"
    );
}
