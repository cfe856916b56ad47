//! The lab's CARLA dataset layout: enumeration by town and split, whole sequences at native
//! resolution, resized clips for training, and camera poses in REP-103.
//!
//! ```text
//! ROOT/TownXX/seq_NNNN/img_NNN.png            RGB or RGBA
//! ROOT/TownXX/seq_NNNN/segmentation_NNN.png   CARLA tag in red; class id = tag-1, clamped at 0
//! ROOT/TownXX/seq_NNNN/depth_NNN.png          normalised = r/65536 + g/256 + b (channels in [0,1])
//! ROOT/TownXX/seq_NNNN/meta.pkl               pickle; 'extrinsics': one 4x4 per frame
//! ROOT/TownXX/seq_NNNN/flow_NNN.npy|.flo      optical flow, [2,H,W] or [H,W,2] (.npy) or Middlebury
//! ```
//!
//! Use [`list_sequences`] and [`read_sequence`] for whole sequences at their native size (the
//! bag converter), and [`ClipDataset`] for clips resized to the model's input (the trainer).
//! Poses: `extrinsics[t]` is CARLA's camera-to-world matrix in its left-handed world
//! (x forward, y right, z up, as `carla.Transform.get_matrix()` gives); [`carla_to_rep103`]
//! is the one place that converts it to a right-handed REP-103 frame, and [`odom_poses`]
//! anchors the trajectory so frame 0 is the identity.

use std::ops::Range;
use std::path::{Path, PathBuf};

use image::{GrayImage, RgbImage};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector4};

use crate::palette::class_from_carla_tag;
use crate::pickle::{self, Value};
use crate::{flo, npy, resize, DataError, DepthMap, FlowField};

/// CARLA's depth camera far plane: a normalised depth of 1 is this many metres.
pub const DEPTH_FAR_PLANE_M: f32 = 1000.0;

/// Horizontal field of view assumed when `meta.pkl` gives no intrinsics (CARLA's default).
pub const DEFAULT_HFOV_DEG: f64 = 90.0;

/// Towns of each split.
pub const TRAIN_TOWNS: [u32; 6] = [1, 3, 4, 5, 6, 7];
pub const VALIDATION_TOWNS: [u32; 1] = [2];
pub const TEST_TOWNS: [u32; 1] = [10];

/// Frames per clip the models use.
pub const DEFAULT_CLIP_FRAMES: usize = 6;
/// The model's input size.
pub const MODEL_HEIGHT: usize = 256;
pub const MODEL_WIDTH: usize = 512;

/// A dataset split; each is a fixed set of towns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Split {
    Train,
    Validation,
    Test,
}

impl Split {
    /// The towns of this split.
    pub fn towns(self) -> &'static [u32] {
        match self {
            Split::Train => &TRAIN_TOWNS,
            Split::Validation => &VALIDATION_TOWNS,
            Split::Test => &TEST_TOWNS,
        }
    }

    /// The split a town belongs to, if any.
    pub fn of_town(town: u32) -> Option<Split> {
        [Split::Train, Split::Validation, Split::Test]
            .into_iter()
            .find(|s| s.towns().contains(&town))
    }
}

/// All towns of the three splits.
pub fn all_towns() -> Vec<u32> {
    TRAIN_TOWNS
        .iter()
        .chain(&VALIDATION_TOWNS)
        .chain(&TEST_TOWNS)
        .copied()
        .collect()
}

/// Directory name of a town (`Town03`). CARLA's `Town10HD` is also found when listing.
pub fn town_dir_name(town: u32) -> String {
    format!("Town{town:02}")
}

/// Directory name of a sequence (`seq_0042`).
pub fn sequence_dir_name(index: u32) -> String {
    format!("seq_{index:04}")
}

/// Which sequence: town number and sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SequenceKey {
    pub town: u32,
    pub index: u32,
}

impl std::str::FromStr for SequenceKey {
    type Err = String;
    /// Parses `Town03/seq_0042` (also `Town10HD/seq_7`).
    fn from_str(s: &str) -> Result<Self, String> {
        let (t, q) = s
            .trim()
            .split_once('/')
            .ok_or_else(|| format!("{s:?}: expected TownXX/seq_NNNN"))?;
        let town = parse_town_dir(t).ok_or_else(|| format!("{s:?}: bad town {t:?}"))?;
        let index = parse_seq_dir(q).ok_or_else(|| format!("{s:?}: bad sequence {q:?}"))?;
        Ok(SequenceKey { town, index })
    }
}

impl std::fmt::Display for SequenceKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}/{}",
            town_dir_name(self.town),
            sequence_dir_name(self.index)
        )
    }
}

