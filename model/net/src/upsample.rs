//! The x2 upsampling step shared by both decoders: bilinear interpolation (half-pixel centres,
//! PyTorch's `align_corners=False`) or a learned 2x2 transposed convolution, by config.

use burn::nn::conv::{ConvTranspose2d, ConvTranspose2dConfig};
use burn::prelude::*;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

/// How a decoder doubles its resolution.
#[derive(Config, Debug, PartialEq, Eq, Copy)]
pub enum UpsampleMode {
    /// Bilinear interpolation, align_corners false (as PyTorch's default).
    Bilinear,
    /// ConvTranspose2d with kernel 2, stride 2, keeping the channel count.
    TransposedConv,
}

/// Doubles height and width of `[N,C,h,w]`.
#[derive(Module, Debug)]
pub struct Upsample2x {
    /// Present in transposed-conv mode, absent for bilinear.
    pub(crate) transposed: Option<ConvTranspose2d>,
}

impl Upsample2x {
    /// An upsampler for `channels` channels in `mode`.
    pub fn new(mode: UpsampleMode, channels: usize, device: &Device) -> Self {
        let transposed = match mode {
            UpsampleMode::Bilinear => None,
            UpsampleMode::TransposedConv => Some(
                ConvTranspose2dConfig::new([channels, channels], [2, 2])
                    .with_stride([2, 2])
                    .init(device),
            ),
        };
        Self { transposed }
    }

    /// `[N,C,h,w]` -> `[N,C,2h,2w]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match &self.transposed {
            Some(conv) => conv.forward(x),
            None => {
                let [_, _, h, w] = x.dims();
                if autodiff_off_cpu(&x) {
                    bilinear_2x_by_ops(x)
                } else {
                    resize_bilinear(x, [2 * h, 2 * w])
                }
            }
        }
    }
}

/// Whether `x` is on an autodiff device other than the CPU: burn-cubecl 0.22.1 (wgpu, CUDA)
/// has no bilinear interpolate backward ("Bilinear interpolation backward is not supported by
/// JIT backend"), so training there takes [`bilinear_2x_by_ops`].
fn autodiff_off_cpu(x: &Tensor<4>) -> bool {
    let device = x.device();
    device.is_autodiff() && device.without_autodiff() != crate::backend::cpu_device()
}

/// The x2 bilinear upsample with half-pixel centres from slices, sums and a reshape, which
/// every backend differentiates: output `2i` is `0.75 x[i] + 0.25 x[i-1]`, output `2i+1` is
/// `0.75 x[i] + 0.25 x[i+1]`, the edges replicated (as PyTorch's `align_corners=False`).
fn bilinear_2x_by_ops(x: Tensor<4>) -> Tensor<4> {
    double_axis(double_axis(x, 2), 3)
}

fn double_axis(x: Tensor<4>, dim: usize) -> Tensor<4> {
    let dims = x.dims();
    let n = dims[dim];
    let mut out = dims;
    out[dim] = 2 * n;
    if n == 1 {
        return Tensor::cat(vec![x.clone(), x], dim);
    }
    let prev = Tensor::cat(
        vec![x.clone().narrow(dim, 0, 1), x.clone().narrow(dim, 0, n - 1)],
        dim,
    );
    let next = Tensor::cat(
        vec![
            x.clone().narrow(dim, 1, n - 1),
            x.clone().narrow(dim, n - 1, 1),
        ],
        dim,
    );
    let even = x.clone().mul_scalar(0.75) + prev.mul_scalar(0.25);
    let odd = x.mul_scalar(0.75) + next.mul_scalar(0.25);
    Tensor::stack::<5>(vec![even, odd], dim + 1).reshape(out)
}

/// Bilinear resize of `[N,C,h,w]` to `size` with half-pixel centres (PyTorch
/// `align_corners=False`; burn's own default is align_corners true).
pub fn resize_bilinear(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    let mut options = InterpolateOptions::new(InterpolateMode::Bilinear).with_align_corners(false);
    options.output_size = Some(size);
    interpolate(x, options)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_modes_double_the_size() {
        let device = crate::backend::default_device();
        for mode in [UpsampleMode::Bilinear, UpsampleMode::TransposedConv] {
            let up = Upsample2x::new(mode, 3, &device);
            let y = up.forward(Tensor::zeros([1, 3, 4, 5], &device));
            assert_eq!(y.dims(), [1, 3, 8, 10], "{mode:?}");
        }
    }

    #[test]
    fn the_upsample_by_ops_equals_interpolate() {
        let device = crate::backend::default_device();
        for [h, w] in [[1, 1], [3, 5], [8, 16]] {
            let x = Tensor::<4>::random([2, 3, h, w], burn::tensor::Distribution::Default, &device);
            let a = resize_bilinear(x.clone(), [2 * h, 2 * w]);
            let b = bilinear_2x_by_ops(x);
            let d = (a - b).abs().max().into_scalar::<f32>();
            assert!(d < 1e-6, "{h}x{w}: {d}");
        }
    }

    #[test]
    fn bilinear_uses_half_pixel_centres() {
        // PyTorch: F.interpolate([[0, 1]], size=4, mode='bilinear', align_corners=False)
        // gives [0, 0.25, 0.75, 1] along the width.
        let device = crate::backend::default_device();
        let x = Tensor::<4>::from_floats([[[[0.0, 1.0]]]], &device);
        let y = resize_bilinear(x, [1, 4]);
        let (v, _) = crate::backend::tensor_to_vec(y);
        let expected = [0.0, 0.25, 0.75, 1.0];
        for (a, b) in v.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{v:?}");
        }
    }
}
