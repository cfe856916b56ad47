//! scenefilter-flow: dense optical flow between two camera frames on the CPU.
//!
//! The method is DIS, Dense Inverse Search (Kroeger, Timofte, Dai, Van Gool, ECCV 2016):
//! on an image pyramid, coarse to fine, each level (1) finds the displacement of
//! overlapping square patches by inverse-compositional Gauss-Newton on a mean-normalised
//! SSD (`patch`), starting from the coarser level's flow or an initial guess, (2) makes
//! a dense field from the patches, each pixel a weighted average of the patches that cover
//! it, weighted by how well each explains that pixel, and (3) optionally refines
//! it variationally (brightness and gradient constancy, smoothness, robust penalties,
//! red-black SOR: `variational`). Rows of patches and pixels run in parallel on rayon's
//! pool.
//!
//! The flow follows the dataset's convention (`scenefilter_data::FlowField`): planar
//! `[2,H,W]` (all u, then all v) on the **current** frame's grid, `flow(p) = p - q` where
//! `q` is where the point seen at `p` was in the previous frame. An optional initial guess
//! in the same convention (the previous frame's flow, or a rigid flow from depth and
//! ego-motion) is tried beside the pyramid's own estimate in every patch.
//!
//! ```
//! use scenefilter_flow::{DisConfig, DisFlow, Gray};
//! let (w, h) = (64, 48);
//! let tex = |x: f32, y: f32| 128.0 + 60.0 * (0.31 * x).sin() * (0.23 * y).cos() + 40.0 * (0.11 * x + 0.17 * y).sin();
//! let prev = Gray::from_fn(w, h, |x, y| tex(x, y));
//! // Everything moves 2 px right: the point at p in `cur` was at p - (2, 0).
//! let cur = Gray::from_fn(w, h, |x, y| tex(x - 2.0, y));
//! let flow = DisFlow::new(DisConfig::default()).compute(&prev, &cur, None).unwrap();
//! let (u, v) = flow.at(32, 24);
//! assert!((u - 2.0).abs() < 0.2 && v.abs() < 0.2, "{u} {v}");
//! ```

pub mod field;
pub mod image;
pub(crate) mod patch;
pub(crate) mod variational;

pub use field::{Flow, FlowError};
pub use image::Gray;
pub use variational::RefineConfig;

/// Settings of [`DisFlow`]; the presets mirror OpenCV's in spirit, `default()` is the
/// node's (`fast`: on generated driving frames within 3 % of `medium`'s EPE at a third of
/// its time, model/flow/README.md).
#[derive(Debug, Clone, PartialEq)]
pub struct DisConfig {
    /// The finest pyramid level computed (0: full resolution; 1: half, then upsampled).
    pub finest_scale: usize,
    /// The coarsest level; `None`: chosen so that it is about 4 patches wide.
    pub coarsest_scale: Option<usize>,
    /// Side of the square patches in pixels.
    pub patch_size: usize,
    /// Distance between neighbouring patches (less than `patch_size`: they overlap).
    pub patch_stride: usize,
    /// Gauss-Newton iterations per patch.
    pub gd_iterations: usize,
    /// Passes in which each patch also tries its neighbours' displacements (half the
    /// Gauss-Newton iterations each).
    pub propagation_passes: usize,
    /// Variational refinement on every level (`fixed_point_iterations` 0: none).
    pub refine: RefineConfig,
}

impl Default for DisConfig {
    fn default() -> Self {
        DisConfig::fast()
    }
}

impl DisConfig {
    /// Quarter resolution: the cheapest useful flow.
    pub fn ultrafast() -> Self {
        DisConfig {
            finest_scale: 2,
            propagation_passes: 2,
            gd_iterations: 12,
            ..DisConfig::medium()
        }
    }

    /// Half resolution.
    pub fn fast() -> Self {
        DisConfig {
            finest_scale: 1,
            gd_iterations: 12,
            ..DisConfig::medium()
        }
    }

    /// Full resolution. The variational refinement is off: on generated driving frames it
    /// raised the EPE (model/flow/README.md).
    pub fn medium() -> Self {
        DisConfig {
            finest_scale: 0,
            coarsest_scale: None,
            patch_size: 8,
            patch_stride: 4,
            gd_iterations: 16,
            propagation_passes: 8,
            refine: RefineConfig {
                fixed_point_iterations: 0,
                ..RefineConfig::default()
            },
        }
    }

