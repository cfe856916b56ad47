//! Why a frame produced no output: the causes [`prepare`](crate::prepare) finds in a
//! frame's images and the [`Pipeline`](crate::pipeline::Pipeline) finds in its stamp and
//! step, each with the short name diagnostics count it under.

use scenefilter_msgs::image::ImageError;
use scenefilter_net::error::ModelError;

/// Why a frame produced no output.
#[derive(Debug, thiserror::Error)]
pub enum Reject {
    #[error("camera image: encoding `{0}` is not rgb8, bgr8, rgba8 or bgra8")]
    CameraEncoding(String),
    #[error("camera image: {0}")]
    CameraImage(ImageError),
    #[error("camera image: {width}x{height} exceeds max_input_pixels {max}")]
    CameraTooLarge { width: u32, height: u32, max: u64 },
    #[error("camera image: stamp {stamp_ns} ns is not valid")]
    BadStamp { stamp_ns: i64 },
    #[error("camera image: stamp {stamp_ns} ns repeats the previous frame's")]
    DuplicateStamp { stamp_ns: i64 },
    #[error("camera image: stamp {stamp_ns} ns is {behind_s:.3} s before the previous frame's (out of order)")]
    OutOfOrder { stamp_ns: i64, behind_s: f64 },
    #[error("flow image unusable and missing_flow is skip: {0}")]
    FlowSkipped(&'static str),
    #[error("model: {0}")]
    Model(ModelError),
}

impl Reject {
    /// Short name of the cause, used as the diagnostics key.
    pub fn cause(&self) -> &'static str {
        match self {
            Reject::CameraEncoding(_) => "camera_encoding",
            Reject::CameraImage(ImageError::UnknownEncoding(_)) => "camera_encoding",
            Reject::CameraImage(ImageError::Empty { .. }) => "camera_empty",
            Reject::CameraImage(ImageError::TooLarge { .. }) => "camera_too_large",
            Reject::CameraImage(ImageError::DataLength { .. }) => "camera_data_length",
            Reject::CameraImage(ImageError::StepTooSmall { .. }) => "camera_step",
            Reject::CameraImage(_) => "camera_invalid",
            Reject::CameraTooLarge { .. } => "camera_too_large",
            Reject::BadStamp { .. } => "bad_stamp",
            Reject::DuplicateStamp { .. } => "duplicate_stamp",
            Reject::OutOfOrder { .. } => "out_of_order",
            Reject::FlowSkipped(_) => "flow_unusable_skipped",
            Reject::Model(_) => "model_error",
        }
    }
}
