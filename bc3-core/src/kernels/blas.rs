//! Which f32 matrix product the fused ensemble layers use on CPU: Intel oneMKL's `cblas_sgemm`
//! (PyTorch's CPU build uses the same library) or the pure-Rust `gemm` crate that burn-flex
//! itself uses, chosen per CPU.
//!
//! bc3 builds `gemm` 0.19 with its `x86-v4` feature: its AVX-512 kernels where the CPU has
//! `avx512f`, its AVX2/FMA kernels elsewhere ([`gemm_code_path`]). Until 2026-12-20 it was built
//! without, so it ran AVX2/FMA kernels everywhere: on an Intel Xeon with AVX-512 that was ~86-90
//! GF/s on one core at the critics' shapes, where MKL's AVX-512 kernels reach ~130-150, and BC3
//! updates ran 1.4-1.6x faster with MKL (the gemm crate's AVX-512 kernels have not been measured
//! on an Intel CPU). On AMD EPYCs the gemm crate's whole updates were the faster: by ~10-20% on a
//! Zen 3 (AVX2 only, both kernels near the core's FMA peak, 2026-12-17) and, still on its AVX2
//! kernels, by a median 9-13% on a Zen 4 with AVX-512 (24 of 32 alternating pairs, 2026-12-20),
//! where MKL's reproducible mode runs its `cnr_def_sgemm_kernel_0_zen` and spends ~18% of a BC3
//! update in its output scaling and post-processing passes; its AVX-512 kernels widened that gap.
//! So by default MKL is used where it is loaded and the CPU is an Intel one with AVX-512, the gemm
//! crate elsewhere (an AMD Zen 5 is unmeasured);
//! `BC3_BLAS=mkl` or `BC3_BLAS=gemm` picks one. MKL is loaded at run time (no link-time dependency:
//! a build without it works everywhere) from `$BC3_MKL` (a path to `libmkl_rt.so.*`) or from
//! `.deps/mkl/lib`, where `scripts/bootstrap.sh` puts the pinned PyPI `mkl` wheel's libraries. MKL
//! runs sequentially (bc3 cuts each batched product's rows into one range per thread of its own
//! rayon pool, see `ensemble_op`) in strict conditional-numerical-reproducibility mode, so the same
//! run gives the same bits whatever the buffers' alignment; it is not used where that mode cannot
//! be set. The two kernels round differently: a run's `summary.json` and checkpoints record which
//! ran.

use std::cell::Cell;
use std::path::PathBuf;
use std::sync::OnceLock;

/// `cblas_sgemm` (row-major, LP64).
type Sgemm = unsafe extern "C" fn(
    layout: i32,
    trans_a: i32,
    trans_b: i32,
    m: i32,
    n: i32,
    k: i32,
    alpha: f32,
    a: *const f32,
    lda: i32,
    b: *const f32,
    ldb: i32,
    beta: f32,
    c: *mut f32,
    ldc: i32,
);

const ROW_MAJOR: i32 = 101;
const NO_TRANS: i32 = 111;
const TRANS: i32 = 112;
const THREADING_SEQUENTIAL: i32 = 1;
const INTERFACE_LP64: i32 = 0;
/// The ILP64 bit of MKL's interface-layer value (the GNU bit, 2, does not change integer widths).
const INTERFACE_ILP64_BIT: i32 = 1;
const CBWR_AUTO: i32 = 2;
const CBWR_STRICT: i32 = 0x10000;

/// A loaded MKL runtime.
pub struct Mkl {
    sgemm: Sgemm,
    /// Where it was loaded from.
    pub path: PathBuf,
    /// MKL's own version string.
    pub version: String,
    /// The code branch MKL's dispatcher picks on this CPU (`mkl_cbwr_get_auto_branch`, e.g.
    /// `AVX-512`, `AVX2`; `AUTO` where MKL names none, as on AMD CPUs): under CBWR AUTO this is
    /// the kernel family its products run.
    pub branch: String,
    _lib: libloading::Library,
}

/// The MKL the bootstrap installs, relative to this crate's source (like the MuJoCo rpath).
const BOOTSTRAP_MKL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../.deps/mkl/lib/libmkl_rt.so.3");

