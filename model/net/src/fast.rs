//! The fast CPU inference path of [`SceneFilter`]: the same streaming step, batch 1, run on the
//! plain-Rust kernels of [`crate::kernels`] instead of burn ops, from the weights of a trained
//! `SceneFilter` (BatchNorm folded into the convs, in inference mode). A test proves it gives
//! the outputs of [`SceneFilter::step`] to float tolerance; the node uses it for streaming,
//! training stays on burn.
//!
//! Build one with [`FastSceneFilter::from_model`], keep a [`FastState`] per stream, and call
//! [`FastSceneFilter::step`] with a frame `[3,H,W]` in [0,1] and the flow `[2,H,W]` (pixels)
//! as plain row-major slices.

use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, Linear};
use rayon::prelude::*;

use crate::backend::tensor_to_vec;
use crate::depth_decoder::{MAX_DEPTH_M, MIN_DEPTH_M};
use crate::error::{ModelError, Result};
use crate::kernels::{
    adaptive_avg_pool, conv_lstm_update, exp_clamped_in_place, max_pool_2x2, resize_bilinear,
    sigmoid, Act, Conv, Dense,
};
use crate::scene_filter::{PlainStepOutput, SceneFilter};
use crate::upsample::Upsample2x;

fn conv_from(conv: &Conv2d) -> Conv {
    let (weight, [cout, cin, k, _]) = tensor_to_vec(conv.weight.val());
    let bias = match &conv.bias {
        Some(b) => tensor_to_vec(b.val()).0,
        None => vec![0.0; cout],
    };
    Conv::new(cout, cin, k, weight, bias)
}

fn conv_bn_from(conv: &Conv2d, bn: &BatchNorm) -> Conv {
    let mut c = conv_from(conv);
    c.fold_batch_norm(
        &tensor_to_vec(bn.gamma.val()).0,
        &tensor_to_vec(bn.beta.val()).0,
        &tensor_to_vec(bn.running_mean.value()).0,
        &tensor_to_vec(bn.running_var.value()).0,
        bn.epsilon as f32,
    );
    c
}

fn dense_from(linear: &Linear) -> Dense {
    let (weight, [d_in, d_out]) = tensor_to_vec(linear.weight.val());
    let bias = match &linear.bias {
        Some(b) => tensor_to_vec(b.val()).0,
        None => vec![0.0; d_out],
    };
    Dense {
        d_in,
        d_out,
        weight,
        bias,
    }
}

/// x2 upsampling: bilinear, or a 2x2 stride-2 transposed conv (weights `[cin, cout, 2, 2]`).
#[derive(Clone, Debug)]
enum Up {
    Bilinear,
    Transposed {
        cin: usize,
        cout: usize,
        weight: Vec<f32>,
        bias: Vec<f32>,
    },
}

impl Up {
    fn from(up: &Upsample2x) -> Self {
        match &up.transposed {
            None => Up::Bilinear,
            Some(t) => {
                let (weight, [cin, cout, _, _]) = tensor_to_vec(t.weight.val());
                let bias = match &t.bias {
                    Some(b) => tensor_to_vec(b.val()).0,
                    None => vec![0.0; cout],
                };
                Up::Transposed {
                    cin,
                    cout,
                    weight,
                    bias,
                }
            }
        }
    }

    /// `[c,h,w]` -> `[c',2h,2w]`.
    fn forward(&self, x: &[f32], channels: usize, h: usize, w: usize) -> Vec<f32> {
        match self {
            Up::Bilinear => resize_bilinear(x, channels, h, w, 2 * h, 2 * w),
            Up::Transposed {
                cin,
                cout,
                weight,
                bias,
            } => {
                let (cin, cout, hw) = (*cin, *cout, h * w);
                let mut out = vec![0.0f32; cout * 4 * hw];
                let mut tmp = vec![0.0f32; cout * hw];
                for dy in 0..2 {
                    for dx in 0..2 {
                        // tmp[co, p] = sum_ci W[ci, co, dy, dx] x[ci, p]
                        unsafe {
                            gemm::gemm(
                                cout,
                                hw,
                                cin,
                                tmp.as_mut_ptr(),
                                1,
                                hw as isize,
                                false,
                                weight.as_ptr().add(dy * 2 + dx),
                                (cout * 4) as isize,
                                4,
                                x.as_ptr(),
                                1,
                                hw as isize,
                                0.0,
                                1.0,
                                false,
                                false,
                                false,
                                gemm::Parallelism::Rayon(0),
                            );
                        }
                        out.par_chunks_mut(4 * hw)
                            .enumerate()
                            .for_each(|(co, dst)| {
                                let src = &tmp[co * hw..(co + 1) * hw];
                                let b = bias[co];
                                for y in 0..h {
                                    let row =
                                        &mut dst[(2 * y + dy) * 2 * w..(2 * y + dy + 1) * 2 * w];
                                    for x in 0..w {
                                        row[2 * x + dx] = src[y * w + x] + b;
                                    }
                                }
                            });
                    }
                }
                out
            }
        }
    }
}

