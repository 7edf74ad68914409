//! What produced a run's artefacts: the build (commit, features), the matrix-product kernel's code
//! path as the kernel reports it, and the CPU. Checkpoints and `summary.json` carry it, a resume
//! compares it field by field, and the report shows it per cell: runs on different code paths
//! round differently, so they are different runs even where their configs agree.

use serde::{Deserialize, Serialize};

/// The build a binary came from, known only to the binary's own crate (its build script reads
/// git): library users who build a trainer directly get [`BuildInfo::unknown`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BuildInfo {
    /// The commit (40 hex digits), with `+dirty` when tracked files differed from it at build
    /// time; `unknown` when built outside a git checkout.
    pub commit: String,
    /// The cargo features the binary was built with (e.g. `ndarray`, `wgpu`).
    pub features: Vec<String>,
}

impl BuildInfo {
    /// A build that says nothing about itself.
    pub fn unknown() -> Self {
        Self {
            commit: UNKNOWN.to_owned(),
            features: Vec::new(),
        }
    }
}

impl Default for BuildInfo {
    fn default() -> Self {
        Self::unknown()
    }
}

/// What a field holds when the artefact predates it.
pub const UNKNOWN: &str = "unknown";

/// Everything that decides a run's bits beyond its config and seed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// bc3's version (`CARGO_PKG_VERSION`).
    pub bc3_version: String,
    /// The build's commit ([`BuildInfo::commit`]).
    pub build_commit: String,
    /// The build's cargo features ([`BuildInfo::features`]).
    pub build_features: Vec<String>,
    /// The kernel (`MKL`, `gemm crate`; [`bc3_core::kernels::blas::kernel`]).
    pub kernel: String,
    /// The kernel's code path as it reports it (`gemm AVX-512`, `MKL AVX-512`;
    /// [`bc3_core::kernels::blas::code_path`]).
    pub kernel_code_path: String,
    /// The kernel's library by name and version, never by path ([`bc3_core::kernels::blas::library`]).
    pub kernel_library: String,
    /// The CPU model from CPUID ([`bc3_core::kernels::blas::cpu_model`]).
    pub cpu: String,
}

impl Provenance {
    /// This process's provenance under `build`, for the calling thread's kernel.
    pub fn current(build: &BuildInfo) -> Self {
        Self {
            bc3_version: env!("CARGO_PKG_VERSION").to_owned(),
            build_commit: build.commit.clone(),
            build_features: build.features.clone(),
            kernel: bc3_core::kernels::blas::kernel().to_owned(),
            kernel_code_path: bc3_core::kernels::blas::code_path(),
            kernel_library: bc3_core::kernels::blas::library(),
            cpu: bc3_core::kernels::blas::cpu_model(),
        }
    }

    /// A provenance known only by the kernel name older checkpoints recorded (or not even
    /// that): every other field is [`UNKNOWN`].
    pub fn unknown(kernel: Option<&str>) -> Self {
        Self {
            bc3_version: UNKNOWN.to_owned(),
            build_commit: UNKNOWN.to_owned(),
            build_features: Vec::new(),
            kernel: kernel.unwrap_or(UNKNOWN).to_owned(),
            kernel_code_path: UNKNOWN.to_owned(),
            kernel_library: UNKNOWN.to_owned(),
            cpu: UNKNOWN.to_owned(),
        }
    }