impl Mkl {
    /// Loads `path` and puts it in sequential, strictly reproducible mode.
    fn load(path: PathBuf) -> Result<Self, String> {
        // SAFETY: loading MKL runs its initialisers, which have no preconditions; the symbols
        // are looked up with the C signatures from MKL's `mkl_cblas.h` / `mkl_service.h`.
        unsafe {
            let path = path.canonicalize().unwrap_or(path);
            let lib = libloading::Library::new(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            // Pinned before any other MKL call: `cblas_sgemm` is called with i32 dimensions
            // (LP64), and an `MKL_INTERFACE_LAYER=ILP64` in the environment would otherwise make
            // MKL read them as i64. The function takes precedence over the variable.
            let set_interface: libloading::Symbol<unsafe extern "C" fn(i32) -> i32> =
                lib.get(b"MKL_Set_Interface_Layer\0").map_err(|e| e.to_string())?;
            let layer = set_interface(INTERFACE_LP64);
            if layer < 0 || layer & INTERFACE_ILP64_BIT != 0 {
                return Err(format!(
                    "MKL kept interface layer {layer}, not LP64 (is MKL_INTERFACE_LAYER set?)"
                ));
            }
            let set_layer: libloading::Symbol<unsafe extern "C" fn(i32) -> i32> =
                lib.get(b"MKL_Set_Threading_Layer\0").map_err(|e| e.to_string())?;
            set_layer(THREADING_SEQUENTIAL);
            let cbwr: libloading::Symbol<unsafe extern "C" fn(i32) -> i32> =
                lib.get(b"MKL_CBWR_Set\0").map_err(|e| e.to_string())?;
            let status = cbwr(CBWR_AUTO | CBWR_STRICT);
            if status != 0 {
                return Err(format!("MKL refused strict reproducible mode (status {status})"));
            }
            let version_fn: libloading::Symbol<unsafe extern "C" fn(*mut u8, i32)> =
                lib.get(b"MKL_Get_Version_String\0").map_err(|e| e.to_string())?;
            let mut buf = [0u8; 256];
            version_fn(buf.as_mut_ptr(), buf.len() as i32);
            let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
            let version = String::from_utf8_lossy(&buf[..end]).trim().to_owned();
            let branch = match lib.get::<unsafe extern "C" fn() -> i32>(b"MKL_CBWR_Get_Auto_Branch\0") {
                Ok(get_branch) => cbwr_branch_name(get_branch()),
                Err(_) => "unknown (no MKL_CBWR_Get_Auto_Branch)".to_owned(),
            };
            let sgemm: Sgemm = *lib.get::<Sgemm>(b"cblas_sgemm\0").map_err(|e| e.to_string())?;
            Ok(Self {
                sgemm,
                path,
                version,
                branch,
                _lib: lib,
            })
        }
    }

    /// `c = a @ b + beta * c` for one row-major `[m, n]` block `c` (leading dimension n), with
    /// `a` `[m, k]` and `b` `[k, n]` given by (row, column) element strides. `false` when a
    /// stride pattern is not expressible in BLAS (neither stride of an operand is 1); the
    /// caller then uses another kernel.
    ///
    /// # Safety
    /// The pointers must address every element the shapes and strides describe, and `c` must
    /// be writable for `m * n` elements (readable too when `beta` is not 0).
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn sgemm(
        &self,
        [m, n, k]: [usize; 3],
        a: *const f32,
        [a_rs, a_cs]: [isize; 2],
        b: *const f32,
        [b_rs, b_cs]: [isize; 2],
        beta: f32,
        c: *mut f32,
    ) -> bool {
        let (Some((ta, lda)), Some((tb, ldb))) = (operand(m, k, a_rs, a_cs), operand(k, n, b_rs, b_cs)) else {
            return false;
        };
        let fits = |x: usize| i32::try_from(x).is_ok();
        if !(fits(m) && fits(n) && fits(k) && fits(lda) && fits(ldb)) {
            return false;
        }
        // SAFETY: upheld by the caller; the transposition flags and leading dimensions describe
        // exactly the strided operands.
        unsafe {
            (self.sgemm)(
                ROW_MAJOR, ta, tb, m as i32, n as i32, k as i32, 1.0, a, lda as i32, b, ldb as i32, beta, c, n as i32,
            )
        };
        true
    }
}

/// The name of an `MKL_CBWR_*` branch value (`mkl_cbwr.h`); unknown values keep their number.
/// On AMD CPUs MKL reports `AUTO` (2): it names no instruction-set branch there.
pub fn cbwr_branch_name(branch: i32) -> String {
    let name = match branch {
        2 => "AUTO",
        3 => "COMPATIBLE",
        4 => "SSE2",
        6 => "SSSE3",
        7 => "SSE4.1",
        8 => "SSE4.2",
        9 => "AVX",
        10 => "AVX2",
        11 => "AVX-512 (MIC)",
        12 => "AVX-512",
        13 => "AVX-512 (MIC E1)",
        14 => "AVX-512 (E1)",
        _ => return format!("CBWR value {branch}"),
    };
    name.to_owned()
}

/// BLAS view of a `[rows, cols]` operand with element strides (row, col): no-transpose with
/// leading dimension = row stride, or transpose of a row-major `[cols, rows]` with leading
/// dimension = column stride. Strides of size-1 dimensions are free.
fn operand(rows: usize, cols: usize, rs: isize, cs: isize) -> Option<(i32, usize)> {
    let ld = |s: isize, min: usize| if s > 0 { (s as usize).max(min) } else { min };
    if (cs == 1 || cols == 1) && (rs >= cols as isize || rows == 1) {
        Some((NO_TRANS, ld(rs, cols.max(1))))
    } else if (rs == 1 || rows == 1) && (cs >= rows as isize || cols == 1) {
        Some((TRANS, ld(cs, rows.max(1))))
    } else {
        None
    }
}

/// A matrix-product kernel.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Kernel {
    /// Intel oneMKL's `cblas_sgemm`, loaded at run time.
    Mkl,
    /// The pure-Rust `gemm` crate (burn-flex's own).
    Gemm,
}

