//! The ego-motion filter: burn's `nn::Lstm` over the sequence of camera-encoder vectors (or
//! stepped one frame at a time with an explicit state), then a linear layer.

use burn::nn::{Linear, LinearConfig, Lstm, LstmConfig, LstmState};
use burn::prelude::*;

/// Configuration of [`EgoMotion`].
#[derive(Config, Debug)]
pub struct EgoMotionConfig {
    /// Length of the input vector (camera encoder output).
    #[config(default = 2048)]
    pub in_features: usize,
    /// LSTM hidden size.
    #[config(default = 256)]
    pub hidden: usize,
    /// Output size of the linear layer after the LSTM.
    #[config(default = 256)]
    pub out_features: usize,
}

/// LSTM + linear.
#[derive(Module, Debug)]
pub struct EgoMotion {
    pub(crate) lstm: Lstm,
    pub(crate) linear: Linear,
}

impl EgoMotionConfig {
    /// Builds the module on `device`.
    pub fn init(&self, device: &Device) -> EgoMotion {
        EgoMotion {
            lstm: LstmConfig::new(self.in_features, self.hidden, true).init(device),
            linear: LinearConfig::new(self.hidden, self.out_features).init(device),
        }
    }
}

impl EgoMotion {
    /// Whole sequence: `[B,T,F]` -> `[B,T,out]`, starting from the zero state.
    pub fn forward_sequence(&self, inputs: Tensor<3>) -> Tensor<3> {
        let (hidden, _) = self.lstm.forward(inputs, None);
        self.linear.forward(hidden)
    }

    /// One frame: `[B,F]` and the previous state (zero when `None`) -> `[B,out]` and the new
    /// state.
    pub fn step(&self, input: Tensor<2>, state: Option<LstmState<2>>) -> (Tensor<2>, LstmState<2>) {
        let [batch, features] = input.dims();
        let (hidden, state) = self
            .lstm
            .forward(input.reshape([batch, 1, features]), state);
        let [_, _, h] = hidden.dims();
        (self.linear.forward(hidden.reshape([batch, h])), state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn stepping_matches_the_sequence() {
        let device = crate::backend::default_device();
        let ego = EgoMotionConfig::new()
            .with_in_features(10)
            .with_hidden(6)
            .with_out_features(4)
            .init(&device);
        let x = Tensor::<3>::random([2, 3, 10], Distribution::Default, &device);
        let seq = ego.forward_sequence(x.clone());
        assert_eq!(seq.dims(), [2, 3, 4]);
        let mut state = None;
        for t in 0..3 {
            let xt = x.clone().slice(s![.., t, ..]).reshape([2, 10]);
            let (out, next) = ego.step(xt, state);
            state = Some(next);
            let expected = seq.clone().slice(s![.., t, ..]).reshape([2, 4]);
            let diff = (out - expected).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-5, "t={t}: {diff}");
        }
    }
}
