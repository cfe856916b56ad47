//! The geometric filter: a ConvLSTM cell. One 3x3 convolution over concat(input, h) gives the
//! four gates (i, f, g, o) at once; h and c start at zero for each sequence.
//!
//! burn-nn 0.22 has no ConvLSTM, so the cell is written here, in the PyTorch original's layout:
//! gate channels are ordered i, f, g, o.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::PaddingConfig2d;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, tanh};

/// Configuration of [`ConvLstmCell`].
#[derive(Config, Debug)]
pub struct ConvLstmConfig {
    /// Channels of the input features.
    #[config(default = 64)]
    pub in_channels: usize,
    /// Channels of h and c.
    #[config(default = 64)]
    pub hidden_channels: usize,
    /// Square kernel size of the gate convolution (odd, so "same" padding keeps the size).
    #[config(default = 3)]
    pub kernel_size: usize,
}

/// The recurrent state of a ConvLSTM: hidden `h` and cell `c`, each `[B,hidden,h,w]`.
#[derive(Clone, Debug)]
pub struct ConvLstmState {
    /// Hidden state h.
    pub hidden: Tensor<4>,
    /// Cell state c.
    pub cell: Tensor<4>,
}

impl ConvLstmState {
    /// The zero state for `batch` sequences of `hidden` channels at `[height, width]`.
    pub fn zeros(
        batch: usize,
        hidden: usize,
        height: usize,
        width: usize,
        device: &Device,
    ) -> Self {
        let z = Tensor::zeros([batch, hidden, height, width], device);
        Self {
            hidden: z.clone(),
            cell: z,
        }
    }
}

/// ConvLSTM cell with one gate convolution.
#[derive(Module, Debug)]
pub struct ConvLstmCell {
    pub(crate) gates: Conv2d,
    pub(crate) hidden_channels: usize,
}

impl ConvLstmConfig {
    /// Builds the cell on `device`.
    pub fn init(&self, device: &Device) -> ConvLstmCell {
        let pad = self.kernel_size / 2;
        ConvLstmCell {
            gates: Conv2dConfig::new(
                [
                    self.in_channels + self.hidden_channels,
                    4 * self.hidden_channels,
                ],
                [self.kernel_size, self.kernel_size],
            )
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .init(device),
            hidden_channels: self.hidden_channels,
        }
    }
}

impl ConvLstmCell {
    /// Channels of h and c.
    pub fn hidden_channels(&self) -> usize {
        self.hidden_channels
    }

    /// One step: `input` `[B,C,h,w]` and the previous state (zeros when `None`) give the new
    /// state; its `hidden` is the cell's output.
    pub fn forward(&self, input: Tensor<4>, state: Option<ConvLstmState>) -> ConvLstmState {
        let [batch, _, height, width] = input.dims();
        let state = state.unwrap_or_else(|| {
            ConvLstmState::zeros(batch, self.hidden_channels, height, width, &input.device())
        });
        let gates = self
            .gates
            .forward(Tensor::cat(vec![input, state.hidden], 1));
        let mut chunks = gates.chunk(4, 1).into_iter();
        let mut next = || {
            chunks
                .next()
                .expect("the gate conv has 4 * hidden channels")
        };
        let (i, f, g, o) = (
            sigmoid(next()),
            sigmoid(next()),
            tanh(next()),
            sigmoid(next()),
        );
        let cell = f * state.cell + i * g;
        let hidden = o * tanh(cell.clone());
        ConvLstmState { hidden, cell }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conv_lstm_keeps_spatial_size_and_sets_hidden_channels() {
        let device = crate::backend::default_device();
        let cell = ConvLstmConfig::new()
            .with_in_channels(8)
            .with_hidden_channels(5)
            .init(&device);
        let x = Tensor::random([2, 8, 8, 16], burn::tensor::Distribution::Default, &device);
        let s1 = cell.forward(x.clone(), None);
        assert_eq!(s1.hidden.dims(), [2, 5, 8, 16]);
        assert_eq!(s1.cell.dims(), [2, 5, 8, 16]);
        let s2 = cell.forward(x, Some(s1.clone()));
        // The state carries memory: a second step from s1 differs from a first step.
        let diff = (s2.hidden - s1.hidden).abs().max().into_scalar::<f32>();
        assert!(diff > 0.0);
    }

    #[test]
    fn conv_lstm_hidden_is_bounded_by_one() {
        let device = crate::backend::default_device();
        let cell = ConvLstmConfig::new()
            .with_in_channels(3)
            .with_hidden_channels(4)
            .init(&device);
        let x = Tensor::<4>::ones([1, 3, 4, 4], &device).mul_scalar(50.0);
        let s = cell.forward(x, None);
        let max = s.hidden.abs().max().into_scalar::<f32>();
        assert!(max <= 1.0, "h = o * tanh(c) is within [-1, 1], got {max}");
    }
}
