//! The compute backend chosen at run time: [`BackendKind`] (`cpu`, `wgpu`, `cuda`), parsed
//! from a string, gives a burn [`Device`] or a [`BackendError`] that names the backend and what
//! was looked for.
//!
//! Cargo features only make a backend *available* (`--features wgpu`, `--features cuda`); the
//! CPU (burn-flex) stays the default. The CPU engine (`net::cpu`: `CpuEngine`, `CpuTrainer`)
//! runs on plain buffers on the CPU, so a GPU backend means burn's path:
//! `SceneFilter::step` for inference, burn autodiff for training.
//!
//! Opening a device is checked before anything runs on it: wgpu through its fallible
//! `Device::wgpu_options().init()`, CUDA by counting the devices the driver reports (cudarc
//! loads `libcuda` at run time; without it the count is 0). burn has no fallible API for the
//! first kernels on a fresh device, so a tiny probe (a sum of four ones, read back) runs inside
//! `std::panic::catch_unwind`, with the panic message kept for the error instead of printed.

use std::fmt;
use std::str::FromStr;

use burn::prelude::*;

/// A compute backend to run the network on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum BackendKind {
    /// burn-flex on the CPU (or burn-ndarray in a build with only that): the default.
    #[default]
    Cpu,
    /// burn's wgpu backend (WGSL shaders; Vulkan, Metal, DX12 or GL, whichever wgpu finds).
    Wgpu,
    /// burn's CUDA backend (cubecl-cuda; the driver is loaded at run time).
    Cuda,
}

/// Why a backend or device could not be used.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The name is none of the backends.
    #[error("unknown backend `{name}`: expected cpu (also: flex, default), wgpu or cuda")]
    Unknown {
        /// The name given.
        name: String,
    },
    /// The backend exists but this binary was built without its cargo feature.
    #[error("backend `{backend}`: built without the `{feature}` feature: rebuild with --features {feature}")]
    NotBuilt {
        /// The backend asked for.
        backend: BackendKind,
        /// The cargo feature of the model crate that compiles it in.
        feature: &'static str,
    },
    /// The backend is built in but no device answered.
    #[error("backend `{backend}`: no device found (looked for {looked_for}): {detail}")]
    NoDevice {
        /// The backend asked for.
        backend: BackendKind,
        /// What was looked for, in words.
        looked_for: String,
        /// What the backend said.
        detail: String,
    },
    /// The device opened but its first kernels failed (a panic inside burn, caught).
    #[error("backend `{backend}`: {looked_for} opened, but a first computation on it failed (a panic inside burn, caught): {detail}")]
    ProbeFailed {
        /// The backend asked for.
        backend: BackendKind,
        /// The device, in words.
        looked_for: String,
        /// The panic message.
        detail: String,
    },
}

impl BackendKind {
    /// Every backend, in the order `--help` lists them.
    pub const ALL: [BackendKind; 3] = [BackendKind::Cpu, BackendKind::Wgpu, BackendKind::Cuda];

