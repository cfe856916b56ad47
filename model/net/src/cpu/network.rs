//! The network's walk over the [`Plan`], one frame at a time, for inference and training alike:
//! encoder -> ConvLSTM -> depth (and, folded, segmentation) decoder; filtered features + flow
//! -> motion encoder -> camera encoder -> ego LSTM -> pose head. [`frame_backward`] walks the
//! same ops in reverse, through time by the carried gradients. Training-mode BatchNorm couples
//! the frames of a clip, so the training segmentation decoder runs over the whole clip
//! ([`seg_train_forward`], [`seg_train_backward`]).

use std::sync::Arc;

use super::kernels::maps::{
    adaptive_avg_pool, relu_backward, resize_bilinear, resize_bilinear_backward,
};
use super::kernels::{exp_clamped_in_place, Act};
use super::ops::{
    add, batch_norm_backward, batch_norm_relu_train, conv_lstm_backward, conv_lstm_forward,
    upsample, Buf, Carry, Grads, Tape, Weights,
};
use super::plan::{BnP, ConvBlock, Plan, StageP, UpP};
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

/// What the segmentation decoder does in a frame's forward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Seg {
    Skip,
    /// Per frame (BatchNorm folded: inference).
    Run,
    /// Later, over the clip (training): the frame hands out the upsampled features.
    Defer,
}

/// One frame's outputs.
pub(crate) struct FrameOut {
    pub logits: Vec<f32>,
    pub up0: Option<Buf>,
    pub depth_pre: Vec<f32>,
    pub depth: Vec<f32>,
    pub pose: [f32; 6],
}

/// The log-depth clamp of the depth head.
pub(crate) fn depth_clamp() -> (f32, f32) {
    (MIN_DEPTH_M.ln(), MAX_DEPTH_M.ln())
}

/// Resolution `[h, w]` scaled by `2^shift` (negative: halved).
fn scaled([h, w]: [usize; 2], shift: i32) -> [usize; 2] {
    if shift >= 0 {
        [h << shift, w << shift]
    } else {
        [h >> -shift, w >> -shift]
    }
}

/// One frame forward: `frame` `[3,H,W]`, `flow` `[2,H,W]`; the caller has checked sizes.
#[allow(clippy::too_many_arguments)]
pub(crate) fn frame_forward(
    plan: &Plan,
    wt: Weights,
    state: &mut CpuState,
    frame: &[f32],
    flow: &[f32],
    size: [usize; 2],
    (seg, depth): (Seg, bool),
    tape: &mut Tape,
) -> FrameOut {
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
    let bilinear = |s: &[StageP]| s.first().is_some_and(|s| matches!(s.up, UpP::Bilinear));
    let shared = seg != Seg::Skip && depth && bilinear(&plan.seg) && bilinear(&plan.depth);
    let up0 = shared.then(|| Arc::new(resize_bilinear(&filtered, plan.hidden, hw, scaled(hw, 1))));
    let (mut depth_pre, mut depth_m) = (Vec::new(), Vec::new());
    if depth {
        let d = decode(
            plan,
            &plan.depth,
            &plan.depth_head,
            wt,
            &filtered,
            up0.clone(),
            hw,
            tape,
        );
        let (lo, hi) = depth_clamp();
        depth_m = d.to_vec();
        exp_clamped_in_place(&mut depth_m, lo, hi);
        depth_pre = Arc::unwrap_or_clone(d);
    }
    let logits = match seg {
        Seg::Run => Arc::unwrap_or_clone(decode(
            plan,
            &plan.seg,
            &plan.classifier,
            wt,
            &filtered,
            up0.clone(),
            hw,
            tape,
        )),
        _ => Vec::new(),
    };
    let pose = motion_and_pose(plan, wt, state, &filtered, flow, size, tape);
    let up0 = if seg == Seg::Defer { up0 } else { None };
    FrameOut {
        logits,
        up0,
        depth_pre,
        depth: depth_m,
        pose,
    }
}

/// A decoder: its stages on the filtered features `x` (`hw`), the first one's upsampling given
/// when shared, then its head (no activation).
#[allow(clippy::too_many_arguments)]
fn decode(
    plan: &Plan,
    stages: &[StageP],
    head: &ConvBlock,
    wt: Weights,
    x: &Buf,
    up0: Option<Buf>,
    hw: [usize; 2],
    tape: &mut Tape,
) -> Buf {
    let (mut y, mut c, mut hw, mut up0) = (x.clone(), plan.hidden, hw, up0);
    for stage in stages {
        let u = up0
            .take()
            .unwrap_or_else(|| Arc::new(upsample(&stage.up, wt.vals, &y, c, hw)));
        hw = scaled(hw, 1);
        y = stage.block.forward(wt, &[&u], hw, tape);
        c = stage.block.conv.cout;
    }
    head.forward(wt, &[&y], hw, tape)
}

