//! The ops of the [`Plan`](super::plan::Plan), each with its forward and its backward side by
//! side: conv blocks (conv, ReLU, max pooling), upsampling, the ConvLSTM and LSTM cells,
//! dense layers and the training-mode BatchNorm over a clip. A forward keeps what its backward
//! needs on a [`Tape`] (nothing when the tape is off, for inference); the backward takes it
//! back in reverse order and adds the parameter gradients into [`Grads`].

use std::sync::Arc;

use super::kernels::maps::{max_pool_2x2, relu_backward, relu_pool_backward, resize_bilinear};
use super::kernels::{lstm_cell, lstm_cell_backward, sgemm, Act};
use super::plan::{BnP, ConvBlock, ConvP, DenseP, LstmP, Prepared, UpP};
use rayon::prelude::*;

/// An activation shared between the op that made it, the ops that read it and the tape.
pub(crate) type Buf = Arc<Vec<f32>>;

/// The gradient of every tensor of the store, by index.
pub(crate) type Grads = Vec<Vec<f32>>;

/// What the forward keeps for the backward: activations and pooling arg-maxes, taken back
/// last in, first out.
#[derive(Debug, Default)]
pub(crate) struct Tape {
    on: bool,
    bufs: Vec<Buf>,
    args: Vec<Vec<u8>>,
}

impl Tape {
    /// A recording tape (`on`), or one that keeps nothing.
    pub fn new(on: bool) -> Self {
        Tape {
            on,
            ..Self::default()
        }
    }

    pub fn keep(&mut self, b: &Buf) {
        if self.on {
            self.bufs.push(b.clone());
        }
    }

    pub fn keep_arg(&mut self, a: Vec<u8>) {
        if self.on {
            self.args.push(a);
        }
    }

    pub fn take(&mut self) -> Buf {
        self.bufs
            .pop()
            .expect("the backward walks the forward's ops in reverse")
    }

    pub fn take_arg(&mut self) -> Vec<u8> {
        self.args
            .pop()
            .expect("the backward walks the forward's ops in reverse")
    }
}

/// The tensors (by store index) and prepared conv kernels (by slot) a pass runs on.
#[derive(Clone, Copy)]
pub(crate) struct Weights<'a> {
    pub vals: &'a [Vec<f32>],
    pub convs: &'a [Prepared],
}

/// `acc += v`.
pub(crate) fn add(acc: &mut [f32], v: &[f32]) {
    acc.par_iter_mut().zip(v).for_each(|(a, b)| *a += b);
}

fn slices<'a>(inputs: &'a [&Buf]) -> Vec<&'a [f32]> {
    inputs.iter().map(|b| b.as_slice()).collect()
}

impl ConvP {
    /// `act(conv(concat(inputs)) + b)` at `h x w`.
    pub fn forward(
        &self,
        wt: Weights,
        inputs: &[&[f32]],
        [h, w]: [usize; 2],
        act: Act,
    ) -> Vec<f32> {
        wt.convs[self.slot].fwd.run(inputs, h, w, act)
    }

    /// Adds the weight and bias gradients for output gradient `g` and returns the gradient of
    /// the first `grad_in` input channels (None when none are asked for).
    pub fn backward(
        &self,
        wt: Weights,
        inputs: &[&[f32]],
        [h, w]: [usize; 2],
        g: &[f32],
        grads: &mut Grads,
    ) -> Option<Vec<f32>> {
        let k = &wt.convs[self.slot];
        let mut dw = std::mem::take(&mut grads[self.w]);
        let mut db = self.b.map(|b| std::mem::take(&mut grads[b]));
        k.fwd
            .weight_grad(inputs, h, w, g, &mut dw, db.as_deref_mut());
        grads[self.w] = dw;
        if let (Some(b), Some(db)) = (self.b, db) {
            grads[b] = db;
        }
        k.grad.as_ref().map(|t| t.run(&[g], h, w, Act::Identity))
    }
}

impl ConvBlock {
    /// The block on `inputs` (concatenated) at conv resolution `hw`.
    pub fn forward(
        &self,
        wt: Weights,
        inputs: &[&Buf],
        [h, w]: [usize; 2],
        tape: &mut Tape,
    ) -> Buf {
        let act = if self.relu { Act::Relu } else { Act::Identity };
        let y = self.conv.forward(wt, &slices(inputs), [h, w], act);
        inputs.iter().for_each(|b| tape.keep(b));
        let out = if self.pool {
            let (p, arg) = max_pool_2x2(&y, self.conv.cout, h, w);
            tape.keep_arg(arg);
            p
        } else {
            y
        };
        let out = Arc::new(out);
        if self.relu {
            tape.keep(&out);
        }
        out
    }