impl Kernel {
    /// The name recorded in checkpoints and summaries (`MKL`, `gemm crate`).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Mkl => "MKL",
            Kernel::Gemm => "gemm crate",
        }
    }
}

/// A `BC3_BLAS` value that names no kernel.
#[derive(Debug, thiserror::Error)]
#[error(
    "BC3_BLAS={0:?} names no matrix-product kernel: use BC3_BLAS=mkl, BC3_BLAS=gemm, or unset it (MKL on Intel CPUs with AVX-512, the gemm crate elsewhere)"
)]
pub struct UnknownKernel(pub String);

/// The kernel a `BC3_BLAS` value asks for: `None` (unset or empty) for the per-CPU default.
pub fn parse_request(value: Option<&str>) -> Result<Option<Kernel>, UnknownKernel> {
    match value.map(str::trim) {
        None | Some("") => Ok(None),
        Some(v) if v.eq_ignore_ascii_case("mkl") => Ok(Some(Kernel::Mkl)),
        Some(v) if v.eq_ignore_ascii_case("gemm") => Ok(Some(Kernel::Gemm)),
        Some(v) => Err(UnknownKernel(v.to_owned())),
    }
}

/// The kernel `BC3_BLAS` asks for (`None`: the per-CPU default). The CLI calls this first, so
/// that a misspelt value is refused before a run starts; elsewhere a bad value counts as unset.
pub fn requested() -> Result<Option<Kernel>, UnknownKernel> {
    parse_request(std::env::var("BC3_BLAS").ok().as_deref())
}

/// Whether this CPU has AVX-512 (`avx512f`): MKL's fastest kernels need it, and the gemm crate
/// runs its AVX-512 kernels where it is (the crate's own rule).
pub fn cpu_has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The CPU's vendor string from CPUID leaf 0 (`GenuineIntel`, `AuthenticAMD`; empty off x86-64):
/// MKL picks its code path by it.
pub fn cpu_vendor() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let r = std::arch::x86_64::__cpuid(0);
        let bytes: Vec<u8> = [r.ebx, r.edx, r.ecx].iter().flat_map(|w| w.to_le_bytes()).collect();
        String::from_utf8_lossy(&bytes).into_owned()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        String::new()
    }
}

