//! The compute backend, chosen at build time by cargo feature, and the bridge between plain
//! `Vec<f32>` buffers and burn tensors, so other crates need not know burn's API.
//!
//! Priority when several features are on: `cuda`, `wgpu`, `flex`, `ndarray`. `flex` is the
//! default (it measured fastest on the CPUs here, see `model/README.md`).

use burn::prelude::*;

use crate::error::{ModelError, Result};

/// The device the crate runs on by default: the backend selected by cargo feature.
pub fn default_device() -> Device {
    #[cfg(feature = "cuda")]
    {
        Device::cuda(0)
    }
    #[cfg(all(feature = "wgpu", not(feature = "cuda")))]
    {
        Device::wgpu(Default::default())
    }
    #[cfg(all(feature = "flex", not(any(feature = "cuda", feature = "wgpu"))))]
    {
        Device::flex()
    }
    #[cfg(all(
        feature = "ndarray",
        not(any(feature = "cuda", feature = "wgpu", feature = "flex"))
    ))]
    #[allow(deprecated)] // burn-ndarray is kept available as the design names it
    {
        Device::ndarray()
    }
    #[cfg(not(any(
        feature = "cuda",
        feature = "wgpu",
        feature = "flex",
        feature = "ndarray"
    )))]
    {
        Device::default()
    }
}

/// The name of the default backend, for benchmark output and logs.
pub fn backend_name() -> &'static str {
    if cfg!(feature = "cuda") {
        "cuda"
    } else if cfg!(feature = "wgpu") {
        "wgpu"
    } else if cfg!(feature = "flex") {
        if cfg!(feature = "x86-v4") {
            "flex+x86-v4"
        } else {
            "flex"
        }
    } else if cfg!(feature = "ndarray") {
        "ndarray"
    } else {
        "default"
    }
}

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
