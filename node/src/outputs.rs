//! The ROS messages a processed frame becomes: `mono8` class ids, `rgb8` colours in the
//! CARLA palette, `32FC1` depth in metres (REP-118), `PoseStamped` and `Odometry` in the
//! odom frame with the camera as child (REP-105), the twist from the relative motion over
//! dt, and the `odom -> camera_link` transform.

use nalgebra::Vector3;
use scenefilter_model::data::palette;
use scenefilter_msgs::geometry_msgs::{PoseStamped, TransformStamped};
use scenefilter_msgs::image::{self, ImageError, RgbImage};
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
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
