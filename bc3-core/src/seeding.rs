//! Every random stream of a run, derived from `(run seed, purpose, index)` through one mixing
//! function, so that no two streams of one run, and no two runs' streams, overlap.
//!
//! The seeds before this module were the run seed plus a counter (`seed + episode`) or XOR-ed
//! with a constant: run seed 1's i-th training reset then started from run seed 0's (i+1)-th
//! state, and five "independent" seeds shared most of their evaluation start states. Here each
//! stream's seed is a hash of all three parts (SplitMix64's finaliser, applied word by word like
//! NumPy's `SeedSequence` absorbs its entropy words), so neighbouring run seeds, purposes and
//! indices give unrelated streams.
//!
//! ```
//! use bc3_core::seeding::{Stream, derive, rng};
//! // Episode 3's training reset of run seed 0 and episode 2's of run seed 1 differ:
//! assert_ne!(derive(0, Stream::TrainReset, 3), derive(1, Stream::TrainReset, 2));
//! // A stream is a ChaCha8 generator seeded with the derived value.
//! let _member_0_init = rng(0, Stream::CriticInit, 0);
//! ```

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a stream is for; its discriminant is part of the hash, so purposes never share a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum Stream {
    /// Critic member `index`'s initial weights.
    CriticInit = 1,
    /// The actor's initial weights (`index` 0).
    ActorInit = 2,
    /// Replay mini-batch indices (`index` 0).
    ReplaySampling = 3,
    /// Policy noise: exploration, reparameterisation, target smoothing (`index` 0).
    PolicyNoise = 4,
    /// Random choices inside aggregation rules, e.g. REDQ's subsets (`index` 0: training,
    /// 1: value estimates for the bias experiment).
    Aggregate = 5,
    /// Uniform warm-up actions (`index` 0).
    Warmup = 6,
    /// The reset of training episode `index` (0-based).
    TrainReset = 7,
    /// The reset of evaluation episode `index`: the same at every evaluation of a run, so a
    /// learning curve compares like with like.
    EvalEpisode = 8,
    /// The reset of the recorded (video) episode (`index` 0).
    Video = 9,
    /// The bias measurement at env step `index`: its pair sample and rollout noise.
    Bias = 10,
    /// Rollout `index` of one bias measurement (seeded from that measurement's seed).
    BiasRollout = 11,
    /// The pair sample of one bias measurement (seeded from that measurement's seed).
    BiasPairs = 12,
    /// A tabular experiment's seed (`bc3_agents::theory`): `index` 0 its initial tables, 1 its
    /// env, behaviour and replay draws.
    Theory = 13,
}

/// SplitMix64's output function: a bijection of u64 with full avalanche.
pub const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Absorbs `word` into the hash state `h` (each word goes through the mixer before and after,
/// so that structured inputs such as consecutive integers never line up).
const fn absorb(h: u64, word: u64) -> u64 {
    mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15) ^ mix64(word.wrapping_add(0x632b_e59b_d9b4_e019)))
}

/// The seed of stream `(seed, purpose, index)`.
pub const fn derive(seed: u64, purpose: Stream, index: u64) -> u64 {
    absorb(absorb(absorb(0x6a09_e667_f3bc_c908, seed), purpose as u64), index)
}

/// Stream `(seed, purpose, index)` as a ChaCha8 generator.
pub fn rng(seed: u64, purpose: Stream, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(seed, purpose, index))
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use super::*;

    const ALL: [Stream; 13] = [
        Stream::CriticInit,
        Stream::ActorInit,
        Stream::ReplaySampling,
        Stream::PolicyNoise,
        Stream::Aggregate,
        Stream::Warmup,
        Stream::TrainReset,
        Stream::EvalEpisode,
        Stream::Video,
        Stream::Bias,
        Stream::BiasRollout,
        Stream::BiasPairs,
        Stream::Theory,
    ];

    #[test]
    fn no_two_streams_share_a_seed() {
        // 10 run seeds x 13 purposes x 10_000 indices: 1.3M derived seeds, all distinct.
        let mut seen = HashSet::new();
        for seed in 0..10 {
            for purpose in ALL {
                for index in 0..10_000 {
                    assert!(
                        seen.insert(derive(seed, purpose, index)),
                        "collision at ({seed}, {purpose:?}, {index})"
                    );
                }
            }
        }
    }

    #[test]
    fn a_one_bit_change_flips_about_half_the_bits() {
        // Avalanche: flipping any bit of the seed or the index flips ~32 of 64 output bits.
        let mut flipped = 0u64;
        let mut trials = 0u64;
        for seed in 0..64u64 {
            for bit in 0..64 {
                let a = derive(seed, Stream::TrainReset, 7);
                flipped += u64::from((a ^ derive(seed ^ (1 << bit), Stream::TrainReset, 7)).count_ones());
                flipped += u64::from((a ^ derive(seed, Stream::TrainReset, 7 ^ (1 << bit))).count_ones());
                trials += 2;
            }
        }
        let mean = flipped as f64 / trials as f64;
        assert!((31.0..33.0).contains(&mean), "mean flipped bits {mean}");
    }

    #[test]
    fn shifted_seeds_do_not_reuse_streams() {
        // What `seed + episode` did: (s, i + 1) and (s + 1, i) were the same reset.
        for s in 0..5 {
            for i in 0..1000 {
                assert_ne!(
                    derive(s, Stream::TrainReset, i + 1),
                    derive(s + 1, Stream::TrainReset, i)
                );
            }
        }
    }
}