    /// From the gradient of the block's output to its input's (of `parts` inputs).
    pub fn backward(
        &self,
        wt: Weights,
        g: Vec<f32>,
        [h, w]: [usize; 2],
        parts: usize,
        tape: &mut Tape,
        grads: &mut Grads,
    ) -> Option<Vec<f32>> {
        let mut g = g;
        if self.relu {
            let out = tape.take();
            if self.pool {
                g = relu_pool_backward(&g, &out, &tape.take_arg(), self.conv.cout, h, w);
            } else {
                relu_backward(&mut g, &out);
            }
        }
        let mut inputs: Vec<Buf> = (0..parts).map(|_| tape.take()).collect();
        inputs.reverse();
        let inputs: Vec<&[f32]> = inputs.iter().map(|b| b.as_slice()).collect();
        self.conv.backward(wt, &inputs, [h, w], &g, grads)
    }
}

/// x2 upsampling of `x` `[c, h, w]`.
pub(crate) fn upsample(
    up: &UpP,
    vals: &[Vec<f32>],
    x: &[f32],
    c: usize,
    [h, w]: [usize; 2],
) -> Vec<f32> {
    let &UpP::Transposed {
        w: wi,
        b,
        cin,
        cout,
    } = up
    else {
        return resize_bilinear(x, c, [h, w], [2 * h, 2 * w]);
    };
    // A 2x2 stride-2 transposed conv: per kernel tap (dy, dx) one GEMM
    // `tmp[co, p] = sum_ci W[ci, co, dy, dx] x[ci, p]`, scattered to the tap's output pixels.
    let (weight, hw) = (&vals[wi], h * w);
    let mut out = vec![0.0f32; cout * 4 * hw];
    let mut tmp = vec![0.0f32; cout * hw];
    for tap in 0..4 {
        let (dy, dx) = (tap / 2, tap % 2);
        let lhs = (weight[tap..].as_ptr(), (cout * 4) as isize, 4);
        // SAFETY: tmp holds [cout, hw]; weight [cin, cout, 2, 2]; x [cin, hw].
        unsafe {
            sgemm(
                [cout, hw, cin],
                tmp.as_mut_ptr(),
                1,
                hw as isize,
                false,
                lhs,
                (x.as_ptr(), 1, hw as isize),
                true,
            )
        };
        out.par_chunks_mut(4 * hw)
            .enumerate()
            .for_each(|(co, dst)| {
                let bias = b.map_or(0.0, |b| vals[b][co]);
                for y in 0..h {
                    let row = &mut dst[(2 * y + dy) * 2 * w..(2 * y + dy + 1) * 2 * w];
                    for col in 0..w {
                        row[2 * col + dx] = tmp[co * hw + y * w + col] + bias;
                    }
                }
            });
    }
    out
}

/// The gradients an LSTM cell carries back to the previous step: of `h` and of `c`.
#[derive(Debug, Default)]
pub(crate) struct Carry {
    pub dh: Vec<f32>,
    pub dc: Vec<f32>,
}

impl Carry {
    /// `g` plus the carried gradient of `h`, and the carried one of `c` (zeros at first).
    fn take(&mut self, g: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let mut dh = g.to_vec();
        if !self.dh.is_empty() {
            add(&mut dh, &self.dh);
        }
        let dc = std::mem::take(&mut self.dc);
        (
            dh,
            if dc.is_empty() {
                vec![0.0; g.len()]
            } else {
                dc
            },
        )
    }
}

/// The state `(h, c)` of a recurrent cell, or zeros of `n` units.
fn state_or_zeros(state: &mut Option<(Buf, Buf)>, n: usize) -> (Buf, Buf) {
    state.take().unwrap_or_else(|| {
        let z = Arc::new(vec![0.0f32; n]);
        (z.clone(), z)
    })
}

/// The cell on gate pre-activations `a`; keeps the cell's inputs and result on the tape.
fn cell_forward(
    mut a: Vec<f32>,
    hp: &Buf,
    cp: &Buf,
    state: &mut Option<(Buf, Buf)>,
    tape: &mut Tape,
) -> Buf {
    let n = cp.len();
    let (mut c, mut h) = (vec![0.0f32; n], vec![0.0f32; n]);
    lstm_cell(&mut a, cp, &mut c, &mut h);
    let (h, c) = (Arc::new(h), Arc::new(c));
    for b in [hp, cp, &Arc::new(a), &c] {
        tape.keep(b);
    }
    *state = Some((h.clone(), c));
    h
}

