//! The image encoder: blocks of (3x3 conv, ReLU, 2x2 max pool), by default
//! [B,3,256,512] -> [B,64,64,128] with two blocks of 32 and 64 channels.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of [`Encoder`].
#[derive(Config, Debug)]
pub struct EncoderConfig {
    /// Input channels (RGB).
    #[config(default = 3)]
    pub in_channels: usize,
    /// Output channels of each block; each block halves height and width.
    #[config(default = "vec![32, 64]")]
    pub channels: Vec<usize>,
}

/// Conv + ReLU + MaxPool blocks.
#[derive(Module, Debug)]
pub struct Encoder {
    pub(crate) convs: Vec<Conv2d>,
    pub(crate) pool: MaxPool2d,
}

impl EncoderConfig {
    /// Builds the encoder on `device`.
    pub fn init(&self, device: &Device) -> Encoder {
        let mut convs = Vec::with_capacity(self.channels.len());
        let mut c_in = self.in_channels;
        for &c_out in &self.channels {
            convs.push(
                Conv2dConfig::new([c_in, c_out], [3, 3])
                    .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                    .init(device),
            );
            c_in = c_out;
        }
        Encoder {
            convs,
            pool: MaxPool2dConfig::new([2, 2]).init(),
        }
    }

    /// Channels of the encoder output.
    pub fn out_channels(&self) -> usize {
        self.channels.last().copied().unwrap_or(self.in_channels)
    }

    /// The factor by which the encoder shrinks height and width.
    pub fn downsampling(&self) -> usize {
        1 << self.channels.len()
    }
}

impl Encoder {
    /// `[N,3,H,W]` -> `[N,C,H/2^k,W/2^k]` for `k` blocks.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let mut x = images;
        for conv in &self.convs {
            x = self.pool.forward(relu(conv.forward(x)));
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoder_shrinks_by_four_with_two_blocks() {
        let device = crate::backend::default_device();
        let config = EncoderConfig::new();
        let encoder = config.init(&device);
        let out = encoder.forward(Tensor::zeros([2, 3, 32, 64], &device));
        assert_eq!(out.dims(), [2, 64, 8, 16]);
        assert_eq!(config.downsampling(), 4);
        assert_eq!(config.out_channels(), 64);
    }
}
