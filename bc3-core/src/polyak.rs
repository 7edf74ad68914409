//! Target-network updates for any burn module: soft (Polyak, `tau`) and hard (copy).

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;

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
            t * (1.0 - tau) + src * tau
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

/// `target <- source`, as a copy without autodiff (what `valid()` gives).
pub fn hard_update<M: Module>(source: &M) -> M {
    source.valid()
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
            let other = CriticEnsembleConfig::new(2, 3, 1)
                .with_hidden(vec![4])
                .init(&mut rng(), &device)
                .valid();
            let (s, t) = (flat(&source), flat(&other));
            let updated = flat(&soft_update(other, &source, 0.25));
            assert_eq!(updated.len(), s.len());
            for ((u, s), t) in updated.iter().zip(&s).zip(&t) {
                assert!((u - (0.75 * t + 0.25 * s)).abs() < 1e-6);
            }
            assert_eq!(flat(&hard_update(&source)), s);
        }
    }
}
