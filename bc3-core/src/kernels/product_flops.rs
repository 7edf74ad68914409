//! How much matrix-product arithmetic the fused kernel did: a per-thread count of the FLOPs
//! (2 x multiply-adds) of every product [`crate::kernels::ensemble_op`] runs on the Flex backend.
//!
//! It is what turns a measured time into a fraction of the kernel's ceiling (`bc3-bench bench
//! update`), and what a test compares with the closed-form cost of an update, so that a product
//! computed twice, or wider than needed, is seen. The count is taken on the thread that issues
//! the product (a product split over the rayon pool counts once, on its caller), so parallel
//! tests never see each other's counts. It costs one thread-local add per product.

use std::cell::Cell;

thread_local! {
    static FLOPS: Cell<u64> = const { Cell::new(0) };
}

/// Adds the FLOPs of `batch` products `[m, k] x [k, n]` to this thread's count.
#[inline]
pub(crate) fn count([batch, m, n, k]: [usize; 4]) {
    let flops = 2 * (batch * m * n * k) as u64;
    FLOPS.with(|f| f.set(f.get().wrapping_add(flops)));
}

/// This thread's FLOPs since the last call, which resets the count.
pub fn take() -> u64 {
    FLOPS.with(|f| f.replace(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_per_thread_and_resets_on_take() {
        let _ = take();
        count([2, 3, 4, 5]);
        count([1, 1, 1, 1]);
        std::thread::spawn(|| count([100, 100, 100, 100]))
            .join()
            .expect("thread");
        assert_eq!(take(), 2 * 120 + 2);
        assert_eq!(take(), 0);
    }
}
