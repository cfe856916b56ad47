//! The segmentation decoder: per stage (x2 upsample, 3x3 conv, BatchNorm, ReLU), then a 1x1 conv
//! to the class logits at the input resolution. Default: 64 -> 32 -> 32 channels, 22 classes.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::upsample::{Upsample2x, UpsampleMode};

/// Configuration of [`SegDecoder`].
#[derive(Config, Debug)]
pub struct SegDecoderConfig {
    /// Channels of the incoming features.
    #[config(default = 64)]
    pub in_channels: usize,
    /// Output channels of each upsampling stage (one stage per x2).
    #[config(default = "vec![32, 32]")]
    pub channels: Vec<usize>,
    /// Number of classes (CARLA: 22).
    #[config(default = 22)]
    pub num_classes: usize,
    /// Bilinear or transposed-conv upsampling.
    #[config(default = "UpsampleMode::Bilinear")]
    pub upsample: UpsampleMode,
}

/// One decoder stage.
#[derive(Module, Debug)]
pub struct SegStage {
    pub(crate) up: Upsample2x,
    pub(crate) conv: Conv2d,
    pub(crate) norm: BatchNorm,
}

/// Upsampling decoder to class logits.
#[derive(Module, Debug)]
pub struct SegDecoder {
    pub(crate) stages: Vec<SegStage>,
    pub(crate) classifier: Conv2d,
}

impl SegDecoderConfig {
    /// Builds the decoder on `device`.
    pub fn init(&self, device: &Device) -> SegDecoder {
        let mut c_in = self.in_channels;
        let mut stages = Vec::with_capacity(self.channels.len());
        for &c_out in &self.channels {
            stages.push(SegStage {
                up: Upsample2x::new(self.upsample, c_in, device),
                conv: Conv2dConfig::new([c_in, c_out], [3, 3])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device),
                norm: BatchNormConfig::new(c_out).init(device),
            });
            c_in = c_out;
        }
        SegDecoder {
            stages,
            classifier: Conv2dConfig::new([c_in, self.num_classes], [1, 1]).init(device),
        }
    }
}

impl SegDecoder {
    /// `[N,C,h,w]` -> logits `[N,classes,h*2^k,w*2^k]`.
    pub fn forward(&self, features: Tensor<4>) -> Tensor<4> {
        let mut x = features;
        for stage in &self.stages {
            x = relu(stage.norm.forward(stage.conv.forward(stage.up.forward(x))));
        }
        self.classifier.forward(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seg_decoder_restores_input_resolution_in_both_modes() {
        let device = crate::backend::default_device();
        for mode in [UpsampleMode::Bilinear, UpsampleMode::TransposedConv] {
            let decoder = SegDecoderConfig::new().with_upsample(mode).init(&device);
            let logits = decoder.forward(Tensor::zeros([2, 64, 8, 16], &device));
            assert_eq!(logits.dims(), [2, 22, 32, 64], "{mode:?}");
        }
    }
}
