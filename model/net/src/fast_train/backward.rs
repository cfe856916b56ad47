//! The network's backward on one clip, from the gradients of its outputs ([`OutputGrads`]) and
//! the activations [`forward`](super::forward::forward) saved, to the gradient of every
//! parameter: camera decoder and ego LSTM (backpropagation through time over the clip), camera
//! and motion encoders, both decoders (training-mode BatchNorm over the clip), the ConvLSTM
//! (through time) and the encoder.

use rayon::prelude::*;

use super::forward::{ConvIdx, Layout, Net, Saved};
use super::layers::{
    adaptive_avg_pool_backward, batch_norm_backward, dense_backward, relu_backward,
    relu_pool_backward, upsample2x_backward, TrainConv,
};
use super::loss::OutputGrads;
use super::params::ParamStore;
use super::TrainClip;

/// Adds the weight and bias gradient of `conv` (tensors `idx`) for inputs `inputs` and output
/// gradient `gy`.
fn conv_param_grad(
    grads: &mut [Vec<f32>],
    idx: &ConvIdx,
    conv: &TrainConv,
    inputs: &[&[f32]],
    h: usize,
    w: usize,
    gy: &[f32],
) {
    let mut dw = std::mem::take(&mut grads[idx.w]);
    let mut db = std::mem::take(&mut grads[idx.b]);
    conv.weight_grad(inputs, h, w, gy, &mut dw, &mut db);
    grads[idx.w] = dw;
    grads[idx.b] = db;
}

/// Adds the gradients of a linear layer (tensors `w`, `b`) and returns the input's.
#[allow(clippy::too_many_arguments)]
fn dense_param_grad(
    grads: &mut [Vec<f32>],
    store: &ParamStore,
    w: usize,
    b: usize,
    x: &[f32],
    rows: usize,
    gy: &[f32],
    want_dx: bool,
) -> Option<Vec<f32>> {
    let mut dw = std::mem::take(&mut grads[w]);
    let mut db = std::mem::take(&mut grads[b]);
    let dx = dense_backward(x, rows, &store.values[w], gy, &mut dw, &mut db, want_dx);
    grads[w] = dw;
    grads[b] = db;
    dx
}

fn add(acc: &mut [f32], v: &[f32]) {
    acc.par_iter_mut().zip(v).for_each(|(a, b)| *a += b);
}