fn parse_town_dir(name: &str) -> Option<u32> {
    let digits: String = name
        .strip_prefix("Town")?
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits.parse().ok()
}

fn parse_seq_dir(name: &str) -> Option<u32> {
    name.strip_prefix("seq_")?.parse().ok()
}

/// A sequence found on disk.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceRef {
    pub key: SequenceKey,
    pub dir: PathBuf,
    /// Frames present (`img_000.png` onwards, without gaps).
    pub num_frames: usize,
}

fn frame_file(dir: &Path, stem: &str, frame: usize, ext: &str) -> PathBuf {
    dir.join(format!("{stem}_{frame:03}.{ext}"))
}

/// Path of frame `frame`'s RGB image.
pub fn image_path(dir: &Path, frame: usize) -> PathBuf {
    frame_file(dir, "img", frame, "png")
}
/// Path of frame `frame`'s segmentation image.
pub fn segmentation_path(dir: &Path, frame: usize) -> PathBuf {
    frame_file(dir, "segmentation", frame, "png")
}
/// Path of frame `frame`'s depth image.
pub fn depth_path(dir: &Path, frame: usize) -> PathBuf {
    frame_file(dir, "depth", frame, "png")
}
/// Path of frame `frame`'s flow in NumPy form.
pub fn flow_npy_path(dir: &Path, frame: usize) -> PathBuf {
    frame_file(dir, "flow", frame, "npy")
}
/// Path of frame `frame`'s flow in Middlebury form.
pub fn flow_flo_path(dir: &Path, frame: usize) -> PathBuf {
    frame_file(dir, "flow", frame, "flo")
}
/// Path of a sequence's metadata pickle.
pub fn meta_path(dir: &Path) -> PathBuf {
    dir.join("meta.pkl")
}

/// Number of consecutive frames (`img_000.png`, `img_001.png`, ...) in a sequence directory.
pub fn count_frames(dir: &Path) -> usize {
    (0..).take_while(|&i| image_path(dir, i).is_file()).count()
}

/// The sequences of `towns` under `root`, sorted by town then index, minus `excluded`.
/// Towns absent from `root` are skipped; a root that is not a directory is an error.
pub fn list_sequences(
    root: &Path,
    towns: &[u32],
    excluded: &[SequenceKey],
) -> Result<Vec<SequenceRef>, DataError> {
    let entries = std::fs::read_dir(root).map_err(|e| DataError::io(root, e))?;
    let mut town_dirs = Vec::new();
    for e in entries {
        let e = e.map_err(|e| DataError::io(root, e))?;
        if let Some(t) = e.file_name().to_str().and_then(parse_town_dir) {
            if towns.contains(&t) && e.path().is_dir() {
                town_dirs.push((t, e.path()));
            }
        }
    }
    let mut out = Vec::new();
    for (town, tdir) in town_dirs {
        for e in std::fs::read_dir(&tdir).map_err(|e| DataError::io(&tdir, e))? {
            let e = e.map_err(|e| DataError::io(&tdir, e))?;
            let Some(index) = e.file_name().to_str().and_then(parse_seq_dir) else {
                continue;
            };
            let key = SequenceKey { town, index };
            if excluded.contains(&key) || !e.path().is_dir() {
                continue;
            }
            let dir = e.path();
            let num_frames = count_frames(&dir);
            if num_frames > 0 {
                out.push(SequenceRef {
                    key,
                    dir,
                    num_frames,
                });
            }
        }
    }
    out.sort_by_key(|s| s.key);
    Ok(out)
}

/// Pinhole intrinsics in pixels. `cx, cy` are in continuous image coordinates where the
/// image spans [0, width] x [0, height] (CARLA's `cx = width / 2`); the centre of pixel
/// column `i` is at `i + 0.5`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: usize,
    pub height: usize,
}

impl Intrinsics {
    /// Square pixels from a horizontal field of view, principal point at the centre.
    pub fn from_hfov(width: usize, height: usize, hfov_deg: f64) -> Self {
        let f = width as f64 / (2.0 * (hfov_deg.to_radians() / 2.0).tan());
        Intrinsics {
            fx: f,
            fy: f,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            width,
            height,
        }
    }

    /// The same camera seen at another image size.
    pub fn scaled(&self, width: usize, height: usize) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Intrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            width,
            height,
        }
    }

    /// The 3x3 camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f64 {
        (2.0 * (self.width as f64 / (2.0 * self.fx)).atan()).to_degrees()
    }
}

