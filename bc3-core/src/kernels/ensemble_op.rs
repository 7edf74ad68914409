//! The ensemble's batched affine map `y[k] = x[k] @ w[k] + b[k]` as ONE backend operation with
//! its own backward pass (a burn backend extension).
//!
//! Composed from burn's generic ops, each layer of the stacked critic costs two autodiff nodes
//! (batched matmul, broadcast bias add), and on Flex every matmul output is first zero-filled
//! and then copied once more into an aligned buffer (burn-flex 0.22 allocates it through
//! `Bytes::from_bytes_vec`, which re-aligns a `Vec<u8>` by copying). Profiles of the critic's
//! forward + backward put those two passes at ~9% of the time. Here the Flex kernel writes the
//! product into a fresh `f32` buffer (no zeroing, no copy) and adds the bias, with the ReLU of
//! a hidden layer, in one pass over each piece while it is in cache, and the backward pass is
//! one node computing the three gradients with the same copy-free batched matmul. Other
//! backends run the default bodies, i.e. burn's own matmul and add, with the same single-node
//! backward.

// burn 0.22 deprecates burn-ndarray in favour of flex; the owner asked for both CPU backends.
#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::{ActivationOps, FloatTensorOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, DispatchDevice, Flex, TensorMetadata, backend_extension};
use burn::tensor::{DType, Device, Shape, Slice, Tensor, TensorData};
use rayon::prelude::*;

use crate::activation::Activation;

/// Backends that run the ensemble's affine layers as one fused operation.
#[cfg_attr(feature = "ndarray", backend_extension(NdArray, Flex, Autodiff))]
#[cfg_attr(not(feature = "ndarray"), backend_extension(Flex, Autodiff))]
pub trait EnsembleOps: Backend {
    /// `x [Bx, N, in] @ w [K, in, out] + b [K, 1, out] -> [K, N, out]`, where `Bx` is K (each
    /// member its own batch) or 1 (one batch shared by all members, never copied K times).
    fn ensemble_affine(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_add(Self::float_matmul(x, w), b)
    }

    /// `relu(x @ w + b)` with the shapes of [`EnsembleOps::ensemble_affine`]: a hidden layer
    /// and its ReLU as one operation (Flex applies the ReLU to each output row range right
    /// after its product, while it is in cache, instead of a separate pass and buffer).
    fn ensemble_affine_relu(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::relu(Self::ensemble_affine(x, w, b))
    }

    /// `act([x0 | x1] @ w + b)` (`relu`: with its ReLU) on an input given as two column blocks,
    /// `x0 [Bx, N, in0]` and `x1 [Bx, N, in1]`: a critic's first layer on (observation,
    /// action). The blocks are joined here, so that the backward pass computes the input
    /// gradient only for the columns of a block that needs one (the actor step's action: at
    /// Humanoid shapes the observation's 348 columns are 95% of that product).
    fn ensemble_affine_cat(
        x0: FloatTensor<Self>,
        x1: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        relu: bool,
    ) -> FloatTensor<Self> {
        affine_then::<Self>(join_columns::<Self>(x0, x1), w, b, relu)
    }

    /// Batched matmul `[Ba, M, K] @ [Bb, K, N] -> [max(Ba, Bb), M, N]` (a batch of 1 broadcasts),
    /// the product the backward pass needs, without autodiff.
    fn ensemble_matmul(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_matmul(lhs, rhs)
    }

    /// Columns `from..to` of `lhs @ rhs` (shapes of [`EnsembleOps::ensemble_matmul`]), with the
    /// bits they have in the full product. A backend computes the narrower product
    /// `lhs @ rhs[.., from..to]` only where its kernel is known to round those columns the same;
    /// by default they are sliced from the full product.
    fn ensemble_matmul_columns(
        lhs: FloatTensor<Self>,
        rhs: FloatTensor<Self>,
        from: usize,
        to: usize,
    ) -> FloatTensor<Self> {
        columns_of_full_product::<Self>(lhs, rhs, from, to)
    }
}

