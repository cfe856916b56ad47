//! Bag reading (msgs/src/bag): MCAP and sqlite3 storage files, metadata.yaml, and a bag
//! directory whose metadata.yaml is fuzzed beside valid storage files.
//!
//! Byte 0 modulo 4: 0 the rest is a `.mcap` file, 1 a `.db3` file, 2 metadata.yaml text
//! (parsed alone), 3 metadata.yaml text in a directory holding `small.mcap` and
//! `small.db3` (valid 2-message bags written by rosbags, seeds/bag_dir/).
//!
//! Checks: no panic, hang or unbounded allocation while opening and streaming every
//! message (both error policies), decoding each by its type name, and decoding images.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use scenefilter_fuzz::{scratch_dir, scratch_file};
use scenefilter_msgs::bag::decode::decode_value;
use scenefilter_msgs::bag::{Bag, BagMetadata, OnError, ReadOptions};
use scenefilter_msgs::sensor_msgs::Image;

const SMALL_MCAP: &[u8] = include_bytes!("../seeds/bag_dir/small.mcap");
const SMALL_DB3: &[u8] = include_bytes!("../seeds/bag_dir/small.db3");

fn read(path: &Path) {
    let Ok(bag) = Bag::open(path) else { return };
    let _ = (
        bag.topics().len(),
        bag.duration_ns(),
        bag.message_count(),
        bag.warnings(),
    );
    for on_error in [OnError::Stop, OnError::SkipRest] {
        let options = ReadOptions {
            on_error,
            ..Default::default()
        };
        let Ok(messages) = bag.messages(&options) else {
            continue;
        };
        for m in messages.take(10_000) {
            let Ok(m) = m else { continue };
            let _ = decode_value(&m.topic.type_name, &m.data);
            if let Ok(img) = m.decode::<Image>() {
                let _ = scenefilter_msgs::image::decode(&img);
            }
        }
    }
    // A topic filter and a time window take other paths through both readers.
    if let Some(first) = bag.topics().first() {
        let options = ReadOptions {
            topics: Some(vec![first.name.clone()]),
            start_ns: Some(bag.start_ns().saturating_add(1)),
            end_ns: Some(bag.end_ns()),
            on_error: OnError::SkipRest,
        };
        if let Ok(messages) = bag.messages(&options) {
            for m in messages.take(10_000) {
                let _ = m.map(|m| m.data.len());
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    match sel % 4 {
        0 => read(&scratch_file("fuzz.mcap", rest)),
        1 => read(&scratch_file("fuzz.db3", rest)),
        2 => {
            if let Ok(text) = std::str::from_utf8(rest) {
                if let Ok(meta) = BagMetadata::from_yaml(text, Path::new("metadata.yaml")) {
                    // What the writer emits must parse back.
                    let again = BagMetadata::from_yaml(&meta.to_yaml(), Path::new("again.yaml"));
                    assert!(again.is_ok(), "to_yaml output does not parse: {again:?}");
                }
            }
        }
        _ => {
            let dir = scratch_dir().join("bagdir");
            if !dir.join("small.mcap").exists() {
                std::fs::create_dir_all(&dir).unwrap();
                std::fs::write(dir.join("small.mcap"), SMALL_MCAP).unwrap();
                std::fs::write(dir.join("small.db3"), SMALL_DB3).unwrap();
            }
            std::fs::write(dir.join("metadata.yaml"), rest).unwrap();
            read(&dir);
        }
    }
});