/// What `meta.pkl` holds that the reader uses.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraMeta {
    /// One 4x4 matrix per frame, as stored (CARLA: camera-to-world, left-handed).
    pub extrinsics: Vec<Matrix4<f64>>,
    /// Intrinsics when the pickle has them (`intrinsics`/`K`/`camera_matrix` 3x3, a dict of
    /// `fx, fy, cx, cy`, or `fov` in degrees).
    pub intrinsics: Option<Intrinsics>,
}

/// Parses `meta.pkl` bytes; `width`/`height` are the frames' size (for `fov`-only metadata).
pub fn parse_meta(
    bytes: &[u8],
    path: &Path,
    width: usize,
    height: usize,
) -> Result<CameraMeta, DataError> {
    let root = pickle::from_bytes(bytes).map_err(|source| DataError::Pickle {
        path: path.to_path_buf(),
        source,
    })?;
    let meta_err = |what: String| DataError::Meta {
        path: path.to_path_buf(),
        what,
    };
    if !matches!(root, Value::Dict(_)) {
        return Err(meta_err(format!(
            "expected a dict at the top level, found a {}",
            root.kind()
        )));
    }
    let ext = root
        .get("extrinsics")
        .ok_or_else(|| meta_err("no 'extrinsics' key".into()))?;
    let (shape, data) = ext.to_dense().ok_or_else(|| DataError::Shape {
        path: path.to_path_buf(),
        what: format!(
            "'extrinsics' is a {} that is not a regular array of numbers",
            ext.kind()
        ),
    })?;
    if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
        return Err(DataError::Shape {
            path: path.to_path_buf(),
            what: format!("'extrinsics' has shape {shape:?}, expected [N,4,4]"),
        });
    }
    let extrinsics: Vec<Matrix4<f64>> =
        data.chunks_exact(16).map(Matrix4::from_row_slice).collect();
    if let Some((i, _)) = extrinsics
        .iter()
        .enumerate()
        .find(|(_, m)| m.iter().any(|v| !v.is_finite()))
    {
        return Err(meta_err(format!(
            "'extrinsics'[{i}] holds a non-finite value"
        )));
    }
    let intrinsics = parse_intrinsics(&root, path, width, height)?;
    Ok(CameraMeta {
        extrinsics,
        intrinsics,
    })
}

fn parse_intrinsics(
    root: &Value,
    path: &Path,
    width: usize,
    height: usize,
) -> Result<Option<Intrinsics>, DataError> {
    for key in ["intrinsics", "K", "camera_matrix", "intrinsic"] {
        let Some(v) = root.get(key) else { continue };
        if let Value::Dict(_) = v {
            let field = |k: &str| v.get(k).and_then(Value::as_f64);
            if let (Some(fx), Some(fy), Some(cx), Some(cy)) =
                (field("fx"), field("fy"), field("cx"), field("cy"))
            {
                return Ok(Some(Intrinsics {
                    fx,
                    fy,
                    cx,
                    cy,
                    width,
                    height,
                }));
            }
            return Err(DataError::Meta {
                path: path.to_path_buf(),
                what: format!("'{key}' dict lacks fx, fy, cx or cy"),
            });
        }
        let (shape, d) = v.to_dense().unwrap_or_default();
        if shape.len() == 2 && shape[0] >= 3 && shape[1] >= 3 {
            let c = shape[1];
            return Ok(Some(Intrinsics {
                fx: d[0],
                fy: d[c + 1],
                cx: d[2],
                cy: d[c + 2],
                width,
                height,
            }));
        }
        return Err(DataError::Shape {
            path: path.to_path_buf(),
            what: format!("'{key}' has shape {shape:?}, expected [3,3]"),
        });
    }
    if let Some(fov) = root.get("fov").and_then(Value::as_f64) {
        return Ok(Some(Intrinsics::from_hfov(width, height, fov)));
    }
    Ok(None)
}

/// Reads `meta.pkl`.
pub fn read_meta(path: &Path, width: usize, height: usize) -> Result<CameraMeta, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_meta(&bytes, path, width, height)
}

/// Path of a frame's flow validity mask, `flow_valid_NNN.png` (255 where the flow is valid, 0
/// where its source point was occluded or out of view in the previous frame).
pub fn flow_valid_path(dir: &Path, frame: usize) -> PathBuf {
    dir.join(format!("flow_valid_{frame:03}.png"))
}

/// Reads a `flow_valid_NNN.png` mask if the sequence has one (generated sequences do; the
/// recorded dataset does not).
pub fn read_flow_valid(dir: &Path, frame: usize) -> Result<Option<GrayImage>, DataError> {
    let p = flow_valid_path(dir, frame);
    if !p.is_file() {
        return Ok(None);
    }
    Ok(Some(decode_png(&p)?.into_luma8()))
}