/// `lhs @ rhs[.., from..to]`: the product on the columns `from..to` of `rhs` alone.
fn narrow_product<B: EnsembleOps>(lhs: FloatTensor<B>, rhs: FloatTensor<B>, from: usize, to: usize) -> FloatTensor<B> {
    let cols = Slice::new(from as isize, Some(to as isize), 1);
    B::ensemble_matmul(lhs, B::float_slice(rhs, &[Slice::full(), Slice::full(), cols]))
}

/// `(lhs @ rhs)[.., from..to]`: the full product, then its columns `from..to`.
fn columns_of_full_product<B: EnsembleOps>(
    lhs: FloatTensor<B>,
    rhs: FloatTensor<B>,
    from: usize,
    to: usize,
) -> FloatTensor<B> {
    let width = rhs.shape()[2];
    let full = B::ensemble_matmul(lhs, rhs);
    if (from, to) == (0, width) {
        return full;
    }
    let cols = Slice::new(from as isize, Some(to as isize), 1);
    B::float_slice(full, &[Slice::full(), Slice::full(), cols])
}

#[cfg(feature = "ndarray")]
impl EnsembleOps for NdArray {}

impl EnsembleOps for Flex {
    fn ensemble_affine(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        match flex_batched_matmul(&x, &w, Some(&b), Epilogue::None) {
            Some(out) => out,
            None => Self::float_add(Self::float_matmul(x, w), b),
        }
    }

    fn ensemble_affine_relu(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        match flex_batched_matmul(&x, &w, Some(&b), Epilogue::Relu) {
            Some(out) => out,
            None => Self::relu(Self::float_add(Self::float_matmul(x, w), b)),
        }
    }

    fn ensemble_matmul(lhs: FloatTensor<Self>, rhs: FloatTensor<Self>) -> FloatTensor<Self> {
        flex_batched_matmul(&lhs, &rhs, None, Epilogue::None).unwrap_or_else(|| Self::float_matmul(lhs, rhs))
    }

    /// The narrower product where the gemm crate runs both widths on the same path (see
    /// [`gemm_columns_match_full`]). Never under MKL: on its AVX2 path, products 3-8 columns wide
    /// round 60-90% of their elements differently from the same columns of a wider product.
    fn ensemble_matmul_columns(
        lhs: FloatTensor<Self>,
        rhs: FloatTensor<Self>,
        from: usize,
        to: usize,
    ) -> FloatTensor<Self> {
        let (ls, rs) = (lhs.shape(), rhs.shape());
        let shape = [ls[0].max(rs[0]), ls[1], ls[2]];
        if crate::kernels::blas::active().is_none() && gemm_columns_match_full(shape, to - from, rs[2]) {
            narrow_product::<Self>(lhs, rhs, from, to)
        } else {
            columns_of_full_product::<Self>(lhs, rhs, from, to)
        }
    }
}

/// One autodiff node for the affine layer, with or without its ReLU: the gradients of x, w
/// and b from one output gradient. After a fused ReLU the output gradient is first masked where
/// the output is not positive (burn's own `relu_backward`, so the bits equal those of ReLU as a
/// node of its own).
#[derive(Debug)]
struct EnsembleAffineBackward<B: Backend> {
    _backend: core::marker::PhantomData<B>,
}

/// Checkpointed x (needed for dw), checkpointed w (needed for dx), and x's batch size.
type AffineState = (Option<NodeId>, Option<NodeId>, usize);

impl<B: Backend + EnsembleOps> Backward<B, 3> for EnsembleAffineBackward<B> {
    /// The affine state, and the layer's output `[K, N, out]` where a ReLU was fused in.
    type State = (AffineState, Option<FloatTensor<B>>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, checkpointer: &mut Checkpointer) {
        let (state, relu_output) = ops.state;
        let mut grad = grads.consume::<B>(&ops.node); // [K, N, out]
        if let Some(output) = relu_output {
            grad = B::relu_backward(output, grad);
        }
        affine_backward::<B>(grad, ops.parents.map(|p| p.map(|n| n.id)), state, grads, checkpointer);
    }
}