/// Backward of [`cell_forward`]: the gradient of the gate pre-activations and the previous `h`.
fn cell_backward(g: &[f32], carry: &mut Carry, tape: &mut Tape) -> (Vec<f32>, Buf) {
    let (c, a, cp, hp) = (tape.take(), tape.take(), tape.take(), tape.take());
    let (dh, mut dc) = carry.take(g);
    let da = lstm_cell_backward(&a, &c, &cp, &dh, &mut dc);
    carry.dc = dc;
    (da, hp)
}

/// The ConvLSTM: gates `conv(concat(x, h))` split i, f, g, o, then the LSTM cell per pixel.
pub(crate) fn conv_lstm_forward(
    gates: &ConvP,
    wt: Weights,
    x: &Buf,
    state: &mut Option<(Buf, Buf)>,
    hw: [usize; 2],
    tape: &mut Tape,
) -> Buf {
    let (hp, cp) = state_or_zeros(state, gates.cout / 4 * hw[0] * hw[1]);
    let a = gates.forward(wt, &[x.as_slice(), hp.as_slice()], hw, Act::Identity);
    tape.keep(x);
    cell_forward(a, &hp, &cp, state, tape)
}

/// Backward of [`conv_lstm_forward`]: the gradient of `x`; `carry` goes one step back.
pub(crate) fn conv_lstm_backward(
    gates: &ConvP,
    wt: Weights,
    g: &[f32],
    carry: &mut Carry,
    hw: [usize; 2],
    tape: &mut Tape,
    grads: &mut Grads,
) -> Vec<f32> {
    let (da, hp) = cell_backward(g, carry, tape);
    let x = tape.take();
    let mut dx = gates
        .backward(wt, &[x.as_slice(), hp.as_slice()], hw, &da, grads)
        .expect("the ConvLSTM's input gradient");
    carry.dh = dx.split_off(x.len());
    dx
}

impl DenseP {
    /// `y = x W + b` (then ReLU if the layer has it) for one row.
    pub fn forward(&self, vals: &[Vec<f32>], x: &[f32]) -> Vec<f32> {
        let mut y = self
            .b
            .map_or_else(|| vec![0.0; self.d_out], |b| vals[b].clone());
        let weight = &vals[self.w];
        for (xi, row) in x.iter().zip(weight.chunks_exact(self.d_out)) {
            if *xi != 0.0 {
                y.iter_mut().zip(row).for_each(|(y, &w)| *y += xi * w);
            }
        }
        if self.relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        y
    }

    /// Adds `x^T g` and `g` to the weight and bias gradients; returns `g W^T`. `g` is the
    /// gradient before the ReLU (already masked).
    pub fn backward(&self, vals: &[Vec<f32>], x: &[f32], g: &[f32], grads: &mut Grads) -> Vec<f32> {
        let dw = &mut grads[self.w];
        dw.par_chunks_mut(self.d_out).zip(x).for_each(|(row, &xi)| {
            if xi != 0.0 {
                row.iter_mut().zip(g).for_each(|(d, &g)| *d += xi * g);
            }
        });
        if let Some(b) = self.b {
            add(&mut grads[b], g);
        }
        let weight = &vals[self.w];
        weight
            .par_chunks(self.d_out)
            .map(|row| row.iter().zip(g).map(|(w, g)| w * g).sum::<f32>())
            .collect()
    }
}

impl LstmP {
    /// One step of the ego LSTM on `x` from `state` (zeros when None).
    pub fn forward(
        &self,
        vals: &[Vec<f32>],
        x: &Buf,
        state: &mut Option<(Buf, Buf)>,
        tape: &mut Tape,
    ) -> Buf {
        let n = self.hidden;
        let (hp, cp) = state_or_zeros(state, n);
        let mut a = vec![0.0f32; 4 * n];
        for ((wx, wh), a) in self.gates.iter().zip(a.chunks_exact_mut(n)) {
            a.copy_from_slice(&wx.forward(vals, x));
            add(a, &wh.forward(vals, &hp));
        }
        tape.keep(x);
        cell_forward(a, &hp, &cp, state, tape)
    }

    /// Backward of [`LstmP::forward`]: the gradient of `x`; `carry` goes one step back.
    pub fn backward(
        &self,
        vals: &[Vec<f32>],
        g: &[f32],
        carry: &mut Carry,
        tape: &mut Tape,
        grads: &mut Grads,
    ) -> Vec<f32> {
        let (da, hp) = cell_backward(g, carry, tape);
        let x = tape.take();
        let (mut gx, mut dh) = (vec![0.0f32; x.len()], vec![0.0f32; self.hidden]);
        for ((wx, wh), da) in self.gates.iter().zip(da.chunks_exact(self.hidden)) {
            add(&mut gx, &wx.backward(vals, &x, da, grads));
            add(&mut dh, &wh.backward(vals, &hp, da, grads));
        }
        carry.dh = dh;
        gx
    }
}

