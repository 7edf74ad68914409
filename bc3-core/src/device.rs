//! Run-time backend choice: a name (`flex`, `ndarray`) becomes a burn [`Device`] with autodiff.

use burn::tensor::Device;

/// The CPU backends this build carries; GPU backends are burn features away (`wgpu`, `cuda`).
pub const DEVICE_NAMES: &[&str] = &["flex", "ndarray"];

/// An unknown backend name.
#[derive(Debug, thiserror::Error)]
#[error("unknown device '{0}'; this build has: {names}", names = DEVICE_NAMES.join(", "))]
pub struct UnknownDevice(pub String);

/// The autodiff-enabled device called `name` (`flex` is the faster CPU backend, the default).
pub fn device_by_name(name: &str) -> Result<Device, UnknownDevice> {
    match name {
        "flex" => Ok(Device::flex().autodiff()),
        #[allow(deprecated)] // burn 0.22 deprecates burn-ndarray in favour of flex; the owner asked for both
        "ndarray" => Ok(Device::ndarray().autodiff()),
        other => Err(UnknownDevice(other.to_owned())),
    }
}

/// Both CPU devices with autodiff, for tests that must hold on every backend.
pub fn cpu_devices() -> Vec<(&'static str, Device)> {
    DEVICE_NAMES
        .iter()
        .map(|n| (*n, device_by_name(n).expect("built-in device")))
        .collect()
}
