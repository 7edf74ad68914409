//! Tests of the fused ensemble product's pieces: thread cuts cover every row once, member-aligned,
//! and the output pass adds the bias to the kernel's own product.

use super::*;

#[test]
fn thread_cuts_are_member_aligned_and_cover_every_row_once() {
    for (batch, m, threads) in [
        (5, 23, 8),
        (5, 256, 6),
        (1, 1280, 7),
        (2, 14, 3),
        (1, 10, 8),
        (5, 1280, 2),
    ] {
        let rows = batch * m;
        let ranges = row_ranges(rows, [m, 256, 256], threads);
        assert!(ranges.len() <= threads);
        assert_eq!(ranges.first().map(|r| r.0), Some(0));
        assert_eq!(ranges.last().map(|r| r.1), Some(rows));
        for w in ranges.windows(2) {
            assert_eq!(w[0].1, w[1].0, "contiguous");
        }
        for &(from, _) in &ranges {
            assert!(
                from % m == 0 || (from % m) % ROW_ALIGN == 0,
                "{batch}x{m} at {threads}: cut at {from}"
            );
        }
    }
    // Walker2d BC3's first-layer weight gradient (5 members x 23 rows) at 8 threads: cuts only
    // at member boundaries, never a 1-row piece.
    assert!(
        row_ranges(115, [23, 256, 256], 8)
            .iter()
            .all(|&(a, b)| a % 23 == 0 && b % 23 == 0)
    );
    // A member of 64q + 1 rows: no piece of it shorter than ROW_ALIGN rows at any count.
    for q in 1..16 {
        let m = 64 * q + 1;
        for threads in 2..=8 {
            for (cut, _) in row_ranges(2 * m, [m, 256, 256], threads) {
                let r = cut % m;
                assert!(
                    r == 0 || (r >= ROW_ALIGN && m - r >= ROW_ALIGN),
                    "{m} rows at {threads}: cut {r} rows into a member"
                );
            }
        }
    }
    // Deeper than 512 and at most 64 columns: whole members only.
    assert!(
        row_ranges(1024, [1024, 16, 513], 4)
            .iter()
            .all(|&(a, b)| a % 1024 == 0 && b % 1024 == 0)
    );
    // The output layer (1 column): whole members only.
    assert!(
        row_ranges(6400, [1280, 1, 256], 8)
            .iter()
            .all(|&(a, b)| a % 1280 == 0 && b % 1280 == 0)
    );
}

/// `[batch, m, k] @ [batch, k, n] + bias` (each member its own operands), contiguous, one
/// kernel call per member, in one of two independent compositions: `bias_first`, every
/// output row filled with its member's bias and the kernel accumulating onto it (beta 1,
/// how this module worked before its output pass); else the kernel's product at beta 0,
/// then the bias added element by element.
fn member_products(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    [batch, m, k, n]: [usize; 4],
    mkl: Option<&'static crate::kernels::blas::Mkl>,
    bias_first: bool,
) -> Vec<f32> {
    let mut out: Vec<f32> = if bias_first {
        (0..batch * m)
            .flat_map(|r| b[(r / m) * n..(r / m + 1) * n].to_vec())
            .collect()
    } else {
        vec![f32::NAN; batch * m * n] // beta 0: never read, every element overwritten
    };
    let beta = if bias_first { 1.0 } else { 0.0 };
    for i in 0..batch {
        let (a, w, c) = (
            x[i * m * k..].as_ptr(),
            w[i * k * n..].as_ptr(),
            out[i * m * n..].as_mut_ptr(),
        );
        // SAFETY: contiguous row-major operands of exactly these shapes.
        unsafe {
            let done = mkl.is_some_and(|mkl| mkl.sgemm([m, n, k], a, [k as isize, 1], w, [n as isize, 1], beta, c));
            if !done {
                let p = gemm::Parallelism::None;
                gemm::gemm(
                    m, n, k, c, 1, n as isize, bias_first, a, 1, k as isize, w, 1, n as isize, 1.0, 1.0, false, false,
                    false, p,
                );
            }
        }
    }
    if !bias_first {
        for (r, row) in out.chunks_exact_mut(n).enumerate() {
            for (y, &bias) in row.iter_mut().zip(&b[(r / m) * n..(r / m + 1) * n]) {
                *y += bias;
            }
        }
    }
    out
}

