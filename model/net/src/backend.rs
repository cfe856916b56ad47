//! The bridge between plain `Vec<f32>` buffers and burn tensors (and, re-exported from
//! [`crate::device`], the default device), so other crates need not know burn's API.
//!
//! The default device is the CPU (burn-flex; burn-ndarray in a build with only that feature):
//! the GPU features (`wgpu`, `cuda`) only make those backends available, chosen at run time
//! with [`crate::device::BackendKind`]. A build with no CPU backend falls back to CUDA, then
//! wgpu. `flex` is the default feature (it measured fastest on the CPUs here, see
//! `model/NETWORK.md`).

use burn::prelude::*;

use crate::error::{ModelError, Result};

pub use crate::device::{backend_name, cpu_backend_name, cpu_device, default_device};

fn check_len(name: &'static str, len: usize, shape: &[usize]) -> Result<()> {
    let needed: usize = shape.iter().product();
    if len != needed {
        return Err(ModelError::DataLength {
            name,
            len,
            shape: shape.to_vec(),
            needed,
        });
    }
    Ok(())
}

/// A float tensor of `shape` from row-major values; `name` labels the error if they do not fit.
pub fn tensor_from_vec<const D: usize>(
    name: &'static str,
    values: Vec<f32>,
    shape: [usize; D],
    device: &Device,
) -> Result<Tensor<D>> {
    check_len(name, values.len(), &shape)?;
    Ok(Tensor::from_data(TensorData::new(values, shape), device))
}

/// An integer tensor (class ids) of `shape` from row-major values.
pub fn int_tensor_from_vec<const D: usize>(
    name: &'static str,
    values: Vec<i64>,
    shape: [usize; D],
    device: &Device,
) -> Result<Tensor<D, Int>> {
    check_len(name, values.len(), &shape)?;
    Ok(Tensor::from_data(TensorData::new(values, shape), device))
}

/// The values of a float tensor, row-major, with its shape.
pub fn tensor_to_vec<const D: usize>(tensor: Tensor<D>) -> (Vec<f32>, [usize; D]) {
    let dims = tensor.dims();
    let values = tensor
        .into_data()
        .try_into_vec_as::<f32>()
        .expect("a float tensor reads back as f32");
    (values, dims)
}

/// The values of an integer tensor, row-major, with its shape.
pub fn int_tensor_to_vec<const D: usize>(tensor: Tensor<D, Int>) -> (Vec<i64>, [usize; D]) {
    let dims = tensor.dims();
    let values = tensor
        .into_data()
        .try_into_vec_as::<i64>()
        .expect("an int tensor reads back as i64");
    (values, dims)
}
