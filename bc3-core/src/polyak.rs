//! Target-network updates for any burn module: soft (Polyak, `tau`; a hard copy is `valid()`). On Flex
//! the soft update blends each target tensor in place (one pass, no temporaries).

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::kernels::flex_storage::FlexF32;

/// Elements below which a tensor is blended on the calling thread.
const PARALLEL_MIN: usize = 1 << 15;

/// Collects a module's float parameters, flattened and without autodiff, in visit order.
struct Collect(Vec<Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val().without_autodiff();
        let n = t.shape().num_elements();
        self.0.push(t.reshape([n]));
    }
}

/// Blends each target parameter with the source parameter at the same position.
struct Blend {
    source: std::vec::IntoIter<Tensor<1>>,
    tau: f64,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let src = self.source.next().expect("target and source have the same parameters");
        let tau = self.tau;
        param.map(|t| {
            let src: Tensor<D> = src.reshape(t.shape());
            match (FlexF32::new(t), FlexF32::new(src)) {
                (Ok(mut t), Ok(src)) => {
                    // In place, in burn's arithmetic (scalars rounded to f32, then mul, mul, add).
                    let (keep, take) = ((1.0 - tau) as f32, tau as f32);
                    let blend = |t: &mut [f32], s: &[f32]| {
                        for (t, s) in t.iter_mut().zip(s) {
                            *t = *t * keep + *s * take;
                        }
                    };
                    let (dst, s) = (t.as_mut_slice(), src.as_slice());
                    let threads = rayon::current_num_threads();
                    if threads > 1 && dst.len() >= PARALLEL_MIN {
                        let chunk = dst.len().div_ceil(threads);
                        dst.par_chunks_mut(chunk)
                            .zip(s.par_chunks(chunk))
                            .for_each(|(t, s)| blend(t, s));
                    } else {
                        blend(dst, s);
                    }
                    t.into_tensor()
                }
                (t, src) => {
                    let back = |x: Result<FlexF32, Tensor<D>>| x.map_or_else(|x| x, FlexF32::into_tensor);
                    back(t) * (1.0 - tau) + back(src) * tau
                }
            }
        })
    }
}

/// `target <- (1 - tau) * target + tau * source`, parameter by parameter. Both modules must
/// have the same structure (the target is a copy of the source, e.g. `source.valid()`). The
/// result carries no autodiff graph from `source`.
pub fn soft_update<M: Module>(target: M, source: &M, tau: f64) -> M {
    let mut collect = Collect(Vec::new());
    source.visit(&mut collect);
    let count = collect.0.len();
    let mut blend = Blend {
        source: collect.0.into_iter(),
        tau,
    };
    let out = target.map(&mut blend);
    assert_eq!(
        blend.source.len(),
        0,
        "source has more parameters than the target ({count})"
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CriticEnsembleConfig, cpu_devices};

    /// A seeded generator for network initialisation.
    fn rng() -> rand_chacha::ChaCha8Rng {
        rand::SeedableRng::seed_from_u64(0)
    }

    fn flat(m: &crate::CriticEnsemble) -> Vec<f32> {
        let mut c = Collect(Vec::new());
        m.visit(&mut c);
        c.0.into_iter()
            .flat_map(|t| t.into_data().try_to_vec::<f32>().unwrap())
            .collect()
    }

    #[test]
    fn soft_update_blends_every_parameter() {
        for (_, device) in cpu_devices() {
            let source = CriticEnsembleConfig::new(2, 3, 1)
                .with_hidden(vec![4])
                .init(&mut rng(), &device);
            // A target initialised from another seed: were source and target equal, a swapped
            // tau / (1 - tau) would give the same numbers and pass unnoticed.
            let other = CriticEnsembleConfig::new(2, 3, 1)
                .with_hidden(vec![4])
                .init(
                    &mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1),
                    &device,
                )
                .valid();
            let (s, t) = (flat(&source), flat(&other));
            let differ = s.iter().zip(&t).filter(|(s, t)| s != t).count();
            assert!(
                differ > s.len() / 2,
                "source and target must differ ({differ} of {})",
                s.len()
            );
            let updated = flat(&soft_update(other, &source, 0.25));
            assert_eq!(updated.len(), s.len());
            for ((u, s), t) in updated.iter().zip(&s).zip(&t) {
                // Exactly burn's arithmetic: f32 scalars, mul, mul, add.
                assert_eq!(u.to_bits(), (t * 0.75f32 + s * 0.25f32).to_bits());
            }
            // A target that still shares its buffers with another module (`valid()` copies
            // share) is blended without touching that module.
            let shared = source.valid();
            let other = CriticEnsembleConfig::new(2, 3, 1).with_hidden(vec![4]).init(
                &mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(9),
                &device,
            );
            let _ = soft_update(shared, &other, 0.5);
            assert_eq!(flat(&source), s, "the module sharing the target's buffers changed");
        }
    }
}
