//! The motion encoder: the optical flow, resized (bilinear) to the feature resolution and
//! rescaled to feature-pixel units, concatenated with the features, then one 3x3 conv + ReLU.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::upsample::resize_bilinear;

/// Configuration of [`MotionEncoder`].
#[derive(Config, Debug)]
pub struct MotionEncoderConfig {
    /// Channels of the incoming features.
    #[config(default = 64)]
    pub in_channels: usize,
    /// Output channels.
    #[config(default = 64)]
    pub out_channels: usize,
}

/// Flow + features -> motion features.
#[derive(Module, Debug)]
pub struct MotionEncoder {
    pub(crate) conv: Conv2d,
}

impl MotionEncoderConfig {
    /// Builds the encoder on `device`.
    pub fn init(&self, device: &Device) -> MotionEncoder {
        MotionEncoder {
            conv: Conv2dConfig::new([self.in_channels + 2, self.out_channels], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device),
        }
    }
}

/// Flow `[N,2,H,W]` in input pixels -> `[N,2,h,w]` in feature pixels (u scaled by w/W, v by
/// h/H), so a displacement keeps its meaning at the coarser resolution.
pub fn resize_flow(flow: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    let [_, _, height, width] = flow.dims();
    if [height, width] == size {
        return flow;
    }
    let resized = resize_bilinear(flow, size);
    let scale = Tensor::<1>::from_floats(
        [
            size[1] as f32 / width as f32,
            size[0] as f32 / height as f32,
        ],
        &resized.device(),
    )
    .reshape([1, 2, 1, 1]);
    resized * scale
}

impl MotionEncoder {
    /// `features` `[N,C,h,w]` and `flow` `[N,2,H,W]` (input pixels) -> `[N,out,h,w]`.
    pub fn forward(&self, features: Tensor<4>, flow: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = features.dims();
        let flow = resize_flow(flow, [h, w]);
        relu(self.conv.forward(Tensor::cat(vec![features, flow], 1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_encoder_keeps_feature_size() {
        let device = crate::backend::default_device();
        let enc = MotionEncoderConfig::new().init(&device);
        let out = enc.forward(
            Tensor::zeros([2, 64, 8, 16], &device),
            Tensor::zeros([2, 2, 32, 64], &device),
        );
        assert_eq!(out.dims(), [2, 64, 8, 16]);
    }

    #[test]
    fn flow_is_rescaled_to_feature_pixels() {
        let device = crate::backend::default_device();
        // A uniform flow of (u=8, v=4) input pixels at 32x64 is (2, 1) feature pixels at 8x16.
        let u = Tensor::<4>::ones([1, 1, 32, 64], &device).mul_scalar(8.0);
        let v = Tensor::<4>::ones([1, 1, 32, 64], &device).mul_scalar(4.0);
        let small = resize_flow(Tensor::cat(vec![u, v], 1), [8, 16]);
        let (vals, dims) = crate::backend::tensor_to_vec(small);
        assert_eq!(dims, [1, 2, 8, 16]);
        assert!(vals[..128].iter().all(|x| (x - 2.0).abs() < 1e-5));
        assert!(vals[128..].iter().all(|x| (x - 1.0).abs() < 1e-5));
    }
}