/// Registers the gradients of x, w and b of `y = x @ w + b` from `grad` = dL/dy `[K, N, out]`.
fn affine_backward<B: Backend + EnsembleOps>(
    grad: FloatTensor<B>,
    [node_x, node_w, node_b]: [Option<NodeId>; 3],
    (x_state, w_state, x_batch): AffineState,
    grads: &mut Gradients,
    checkpointer: &mut Checkpointer,
) {
    let members = grad.shape()[0];
    register_parameter_grads::<B>(&grad, [node_w, node_b], grads, || {
        checkpointer.retrieve_node_output(x_state.expect("x is checkpointed for dw"))
    });
    if let Some(node) = node_x {
        let w: FloatTensor<B> = checkpointer.retrieve_node_output(w_state.expect("w is checkpointed for dx"));
        let mut dx = B::ensemble_matmul(grad, B::float_swap_dims(w, 1, 2)); // [K, N, in]
        if x_batch == 1 && members > 1 {
            dx = B::float_sum_dim(dx, 0); // the shared batch collects every member's gradient
        }
        grads.register::<B>(node, dx);
    }
}

/// Registers the gradients of w and b of `y = x @ w + b` from `grad` = dL/dy `[K, N, out]`;
/// `x` `[Bx, N, in]` is fetched only where w needs its gradient.
fn register_parameter_grads<B: Backend + EnsembleOps>(
    grad: &FloatTensor<B>,
    [node_w, node_b]: [Option<NodeId>; 2],
    grads: &mut Gradients,
    x: impl FnOnce() -> FloatTensor<B>,
) {
    if let Some(node) = node_b {
        grads.register::<B>(node, B::float_sum_dim(grad.clone(), 1));
    }
    if let Some(node) = node_w {
        // [Bx, in, N] @ [K, N, out]: a shared batch broadcasts over the members.
        grads.register::<B>(node, B::ensemble_matmul(B::float_swap_dims(x(), 1, 2), grad.clone()));
    }
}

/// `x @ w + b`, with its ReLU where `relu`, on backend `B`.
fn affine_then<B: EnsembleOps>(x: FloatTensor<B>, w: FloatTensor<B>, b: FloatTensor<B>, relu: bool) -> FloatTensor<B> {
    if relu {
        B::ensemble_affine_relu(x, w, b)
    } else {
        B::ensemble_affine(x, w, b)
    }
}

/// `[Bx, N, in0] ++ [Bx, N, in1] -> [Bx, N, in0 + in1]`, joined as rows of 2-D matrices:
/// burn-ndarray concatenates a rank-3 last axis through a strided copy plus a relayout; on Flex
/// both forms are one copy.
fn join_columns<B: Backend>(x0: FloatTensor<B>, x1: FloatTensor<B>) -> FloatTensor<B> {
    let (s0, s1) = (x0.shape(), x1.shape());
    let (rows, in0, in1) = (s0[0] * s0[1], s0[2], s1[2]);
    let joined = B::float_cat(
        vec![
            B::float_reshape(x0, Shape::new([rows, in0])),
            B::float_reshape(x1, Shape::new([rows, in1])),
        ],
        1,
    );
    B::float_reshape(joined, Shape::new([s0[0], s0[1], in0 + in1]))
}

/// The backward pass of [`EnsembleOps::ensemble_affine_cat`]: the gradients of the two input
/// blocks, w and b from one output gradient.
#[derive(Debug)]
struct EnsembleAffineCatBackward<B: Backend> {
    _backend: core::marker::PhantomData<B>,
}

