//! Adam on plain buffers, the same update as burn's `AdamConfig` (no weight decay, no
//! AMSGrad, no gradient clipping, which is what the trainer builds): per tensor
//! `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`, then
//! `p -= lr * m * (sqrt(1-b2^t) / (1-b1^t)) / (sqrt(v) + eps sqrt(1-b2^t))`, with `t` counted
//! per tensor from its first gradient (burn's default epsilon is 1e-5; the trainer passes its
//! own). A tensor without a gradient this step (the ConvLSTM in pretrain mode) is left alone,
//! state included, as burn does.

use rayon::prelude::*;

/// The moments of one tensor.
#[derive(Clone, Debug)]
pub struct Moments {
    /// Steps taken.
    pub time: usize,
    /// First moment.
    pub m: Vec<f32>,
    /// Second moment.
    pub v: Vec<f32>,
}

/// Adam's settings and the per-tensor state.
#[derive(Clone, Debug)]
pub struct Adam {
    /// beta 1 (0.9).
    pub beta_1: f32,
    /// beta 2 (0.999).
    pub beta_2: f32,
    /// epsilon.
    pub epsilon: f32,
    /// State per tensor (None until its first step).
    pub state: Vec<Option<Moments>>,
}

impl Adam {
    /// burn's defaults with `epsilon`, for `tensors` tensors.
    pub fn new(epsilon: f32, tensors: usize) -> Self {
        Self {
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon,
            state: vec![None; tensors],
        }
    }

    /// One step of tensor `i`: `param -= lr * update(grad)`.
    pub fn step(&mut self, i: usize, lr: f64, param: &mut [f32], grad: &[f32]) {
        let (b1, b2) = (self.beta_1, self.beta_2);
        let state = self.state[i].get_or_insert_with(|| Moments {
            time: 0,
            m: vec![0.0; grad.len()],
            v: vec![0.0; grad.len()],
        });
        let first = state.time == 0;
        state.time += 1;
        let time = state.time as i32;
        let bc2 = (1.0 - b2.powi(time)).sqrt();
        let factor = bc2 / (1.0 - b1.powi(time));
        let eps = self.epsilon * bc2;
        let lr = lr as f32;
        param
            .par_chunks_mut(4096)
            .zip(grad.par_chunks(4096))
            .zip(state.m.par_chunks_mut(4096))
            .zip(state.v.par_chunks_mut(4096))
            .for_each(|(((p, g), m), v)| {
                for j in 0..p.len() {
                    let gj = g[j];
                    if first {
                        m[j] = gj * (1.0 - b1);
                        v[j] = gj * gj * (1.0 - b2);
                    } else {
                        m[j] = m[j] * b1 + gj * (1.0 - b1);
                        v[j] = v[j] * b2 + gj * gj * (1.0 - b2);
                    }
                    let update = m[j] * factor / (v[j].sqrt() + eps);
                    p[j] -= update * lr;
                }
            });
    }
}

/// First bytes of a saved [`Adam`] state.
const MAGIC: &[u8; 8] = b"SFADAM1\n";

impl Adam {
    /// The moments as bytes: a magic, the tensor count, then per tensor a presence byte and
    /// (if present) the step count, the length and the two moments, little-endian.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend((self.state.len() as u64).to_le_bytes());
        for s in &self.state {
            match s {
                None => out.push(0),
                Some(m) => {
                    out.push(1);
                    out.extend((m.time as u64).to_le_bytes());
                    out.extend((m.m.len() as u64).to_le_bytes());
                    for v in m.m.iter().chain(&m.v) {
                        out.extend(v.to_le_bytes());
                    }
                }
            }
        }
        out
    }

    /// Reads [`Adam::to_bytes`] back into this optimiser (same settings, `tensors` tensors);
    /// `Err` with the reason when the bytes do not fit.
    pub fn load_bytes(&mut self, bytes: &[u8]) -> std::result::Result<(), String> {
        let mut at = 0usize;
        let mut take = |n: usize| -> std::result::Result<&[u8], String> {
            let s = bytes
                .get(at..at + n)
                .ok_or_else(|| "truncated Adam state".to_string())?;
            at += n;
            Ok(s)
        };
        if take(8)? != MAGIC {
            return Err("not a fast-step Adam state".into());
        }
        let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize;
        let count = u64_of(take(8)?);
        if count != self.state.len() {
            return Err(format!(
                "{count} tensors, the network has {}",
                self.state.len()
            ));
        }
        let mut state = Vec::with_capacity(count);
        for _ in 0..count {
            if take(1)?[0] == 0 {
                state.push(None);
                continue;
            }
            let time = u64_of(take(8)?);
            let len = u64_of(take(8)?);
            let raw = take(8 * len)?;
            let floats: Vec<f32> = raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
            let (m, v) = floats.split_at(len);
            state.push(Some(Moments {
                time,
                m: m.to_vec(),
                v: v.to_vec(),
            }));
        }
        if at != bytes.len() {
            return Err("trailing bytes after the Adam state".into());
        }
        self.state = state;
        Ok(())
    }
}
