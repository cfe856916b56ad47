//! The network's training forward on one clip (batch 1, T frames), keeping what the backward
//! needs: the parameter layout ([`Layout`], tensor indices found by module path), the convs
//! prepared for a step ([`Net`]), and the saved activations ([`Saved`]). BatchNorm runs in
//! training mode (statistics of the clip) and updates its running statistics as burn does.

use rayon::prelude::*;

use super::layers::{
    batch_norm_relu_train, dense_forward, max_pool_2x2_arg, sigmoid, upsample2x, TrainConv,
};
use super::params::ParamStore;
use super::TrainClip;
use crate::depth_decoder::{MAX_DEPTH_M, MIN_DEPTH_M};
use crate::error::{ModelError, Result};
use crate::kernels::{adaptive_avg_pool, exp_approx, resize_bilinear, Act};
use crate::scene_filter::SceneFilter;

/// Indices of a conv's weight `[cout, cin, k, k]` and bias in the [`ParamStore`].
#[derive(Clone, Copy, Debug)]
pub struct ConvIdx {
    /// Weight tensor.
    pub w: usize,
    /// Bias tensor.
    pub b: usize,
    /// Output channels.
    pub cout: usize,
    /// Input channels.
    pub cin: usize,
    /// Kernel size.
    pub k: usize,
}

/// Indices of a linear layer's weight `[in, out]` and bias.
#[derive(Clone, Copy, Debug)]
pub struct DenseIdx {
    /// Weight tensor.
    pub w: usize,
    /// Bias tensor.
    pub b: usize,
}

/// A BatchNorm's tensors.
#[derive(Clone, Copy, Debug)]
pub struct BnIdx {
    /// Scale.
    pub gamma: usize,
    /// Shift.
    pub beta: usize,
    /// Running mean (buffer).
    pub mean: usize,
    /// Running variance (buffer).
    pub var: usize,
}

/// One LSTM gate: input and hidden transforms.
#[derive(Clone, Copy, Debug)]
pub struct GateIdx {
    /// `x W + b`.
    pub input: DenseIdx,
    /// `h W + b`.
    pub hidden: DenseIdx,
}

/// Where each parameter of the network lives, and the fixed sizes.
#[derive(Clone, Debug)]
pub struct Layout {
    pub(super) encoder: Vec<ConvIdx>,
    pub(super) gates: ConvIdx,
    pub(super) hidden: usize,
    pub(super) seg_stages: Vec<(ConvIdx, BnIdx)>,
    pub(super) bn_eps: f64,
    pub(super) bn_momentum: f64,
    pub(super) seg_classifier: ConvIdx,
    pub(super) depth_stages: Vec<ConvIdx>,
    pub(super) depth_head: ConvIdx,
    pub(super) motion: ConvIdx,
    pub(super) camera: Vec<ConvIdx>,
    pub(super) pooled: usize,
    /// Gates i, f, o, g (cell) of the ego LSTM.
    pub(super) lstm: [GateIdx; 4],
    pub(super) lstm_hidden: usize,
    pub(super) ego_linear: DenseIdx,
    pub(super) decoder_hidden: DenseIdx,
    pub(super) decoder_out: DenseIdx,
    pub(super) pretrain: bool,
}

fn unsupported(reason: String) -> ModelError {
    ModelError::Config {
        field: "fast_train",
        reason,
    }
}

