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

/// Student's t quantile `t_{0.975, df}` (two-sided 95%) for any real `df > 0` (fractional
/// Welch-Satterthwaite degrees of freedom included), exact (statrs' inverse CDF); NaN for
/// `df <= 0` or NaN.
pub fn t975(df: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    match StudentsT::new(0.0, 1.0, df) {
        Ok(t) if df.is_finite() => t.inverse_cdf(0.975),
        Ok(_) => 1.959_963_984_540_054, // df = inf: the normal quantile
        Err(_) => f64::NAN,
    }
}

/// Half-width of the 95% confidence interval of the mean of `v` (Student's t, ddof 1), or
/// `None` for fewer than two values: one value has no interval, and so supports no verdict.
pub fn ci95(v: &[f64]) -> Option<f64> {
    let n = v.len();
    (n >= 2).then(|| t975((n - 1) as f64) * (sample_var(v) / n as f64).sqrt())
}

/// [`ci95`] for plots: 0 (no band) for fewer than two values.
pub fn ci95_half_width(v: &[f64]) -> f64 {
    ci95(v).unwrap_or(0.0)
}

/// Welch's 95% CI of `mean(a) - mean(b)`: `(difference, half-width)`, with the exact t
/// quantile at the (fractional) Welch-Satterthwaite degrees of freedom; `None` unless both
/// have at least two values.
pub fn welch_ci95(a: &[f64], b: &[f64]) -> Option<(f64, f64)> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    // (mean, squared standard error, n)
    let moments = |v: &[f64]| (mean(v), sample_var(v) / v.len() as f64, v.len() as f64);
    let ((ma, sa, na), (mb, sb, nb)) = (moments(a), moments(b));
    let se2 = sa + sb;
    if se2 == 0.0 {
        return Some((ma - mb, 0.0));
    }
    let df = se2.powi(2) / (sa.powi(2) / (na - 1.0) + sb.powi(2) / (nb - 1.0));
    Some((ma - mb, t975(df) * se2.sqrt()))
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
        // scipy.stats.t.ppf(0.975, 3) = 3.182446305284263
        let h = 3.182_446_305_284_263 * (7.0f64 / 4.0).sqrt();
        assert!((ci95(&v).unwrap() - h).abs() < 1e-9);
        assert_eq!((mean(&[]), std(&[]), sample_var(&[1.0])), (0.0, 0.0, 0.0));
        assert_eq!((ci95(&[1.0]), ci95(&[]), ci95_half_width(&[1.0])), (None, None, 0.0));
    }

    #[test]
    fn t_quantiles_are_exact_at_every_df() {
        // scipy.stats.t.ppf(0.975, df) for df = 1, 2, 4.5, 30, 31, 60, 120, 1000.
        for (df, q) in [
            (1.0, 12.706_204_736_174_694),
            (2.0, 4.302_652_729_749_462),
            (4.5, 2.658_912_347_204_403),
            (30.0, 2.042_272_456_301_238),
            (31.0, 2.039_513_446_396_408),
            (60.0, 2.000_297_822_014_26),
            (120.0, 1.979_930_405_082_44),
            (1000.0, 1.962_339_080_826_408),
        ] {
            assert!((t975(df) - q).abs() < 1e-6, "df {df}: {} vs scipy {q}", t975(df));
        }
        // No jump to 1.96 past a table's end: monotone decreasing towards the normal quantile.
        assert!(t975(31.0) > t975(32.0) && t975(119.0) > 1.97);
        assert!(t975(0.0).is_nan() && t975(-1.0).is_nan());
    }

    #[test]
    fn welch_interval_of_a_difference() {
        // Equal variances and sizes: df = 2n - 2 = 4, scipy.stats.t.ppf(0.975, 4) = 2.776445105197793.
        let (d, h) = welch_ci95(&[1.0, 2.0, 3.0], &[0.0, 1.0, 2.0]).unwrap();
        assert!((d - 1.0).abs() < 1e-12);
        assert!((h - 2.776_445_105_197_793 * (2.0f64 / 3.0).sqrt()).abs() < 1e-9, "{h}");
        // Unequal: a = [1, 2, 3, 4], b = [0, 10]: se2 = 5/12 + 50/2 = 25.4167, df =
        // se2^2 / ((5/12)^2 / 3 + 25^2 / 1) = 1.0335154, scipy.stats.t.ppf(0.975, that) = 11.7726922.
        let (d, h) = welch_ci95(&[1.0, 2.0, 3.0, 4.0], &[0.0, 10.0]).unwrap();
        let se2: f64 = 5.0 / 12.0 + 25.0;
        let df = se2.powi(2) / ((5.0f64 / 12.0).powi(2) / 3.0 + 25.0f64.powi(2));
        assert!((d - (-2.5)).abs() < 1e-12);
        assert!((h - t975(df) * se2.sqrt()).abs() < 1e-9);
        assert!((t975(df) - 11.772_692_225_453_333).abs() < 1e-6, "{}", t975(df));
        assert!(welch_ci95(&[1.0], &[2.0, 3.0]).is_none());
    }

    #[test]
    fn median_odd_even_and_empty() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(Vec::new()).is_nan());
    }
}
