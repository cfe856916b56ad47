//! A procedural generator of CARLA-like driving sequences with exact ground truth.
//!
//! Each sequence is a road (turns and hills) through a town built as CARLA's towns are:
//! the road with worn asphalt, dashed and solid lane lines, intersections with side roads,
//! zebra crossings and stop lines, manholes and puddles; sidewalks with curbs; buildings with
//! storeys, framed windows, brick or glass facades and shop fronts, at varied heights and
//! setbacks; front gardens with hedges, low walls and fences; parks; trees with irregular
//! canopies in pits between the road and the buildings; street lamps with arms, traffic
//! lights on poles and arms, signs, bus stops, benches, bins, cabinets, planters, guard
//! rails; parked and moving vehicles of several shapes and pedestrians on sidewalks and
//! crossings; optionally the ego car's bonnet. Light: a sun with cast shadows (a shadow map
//! per frame), a sky with clouds, dusk and night with street lamps and lit windows, fog,
//! rain with a wet, mirroring road; camera effects (exposure, vignetting, blur, noise, lens
//! glare). A camera on a car drives the road; a quarter of the routes start straight,
//! the others open with a town bend or an intersection turn ([`Manoeuvre`]) placed so that
//! even a 20-frame sequence turns. A z-buffer rasteriser renders RGB, class
//! ids and planar depth; optical flow comes from each pixel's 3D point, the camera's motion
//! and the object's own motion, checked against the previous frame's depth buffer to mark
//! occlusions. Every town has its own character (palette, building heights, vegetation,
//! road layout, time of day, fog) derived from its number, and each sequence varies it
//! ([`sequence_style`]: time of day, weather, light colour, textures, camera height, pitch
//! and field of view, camera effects), as CARLA recordings of one town differ in weather
//! (domain randomisation). [`StyleFamily::Heldout`] renders the same layouts in a look no
//! training sequence draws. Everything is seeded: the same (seed, town, sequence) gives the
//! same bytes.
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
//!   sequence of it, randomised; `heldout`: the held-out look; `color`: colour helpers;
//! - `route`: the road's centreline and opening curve; `mesh`: triangles and meshes;
//!   `scene`: the intersections and the ground along the route; `roadside`: the plots
//!   (buildings, gardens, parks, street trees); `vegetation`: trees and bushes; `props`:
//!   street furniture; `traffic`: vehicles, pedestrians, the bonnet;
//! - `render`: the rasteriser; `textures`: what surfaces look like; `light`: shadow map
//!   and lamps; `shade`: light, reflections, fog and sky; `effects`: camera effects;
//!   `frame`: a frame with flow and occlusion; `generate`: a whole sequence;
//! - `write`: the dataset layout on disk; `stats`: how much sequences turn, class shares;
//!   `pictures`: the flow wheel and contact sheets.

mod color;
mod config;
mod effects;
mod frame;
mod generate;
mod heldout;
mod light;
mod mesh;
mod noise;
mod pictures;
mod props;
mod render;
mod roadside;
mod route;
mod scene;
mod shade;
mod stats;
mod style;
mod textures;
mod towns;
mod traffic;
mod vegetation;
mod write;

#[cfg(test)]
mod tests;

/// The reader of the masks the generator writes (re-exported from [`crate::carla`]).
pub use crate::carla::{flow_valid_path, read_flow_valid};
pub use config::{SynthConfig, SynthFrame, SynthSequence};
pub use generate::generate_sequence;
pub use heldout::sequence_style_in;
pub use pictures::{contact_sheet, flow_color, flow_rgb, sequence_grid};
pub use route::Manoeuvre;
pub use stats::{ClassShares, RotationStats, CARLA_SHARES};
pub use style::{sequence_style, town_style, StyleFamily, TownStyle};
pub use towns::TimeOfDay;
pub use write::{generate_dataset, write_sequence};