/// One LSTM gate: `x W_x + b_x + h W_h + b_h`.
#[derive(Clone, Debug)]
struct Gate {
    input: Dense,
    hidden: Dense,
}

impl Gate {
    fn pre_activation(&self, x: &[f32], h: &[f32]) -> Vec<f32> {
        let mut a = self.input.forward(x);
        for (v, u) in a.iter_mut().zip(self.hidden.forward(h)) {
            *v += u;
        }
        a
    }
}

/// The network with its weights laid out for the CPU kernels.
#[derive(Clone, Debug)]
pub struct FastSceneFilter {
    encoder: Vec<Conv>,
    gates: Conv,
    hidden: usize,
    seg_stages: Vec<(Up, Conv)>,
    seg_classifier: Conv,
    depth_stages: Vec<(Up, Conv)>,
    depth_head: Conv,
    motion: Conv,
    camera: Vec<Conv>,
    pooled: usize,
    lstm_input: Gate,
    lstm_forget: Option<Gate>,
    lstm_output: Gate,
    lstm_cell: Gate,
    lstm_hidden: usize,
    ego_linear: Dense,
    decoder_hidden: Dense,
    decoder_out: Dense,
    pretrain: bool,
    downsampling: usize,
}

/// Streaming state of the fast path (one stream, batch 1).
#[derive(Clone, Debug, Default)]
pub struct FastState {
    conv: Option<(Vec<f32>, Vec<f32>, [usize; 2])>,
    lstm: Option<(Vec<f32>, Vec<f32>)>,
    frames_seen: u64,
}

impl FastState {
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

/// Outputs of one fast step (batch 1).
#[derive(Clone, Debug)]
pub struct FastOutput {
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

impl FastOutput {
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

impl FastSceneFilter {
    /// Takes the weights of `model` (BatchNorm in inference mode: running statistics).
    pub fn from_model(model: &SceneFilter) -> Self {
        let gate = |g: &burn::nn::GateController| Gate {
            input: dense_from(&g.input_transform),
            hidden: dense_from(&g.hidden_transform),
        };
        let lstm = &model.ego_motion.lstm;
        Self {
            encoder: model.encoder.convs.iter().map(conv_from).collect(),
            gates: conv_from(&model.geometric_filter.gates),
            hidden: model.geometric_filter.hidden_channels,
            seg_stages: model
                .seg_decoder
                .stages
                .iter()
                .map(|s| (Up::from(&s.up), conv_bn_from(&s.conv, &s.norm)))
                .collect(),
            seg_classifier: conv_from(&model.seg_decoder.classifier),
            depth_stages: model
                .depth_decoder
                .stages
                .iter()
                .map(|s| (Up::from(&s.up), conv_from(&s.conv)))
                .collect(),
            depth_head: conv_from(&model.depth_decoder.head),
            motion: conv_from(&model.motion_encoder.conv),
            camera: model.camera_encoder.convs.iter().map(conv_from).collect(),
            pooled: model.camera_encoder.adaptive.output_size[0],
            lstm_input: gate(&lstm.input_gate),
            lstm_forget: lstm.forget_gate.as_ref().map(gate),
            lstm_output: gate(&lstm.output_gate),
            lstm_cell: gate(&lstm.cell_gate),
            lstm_hidden: lstm.d_hidden,
            ego_linear: dense_from(&model.ego_motion.linear),
            decoder_hidden: dense_from(&model.camera_decoder.hidden),
            decoder_out: dense_from(&model.camera_decoder.out),
            pretrain: model.is_pretrain(),
            downsampling: model.downsampling(),
        }
    }

    /// Number of segmentation classes.
    pub fn num_classes(&self) -> usize {
        self.seg_classifier.cout
    }

    /// The same network with Winograd 3x3 convs on (the default) or off (im2col only), for
    /// side-by-side measurements.
    pub fn with_winograd(mut self, on: bool) -> Self {
        let stages = self.seg_stages.iter_mut().chain(&mut self.depth_stages);
        let convs = self
            .encoder
            .iter_mut()
            .chain([
                &mut self.gates,
                &mut self.seg_classifier,
                &mut self.depth_head,
                &mut self.motion,
            ])
            .chain(self.camera.iter_mut())
            .chain(stages.map(|(_, conv)| conv));
        for conv in convs {
            conv.set_winograd(on);
        }
        self
    }

