//! The CPU engine's streaming step: [`CpuEngine`] runs the [`Plan`] of a trained
//! [`SceneFilter`] frame by frame without recording (BatchNorm folded into its conv, in
//! inference mode), batch 1, on plain row-major slices: a frame `[3,H,W]` in [0,1] and the
//! flow `[2,H,W]` (pixels). A test proves it gives the outputs of [`SceneFilter::step`] to
//! float tolerance; the node streams on it.

use rayon::prelude::*;

use super::decoders::Decoder;
use super::network::{depth_metres, frame_forward, CpuState};
use super::ops::{Tape, Weights};
use super::params::ParamStore;
use super::plan::{Plan, Prepared};
use crate::error::{ModelError, Result};
use crate::scene_filter::{PlainStepOutput, SceneFilter};

/// The network with its weights laid out for the CPU kernels.
#[derive(Clone, Debug)]
pub struct CpuEngine {
    plan: Plan,
    vals: Vec<Vec<f32>>,
    convs: Vec<Prepared>,
}

/// Outputs of one step (batch 1).
#[derive(Clone, Debug)]
pub struct CpuOutput {
    /// Height of the maps.
    pub height: usize,
    /// Width of the maps.
    pub width: usize,
    /// Number of classes.
    pub classes: usize,
    /// Segmentation logits `[C,H,W]`.
    pub logits: Vec<f32>,
    /// Arg-max class per pixel `[H,W]`.
    pub class_ids: Vec<u8>,
    /// Depth in metres `[H,W]`.
    pub depth_m: Vec<f32>,
    /// Relative pose to the previous frame (zeros on a stream's first frame).
    pub pose: [f32; 6],
}

impl CpuOutput {
    /// As the burn path's plain output (batch 1).
    pub fn to_plain(&self) -> PlainStepOutput {
        PlainStepOutput {
            batch: 1,
            height: self.height,
            width: self.width,
            class_ids: self.class_ids.clone(),
            depth_m: self.depth_m.clone(),
            pose: vec![self.pose],
        }
    }
}

/// Arg-max class per pixel of `logits` `[classes, hw]` (the first maximum, as burn's argmax),
/// saturating at 255.
pub(crate) fn argmax_classes(logits: &[f32], classes: usize) -> Vec<u8> {
    let hw = logits.len() / classes.max(1);
    let mut ids = vec![0u8; hw];
    ids.par_chunks_mut(4096).enumerate().for_each(|(ci, ids)| {
        for (j, id) in ids.iter_mut().enumerate() {
            let p = ci * 4096 + j;
            let (mut best, mut best_v) = (0usize, logits[p]);
            for k in 1..classes {
                if logits[k * hw + p] > best_v {
                    (best, best_v) = (k, logits[k * hw + p]);
                }
            }
            *id = best.min(255) as u8;
        }
    });
    ids
}

/// Checks that `h x w` is a positive multiple of `k` (the network's downsampling).
pub(crate) fn check_size(
    name: &'static str,
    dims: Vec<usize>,
    [h, w]: [usize; 2],
    k: usize,
) -> Result<()> {
    if h == 0 || w == 0 || !h.is_multiple_of(k) || !w.is_multiple_of(k) || dims.contains(&0) {
        return Err(ModelError::Shape {
            name,
            expected: format!("H and W positive multiples of {k}"),
            actual: dims,
        });
    }
    Ok(())
}

/// Checks that `data` holds `needed` values of `shape`.
pub(crate) fn check_len(name: &'static str, len: usize, shape: Vec<usize>) -> Result<()> {
    let needed = shape.iter().product();
    if len != needed {
        return Err(ModelError::DataLength {
            name,
            len,
            shape,
            needed,
        });
    }
    Ok(())
}

impl CpuEngine {
    /// Takes the weights of `model` (BatchNorm in inference mode: running statistics); `Err`
    /// for a network the engine does not implement (see [`Plan::new`]).
    pub fn new(model: &SceneFilter) -> Result<Self> {
        let store = ParamStore::from_model(model);
        let plan = Plan::new(model, &store)?;
        let convs = plan.prepare(&store.values, false);
        Ok(Self {
            plan,
            vals: store.values,
            convs,
        })
    }

    /// [`CpuEngine::new`] for the networks [`crate::SceneFilterConfig`] builds (all of them).
    ///
    /// # Panics
    /// On a network the engine does not implement (an ego LSTM built by hand with a coupled
    /// forget gate or cell clipping).
    pub fn from_model(model: &SceneFilter) -> Self {
        Self::new(model).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Number of segmentation classes.
    pub fn num_classes(&self) -> usize {
        self.plan.classifier.conv.cout
    }

    /// The same network with Winograd 3x3 convs on (the default) or off (im2col only), for
    /// side-by-side measurements.
    pub fn with_winograd(mut self, on: bool) -> Self {
        self.convs.iter_mut().for_each(|c| c.fwd.set_winograd(on));
        self
    }

    /// One streaming step on `frame` `[3,H,W]` (values in [0,1]) and `flow` `[2,H,W]` (pixels,
    /// from the previous frame; zero on a stream's first frame), row-major. On error the state
    /// is left as it was.
    pub fn step(
        &self,
        state: &mut CpuState,
        frame: &[f32],
        flow: &[f32],
        height: usize,
        width: usize,
    ) -> Result<CpuOutput> {
        self.step_decoding(state, frame, flow, height, width, true, true)
    }

    /// [`CpuEngine::step`] that runs the segmentation and depth decoders only where asked (the
    /// recurrent state and the pose never depend on them); a skipped output comes back empty
    /// (`logits` and `class_ids`, or `depth_m`).
    #[allow(clippy::too_many_arguments)]
    pub fn step_decoding(
        &self,
        state: &mut CpuState,
        frame: &[f32],
        flow: &[f32],
        height: usize,
        width: usize,
        segmentation: bool,
        depth: bool,
    ) -> Result<CpuOutput> {
        let k = self.plan.downsampling;
        check_size("frame", vec![3, height, width], [height, width], k)?;
        check_len("frame", frame.len(), vec![3, height, width])?;
        check_len("flow", flow.len(), vec![2, height, width])?;
        let dims = [height / k, width / k];
        if state.conv.is_some() && state.dims != dims {
            return Err(ModelError::State(format!(
                "ConvLSTM state is {:?} but this frame needs {dims:?} (reset the state)",
                state.dims
            )));
        }
        let wt = Weights {
            vals: &self.vals,
            convs: &self.convs,
        };
        let (filtered, pose) = frame_forward(
            &self.plan,
            wt,
            state,
            frame,
            flow,
            [height, width],
            &mut Tape::new(false),
        );
        let decode = |d: Decoder| {
            let frames = std::slice::from_ref(&filtered);
            let (mut out, _, _) = d.forward(wt, frames, self.plan.hidden, state.dims, false);
            out.pop().expect("one frame in, one out")
        };
        let logits = if segmentation {
            decode(self.plan.seg_decoder())
        } else {
            Vec::new()
        };
        let depth_m = if depth {
            depth_metres(decode(self.plan.depth_decoder()))
        } else {
            Vec::new()
        };
        let classes = self.num_classes();
        let class_ids = if segmentation {
            argmax_classes(&logits, classes)
        } else {
            Vec::new()
        };
        Ok(CpuOutput {
            height,
            width,
            classes,
            logits,
            class_ids,
            depth_m,
            pose,
        })
    }
}
