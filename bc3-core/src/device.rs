//! Run-time backend choice: a name (`flex`, `ndarray`, `wgpu`, `cuda:1`) becomes a burn
//! [`Device`] with autodiff.
//!
//! The CPU backends are built by default (NdArray behind the default `ndarray` feature, which
//! only the GPU test stage turns off); the GPU ones are cargo features (`--features wgpu`,
//! `--features cuda`), so the default build neither compiles nor waits for them. Every module
//! takes the device it is given, so choosing a GPU never changes the code that runs on it.

use burn::tensor::Device;

/// The backends this build carries; a GPU name takes an optional `:N` adapter index.
pub const DEVICE_NAMES: &[&str] = &[
    "flex",
    #[cfg(feature = "ndarray")]
    "ndarray",
    #[cfg(feature = "wgpu")]
    "wgpu",
    #[cfg(feature = "cuda")]
    "cuda",
];

/// A backend name this build cannot make a device of.
#[derive(Debug, thiserror::Error)]
pub enum UnknownDevice {
    /// Not a backend name at all.
    #[error("unknown device '{0}'; this build has: {names}", names = DEVICE_NAMES.join(", "))]
    Unknown(String),
    /// A GPU backend whose cargo feature this build was compiled without.
    #[error(
        "device '{name}' needs the `{backend}` cargo feature, which this build lacks; rebuild with \
         `--features bc3-bench/{backend}` (this build has: {names})",
        names = DEVICE_NAMES.join(", ")
    )]
    NotBuilt {
        /// The name as given.
        name: String,
        /// The backend (and cargo feature) it names.
        backend: &'static str,
    },
    /// A malformed `:N` adapter index.
    #[error("device '{0}': the part after ':' must be an adapter index such as 0 or 1")]
    BadIndex(String),
}

/// The autodiff-enabled device called `name`: `flex` (the faster CPU backend, the default),
/// `ndarray`, `wgpu[:N]` (wgpu's preferred adapter, or the N-th discrete GPU) or `cuda[:N]`.
pub fn device_by_name(name: &str) -> Result<Device, UnknownDevice> {
    let (backend, index) = match name.split_once(':') {
        Some((backend, index)) => {
            let index: usize = index.parse().map_err(|_| UnknownDevice::BadIndex(name.to_owned()))?;
            (backend, Some(index))
        }
        None => (name, None),
    };
    match (backend, index) {
        ("flex", None) => Ok(Device::flex().autodiff()),
        #[cfg(feature = "ndarray")]
        #[allow(deprecated)] // burn 0.22 deprecates burn-ndarray in favour of flex; the owner asked for both
        ("ndarray", None) => Ok(Device::ndarray().autodiff()),
        #[cfg(not(feature = "ndarray"))]
        ("ndarray", None) => Err(UnknownDevice::NotBuilt {
            name: name.to_owned(),
            backend: "ndarray",
        }),
        ("flex" | "ndarray", Some(_)) => Err(UnknownDevice::BadIndex(name.to_owned())),
        ("wgpu", index) => wgpu_device(name, index),
        ("cuda", index) => cuda_device(name, index),
        _ => Err(UnknownDevice::Unknown(name.to_owned())),
    }
}

#[cfg(feature = "wgpu")]
fn wgpu_device(_name: &str, index: Option<usize>) -> Result<Device, UnknownDevice> {
    use burn::tensor::DeviceKind;
    let kind = index.map_or(DeviceKind::DefaultDevice, DeviceKind::DiscreteGpu);
    Ok(Device::wgpu(kind).autodiff())
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device(name: &str, _index: Option<usize>) -> Result<Device, UnknownDevice> {
    Err(UnknownDevice::NotBuilt {
        name: name.to_owned(),
        backend: "wgpu",
    })
}

#[cfg(feature = "cuda")]
fn cuda_device(_name: &str, index: Option<usize>) -> Result<Device, UnknownDevice> {
    Ok(Device::cuda(index.unwrap_or(0)).autodiff())
}

#[cfg(not(feature = "cuda"))]
fn cuda_device(name: &str, _index: Option<usize>) -> Result<Device, UnknownDevice> {
    Err(UnknownDevice::NotBuilt {
        name: name.to_owned(),
        backend: "cuda",
    })
}

/// Whether `device` computes on the host (Flex, NdArray): the CPU-only fast paths apply there.
pub fn is_cpu(device: &Device) -> bool {
    crate::kernels::ensemble_op::has_fused_affine(device)
}

/// The CPU backends this build carries, comma-separated: the benchmarks' default `--device`.
pub const CPU_DEVICES: &str = if cfg!(feature = "ndarray") {
    "flex,ndarray"
} else {
    "flex"
};

/// Both CPU devices with autodiff, for tests that must hold on every backend.
pub fn cpu_devices() -> Vec<(&'static str, Device)> {
    CPU_DEVICES
        .split(',')
        .map(|n| (n, device_by_name(n).expect("built-in device")))
        .collect()
}

/// The GPU devices the tests compare with Flex: `wgpu` when built (it runs everywhere, on
/// Mesa's software Vulkan driver where there is no GPU) unless `BC3_NO_VULKAN=1` says the
/// machine has no Vulkan driver, and `cuda` when built and `BC3_TEST_CUDA=1` says it has one.
pub fn gpu_test_devices() -> Vec<(&'static str, Device)> {
    let flag = |name: &str| std::env::var(name).is_ok_and(|v| v == "1");
    let (vulkan, cuda) = (!flag("BC3_NO_VULKAN"), flag("BC3_TEST_CUDA"));
    DEVICE_NAMES
        .iter()
        .filter(|n| (**n == "wgpu" && vulkan) || (**n == "cuda" && cuda))
        .filter_map(|n| device_by_name(n).ok().map(|d| (*n, d)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_bad_names_say_why() {
        assert!(device_by_name("flex").is_ok());
        #[cfg(feature = "ndarray")]
        assert!(device_by_name("ndarray").is_ok());
        #[cfg(not(feature = "ndarray"))]
        {
            let err = device_by_name("ndarray").unwrap_err().to_string();
            assert!(err.contains("--features bc3-bench/ndarray"), "{err}");
        }
        let err = device_by_name("tpu").unwrap_err().to_string();
        assert!(err.contains("unknown device 'tpu'") && err.contains("flex"), "{err}");
        let err = device_by_name("flex:1").unwrap_err().to_string();
        assert!(err.contains("adapter index"), "{err}");
        let err = device_by_name("cuda:x").unwrap_err().to_string();
        assert!(err.contains("adapter index"), "{err}");
        #[cfg(not(feature = "cuda"))]
        {
            let err = device_by_name("cuda:1").unwrap_err().to_string();
            assert!(err.contains("--features bc3-bench/cuda"), "{err}");
        }
        #[cfg(not(feature = "wgpu"))]
        {
            let err = device_by_name("wgpu").unwrap_err().to_string();
            assert!(err.contains("--features bc3-bench/wgpu"), "{err}");
        }
    }
}
