//! `bench update` prints, for each case, the update's counted GFLOP and its rate as a share of
//! the kernel's ceiling: the figures the speed targets are stated in.

use crate::common::{bc3_bench, failed, ok};

#[test]
fn bench_update_reports_the_counted_gflop_and_the_share_of_the_ceiling() {
    // The gemm crate pinned: MKL (the default on Intel CPUs with AVX-512) computes the first layer's whole
    // input gradient in the actor step, 7 MFLOP more.
    let out = ok(&bc3_bench()
        .env("BC3_BLAS", "gemm")
        .args([
            "bench",
            "update",
            "--threads",
            "1",
            "--iters",
            "2",
            "--repeats",
            "2",
            "--warmup",
            "0",
        ])
        .args([
            "--devices",
            "flex,ndarray",
            "--variants",
            "bc3_k5_mean",
            "--shapes",
            "Hopper",
        ])
        .output()
        .unwrap());
    let row = |device: &str| -> Vec<String> {
        out.lines()
            .find(|l| l.starts_with(device) && l.contains("bc3_k5_mean"))
            .unwrap_or_else(|| panic!("no {device} row in:\n{out}"))
            .split_whitespace()
            .map(str::to_owned)
            .collect()
    };
    let flex = row("flex");
    // device threads variant shape updates/s ms/update MiB GFLOP GF/s ceil % ceil
    assert_eq!(flex.len(), 11, "{flex:?}");
    // BC3 at Hopper shapes: 2.044 GFLOP per update (see the `update_flops` test's closed form).
    assert_eq!(flex[7], "2.044", "{flex:?}");
    let number = |s: &str| s.parse::<f64>().unwrap_or_else(|_| panic!("{s:?} in {flex:?}"));
    let (rate, gfs, ceiling, share) = (number(&flex[4]), number(&flex[8]), number(&flex[9]), number(&flex[10]));
    // Both printed to one decimal: the rate's half-unit rounding moves its product by up to
    // 2.044 x 0.05, the figure's own by 0.05, and the GFLOP's printed 3 decimals by
    // 0.0005 x rate (seen: 28.3 updates/s and 58.0 GF/s from 2.0444 GFLOP at 28.345/s).
    assert!(
        (gfs - 2.044 * rate).abs() <= 2.044 * 0.05 + 0.05 + 0.0005 * rate + 1e-9,
        "{flex:?}"
    );
    assert!(ceiling > 0.0 && share > 0.0 && share < 200.0, "{flex:?}");
    // Nothing is counted off the Flex backend: dashes, not a fraction of zero.
    let ndarray = row("ndarray");
    assert_eq!(&ndarray[7..], ["-", "-", "-", "-"], "{ndarray:?}");
}

#[test]
fn bench_update_refuses_an_unknown_variant() {
    let err = failed(
        &bc3_bench()
            .args(["bench", "update", "--variants", "td4"])
            .output()
            .unwrap(),
    );
    assert!(
        err.contains("unknown variant 'td4'") && err.contains("bc3_k5_mean"),
        "{err}"
    );
}