impl Layout {
    /// The layout of `model` in `store` (read from it); refuses what the fast step does not
    /// implement (transposed-conv upsampling, a coupled LSTM forget gate, LSTM cell clipping).
    pub fn new(model: &SceneFilter, store: &ParamStore) -> Result<Self> {
        let conv = |name: &str| -> Result<ConvIdx> {
            let w = store.index(&format!("{name}.weight"))?;
            let b = store.index(&format!("{name}.bias"))?;
            let s = &store.shapes[w];
            Ok(ConvIdx {
                w,
                b,
                cout: s[0],
                cin: s[1],
                k: s[2],
            })
        };
        let dense = |name: &str| -> Result<DenseIdx> {
            Ok(DenseIdx {
                w: store.index(&format!("{name}.weight"))?,
                b: store.index(&format!("{name}.bias"))?,
            })
        };
        let ups = model
            .seg_decoder
            .stages
            .iter()
            .map(|s| &s.up)
            .chain(model.depth_decoder.stages.iter().map(|s| &s.up));
        for up in ups {
            if up.transposed.is_some() {
                return Err(unsupported(
                    "the fast training step supports bilinear upsampling only (the default); \
                     train a TransposedConv network with the burn step"
                        .into(),
                ));
            }
        }
        let lstm = &model.ego_motion.lstm;
        if lstm.forget_gate.is_none() || lstm.clip.is_some() {
            return Err(unsupported(
                "the fast training step needs the ego LSTM with its own forget gate and no \
                 cell clipping"
                    .into(),
            ));
        }
        let n_enc = model.encoder.convs.len();
        let encoder = (0..n_enc)
            .map(|i| conv(&format!("encoder.convs.{i}")))
            .collect::<Result<Vec<_>>>()?;
        let seg_stages = (0..model.seg_decoder.stages.len())
            .map(|i| {
                let p = format!("seg_decoder.stages.{i}");
                Ok((
                    conv(&format!("{p}.conv"))?,
                    BnIdx {
                        gamma: store.index(&format!("{p}.norm.gamma"))?,
                        beta: store.index(&format!("{p}.norm.beta"))?,
                        mean: store.index(&format!("{p}.norm.running_mean"))?,
                        var: store.index(&format!("{p}.norm.running_var"))?,
                    },
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        let (bn_eps, bn_momentum) = model
            .seg_decoder
            .stages
            .first()
            .map(|s| (s.norm.epsilon, s.norm.momentum))
            .unwrap_or((1e-5, 0.1));
        let depth_stages = (0..model.depth_decoder.stages.len())
            .map(|i| conv(&format!("depth_decoder.stages.{i}.conv")))
            .collect::<Result<Vec<_>>>()?;
        let camera = (0..model.camera_encoder.convs.len())
            .map(|i| conv(&format!("camera_encoder.convs.{i}")))
            .collect::<Result<Vec<_>>>()?;
        let gate = |g: &str| -> Result<GateIdx> {
            Ok(GateIdx {
                input: dense(&format!("ego_motion.lstm.{g}.input_transform"))?,
                hidden: dense(&format!("ego_motion.lstm.{g}.hidden_transform"))?,
            })
        };
        let layout = Layout {
            encoder,
            gates: conv("geometric_filter.gates")?,
            hidden: model.geometric_filter.hidden_channels(),
            seg_stages,
            bn_eps,
            bn_momentum,
            seg_classifier: conv("seg_decoder.classifier")?,
            depth_stages,
            depth_head: conv("depth_decoder.head")?,
            motion: conv("motion_encoder.conv")?,
            camera,
            pooled: model.camera_encoder.adaptive.output_size[0],
            lstm: [
                gate("input_gate")?,
                gate("forget_gate")?,
                gate("output_gate")?,
                gate("cell_gate")?,
            ],
            lstm_hidden: lstm.d_hidden,
            ego_linear: dense("ego_motion.linear")?,
            decoder_hidden: dense("camera_decoder.hidden")?,
            decoder_out: dense("camera_decoder.out")?,
            pretrain: model.is_pretrain(),
        };
        if layout.camera.len() < 2 || layout.encoder.is_empty() {
            return Err(unsupported("unexpected network structure".into()));
        }
        Ok(layout)
    }
}

/// The convs of one step, prepared from the current weights.
pub struct Net {
    pub(super) encoder: Vec<TrainConv>,
    pub(super) gates: Option<TrainConv>,
    pub(super) seg: Vec<TrainConv>,
    pub(super) seg_classifier: TrainConv,
    pub(super) depth: Vec<TrainConv>,
    pub(super) depth_head: TrainConv,
    pub(super) motion: TrainConv,
    pub(super) camera: Vec<TrainConv>,
}

impl Net {
    /// Prepares the forward convs and their input-gradient convs.
    pub fn new(layout: &Layout, store: &ParamStore) -> Self {
        let make = |c: &ConvIdx, grad: usize| {
            TrainConv::new(
                c.cout,
                c.cin,
                c.k,
                &store.values[c.w],
                &store.values[c.b],
                grad,
            )
        };
        Net {
            encoder: layout
                .encoder
                .iter()
                .enumerate()
                .map(|(i, c)| make(c, if i == 0 { 0 } else { c.cin }))
                .collect(),
            gates: (!layout.pretrain).then(|| make(&layout.gates, layout.gates.cin)),
            seg: layout
                .seg_stages
                .iter()
                .map(|(c, _)| make(c, c.cin))
                .collect(),
            seg_classifier: make(&layout.seg_classifier, layout.seg_classifier.cin),
            depth: layout.depth_stages.iter().map(|c| make(c, c.cin)).collect(),
            depth_head: make(&layout.depth_head, layout.depth_head.cin),
            motion: make(&layout.motion, layout.hidden),
            camera: layout.camera.iter().map(|c| make(c, c.cin)).collect(),
        }
    }
}

/// What the forward keeps for the backward (per frame unless said).
pub struct Saved {
    pub(super) t: usize,
    pub(super) height: usize,
    pub(super) width: usize,
    /// Pooled output of each encoder block `[block][frame]` (the last is the features).
    pub(super) enc_pool: Vec<Vec<Vec<f32>>>,
    /// Arg-max of each pooling window `[block][frame]`.
    pub(super) enc_arg: Vec<Vec<Vec<u8>>>,
    /// ConvLSTM gate activations i, f, g, o `[frame][4*hidden*hw]`.
    pub(super) gates: Vec<Vec<f32>>,
    /// ConvLSTM cells `[frame]`.
    pub(super) cells: Vec<Vec<f32>>,
    /// Filtered features (ConvLSTM h, or the features in pretrain mode) `[frame]`.
    pub(super) filtered: Vec<Vec<f32>>,
    /// Upsampled filtered features, the first decoder stages' input `[frame]`.
    pub(super) up0: Vec<Vec<f32>>,
    /// Input of each segmentation stage's conv `[stage][frame]` (stage 0 reads `up0`).
    pub(super) seg_in: Vec<Vec<Vec<f32>>>,
    /// Normalised conv output `[stage][frame]`.
    pub(super) seg_xhat: Vec<Vec<Vec<f32>>>,
    /// ReLU output `[stage][frame]`.
    pub(super) seg_out: Vec<Vec<Vec<f32>>>,
    /// Batch variance `[stage]`.
    pub(super) seg_var: Vec<Vec<f32>>,
    /// Logits `[frame][C*HW]`.
    pub(super) logits: Vec<Vec<f32>>,
    /// Input of each depth stage's conv `[stage][frame]` (stage 0 reads `up0`).
    pub(super) depth_in: Vec<Vec<Vec<f32>>>,
    /// ReLU output `[stage][frame]`.
    pub(super) depth_out: Vec<Vec<Vec<f32>>>,
    /// Depth head output before the clamp `[frame]`.
    pub(super) depth_pre: Vec<Vec<f32>>,
    /// Depth in metres `[frame]`.
    pub(super) depth: Vec<Vec<f32>>,
    /// Flow at feature resolution, feature pixels `[frame]`.
    pub(super) flow_small: Vec<Vec<f32>>,
    /// Motion encoder output `[frame]`.
    pub(super) motion: Vec<Vec<f32>>,
    /// Pooled output of the camera convs before the last `[layer][frame]`.
    pub(super) cam_pool: Vec<Vec<Vec<f32>>>,
    /// Their arg-max `[layer][frame]`.
    pub(super) cam_arg: Vec<Vec<Vec<u8>>>,
    /// Last camera conv's ReLU output `[frame]`.
    pub(super) cam_last: Vec<Vec<f32>>,
    /// Camera vectors `[T * F]`.
    pub(super) cam_feat: Vec<f32>,
    /// Ego LSTM gate activations i, f, o, g `[frame][4*hidden]`.
    pub(super) lstm_gates: Vec<Vec<f32>>,
    /// Ego LSTM cells `[frame][hidden]`.
    pub(super) lstm_c: Vec<Vec<f32>>,
    /// Ego LSTM hidden states, `[T * hidden]`.
    pub(super) lstm_h: Vec<f32>,
    /// Ego linear output `[T * out]`.
    pub(super) ego: Vec<f32>,
    /// Camera decoder hidden layer after ReLU `[T * hidden]`.
    pub(super) dec_hidden: Vec<f32>,
    /// Pose per frame (frame 0 forced to zero).
    pub(super) pose: Vec<[f32; 6]>,
}

#[inline(always)]
fn sigmoid_fast(x: f32) -> f32 {
    1.0 / (1.0 + exp_approx(-x))
}

#[inline(always)]
fn tanh_fast(x: f32) -> f32 {
    1.0 - 2.0 / (1.0 + exp_approx(2.0 * x))
}

/// The log-depth clamp of the depth head.
pub fn depth_clamp() -> (f32, f32) {
    (MIN_DEPTH_M.ln(), MAX_DEPTH_M.ln())
}

/// Runs the clip forward; updates the BatchNorm running statistics in `store`.
pub fn forward(layout: &Layout, net: &Net, store: &mut ParamStore, clip: &TrainClip) -> Saved {
    let (t, height, width) = (clip.frames, clip.height, clip.width);
    let hw_in = height * width;

    // Encoder.
    let mut enc_pool: Vec<Vec<Vec<f32>>> = Vec::new();
    let mut enc_arg: Vec<Vec<Vec<u8>>> = Vec::new();
    let (mut h, mut w) = (height, width);
    for (l, conv) in net.encoder.iter().enumerate() {
        let mut pooled = Vec::with_capacity(t);
        let mut args = Vec::with_capacity(t);
        #[allow(clippy::needless_range_loop)] // f indexes the clip and the previous block
        for f in 0..t {
            let input: &[f32] = if l == 0 {
                &clip.images[f * 3 * hw_in..(f + 1) * 3 * hw_in]
            } else {
                &enc_pool[l - 1][f]
            };
            let y = conv.run(&[input], h, w, Act::Relu);
            let (p, a) = max_pool_2x2_arg(&y, conv.cout(), h, w);
            pooled.push(p);
            args.push(a);
        }
        enc_pool.push(pooled);
        enc_arg.push(args);
        h /= 2;
        w /= 2;
    }
    let (fh, fw) = (h, w);
    let fhw = fh * fw;
    let hid = layout.hidden;

    // ConvLSTM over the frames (or the identity in pretrain mode).
    let mut gates_saved: Vec<Vec<f32>> = Vec::new();
    let mut cells: Vec<Vec<f32>> = Vec::new();
    let mut filtered: Vec<Vec<f32>> = Vec::new();
    match &net.gates {
        None => filtered = enc_pool.last().expect("an encoder block").clone(),
        Some(gates) => {
            let zeros = vec![0.0f32; hid * fhw];
            for f in 0..t {
                let features = &enc_pool.last().expect("an encoder block")[f];
                let (h_prev, c_prev): (&[f32], &[f32]) = if f == 0 {
                    (&zeros, &zeros)
                } else {
                    (&filtered[f - 1], &cells[f - 1])
                };
                let mut a = gates.run(&[features, h_prev], fh, fw, Act::Identity);
                let n = hid * fhw;
                let mut c_new = vec![0.0f32; n];
                let mut h_new = vec![0.0f32; n];
                let (ai, rest) = a.split_at_mut(n);
                let (af, rest) = rest.split_at_mut(n);
                let (ag, ao) = rest.split_at_mut(n);
                const CH: usize = 4096;
                ai.par_chunks_mut(CH)
                    .zip(af.par_chunks_mut(CH))
                    .zip(ag.par_chunks_mut(CH))
                    .zip(ao.par_chunks_mut(CH))
                    .zip(c_new.par_chunks_mut(CH))
                    .zip(h_new.par_chunks_mut(CH))
                    .enumerate()
                    .for_each(|(ci, (((((i, fg), g), o), c), hn))| {
                        let cp = &c_prev[ci * CH..];
                        for j in 0..i.len() {
                            i[j] = sigmoid_fast(i[j]);
                            fg[j] = sigmoid_fast(fg[j]);
                            g[j] = tanh_fast(g[j]);
                            o[j] = sigmoid_fast(o[j]);
                            c[j] = fg[j] * cp[j] + i[j] * g[j];
                            hn[j] = o[j] * tanh_fast(c[j]);
                        }
                    });
                gates_saved.push(a);
                cells.push(c_new);
                filtered.push(h_new);
            }
        }
    }

    // Decoders (both start from the same bilinear upsampling).
    let up0: Vec<Vec<f32>> = filtered
        .iter()
        .map(|x| upsample2x(x, hid, fh, fw))
        .collect();
    let mut seg_in: Vec<Vec<Vec<f32>>> = Vec::new();
    let mut seg_xhat = Vec::new();
    let mut seg_out: Vec<Vec<Vec<f32>>> = Vec::new();
    let mut seg_var = Vec::new();
    let (mut sh, mut sw, mut sc) = (2 * fh, 2 * fw, hid);
    for (s, (conv, (_, bn))) in net.seg.iter().zip(&layout.seg_stages).enumerate() {
        if s > 0 {
            let ins = seg_out[s - 1]
                .iter()
                .map(|x| upsample2x(x, sc, sh / 2, sw / 2))
                .collect();
            seg_in.push(ins);
        } else {
            seg_in.push(Vec::new());
        }
        let mut z: Vec<Vec<f32>> = (0..t)
            .map(|f| {
                let input: &[f32] = if s == 0 { &up0[f] } else { &seg_in[s][f] };
                conv.run(&[input], sh, sw, Act::Identity)
            })
            .collect();
        let c = conv.cout();
        let (xhat, mean, var) = batch_norm_relu_train(
            &mut z,
            c,
            &store.values[bn.gamma],
            &store.values[bn.beta],
            layout.bn_eps,
        );
        let m = layout.bn_momentum as f32;
        for (r, &v) in store.values[bn.mean].iter_mut().zip(&mean) {
            *r = *r * (1.0 - m) + v * m;
        }
        for (r, &v) in store.values[bn.var].iter_mut().zip(&var) {
            *r = *r * (1.0 - m) + v * m;
        }
        seg_xhat.push(xhat);
        seg_out.push(z);
        seg_var.push(var);
        sc = c;
        if s + 1 < net.seg.len() {
            sh *= 2;
            sw *= 2;
        }
    }
    let seg_last = seg_out.last().expect("a seg stage");
    let logits: Vec<Vec<f32>> = (0..t)
        .map(|f| {
            net.seg_classifier
                .run(&[&seg_last[f]], height, width, Act::Identity)
        })
        .collect();

    let mut depth_in: Vec<Vec<Vec<f32>>> = Vec::new();
    let mut depth_out: Vec<Vec<Vec<f32>>> = Vec::new();
    let (mut dh, mut dw, mut dc) = (2 * fh, 2 * fw, hid);
    for (s, conv) in net.depth.iter().enumerate() {
        if s > 0 {
            let ins = depth_out[s - 1]
                .iter()
                .map(|x| upsample2x(x, dc, dh / 2, dw / 2))
                .collect();
            depth_in.push(ins);
        } else {
            depth_in.push(Vec::new());
        }
        let outs = (0..t)
            .map(|f| {
                let input: &[f32] = if s == 0 { &up0[f] } else { &depth_in[s][f] };
                conv.run(&[input], dh, dw, Act::Relu)
            })
            .collect();
        depth_out.push(outs);
        dc = conv.cout();
        if s + 1 < net.depth.len() {
            dh *= 2;
            dw *= 2;
        }
    }
    let (lo, hi) = depth_clamp();
    let depth_last = depth_out.last().expect("a depth stage");
    let depth_pre: Vec<Vec<f32>> = (0..t)
        .map(|f| {
            net.depth_head
                .run(&[&depth_last[f]], height, width, Act::Identity)
        })
        .collect();
    let depth: Vec<Vec<f32>> = depth_pre
        .iter()
        .map(|x| x.par_iter().map(|&v| v.clamp(lo, hi).exp()).collect())
        .collect();

    // Motion encoder and camera encoder.
    let (su, sv) = (fw as f32 / width as f32, fh as f32 / height as f32);
    let flow_small: Vec<Vec<f32>> = (0..t)
        .map(|f| {
            let flow = &clip.flows[f * 2 * hw_in..(f + 1) * 2 * hw_in];
            if fh == height && fw == width {
                return flow.to_vec();
            }
            let mut s = resize_bilinear(flow, 2, height, width, fh, fw);
            s[..fhw].iter_mut().for_each(|v| *v *= su);
            s[fhw..].iter_mut().for_each(|v| *v *= sv);
            s
        })
        .collect();
    let motion: Vec<Vec<f32>> = (0..t)
        .map(|f| {
            net.motion
                .run(&[&filtered[f], &flow_small[f]], fh, fw, Act::Relu)
        })
        .collect();
    let last = net.camera.len() - 1;
    let mut cam_pool: Vec<Vec<Vec<f32>>> = Vec::new();
    let mut cam_arg = Vec::new();
    let mut cam_last = Vec::new();
    let (mut mh, mut mw) = (fh, fw);
    for (i, conv) in net.camera.iter().enumerate() {
        let mut pooled = Vec::new();
        let mut args = Vec::new();
        for f in 0..t {
            let input: &[f32] = if i == 0 {
                &motion[f]
            } else {
                &cam_pool[i - 1][f]
            };
            let y = conv.run(&[input], mh, mw, Act::Relu);
            if i < last {
                let (p, a) = max_pool_2x2_arg(&y, conv.cout(), mh, mw);
                pooled.push(p);
                args.push(a);
            } else {
                cam_last.push(y);
            }
        }
        if i < last {
            cam_pool.push(pooled);
            cam_arg.push(args);
            mh /= 2;
            mw /= 2;
        }
    }
    let cc = net.camera[last].cout();
    let mut cam_feat = Vec::new();
    for y in &cam_last {
        cam_feat.extend(adaptive_avg_pool(y, cc, mh, mw, layout.pooled));
    }

    // Ego LSTM (zero state per frame in pretrain mode).
    let lh = layout.lstm_hidden;
    let vals = &store.values;
    let x_parts: Vec<Vec<f32>> = layout
        .lstm
        .iter()
        .map(|g| dense_forward(&cam_feat, t, &vals[g.input.w], &vals[g.input.b]))
        .collect();
    let mut lstm_gates = Vec::with_capacity(t);
    let mut lstm_c: Vec<Vec<f32>> = Vec::with_capacity(t);
    let mut lstm_h = vec![0.0f32; t * lh];
    let zeros = vec![0.0f32; lh];
    for f in 0..t {
        let fresh = f == 0 || layout.pretrain;
        let h_prev: Vec<f32> = if fresh {
            zeros.clone()
        } else {
            lstm_h[(f - 1) * lh..f * lh].to_vec()
        };
        let c_prev: &[f32] = if fresh { &zeros } else { &lstm_c[f - 1] };
        let mut a = vec![0.0f32; 4 * lh];
        for (k, g) in layout.lstm.iter().enumerate() {
            let hpart = dense_forward(&h_prev, 1, &vals[g.hidden.w], &vals[g.hidden.b]);
            for j in 0..lh {
                let pre = x_parts[k][f * lh + j] + hpart[j];
                a[k * lh + j] = if k == 3 { pre.tanh() } else { sigmoid(pre) };
            }
        }
        let mut c = vec![0.0f32; lh];
        for j in 0..lh {
            let (i, fg, o, g) = (a[j], a[lh + j], a[2 * lh + j], a[3 * lh + j]);
            c[j] = fg * c_prev[j] + i * g;
            lstm_h[f * lh + j] = o * c[j].tanh();
        }
        lstm_gates.push(a);
        lstm_c.push(c);
    }
    let el = layout.ego_linear;
    let ego = dense_forward(&lstm_h, t, &vals[el.w], &vals[el.b]);
    let dhd = layout.decoder_hidden;
    let mut dec_hidden = dense_forward(&ego, t, &vals[dhd.w], &vals[dhd.b]);
    dec_hidden.iter_mut().for_each(|v| *v = v.max(0.0));
    let dout = layout.decoder_out;
    let p = dense_forward(&dec_hidden, t, &vals[dout.w], &vals[dout.b]);
    let pose = (0..t)
        .map(|f| {
            if f == 0 {
                [0.0; 6]
            } else {
                let q = &p[f * 6..f * 6 + 6];
                [q[0], q[1], q[2], q[3], q[4], q[5]]
            }
        })
        .collect();

    Saved {
        t,
        height,
        width,
        enc_pool,
        enc_arg,
        gates: gates_saved,
        cells,
        filtered,
        up0,
        seg_in,
        seg_xhat,
        seg_out,
        seg_var,
        logits,
        depth_in,
        depth_out,
        depth_pre,
        depth,
        flow_small,
        motion,
        cam_pool,
        cam_arg,
        cam_last,
        cam_feat,
        lstm_gates,
        lstm_c,
        lstm_h,
        ego,
        dec_hidden,
        pose,
    }
}
