//! `carla_to_bag` on the CARLA-layout fixture written by Python (tests/fixtures/carla):
//! the bag it writes decodes to the probe values of expected.json, and `rosbags` reads it.

use std::path::PathBuf;
use std::process::Command;

use scenefilter_msgs::bag::Bag;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};
use scenefilter_msgs::tf2_msgs::TFMessage;
use serde_json::Value;

fn carla_fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/carla")
}

fn probe(key: &str) -> (usize, usize) {
    let (r, c) = key.split_once(',').unwrap();
    (r.parse().unwrap(), c.parse().unwrap())
}

fn f32_at(img: &Image, row: usize, col: usize, channel: usize, channels: usize) -> f32 {
    let o = row * img.step as usize + (col * channels + channel) * 4;
    f32::from_le_bytes(img.data[o..o + 4].try_into().unwrap())
}

#[test]
fn converts_the_fixture_sequence_to_a_bag_with_its_values() {
    let expected: Value = serde_json::from_str(
        &std::fs::read_to_string(carla_fixture().join("expected.json")).unwrap(),
    )
    .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("carla_bag");
    let run = Command::new(env!("CARGO_BIN_EXE_carla_to_bag"))
        .arg(carla_fixture())
        .arg(&out)
        .args(["--towns", "3", "--sequences", "40-45", "--fps", "10"])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let bag = Bag::open(&out).unwrap();
    let frames = expected["frames"].as_array().unwrap();
    let n = frames.len();
    for topic in [
        "/camera/image_raw",
        "/camera/optical_flow",
        "/camera/camera_info",
        "/ground_truth/segmentation",
        "/ground_truth/depth",
        "/ground_truth/odom",
        "/tf",
    ] {
        assert_eq!(bag.topic(topic).unwrap().message_count, n as u64, "{topic}");
    }
    assert_eq!(bag.topic("/tf_static").unwrap().message_count, 1);
    // Frames at 10 Hz.
    assert_eq!(bag.duration_ns(), (n as u64 - 1) * 100_000_000);

    let all = bag.read_all().unwrap();
    let on = |t: &str| all.iter().filter(|m| m.topic.name == t).collect::<Vec<_>>();
    let (rgb, flow, seg, depth, odom, info, tf) = (
        on("/camera/image_raw"),
        on("/camera/optical_flow"),
        on("/ground_truth/segmentation"),
        on("/ground_truth/depth"),
        on("/ground_truth/odom"),
        on("/camera/camera_info"),
        on("/tf"),
    );
    for (i, frame) in frames.iter().enumerate() {
        let img: Image = rgb[i].decode().unwrap();
        assert_eq!(
            (img.width, img.height, img.encoding.as_str()),
            (1024, 512, "rgb8")
        );
        for (key, want) in frame["rgb"].as_object().unwrap() {
            let (r, c) = probe(key);
            let o = r * img.step as usize + c * 3;
            let got: Vec<u64> = img.data[o..o + 3].iter().map(|&b| b as u64).collect();
            let want: Vec<u64> = want
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect();
            assert_eq!(got, want, "frame {i} rgb {key}");
        }
        let s: Image = seg[i].decode().unwrap();
        assert_eq!(s.encoding, "mono8");
        for (key, want) in frame["class_id"].as_object().unwrap() {
            let (r, c) = probe(key);
            assert_eq!(
                s.data[r * s.step as usize + c] as u64,
                want.as_u64().unwrap(),
                "frame {i} class {key}"
            );
        }
        let d: Image = depth[i].decode().unwrap();
        assert_eq!(d.encoding, "32FC1");
        for (key, want) in frame["depth_m"].as_object().unwrap() {
            let (r, c) = probe(key);
            let got = f32_at(&d, r, c, 0, 1) as f64;
            assert!(
                (got - want.as_f64().unwrap()).abs() < 1e-3,
                "frame {i} depth {key}: {got} vs {want}"
            );
        }
        let f: Image = flow[i].decode().unwrap();
        assert_eq!(f.encoding, "32FC2");
        for (key, want) in frame["flow_uv"].as_object().unwrap() {
            let (r, c) = probe(key);
            let want = want.as_array().unwrap();
            assert_eq!(
                f32_at(&f, r, c, 0, 2) as f64,
                want[0].as_f64().unwrap(),
                "frame {i} u {key}"
            );
            assert_eq!(
                f32_at(&f, r, c, 1, 2) as f64,
                want[1].as_f64().unwrap(),
                "frame {i} v {key}"
            );
        }
        let o: Odometry = odom[i].decode().unwrap();
        assert_eq!(
            (o.header.frame_id.as_str(), o.child_frame_id.as_str()),
            ("odom", "camera_link")
        );
        let p = &o.pose.pose.position;
        let q = &o.pose.pose.orientation;
        let close = |got: &[f64], want: &Value| {
            let want: Vec<f64> = want
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            got.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-9)
        };
        assert!(
            close(&[p.x, p.y, p.z], &frame["odom_position"]),
            "frame {i} position {p:?}"
        );
        // q and -q are the same rotation.
        let (qv, qn) = ([q.x, q.y, q.z, q.w], [-q.x, -q.y, -q.z, -q.w]);
        let want = &frame["odom_orientation_xyzw"];
        assert!(
            close(&qv, want) || close(&qn, want),
            "frame {i} orientation {q:?}"
        );
        let t: TFMessage = tf[i].decode().unwrap();
        assert_eq!(t.transforms[0].transform.translation.x, p.x);
        let k: CameraInfo = info[i].decode().unwrap();
        assert_eq!((k.width, k.height), (1024, 512));
        assert!(k.k[0] > 0.0 && k.k[8] == 1.0);
    }

    // Python rosbags reads the converter's bag too.
    let script = "import sys\nfrom rosbags.rosbag2 import Reader\nfrom rosbags.typesys import Stores, get_typestore\n\
                  s=get_typestore(Stores.ROS2_JAZZY)\nn=0\nwith Reader(sys.argv[1]) as r:\n    \
                  for c,t,raw in r.messages():\n        s.deserialize_cdr(raw,c.msgtype); n+=1\nprint(n)\n";
    let py = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&py.stdout).trim(),
        (7 * n + 1).to_string()
    );
}

#[test]
fn a_root_without_sequences_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_carla_to_bag"))
        .arg(tmp.path())
        .arg(tmp.path().join("out"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("no sequences"), "{err}");
}