    /// One streaming step on `frame` `[3,H,W]` (values in [0,1]) and `flow` `[2,H,W]` (pixels,
    /// from the previous frame; zero on a stream's first frame), row-major. On error the state
    /// is left as it was.
    pub fn step(
        &self,
        state: &mut FastState,
        frame: &[f32],
        flow: &[f32],
        height: usize,
        width: usize,
    ) -> Result<FastOutput> {
        self.step_decoding(state, frame, flow, height, width, true, true)
    }

    /// [`FastSceneFilter::step`] that runs the segmentation and depth decoders only where
    /// asked (the recurrent state and the pose never depend on them); a skipped output comes
    /// back empty (`logits` and `class_ids`, or `depth_m`).
    #[allow(clippy::too_many_arguments)]
    pub fn step_decoding(
        &self,
        state: &mut FastState,
        frame: &[f32],
        flow: &[f32],
        height: usize,
        width: usize,
        segmentation: bool,
        depth: bool,
    ) -> Result<FastOutput> {
        let k = self.downsampling;
        if height == 0 || width == 0 || !height.is_multiple_of(k) || !width.is_multiple_of(k) {
            return Err(ModelError::Shape {
                name: "frame",
                expected: format!("H and W positive multiples of {k}"),
                actual: vec![3, height, width],
            });
        }
        let hw_in = height * width;
        for (name, data, c) in [("frame", frame, 3), ("flow", flow, 2)] {
            if data.len() != c * hw_in {
                return Err(ModelError::DataLength {
                    name,
                    len: data.len(),
                    shape: vec![c, height, width],
                    needed: c * hw_in,
                });
            }
        }
        let (fh, fw) = (height / k, width / k);
        if let Some((_, _, dims)) = &state.conv {
            if *dims != [fh, fw] {
                return Err(ModelError::State(format!(
                    "ConvLSTM state is {dims:?} but this frame needs {:?} (reset the state)",
                    [fh, fw]
                )));
            }
        }

        // Encoder.
        let (mut x, mut c, mut h, mut w) = (frame.to_vec(), 3usize, height, width);
        for conv in &self.encoder {
            let mut y = vec![0.0f32; conv.cout * h * w];
            conv.forward(&[&x], h, w, Act::Relu, &mut y);
            x = max_pool_2x2(&y, conv.cout, h, w);
            c = conv.cout;
            h /= 2;
            w /= 2;
        }
        let hw = h * w;

        // Geometric filter.
        let features = if self.pretrain {
            x
        } else {
            let hid = self.hidden;
            let zeros;
            let (h_prev, c_prev): (&[f32], &[f32]) = match &state.conv {
                Some((hp, cp, _)) => (hp, cp),
                None => {
                    zeros = vec![0.0f32; hid * hw];
                    (&zeros, &zeros)
                }
            };
            let mut gates = vec![0.0f32; 4 * hid * hw];
            self.gates
                .forward(&[&x, h_prev], h, w, Act::Identity, &mut gates);
            let mut h_new = vec![0.0f32; hid * hw];
            let mut c_new = vec![0.0f32; hid * hw];
            conv_lstm_update(&gates, c_prev, &mut h_new, &mut c_new);
            state.conv = Some((h_new.clone(), c_new, [h, w]));
            c = hid;
            h_new
        };

        // Decoders: both start by upsampling the same features; share it when both are
        // bilinear.
        let shared_up = match (self.seg_stages.first(), self.depth_stages.first()) {
            (Some((Up::Bilinear, _)), Some((Up::Bilinear, _))) if segmentation && depth => {
                Some(resize_bilinear(&features, c, h, w, 2 * h, 2 * w))
            }
            _ => None,
        };
        let decode = |stages: &[(Up, Conv)]| -> (Vec<f32>, usize) {
            let (mut y, mut ch, mut yh, mut yw) = (None::<Vec<f32>>, c, h, w);
            for (i, (up, conv)) in stages.iter().enumerate() {
                let owned;
                let upsampled: &[f32] = match (i, &shared_up) {
                    (0, Some(s)) => s,
                    _ => {
                        owned = up.forward(y.as_deref().unwrap_or(&features), ch, yh, yw);
                        &owned
                    }
                };
                yh *= 2;
                yw *= 2;
                let mut out = vec![0.0f32; conv.cout * yh * yw];
                conv.forward(&[upsampled], yh, yw, Act::Relu, &mut out);
                ch = conv.cout;
                y = Some(out);
            }
            (y.unwrap_or_else(|| features.clone()), ch)
        };
        let mut logits = Vec::new();
        if segmentation {
            let (seg_x, _) = decode(&self.seg_stages);
            logits = vec![0.0f32; self.seg_classifier.cout * hw_in];
            self.seg_classifier
                .forward(&[&seg_x], height, width, Act::Identity, &mut logits);
        }
        let mut depth_m = Vec::new();
        if depth {
            let (depth_x, _) = decode(&self.depth_stages);
            depth_m = vec![0.0f32; hw_in];
            self.depth_head
                .forward(&[&depth_x], height, width, Act::Identity, &mut depth_m);
        }
        let (lo, hi) = (MIN_DEPTH_M.ln(), MAX_DEPTH_M.ln());
        exp_clamped_in_place(&mut depth_m, lo, hi);

        // Motion encoder: flow resized to the features and rescaled to feature pixels.
        let mut flow_small = resize_bilinear(flow, 2, height, width, h, w);
        let (su, sv) = (w as f32 / width as f32, h as f32 / height as f32);
        flow_small[..hw].iter_mut().for_each(|v| *v *= su);
        flow_small[hw..].iter_mut().for_each(|v| *v *= sv);
        let mut motion = vec![0.0f32; self.motion.cout * hw];
        self.motion
            .forward(&[&features, &flow_small], h, w, Act::Relu, &mut motion);

        // Camera encoder.
        let (mut m, mut mc, mut mh, mut mw) = (motion, self.motion.cout, h, w);
        let last = self.camera.len() - 1;
        for (i, conv) in self.camera.iter().enumerate() {
            let mut y = vec![0.0f32; conv.cout * mh * mw];
            conv.forward(&[&m], mh, mw, Act::Relu, &mut y);
            mc = conv.cout;
            if i < last {
                m = max_pool_2x2(&y, mc, mh, mw);
                mh /= 2;
                mw /= 2;
            } else {
                m = y;
            }
        }
        let camera = adaptive_avg_pool(&m, mc, mh, mw, self.pooled);

        // Ego-motion LSTM (zero state in pretrain mode), then the camera decoder.
        let lh = self.lstm_hidden;
        let zeros = vec![0.0f32; lh];
        let (h_prev, c_prev) = match (&state.lstm, self.pretrain) {
            (Some((hp, cp)), false) => (hp.as_slice(), cp.as_slice()),
            _ => (zeros.as_slice(), zeros.as_slice()),
        };
        let i_gate: Vec<f32> = self
            .lstm_input
            .pre_activation(&camera, h_prev)
            .into_iter()
            .map(sigmoid)
            .collect();
        let f_gate: Vec<f32> = match &self.lstm_forget {
            Some(g) => g
                .pre_activation(&camera, h_prev)
                .into_iter()
                .map(sigmoid)
                .collect(),
            None => i_gate.iter().map(|i| 1.0 - i).collect(),
        };
        let o_gate = self.lstm_output.pre_activation(&camera, h_prev);
        let g_gate = self.lstm_cell.pre_activation(&camera, h_prev);
        let mut lstm_c = vec![0.0f32; lh];
        let mut lstm_h = vec![0.0f32; lh];
        for j in 0..lh {
            lstm_c[j] = f_gate[j] * c_prev[j] + i_gate[j] * g_gate[j].tanh();
            lstm_h[j] = sigmoid(o_gate[j]) * lstm_c[j].tanh();
        }
        let ego = self.ego_linear.forward(&lstm_h);
        let hidden: Vec<f32> = self
            .decoder_hidden
            .forward(&ego)
            .into_iter()
            .map(|v| v.max(0.0))
            .collect();
        let p = self.decoder_out.forward(&hidden);
        let pose = if state.frames_seen == 0 {
            [0.0; 6]
        } else {
            [p[0], p[1], p[2], p[3], p[4], p[5]]
        };
        if !self.pretrain {
            state.lstm = Some((lstm_h, lstm_c));
        }
        state.frames_seen += 1;

        // Arg-max class per pixel (first maximum, as burn's argmax).
        let classes = self.seg_classifier.cout;
        let mut class_ids = vec![0u8; if segmentation { hw_in } else { 0 }];
        class_ids
            .par_chunks_mut(4096)
            .enumerate()
            .for_each(|(ci, ids)| {
                let start = ci * 4096;
                for (j, id) in ids.iter_mut().enumerate() {
                    let p = start + j;
                    let (mut best, mut best_v) = (0usize, logits[p]);
                    for k in 1..classes {
                        let v = logits[k * hw_in + p];
                        if v > best_v {
                            best = k;
                            best_v = v;
                        }
                    }
                    *id = best.min(255) as u8;
                }
            });

        Ok(FastOutput {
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
