//! What to generate ([`SynthConfig`]) and what comes out ([`SynthSequence`] of
//! [`SynthFrame`]s).

use image::RgbImage;
use nalgebra::Isometry3;

use super::route::Manoeuvre;
use super::style::{StyleFamily, TownStyle};
use crate::carla::{self, Intrinsics};
use crate::npy::NpyDtype;
use crate::{DepthMap, FlowField};

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    pub width: usize,
    pub height: usize,
    pub frames: usize,
    /// Frames per second (the time step between frames).
    pub fps: f64,
    pub hfov_deg: f64,
    /// Element type of the flow files.
    pub flow_dtype: NpyDtype,
    /// Also write `flow_valid_NNN.png`.
    pub write_flow_valid: bool,
    /// The family of looks ([`StyleFamily::Heldout`]: a test town in a look training never
    /// draws).
    pub style: StyleFamily,
    /// Draw each sequence's camera height, pitch and field of view (`hfov_deg` times
    /// 0.85-1.12); off: 1.7 m (or the sequence's height), level, `hfov_deg`.
    pub randomise_camera: bool,
    /// Camera noise, vignetting and glare (off for tests that warp frames onto each other).
    pub camera_effects: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            width: 1024,
            height: 512,
            frames: 20,
            fps: 10.0,
            hfov_deg: carla::DEFAULT_HFOV_DEG,
            flow_dtype: NpyDtype::F32,
            write_flow_valid: true,
            style: StyleFamily::Carla,
            randomise_camera: true,
            camera_effects: true,
        }
    }
}

/// One generated frame.
#[derive(Debug, Clone)]
pub struct SynthFrame {
    pub rgb: RgbImage,
    /// Row-major class ids.
    pub class_ids: Vec<u8>,
    pub depth: DepthMap,
    /// Flow from the previous frame (frame 0: from the camera's pose one step earlier).
    pub flow: FlowField,
    /// Per pixel: 1 where the flow's source point was visible in the previous frame.
    pub flow_valid: Vec<u8>,
    /// Per pixel: 1 on objects that move by themselves (vehicles, pedestrians).
    pub moving: Vec<u8>,
    /// Camera body pose (x forward, y left, z up) in the generator's right-handed world.
    pub camera_to_world: Isometry3<f64>,
}

/// A generated sequence.
#[derive(Debug, Clone)]
pub struct SynthSequence {
    pub town: u32,
    pub index: u32,
    pub frames: Vec<SynthFrame>,
    pub intrinsics: Intrinsics,
    /// Per frame, CARLA's left-handed camera-to-world matrix (what `meta.pkl` stores).
    pub extrinsics_carla: Vec<nalgebra::Matrix4<f64>>,
    /// The sequence's look: its town's, varied per sequence ([`sequence_style`]).
    pub style: TownStyle,
    /// What the ego car does at the start of the route.
    pub manoeuvre: Manoeuvre,
    /// Horizontal field of view of the sequence's camera, degrees.
    pub hfov_deg: f64,
}