/// Gradients of every tensor of `store` (zeros for the BatchNorm buffers and, in pretrain
/// mode, the ConvLSTM).
pub fn backward(
    layout: &Layout,
    net: &Net,
    store: &ParamStore,
    clip: &TrainClip,
    saved: &Saved,
    out: OutputGrads,
) -> Vec<Vec<f32>> {
    let mut grads = store.zeros_like();
    let (t, height, width) = (saved.t, saved.height, saved.width);
    let hw_in = height * width;
    let hid = layout.hidden;
    let n_enc = layout.encoder.len();
    let (fh, fw) = (height >> n_enc, width >> n_enc);
    let fhw = fh * fw;

    // Camera decoder.
    let mut g_pose = vec![0.0f32; t * 6];
    for f in 1..t {
        g_pose[f * 6..f * 6 + 6].copy_from_slice(&out.pose[f]);
    }
    let d = layout.decoder_out;
    let mut g_q = dense_param_grad(
        &mut grads,
        store,
        d.w,
        d.b,
        &saved.dec_hidden,
        t,
        &g_pose,
        true,
    )
    .expect("dx");
    relu_backward(&mut g_q, &saved.dec_hidden);
    let d = layout.decoder_hidden;
    let g_e = dense_param_grad(&mut grads, store, d.w, d.b, &saved.ego, t, &g_q, true).expect("dx");
    let d = layout.ego_linear;
    let g_lstm_h =
        dense_param_grad(&mut grads, store, d.w, d.b, &saved.lstm_h, t, &g_e, true).expect("dx");

    // Ego LSTM, through time.
    let lh = layout.lstm_hidden;
    let mut da_all = vec![vec![0.0f32; t * lh]; 4];
    let mut dh_carry = vec![0.0f32; lh];
    let mut dc_carry = vec![0.0f32; lh];
    let zeros = vec![0.0f32; lh];
    for f in (0..t).rev() {
        let fresh = f == 0 || layout.pretrain;
        let a = &saved.lstm_gates[f];
        let c = &saved.lstm_c[f];
        let c_prev: &[f32] = if fresh { &zeros } else { &saved.lstm_c[f - 1] };
        let mut da = vec![0.0f32; 4 * lh];
        for j in 0..lh {
            let (i, fg, o, g) = (a[j], a[lh + j], a[2 * lh + j], a[3 * lh + j]);
            let dh = g_lstm_h[f * lh + j] + if layout.pretrain { 0.0 } else { dh_carry[j] };
            let tc = c[j].tanh();
            let dc = dh * o * (1.0 - tc * tc) + if layout.pretrain { 0.0 } else { dc_carry[j] };
            da[j] = dc * g * i * (1.0 - i);
            da[lh + j] = dc * c_prev[j] * fg * (1.0 - fg);
            da[2 * lh + j] = dh * tc * o * (1.0 - o);
            da[3 * lh + j] = dc * i * (1.0 - g * g);
            dc_carry[j] = dc * fg;
        }
        let h_prev: Vec<f32> = if fresh {
            zeros.clone()
        } else {
            saved.lstm_h[(f - 1) * lh..f * lh].to_vec()
        };
        let mut dh_prev = vec![0.0f32; lh];
        for (k, gate) in layout.lstm.iter().enumerate() {
            let dak = &da[k * lh..(k + 1) * lh];
            da_all[k][f * lh..(f + 1) * lh].copy_from_slice(dak);
            let dx = dense_param_grad(
                &mut grads,
                store,
                gate.hidden.w,
                gate.hidden.b,
                &h_prev,
                1,
                dak,
                !fresh,
            );
            if let Some(dx) = dx {
                add(&mut dh_prev, &dx);
            }
        }
        dh_carry = dh_prev;
    }
    let feat_len = saved.cam_feat.len() / t;
    let mut g_cam = vec![0.0f32; t * feat_len];
    for (k, gate) in layout.lstm.iter().enumerate() {
        let dx = dense_param_grad(
            &mut grads,
            store,
            gate.input.w,
            gate.input.b,
            &saved.cam_feat,
            t,
            &da_all[k],
            true,
        )
        .expect("dx");
        add(&mut g_cam, &dx);
    }

    // Camera encoder and motion encoder, per frame: gradient of the filtered features.
    let mut g_filtered: Vec<Vec<f32>> = Vec::with_capacity(t);
    let last = net.camera.len() - 1;
    for f in 0..t {
        let (mh, mw) = (fh >> last, fw >> last);
        let cc = net.camera[last].cout();
        let mut g = adaptive_avg_pool_backward(
            &g_cam[f * feat_len..(f + 1) * feat_len],
            cc,
            mh,
            mw,
            layout.pooled,
        );
        relu_backward(&mut g, &saved.cam_last[f]);
        for i in (0..=last).rev() {
            let (ch, cw) = (fh >> i, fw >> i);
            let input: &[f32] = if i == 0 {
                &saved.motion[f]
            } else {
                &saved.cam_pool[i - 1][f]
            };
            conv_param_grad(
                &mut grads,
                &layout.camera[i],
                &net.camera[i],
                &[input],
                ch,
                cw,
                &g,
            );
            let dx = net.camera[i].input_grad(&g, ch, cw);
            g = if i > 0 {
                relu_pool_backward(
                    &dx,
                    &saved.cam_pool[i - 1][f],
                    &saved.cam_arg[i - 1][f],
                    layout.camera[i - 1].cout,
                    ch * 2,
                    cw * 2,
                )
            } else {
                dx
            };
        }
        relu_backward(&mut g, &saved.motion[f]);
        conv_param_grad(
            &mut grads,
            &layout.motion,
            &net.motion,
            &[&saved.filtered[f], &saved.flow_small[f]],
            fh,
            fw,
            &g,
        );
        g_filtered.push(net.motion.input_grad(&g, fh, fw));
    }

    // Depth decoder, per frame: gradient at the shared upsampled features.
    let mut g_up0: Vec<Vec<f32>> = Vec::with_capacity(t);
    let n_depth = net.depth.len();
    for f in 0..t {
        let last_out = &saved.depth_out[n_depth - 1][f];
        conv_param_grad(
            &mut grads,
            &layout.depth_head,
            &net.depth_head,
            &[last_out],
            height,
            width,
            &out.depth_pre[f],
        );
        let mut g = net.depth_head.input_grad(&out.depth_pre[f], height, width);
        for s in (0..n_depth).rev() {
            let (sh, sw) = (fh << (s + 1), fw << (s + 1));
            relu_backward(&mut g, &saved.depth_out[s][f]);
            let input: &[f32] = if s == 0 {
                &saved.up0[f]
            } else {
                &saved.depth_in[s][f]
            };
            conv_param_grad(
                &mut grads,
                &layout.depth_stages[s],
                &net.depth[s],
                &[input],
                sh,
                sw,
                &g,
            );
            let dx = net.depth[s].input_grad(&g, sh, sw);
            g = if s > 0 {
                upsample2x_backward(&dx, layout.depth_stages[s].cin, sh / 2, sw / 2)
            } else {
                dx
            };
        }
        g_up0.push(g);
    }

    // Segmentation decoder: BatchNorm couples the frames, so stage by stage over the clip.
    let n_seg = net.seg.len();
    let mut g: Vec<Vec<f32>> = (0..t)
        .map(|f| {
            let input = &saved.seg_out[n_seg - 1][f];
            conv_param_grad(
                &mut grads,
                &layout.seg_classifier,
                &net.seg_classifier,
                &[input],
                height,
                width,
                &out.logits[f],
            );
            net.seg_classifier.input_grad(&out.logits[f], height, width)
        })
        .collect();
    for s in (0..n_seg).rev() {
        let (sh, sw) = (fh << (s + 1), fw << (s + 1));
        let (ci, bn) = layout.seg_stages[s];
        for (gf, out) in g.iter_mut().zip(&saved.seg_out[s]) {
            relu_backward(gf, out);
        }
        let mut dgamma = std::mem::take(&mut grads[bn.gamma]);
        let mut dbeta = std::mem::take(&mut grads[bn.beta]);
        batch_norm_backward(
            &mut g,
            &saved.seg_xhat[s],
            ci.cout,
            &store.values[bn.gamma],
            &saved.seg_var[s],
            layout.bn_eps,
            &mut dgamma,
            &mut dbeta,
        );
        grads[bn.gamma] = dgamma;
        grads[bn.beta] = dbeta;
        g = (0..t)
            .map(|f| {
                let input: &[f32] = if s == 0 {
                    &saved.up0[f]
                } else {
                    &saved.seg_in[s][f]
                };
                conv_param_grad(&mut grads, &ci, &net.seg[s], &[input], sh, sw, &g[f]);
                let dx = net.seg[s].input_grad(&g[f], sh, sw);
                if s > 0 {
                    upsample2x_backward(&dx, ci.cin, sh / 2, sw / 2)
                } else {
                    dx
                }
            })
            .collect();
    }
    for f in 0..t {
        add(&mut g_up0[f], &g[f]);
        let back = upsample2x_backward(&g_up0[f], hid, fh, fw);
        add(&mut g_filtered[f], &back);
    }
    drop(g);
    drop(g_up0);

    // ConvLSTM through time (or the identity in pretrain mode).
    let g_features: Vec<Vec<f32>> = match &net.gates {
        None => g_filtered,
        Some(gates) => {
            let n = hid * fhw;
            let zeros = vec![0.0f32; n];
            let mut dh_carry = vec![0.0f32; n];
            let mut dc_carry = vec![0.0f32; n];
            let mut g_feat = vec![Vec::new(); t];
            for f in (0..t).rev() {
                let a = &saved.gates[f];
                let c = &saved.cells[f];
                let (h_prev, c_prev): (&[f32], &[f32]) = if f == 0 {
                    (&zeros, &zeros)
                } else {
                    (&saved.filtered[f - 1], &saved.cells[f - 1])
                };
                let mut da = vec![0.0f32; 4 * n];
                {
                    let (dai, rest) = da.split_at_mut(n);
                    let (daf, rest) = rest.split_at_mut(n);
                    let (dag, dao) = rest.split_at_mut(n);
                    let gh = &g_filtered[f];
                    const CH: usize = 4096;
                    dai.par_chunks_mut(CH)
                        .zip(daf.par_chunks_mut(CH))
                        .zip(dag.par_chunks_mut(CH))
                        .zip(dao.par_chunks_mut(CH))
                        .zip(dc_carry.par_chunks_mut(CH))
                        .enumerate()
                        .for_each(|(ci, ((((di, df), dg), dout), dcc))| {
                            let base = ci * CH;
                            for j in 0..di.len() {
                                let p = base + j;
                                let (i, fg, gg, o) = (a[p], a[n + p], a[2 * n + p], a[3 * n + p]);
                                let dh = gh[p] + dh_carry[p];
                                let tc = c[p].tanh();
                                let dc = dh * o * (1.0 - tc * tc) + dcc[j];
                                di[j] = dc * gg * i * (1.0 - i);
                                df[j] = dc * c_prev[p] * fg * (1.0 - fg);
                                dg[j] = dc * i * (1.0 - gg * gg);
                                dout[j] = dh * tc * o * (1.0 - o);
                                dcc[j] = dc * fg;
                            }
                        });
                }
                let features = &saved.enc_pool[n_enc - 1][f];
                conv_param_grad(
                    &mut grads,
                    &layout.gates,
                    gates,
                    &[features, h_prev],
                    fh,
                    fw,
                    &da,
                );
                let mut dx = gates.input_grad(&da, fh, fw);
                dh_carry = dx.split_off(n);
                g_feat[f] = dx;
            }
            g_feat
        }
    };

    // Encoder, per frame.
    for (f, mut g) in g_features.into_iter().enumerate() {
        for l in (0..n_enc).rev() {
            let (h, w) = (height >> l, width >> l);
            let full = relu_pool_backward(
                &g,
                &saved.enc_pool[l][f],
                &saved.enc_arg[l][f],
                layout.encoder[l].cout,
                h,
                w,
            );
            let input: &[f32] = if l == 0 {
                &clip.images[f * 3 * hw_in..(f + 1) * 3 * hw_in]
            } else {
                &saved.enc_pool[l - 1][f]
            };
            conv_param_grad(
                &mut grads,
                &layout.encoder[l],
                &net.encoder[l],
                &[input],
                h,
                w,
                &full,
            );
            if l > 0 {
                g = net.encoder[l].input_grad(&full, h, w);
            }
        }
    }
    grads
}
