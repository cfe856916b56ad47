//! Rerun visualisation of the node's stream: [`scenefilter_viz`] (the one
//! implementation, shared with `evaluate` and `bag_replay`), re-exported, and the
//! conversions from the pipeline's output and ROS messages to its [`FrameLog`].
//!
//! Logging never blocks the caller: frames go through a bounded queue to a logging thread;
//! when the queue is full the frame is dropped and counted, and the first drop is reported
//! once. Built without the `rerun` cargo feature, [`Visualizer::start`] refuses every sink
//! but `off` with an error that says how to enable it.

pub use scenefilter_viz::*;

use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};

/// The log of a frame the pipeline processed: its segmentation, depth and pose, the step
/// time as `metrics/step_ms`; `rgb` is the camera frame it came from, if kept.
pub fn frame_log(
    out: &crate::pipeline::FrameOutput,
    frame_index: u64,
    rgb: Option<&image::RgbImage>,
) -> FrameLog {
    FrameLog {
        frame_index,
        stamp_ns: out.stamp_ns,
        rgb: rgb.map(rgb_plane),
        segmentation: out.class_ids.as_ref().map(gray_plane),
        depth_m: out.depth.as_ref().map(|d| Plane {
            width: d.width(),
            height: d.height(),
            data: d.as_raw().clone(),
        }),
        pose: Some(out.pose),
        scalars: vec![("step_ms".into(), out.step_time.as_secs_f64() * 1e3)],
        ..Default::default()
    }
}

fn rgb_plane(img: &image::RgbImage) -> Plane<u8> {
    Plane {
        width: img.width(),
        height: img.height(),
        data: img.as_raw().clone(),
    }
}

fn gray_plane(img: &image::GrayImage) -> Plane<u8> {
    Plane {
        width: img.width(),
        height: img.height(),
        data: img.as_raw().clone(),
    }
}

/// The pinhole of a camera_info (its K matrix), `None` when it has no usable intrinsics.
pub fn pinhole_of(info: &CameraInfo) -> Option<Pinhole> {
    let k = &info.k;
    let (fx, fy) = (k[0], k[4]);
    (fx > 0.0 && fy > 0.0 && info.width > 0 && info.height > 0).then_some(Pinhole {
        fx,
        fy,
        cx: k[2],
        cy: k[5],
        width: info.width,
        height: info.height,
    })
}

/// The camera image as RGB, resized to `size` when given (so the images share one
/// pinhole); `None` for an encoding that does not convert.
pub fn rgb_of(camera: &Image, size: Option<(u32, u32)>) -> Option<image::RgbImage> {
    scenefilter_msgs::image::to_rgb8(camera)
        .ok()
        .map(|rgb| match size {
            Some((w, h)) if (w, h) != rgb.dimensions() => {
                image::imageops::resize(&rgb, w, h, image::imageops::FilterType::Triangle)
            }
            _ => rgb,
        })
}

/// The log of a processed frame with its camera image (resized to the outputs' size, so
/// the images share one pinhole) and a pinhole of the default field of view
/// ([`DEFAULT_FOV_DEG`]); callers with a camera_info replace `camera`
/// (`pinhole_of(info).scaled_to(w, h)`).
pub fn frame_log_with_camera(
    out: &crate::pipeline::FrameOutput,
    frame_index: u64,
    camera: &Image,
) -> FrameLog {
    let size = out
        .class_ids
        .as_ref()
        .map(|c| c.dimensions())
        .or_else(|| out.depth.as_ref().map(|d| d.dimensions()));
    let rgb = rgb_of(camera, size);
    let mut log = frame_log(out, frame_index, rgb.as_ref());
    if let Some((w, h)) = size.or_else(|| rgb.as_ref().map(|r| r.dimensions())) {
        log.camera = Some(Pinhole::with_fov(w, h, DEFAULT_FOV_DEG));
    }
    log
}
