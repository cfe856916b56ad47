//! The depth decoder: per stage (x2 upsample, 3x3 conv, ReLU), then a 3x3 conv to one channel at
//! the input resolution, made positive metres by `exp` (log-depth output, clamped to
//! [`MIN_DEPTH_M`, `MAX_DEPTH_M`]).
//!
//! Why exp: the depth loss is an L1 on log-depth, so a log-space output has a gradient of the
//! same size for near and far pixels; softplus would learn far depths (CARLA: up to 1000 m)
//! slowly.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::upsample::{Upsample2x, UpsampleMode};

/// The smallest depth the decoder can output, metres.
pub const MIN_DEPTH_M: f32 = 1e-3;
/// The largest depth the decoder can output, metres (CARLA's far plane).
pub const MAX_DEPTH_M: f32 = 1000.0;

/// Configuration of [`DepthDecoder`].
#[derive(Config, Debug)]
pub struct DepthDecoderConfig {
    /// Channels of the incoming features.
    #[config(default = 64)]
    pub in_channels: usize,
    /// Output channels of each upsampling stage (one stage per x2).
    #[config(default = "vec![32, 32]")]
    pub channels: Vec<usize>,
    /// Bilinear or transposed-conv upsampling.
    #[config(default = "UpsampleMode::Bilinear")]
    pub upsample: UpsampleMode,
}

/// One decoder stage.
#[derive(Module, Debug)]
pub struct DepthStage {
    pub(crate) up: Upsample2x,
    pub(crate) conv: Conv2d,
}

/// Upsampling decoder to metric depth.
#[derive(Module, Debug)]
pub struct DepthDecoder {
    pub(crate) stages: Vec<DepthStage>,
    pub(crate) head: Conv2d,
}

impl DepthDecoderConfig {
    /// Builds the decoder on `device`.
    pub fn init(&self, device: &Device) -> DepthDecoder {
        let mut c_in = self.in_channels;
        let mut stages = Vec::with_capacity(self.channels.len());
        for &c_out in &self.channels {
            stages.push(DepthStage {
                up: Upsample2x::new(self.upsample, c_in, device),
                conv: Conv2dConfig::new([c_in, c_out], [3, 3])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device),
            });
            c_in = c_out;
        }
        DepthDecoder {
            stages,
            head: Conv2dConfig::new([c_in, 1], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
        }
    }
}

impl DepthDecoder {
    /// `[N,C,h,w]` -> depth in metres `[N,1,h*2^k,w*2^k]`, within [MIN_DEPTH_M, MAX_DEPTH_M].
    pub fn forward(&self, features: Tensor<4>) -> Tensor<4> {
        let mut x = features;
        for stage in &self.stages {
            x = relu(stage.conv.forward(stage.up.forward(x)));
        }
        self.head
            .forward(x)
            .clamp(MIN_DEPTH_M.ln(), MAX_DEPTH_M.ln())
            .exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_is_positive_metres_at_input_resolution() {
        let device = crate::backend::default_device();
        for mode in [UpsampleMode::Bilinear, UpsampleMode::TransposedConv] {
            let decoder = DepthDecoderConfig::new().with_upsample(mode).init(&device);
            let x = Tensor::random([1, 64, 8, 16], burn::tensor::Distribution::Default, &device);
            let depth = decoder.forward(x);
            assert_eq!(depth.dims(), [1, 1, 32, 64]);
            let min = depth.clone().min().into_scalar::<f32>();
            let max = depth.max().into_scalar::<f32>();
            assert!(
                min >= MIN_DEPTH_M * 0.999 && max <= MAX_DEPTH_M * 1.001,
                "{min} {max}"
            );
        }
    }
}
