//! This binary's build (commit and cargo features) for every artefact's provenance.

use bc3_agents::BuildInfo;

/// The commit and features this binary was built with (the commit from the build script,
/// `scripts/rpath.rs`).
pub fn this_build() -> BuildInfo {
    let features = [
        ("ndarray", cfg!(feature = "ndarray")),
        ("wgpu", cfg!(feature = "wgpu")),
        ("cuda", cfg!(feature = "cuda")),
    ];
    BuildInfo {
        commit: env!("BC3_BUILD_COMMIT").to_owned(),
        features: features
            .iter()
            .filter(|(_, on)| *on)
            .map(|(name, _)| (*name).to_owned())
            .collect(),
    }
}