fn decode_png(path: &Path) -> Result<image::DynamicImage, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    image::load_from_memory(&bytes).map_err(|source| DataError::Image {
        path: path.to_path_buf(),
        source,
    })
}

fn check_size(
    path: &Path,
    w: u32,
    h: u32,
    expected: Option<(usize, usize)>,
) -> Result<(), DataError> {
    match expected {
        Some((eh, ew)) if (eh, ew) != (h as usize, w as usize) => Err(DataError::Size {
            path: path.to_path_buf(),
            expected_w: ew,
            expected_h: eh,
            found_w: w as usize,
            found_h: h as usize,
        }),
        _ => Ok(()),
    }
}

/// Reads an RGB or RGBA image as RGB (alpha dropped). `expected` is (height, width).
pub fn read_rgb(path: &Path, expected: Option<(usize, usize)>) -> Result<RgbImage, DataError> {
    let img = decode_png(path)?;
    check_size(path, img.width(), img.height(), expected)?;
    Ok(img.into_rgb8())
}

/// Reads a segmentation image: class id = red channel - 1, clamped at 0.
pub fn read_class_ids(
    path: &Path,
    expected: Option<(usize, usize)>,
) -> Result<GrayImage, DataError> {
    let rgb = read_rgb(path, expected)?;
    let (w, h) = rgb.dimensions();
    let ids = rgb.pixels().map(|p| class_from_carla_tag(p[0])).collect();
    Ok(GrayImage::from_raw(w, h, ids).expect("size matches"))
}

/// Metres from one depth pixel: `(r/65536 + g/256 + b) / 255 * DEPTH_FAR_PLANE_M`.
pub fn decode_depth_rgb(r: u8, g: u8, b: u8) -> f32 {
    let normalised = (r as f64 / 65536.0 + g as f64 / 256.0 + b as f64) / 255.0;
    (normalised * DEPTH_FAR_PLANE_M as f64) as f32
}

/// The depth pixel closest to `metres` (clamped to the encodable range [0, ~1003.9 m]).
pub fn encode_depth_rgb(metres: f32) -> [u8; 3] {
    let x = (metres.max(0.0) as f64 / DEPTH_FAR_PLANE_M as f64 * 255.0 * 65536.0).round();
    let code = x.min((1u64 << 24) as f64 - 1.0) as u32;
    [
        (code & 0xff) as u8,
        ((code >> 8) & 0xff) as u8,
        (code >> 16) as u8,
    ]
}

/// The depth encoding's step in metres (one unit of the red channel).
pub const DEPTH_RESOLUTION_M: f64 = DEPTH_FAR_PLANE_M as f64 / (255.0 * 65536.0);

/// Reads a depth image as metres.
pub fn read_depth(path: &Path, expected: Option<(usize, usize)>) -> Result<DepthMap, DataError> {
    let rgb = read_rgb(path, expected)?;
    let (w, h) = rgb.dimensions();
    let data = rgb
        .pixels()
        .map(|p| decode_depth_rgb(p[0], p[1], p[2]))
        .collect();
    Ok(DepthMap {
        width: w as usize,
        height: h as usize,
        data,
    })
}

/// Reads frame `frame`'s flow (`flow_NNN.npy`, else `flow_NNN.flo`); `Ok(None)` if neither
/// exists. `expected` is (height, width).
pub fn read_flow(
    dir: &Path,
    frame: usize,
    expected: (usize, usize),
) -> Result<Option<FlowField>, DataError> {
    let npy_path = flow_npy_path(dir, frame);
    if npy_path.is_file() {
        return npy::read_flow_npy(&npy_path, Some(expected)).map(Some);
    }
    let flo_path = flow_flo_path(dir, frame);
    if flo_path.is_file() {
        let f = flo::read_flo(&flo_path)?;
        if (f.height, f.width) != expected {
            return Err(DataError::Shape {
                path: flo_path,
                what: format!(
                    "flow is {}x{}, the frame is {}x{}",
                    f.width, f.height, expected.1, expected.0
                ),
            });
        }
        return Ok(Some(f));
    }
    Ok(None)
}

/// One frame at native resolution.
#[derive(Debug, Clone)]
pub struct FrameData {
    pub rgb: RgbImage,
    /// Class ids (0..22) after the id-1 shift.
    pub class_ids: GrayImage,
    pub depth: DepthMap,
    /// Flow from the previous frame; zero for frame 0 without a flow file.
    pub flow: FlowField,
    /// Whether the flow came from a file.
    pub flow_from_file: bool,
}

