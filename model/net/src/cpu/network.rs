//! The network's walk over the [`Plan`], one frame at a time, for inference and training alike:
//! encoder -> ConvLSTM (the filtered features, which the decoders of [`super::decoders`]
//! read); filtered features + flow -> motion encoder -> camera encoder -> ego LSTM -> pose
//! head. [`frame_backward`] walks the same ops in reverse, through time by the carried
//! gradients.

use std::sync::Arc;

use super::kernels::exp_clamped_in_place;
use super::kernels::maps::{adaptive_avg_pool, relu_backward, resize_bilinear};
use super::ops::{add, conv_lstm_backward, conv_lstm_forward, Buf, Carry, Grads, Tape, Weights};
use super::plan::Plan;
use crate::depth_decoder::{MAX_DEPTH_M, MIN_DEPTH_M};

/// Streaming state of the CPU engine (one stream, batch 1).
#[derive(Clone, Debug, Default)]
pub struct CpuState {
    pub(crate) conv: Option<(Buf, Buf)>,
    pub(crate) dims: [usize; 2],
    pub(crate) lstm: Option<(Buf, Buf)>,
    pub(crate) frames_seen: u64,
}

impl CpuState {
    /// An empty state (the next frame starts a stream).
    pub fn new() -> Self {
        Self::default()
    }

    /// Forget everything.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Frames stepped since creation or reset.
    pub fn frames_seen(&self) -> u64 {
        self.frames_seen
    }
}

/// The log-depth clamp of the depth head.
pub(crate) fn depth_clamp() -> (f32, f32) {
    (MIN_DEPTH_M.ln(), MAX_DEPTH_M.ln())
}

/// Depth in metres from the depth head's output: `exp(clamp(x))` by the clamp above.
pub(crate) fn depth_metres(mut pre: Vec<f32>) -> Vec<f32> {
    let (lo, hi) = depth_clamp();
    exp_clamped_in_place(&mut pre, lo, hi);
    pre
}

/// Resolution `[h, w]` scaled by `2^shift` (negative: halved).
fn scaled([h, w]: [usize; 2], shift: i32) -> [usize; 2] {
    if shift >= 0 {
        [h << shift, w << shift]
    } else {
        [h >> -shift, w >> -shift]
    }
}

/// One frame forward up to the decoders: `frame` `[3,H,W]`, `flow` `[2,H,W]` (the caller has
/// checked sizes) through the encoder and the ConvLSTM (the filtered features, returned, at
/// `state.dims`), and on to the pose.
pub(crate) fn frame_forward(
    plan: &Plan,
    wt: Weights,
    state: &mut CpuState,
    frame: &[f32],
    flow: &[f32],
    size: [usize; 2],
    tape: &mut Tape,
) -> (Buf, [f32; 6]) {
    let mut x = Arc::new(frame.to_vec());
    for (l, block) in plan.encoder.iter().enumerate() {
        x = block.forward(wt, &[&x], scaled(size, -(l as i32)), tape);
    }
    let hw = scaled(size, -(plan.encoder.len() as i32));
    let filtered = if plan.pretrain {
        x
    } else {
        conv_lstm_forward(&plan.gates, wt, &x, &mut state.conv, hw, tape)
    };
    state.dims = hw;
    let pose = motion_and_pose(plan, wt, state, &filtered, flow, size, tape);
    (filtered, pose)
}

/// The flow `[2,H,W]` resized to the features and rescaled to feature pixels.
fn resize_flow(flow: &[f32], size: [usize; 2], hw: [usize; 2]) -> Vec<f32> {
    if size == hw {
        return flow.to_vec();
    }
    let mut small = resize_bilinear(flow, 2, size, hw);
    let n = hw[0] * hw[1];
    let (su, sv) = (hw[1] as f32 / size[1] as f32, hw[0] as f32 / size[0] as f32);
    small[..n].iter_mut().for_each(|v| *v *= su);
    small[n..].iter_mut().for_each(|v| *v *= sv);
    small
}

