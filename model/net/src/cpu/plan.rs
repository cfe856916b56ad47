//! The network written down once for the CPU engine: a [`Plan`] of ops (conv blocks, the
//! ConvLSTM cell, decoder stages, dense layers, the ego LSTM), built from the burn module by
//! walking its parts and finding each tensor in the [`ParamStore`] by its parameter id. Both
//! the inference step and the training step run this plan ([`super::network`]); adding a layer
//! to the network touches the burn module and [`Plan::new`], nothing else.

use burn::module::Param;
use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, GateController, Linear};
use burn::prelude::*;

use super::kernels::Conv;
use super::params::ParamStore;
use crate::error::{ModelError, Result};
use crate::scene_filter::SceneFilter;
use crate::upsample::Upsample2x;

/// A conv's tensors and sizes; `slot` is its place in the prepared kernels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvP {
    pub slot: usize,
    pub w: usize,
    pub b: Option<usize>,
    pub cout: usize,
    pub cin: usize,
    pub k: usize,
    /// The first input channels that need a gradient in training (0: none).
    pub grad_in: usize,
    /// A BatchNorm follows (folded into the conv for inference).
    pub norm: Option<BnP>,
}

/// A conv, then ReLU if `relu`, then 2x2 max pooling if `pool` (after a ReLU only).
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvBlock {
    pub conv: ConvP,
    pub relu: bool,
    pub pool: bool,
}

/// A BatchNorm's tensors and settings.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BnP {
    pub gamma: usize,
    pub beta: usize,
    pub mean: usize,
    pub var: usize,
    pub eps: f64,
    pub momentum: f64,
}

/// A linear layer `y = x W + b`, `W` `[d_in, d_out]` (burn's layout), ReLU after if `relu`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct DenseP {
    pub w: usize,
    pub b: Option<usize>,
    pub d_out: usize,
    pub relu: bool,
}

/// x2 upsampling: bilinear, or a 2x2 stride-2 transposed conv (weights `[cin, cout, 2, 2]`).
#[derive(Clone, Copy, Debug)]
pub(crate) enum UpP {
    Bilinear,
    Transposed {
        w: usize,
        b: Option<usize>,
        cin: usize,
        cout: usize,
    },
}

/// A decoder stage: upsampling, then a conv block (with a BatchNorm in the segmentation one).
#[derive(Clone, Copy, Debug)]
pub(crate) struct StageP {
    pub up: UpP,
    pub block: ConvBlock,
}

/// The ego LSTM: per gate (i, f, g, o) its input and hidden transforms.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LstmP {
    pub gates: [(DenseP, DenseP); 4],
    pub hidden: usize,
}

/// The network as the CPU engine runs it.
#[derive(Clone, Debug)]
pub struct Plan {
    pub(crate) convs: Vec<ConvP>,
    pub(crate) encoder: Vec<ConvBlock>,
    pub(crate) gates: ConvP,
    pub(crate) hidden: usize,
    pub(crate) seg: Vec<StageP>,
    pub(crate) classifier: ConvBlock,
    pub(crate) depth: Vec<StageP>,
    pub(crate) depth_head: ConvBlock,
    pub(crate) motion: ConvBlock,
    pub(crate) camera: Vec<ConvBlock>,
    pub(crate) pooled: usize,
    pub(crate) lstm: LstmP,
    pub(crate) head: [DenseP; 3],
    pub(crate) pretrain: bool,
    pub(crate) downsampling: usize,
}

/// A conv prepared from the current weights: the forward kernel and, for training, the kernel
/// of its input gradient.
#[derive(Clone, Debug)]
pub(crate) struct Prepared {
    pub fwd: Conv,
    pub grad: Option<Conv>,
}

struct Builder<'a> {
    store: &'a ParamStore,
    convs: Vec<ConvP>,
}

impl Builder<'_> {
    fn id<const D: usize>(&self, p: &Param<Tensor<D>>) -> usize {
        self.store.at(&p.id)
    }

    fn conv(&mut self, c: &Conv2d, grad_in: Option<usize>, norm: Option<&BatchNorm>) -> ConvP {
        let w = self.id(&c.weight);
        let s = &self.store.shapes[w];
        let p = ConvP {
            slot: self.convs.len(),
            w,
            b: c.bias.as_ref().map(|b| self.id(b)),
            cout: s[0],
            cin: s[1],
            k: s[2],
            grad_in: grad_in.unwrap_or(s[1]),
            norm: norm.map(|n| self.norm(n)),
        };
        self.convs.push(p);
        p
    }

    /// A BatchNorm's tensors; its running statistics (whose ids burn keeps private) are the
    /// two tensors the visitor reads after `gamma` and `beta`.
    fn norm(&self, n: &BatchNorm) -> BnP {
        let gamma = self.id(&n.gamma);
        let names = &self.store.names;
        assert!(
            names[gamma + 2].ends_with("running_mean") && names[gamma + 3].ends_with("running_var")
        );
        BnP {
            gamma,
            beta: self.id(&n.beta),
            mean: gamma + 2,
            var: gamma + 3,
            eps: n.epsilon,
            momentum: n.momentum,
        }
    }

    fn block(&mut self, c: &Conv2d, relu: bool, pool: bool) -> ConvBlock {
        let conv = self.conv(c, None, None);
        ConvBlock { conv, relu, pool }
    }

    fn dense(&self, l: &Linear, relu: bool) -> DenseP {
        let w = self.id(&l.weight);
        let s = &self.store.shapes[w];
        DenseP {
            w,
            b: l.bias.as_ref().map(|b| self.id(b)),
            d_out: s[1],
            relu,
        }
    }

    fn up(&self, up: &Upsample2x) -> UpP {
        match &up.transposed {
            None => UpP::Bilinear,
            Some(t) => {
                let w = self.id(&t.weight);
                let s = &self.store.shapes[w];
                UpP::Transposed {
                    w,
                    b: t.bias.as_ref().map(|b| self.id(b)),
                    cin: s[0],
                    cout: s[1],
                }
            }
        }
    }

    fn gate(&self, g: &GateController) -> (DenseP, DenseP) {
        (
            self.dense(&g.input_transform, false),
            self.dense(&g.hidden_transform, false),
        )
    }
}

