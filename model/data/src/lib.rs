//! scenefilter-data: the CARLA dataset (reader, corruptions, a CARLA-like generator), the
//! evaluation metrics and the pose algebra, all on plain buffers (no burn).
//!
//! - [`carla`]: the lab's on-disk layout (`ROOT/TownXX/seq_NNNN/...`): enumerate sequences
//!   by town and split, read whole sequences at their native resolution
//!   ([`carla::read_sequence`]), or resized clips for training ([`carla::ClipDataset`]); the
//!   one conversion of CARLA's left-handed extrinsics to REP-103 ([`carla::carla_to_rep103`]).
//! - [`loader`]: clips decoded ahead of the consumer on worker threads.
//! - [`corrupt`]: Corrupted CARLA (noise, illumination, blur), seeded per clip.
//! - [`augment`]: photometric augmentation at training time (colour jitter, blur, noise,
//!   JPEG), drawn per clip and epoch.
//! - [`synth`]: a procedural generator of CARLA-like sequences in the same layout.
//! - [`palette`]: the 22 classes with CARLA's names and colours.
//! - [`pickle`], [`npy`], [`flo`]: the file formats (Python pickle, NumPy, Middlebury).
//! - [`metrics`]: segmentation, depth, trajectory and temporal-consistency metrics.
//! - [`pose`]: 6-DoF motion vectors, isometries and composed trajectories.
//!
//! Everything here is plain Rust data (`Vec<f32>` with explicit shapes, `image` buffers,
//! nalgebra matrices); the trainer (scenefilter-train) turns it into tensors. The crate does
//! not depend on burn, so the node's ground truth, the `carla` fuzz target and the generator
//! build without the network.
//!
//! ```no_run
//! use std::{path::Path, sync::Arc};
//! use scenefilter_data::{carla, loader};
//!
//! # fn main() -> Result<(), scenefilter_data::DataError> {
//! let root = Path::new("/data/carla");
//! // Whole sequences at native resolution (the bag converter).
//! for s in carla::list_sequences(root, &[1, 3], &[])? {
//!     let seq = carla::read_sequence(&s.dir, Some(0..6))?;
//!     let odom = carla::odom_poses(&seq.extrinsics, carla::ExtrinsicsConvention::CameraToWorld);
//!     let _ = (seq.frames[0].rgb.dimensions(), seq.intrinsics.fx, odom[0]);
//! }
//! // Resized 6-frame clips of a split, decoded ahead on 2 threads (the trainer).
//! let clips = carla::ClipDataset::for_split(root, carla::Split::Train, carla::ClipConfig::default())?;
//! let order = loader::shuffled_order(clips.len(), 0, 0);
//! for clip in loader::ClipLoader::new(Arc::new(clips), order, loader::LoaderConfig::default()) {
//!     let clip = clip?; // clip.images: [6,3,256,512], clip.flows: [6,2,256,512], ...
//!     let _ = clip.relative_motion_6dof();
//! }
//! # Ok(())
//! # }
//! ```

pub mod augment;
pub mod carla;
pub mod corrupt;
pub mod flo;
pub mod loader;
pub mod metrics;
pub mod npy;
pub mod palette;
pub mod pickle;
pub mod pose;
pub mod resize;
pub mod synth;

use std::path::{Path, PathBuf};

/// Everything that can go wrong reading or writing the dataset; each names the file at fault.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: missing ({what})")]
    Missing { path: PathBuf, what: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot decode image (truncated or corrupt PNG?): {source}")]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error("{path}: wrong size: {found_w}x{found_h}, expected {expected_w}x{expected_h}")]
    Size {
        path: PathBuf,
        expected_w: usize,
        expected_h: usize,
        found_w: usize,
        found_h: usize,
    },
    #[error("{path}: {what}")]
    Format { path: PathBuf, what: String },
    #[error("{path}: unexpected array shape: {what}")]
    Shape { path: PathBuf, what: String },
    #[error("{path}: unreadable pickle: {source}")]
    Pickle {
        path: PathBuf,
        source: pickle::PickleError,
    },
    #[error("{path}: {what}")]
    Meta { path: PathBuf, what: String },
    #[error("{path}: {what}")]
    Layout { path: PathBuf, what: String },
}

impl DataError {
    /// An I/O error on `path`; a file that does not exist becomes [`DataError::Missing`].
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        if source.kind() == std::io::ErrorKind::NotFound {
            DataError::Missing {
                path: path.to_path_buf(),
                what: "no such file".into(),
            }
        } else {
            DataError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    }

    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            DataError::Missing { path, .. }
            | DataError::Io { path, .. }
            | DataError::Image { path, .. }
            | DataError::Size { path, .. }
            | DataError::Format { path, .. }
            | DataError::Shape { path, .. }
            | DataError::Pickle { path, .. }
            | DataError::Meta { path, .. }
            | DataError::Layout { path, .. } => path,
        }
    }
}

/// Dense optical flow in pixels, planar `[2,H,W]`: all u values (rightward) then all v
/// values (downward), row-major. `flow_t` lives on frame t's pixel grid: the point seen at
/// pixel `p` in frame t was at `p - flow_t(p)` in frame t-1.
#[derive(Debug, Clone, PartialEq)]
pub struct FlowField {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl FlowField {
    /// All-zero flow (frame 0 without a flow file).
    pub fn zeros(height: usize, width: usize) -> Self {
        FlowField {
            width,
            height,
            data: vec![0.0; 2 * width * height],
        }
    }
    /// Horizontal flow at (row, col).
    pub fn u(&self, row: usize, col: usize) -> f32 {
        self.data[row * self.width + col]
    }
    /// Vertical flow at (row, col).
    pub fn v(&self, row: usize, col: usize) -> f32 {
        self.data[self.width * self.height + row * self.width + col]
    }
    /// The (u, v) pairs pixel by pixel, row-major: the layout of a `32FC2` image.
    pub fn interleaved(&self) -> Vec<f32> {
        let (u, v) = self.data.split_at(self.width * self.height);
        u.iter().zip(v).flat_map(|(&u, &v)| [u, v]).collect()
    }
}

/// Metric depth in metres (CARLA's planar depth along the camera's forward axis), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl DepthMap {
    /// Depth at (row, col) in metres.
    pub fn at(&self, row: usize, col: usize) -> f32 {
        self.data[row * self.width + col]
    }
}