/// Training-mode BatchNorm of a clip's conv outputs `z[t]` (`[c, hw]` each): batch mean and
/// biased variance per channel over every frame and pixel (as burn's `batch_norm_train` on
/// `[T, C, H, W]`), then `relu(gamma * xhat + beta)`. Overwrites `z` with the ReLU output and
/// returns `xhat` per frame (for the backward), the mean and the variance.
pub(crate) fn batch_norm_relu_train(
    z: &mut [Vec<f32>],
    bn: &BnP,
    vals: &[Vec<f32>],
) -> (Vec<Vec<f32>>, Vec<f32>, Vec<f32>) {
    let (gamma, beta) = (&vals[bn.gamma], &vals[bn.beta]);
    let hw = z[0].len() / gamma.len();
    let n = (z.len() * hw) as f64;
    let sum = |c: usize, centre: f64, power: i32| -> f64 {
        let plane = |f: &Vec<f32>| {
            f[c * hw..(c + 1) * hw]
                .iter()
                .map(|&v| (v as f64 - centre).powi(power))
                .sum::<f64>()
        };
        z.iter().map(plane).sum()
    };
    let stats: Vec<(f64, f64)> = (0..gamma.len())
        .into_par_iter()
        .map(|c| {
            let mean = sum(c, 0.0, 1) / n;
            (mean, sum(c, mean, 2) / n)
        })
        .collect();
    let mut xhat: Vec<Vec<f32>> = z.iter().map(|f| vec![0.0f32; f.len()]).collect();
    for (frame, xh) in z.iter_mut().zip(xhat.iter_mut()) {
        let chunks = frame.par_chunks_mut(hw).zip(xh.par_chunks_mut(hw));
        chunks.enumerate().for_each(|(c, (zc, xc))| {
            let (mean, var) = stats[c];
            let (inv, mean) = ((1.0 / (var + bn.eps).sqrt()) as f32, mean as f32);
            for (zv, xv) in zc.iter_mut().zip(xc.iter_mut()) {
                *xv = (*zv - mean) * inv;
                *zv = (gamma[c] * *xv + beta[c]).max(0.0);
            }
        });
    }
    let (mean, var) = stats.iter().map(|s| (s.0 as f32, s.1 as f32)).unzip();
    (xhat, mean, var)
}

/// Backward of [`batch_norm_relu_train`]: from the gradient `g[t]` of the ReLU output (already
/// masked by the ReLU) to the gradient of `z` in place; adds `d gamma`, `d beta`.
pub(crate) fn batch_norm_backward(
    g: &mut [Vec<f32>],
    xhat: &[Vec<f32>],
    var: &[f32],
    bn: &BnP,
    vals: &[Vec<f32>],
    grads: &mut Grads,
) {
    let gamma = &vals[bn.gamma];
    let hw = g[0].len() / gamma.len();
    let n = (g.len() * hw) as f64;
    let sums: Vec<(f64, f64)> = (0..gamma.len())
        .into_par_iter()
        .map(|c| {
            let (mut sg, mut sgx) = (0.0f64, 0.0f64);
            for (gf, xf) in g.iter().zip(xhat) {
                for (&gv, &xv) in gf[c * hw..(c + 1) * hw]
                    .iter()
                    .zip(&xf[c * hw..(c + 1) * hw])
                {
                    sg += gv as f64;
                    sgx += (gv * xv) as f64;
                }
            }
            (sg, sgx)
        })
        .collect();
    for (c, &(sg, sgx)) in sums.iter().enumerate() {
        grads[bn.beta][c] += sg as f32;
        grads[bn.gamma][c] += sgx as f32;
    }
    for (gf, xf) in g.iter_mut().zip(xhat) {
        gf.par_chunks_mut(hw)
            .zip(xf.par_chunks(hw))
            .enumerate()
            .for_each(|(c, (gc, xc))| {
                let scale = gamma[c] / ((var[c] as f64 + bn.eps).sqrt() as f32);
                let (mg, mgx) = ((sums[c].0 / n) as f32, (sums[c].1 / n) as f32);
                for (gv, &xv) in gc.iter_mut().zip(xc) {
                    *gv = scale * (*gv - mg - xv * mgx);
                }
            });
    }
}