/// What the joined layer's backward pass keeps from its forward pass.
#[derive(Clone, Debug)]
struct AffineCatState<B: Backend> {
    /// The joined input `[Bx, N, in0 + in1]`, where w needs a gradient.
    x: Option<FloatTensor<B>>,
    /// `w [K, in0 + in1, out]`, where an input block needs a gradient.
    w: Option<FloatTensor<B>>,
    /// The first block's width `in0`.
    in0: usize,
    /// The inputs' batch size `Bx`: K, or 1 for a batch shared by every member.
    x_batch: usize,
    /// The layer's output `[K, N, out]`, where a ReLU was fused in (the mask's source).
    relu_output: Option<FloatTensor<B>>,
}

impl<B: Backend + EnsembleOps> Backward<B, 4> for EnsembleAffineCatBackward<B> {
    type State = AffineCatState<B>;

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let state = ops.state;
        let mut grad = grads.consume::<B>(&ops.node); // [K, N, out]
        if let Some(output) = state.relu_output {
            grad = B::relu_backward(output, grad);
        }
        let [node_x0, node_x1, node_w, node_b] = ops.parents.map(|p| p.map(|n| n.id));
        register_parameter_grads::<B>(&grad, [node_w, node_b], grads, || {
            state.x.expect("the joined input is kept for dw")
        });
        if node_x0.is_none() && node_x1.is_none() {
            return;
        }
        let w = state.w.expect("w is kept for dx");
        let width = w.shape()[1];
        // Only the columns of the blocks that need a gradient, `(grad @ w^T)[.., from..to]`,
        // with the bits of the full product's columns (tested on every preset shape).
        let (from, to) = match (node_x0.is_some(), node_x1.is_some()) {
            (true, false) => (0, state.in0),
            (false, true) => (state.in0, width),
            _ => (0, width),
        };
        let members = grad.shape()[0];
        let mut dx = B::ensemble_matmul_columns(grad, B::float_swap_dims(w, 1, 2), from, to); // [K, N, to - from]
        if state.x_batch == 1 && members > 1 {
            dx = B::float_sum_dim(dx, 0); // the shared batch collects every member's gradient
        }
        for (node, block) in [(node_x0, (0, state.in0)), (node_x1, (state.in0, width))] {
            let Some(node) = node else { continue };
            let block_grad = if block == (from, to) {
                dx.clone()
            } else {
                let cols = Slice::new((block.0 - from) as isize, Some((block.1 - from) as isize), 1);
                B::float_slice(dx.clone(), &[Slice::full(), Slice::full(), cols])
            };
            grads.register::<B>(node, block_grad);
        }
    }
}

impl<B: Backend + EnsembleOps, C: CheckpointStrategy> EnsembleOps for Autodiff<B, C> {
    fn ensemble_affine(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        affine_node::<B, C>(x, w, b, false)
    }

    fn ensemble_affine_relu(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        affine_node::<B, C>(x, w, b, true)
    }

    fn ensemble_affine_cat(
        x0: FloatTensor<Self>,
        x1: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        relu: bool,
    ) -> FloatTensor<Self> {
        affine_cat_node::<B, C>(x0, x1, w, b, relu)
    }
}

