//! Input bags for the fault tests: camera and flow at 10 Hz with stamps the test chooses
//! (loops, gaps, jumps back), written with scenefilter's own MCAP writer.

use std::path::Path;

use scenefilter_msgs::bag::{BagWriter, QosProfile, WriterOptions};

use crate::graph::{camera, flow, stamp};

/// Writes a bag of camera + flow frames at the given stamps (ms after
/// [`crate::graph::BASE_SEC`]); the log time of frame `i` is `i * 100 ms` after the
/// first, whatever its stamp, like a recorder that ran while the source's clock jumped.
/// Flow is logged 1 ms before its camera frame.
pub fn write_camera_bag(dir: &Path, stamps_ms: &[i64], w: u32, h: u32) {
    let mut writer = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let cam = writer
        .add_topic_for::<scenefilter_msgs::sensor_msgs::Image>(
            "/camera/image_raw",
            &[QosProfile::reliable(10)],
        )
        .unwrap();
    let fl = writer
        .add_topic_for::<scenefilter_msgs::sensor_msgs::Image>(
            "/camera/optical_flow",
            &[QosProfile::reliable(10)],
        )
        .unwrap();
    let t0 = stamp(0).to_nanos() as u64;
    for (i, &ms) in stamps_ms.iter().enumerate() {
        let log = t0 + i as u64 * 100_000_000;
        writer.write(fl, log, &flow(ms, w, h)).unwrap();
        writer
            .write(cam, log + 1_000_000, &camera(ms, w, h))
            .unwrap();
    }
    writer.finish().unwrap();
}
