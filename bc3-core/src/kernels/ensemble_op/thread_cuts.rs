//! How one batched product's output rows are cut across the threads: ranges aligned at member
//! boundaries (or multiples of [`ROW_ALIGN`] rows inside a member's product), so that a row's
//! bits do not depend on the thread count, and when the gemm crate gives a column slice the
//! full product's bits.

/// The row ranges `[from, to)` of the flattened `[batch * m, n]` output that the threads of the
/// current rayon pool compute, one range per thread (see [`row_ranges`]); a single range below
/// [`PARALLEL_MIN_MACS`] multiply-adds or on one thread.
pub(super) fn thread_ranges([batch, m, n, k]: [usize; 4]) -> Vec<(usize, usize)> {
    let rows = batch * m;
    let threads = rayon::current_num_threads().min(rows);
    if threads > 1 && batch * m * n * k >= PARALLEL_MIN_MACS {
        row_ranges(rows, [m, n, k], threads)
    } else {
        vec![(0, rows)]
    }
}

/// Row counts of the kernel calls a product `[batch, m, k] @ [batch, k, n]` is computed with at
/// the current thread count: its thread ranges, cut again at member boundaries.
fn piece_rows(mnk_batch: [usize; 4]) -> Vec<usize> {
    let m = mnk_batch[1];
    let mut pieces = Vec::new();
    for (from, to) in thread_ranges(mnk_batch) {
        let mut r = from;
        while r < to {
            let count = (m - r % m).min(to - r);
            pieces.push(count);
            r += count;
        }
    }
    pieces
}

/// Whether the gemm crate gives columns `cols` of the products `[batch, m, k] @ [batch, k, full]`
/// the same bits when computed alone, `cols` wide: true where every kernel call of both widths
/// runs its blocked micro-kernel path with the whole depth in one block, where each element is
/// one sequential chain of FMAs over the depth whatever the width. Its other paths sum in other
/// orders: a matrix-vector kernel for one row or one column, an outer-product loop for a depth
/// of at most 2, a dot-product ("horizontal") kernel for calls of at most 256 elements, and depth
/// blocks that depend on the shape beyond a depth of 512.
pub(super) fn gemm_columns_match_full([batch, m, k]: [usize; 3], cols: usize, full: usize) -> bool {
    let blocked = |n: usize| {
        n >= 2
            && (3..=512).contains(&k)
            && piece_rows([batch, m, n, k])
                .iter()
                .all(|&rows| rows >= 2 && rows * n > 256)
    };
    blocked(cols) && blocked(full)
}

/// Rows of a member's product between two thread cuts. Chosen, not derived: 64 is a multiple of
/// the vector lanes (8-16 rows) and of the power-of-two row tiles, but not of the 24- and 48-row
/// tiles some kernel variants use, so this rule alone does not prove that a row keeps its place
/// in its tile whichever range it falls in. What bc3 guarantees is what the property test
/// `thread_invariance_shapes` shows: the same bits at 1-64 threads for members 1-8, batches
/// 1-1024 and widths 1-1024 (random shapes from a fixed seed, and every batch of 64q + 1 rows up
/// to 1024), with both kernels.
pub(super) const ROW_ALIGN: usize = 64;

/// `threads` contiguous ranges `[from, to)` covering `rows` = `batch * m` output rows of the
/// products `[m, k] @ [k, n]`, about equal, each cut at a member boundary or at a multiple of
/// [`ROW_ALIGN`] rows into a member's product, leaving at least [`ROW_ALIGN`] rows on both
/// sides. Unaligned cuts left pieces (down to a single row) that the gemm crate computes with
/// another kernel (its matrix-vector path, or a remainder loop without FMA), and so did an
/// aligned cut into a member of 64q + r rows (a piece of r rows): the bits depended on
/// `--threads`. Cuts are at member boundaries only for narrow products (`n` <
/// [`MIN_COLS_TO_SPLIT`], the critics' output layer: the gemm crate's matrix-vector kernel
/// depends on the row count too, and their rows are cheap) and for products deeper than
/// [`MAX_SPLIT_DEPTH`] at most 64 columns wide (the gemm crate blocks their depth one way
/// for calls of at most 64 x 64 and another for larger ones). The property test
/// `thread_invariance_shapes` checks random shapes at 1-64 threads for both kernels.
pub(super) fn row_ranges(rows: usize, [m, n, k]: [usize; 3], threads: usize) -> Vec<(usize, usize)> {
    let whole_members = n < MIN_COLS_TO_SPLIT || (k > MAX_SPLIT_DEPTH && n <= 64);
    let align = if whole_members { m.max(1) } else { ROW_ALIGN };
    let per = rows.div_ceil(threads.max(1));
    let mut cuts = vec![0];
    for t in 1..threads {
        let p = (t * per).min(rows);
        let (member, r) = (p / m, p % m);
        let aligned = ((r + align / 2) / align) * align;
        // A cut leaves both sides of the member at least `align` rows (or none): a shorter
        // remainder (down to the single row of a member of 64q + 1 rows) would run on another
        // kernel path than the whole member does on one thread.
        let cut = if aligned > 0 && aligned + align > m {
            (member + 1) * m
        } else {
            member * m + aligned
        };
        let last = *cuts.last().unwrap_or(&0);
        cuts.push(cut.clamp(last, rows));
    }
    cuts.push(rows);
    cuts.windows(2).filter(|w| w[1] > w[0]).map(|w| (w[0], w[1])).collect()
}

/// Products with fewer columns than this are split across threads at member boundaries only.
const MIN_COLS_TO_SPLIT: usize = 16;

/// The gemm crate's deepest product summed in one depth block whatever the shape (its small
/// path takes `min(k, 512)`, its general one `k` split into equal blocks of about 512).
const MAX_SPLIT_DEPTH: usize = 512;

/// Products below this many multiply-adds run on the calling thread (acting, tiny layers).
const PARALLEL_MIN_MACS: usize = 1 << 18;