/// Reads one frame; `expected` is (height, width), `None` to take the RGB image's size.
pub fn read_frame(
    dir: &Path,
    frame: usize,
    expected: Option<(usize, usize)>,
) -> Result<FrameData, DataError> {
    let rgb = read_rgb(&image_path(dir, frame), expected)?;
    let size = (rgb.height() as usize, rgb.width() as usize);
    let class_ids = read_class_ids(&segmentation_path(dir, frame), Some(size))?;
    let depth = read_depth(&depth_path(dir, frame), Some(size))?;
    let (flow, flow_from_file) = match read_flow(dir, frame, size)? {
        Some(f) => (f, true),
        None if frame == 0 => (FlowField::zeros(size.0, size.1), false),
        None => {
            return Err(DataError::Missing {
                path: flow_npy_path(dir, frame),
                what: format!("no flow file for frame {frame} (neither .npy nor .flo)"),
            })
        }
    };
    Ok(FrameData {
        rgb,
        class_ids,
        depth,
        flow,
        flow_from_file,
    })
}

/// A sequence (or a range of its frames) at native resolution.
#[derive(Debug, Clone)]
pub struct Sequence {
    pub dir: PathBuf,
    /// Index of `frames[0]` within the sequence.
    pub first_frame: usize,
    pub frames: Vec<FrameData>,
    /// The stored matrices of these frames (CARLA: camera-to-world, left-handed).
    pub extrinsics: Vec<Matrix4<f64>>,
    pub intrinsics: Intrinsics,
    /// False when `meta.pkl` had no intrinsics and the 90 degree default was used.
    pub intrinsics_from_meta: bool,
}

impl Sequence {
    /// Image (height, width).
    pub fn size(&self) -> (usize, usize) {
        (self.intrinsics.height, self.intrinsics.width)
    }
}

/// Reads `frames` of the sequence in `dir` (all frames when `None`) at native resolution.
pub fn read_sequence(dir: &Path, frames: Option<Range<usize>>) -> Result<Sequence, DataError> {
    let available = count_frames(dir);
    if available == 0 {
        return Err(DataError::Missing {
            path: image_path(dir, 0),
            what: "sequence has no frames".into(),
        });
    }
    let range = frames.unwrap_or(0..available);
    if range.end > available || range.is_empty() {
        return Err(DataError::Layout {
            path: dir.to_path_buf(),
            what: format!("frames {range:?} requested, the sequence has {available}"),
        });
    }
    let mut out = Vec::with_capacity(range.len());
    let mut size = None;
    for i in range.clone() {
        let f = read_frame(dir, i, size)?;
        size = Some((f.rgb.height() as usize, f.rgb.width() as usize));
        out.push(f);
    }
    let (h, w) = size.expect("at least one frame");
    let mp = meta_path(dir);
    let meta = read_meta(&mp, w, h)?;
    if meta.extrinsics.len() < range.end {
        return Err(DataError::Meta {
            path: mp,
            what: format!(
                "'extrinsics' has {} matrices, frame {} needs more",
                meta.extrinsics.len(),
                range.end - 1
            ),
        });
    }
    let intrinsics_from_meta = meta.intrinsics.is_some();
    let intrinsics = meta
        .intrinsics
        .unwrap_or_else(|| Intrinsics::from_hfov(w, h, DEFAULT_HFOV_DEG));
    Ok(Sequence {
        dir: dir.to_path_buf(),
        first_frame: range.start,
        frames: out,
        extrinsics: meta.extrinsics[range].to_vec(),
        intrinsics,
        intrinsics_from_meta,
    })
}

// ---------------------------------------------------------------------------------------
// Poses

/// THE conversion from CARLA's left-handed frame (x forward, y right, z up) to a right-handed
/// REP-103 frame (x forward, y left, z up): conjugation by `S = diag(1, -1, 1, 1)`, applied
/// to both the world and the body frame of a pose matrix, `S * M * S`. It mirrors y, so it is
/// its own inverse: applying it to a REP-103 pose gives back CARLA's matrix.
pub fn carla_to_rep103(m: &Matrix4<f64>) -> Matrix4<f64> {
    let s = Matrix4::from_diagonal(&Vector4::new(1.0, -1.0, 1.0, 1.0));
    s * m * s
}

/// Which way the stored extrinsics map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ExtrinsicsConvention {
    /// Camera-to-world, as CARLA's `Transform.get_matrix()` (the dataset's convention).
    #[default]
    CameraToWorld,
    /// World-to-camera (`get_inverse_matrix()`).
    WorldToCamera,
}

/// A rigid transform from a 4x4 matrix, the rotation projected onto SO(3).
pub fn isometry_from_matrix(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    let rot = if off < 1e-3 {
        // The nearest rotation; nalgebra's fit converges from a near-rotation.
        UnitQuaternion::from_matrix(&r)
    } else {
        // Far from any rotation (corrupt input): there nalgebra's fit can loop forever (its
        // perturbation step stops changing the f64 residual), so orthonormalise the columns.
        columns_to_rotation(&r)
    };
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot)
}

