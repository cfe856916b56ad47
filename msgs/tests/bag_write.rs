//! Bags written by `BagWriter`: read back by our reader and by Python `rosbags` (every
//! field compared), and the failure cases: an interrupted writer, a file cut in the middle
//! of a chunk, a corrupt chunk, garbage metadata, a missing file.

use std::path::{Path, PathBuf};
use std::process::Command;

use scenefilter_msgs::bag::{
    decode, Bag, BagError, BagWriter, Compression, OnError, QosProfile, ReadOptions, WriterOptions,
};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::geometry_msgs::{Quaternion, Transform, TransformStamped, Vector3};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::rosgraph_msgs::Clock;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;
use serde_json::Value;

const T0: u64 = 1_700_000_000_000_000_000;
const FRAMES: u64 = 12;

fn stamp(i: u64) -> (u64, Time) {
    let ns = T0 + i * 100_000_000;
    (ns, Time::from_nanos(ns as i64).unwrap())
}

/// A small bag with every kind of topic carla_to_bag writes; returns the raw CDR written.
fn write_sample(dir: &Path, options: WriterOptions) -> Vec<(String, u64, Vec<u8>)> {
    let mut w = BagWriter::create(dir, options).unwrap();
    let img_t = w
        .add_topic_for::<Image>("/camera/image_raw", &[QosProfile::sensor_data(5)])
        .unwrap();
    let info_t = w
        .add_topic_for::<CameraInfo>("/camera/camera_info", &[QosProfile::reliable(10)])
        .unwrap();
    let odom_t = w
        .add_topic_for::<Odometry>("/ground_truth/odom", &[QosProfile::reliable(10)])
        .unwrap();
    let tf_t = w
        .add_topic_for::<TFMessage>("/tf", &[QosProfile::reliable(100)])
        .unwrap();
    let clock_t = w.add_topic_for::<Clock>("/clock", &[]).unwrap();
    let mut written = Vec::new();
    for i in 0..FRAMES {
        let (ns, t) = stamp(i);
        let header = Header::new(t, "camera_optical_frame");
        let img = Image {
            header: header.clone(),
            height: 4,
            width: 6,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 18,
            data: (0..72).map(|k| (k as u64 * 7 + i) as u8).collect(),
        };
        let mut info = CameraInfo::pinhole(header.clone(), 6, 4, 3.0 + i as f64, 3.5, 2.9, 1.7);
        info.d = vec![0.1, -0.2, 0.0, 0.001, 0.3];
        let mut odom = Odometry {
            header: Header::new(t, "odom"),
            child_frame_id: "camera_link".into(),
            ..Default::default()
        };
        odom.pose.pose.position.x = 0.25 * i as f64;
        odom.pose.pose.position.y = -1.0 / 3.0 * i as f64;
        odom.pose.pose.orientation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: (0.01 * i as f64).sin(),
            w: (0.01 * i as f64).cos(),
        };
        odom.pose.covariance[0] = 1e-3 * i as f64;
        odom.twist.twist.linear.x = 2.5;
        let tf = TFMessage {
            transforms: vec![TransformStamped {
                header: Header::new(t, "odom"),
                child_frame_id: "camera_link".into(),
                transform: Transform {
                    translation: Vector3 {
                        x: 1.0,
                        y: 2.0,
                        z: i as f64,
                    },
                    rotation: Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.0,
                        w: 1.0,
                    },
                },
            }],
        };
        let clock = Clock { clock: t };
        for (topic, id, cdr) in [
            (
                "/camera/image_raw",
                img_t,
                scenefilter_msgs::to_cdr(&img).unwrap(),
            ),
            (
                "/camera/camera_info",
                info_t,
                scenefilter_msgs::to_cdr(&info).unwrap(),
            ),
            (
                "/ground_truth/odom",
                odom_t,
                scenefilter_msgs::to_cdr(&odom).unwrap(),
            ),
            ("/tf", tf_t, scenefilter_msgs::to_cdr(&tf).unwrap()),
            ("/clock", clock_t, scenefilter_msgs::to_cdr(&clock).unwrap()),
        ] {
            w.write_raw(id, ns, &cdr).unwrap();
            written.push((topic.to_owned(), ns, cdr));
        }
        // A chunk a frame, so cutting the file has chunk boundaries to find.
        w.flush_chunk().unwrap();
    }
    let meta = w.finish().unwrap();
    assert_eq!(meta.message_count, FRAMES * 5);
    written
}

fn small_chunks(compression: Compression) -> WriterOptions {
    WriterOptions {
        compression,
        ..Default::default()
    }
}

fn mcap_file(dir: &Path) -> PathBuf {
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    dir.join(format!("{name}_0.mcap"))
}