/// Backward of [`decode`] (bilinear, first upsampling shared): from the head's output gradient
/// to the gradient of the shared upsampled features.
fn decode_backward(
    stages: &[StageP],
    head: &ConvBlock,
    wt: Weights,
    g: Vec<f32>,
    hw: [usize; 2],
    tape: &mut Tape,
    grads: &mut Grads,
) -> Vec<f32> {
    let n = stages.len() as i32;
    let mut g = head
        .backward(wt, g, scaled(hw, n), 1, tape, grads)
        .expect("a decoder head's input gradient");
    for (s, stage) in stages.iter().enumerate().rev() {
        let at = scaled(hw, s as i32 + 1);
        g = stage
            .block
            .backward(wt, g, at, 1, tape, grads)
            .expect("a decoder stage's input gradient");
        if s > 0 {
            g = resize_bilinear_backward(&g, stage.block.conv.cin, scaled(at, -1), at);
        }
    }
    g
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

/// The gradients of one frame's outputs, and of its upsampled features from the clip's
/// segmentation decoder.
pub(crate) struct FrameGrads {
    pub depth_pre: Vec<f32>,
    pub pose: [f32; 6],
    pub up0: Vec<f32>,
}

/// The gradients the recurrences carry from a frame to the one before.
#[derive(Debug, Default)]
pub(crate) struct Carries {
    pub conv: Carry,
    pub lstm: Carry,
}

/// Backward of [`frame_forward`] (training: bilinear decoders, segmentation deferred) from the
/// frame's tape, adding into `grads`; frames go last to first.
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
    let mut g_up0 = decode_backward(
        &plan.depth,
        &plan.depth_head,
        wt,
        g.depth_pre,
        hw,
        tape,
        grads,
    );
    add(&mut g_up0, &g.up0);
    add(
        &mut g_filtered,
        &resize_bilinear_backward(&g_up0, plan.hidden, hw, scaled(hw, 1)),
    );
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

/// Each training BatchNorm with its batch mean and variance (for its running statistics).
pub(crate) type BnStats = Vec<(BnP, Vec<f32>, Vec<f32>)>;

/// What the clip's segmentation decoder keeps: a tape per frame, and per stage the normalised
/// conv outputs (per frame) and the batch variance.
pub(crate) struct SegRecord {
    tapes: Vec<Tape>,
    xhat: Vec<Vec<Vec<f32>>>,
    var: Vec<Vec<f32>>,
}

/// The segmentation decoder over the clip from each frame's upsampled features `up0`
/// (`hw` is the features' size): the logits per frame, the record, and each BatchNorm's batch
/// mean and variance (for its running statistics).
pub(crate) fn seg_train_forward(
    plan: &Plan,
    wt: Weights,
    up0: Vec<Buf>,
    hw: [usize; 2],
) -> (Vec<Vec<f32>>, SegRecord, BnStats) {
    let mut rec = SegRecord {
        tapes: up0.iter().map(|_| Tape::new(true)).collect(),
        xhat: Vec::new(),
        var: Vec::new(),
    };
    let (mut x, mut c, mut at, mut stats) = (up0, plan.hidden, scaled(hw, 1), Vec::new());
    for (s, stage) in plan.seg.iter().enumerate() {
        if s > 0 {
            x = x
                .iter()
                .map(|y| Arc::new(resize_bilinear(y, c, scaled(at, -1), at)))
                .collect();
        }
        let conv = &stage.block.conv;
        rec.tapes
            .iter_mut()
            .zip(&x)
            .for_each(|(tape, x)| tape.keep(x));
        let mut z: Vec<Vec<f32>> = x
            .iter()
            .map(|x| conv.forward(wt, &[x.as_slice()], at, Act::Identity))
            .collect();
        let bn = conv.norm.expect("a segmentation stage has its BatchNorm");
        let (xhat, mean, var) = batch_norm_relu_train(&mut z, &bn, wt.vals);
        x = z.into_iter().map(Arc::new).collect();
        rec.tapes
            .iter_mut()
            .zip(&x)
            .for_each(|(tape, out)| tape.keep(out));
        rec.xhat.push(xhat);
        rec.var.push(var.clone());
        stats.push((bn, mean, var));
        c = conv.cout;
        if s + 1 < plan.seg.len() {
            at = scaled(at, 1);
        }
    }
    let logits = x
        .iter()
        .zip(&mut rec.tapes)
        .map(|(y, tape)| Arc::unwrap_or_clone(plan.classifier.forward(wt, &[y], at, tape)))
        .collect();
    (logits, rec, stats)
}

/// Backward of [`seg_train_forward`]: from the logits' gradients to the gradient of each
/// frame's upsampled features.
pub(crate) fn seg_train_backward(
    plan: &Plan,
    wt: Weights,
    g_logits: Vec<Vec<f32>>,
    mut rec: SegRecord,
    hw: [usize; 2],
    grads: &mut Grads,
) -> Vec<Vec<f32>> {
    let n = plan.seg.len() as i32;
    let full = scaled(hw, n);
    let classifier =
        |(g, tape): (Vec<f32>, &mut Tape)| plan.classifier.backward(wt, g, full, 1, tape, grads);
    let mut g: Vec<Vec<f32>> = g_logits
        .into_iter()
        .zip(&mut rec.tapes)
        .map(classifier)
        .map(|g| g.expect("the classifier's input gradient"))
        .collect();
    for (s, stage) in plan.seg.iter().enumerate().rev() {
        let at = scaled(hw, s as i32 + 1);
        let conv = &stage.block.conv;
        for (g, tape) in g.iter_mut().zip(&mut rec.tapes) {
            relu_backward(g, &tape.take());
        }
        let bn = conv.norm.expect("a segmentation stage has its BatchNorm");
        batch_norm_backward(&mut g, &rec.xhat[s], &rec.var[s], &bn, wt.vals, grads);
        g = g
            .iter()
            .zip(&mut rec.tapes)
            .map(|(g, tape)| {
                let x = tape.take();
                let dx = conv
                    .backward(wt, &[x.as_slice()], at, g, grads)
                    .expect("a segmentation stage's input gradient");
                if s > 0 {
                    resize_bilinear_backward(&dx, conv.cin, scaled(at, -1), at)
                } else {
                    dx
                }
            })
            .collect();
    }
    g
}