/// Whether MKL is the faster kernel on this CPU: an Intel CPU with AVX-512 (see the module doc
/// for what was measured elsewhere).
pub fn cpu_prefers_mkl() -> bool {
    cpu_has_avx512() && cpu_vendor() == "GenuineIntel"
}

/// The default rule: MKL where it is loaded and the CPU prefers it ([`cpu_prefers_mkl`]), else
/// the gemm crate.
pub fn auto_kernel(mkl_loaded: bool, prefers_mkl: bool) -> Kernel {
    if mkl_loaded && prefers_mkl {
        Kernel::Mkl
    } else {
        Kernel::Gemm
    }
}

/// The MKL runtime, loaded on first use; `None` when absent or turned off (`BC3_BLAS=gemm`).
/// Loaded is not in use: [`active`] says which kernel a thread's products run.
pub fn mkl() -> Option<&'static Mkl> {
    static MKL: OnceLock<Option<Mkl>> = OnceLock::new();
    MKL.get_or_init(|| {
        if matches!(requested(), Ok(Some(Kernel::Gemm))) {
            return None;
        }
        let path = std::env::var_os("BC3_MKL").map_or_else(|| PathBuf::from(BOOTSTRAP_MKL), PathBuf::from);
        if !path.exists() {
            return None;
        }
        match Mkl::load(path) {
            Ok(mkl) => Some(mkl),
            Err(e) => {
                eprintln!("bc3: not using MKL ({e}); matrix products fall back to the gemm crate");
                None
            }
        }
    })
    .as_ref()
}

/// The kernel products use unless a thread overrides it ([`with_kernel`]): `BC3_BLAS`'s, else
/// [`auto_kernel`] for this CPU. MKL asked for but not loaded falls back to the gemm crate
/// (runs print [`missing_mkl_warning`]). MKL is only loaded where it may be used.
pub fn default_kernel() -> Kernel {
    static DEFAULT: OnceLock<Kernel> = OnceLock::new();
    *DEFAULT.get_or_init(|| match requested() {
        Ok(Some(Kernel::Gemm)) => Kernel::Gemm,
        Ok(Some(Kernel::Mkl)) if mkl().is_some() => Kernel::Mkl,
        Ok(Some(Kernel::Mkl)) => Kernel::Gemm,
        Ok(None) | Err(_) => {
            let prefers_mkl = cpu_prefers_mkl();
            auto_kernel(prefers_mkl && mkl().is_some(), prefers_mkl)
        }
    })
}

thread_local! {
    /// Set inside [`with_kernel`]: the kernel this thread's products use instead of the default.
    static OVERRIDE: Cell<Option<Kernel>> = const { Cell::new(None) };
}

/// The MKL this thread's products use now (`None`: the gemm crate): [`default_kernel`] unless
/// inside [`with_kernel`].
pub fn active() -> Option<&'static Mkl> {
    match OVERRIDE.get().unwrap_or_else(default_kernel) {
        Kernel::Mkl => mkl(),
        Kernel::Gemm => None,
    }
}

/// Runs `f` with this thread's products on `kernel` (MKL only where it is loaded), for
/// side-by-side comparisons and for testing both kernels in one process. The choice is per
/// thread: call it inside a rayon pool's `install`, where the products are issued.
pub fn with_kernel<T>(kernel: Kernel, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<Kernel>);
    impl Drop for Restore {
        fn drop(&mut self) {
            OVERRIDE.set(self.0);
        }
    }
    let _restore = Restore(OVERRIDE.replace(Some(kernel)));
    f()
}

/// [`with_kernel`] with the gemm crate.
pub fn without_mkl<T>(f: impl FnOnce() -> T) -> T {
    with_kernel(Kernel::Gemm, f)
}