#[test]
fn written_bags_read_back_identically_with_every_compression() {
    for compression in [Compression::None, Compression::Zstd, Compression::Lz4] {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("bag");
        let written = write_sample(&dir, small_chunks(compression));
        let bag = Bag::open(&dir).unwrap();
        assert_eq!(bag.message_count(), FRAMES * 5);
        assert_eq!(bag.start_ns(), T0);
        assert_eq!(bag.end_ns(), stamp(FRAMES - 1).0);
        assert_eq!(
            bag.topic("/camera/image_raw").unwrap().offered_qos_profiles,
            vec![QosProfile::sensor_data(5)]
        );
        let read = bag.read_all().unwrap();
        assert_eq!(read.len(), written.len(), "{compression:?}");
        // Equal stamps keep their write order.
        for (m, (topic, ns, cdr)) in read.iter().zip(&written) {
            assert_eq!(
                (&m.topic.name, m.log_time_ns, &m.data),
                (topic, *ns, cdr),
                "{compression:?}"
            );
        }
        // The MCAP file alone (its summary) tells the same story as metadata.yaml.
        let single = Bag::open(mcap_file(&dir)).unwrap();
        assert_eq!(single.message_count(), FRAMES * 5);
        assert_eq!(
            single.topic("/tf").unwrap().offered_qos_profiles,
            vec![QosProfile::reliable(100)]
        );
        assert!(single.warnings().is_empty(), "{:?}", single.warnings());
    }
}

/// Reads a bag with `rosbags` and prints one JSON line per message with every field.
const ROSBAGS_DUMP: &str = r#"
import json, sys
import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

store = get_typestore(Stores.ROS2_JAZZY)

def plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, '__dataclass_fields__'):
        return {k: plain(getattr(v, k)) for k in v.__dataclass_fields__ if not k.startswith('__')}
    return v

with Reader(sys.argv[1]) as reader:
    for conn in reader.connections:
        print(json.dumps({'connection': conn.topic, 'type': conn.msgtype, 'count': conn.msgcount,
                          'qos': [q.reliability.name for q in conn.ext.offered_qos_profiles]}))
    for conn, t, raw in reader.messages():
        msg = store.deserialize_cdr(raw, conn.msgtype)
        print(json.dumps({'topic': conn.topic, 't': t, 'msg': plain(msg)}))
"#;

#[test]
fn written_bags_are_read_by_python_rosbags_field_for_field() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("py_bag");
    let written = write_sample(&dir, small_chunks(Compression::Zstd));
    let out = Command::new("python3")
        .arg("-c")
        .arg(ROSBAGS_DUMP)
        .arg(&dir)
        .output()
        .expect("python3 runs (CI installs it with `pip install rosbags`)");
    assert!(
        out.status.success(),
        "rosbags could not read the bag (is `pip install rosbags` done?):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let connections: Vec<&Value> = lines
        .iter()
        .filter(|l| l.get("connection").is_some())
        .collect();
    assert_eq!(connections.len(), 5);
    for c in &connections {
        assert_eq!(c["count"], FRAMES, "{c}");
    }
    let image_conn = connections
        .iter()
        .find(|c| c["connection"] == "/camera/image_raw")
        .unwrap();
    assert_eq!(image_conn["qos"], serde_json::json!(["BEST_EFFORT"]));
    let messages: Vec<&Value> = lines.iter().filter(|l| l.get("topic").is_some()).collect();
    assert_eq!(messages.len(), written.len());
    for (theirs, (topic, ns, cdr)) in messages.iter().zip(&written) {
        assert_eq!(theirs["topic"], topic.as_str());
        assert_eq!(theirs["t"], *ns);
        let type_name = match topic.as_str() {
            "/camera/image_raw" => "sensor_msgs/msg/Image",
            "/camera/camera_info" => "sensor_msgs/msg/CameraInfo",
            "/ground_truth/odom" => "nav_msgs/msg/Odometry",
            "/tf" => "tf2_msgs/msg/TFMessage",
            _ => "rosgraph_msgs/msg/Clock",
        };
        let ours = decode::decode_value(type_name, cdr).unwrap().unwrap();
        assert_eq!(&theirs["msg"], &ours, "{topic} at {ns}");
    }
}

#[test]
fn an_interrupted_writer_leaves_a_bag_readable_to_its_last_chunk() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("killed");
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    let t = w.add_topic_for::<Clock>("/clock", &[]).unwrap();
    for i in 0..30u64 {
        let (ns, time) = stamp(i);
        w.write(t, ns, &Clock { clock: time }).unwrap();
        if i % 10 == 9 && i < 20 {
            w.flush_chunk().unwrap();
        }
    }
    // Messages 20..30 sit in the open chunk when the process "dies".
    w.abandon();

    let bag = Bag::open(&dir).unwrap();
    assert_eq!(
        bag.message_count(),
        20,
        "metadata.yaml describes the complete chunks"
    );
    let mut stream = bag.messages(&ReadOptions::default()).unwrap();
    let got: Vec<_> = stream
        .by_ref()
        .take(20)
        .map(|m| m.unwrap().log_time_ns)
        .collect();
    assert_eq!(got, (0..20).map(|i| stamp(i).0).collect::<Vec<_>>());
    let err = stream.next().expect("the cut is reported").unwrap_err();
    assert!(err.is_truncation(), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("killed_0.mcap") && text.contains("byte"),
        "{text}"
    );
    assert!(stream.next().is_none());

    // The MCAP file alone: no summary, read through, with a warning that says so.
    let single = Bag::open(mcap_file(&dir)).unwrap();
    assert_eq!(single.message_count(), 20);
    assert!(
        single.warnings().iter().any(|w| w.contains("no summary")),
        "{:?}",
        single.warnings()
    );

    // (Python rosbags refuses an MCAP file without its footer, so only our reader is
    // checked here; `mcap recover` would make it readable there too.)
}