/// Gram-Schmidt of the first two columns, the third their cross product; the identity when
/// they are degenerate (zero, parallel or not finite).
fn columns_to_rotation(r: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let c0 = r.column(0).into_owned();
    let c1 = r.column(1).into_owned();
    let (Some(x), true) = (c0.try_normalize(1e-12), c1.iter().all(|v| v.is_finite())) else {
        return UnitQuaternion::identity();
    };
    let Some(y) = (c1 - x * x.dot(&c1)).try_normalize(1e-12) else {
        return UnitQuaternion::identity();
    };
    let z = x.cross(&y);
    let basis = Matrix3::from_columns(&[x, y, z]);
    if basis.iter().all(|v| v.is_finite()) {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(basis))
    } else {
        UnitQuaternion::identity()
    }
}

/// The camera trajectory in the REP-103 odom frame: pose of each frame's camera body
/// (x forward, y left, z up) relative to frame 0's, so `poses[0]` is the identity.
pub fn odom_poses(
    extrinsics: &[Matrix4<f64>],
    convention: ExtrinsicsConvention,
) -> Vec<Isometry3<f64>> {
    let world: Vec<Isometry3<f64>> = extrinsics
        .iter()
        .map(|m| {
            let pose = isometry_from_matrix(&carla_to_rep103(m));
            match convention {
                ExtrinsicsConvention::CameraToWorld => pose,
                // The conjugation commutes with inversion; a rigid inverse never fails.
                ExtrinsicsConvention::WorldToCamera => pose.inverse(),
            }
        })
        .collect();
    let Some(first) = world.first() else {
        return Vec::new();
    };
    let anchor = first.inverse();
    world.iter().map(|p| anchor * p).collect()
}

/// Camera motion between consecutive poses, in the earlier camera's body frame:
/// `out[t] = poses[t-1]^-1 * poses[t]`, with `out[0]` the identity.
pub fn relative_motions(poses: &[Isometry3<f64>]) -> Vec<Isometry3<f64>> {
    (0..poses.len())
        .map(|t| {
            if t == 0 {
                Isometry3::identity()
            } else {
                poses[t - 1].inverse() * poses[t]
            }
        })
        .collect()
}

/// A rigid motion as 6 numbers: translation (x, y, z) then rotation vector (axis * angle, rad).
pub fn motion_to_6dof(m: &Isometry3<f64>) -> [f64; 6] {
    let t = m.translation.vector;
    let r = m.rotation.scaled_axis();
    [t.x, t.y, t.z, r.x, r.y, r.z]
}

/// The inverse of [`motion_to_6dof`].
pub fn motion_from_6dof(v: &[f64; 6]) -> Isometry3<f64> {
    Isometry3::new(
        nalgebra::Vector3::new(v[0], v[1], v[2]),
        nalgebra::Vector3::new(v[3], v[4], v[5]),
    )
}

// ---------------------------------------------------------------------------------------
// Clips at model resolution

/// How clips are cut and sized.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipConfig {
    /// Frames per clip (6).
    pub frames: usize,
    /// Frames between the starts of consecutive clips of one sequence. With the default
    /// (20) a 20-frame sequence gives one clip, its first 6 frames, as the PyTorch
    /// original (see `model/NETWORK.md`) trained on.
    pub stride: usize,
    /// Output size (256 x 512).
    pub height: usize,
    pub width: usize,
    /// Sequences left out.
    pub excluded: Vec<SequenceKey>,
    /// How `extrinsics` map (camera-to-world by default).
    pub convention: ExtrinsicsConvention,
}

impl Default for ClipConfig {
    fn default() -> Self {
        ClipConfig {
            frames: DEFAULT_CLIP_FRAMES,
            stride: 20,
            height: MODEL_HEIGHT,
            width: MODEL_WIDTH,
            excluded: Vec::new(),
            convention: ExtrinsicsConvention::CameraToWorld,
        }
    }
}