    /// [`DisConfig::medium`] with the variational refinement on (5 fixed-point iterations of
    /// 5 SOR sweeps).
    pub fn refined() -> Self {
        DisConfig {
            refine: RefineConfig::default(),
            ..DisConfig::medium()
        }
    }
}

/// The flow estimator (its settings; it keeps no state between calls).
#[derive(Debug, Clone)]
pub struct DisFlow {
    config: DisConfig,
}

impl DisFlow {
    pub fn new(config: DisConfig) -> Self {
        DisFlow { config }
    }

    pub fn config(&self) -> &DisConfig {
        &self.config
    }

    /// Flow of `cur` from `prev` (see the crate docs for the convention); `init`, in the same
    /// convention and size, is tried as a guess in every patch of every level.
    pub fn compute(&self, prev: &Gray, cur: &Gray, init: Option<&Flow>) -> Result<Flow, FlowError> {
        check_inputs(prev, cur, init)?;
        let cfg = &self.config;
        let (w, h) = (cur.width, cur.height);
        let coarsest = cfg
            .coarsest_scale
            .unwrap_or_else(|| auto_coarsest(w, h, cfg.patch_size))
            .max(cfg.finest_scale);
        // DIS's own direction: for each pixel p of `cur`, the displacement d with
        // prev(p + d) = cur(p); the dataset's flow is -d.
        let pyr_cur = image::pyramid(cur, coarsest);
        let pyr_prev = image::pyramid(prev, coarsest);
        let init_d = init.map(image::Field::from_flow_negated);
        let mut d: Option<image::Field> = None;
        for level in (cfg.finest_scale..=coarsest).rev() {
            let (i0, i1) = (&pyr_cur[level], &pyr_prev[level]);
            let prior = match d.take() {
                Some(coarser) => coarser.upsample_to(i0.width, i0.height),
                None => image::Field::zeros(i0.width, i0.height),
            };
            let guess = init_d.as_ref().map(|f| f.resample_to(i0.width, i0.height));
            let (gx, gy) = i0.gradients();
            let i1_padded = patch::Padded::new(i1, cfg.patch_size + 16);
            let patches = patch::inverse_search(
                &patch::Images {
                    i0,
                    i1: &i1_padded,
                    gx: &gx,
                    gy: &gy,
                },
                &prior,
                guess.as_ref(),
                cfg,
            );
            let mut dense = patch::densify(i0, &i1_padded, &patches);
            variational::refine(i0, i1, &mut dense, &cfg.refine);
            d = Some(dense);
        }
        let d = d.expect("at least one level").upsample_to(w, h);
        Ok(d.into_flow_negated())
    }
}

/// The coarsest level at which the image is still about 4 patches across (OpenCV's rule).
fn auto_coarsest(w: usize, h: usize, patch: usize) -> usize {
    let ratio = w.max(h) as f64 / (4.0 * patch as f64);
    if ratio <= 1.0 {
        return 0;
    }
    let mut level = (ratio.log2() + 0.5).floor() as usize;
    // Keep the coarsest level at least one patch in each direction.
    while level > 0 && (w >> level < patch || h >> level < patch) {
        level -= 1;
    }
    level
}

fn check_inputs(prev: &Gray, cur: &Gray, init: Option<&Flow>) -> Result<(), FlowError> {
    for (what, g) in [("previous frame", prev), ("current frame", cur)] {
        if g.width == 0 || g.height == 0 {
            return Err(FlowError::Empty {
                what,
                width: g.width,
                height: g.height,
            });
        }
    }
    if (prev.width, prev.height) != (cur.width, cur.height) {
        return Err(FlowError::SizeMismatch {
            prev_width: prev.width,
            prev_height: prev.height,
            cur_width: cur.width,
            cur_height: cur.height,
        });
    }
    if let Some(f) = init {
        if (f.width, f.height) != (cur.width, cur.height) {
            return Err(FlowError::InitSize {
                width: cur.width,
                height: cur.height,
                found_width: f.width,
                found_height: f.height,
            });
        }
        if f.data.len() != 2 * f.width * f.height {
            return Err(FlowError::DataLength {
                what: "initial flow",
                width: f.width,
                height: f.height,
                expected: 2 * f.width * f.height,
                found: f.data.len(),
            });
        }
    }
    Ok(())
}
