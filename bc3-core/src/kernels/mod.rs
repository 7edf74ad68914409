//! The compute kernels under the RL concepts: how the ensemble's products, Adam and the FLOP
//! count run on the CPU. A rule or agent author needs none of this: `CriticEnsemble`,
//! `FusedAdam` (re-exported at the crate root) and the `Aggregate` trait are the surface, and
//! they run on every backend. What is here is for someone changing how bc3 computes, and it
//! holds the promises the tests keep: the same bits at every thread count, whatever the buffers'
//! alignment, with MKL or the gemm crate.
//!
//! - [`ensemble_op`]: the ensemble's batched affine layer as one burn backend operation with
//!   its own backward pass (the stacked `[K, in, out]` products, bias and ReLU fused);
//! - [`blas`]: which matrix-product library those products use (MKL or the gemm crate), and the
//!   code path each reports, for provenance;
//! - [`fused_adam`]: Adam as one in-place pass per tensor, subnormals flushed;
//! - [`product_flops`]: the FLOPs of the fused products, counted per thread (benchmarks);
//! - `flex_storage`: a Flex tensor's `f32` buffer, borrowed in place.

pub mod blas;
pub mod ensemble_op;
pub(crate) mod flex_storage;
pub mod fused_adam;
pub mod product_flops;