fn unsupported(reason: &str) -> ModelError {
    ModelError::Config {
        field: "cpu",
        reason: reason.into(),
    }
}

impl Plan {
    /// The plan of `model`, its tensors found in `store` (read from it); refuses what the
    /// engine does not implement (an ego LSTM with a coupled forget gate or cell clipping,
    /// which [`crate::SceneFilterConfig`] never builds).
    pub fn new(model: &SceneFilter, store: &ParamStore) -> Result<Self> {
        let lstm = &model.ego_motion.lstm;
        let Some(forget) = lstm.forget_gate.as_ref().filter(|_| lstm.clip.is_none()) else {
            return Err(unsupported(
                "the CPU engine needs the ego LSTM with its own forget gate and no cell clipping",
            ));
        };
        let mut b = Builder {
            store,
            convs: Vec::new(),
        };
        // The image needs no gradient.
        let encoder = model.encoder.convs.iter().enumerate();
        let encoder = encoder
            .map(|(i, c)| ConvBlock {
                conv: b.conv(c, (i == 0).then_some(0), None),
                relu: true,
                pool: true,
            })
            .collect();
        let gates = b.conv(&model.geometric_filter.gates, None, None);
        let hidden = model.geometric_filter.hidden_channels();
        let seg = model.seg_decoder.stages.iter().map(|s| {
            let conv = b.conv(&s.conv, None, Some(&s.norm));
            StageP {
                up: b.up(&s.up),
                block: ConvBlock {
                    conv,
                    relu: true,
                    pool: false,
                },
            }
        });
        let seg = seg.collect();
        let classifier = b.block(&model.seg_decoder.classifier, false, false);
        let depth = model.depth_decoder.stages.iter().map(|s| StageP {
            up: b.up(&s.up),
            block: b.block(&s.conv, true, false),
        });
        let depth = depth.collect();
        let depth_head = b.block(&model.depth_decoder.head, false, false);
        // The flow planes need no gradient.
        let motion = ConvBlock {
            conv: b.conv(&model.motion_encoder.conv, Some(hidden), None),
            relu: true,
            pool: false,
        };
        let convs = &model.camera_encoder.convs;
        let camera = convs
            .iter()
            .enumerate()
            .map(|(i, c)| b.block(c, true, i + 1 < convs.len()))
            .collect();
        let lstm = LstmP {
            gates: [
                b.gate(&lstm.input_gate),
                b.gate(forget),
                b.gate(&lstm.cell_gate),
                b.gate(&lstm.output_gate),
            ],
            hidden: lstm.d_hidden,
        };
        let dec = &model.camera_decoder;
        let head = [
            b.dense(&model.ego_motion.linear, false),
            b.dense(&dec.hidden, true),
            b.dense(&dec.out, false),
        ];
        Ok(Plan {
            convs: b.convs,
            encoder,
            gates,
            hidden,
            seg,
            classifier,
            depth,
            depth_head,
            motion,
            camera,
            pooled: model.camera_encoder.adaptive.output_size[0],
            lstm,
            head,
            pretrain: model.is_pretrain(),
            downsampling: model.downsampling(),
        })
    }

    /// Whether every decoder stage upsamples bilinearly (the default; training needs it).
    pub(crate) fn bilinear(&self) -> bool {
        self.seg
            .iter()
            .chain(&self.depth)
            .all(|s| matches!(s.up, UpP::Bilinear))
    }

    /// The conv kernels from the tensors `vals`: for inference (`training` false) with every
    /// BatchNorm folded in by its running statistics; for training with the input-gradient
    /// kernels (the ConvLSTM's only when it is in use).
    pub(crate) fn prepare(&self, vals: &[Vec<f32>], training: bool) -> Vec<Prepared> {
        self.convs
            .iter()
            .map(|c| {
                let bias = c.b.map_or_else(|| vec![0.0; c.cout], |b| vals[b].clone());
                let mut fwd = Conv::new(c.cout, c.cin, c.k, vals[c.w].clone(), bias);
                if let (Some(n), false) = (c.norm, training) {
                    let stats = [
                        &vals[n.gamma][..],
                        &vals[n.beta],
                        &vals[n.mean],
                        &vals[n.var],
                    ];
                    fwd.fold_batch_norm(stats, n.eps as f32);
                }
                let bypassed = self.pretrain && c.slot == self.gates.slot;
                let grad = (training && c.grad_in > 0 && !bypassed)
                    .then(|| fwd.input_grad_conv(c.grad_in));
                Prepared { fwd, grad }
            })
            .collect()
    }
}