/// [`with_kernel`] with MKL (the gemm crate where MKL is not loaded).
pub fn with_mkl<T>(f: impl FnOnce() -> T) -> T {
    with_kernel(Kernel::Mkl, f)
}

/// Why MKL is not in use where it should be (asked for with `BC3_BLAS=mkl`, or the default on an
/// Intel CPU with AVX-512), with the fix; `None` otherwise. Runs print it: a binary moved away from
/// its checkout (the bootstrap's MKL path is compiled in) would otherwise switch kernels
/// silently, and a run resumed on another kernel is not bit-identical.
pub fn missing_mkl_warning() -> Option<String> {
    let wanted = match requested() {
        Ok(Some(kernel)) => kernel == Kernel::Mkl,
        Ok(None) | Err(_) => cpu_prefers_mkl(),
    };
    if !wanted || mkl().is_some() {
        return None;
    }
    let path = std::env::var_os("BC3_MKL").map_or_else(|| PathBuf::from(BOOTSTRAP_MKL), PathBuf::from);
    Some(format!(
        "MKL not loaded (looked for {}): matrix products use the gemm crate, slower on this CPU and \
         rounded differently (a run resumed on the other kernel is not bit-identical); run scripts/bootstrap.sh \
         or set BC3_MKL=/path/to/libmkl_rt.so.3 (BC3_BLAS=gemm silences this)",
        path.display()
    ))
}

/// MKL's reproducibility mode as set at load: strict CNR with AUTO code paths, so a run gives
/// the same bits on one CPU model whatever the alignment and thread count; on another CPU model
/// MKL may pick other kernels (AVX2 vs AVX-512), and the bits may differ.
pub const MKL_CBWR: &str = "CBWR AUTO + STRICT (bit-identical on one CPU model; may differ across CPU models)";

/// The kernel's short name, recorded in checkpoints: a run resumed under another kernel is
/// not bit-identical to one that never stopped.
pub fn kernel() -> &'static str {
    if active().is_some() {
        Kernel::Mkl.name()
    } else {
        Kernel::Gemm.name()
    }
}

/// Which of the gemm crate's kernels run on this CPU: its AVX-512 ones where the CPU has
/// `avx512f` (the crate's own rule, with the `x86-v4` feature bc3 builds it with), else its
/// AVX2/FMA ones, else scalar code: `"AVX-512"`, `"AVX2/FMA"`, `"scalar"` (`"portable"` off
/// x86-64). Bits differ between them; the checkpoint fixture test keys on this.
pub fn gemm_code_path() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if cpu_has_avx512() {
            "AVX-512"
        } else if std::arch::is_x86_feature_detected!("fma") {
            "AVX2/FMA"
        } else {
            "scalar"
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "portable"
    }
}

/// The code path this thread's products run, as the kernel itself reports it: `MKL AVX-512`
/// (MKL's own dispatch branch), `gemm AVX-512`, `gemm AVX2/FMA`, ... Runs on different code
/// paths round differently, so checkpoints and summaries record it and a resume compares it.
pub fn code_path() -> String {
    match active() {
        Some(m) => format!("MKL {}", m.branch),
        None => format!("gemm {}", gemm_code_path()),
    }
}

/// The product library in use by name and version (`MKL 2026.2-Product ...`, `gemm 0.19`),
/// without any path on this machine.
pub fn library() -> String {
    match active() {
        Some(m) => format!("MKL {}", m.version),
        None => format!("gemm {GEMM_VERSION}"),
    }
}

/// The `gemm` crate's version bc3 is built against (the workspace's `gemm = "0.19"`, resolved in
/// Cargo.lock; the test `gemm_version_matches_the_lock_file` keeps the two equal).
pub const GEMM_VERSION: &str = "0.19";

