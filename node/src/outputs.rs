//! The ROS messages a processed frame becomes: `mono8` class ids, `rgb8` colours in the
//! CARLA palette, `32FC1` depth in metres (REP-118), `PoseStamped` and `Odometry` in the
//! odom frame with the camera as child (REP-105), the twist from the relative motion over
//! dt, and the `odom -> camera_link` transform.

use nalgebra::Vector3;
use scenefilter_data::palette;
use scenefilter_msgs::geometry_msgs::{PoseStamped, TransformStamped};
use scenefilter_msgs::image::{self, ImageError, RgbImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image};
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;

use crate::pipeline::FrameOutput;

/// Frame names of the state outputs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frames {
    pub odom: String,
    pub camera: String,
}

/// The messages of one frame; image outputs are `None` when not built.
#[derive(Debug, Clone)]
pub struct OutputMessages {
    pub segmentation: Option<Image>,
    pub segmentation_color: Option<Image>,
    pub depth: Option<Image>,
    pub pose: PoseStamped,
    pub odom: Odometry,
    pub tf: TFMessage,
}

/// Which image messages to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageWants {
    pub segmentation: bool,
    pub segmentation_color: bool,
    pub depth: bool,
}

impl ImageWants {
    pub const ALL: ImageWants = ImageWants {
        segmentation: true,
        segmentation_color: true,
        depth: true,
    };
}

/// `mono8` class ids.
pub fn segmentation_image(out: &FrameOutput) -> Option<Result<Image, ImageError>> {
    out.class_ids
        .as_ref()
        .map(|ids| image::from_mono8(out.header.clone(), ids))
}

/// `rgb8` class colours.
pub fn segmentation_color_image(out: &FrameOutput) -> Option<Result<Image, ImageError>> {
    out.class_ids.as_ref().map(|ids| {
        let rgb = palette::colorize(ids.as_raw());
        match RgbImage::from_raw(ids.width(), ids.height(), rgb) {
            Some(buf) => image::from_rgb8(out.header.clone(), &buf),
            None => Err(ImageError::Empty {
                width: ids.width(),
                height: ids.height(),
            }),
        }
    })
}

/// `32FC1` depth in metres.
pub fn depth_image(out: &FrameOutput) -> Option<Result<Image, ImageError>> {
    out.depth
        .as_ref()
        .map(|d| image::from_float1(out.header.clone(), d))
}

/// Linear (m/s) and angular (rad/s) velocity in the camera frame from the relative motion.
pub fn twist(out: &FrameOutput) -> (Vector3<f64>, Vector3<f64>) {
    if out.dt > 0.0 && out.dt.is_finite() {
        (
            out.relative.translation.vector / out.dt,
            out.relative.rotation.scaled_axis() / out.dt,
        )
    } else {
        (Vector3::zeros(), Vector3::zeros())
    }
}

/// The pinhole of `info` (its `K`, for images of `info.width` x `info.height`) scaled to
/// images of `width` x `height` (the outputs' resolution), binning and ROI ignored.
/// `None` when `info` gives no usable intrinsics (zero size, non-finite or non-positive
/// focal lengths): the caller then keeps its default field of view.
pub fn pinhole_from_camera_info(
    info: &CameraInfo,
    width: u32,
    height: u32,
) -> Option<crate::viz::Pinhole> {
    if info.width == 0 || info.height == 0 || width == 0 || height == 0 {
        return None;
    }
    let k = &info.k;
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return None;
    }
    let sx = width as f64 / info.width as f64;
    let sy = height as f64 / info.height as f64;
    Some(crate::viz::Pinhole {
        fx: fx * sx,
        fy: fy * sy,
        cx: cx * sx,
        cy: cy * sy,
        width,
        height,
    })
}

/// All messages of a frame.
pub fn build(
    out: &FrameOutput,
    frames: &Frames,
    wants: ImageWants,
) -> Result<OutputMessages, ImageError> {
    let state_header = Header::new(out.header.stamp, frames.odom.clone());
    let (linear, angular) = twist(out);
    Ok(OutputMessages {
        segmentation: if wants.segmentation {
            segmentation_image(out).transpose()?
        } else {
            None
        },
        segmentation_color: if wants.segmentation_color {
            segmentation_color_image(out).transpose()?
        } else {
            None
        },
        depth: if wants.depth {
            depth_image(out).transpose()?
        } else {
            None
        },
        pose: PoseStamped {
            header: state_header.clone(),
            pose: (&out.pose).into(),
        },
        odom: Odometry::from_isometry(
            state_header.clone(),
            frames.camera.clone(),
            &out.pose,
            linear,
            angular,
        ),
        tf: TFMessage {
            transforms: vec![TransformStamped::from_isometry(
                state_header,
                frames.camera.clone(),
                &out.pose,
            )],
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_info_pinhole_scales_to_the_output_size() {
        let info = CameraInfo::pinhole(Header::default(), 1024, 512, 512.0, 510.0, 512.0, 256.0);
        let p = pinhole_from_camera_info(&info, 128, 64).unwrap();
        assert_eq!((p.width, p.height), (128, 64));
        assert!((p.fx - 64.0).abs() < 1e-9 && (p.fy - 63.75).abs() < 1e-9);
        assert!((p.cx - 64.0).abs() < 1e-9 && (p.cy - 32.0).abs() < 1e-9);
        let mut bad = info.clone();
        bad.k[0] = f64::NAN;
        assert!(pinhole_from_camera_info(&bad, 128, 64).is_none());
        let mut empty = info;
        empty.width = 0;
        assert!(pinhole_from_camera_info(&empty, 128, 64).is_none());
    }
}
