//! The camera encoder: 3 conv layers (3x3, ReLU) with 2x2 max pooling after the first two, then
//! adaptive average pooling to 4x4 and a flatten: `[N,C,h,w]` -> `[N, out*16]`.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig, MaxPool2d, MaxPool2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of [`CameraEncoder`].
#[derive(Config, Debug)]
pub struct CameraEncoderConfig {
    /// Channels of the incoming (motion) features.
    #[config(default = 64)]
    pub in_channels: usize,
    /// Output channels of the three convs.
    #[config(default = "[64, 128, 128]")]
    pub channels: [usize; 3],
    /// Side of the adaptive average pooling output.
    #[config(default = 4)]
    pub pooled_size: usize,
}

impl CameraEncoderConfig {
    /// Length of the flattened output vector.
    pub fn out_features(&self) -> usize {
        self.channels[2] * self.pooled_size * self.pooled_size
    }
}

/// Motion features -> a vector per frame for the ego-motion LSTM.
#[derive(Module, Debug)]
pub struct CameraEncoder {
    pub(crate) convs: Vec<Conv2d>,
    pub(crate) pool: MaxPool2d,
    pub(crate) adaptive: AdaptiveAvgPool2d,
}

impl CameraEncoderConfig {
    /// Builds the encoder on `device`.
    pub fn init(&self, device: &Device) -> CameraEncoder {
        let mut c_in = self.in_channels;
        let mut convs = Vec::with_capacity(3);
        for &c_out in &self.channels {
            convs.push(
                Conv2dConfig::new([c_in, c_out], [3, 3])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device),
            );
            c_in = c_out;
        }
        CameraEncoder {
            convs,
            pool: MaxPool2dConfig::new([2, 2]).init(),
            adaptive: AdaptiveAvgPool2dConfig::new([self.pooled_size, self.pooled_size]).init(),
        }
    }
}

impl CameraEncoder {
    /// `[N,C,h,w]` -> `[N, channels[2] * pooled^2]`.
    pub fn forward(&self, features: Tensor<4>) -> Tensor<2> {
        let mut x = features;
        let last = self.convs.len() - 1;
        for (i, conv) in self.convs.iter().enumerate() {
            x = relu(conv.forward(x));
            if i < last {
                x = self.pool.forward(x);
            }
        }
        self.adaptive.forward(x).flatten(1, 3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_encoder_flattens_a_4x4_grid() {
        let device = crate::backend::default_device();
        let config = CameraEncoderConfig::new();
        let enc = config.init(&device);
        let out = enc.forward(Tensor::zeros([3, 64, 16, 32], &device));
        assert_eq!(out.dims(), [3, 128 * 16]);
        assert_eq!(config.out_features(), 2048);
    }
}