/// The CPU's model as CPUID reports it: the brand string with family, model and stepping
/// (e.g. `AMD EPYC (family 25, model 17, stepping 1)`), `unknown` off x86-64. Two CPUs that
/// differ here may run other kernels or round differently.
pub fn cpu_model() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::__cpuid;
        let max_extended = __cpuid(0x8000_0000).eax;
        let brand = if max_extended >= 0x8000_0004 {
            let bytes: Vec<u8> = (0x8000_0002u32..=0x8000_0004)
                .flat_map(|leaf| {
                    let r = __cpuid(leaf);
                    [r.eax, r.ebx, r.ecx, r.edx]
                })
                .flat_map(u32::to_le_bytes)
                .collect();
            String::from_utf8_lossy(&bytes)
                .trim_matches(char::from(0))
                .trim()
                .to_owned()
        } else {
            cpu_vendor()
        };
        let eax = __cpuid(1).eax;
        let (base_family, base_model, stepping) = ((eax >> 8) & 0xf, (eax >> 4) & 0xf, eax & 0xf);
        let family = if base_family == 0xf {
            base_family + ((eax >> 20) & 0xff)
        } else {
            base_family
        };
        let model = if base_family == 0x6 || base_family == 0xf {
            base_model | (((eax >> 16) & 0xf) << 4)
        } else {
            base_model
        };
        format!("{brand} (family {family}, model {model}, stepping {stepping})")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "unknown".to_owned()
    }
}

