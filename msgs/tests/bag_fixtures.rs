//! Reads the bags written by Python `rosbags` (tests/fixtures/bags: MCAP and sqlite3)
//! and checks every value their expected.json gives.

use std::path::PathBuf;

use scenefilter_msgs::bag::{decode, Bag, StorageKind};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};
use serde_json::Value;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/bags")
}

fn expected() -> Value {
    let text = std::fs::read_to_string(fixtures().join("expected.json")).expect("expected.json");
    serde_json::from_str(&text).expect("expected.json parses")
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn check_bag(bag: &Bag, storage: StorageKind) {
    let exp = expected();
    let frames = exp["frames"].as_array().unwrap();
    let (h, w) = (
        exp["height"].as_u64().unwrap() as u32,
        exp["width"].as_u64().unwrap() as u32,
    );
    assert_eq!(bag.storage(), storage);
    assert_eq!(bag.message_count(), 20);
    let first = frames[0]["stamp_ns"].as_u64().unwrap();
    let last = frames[frames.len() - 1]["stamp_ns"].as_u64().unwrap();
    assert_eq!(bag.start_ns(), first);
    assert_eq!(bag.end_ns(), last);
    let topics = exp["topics"].as_object().unwrap();
    assert_eq!(bag.topics().len(), topics.len());
    for (name, ty) in topics {
        let t = bag
            .topic(name)
            .unwrap_or_else(|| panic!("topic {name} missing"));
        assert_eq!(t.type_name, ty.as_str().unwrap());
        assert_eq!(t.message_count, frames.len() as u64);
        assert_eq!(t.serialization_format, "cdr");
    }

    let messages = bag.read_all().expect("bag reads");
    assert_eq!(messages.len(), 20);
    assert!(
        messages
            .windows(2)
            .all(|p| p[0].log_time_ns <= p[1].log_time_ns),
        "log-time order"
    );
    for m in &messages {
        // Every message decodes through the by-name dispatch too.
        let v = decode::decode_value(&m.topic.type_name, &m.data)
            .unwrap()
            .expect("known type");
        assert!(v.is_object());
    }
    let on = |topic: &str| {
        messages
            .iter()
            .filter(move |m| m.topic.name == topic)
            .collect::<Vec<_>>()
    };

    let images = on("/camera/image_raw");
    let flows = on("/camera/optical_flow");
    let odoms = on("/ground_truth/odom");
    let infos = on("/camera/camera_info");
    assert_eq!(
        (images.len(), flows.len(), odoms.len(), infos.len()),
        (5, 5, 5, 5)
    );
    for (i, frame) in frames.iter().enumerate() {
        let stamp = frame["stamp_ns"].as_u64().unwrap();

        let img: Image = images[i].decode().unwrap();
        assert_eq!(images[i].log_time_ns, stamp);
        assert_eq!(img.header.stamp.to_nanos() as u64, stamp);
        assert_eq!(
            (img.height, img.width, img.encoding.as_str()),
            (h, w, "rgb8")
        );
        let px = |r: u32, c: u32| {
            let o = (r * img.step + c * 3) as usize;
            vec![
                img.data[o] as f64,
                img.data[o + 1] as f64,
                img.data[o + 2] as f64,
            ]
        };
        assert_eq!(px(0, 0), f64s(&frame["rgb_0_0"]), "frame {i} rgb_0_0");
        assert_eq!(
            px(h - 1, w - 1),
            f64s(&frame["rgb_last"]),
            "frame {i} rgb_last"
        );

        let flow: Image = flows[i].decode().unwrap();
        assert_eq!(flows[i].log_time_ns, stamp);
        assert_eq!(flow.encoding, "32FC2");
        let o = ((w - 1) * 8) as usize;
        let u = f32::from_le_bytes(flow.data[o..o + 4].try_into().unwrap()) as f64;
        let v = f32::from_le_bytes(flow.data[o + 4..o + 8].try_into().unwrap()) as f64;
        assert_eq!(vec![u, v], f64s(&frame["flow_0_last"]), "frame {i} flow");

        let odom: Odometry = odoms[i].decode().unwrap();
        assert_eq!(odom.header.stamp.to_nanos() as u64, stamp);
        let p = &odom.pose.pose.position;
        let q = &odom.pose.pose.orientation;
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(
            close(&[p.x, p.y, p.z], &f64s(&frame["odom_position"])),
            "frame {i} position"
        );
        assert!(
            close(
                &[q.x, q.y, q.z, q.w],
                &f64s(&frame["odom_orientation_xyzw"])
            ),
            "frame {i} orientation"
        );

        let info: CameraInfo = infos[i].decode().unwrap();
        assert_eq!((info.height, info.width), (h, w));
        assert_eq!(infos[i].log_time_ns, stamp);
    }
}

#[test]
fn reads_the_rosbags_mcap_bag() {
    let bag = Bag::open(fixtures().join("mcap")).unwrap();
    assert!(bag.metadata().is_some());
    check_bag(&bag, StorageKind::Mcap);
}

#[test]
fn reads_the_rosbags_sqlite3_bag() {
    let bag = Bag::open(fixtures().join("sqlite3")).unwrap();
    check_bag(&bag, StorageKind::Sqlite3);
}

#[test]
fn reads_single_storage_files_without_metadata() {
    let mcap = Bag::open(fixtures().join("mcap/mcap.mcap")).unwrap();
    assert!(mcap.metadata().is_none());
    check_bag(&mcap, StorageKind::Mcap);
    let db3 = Bag::open(fixtures().join("sqlite3/sqlite3.db3")).unwrap();
    check_bag(&db3, StorageKind::Sqlite3);
    // The MCAP schemas travel with the topics.
    let def = mcap
        .topic("/camera/image_raw")
        .unwrap()
        .definition
        .clone()
        .unwrap();
    assert!(def.contains("uint32 height"), "{def}");
}