/// The fused affine map (`relu`: with its ReLU) on the inner backend, recorded as one node.
fn affine_node<B: Backend + EnsembleOps, C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<B, C>>,
    w: FloatTensor<Autodiff<B, C>>,
    b: FloatTensor<Autodiff<B, C>>,
    relu: bool,
) -> FloatTensor<Autodiff<B, C>> {
    let x_tracked = x.is_tracked();
    let w_tracked = w.is_tracked();
    let x_batch = x.primitive().shape()[0];
    let node = EnsembleAffineBackward::<B> {
        _backend: core::marker::PhantomData,
    };
    match node
        .prepare::<C>([x.node(), w.node(), b.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(mut prep) => {
            // x is only needed for w's gradient and w only for x's.
            let x_state = w_tracked.then(|| prep.checkpoint(&x));
            let w_state = x_tracked.then(|| prep.checkpoint(&w));
            let out = affine_then::<B>(x.into_primitive(), w.into_primitive(), b.into_primitive(), relu);
            // After a ReLU, the output is the mask's source: a shared handle, not a copy.
            let mask = relu.then(|| out.clone());
            prep.finish(((x_state, w_state, x_batch), mask), out)
        }
        OpsKind::UnTracked(prep) => prep.finish(affine_then::<B>(
            x.into_primitive(),
            w.into_primitive(),
            b.into_primitive(),
            relu,
        )),
    }
}

/// The joined first layer on the inner backend, recorded as one node whose backward pass
/// computes only the input gradients the graph asks for (see [`EnsembleOps::ensemble_affine_cat`]).
fn affine_cat_node<B: Backend + EnsembleOps, C: CheckpointStrategy>(
    x0: FloatTensor<Autodiff<B, C>>,
    x1: FloatTensor<Autodiff<B, C>>,
    w: FloatTensor<Autodiff<B, C>>,
    b: FloatTensor<Autodiff<B, C>>,
    relu: bool,
) -> FloatTensor<Autodiff<B, C>> {
    let inputs_tracked = x0.is_tracked() || x1.is_tracked();
    let w_tracked = w.is_tracked();
    let (x_batch, in0) = (x0.primitive().shape()[0], x0.primitive().shape()[2]);
    let node = EnsembleAffineCatBackward::<B> {
        _backend: core::marker::PhantomData,
    };
    match node
        .prepare::<C>([x0.node(), x1.node(), w.node(), b.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let x = join_columns::<B>(x0.into_primitive(), x1.into_primitive());
            let w = w.into_primitive();
            let state_x = w_tracked.then(|| x.clone());
            let state_w = inputs_tracked.then(|| w.clone());
            let out = affine_then::<B>(x, w, b.into_primitive(), relu);
            let state = AffineCatState {
                x: state_x,
                w: state_w,
                in0,
                x_batch,
                relu_output: relu.then(|| out.clone()),
            };
            prep.finish(state, out)
        }
        OpsKind::UnTracked(prep) => prep.finish(B::ensemble_affine_cat(
            x0.into_primitive(),
            x1.into_primitive(),
            w.into_primitive(),
            b.into_primitive(),
            relu,
        )),
    }
}

/// Whether `device` runs [`ensemble_affine`] (Flex and NdArray, with or without autodiff);
/// other backends (wgpu, cuda) compose burn's own matmul and add instead.
pub fn has_fused_affine(device: &Device) -> bool {
    match device.clone().inner().as_dispatch() {
        DispatchDevice::Flex(_) => true,
        #[cfg(feature = "ndarray")]
        DispatchDevice::NdArray(_) => true,
        _ => false,
    }
}

/// `x [Bx, N, in] @ w [K, in, out] + b [K, 1, out] -> [K, N, out]` as one backend operation
/// with a one-node backward pass; on devices without the extension, burn's matmul and add.
pub fn ensemble_affine(x: Tensor<3>, w: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    if !has_fused_affine(&x.device()) {
        return x.matmul(w) + b;
    }
    Tensor::from_dispatch(<Dispatch as EnsembleOps>::ensemble_affine(
        x.into_dispatch(),
        w.into_dispatch(),
        b.into_dispatch(),
    ))
}

/// `relu(x @ w + b)` with the shapes of [`ensemble_affine`]: one operation and one autodiff
/// node on Flex and NdArray (bit-identical to the separate ReLU); burn's ops elsewhere.
pub fn ensemble_affine_relu(x: Tensor<3>, w: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    if !has_fused_affine(&x.device()) {
        return burn::tensor::activation::relu(x.matmul(w) + b);
    }
    Tensor::from_dispatch(<Dispatch as EnsembleOps>::ensemble_affine_relu(
        x.into_dispatch(),
        w.into_dispatch(),
        b.into_dispatch(),
    ))
}

/// `act(x @ w + b)` (no activation for `None`): the ReLU fused into the product where the
/// device has the fused operation, any other activation as its own element-wise pass.
pub fn ensemble_affine_then(x: Tensor<3>, w: Tensor<3>, b: Tensor<3>, act: Option<Activation>) -> Tensor<3> {
    match act {
        None => ensemble_affine(x, w, b),
        Some(Activation::Relu) => ensemble_affine_relu(x, w, b),
        Some(other) => other.apply(ensemble_affine(x, w, b)),
    }
}

/// `act([x0 | x1] @ w + b)` for an input given as two column blocks `x0 [Bx, N, in0]` and
/// `x1 [Bx, N, in1]` (a critic's observation and action): the same forward values as joining
/// them first, with a backward pass that computes only the blocks' gradients the graph needs
/// (see [`EnsembleOps::ensemble_affine_cat`]); on devices without the extension, burn's
/// concatenation, matmul and add.
pub fn ensemble_affine_cat_then(
    x0: Tensor<3>,
    x1: Tensor<3>,
    w: Tensor<3>,
    b: Tensor<3>,
    act: Option<Activation>,
) -> Tensor<3> {
    if !has_fused_affine(&x0.device()) {
        let [bx, n, in0] = x0.dims();
        let in1 = x1.dims()[2];
        let x = Tensor::cat(vec![x0.reshape([bx * n, in0]), x1.reshape([bx * n, in1])], 1).reshape([bx, n, in0 + in1]);
        return ensemble_affine_then(x, w, b, act);
    }
    let relu = act == Some(Activation::Relu);
    let out = Tensor::from_dispatch(<Dispatch as EnsembleOps>::ensemble_affine_cat(
        x0.into_dispatch(),
        x1.into_dispatch(),
        w.into_dispatch(),
        b.into_dispatch(),
        relu,
    ));
    match act {
        Some(other) if !relu => other.apply(out),
        _ => out,
    }
}

/// What the product's output pass applies to each row range after the product.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Epilogue {
    /// The product (plus bias) as is.
    None,
    /// `max(y, 0)` with NaN kept (burn-flex's `relu`, bit for bit).
    Relu,
}

