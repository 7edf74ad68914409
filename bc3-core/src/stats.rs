//! The few statistics bc3 reports (evaluation returns, bias, results over seeds, benchmark
//! rounds), written once so every table and plot agrees on the definitions.

/// Arithmetic mean; 0 for no values.
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Population standard deviation (ddof 0, numpy's default); 0 for no values.
pub fn std(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// Sample variance (ddof 1); 0 for fewer than two values.
pub fn sample_var(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = mean(v);
    v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64
}

/// Median (the mean of the middle pair for an even count; NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// Student's t quantile `t_{0.975, df}` (two-sided 95%), for df = 1..30; 1.96 beyond.
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    T.get(df.wrapping_sub(1)).copied().unwrap_or(1.96)
}

/// Half-width of the 95% confidence interval of the mean of `v` (Student's t, ddof 1); 0 for
/// fewer than two values.
pub fn ci95_half_width(v: &[f64]) -> f64 {
    let n = v.len();
    if n < 2 {
        return 0.0;
    }
    t975(n - 1) * (sample_var(v) / n as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn against_numpy_and_scipy() {
        let v = [1.0, 2.0, 4.0, 7.0];
        assert_eq!(mean(&v), 3.5);
        // numpy.std([1, 2, 4, 7]) = 2.2912878474779199; numpy.var(..., ddof=1) = 7.0
        assert!((std(&v) - 2.291_287_847_477_92).abs() < 1e-12);
        assert!((sample_var(&v) - 7.0).abs() < 1e-12);
        // scipy.stats.t.ppf(0.975, 3) * sqrt(7 / 4) = 4.2099...
        assert!((ci95_half_width(&v) - 3.182 * (7.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert_eq!(
            (mean(&[]), std(&[]), sample_var(&[1.0]), ci95_half_width(&[1.0])),
            (0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!(t975(1), 12.706);
        assert_eq!(t975(100), 1.96);
    }

    #[test]
    fn median_odd_even_and_empty() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(Vec::new()).is_nan());
    }
}
