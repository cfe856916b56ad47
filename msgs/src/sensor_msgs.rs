//! sensor_msgs: `Image`, `CameraInfo` and `RegionOfInterest`. Pixel access and
//! conversions to `image` buffers live in [`crate::image`].

use serde::{Deserialize, Serialize};

use crate::schema::ros_message;
use crate::std_msgs::Header;

/// sensor_msgs/Image: `height` rows of `step` bytes each, pixels laid out per `encoding`
/// (REP-118 names, e.g. `rgb8`, `32FC1`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// sensor_msgs/CompressedImage: an image file's bytes (`format` "jpeg" or "png", or ROS's
/// long form such as `"rgb8; jpeg compressed bgr8"`), as image_transport's `compressed`
/// transport publishes it on `<camera topic>/compressed`. Decode with
/// [`crate::compressed::decode`].
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// sensor_msgs/RegionOfInterest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// sensor_msgs/CameraInfo: calibration of a pinhole camera. `k` is the row-major 3x3
/// intrinsic matrix, `p` the 3x4 projection matrix.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl CameraInfo {
    /// An undistorted pinhole camera with focal lengths `fx`, `fy` and principal point
    /// `cx`, `cy` (pixels).
    pub fn pinhole(
        header: Header,
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
    ) -> Self {
        Self {
            header,
            height,
            width,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }

    /// A pinhole camera with the given horizontal field of view (degrees), square pixels
    /// and the principal point at the image centre (CARLA's camera model). K counts pixel
    /// i's centre as x = i, so the centre is at ((w - 1) / 2, (h - 1) / 2).
    pub fn from_horizontal_fov(header: Header, width: u32, height: u32, hfov_deg: f64) -> Self {
        let f = width as f64 / (2.0 * (hfov_deg.to_radians() / 2.0).tan());
        Self::pinhole(
            header,
            width,
            height,
            f,
            f,
            (width as f64 - 1.0) / 2.0,
            (height as f64 - 1.0) / 2.0,
        )
    }

    /// (fx, fy, cx, cy) from `k`.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        (self.k[0], self.k[4], self.k[2], self.k[5])
    }
}

ros_message!(
    Image,
    "sensor_msgs",
    "Image",
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
    [Header]
);
ros_message!(
    CompressedImage,
    "sensor_msgs",
    "CompressedImage",
    "std_msgs/Header header\nstring format\nuint8[] data\n",
    [Header]
);
ros_message!(
    RegionOfInterest,
    "sensor_msgs",
    "RegionOfInterest",
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    []
);
ros_message!(
    CameraInfo,
    "sensor_msgs",
    "CameraInfo",
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
    [Header, RegionOfInterest]
);