/// Rank-3 f32 batched matmul on Flex tensors of any strides, writing each output matrix once:
/// into uninitialised memory (the kernel does not read the destination), then the bias and
/// `epilogue` on each piece while it is in cache. The kernel is MKL's sgemm where
/// [`crate::kernels::blas`] found it, else the `gemm` crate. `None` for shapes or dtypes it does not cover.
fn flex_batched_matmul(
    lhs: &FloatTensor<Flex>,
    rhs: &FloatTensor<Flex>,
    bias: Option<&FloatTensor<Flex>>,
    epilogue: Epilogue,
) -> Option<FloatTensor<Flex>> {
    let (ls, rs) = (lhs.layout(), rhs.layout());
    if lhs.dtype() != DType::F32
        || rhs.dtype() != DType::F32
        || ls.shape().num_dims() != 3
        || rs.shape().num_dims() != 3
    {
        return None;
    }
    let [lb, m, k] = [ls.shape()[0], ls.shape()[1], ls.shape()[2]];
    let [rb, k2, n] = [rs.shape()[0], rs.shape()[1], rs.shape()[2]];
    let batch = lb.max(rb);
    if k == 0 || k != k2 || (lb != batch && lb != 1) || (rb != batch && rb != 1) {
        return None;
    }
    // Each member's bias row, gathered contiguously `[batch, n]` (a few KiB): each piece adds
    // it to its own output rows right after its product, on the thread that computed them.
    let bias_rows: Option<Vec<f32>> = match bias {
        Some(b) => {
            let l = b.layout();
            if b.dtype() != DType::F32 || l.shape().dims::<3>() != [batch, 1, n] {
                return None;
            }
            let (data, st, b0) = (b.storage::<f32>(), l.strides(), l.start_offset() as isize);
            Some(
                (0..batch)
                    .flat_map(|i| (0..n).map(move |j| (b0 + i as isize * st[0] + j as isize * st[2]) as usize))
                    .map(|at| data[at])
                    .collect(),
            )
        }
        None => None,
    };
    let (lst, rst) = (ls.strides(), rs.strides());
    let lhs_data = lhs.storage::<f32>();
    let rhs_data = rhs.storage::<f32>();
    let len = batch * m * n;
    let mut out: Vec<f32> = Vec::with_capacity(len);
    let operands = Operands {
        lhs: lhs_data.as_ptr().wrapping_add(ls.start_offset()) as usize,
        rhs: rhs_data.as_ptr().wrapping_add(rs.start_offset()) as usize,
        dst: out.as_mut_ptr() as usize,
        lhs_strides: [if lb == 1 { 0 } else { lst[0] }, lst[1], lst[2]],
        rhs_strides: [if rb == 1 { 0 } else { rst[0] }, rst[1], rst[2]],
        mnk: [m, n, k],
        bias: bias_rows.as_ref().map(|b| b.as_ptr() as usize),
        epilogue,
        // Chosen on the calling thread (where `blas::with_kernel` may be in force) for all.
        mkl: crate::kernels::blas::active(),
    };
    // Coarse-grained threads: the batch's `batch * m` output rows are cut into one contiguous
    // range per thread of the current rayon pool, each range run as sequential products, cut
    // only at rows aligned within their member's product (see [`row_ranges`]), so that every
    // output row is computed by the same kernel path at any thread count.
    crate::kernels::product_flops::count([batch, m, n, k]);
    let ranges = thread_ranges([batch, m, n, k]);
    if ranges.len() > 1 {
        ranges.into_par_iter().for_each(|(from, to)| {
            // SAFETY: the ranges are disjoint, so no two threads write the same output rows.
            unsafe { operands.rows(from, to) }
        });
    } else {
        // SAFETY: as above, one range covering every row.
        unsafe { operands.rows(0, batch * m) }
    }
    // SAFETY: every one of the `len` elements was written above (by the kernel, beta 0).
    unsafe { out.set_len(len) };
    Some(FloatTensor::<Flex>::from_data(TensorData::new(
        out,
        Shape::new([batch, m, n]),
    )))
}

