//! In-place access to a Flex tensor's `f32` storage, for the fused kernels (Adam, Polyak) that
//! replace chains of element-wise burn ops by one pass over memory.
//!
//! A tensor on another device, of another dtype or that is not one contiguous run of its
//! buffer is handed back unchanged, so callers fall back to burn's generic ops.

use burn::backend::flex::FlexTensor;
use burn::backend::{DispatchDevice, Flex};
use burn::tensor::{DType, Tensor};

/// Whether `tensor` lives on the Flex backend (without autodiff: optimiser inputs are inner
/// tensors).
pub(crate) fn is_flex<const D: usize>(tensor: &Tensor<D>) -> bool {
    matches!(tensor.device().inner().as_dispatch(), DispatchDevice::Flex(_))
}

/// A Flex `f32` tensor whose elements are one contiguous slice of its buffer, unwrapped from
/// the dispatch layer; anything else comes back as `Err`.
pub(crate) struct FlexF32 {
    tensor: FlexTensor,
    /// `[start, end)` of the elements in the buffer.
    range: (usize, usize),
}

impl FlexF32 {
    /// Unwraps `tensor` when it is a contiguous Flex f32 tensor without autodiff.
    // The error hands the caller's tensor back by value; boxing it would allocate per call.
    #[allow(clippy::result_large_err)]
    pub(crate) fn new<const D: usize>(tensor: Tensor<D>) -> Result<Self, Tensor<D>> {
        if !is_flex(&tensor) || tensor.dtype() != DType::F32 {
            return Err(tensor);
        }
        // The clone only lends a handle for the attempt (an autodiff tensor does not convert);
        // on success the original is dropped, so the buffer's ownership is what it was.
        let flex = match tensor.clone().try_into_primitive::<Flex>() {
            Ok(flex) => flex,
            Err(_) => return Err(tensor),
        };
        drop(tensor);
        match flex.layout().contiguous_offsets() {
            Some(range) => Ok(Self { tensor: flex, range }),
            None => Err(Tensor::from_primitive::<Flex>(flex)),
        }
    }

    /// The elements, read-only.
    pub(crate) fn as_slice(&self) -> &[f32] {
        &self.tensor.storage::<f32>()[self.range.0..self.range.1]
    }

    /// The elements, writable; a buffer shared with another tensor (e.g. the copy `valid()`
    /// made) is copied first, so no other tensor ever sees the write.
    pub(crate) fn as_mut_slice(&mut self) -> &mut [f32] {
        let (start, end) = self.range;
        &mut self.tensor.storage_mut::<f32>()[start..end]
    }

    /// Wraps the (possibly updated) tensor back into burn's API.
    pub(crate) fn into_tensor<const D: usize>(self) -> Tensor<D> {
        Tensor::from_primitive::<Flex>(self.tensor)
    }
}
