//! Moving a module's weights out for an optimiser step.
//!
//! burn's optimisers (and [`crate::FusedAdam`]) update a tensor in place only when they hold
//! the only handle to its buffer; [`TakeWeights::take`] hands them that handle, leaving the
//! module empty until the stepped result is assigned back.

/// A module whose weights can be moved out for an in-place optimiser step.
pub trait TakeWeights: Sized {
    /// Moves the weights out, leaving `self` empty until it is assigned again.
    fn take(&mut self) -> Self;
}
