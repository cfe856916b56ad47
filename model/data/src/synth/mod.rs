//! A procedural generator of CARLA-like driving sequences with exact ground truth.
//!
//! Each sequence is a road (turns and hills) through a town: road with lane markings,
//! sidewalks with curbs, box buildings with windows, walls, fences, street-light poles,
//! traffic lights and signs, trees and bushes, terrain, sky, parked and moving vehicles and
//! pedestrians. A camera on a car drives the road; a quarter of the routes start straight,
//! the others open with a town bend or an intersection turn ([`Manoeuvre`]) placed so that
//! even a 20-frame sequence turns. A z-buffer rasteriser renders RGB, class
//! ids and planar depth; optical flow comes from each pixel's 3D point, the camera's motion
//! and the object's own motion, checked against the previous frame's depth buffer to mark
//! occlusions. Every town has its own character (palette, building heights, vegetation,
//! road layout, time of day, fog) derived from its number, and each sequence varies it
//! ([`sequence_style`]: time of day, sun, fog and colours), as CARLA recordings of one town
//! differ in weather. Everything is seeded: the same (seed, town, sequence) gives the same
//! bytes.
//!
//! Frames are written in the dataset layout read by [`crate::carla`]: `img_NNN.png`,
//! `segmentation_NNN.png` (tag = class + 1 in red), `depth_NNN.png` (CARLA's packing),
//! `flow_NNN.npy` (`[2,H,W]`), `meta.pkl` (a real pickle: CARLA left-handed camera-to-world
//! `extrinsics` as float64 numpy arrays, `intrinsics`, `fov`), plus `flow_valid_NNN.png`
//! (255 where the flow is valid, 0 where the point was occluded or out of view in the
//! previous frame; the reader ignores it unless asked).
//!
//! The generator, by role (one file each):
//! - `config`: what to generate and what comes out;
//! - `towns`: the fixed character of each town; `style`: the look of a town and of one
//!   sequence of it; `color`: colour helpers;
//! - `route`: the road's centreline and opening curve; `mesh`: triangles and meshes;
//!   `scene`: the ground, roadside and traffic laid out along the route;
//! - `render`: the rasteriser; `shade`: textures, light, fog and sky; `frame`: a frame
//!   with flow and occlusion; `generate`: a whole sequence;
//! - `write`: the dataset layout on disk; `stats`: how much sequences turn;
//!   `pictures`: the flow wheel and contact sheets.

mod color;
mod config;
mod frame;
mod generate;
mod mesh;
mod pictures;
mod render;
mod route;
mod scene;
mod shade;
mod stats;
mod style;
mod towns;
mod write;

#[cfg(test)]
mod tests;

/// The reader of the masks the generator writes (re-exported from [`crate::carla`]).
pub use crate::carla::{flow_valid_path, read_flow_valid};
pub use config::{SynthConfig, SynthFrame, SynthSequence};
pub use generate::generate_sequence;
pub use pictures::{contact_sheet, flow_color};
pub use route::Manoeuvre;
pub use stats::RotationStats;
pub use style::{sequence_style, town_style, TownStyle};
pub use towns::TimeOfDay;
pub use write::{generate_dataset, write_sequence};