#[test]
fn a_file_cut_mid_chunk_yields_the_complete_chunks_and_names_the_cut() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cut");
    let written = write_sample(&dir, small_chunks(Compression::Zstd));
    let file = mcap_file(&dir);
    let full = std::fs::read(&file).unwrap();
    // Where do the chunks end? Count the messages readable at each cut.
    let cut_at = full.len() * 30 / 100;
    std::fs::write(&file, &full[..cut_at]).unwrap();
    let bag = Bag::open(&dir).unwrap();

    let mut keep = bag
        .messages(&ReadOptions {
            on_error: OnError::SkipRest,
            ..Default::default()
        })
        .unwrap();
    let got: Vec<_> = keep.by_ref().map(|m| m.unwrap()).collect();
    assert!(
        !got.is_empty() && got.len() < written.len(),
        "{} {:?}",
        got.len(),
        keep.problems()
    );
    assert_eq!(
        got.len() % 5,
        0,
        "whole chunks (one frame of 5 messages each) only"
    );
    for (m, (topic, ns, cdr)) in got.iter().zip(&written) {
        assert_eq!((&m.topic.name, m.log_time_ns, &m.data), (topic, *ns, cdr));
    }
    assert_eq!(keep.problems().len(), 1);
    let text = keep.problems()[0].to_string();
    assert!(text.contains("cut_0.mcap"), "{text}");
    assert!(text.contains(&format!("of {cut_at}")), "{text}");

    // Stop mode: the same messages, then the error.
    let all: Vec<_> = bag.messages(&ReadOptions::default()).unwrap().collect();
    assert_eq!(all.len(), got.len() + 1);
    assert!(all.last().unwrap().as_ref().unwrap_err().is_truncation());
}

#[test]
fn a_corrupt_chunk_is_an_error_at_its_offset() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("flipped");
    write_sample(&dir, small_chunks(Compression::None));
    let file = mcap_file(&dir);
    let mut bytes = std::fs::read(&file).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x5a;
    std::fs::write(&file, &bytes).unwrap();
    let bag = Bag::open(&dir).unwrap();
    let results: Vec<_> = bag.messages(&ReadOptions::default()).unwrap().collect();
    let err = results.last().unwrap().as_ref().unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, BagError::Mcap { .. }), "{text}");
    assert!(
        text.contains("flipped_0.mcap") && text.contains("at byte"),
        "{text}"
    );
    assert!(results.len() > 1, "chunks before the damage still read");
}

#[test]
fn garbage_and_missing_inputs_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("bag");
    write_sample(&dir, small_chunks(Compression::None));

    // Garbage metadata.yaml: file and line.
    let meta = dir.join("metadata.yaml");
    let good = std::fs::read_to_string(&meta).unwrap();
    std::fs::write(&meta, "rosbag2_bagfile_information:\n  version: [9\n").unwrap();
    let err = Bag::open(&dir).unwrap_err().to_string();
    assert!(
        err.contains("metadata.yaml") && err.contains("line"),
        "{err}"
    );
    std::fs::write(&meta, &good).unwrap();

    // A storage file the metadata lists is missing.
    let file = mcap_file(&dir);
    std::fs::rename(&file, dir.join("elsewhere")).unwrap();
    let err = Bag::open(&dir).unwrap_err();
    assert!(matches!(err, BagError::MissingFile { .. }), "{err}");
    assert!(err.to_string().contains("bag_0.mcap"), "{err}");

    // Not a bag at all.
    let junk = tmp.path().join("junk.mcap");
    std::fs::write(&junk, b"hello, not an mcap").unwrap();
    let err = Bag::open(&junk).unwrap_err().to_string();
    assert!(err.contains("junk.mcap"), "{err}");
    let err = Bag::open(tmp.path().join("nope")).unwrap_err().to_string();
    assert!(err.contains("nope"), "{err}");

    // A sqlite3 file cut short.
    let db3 = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/bags/sqlite3/sqlite3.db3");
    let bytes = std::fs::read(db3).unwrap();
    let cut = tmp.path().join("cut.db3");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let err = match Bag::open(&cut) {
        Err(e) => e,
        Ok(bag) => bag
            .messages(&ReadOptions::default())
            .and_then(|m| m.collect::<Result<Vec<_>, _>>())
            .expect_err("a third of a database does not read whole"),
    };
    assert!(err.to_string().contains("cut.db3"), "{err}");
}

#[test]
fn writer_refuses_an_existing_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let err = BagWriter::create(tmp.path(), WriterOptions::default())
        .err()
        .unwrap();
    assert!(err.to_string().contains("already exists"), "{err}");
}
