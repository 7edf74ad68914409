//! NumPy's scalar arithmetic where it is not Rust's: Gymnasium computes some rewards on NumPy
//! float scalars, and for those to match to the bit, bc3-envs must round as NumPy does.

/// `x ** 2` for a NumPy float64 scalar: the C library's `pow(x, 2.0)`, which differs from
/// `x * x` in the last bit for about 0.1% of values (measured with NumPy 2.4 on glibc; NumPy's
/// array `np.square` is `x * x`, its scalar `**` is `pow`). The exponent goes through
/// `black_box` so that LLVM keeps the call instead of rewriting it into the multiplication.
pub fn square(x: f64) -> f64 {
    x.powf(std::hint::black_box(2.0))
}

/// [`square`] for a NumPy float32 scalar (NumPy calls `powf`).
pub fn square_f32(x: f32) -> f32 {
    x.powf(std::hint::black_box(2.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squares_are_the_c_library_pow_not_a_product() {
        // Values where NumPy's scalar `x ** 2` rounds differently from x * x (NumPy 2.4,
        // glibc); bc3-py's tests compare whole trajectories with Gymnasium's, bit for bit.
        let x = -2.8239505176090614_f64;
        assert_eq!(square(x), 7.974696525904486);
        assert_ne!(square(x), x * x);
        let u = -1.5392178297042847_f64 as f32;
        assert_eq!(square_f32(u), 2.3691916465759277_f64 as f32);
        assert_ne!(square_f32(u), u * u);
    }
}
