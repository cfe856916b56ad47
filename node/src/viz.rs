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

/// The log of a frame the pipeline processed: its segmentation, depth, pose and the flow it
/// ran with, the step time as `metrics/step_ms`; `rgb` is the camera frame it came from, if
/// kept.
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
        flow_rgb: out.flow_used.as_ref().map(|f| {
            let (u, v) = f.data.split_at(f.width * f.height);
            Plane {
                width: f.width as u32,
                height: f.height as u32,
                data: scenefilter_data::synth::flow_rgb(u, v),
            }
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

/// The pinhole of a camera_info (its K matrix, binning and ROI ignored); `None` when it
/// gives no usable intrinsics (zero size, non-finite or non-positive focal lengths, a
/// non-finite principal point): the caller then keeps its default field of view.
///
/// ROS's K puts pixel i's centre at x = i; Rerun's pinhole (and [`Pinhole`], which scales
/// by multiplying) puts it at i + 0.5, so the principal point moves by half a pixel.
pub fn pinhole_of(info: &CameraInfo) -> Option<Pinhole> {
    let k = &info.k;
    let (fx, fy, cx, cy) = (k[0], k[4], k[2] + 0.5, k[5] + 0.5);
    let finite = [fx, fy, cx, cy].iter().all(|v| v.is_finite());
    (finite && fx > 0.0 && fy > 0.0 && info.width > 0 && info.height > 0).then_some(Pinhole {
        fx,
        fy,
        cx,
        cy,
        width: info.width,
        height: info.height,
    })
}

/// The pinhole of `info` scaled to images of `width` x `height` (the outputs' size).
pub fn pinhole_from_camera_info(info: &CameraInfo, width: u32, height: u32) -> Option<Pinhole> {
    if width == 0 || height == 0 {
        return None;
    }
    pinhole_of(info).map(|p| p.scaled_to(width, height))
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

#[cfg(test)]
mod tests {
    use super::*;
    use scenefilter_msgs::std_msgs::Header;

    #[test]
    fn camera_info_pinhole_scales_to_the_output_size() {
        // A centred camera in ROS's convention: the principal point at (w - 1) / 2.
        let info = CameraInfo::pinhole(Header::default(), 1024, 512, 512.0, 510.0, 511.5, 255.5);
        let p = pinhole_from_camera_info(&info, 128, 64).unwrap();
        assert_eq!((p.width, p.height), (128, 64));
        assert!((p.fx - 64.0).abs() < 1e-9 && (p.fy - 63.75).abs() < 1e-9);
        // Still centred at the output size, in Rerun's convention (w / 2).
        assert!(
            (p.cx - 64.0).abs() < 1e-9 && (p.cy - 32.0).abs() < 1e-9,
            "{p:?}"
        );
        let same = pinhole_of(&info).unwrap();
        assert!((same.cx - 512.0).abs() < 1e-9 && (same.cy - 256.0).abs() < 1e-9);
        let mut bad = info.clone();
        bad.k[0] = f64::NAN;
        assert!(pinhole_from_camera_info(&bad, 128, 64).is_none());
        let mut empty = info;
        empty.width = 0;
        assert!(pinhole_from_camera_info(&empty, 128, 64).is_none());
    }
}