/// The fused layer's output is the kernel's own product plus the bias (then the ReLU), bit
/// for bit, on every layer the presets run: each task's critic and actor layers, at the
/// update's batch, the BC3 target pass's K x N rows, the single row of acting and a few odd
/// row counts, for MKL (where present) and the gemm crate, with and without the ReLU. The
/// reference composes the two separately (one kernel call per member, then an element-wise
/// add), so a wrong member offset, bias row, piece boundary or epilogue fails it. Single
/// rows keep the bias-first form (see [`finish_piece`]). For the gemm crate, whose code is
/// the same on every x86-64 machine, the bias-first form must also give the same bits on
/// every other row count: the property that let the bias move into the output pass without
/// changing a run. (Without the single-row exception, the gemm crate's 1-row products
/// differed in up to ~60% of their elements, e.g. 155 of 256: this test caught it.) MKL's
/// bias-first differences are printed, not asserted: 0 on its AVX-512 path, 17% of the
/// elements on its AVX2 path on AMD Zen 3.
#[test]
fn the_output_pass_adds_the_bias_to_the_kernels_own_product() {
    let tasks = [(11, 3), (17, 6), (105, 8), (348, 17)];
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut random = |len: usize| -> Vec<f32> {
        (0..len)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 40) as f32 / (1u64 << 24) as f32 * 4.0 - 2.0
            })
            .collect()
    };
    let mut shapes = Vec::new();
    for (obs, act) in tasks {
        for (members, rows) in [
            (1, 256),
            (2, 256),
            (5, 256),
            (5, 1280),
            (1, 1),
            (1, 2),
            (2, 3),
            (1, 7),
            (1, 40),
            (2, 100),
            (1, 1000),
        ] {
            for (d_in, d_out) in [(obs + act, 256), (obs, 256), (256, 256), (256, 1), (256, 2 * act)] {
                shapes.push([members, rows, d_in, d_out]);
            }
        }
    }
    let kernels: Vec<(&str, Option<&'static crate::kernels::blas::Mkl>)> =
        [("gemm crate", None), ("MKL", crate::kernels::blas::mkl())]
            .into_iter()
            .filter(|(name, mkl)| *name == "gemm crate" || mkl.is_some())
            .collect();
    let relu = |v: f32| if v <= 0.0 { 0.0f32 } else { v };
    let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    let differing = |a: &[u32], b: &[u32]| a.iter().zip(b).filter(|(x, y)| x != y).count();
    let mut checked = 0;
    for &(kernel, mkl) in &kernels {
        let (mut mkl_forms_differ, mut mkl_elements) = (0, 0);
        for &[batch, m, k, n] in &shapes {
            let (x, w, b) = (random(batch * m * k), random(batch * k * n), random(batch * n));
            let bias_first = member_products(&x, &w, &b, [batch, m, k, n], mkl, true);
            let bias_after = member_products(&x, &w, &b, [batch, m, k, n], mkl, false);
            let reference = if m == 1 { &bias_first } else { &bias_after };
            if m > 1 {
                let forms_differ = differing(&bits(&bias_first), &bits(&bias_after));
                if mkl.is_some() {
                    mkl_forms_differ += forms_differ;
                    mkl_elements += bias_after.len();
                } else {
                    assert_eq!(
                        forms_differ,
                        0,
                        "gemm crate, [K, N, in, out] = {:?}: bias-first and bias-after differ in {forms_differ} of {}",
                        [batch, m, k, n],
                        bias_after.len()
                    );
                }
            }
            let tensor = |data: &[f32], shape: [usize; 3]| {
                FloatTensor::<Flex>::from_data(TensorData::new(data.to_vec(), Shape::new(shape)))
            };
            let (xt, wt, bt) = (
                tensor(&x, [batch, m, k]),
                tensor(&w, [batch, k, n]),
                tensor(&b, [batch, 1, n]),
            );
            for epilogue in [Epilogue::None, Epilogue::Relu] {
                let run = || flex_batched_matmul(&xt, &wt, Some(&bt), epilogue).expect("an f32 rank-3 product");
                let got = if mkl.is_some() {
                    crate::kernels::blas::with_mkl(run)
                } else {
                    crate::kernels::blas::without_mkl(run)
                };
                let expected: Vec<f32> = match epilogue {
                    Epilogue::Relu => reference.iter().map(|&v| relu(v)).collect(),
                    Epilogue::None => reference.clone(),
                };
                let differ = differing(&bits(got.storage::<f32>()), &bits(&expected));
                assert_eq!(
                    differ,
                    0,
                    "{kernel}, [K, N, in, out] = {:?}, {epilogue:?}: {differ} of {} elements differ",
                    [batch, m, k, n],
                    expected.len()
                );
                checked += 1;
            }
        }
        if mkl.is_some() {
            eprintln!("MKL: bias-first and bias-after forms differ in {mkl_forms_differ} of {mkl_elements} elements");
        }
    }
    assert!(checked >= 2 * shapes.len(), "checked {checked}");
}