/// A clip resized to the model's input. Arrays are row-major with the shapes given.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub key: SequenceKey,
    /// Index of the clip's first frame in its sequence.
    pub start: usize,
    /// T (frames), H, W.
    pub frames: usize,
    pub height: usize,
    pub width: usize,
    /// `[T,3,H,W]` RGB in [0,1].
    pub images: Vec<f32>,
    /// `[T,2,H,W]` flow (u, v) in pixels of this size, from the previous frame (frame 0 of
    /// the sequence: zero when it had no flow file).
    pub flows: Vec<f32>,
    /// `[T,H,W]` class ids (0..22).
    pub class_ids: Vec<u8>,
    /// `[T,H,W]` metric depth in metres.
    pub depth_m: Vec<f32>,
    /// The stored 4x4 matrices of the clip's frames (CARLA convention).
    pub extrinsics: Vec<Matrix4<f64>>,
    /// Camera poses in the REP-103 odom frame anchored at the clip's first frame.
    pub poses: Vec<Isometry3<f64>>,
    /// `relative_motion[t]`: motion from frame t-1 to t in frame t-1's body frame;
    /// `relative_motion[0]` is the identity.
    pub relative_motion: Vec<Isometry3<f64>>,
    /// Intrinsics at this size.
    pub intrinsics: Intrinsics,
}

impl Clip {
    /// Builds a clip from frames read at native resolution, resizing them.
    pub fn from_sequence(
        seq: &Sequence,
        key: SequenceKey,
        height: usize,
        width: usize,
        convention: ExtrinsicsConvention,
    ) -> Clip {
        let t = seq.frames.len();
        let (sh, sw) = seq.size();
        let n = height * width;
        let mut images = Vec::with_capacity(t * 3 * n);
        let mut flows = Vec::with_capacity(t * 2 * n);
        let mut class_ids = Vec::with_capacity(t * n);
        let mut depth_m = Vec::with_capacity(t * n);
        for f in &seq.frames {
            images.extend(resize::rgb_to_planar(f.rgb.as_raw(), sw, sh, width, height));
            flows.extend(resize::flow(&f.flow, width, height).data);
            class_ids.extend(resize::nearest(f.class_ids.as_raw(), sw, sh, width, height));
            depth_m.extend(resize::depth_aware(&f.depth, width, height));
        }
        let poses = odom_poses(&seq.extrinsics, convention);
        let relative_motion = relative_motions(&poses);
        Clip {
            key,
            start: seq.first_frame,
            frames: t,
            height,
            width,
            images,
            flows,
            class_ids,
            depth_m,
            extrinsics: seq.extrinsics.clone(),
            poses,
            relative_motion,
            intrinsics: seq.intrinsics.scaled(width, height),
        }
    }

    /// The clip's relative motions as `[T,6]` (translation, rotation vector).
    pub fn relative_motion_6dof(&self) -> Vec<[f64; 6]> {
        self.relative_motion.iter().map(motion_to_6dof).collect()
    }
}

/// Where a clip comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClipRef {
    /// Index into [`ClipDataset::sequences`].
    pub sequence: usize,
    pub start: usize,
}

/// The clips of a set of towns, read lazily: [`ClipDataset::get`] decodes one clip.
#[derive(Debug, Clone)]
pub struct ClipDataset {
    pub config: ClipConfig,
    pub sequences: Vec<SequenceRef>,
    pub clips: Vec<ClipRef>,
}

impl ClipDataset {
    /// The clips of `towns` under `root`. Sequences shorter than one clip are skipped.
    pub fn new(root: &Path, towns: &[u32], config: ClipConfig) -> Result<Self, DataError> {
        if config.frames == 0 || config.stride == 0 || config.height == 0 || config.width == 0 {
            return Err(DataError::Layout {
                path: root.to_path_buf(),
                what: format!("invalid clip configuration {config:?}"),
            });
        }
        let sequences = list_sequences(root, towns, &config.excluded)?;
        let mut clips = Vec::new();
        for (i, s) in sequences.iter().enumerate() {
            let mut start = 0;
            while start + config.frames <= s.num_frames {
                clips.push(ClipRef { sequence: i, start });
                start += config.stride;
            }
        }
        Ok(ClipDataset {
            config,
            sequences,
            clips,
        })
    }

    /// The clips of one split.
    pub fn for_split(root: &Path, split: Split, config: ClipConfig) -> Result<Self, DataError> {
        Self::new(root, split.towns(), config)
    }