    /// The canonical name (`cpu`, `wgpu`, `cuda`).
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Cpu => "cpu",
            BackendKind::Wgpu => "wgpu",
            BackendKind::Cuda => "cuda",
        }
    }

    /// The model crate's cargo feature that compiles the backend in.
    pub fn feature(self) -> &'static str {
        match self {
            BackendKind::Cpu => "flex",
            BackendKind::Wgpu => "wgpu",
            BackendKind::Cuda => "cuda",
        }
    }

    /// Whether this binary has the backend compiled in.
    pub fn is_built(self) -> bool {
        match self {
            BackendKind::Cpu => cfg!(any(feature = "flex", feature = "ndarray")),
            BackendKind::Wgpu => cfg!(feature = "wgpu"),
            BackendKind::Cuda => cfg!(feature = "cuda"),
        }
    }

    /// Whether this is the CPU (where the fast paths apply).
    pub fn is_cpu(self) -> bool {
        self == BackendKind::Cpu
    }

    /// The backends compiled into this binary, by name (`cpu, wgpu`).
    pub fn built_names() -> String {
        Self::ALL
            .iter()
            .filter(|k| k.is_built())
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The name with the CPU backend's build details (`flex+x86-v4`), for logs and reports.
    pub fn describe(self) -> String {
        match self {
            BackendKind::Cpu => cpu_backend_name().to_string(),
            other => other.name().to_string(),
        }
    }

    /// The first device of this backend (device index 0), opened and probed.
    pub fn device(self) -> Result<Device, BackendError> {
        self.device_at(0)
    }

    /// Device `index` of this backend, opened and probed. The CPU has one device (index 0).
    /// For wgpu, index 0 is wgpu's default adapter (a high-power GPU first; the environment
    /// variable `CUBECL_WGPU_DEFAULT_DEVICE`, e.g. `Cpu` or `DiscreteGpu(1)`, overrides it) and
    /// index i > 0 the i-th adapter burn enumerates; for CUDA, the driver's device `index`.
    /// Opening the same device twice in a process gives the same device.
    pub fn device_at(self, index: usize) -> Result<Device, BackendError> {
        if !self.is_built() {
            return Err(BackendError::NotBuilt {
                backend: self,
                feature: self.feature(),
            });
        }
        match self {
            BackendKind::Cpu => {
                if index != 0 {
                    return Err(BackendError::NoDevice {
                        backend: self,
                        looked_for: format!("CPU device {index}"),
                        detail:
                            "the CPU backend has one device, 0 (its threads: RAYON_NUM_THREADS)"
                                .into(),
                    });
                }
                Ok(cpu_device())
            }
            BackendKind::Wgpu => wgpu_device(index),
            BackendKind::Cuda => cuda_device(index),
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for BackendKind {
    type Err = BackendError;

    /// `cpu`, `flex`, `default` (and the CPU build names `flex+x86-v4`, `ndarray`, which
    /// older run configs hold) are the CPU; `wgpu`; `cuda`. Case-insensitive.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "cpu" | "flex" | "default" | "flex+x86-v4" | "ndarray" => Ok(BackendKind::Cpu),
            "wgpu" => Ok(BackendKind::Wgpu),
            "cuda" => Ok(BackendKind::Cuda),
            _ => Err(BackendError::Unknown { name: s.into() }),
        }
    }
}

/// A device list (`0,1`) for data-parallel training: the indices, in order, without repeats.
pub fn parse_device_indices(s: &str) -> Result<Vec<usize>, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let i: usize = part
            .parse()
            .map_err(|_| format!("`{part}` in `{s}` is not a device index (e.g. 0,1)"))?;
        out.push(i);
    }
    if let Some(i) = repeated_device(&out) {
        return Err(format!("device {i} is listed twice in `{s}`"));
    }
    if out.is_empty() {
        return Err(format!("`{s}` names no device (e.g. 0 or 0,1)"));
    }
    Ok(out)
}

/// The first device index `indices` lists twice, if any.
pub fn repeated_device(indices: &[usize]) -> Option<usize> {
    indices
        .iter()
        .enumerate()
        .find(|(i, d)| indices[..*i].contains(d))
        .map(|(_, &d)| d)
}

/// Opened devices, so a second request for one returns it (wgpu refuses a second `init` of
/// the same adapter).
#[cfg(any(feature = "wgpu", feature = "cuda"))]
static OPENED: std::sync::Mutex<Vec<(BackendKind, usize, Device)>> =
    std::sync::Mutex::new(Vec::new());

#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn cached(kind: BackendKind, index: usize) -> Option<Device> {
    OPENED
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .find(|(k, i, _)| *k == kind && *i == index)
        .map(|(_, _, d)| d.clone())
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn remember(kind: BackendKind, index: usize, device: &Device) {
    OPENED
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((kind, index, device.clone()));
}