/// One batched product's operands as addresses (so that threads can share them) with their
/// element strides; member `i`'s lhs/rhs start at `i * strides[0]` (stride 0: a shared batch).
#[derive(Clone, Copy)]
struct Operands {
    lhs: usize,
    rhs: usize,
    dst: usize,
    lhs_strides: [isize; 3],
    rhs_strides: [isize; 3],
    /// `[m, n, k]` of each member's product.
    mnk: [usize; 3],
    /// Address of the `[batch, n]` bias rows: each piece's rows get their member's row added
    /// after the product (see [`finish_piece`]); `None`: no bias.
    bias: Option<usize>,
    /// Applied to each piece after its product.
    epilogue: Epilogue,
    /// The kernel: MKL, or the `gemm` crate when `None`.
    mkl: Option<&'static crate::kernels::blas::Mkl>,
}

impl Operands {
    /// Computes output rows `[from, to)` of the flattened `[batch * m, n]` result, member by
    /// member, each piece as one sequential MKL (or `gemm`) call.
    ///
    /// # Safety
    /// The addresses and strides must describe in-bounds storage of the shapes in `mnk`, the
    /// destination must hold `batch * m * n` elements, and no other thread may write rows
    /// `[from, to)` meanwhile.
    unsafe fn rows(&self, from: usize, to: usize) {
        let [m, n, k] = self.mnk;
        let (ls, rs) = (self.lhs_strides, self.rhs_strides);
        let mkl = self.mkl;
        let mut r = from;
        while r < to {
            let (i, row) = (r / m, r % m);
            let count = (m - row).min(to - r);
            // SAFETY: per the contract, these offsets stay inside each operand's storage and
            // the destination block (`count` rows of `n`) belongs to this call alone; the bias
            // rows hold `batch * n` elements. With beta 0 (`read_dst` false) neither kernel reads
            // the destination; it writes every element (a bias-first row is filled first).
            unsafe {
                let a = (self.lhs as *const f32).offset(i as isize * ls[0] + row as isize * ls[1]);
                let b = (self.rhs as *const f32).offset(i as isize * rs[0]);
                let c = (self.dst as *mut f32).add(r * n);
                let bias = self
                    .bias
                    .map(|bias| std::slice::from_raw_parts((bias as *const f32).add(i * n), n));
                // A single row keeps the bias-first form (the row filled with the bias, the
                // kernel accumulating onto it): the gemm crate's matrix-vector kernel adds each
                // term to the destination as it goes, so adding the bias after would round
                // differently there (see [`finish_piece`]).
                let (bias_first, bias_after) = if count == 1 { (bias, None) } else { (None, bias) };
                if let Some(bias) = bias_first {
                    std::ptr::copy_nonoverlapping(bias.as_ptr(), c, n);
                }
                let beta = if bias_first.is_some() { 1.0 } else { 0.0 };
                let done =
                    mkl.is_some_and(|mkl| mkl.sgemm([count, n, k], a, [ls[1], ls[2]], b, [rs[1], rs[2]], beta, c));
                if !done {
                    gemm::gemm(
                        count,
                        n,
                        k,
                        c,
                        1,
                        n as isize,
                        bias_first.is_some(),
                        a,
                        ls[2],
                        ls[1],
                        b,
                        rs[2],
                        rs[1],
                        1.0,
                        1.0,
                        false,
                        false,
                        false,
                        gemm::Parallelism::None,
                    );
                }
                let piece = std::slice::from_raw_parts_mut(c, count * n);
                finish_piece(piece, bias_after, self.epilogue);
            }
            r += count;
        }
    }
}