    /// `(field, this value, other value)` for every field that differs, in declaration order.
    pub fn differences(&self, other: &Provenance) -> Vec<(&'static str, String, String)> {
        let features = |p: &Provenance| {
            if p.build_features.is_empty() {
                "(none)".to_owned()
            } else {
                p.build_features.join(",")
            }
        };
        let fields: [(&'static str, String, String); 7] = [
            ("bc3_version", self.bc3_version.clone(), other.bc3_version.clone()),
            ("build_commit", self.build_commit.clone(), other.build_commit.clone()),
            ("build_features", features(self), features(other)),
            ("kernel", self.kernel.clone(), other.kernel.clone()),
            (
                "kernel_code_path",
                self.kernel_code_path.clone(),
                other.kernel_code_path.clone(),
            ),
            (
                "kernel_library",
                self.kernel_library.clone(),
                other.kernel_library.clone(),
            ),
            ("cpu", self.cpu.clone(), other.cpu.clone()),
        ];
        fields.into_iter().filter(|(_, a, b)| a != b).collect()
    }

    /// The warning for resuming, under `now`, a checkpoint written under `written`, or `None`
    /// when nothing differs. Names every changed field with both values.
    pub fn resume_warning(written: &Provenance, now: &Provenance) -> Option<String> {
        let changes = written.differences(now);
        if changes.is_empty() {
            return None;
        }
        let list: Vec<String> = changes
            .iter()
            .map(|(field, was, is)| format!("{field}: written by {was}, resuming on {is}"))
            .collect();
        let only_build = changes
            .iter()
            .all(|(field, _, _)| matches!(*field, "bc3_version" | "build_commit" | "build_features"));
        let consequence = if only_build {
            "the arithmetic is the same unless the code changed between the two builds; pin one binary for a whole run to be sure"
        } else {
            "the run goes on correctly but is no longer bit-identical to one that never stopped (the products round \
             differently); BC3_BLAS=mkl or BC3_BLAS=gemm on the machine that wrote it matches it"
        };
        Some(format!(
            "this checkpoint's provenance differs from this process's ({}): {consequence}",
            list.join("; ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Provenance {
        Provenance {
            bc3_version: "0.1.0".into(),
            build_commit: "a".repeat(40),
            build_features: vec!["ndarray".into()],
            kernel: "gemm crate".into(),
            kernel_code_path: "gemm AVX-512".into(),
            kernel_library: "gemm 0.19".into(),
            cpu: "AMD EPYC (family 25, model 17, stepping 1)".into(),
        }
    }

    #[test]
    fn an_unchanged_resume_says_nothing() {
        assert_eq!(Provenance::resume_warning(&sample(), &sample()), None);
    }

    #[test]
    fn a_changed_code_path_warns_with_both_values() {
        let now = Provenance {
            kernel_code_path: "gemm AVX2/FMA".into(),
            ..sample()
        };
        let w = Provenance::resume_warning(&sample(), &now).expect("a warning");
        assert!(
            w.contains("kernel_code_path: written by gemm AVX-512, resuming on gemm AVX2/FMA"),
            "{w}"
        );
        assert!(w.contains("bit-identical"), "{w}");
        assert!(!w.contains("cpu:"), "only changed fields are named: {w}");
    }

    #[test]
    fn every_field_is_compared() {
        let other = Provenance {
            bc3_version: "x".into(),
            build_commit: "x".into(),
            build_features: vec![],
            kernel: "x".into(),
            kernel_code_path: "x".into(),
            kernel_library: "x".into(),
            cpu: "x".into(),
        };
        assert_eq!(sample().differences(&other).len(), 7);
    }

    #[test]
    fn an_older_checkpoint_is_unknown_and_warns() {
        let old = Provenance::unknown(Some("gemm crate"));
        assert_eq!(old.kernel, "gemm crate");
        assert_eq!(old.kernel_code_path, UNKNOWN);
        let w = Provenance::resume_warning(&old, &sample()).expect("unknown differs from known");
        assert!(w.contains("kernel_code_path: written by unknown"), "{w}");
        assert!(
            !w.contains("kernel: written"),
            "the recorded kernel name still matches: {w}"
        );
    }

    #[test]
    fn the_current_provenance_names_no_path() {
        let p = Provenance::current(&BuildInfo::unknown());
        for value in [&p.kernel_code_path, &p.kernel_library, &p.cpu] {
            let absolute = value.split([' ', '(', ',', ';']).any(|token| token.starts_with('/'));
            assert!(!absolute, "{value}");
        }
        assert!(p.kernel_code_path.starts_with("gemm ") || p.kernel_code_path.starts_with("MKL "));
    }
}