#[cfg(any(feature = "wgpu", feature = "cuda"))]
thread_local! {
    static QUIET_PANICS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f`, turning a panic into its message. While it runs, this thread's panic messages
/// are not printed (a hook installed once delegates every other panic to the previous hook).
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn catch_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET_PANICS.with(|q| q.get()) {
                previous(info);
            }
        }));
    });
    QUIET_PANICS.with(|q| q.set(true));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    QUIET_PANICS.with(|q| q.set(false));
    result.map_err(|payload| panic_message(payload.as_ref()))
}

/// The message of a caught panic (`std::panic::catch_unwind`'s error).
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic without a message".into())
}

/// A first computation on `device`, read back: catches backends that open but cannot run.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn probe(device: &Device) -> Result<(), String> {
    let sum = catch_panic(|| Tensor::<1>::ones([4], device).sum().into_scalar::<f32>())?;
    if sum != 4.0 {
        return Err(format!("the probe summed four ones to {sum}"));
    }
    Ok(())
}

/// `device` once its probe ran, remembered as device `index` of `kind`.
#[cfg(any(feature = "wgpu", feature = "cuda"))]
fn probed(
    kind: BackendKind,
    index: usize,
    looked_for: String,
    device: Device,
) -> Result<Device, BackendError> {
    probe(&device).map_err(|detail| BackendError::ProbeFailed {
        backend: kind,
        looked_for,
        detail,
    })?;
    remember(kind, index, &device);
    Ok(device)
}

#[cfg(feature = "wgpu")]
fn wgpu_device(index: usize) -> Result<Device, BackendError> {
    use burn::tensor::{DeviceKind, DeviceType};
    let kind = BackendKind::Wgpu;
    if let Some(device) = cached(kind, index) {
        return Ok(device);
    }
    let looked_for = if index == 0 {
        "wgpu's default adapter (any graphics API wgpu was built with: Vulkan, Metal, DX12, GL; \
         CUBECL_WGPU_DEFAULT_DEVICE overrides the choice)"
            .to_string()
    } else {
        format!("wgpu adapter {index} of those burn enumerates")
    };
    let no_device = |detail: String| BackendError::NoDevice {
        backend: kind,
        looked_for: looked_for.clone(),
        detail,
    };
    let device = if index == 0 {
        match catch_panic(|| {
            Device::wgpu_options()
                .device_kind(DeviceKind::DefaultDevice)
                .init()
        }) {
            Ok(Ok(device)) => device,
            Ok(Err(e)) => {
                return Err(no_device(format!(
                    "{e} (on Linux without a GPU, Mesa's lavapipe, Debian package \
                     mesa-vulkan-drivers, is a Vulkan driver on the CPU)"
                )))
            }
            Err(panic) => return Err(no_device(format!("a panic inside wgpu, caught: {panic}"))),
        }
    } else {
        let all = catch_panic(|| Device::enumerate(DeviceType::Wgpu).into_vec())
            .map_err(|p| no_device(format!("enumerating adapters panicked (caught): {p}")))?;
        let found = all.len();
        all.into_iter()
            .nth(index)
            .ok_or_else(|| no_device(format!("{found} adapter(s) found")))?
    };
    probed(kind, index, looked_for, device)
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device(_index: usize) -> Result<Device, BackendError> {
    unreachable!("checked by BackendKind::is_built")
}

#[cfg(feature = "cuda")]
fn cuda_device(index: usize) -> Result<Device, BackendError> {
    use burn::tensor::DeviceType;
    let kind = BackendKind::Cuda;
    if let Some(device) = cached(kind, index) {
        return Ok(device);
    }
    let looked_for = format!(
        "CUDA device {index} through the NVIDIA driver (libcuda.so, loaded at run time; \
         CUDA_VISIBLE_DEVICES limits what it shows)"
    );
    let found = catch_panic(|| Device::enumerate(DeviceType::Cuda).len()).map_err(|p| {
        BackendError::NoDevice {
            backend: kind,
            looked_for: looked_for.clone(),
            detail: format!("asking the driver panicked (caught): {p}"),
        }
    })?;
    if index >= found {
        return Err(BackendError::NoDevice {
            backend: kind,
            looked_for,
            detail: if found == 0 {
                "the driver reports no CUDA device (or libcuda.so is not installed)".into()
            } else {
                format!("the driver reports {found} device(s), 0 to {}", found - 1)
            },
        });
    }
    let device = Device::cuda(index);
    probed(kind, index, looked_for, device)
}

#[cfg(not(feature = "cuda"))]
fn cuda_device(_index: usize) -> Result<Device, BackendError> {
    unreachable!("checked by BackendKind::is_built")
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_to_backends_and_unknown_ones_are_refused() {
        for (s, k) in [
            ("cpu", BackendKind::Cpu),
            ("flex", BackendKind::Cpu),
            ("default", BackendKind::Cpu),
            ("flex+x86-v4", BackendKind::Cpu),
            ("WGPU", BackendKind::Wgpu),
            ("cuda", BackendKind::Cuda),
        ] {
            assert_eq!(s.parse::<BackendKind>().unwrap(), k, "{s}");
        }
        for k in BackendKind::ALL {
            assert_eq!(k.name().parse::<BackendKind>().unwrap(), k);
        }
        let err = "tpu".parse::<BackendKind>().unwrap_err().to_string();
        assert!(err.contains("`tpu`") && err.contains("wgpu"), "{err}");
    }

    #[test]
    fn the_cpu_is_the_default_and_runs() {
        assert_eq!(BackendKind::default(), BackendKind::Cpu);
        let device = BackendKind::Cpu.device().unwrap();
        let sum = Tensor::<1>::ones([4], &device).sum().into_scalar::<f32>();
        assert_eq!(sum, 4.0);
        let err = BackendKind::Cpu.device_at(1).unwrap_err().to_string();
        assert!(err.contains("CPU device 1"), "{err}");
    }

    #[test]
    fn a_backend_not_built_in_says_which_feature_to_build() {
        for k in [BackendKind::Wgpu, BackendKind::Cuda] {
            if k.is_built() {
                continue;
            }
            let err = k.device().unwrap_err().to_string();
            assert_eq!(
                err,
                format!(
                    "backend `{k}`: built without the `{k}` feature: rebuild with --features {k}"
                )
            );
        }
    }

    #[test]
    fn device_lists_parse() {
        assert_eq!(parse_device_indices("0,1").unwrap(), vec![0, 1]);
        assert_eq!(parse_device_indices(" 2 ").unwrap(), vec![2]);
        assert!(parse_device_indices("0,0").unwrap_err().contains("twice"));
        assert!(parse_device_indices("a").is_err());
        assert!(parse_device_indices("").is_err());
    }
}