/// The output pass of one piece (`count` rows of `n`, just written by the kernel): its
/// member's bias row added to every row, then the epilogue, while the piece is in cache.
///
/// The sum is `product + bias`, rounded once after the kernel's whole product. The form this
/// pass replaced (rows filled with the bias, the kernel accumulating onto them at beta 1) gives
/// the same bits only where the kernel sums the whole depth `k` before it touches the
/// destination: the gemm crate does on all but single rows (which therefore keep the
/// bias-first form), and so does MKL's AVX-512 path on the Intel machines this was first
/// measured on; MKL's AVX2 path on AMD Zen 3 does not (17% of the elements differ, by a
/// rounding). Bits are therefore per CPU model, as MKL's are anyway; the unit test
/// `the_output_pass_adds_the_bias_to_the_kernels_own_product` checks every preset's layer
/// shapes against the product and bias composed separately, for both kernels. The ReLU is
/// burn-flex's bit for bit: NaN propagates (NaN <= 0 is false), every other value not above 0
/// (-0.0 included) becomes +0. Selects, not conditional stores: they compile to a compare and a
/// mask per vector (a branchy form ran ~25% of a SAC update).
fn finish_piece(piece: &mut [f32], bias: Option<&[f32]>, epilogue: Epilogue) {
    let relu = |v: f32| if v <= 0.0 { 0.0 } else { v };
    match (bias, epilogue) {
        (Some(bias), Epilogue::Relu) => {
            for row in piece.chunks_exact_mut(bias.len()) {
                for (y, &b) in row.iter_mut().zip(bias) {
                    *y = relu(*y + b);
                }
            }
        }
        (Some(bias), Epilogue::None) => {
            for row in piece.chunks_exact_mut(bias.len()) {
                for (y, &b) in row.iter_mut().zip(bias) {
                    *y += b;
                }
            }
        }
        (None, Epilogue::Relu) => piece.iter_mut().for_each(|y| *y = relu(*y)),
        (None, Epilogue::None) => {}
    }
}

mod thread_cuts;
#[cfg(test)]
use thread_cuts::{ROW_ALIGN, row_ranges};
use thread_cuts::{gemm_columns_match_full, thread_ranges};

#[cfg(test)]
mod tests;