/// Motion encoder, camera encoder, ego LSTM (zero state in pretrain mode) and the pose head;
/// a stream's first frame gets the zero pose.
fn motion_and_pose(
    plan: &Plan,
    wt: Weights,
    state: &mut CpuState,
    filtered: &Buf,
    flow: &[f32],
    size: [usize; 2],
    tape: &mut Tape,
) -> [f32; 6] {
    let hw = state.dims;
    let flow_small = Arc::new(resize_flow(flow, size, hw));
    let mut m = plan.motion.forward(wt, &[filtered, &flow_small], hw, tape);
    let mut at = hw;
    for block in &plan.camera {
        m = block.forward(wt, &[&m], at, tape);
        at = scaled(at, -(block.pool as i32));
    }
    let cc = plan.camera.last().expect("a camera conv").conv.cout;
    let camera = Arc::new(adaptive_avg_pool(&m, cc, at, plan.pooled, false));
    if plan.pretrain {
        state.lstm = None;
    }
    let mut x = plan.lstm.forward(wt.vals, &camera, &mut state.lstm, tape);
    for dense in &plan.head {
        tape.keep(&x);
        x = Arc::new(dense.forward(wt.vals, &x));
    }
    let first = state.frames_seen == 0;
    tape.keep_arg(vec![first as u8]);
    state.frames_seen += 1;
    if first {
        [0.0; 6]
    } else {
        std::array::from_fn(|k| x[k])
    }
}

/// The gradients of one frame's outputs: of its pose, and of its filtered features from the
/// decoders.
pub(crate) struct FrameGrads {
    pub pose: [f32; 6],
    pub filtered: Vec<f32>,
}

/// The gradients the recurrences carry from a frame to the one before.
#[derive(Debug, Default)]
pub(crate) struct Carries {
    pub conv: Carry,
    pub lstm: Carry,
}

/// Backward of [`frame_forward`] from the frame's tape, adding into `grads`; frames go last to
/// first.
pub(crate) fn frame_backward(
    plan: &Plan,
    wt: Weights,
    g: FrameGrads,
    size: [usize; 2],
    carry: &mut Carries,
    tape: &mut Tape,
    grads: &mut Grads,
) {
    let hw = scaled(size, -(plan.encoder.len() as i32));
    let first = tape.take_arg()[0] == 1;
    let mut gx = if first { vec![0.0; 6] } else { g.pose.to_vec() };
    for (i, dense) in plan.head.iter().enumerate().rev() {
        let x = tape.take();
        gx = dense.backward(wt.vals, &x, &gx, grads);
        if i > 0 && plan.head[i - 1].relu {
            relu_backward(&mut gx, &x);
        }
    }
    if plan.pretrain {
        carry.lstm = Carry::default();
    }
    let g_cam = plan
        .lstm
        .backward(wt.vals, &gx, &mut carry.lstm, tape, grads);
    let last = plan.camera.len() - 1;
    let cc = plan.camera[last].conv.cout;
    let mut gm = adaptive_avg_pool(&g_cam, cc, scaled(hw, -(last as i32)), plan.pooled, true);
    for (i, block) in plan.camera.iter().enumerate().rev() {
        gm = block
            .backward(wt, gm, scaled(hw, -(i as i32)), 1, tape, grads)
            .expect("a camera conv's input gradient");
    }
    let mut g_filtered = plan
        .motion
        .backward(wt, gm, hw, 2, tape, grads)
        .expect("the motion conv's input gradient");
    add(&mut g_filtered, &g.filtered);
    let mut g = if plan.pretrain {
        g_filtered
    } else {
        conv_lstm_backward(
            &plan.gates,
            wt,
            &g_filtered,
            &mut carry.conv,
            hw,
            tape,
            grads,
        )
    };
    for (l, block) in plan.encoder.iter().enumerate().rev() {
        match block.backward(wt, g, scaled(size, -(l as i32)), 1, tape, grads) {
            Some(dx) => g = dx,
            None => break,
        }
    }
}
