//! The segmentation and depth decoders over a clip's filtered features, forward and backward,
//! for inference (one frame, BatchNorm folded into its conv) and training (every frame of the
//! clip: a training-mode BatchNorm takes its statistics over all of them, which couples the
//! frames). The decoders read the recurrent state but never feed it, so they run after the
//! clip's frames, outside the recurrence.

use std::sync::Arc;

use super::kernels::maps::{relu_backward, resize_bilinear_backward};
use super::kernels::Act;
use super::ops::{batch_norm_backward, batch_norm_relu_train, upsample, Buf, Grads, Tape, Weights};
use super::plan::{BnP, ConvBlock, Plan, StageP};

/// Each training BatchNorm with its batch mean and variance (for its running statistics).
pub(crate) type BnStats = Vec<(BnP, Vec<f32>, Vec<f32>)>;

/// A decoder: its stages and its head.
#[derive(Clone, Copy)]
pub(crate) struct Decoder<'a> {
    pub stages: &'a [StageP],
    pub head: &'a ConvBlock,
}

impl Plan {
    /// The segmentation decoder (its head gives the logits).
    pub(crate) fn seg_decoder(&self) -> Decoder<'_> {
        Decoder {
            stages: &self.seg,
            head: &self.classifier,
        }
    }

    /// The depth decoder (its head gives the log-depth before the clamp).
    pub(crate) fn depth_decoder(&self) -> Decoder<'_> {
        Decoder {
            stages: &self.depth,
            head: &self.depth_head,
        }
    }
}

/// What a decoder's training forward keeps for its backward: a tape per frame and, per
/// BatchNorm stage, the normalised conv outputs (per frame) and the batch variance.
pub(crate) struct DecoderRecord {
    tapes: Vec<Tape>,
    xhat: Vec<Vec<Vec<f32>>>,
    var: Vec<Vec<f32>>,
}

impl Decoder<'_> {
    /// The decoder on each frame's filtered features `xs` (`hw` each, `channels` planes): per
    /// stage x2 upsampling and the conv block, then the head (no activation). With `training`,
    /// a stage's BatchNorm normalises over the clip by its batch statistics (returned, for the
    /// running ones) and the record keeps what the backward needs; without, the BatchNorm is
    /// the one folded into the conv.
    pub fn forward(
        &self,
        wt: Weights,
        xs: &[Buf],
        channels: usize,
        hw: [usize; 2],
        training: bool,
    ) -> (Vec<Vec<f32>>, DecoderRecord, BnStats) {
        let mut rec = DecoderRecord {
            tapes: xs.iter().map(|_| Tape::new(training)).collect(),
            xhat: Vec::new(),
            var: Vec::new(),
        };
        let (mut x, mut c, mut at, mut stats) = (xs.to_vec(), channels, hw, Vec::new());
        for stage in self.stages {
            let up = |y: &Buf| Arc::new(upsample(&stage.up, wt.vals, y, c, at));
            let u: Vec<Buf> = x.iter().map(up).collect();
            at = [2 * at[0], 2 * at[1]];
            x = match stage.block.conv.norm.filter(|_| training) {
                None => u
                    .iter()
                    .zip(&mut rec.tapes)
                    .map(|(u, tape)| stage.block.forward(wt, &[u], at, tape))
                    .collect(),
                Some(bn) => {
                    let (y, mean) = rec.batch_norm_stage(stage, &bn, wt, &u, at);
                    stats.push((bn, mean, rec.var.last().expect("just kept").clone()));
                    y
                }
            };
            c = stage.block.conv.cout;
        }
        let head = |(y, tape): (&Buf, &mut Tape)| {
            Arc::unwrap_or_clone(self.head.forward(wt, &[y], at, tape))
        };
        let out = x.iter().zip(&mut rec.tapes).map(head).collect();
        (out, rec, stats)
    }

    /// Backward of [`Decoder::forward`] (training, bilinear upsampling): from the gradients of
    /// the head's outputs to those of the filtered features, adding into `grads`.
    pub fn backward(
        &self,
        wt: Weights,
        g_out: Vec<Vec<f32>>,
        mut rec: DecoderRecord,
        hw: [usize; 2],
        grads: &mut Grads,
    ) -> Vec<Vec<f32>> {
        let n = self.stages.len();
        let full = [hw[0] << n, hw[1] << n];
        let head = |(g, tape): (Vec<f32>, &mut Tape)| {
            let g = self.head.backward(wt, g, full, 1, tape, grads);
            g.expect("a decoder head's input gradient")
        };
        let mut g: Vec<Vec<f32>> = g_out.into_iter().zip(&mut rec.tapes).map(head).collect();
        for (s, stage) in self.stages.iter().enumerate().rev() {
            let (at, below) = (
                [hw[0] << (s + 1), hw[1] << (s + 1)],
                [hw[0] << s, hw[1] << s],
            );
            let conv = &stage.block.conv;
            // In training every stage with a BatchNorm ran it over the clip.
            let bn = conv.norm;
            if let Some(bn) = bn {
                for (g, tape) in g.iter_mut().zip(&mut rec.tapes) {
                    relu_backward(g, &tape.take());
                }
                let (xhat, var) = (rec.xhat.pop(), rec.var.pop());
                let (xhat, var) = (xhat.expect("kept"), var.expect("kept"));
                batch_norm_backward(&mut g, &xhat, &var, &bn, wt.vals, grads);
            }
            let stage_back = |(g, tape): (Vec<f32>, &mut Tape)| {
                let dx = if bn.is_some() {
                    let x = tape.take();
                    conv.backward(wt, &[x.as_slice()], at, &g, grads)
                } else {
                    stage.block.backward(wt, g, at, 1, tape, grads)
                };
                let dx = dx.expect("a decoder stage's input gradient");
                resize_bilinear_backward(&dx, conv.cin, below, at)
            };
            g = g.into_iter().zip(&mut rec.tapes).map(stage_back).collect();
        }
        g
    }
}

impl DecoderRecord {
    /// A stage in training mode: the conv on each frame's upsampled features `u`, the
    /// BatchNorm over the clip, ReLU; keeps the inputs, outputs, `xhat` and the variance.
    /// Returns the outputs and the batch mean.
    fn batch_norm_stage(
        &mut self,
        stage: &StageP,
        bn: &BnP,
        wt: Weights,
        u: &[Buf],
        at: [usize; 2],
    ) -> (Vec<Buf>, Vec<f32>) {
        let conv = &stage.block.conv;
        self.tapes.iter_mut().zip(u).for_each(|(t, u)| t.keep(u));
        let mut z: Vec<Vec<f32>> = u
            .iter()
            .map(|u| conv.forward(wt, &[u.as_slice()], at, Act::Identity))
            .collect();
        let (xhat, mean, var) = batch_norm_relu_train(&mut z, bn, wt.vals);
        let y: Vec<Buf> = z.into_iter().map(Arc::new).collect();
        self.tapes.iter_mut().zip(&y).for_each(|(t, y)| t.keep(y));
        self.xhat.push(xhat);
        self.var.push(var);
        (y, mean)
    }
}
