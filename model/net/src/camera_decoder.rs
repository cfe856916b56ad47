//! The camera decoder: 2 linear layers with a ReLU between, to the 6-DoF relative motion of the
//! camera (translation in metres, then axis-angle rotation in radians).

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of [`CameraDecoder`].
#[derive(Config, Debug)]
pub struct CameraDecoderConfig {
    /// Input size (ego-motion output).
    #[config(default = 256)]
    pub in_features: usize,
    /// Hidden size.
    #[config(default = 128)]
    pub hidden: usize,
}

/// Linear, ReLU, Linear -> `[.., 6]`.
#[derive(Module, Debug)]
pub struct CameraDecoder {
    pub(crate) hidden: Linear,
    pub(crate) out: Linear,
}

impl CameraDecoderConfig {
    /// Builds the decoder on `device`.
    pub fn init(&self, device: &Device) -> CameraDecoder {
        CameraDecoder {
            hidden: LinearConfig::new(self.in_features, self.hidden).init(device),
            out: LinearConfig::new(self.hidden, 6).init(device),
        }
    }
}

impl CameraDecoder {
    /// `[..., in]` -> `[..., 6]` (tx, ty, tz in m; rx, ry, rz axis-angle in rad).
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.out.forward(relu(self.hidden.forward(x)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_decoder_outputs_six_dof() {
        let device = crate::backend::default_device();
        let dec = CameraDecoderConfig::new().init(&device);
        assert_eq!(
            dec.forward(Tensor::<3>::zeros([2, 5, 256], &device)).dims(),
            [2, 5, 6]
        );
        assert_eq!(
            dec.forward(Tensor::<2>::zeros([2, 256], &device)).dims(),
            [2, 6]
        );
    }
}