/// One line naming the matrix-product library in use and why, for benchmark and run headers
/// and `summary.json`.
pub fn describe() -> String {
    match active() {
        // The library by name and version, never by its path on this machine (results are
        // committed and compared across machines).
        Some(m) => format!(
            "MKL ({}, CBWR branch {}; LP64, sequential, {MKL_CBWR})",
            m.version, m.branch
        ),
        None => {
            let why = match (OVERRIDE.get(), requested()) {
                (Some(_), _) => "chosen for this thread",
                (None, Ok(Some(Kernel::Gemm))) => "BC3_BLAS=gemm",
                (None, Ok(Some(Kernel::Mkl))) => "BC3_BLAS=mkl, but MKL did not load",
                (None, _) if cpu_prefers_mkl() => "MKL not found",
                (None, _) => "the default here (MKL is the faster on Intel AVX-512 only); BC3_BLAS=mkl for MKL",
            };
            format!("gemm crate (pure Rust, {} kernels; {why})", gemm_code_path())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemm_version_matches_the_lock_file() {
        let lock = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.lock")).expect("Cargo.lock");
        let version = lock
            .split("[[package]]")
            .find(|p| p.contains("\nname = \"gemm\"\n"))
            .and_then(|p| p.lines().find_map(|l| l.strip_prefix("version = \"")))
            .expect("gemm in Cargo.lock");
        assert!(
            version.starts_with(&format!("{GEMM_VERSION}.")),
            "Cargo.lock has gemm {version}, GEMM_VERSION says {GEMM_VERSION}"
        );
    }

    #[test]
    fn provenance_strings_name_no_path() {
        for s in [describe(), code_path(), library(), cpu_model()] {
            let absolute = s.split([' ', '(', ',', ';']).any(|token| token.starts_with('/'));
            assert!(!absolute, "{s}");
        }
        assert!(cpu_model().contains("family"), "{}", cpu_model());
    }

    #[test]
    fn cbwr_branches_have_names() {
        assert_eq!(cbwr_branch_name(12), "AVX-512");
        assert_eq!(cbwr_branch_name(10), "AVX2");
        assert_eq!(cbwr_branch_name(2), "AUTO");
        assert_eq!(cbwr_branch_name(99), "CBWR value 99");
    }

    /// MKL where it loaded; else `None` with a note (a test then skips), and a failure under
    /// `BC3_REQUIRE_MKL`, which CI sets.
    fn loaded_mkl_or_skip() -> Option<&'static Mkl> {
        let mkl = mkl();
        if mkl.is_none() {
            assert!(
                std::env::var("BC3_REQUIRE_MKL").is_err(),
                "BC3_REQUIRE_MKL is set but MKL did not load: run scripts/bootstrap.sh"
            );
            eprintln!("MKL not present: skipped");
        }
        mkl
    }

    /// A naive f64 product of strided operands, the independent reference.
    fn reference(
        m: usize,
        n: usize,
        k: usize,
        a: &[f32],
        [ars, acs]: [usize; 2],
        b: &[f32],
        [brs, bcs]: [usize; 2],
    ) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|p| a[i * ars + p * acs] as f64 * b[p * brs + j * bcs] as f64)
                    .sum();
            }
        }
        c
    }

    #[test]
    fn operands_map_to_blas_transposition_and_leading_dimension() {
        assert_eq!(operand(4, 3, 3, 1), Some((NO_TRANS, 3))); // row-major
        assert_eq!(operand(4, 3, 8, 1), Some((NO_TRANS, 8))); // padded rows
        assert_eq!(operand(4, 3, 1, 4), Some((TRANS, 4))); // a transposed view
        assert_eq!(operand(1, 3, 0, 1), Some((NO_TRANS, 3))); // one row: its stride is free
        assert_eq!(operand(4, 1, 1, 0), Some((NO_TRANS, 1))); // one column
        assert_eq!(operand(4, 3, 2, 2), None); // neither stride is 1
        assert_eq!(operand(4, 3, -3, 1), None); // flipped rows
    }

    #[test]
    fn mkl_products_match_an_f64_reference_on_every_layout() {
        let Some(mkl) = loaded_mkl_or_skip() else { return };
        let (m, n, k) = (5, 7, 6);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919) % 23) as f32 / 7.0 - 1.5).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 104729) % 31) as f32 / 9.0 - 1.7).collect();
        // a as row-major [m, k] or column-major (transposed storage), b likewise.
        for (a_st, b_st) in [([k, 1], [n, 1]), ([1, m], [n, 1]), ([k, 1], [1, k]), ([1, m], [1, k])] {
            let want = reference(m, n, k, &a, a_st, &b, b_st);
            let st = |s: [usize; 2]| [s[0] as isize, s[1] as isize];
            let product = |beta: f32, mut c: Vec<f32>| {
                // SAFETY: the buffers hold every element the shapes and strides address.
                let done = unsafe {
                    mkl.sgemm(
                        [m, n, k],
                        a.as_ptr(),
                        st(a_st),
                        b.as_ptr(),
                        st(b_st),
                        beta,
                        c.as_mut_ptr(),
                    )
                };
                assert!(done, "{a_st:?} {b_st:?} is expressible in BLAS");
                c
            };
            // beta 0 must not read the destination (NaN there would propagate); beta 1
            // accumulates onto it.
            for (beta, init) in [(0.0, f32::NAN), (1.0, 1.0)] {
                let c = product(beta, vec![init; m * n]);
                for (x, y) in c.iter().zip(&want) {
                    let y = y + beta as f64;
                    assert!(
                        (*x as f64 - y).abs() < 1e-4,
                        "{a_st:?} {b_st:?} beta {beta}: {x} vs {y}"
                    );
                }
            }
        }
        assert!(without_mkl(|| active().is_none()));
        assert!(with_mkl(|| without_mkl(|| active().is_none()) && active().is_some()));
        assert_eq!(with_mkl(kernel), "MKL");
        assert_eq!(without_mkl(kernel), "gemm crate");
        let default = default_kernel();
        assert_eq!(kernel(), default.name(), "outside with_kernel, the default runs");
        if matches!(requested(), Ok(None)) {
            assert_eq!(
                default,
                auto_kernel(true, cpu_prefers_mkl()),
                "MKL is loaded: the CPU decides"
            );
        }
    }

    #[test]
    fn the_kernel_request_is_parsed_and_a_bad_one_names_the_fix() {
        assert_eq!(parse_request(None).unwrap(), None);
        assert_eq!(parse_request(Some("")).unwrap(), None);
        assert_eq!(parse_request(Some("mkl")).unwrap(), Some(Kernel::Mkl));
        assert_eq!(parse_request(Some(" MKL ")).unwrap(), Some(Kernel::Mkl));
        assert_eq!(parse_request(Some("gemm")).unwrap(), Some(Kernel::Gemm));
        let err = parse_request(Some("openblas")).unwrap_err().to_string();
        assert!(
            err.contains("\"openblas\"") && err.contains("BC3_BLAS=mkl") && err.contains("BC3_BLAS=gemm"),
            "{err}"
        );
    }

    #[test]
    fn mkl_is_the_default_only_where_it_is_loaded_and_the_cpu_prefers_it() {
        assert_eq!(auto_kernel(true, true), Kernel::Mkl);
        assert_eq!(auto_kernel(true, false), Kernel::Gemm);
        assert_eq!(auto_kernel(false, true), Kernel::Gemm);
        assert_eq!(auto_kernel(false, false), Kernel::Gemm);
    }

    /// `cblas_sgemm` seen with 64-bit integer arguments, so that a test can hand it dimensions
    /// whose upper halves are set: an LP64 MKL reads only the lower 32 bits of each (the
    /// System V ABI passes an `int` in the lower half of its register or 8-byte stack slot),
    /// an ILP64 one the whole 64.
    type SgemmWide = unsafe extern "C" fn(
        layout: i64,
        trans_a: i64,
        trans_b: i64,
        m: i64,
        n: i64,
        k: i64,
        alpha: f32,
        a: *const f32,
        lda: i64,
        b: *const f32,
        ldb: i64,
        beta: f32,
        c: *mut f32,
        ldc: i64,
    );

    /// A row-major product whose every integer argument carries garbage in its upper 32 bits
    /// matches the f64 reference: MKL reads them as LP64 `int`s. The dimensions in registers
    /// (m, n, k) arrive zero-extended in ordinary calls, and the leading dimensions on the stack
    /// only by chance, so the ordinary product test can pass under ILP64; this one cannot.
    #[test]
    fn mkl_reads_every_integer_argument_as_32_bits() {
        let Some(mkl) = loaded_mkl_or_skip() else { return };
        let (m, n, k) = (3usize, 4usize, 5usize);
        let a: Vec<f32> = (0..m * k).map(|i| i as f32 * 0.25 - 1.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| 0.5 - i as f32 * 0.125).collect();
        let want = reference(m, n, k, &a, [k, 1], &b, [n, 1]);
        let poison = |x: i32| ((0x5a5a_5a5a_i64) << 32) | i64::from(x as u32);
        let mut c = vec![f32::NAN; m * n];
        // SAFETY: the symbol is MKL's `cblas_sgemm`; under LP64 its arguments are read as the
        // lower halves of the wide ones, which describe the buffers above exactly.
        unsafe {
            let wide: libloading::Symbol<SgemmWide> = mkl._lib.get(b"cblas_sgemm\0").expect("cblas_sgemm");
            wide(
                poison(ROW_MAJOR),
                poison(NO_TRANS),
                poison(NO_TRANS),
                poison(m as i32),
                poison(n as i32),
                poison(k as i32),
                1.0,
                a.as_ptr(),
                poison(k as i32),
                b.as_ptr(),
                poison(n as i32),
                0.0,
                c.as_mut_ptr(),
                poison(n as i32),
            );
        }
        for (x, y) in c.iter().zip(&want) {
            assert!((*x as f64 - y).abs() < 1e-4, "{x} vs {y}: MKL read 64-bit integers");
        }
    }

    #[test]
    fn an_ilp64_environment_cannot_break_the_lp64_calls() {
        if loaded_mkl_or_skip().is_none() {
            return;
        }
        // The product tests again, in a child process whose environment asks MKL for ILP64
        // (the layer is latched at MKL's first call, so it needs a fresh process). Without the
        // pin MKL reads the arguments as i64: the wide-argument test then computes garbage or
        // crashes (seen: remove `set_interface(INTERFACE_LP64)` and this test fails).
        for test in [
            "kernels::blas::tests::mkl_products_match_an_f64_reference_on_every_layout",
            "kernels::blas::tests::mkl_reads_every_integer_argument_as_32_bits",
        ] {
            let out = std::process::Command::new(std::env::current_exe().expect("test binary"))
                .args(["--exact", test, "--test-threads=1"])
                .env("MKL_INTERFACE_LAYER", "ILP64")
                .env("BC3_REQUIRE_MKL", "1")
                .output()
                .expect("running the test binary");
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                out.status.success() && stdout.contains("1 passed"),
                "{test} under MKL_INTERFACE_LAYER=ILP64 ({}): {stdout}{}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}
