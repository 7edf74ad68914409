//! Runs a piece of f32 arithmetic with subnormal numbers flushed to zero (x86-64's MXCSR
//! flush-to-zero and denormals-are-zero bits), restoring the thread's mode afterwards.
//!
//! Why: Adam's moments of a parameter whose gradient has become zero (a dead ReLU unit) decay
//! geometrically (`m <- 0.9 m`) and spend ~150 steps in the subnormal range before they reach
//! zero; squares of tiny gradients (`g * g`, |g| < 1e-19) underflow. On x86 every such product
//! takes a microcode assist (~100+ cycles instead of ~4). In a SAC Hopper `train` run this put
//! the fused Adam pass at a third of the run (perf, docs/bench/subnormal-adam-2026-12-15.md),
//! while `bench update`'s synthetic data never reaches it. TensorFlow runs its CPU kernels in
//! this mode (`port::ScopedFlushDenormal`); PyTorch offers it, off by default
//! (`torch.set_flush_denormal`).
//!
//! What it changes: a value that would be subnormal (|x| < 1.18e-38) is zero instead. An
//! Adam step is `lr * m / (sqrt(v) + eps)` with `eps = 1e-8`: with a subnormal `m` the step
//! is below 1e-33, far under one ulp of any weight that is not itself below ~1e-26, so the
//! parameters keep their bits; only such moments in the optimiser state read 0 instead.
//! Deterministic: the same inputs give the same bits at any thread count. Other architectures
//! run the closure unchanged (IEEE subnormals), so their bits may differ in those cases.

/// MXCSR bit 15: results that would be subnormal are written as zero.
#[cfg(target_arch = "x86_64")]
const FLUSH_TO_ZERO: u32 = 1 << 15;
/// MXCSR bit 6: subnormal inputs are read as zero.
#[cfg(target_arch = "x86_64")]
const DENORMALS_ARE_ZERO: u32 = 1 << 6;

/// This thread's MXCSR (SSE/AVX control and status register).
#[cfg(target_arch = "x86_64")]
fn read_mxcsr() -> u32 {
    let mut value: u32 = 0;
    // SAFETY: `stmxcsr` stores the 4-byte register at the given, valid and aligned address.
    unsafe {
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut value as *mut u32, options(nostack, preserves_flags));
    }
    value
}

/// Sets this thread's MXCSR. A barrier for memory accesses: the compiler may not move loads or
/// stores of the flushed arithmetic across it.
#[cfg(target_arch = "x86_64")]
fn write_mxcsr(value: u32) {
    // SAFETY: `ldmxcsr` loads 4 bytes from a valid address. Only the rounding/flush control bits
    // and sticky flags change: a value read by `read_mxcsr` with bits 6 and 15 set has no reserved
    // bit set, so it cannot fault.
    unsafe {
        std::arch::asm!("ldmxcsr [{}]", in(reg) &value as *const u32, options(nostack, preserves_flags));
    }
}

/// Puts the saved mode back on drop, so a panic inside the closure cannot leak the flush mode
/// into the rest of the thread's work.
#[cfg(target_arch = "x86_64")]
struct Restore(u32);

#[cfg(target_arch = "x86_64")]
impl Drop for Restore {
    fn drop(&mut self) {
        write_mxcsr(self.0);
    }
}

/// `f()` with subnormal f32/f64 inputs and results taken as zero on this thread (x86-64; a plain
/// call elsewhere). Threads that `f` hands work to keep their own mode: call it on each.
#[inline(never)]
pub fn with_subnormals_flushed<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        let saved = read_mxcsr();
        let _restore = Restore(saved);
        write_mxcsr(saved | FLUSH_TO_ZERO | DENORMALS_ARE_ZERO);
        // The asm orders memory accesses only: black_box makes a result held in registers
        // exist before `_restore` drops, so the compiler cannot finish it under the old mode.
        std::hint::black_box(f())
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f()
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Opaque to the optimiser, so that products are computed at run time, under the mode.
    fn product(a: f32, b: f32) -> f32 {
        std::hint::black_box(a) * std::hint::black_box(b)
    }

    #[test]
    fn results_below_the_normal_range_are_zero_inside_and_subnormal_outside() {
        let tiny = f32::MIN_POSITIVE; // 1.18e-38, the smallest normal f32
        let outside = product(tiny, 0.5);
        assert!(
            outside > 0.0 && outside < tiny,
            "IEEE default: a subnormal, got {outside:e}"
        );
        let inside = with_subnormals_flushed(|| product(tiny, 0.5));
        assert_eq!(inside.to_bits(), 0, "flushed: exactly +0, got {inside:e}");
        // Subnormal inputs read as zero.
        let input = with_subnormals_flushed(|| product(outside, 4.0));
        assert_eq!(input.to_bits(), 0, "a subnormal input reads as zero, got {input:e}");
        // Normal arithmetic keeps its bits.
        let normal = with_subnormals_flushed(|| product(1.1, 3.3));
        assert_eq!(normal.to_bits(), product(1.1, 3.3).to_bits());
    }

    #[test]
    fn the_threads_mode_is_restored_after_a_return_and_after_a_panic() {
        let before = read_mxcsr() & !0x3f; // without the sticky exception flags
        with_subnormals_flushed(|| product(1e-30, 1e-30));
        assert_eq!(read_mxcsr() & !0x3f, before);
        let caught = std::panic::catch_unwind(|| with_subnormals_flushed(|| panic!("inside")));
        assert!(caught.is_err());
        assert_eq!(
            read_mxcsr() & !0x3f,
            before,
            "a panic inside must not leave the flush mode on"
        );
        let after = product(f32::MIN_POSITIVE, 0.5);
        assert!(after > 0.0, "subnormals are back outside, got {after:e}");
    }
}
