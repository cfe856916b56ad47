//! The default compute device and the bridge between plain `Vec<f32>` buffers and burn
//! tensors, so other crates need not know burn's API.
//!
//! The default device is the CPU (burn-flex; burn-ndarray in a build with only that feature):
//! the GPU features (`wgpu`, `cuda`) only make those backends available, chosen at run time
//! with [`crate::device::BackendKind`]. A build with no CPU backend falls back to CUDA, then
//! wgpu. `flex` is the default feature (it measured fastest on the CPUs here, see
//! `model/NETWORK.md`).

use burn::prelude::*;

use crate::error::{ModelError, Result};

/// The CPU device: burn-flex, or burn-ndarray in a build without `flex`.
pub fn cpu_device() -> Device {
    #[cfg(feature = "flex")]
    {
        Device::flex()
    }
    #[cfg(all(feature = "ndarray", not(feature = "flex")))]
    #[allow(deprecated)] // burn-ndarray is kept available as the design names it
    {
        Device::ndarray()
    }
    #[cfg(not(any(feature = "flex", feature = "ndarray")))]
    {
        default_device()
    }
}

/// The CPU backend's name with its build details (`flex+x86-v4`, `flex`, `ndarray`).
pub fn cpu_backend_name() -> &'static str {
    if cfg!(feature = "flex") {
        if cfg!(feature = "x86-v4") {
            "flex+x86-v4"
        } else {
            "flex"
        }
    } else if cfg!(feature = "ndarray") {
        "ndarray"
    } else {
        "none"
    }
}

/// The device the crate runs on by default: the CPU where one is built in.
pub fn default_device() -> Device {
    #[cfg(any(feature = "flex", feature = "ndarray"))]
    {
        cpu_device()
    }
    #[cfg(all(feature = "cuda", not(any(feature = "flex", feature = "ndarray"))))]
    {
        Device::cuda(0)
    }
    #[cfg(all(
        feature = "wgpu",
        not(any(feature = "cuda", feature = "flex", feature = "ndarray"))
    ))]
    {
        Device::wgpu(Default::default())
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

/// The name of the default device's backend, for benchmark output and logs.
pub fn backend_name() -> &'static str {
    if cfg!(any(feature = "flex", feature = "ndarray")) {
        cpu_backend_name()
    } else if cfg!(feature = "cuda") {
        "cuda"
    } else if cfg!(feature = "wgpu") {
        "wgpu"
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