    pub fn len(&self) -> usize {
        self.clips.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    /// Reads and resizes clip `index`.
    pub fn get(&self, index: usize) -> Result<Clip, DataError> {
        let c = self.clips.get(index).ok_or_else(|| DataError::Layout {
            path: PathBuf::new(),
            what: format!("clip {index} out of range ({} clips)", self.clips.len()),
        })?;
        let s = &self.sequences[c.sequence];
        let seq = read_sequence(&s.dir, Some(c.start..c.start + self.config.frames))?;
        Ok(Clip::from_sequence(
            &seq,
            s.key,
            self.config.height,
            self.config.width,
            self.config.convention,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odom_poses_of_a_matrix_far_from_a_rotation_returns() {
        let mut far = Matrix4::identity();
        far[(0, 1)] = 8.8e12;
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let poses = odom_poses(
                &[Matrix4::identity(), far],
                ExtrinsicsConvention::CameraToWorld,
            );
            let _ = tx.send(
                poses
                    .iter()
                    .all(|p| p.rotation.quaternion().norm().is_finite()),
            );
        });
        let finite = rx
            .recv_timeout(std::time::Duration::from_secs(60))
            .expect("odom_poses did not return within 60 s");
        assert!(finite);
    }

    #[test]
    fn depth_encoding_round_trips_to_resolution() {
        for m in [0.0f32, 0.37, 3.9215686, 12.5, 99.99, 512.0, 999.0] {
            let [r, g, b] = encode_depth_rgb(m);
            let back = decode_depth_rgb(r, g, b);
            assert!(
                ((back - m) as f64).abs() <= DEPTH_RESOLUTION_M * 0.5 + m as f64 * 1e-7,
                "{m} -> {back}"
            );
        }
        assert_eq!(decode_depth_rgb(0, 0, 1), 1000.0 / 255.0);
    }

    #[test]
    fn rep103_conversion_mirrors_y() {
        // A camera at CARLA (10, 5, 1.7), yawed +30 degrees (to the right in CARLA's frame).
        let (s, c) = 30f64.to_radians().sin_cos();
        let m = Matrix4::new(
            c, -s, 0.0, 10.0, s, c, 0.0, 5.0, 0.0, 0.0, 1.0, 1.7, 0.0, 0.0, 0.0, 1.0,
        );
        let r = carla_to_rep103(&m);
        assert_eq!(r[(1, 3)], -5.0, "y right becomes y left");
        assert_eq!((r[(0, 3)], r[(2, 3)]), (10.0, 1.7));
        let yaw = isometry_from_matrix(&r).rotation.euler_angles().2;
        assert!(
            (yaw + 30f64.to_radians()).abs() < 1e-12,
            "yaw to the right is negative in REP-103: {yaw}"
        );
        assert_eq!(carla_to_rep103(&r), m, "its own inverse");
        assert!(
            (r.fixed_view::<3, 3>(0, 0).determinant() - 1.0).abs() < 1e-12,
            "still a rotation"
        );
    }

    #[test]
    fn odom_is_anchored_and_conventions_agree() {
        let (s, c) = 0.3f64.sin_cos();
        let a = Matrix4::new(
            c, -s, 0.0, 1.0, s, c, 0.0, 2.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 1.0,
        );
        let b = Matrix4::new(
            1.0, 0.0, 0.0, 4.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 1.0,
        );
        let p = odom_poses(&[a, b], ExtrinsicsConvention::CameraToWorld);
        assert!(p[0].translation.vector.norm() < 1e-12 && p[0].rotation.angle() < 1e-12);
        let inv = [a.try_inverse().unwrap(), b.try_inverse().unwrap()];
        let q = odom_poses(&inv, ExtrinsicsConvention::WorldToCamera);
        assert!((p[1].to_homogeneous() - q[1].to_homogeneous()).norm() < 1e-12);
        let rel = relative_motions(&p);
        assert!((rel[1].to_homogeneous() - p[1].to_homogeneous()).norm() < 1e-12);
        let six = motion_to_6dof(&rel[1]);
        assert!((motion_from_6dof(&six).to_homogeneous() - rel[1].to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn sequence_keys_parse() {
        let k: SequenceKey = "Town03/seq_0042".parse().unwrap();
        assert_eq!(k, SequenceKey { town: 3, index: 42 });
        assert_eq!(k.to_string(), "Town03/seq_0042");
        assert_eq!(
            "Town10HD/seq_7".parse::<SequenceKey>().unwrap(),
            SequenceKey { town: 10, index: 7 }
        );
        assert!("seq_0042".parse::<SequenceKey>().is_err());
        assert_eq!(Split::of_town(2), Some(Split::Validation));
        assert_eq!(Split::of_town(10), Some(Split::Test));
        assert_eq!(Split::of_town(7), Some(Split::Train));
        assert_eq!(Split::of_town(8), None);
    }

    #[test]
    fn hfov_default() {
        let k = Intrinsics::from_hfov(1024, 512, 90.0);
        assert!((k.fx - 512.0).abs() < 1e-9 && k.cx == 512.0 && k.cy == 256.0);
        assert!((k.hfov_deg() - 90.0).abs() < 1e-9);
        let s = k.scaled(512, 256);
        assert!((s.fx - 256.0).abs() < 1e-9 && (s.hfov_deg() - 90.0).abs() < 1e-9);
    }
}
