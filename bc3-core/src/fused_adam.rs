//! Adam as ONE pass over each parameter tensor: parameter, gradient and both moments are read
//! and written in place, instead of burn's ten element-wise ops with a fresh tensor each.
//!
//! Profiles of a SAC Hopper `train` put burn's Adam at ~25% of the run; this step is the same
//! arithmetic in the same order (so the same bits as `burn::optim::Adam`, which the tests
//! check), with the state in burn's own [`AdamState`], so checkpoints store and restore the
//! optimiser exactly as before. One difference: the pass runs with subnormals flushed to zero
//! ([`crate::subnormal`]), so a moment that would be subnormal (< 1.18e-38) is 0; decaying
//! moments of dead units otherwise made this pass a third of a SAC run. Tensors that are not
//! Flex `f32` (ndarray, GPU backends) run burn's Adam itself. Large tensors are split across
//! the current rayon pool's threads: element-wise, so the result does not depend on the thread
//! count.

use burn::optim::{Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer};
use burn::tensor::{Device, Tensor};
use rayon::prelude::*;

use crate::flex_storage::FlexF32;
use crate::subnormal::with_subnormals_flushed;

#[cfg(test)]
thread_local! {
    /// Tensor steps this thread took on the fused path (tests prove the module-level optimiser
    /// reaches it, rather than falling back to burn's Adam unnoticed: the bits are the same).
    static FUSED_STEPS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Elements below which a tensor is updated on the calling thread (splitting costs more).
const PARALLEL_MIN: usize = 1 << 15;

/// Adam (no weight decay, no AMSGrad) with a fused in-place step on Flex.
#[derive(Clone)]
pub struct FusedAdam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    /// burn's Adam with the same constants, for tensors the fused path does not cover.
    fallback: Adam,
}

impl FusedAdam {
    /// Adam with betas (0.9, 0.999) and the given epsilon (torch's default is 1e-8).
    pub fn new(epsilon: f32) -> Self {
        let (beta_1, beta_2) = (0.9, 0.999);
        Self {
            beta_1,
            beta_2,
            epsilon,
            fallback: AdamConfig::new()
                .with_beta_1(beta_1)
                .with_beta_2(beta_2)
                .with_epsilon(epsilon)
                .build(),
        }
    }

    /// The optimiser for a whole module.
    pub fn init(self) -> ModuleOptimizer {
        ModuleOptimizer::from(self)
    }
}

/// The per-step constants, computed as burn's Adam computes them (all in f32).
#[derive(Clone, Copy)]
struct StepConstants {
    beta_1: f32,
    beta_2: f32,
    one_minus_beta_1: f32,
    one_minus_beta_2: f32,
    /// `sqrt(1 - beta_2^t) / (1 - beta_1^t)`.
    combined: f32,
    /// `epsilon * sqrt(1 - beta_2^t)`.
    epsilon: f32,
    lr: f32,
}

/// `m, v <- moments; p <- p - lr * (m * c) / (sqrt(v) + eps')` over one chunk, element by
/// element; `first` is the step without previous moments (burn skips the `beta * 0` terms).
/// Runs with subnormals flushed on the calling thread (each rayon worker sets its own mode).
fn adam_chunk(k: StepConstants, first: bool, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    with_subnormals_flushed(|| adam_elements(k, first, p, g, m, v));
}

/// [`adam_chunk`]'s arithmetic, element by element.
#[inline(always)]
fn adam_elements(k: StepConstants, first: bool, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((p, g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let g = *g;
        if first {
            *m = g * k.one_minus_beta_1;
            *v = (g * g) * k.one_minus_beta_2;
        } else {
            *m = *m * k.beta_1 + g * k.one_minus_beta_1;
            *v = *v * k.beta_2 + (g * g) * k.one_minus_beta_2;
        }
        let update = (*m * k.combined) / (v.sqrt() + k.epsilon);
        *p -= update * k.lr;
    }
}

impl FusedAdam {
    /// The fused step on Flex tensors; `Err` hands the inputs back for burn's path.
    // The error hands the inputs back by value; boxing them would allocate per step.
    #[allow(clippy::type_complexity, clippy::result_large_err)]
    fn fused<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<AdamState<D>>,
    ) -> Result<(Tensor<D>, AdamState<D>), (Tensor<D>, Tensor<D>, Option<AdamState<D>>)> {
        if state.as_ref().is_some_and(|s| s.momentum.max_moment_2.is_some()) || tensor.shape() != grad.shape() {
            return Err((tensor, grad, state));
        }
        let (device, shape) = (tensor.device(), tensor.shape());
        let mut param = match FlexF32::new(tensor) {
            Ok(p) => p,
            Err(tensor) => return Err((tensor, grad, state)),
        };
        let grad = match FlexF32::new(grad) {
            Ok(g) => g,
            Err(grad) => return Err((param.into_tensor(), grad, state)),
        };
        let (time, first, mut m, mut v) = match state {
            Some(s) => {
                let AdaptiveMomentumState {
                    time,
                    moment_1,
                    moment_2,
                    ..
                } = s.momentum;
                match (FlexF32::new(moment_1), FlexF32::new(moment_2)) {
                    (Ok(m), Ok(v)) => (time + 1, false, m, v),
                    (m, v) => {
                        let back = |t: Result<FlexF32, Tensor<D>>| t.map_or_else(|t| t, FlexF32::into_tensor);
                        let state = AdamState::new(AdaptiveMomentumState::new(time, back(m), back(v)));
                        return Err((param.into_tensor(), grad.into_tensor(), Some(state)));
                    }
                }
            }
            None => {
                // Fresh moment buffers (overwritten, not read, on the first step).
                let zeros = || FlexF32::new(Tensor::<D>::zeros(shape.clone(), &device)).ok();
                match (zeros(), zeros()) {
                    (Some(m), Some(v)) => (1, true, m, v),
                    _ => return Err((param.into_tensor(), grad.into_tensor(), None)),
                }
            }
        };
        let t = time as i32;
        let bias_correction_2 = (1.0 - self.beta_2.powi(t)).sqrt();
        let k = StepConstants {
            beta_1: self.beta_1,
            beta_2: self.beta_2,
            one_minus_beta_1: 1.0 - self.beta_1,
            one_minus_beta_2: 1.0 - self.beta_2,
            combined: bias_correction_2 / (1.0 - self.beta_1.powi(t)),
            epsilon: self.epsilon * bias_correction_2,
            lr: lr as f32,
        };
        let (p, g, ms, vs) = (
            param.as_mut_slice(),
            grad.as_slice(),
            m.as_mut_slice(),
            v.as_mut_slice(),
        );
        let threads = rayon::current_num_threads();
        if threads > 1 && p.len() >= PARALLEL_MIN {
            let chunk = p.len().div_ceil(threads);
            p.par_chunks_mut(chunk)
                .zip(g.par_chunks(chunk))
                .zip(ms.par_chunks_mut(chunk))
                .zip(vs.par_chunks_mut(chunk))
                .for_each(|(((p, g), m), v)| adam_chunk(k, first, p, g, m, v));
        } else {
            adam_chunk(k, first, p, g, ms, vs);
        }
        let state = AdamState::new(AdaptiveMomentumState::new(time, m.into_tensor(), v.into_tensor()));
        #[cfg(test)]
        FUSED_STEPS.with(|c| c.set(c.get() + 1));
        Ok((param.into_tensor(), state))
    }
}

impl Optimizer for FusedAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        match self.fused(lr, tensor, grad, state) {
            Ok((tensor, state)) => (tensor, Some(state)),
            Err((tensor, grad, state)) => self.fallback.step(lr, tensor, grad, state),
        }
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <Adam as Optimizer>::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device_by_name;
    use burn::module::{Module, Param};
    use burn::optim::GradientsParams;
    use burn::tensor::TensorData;

    #[derive(Module, Debug)]
    struct Two {
        big: Param<Tensor<2>>,
        small: Param<Tensor<1>>,
    }

    fn bits(m: &Two) -> Vec<u32> {
        let mut out: Vec<u32> = m.big.val().into_data().iter::<f32>().map(f32::to_bits).collect();
        out.extend(m.small.val().into_data().iter::<f32>().map(f32::to_bits));
        out
    }

    /// Runs `steps` Adam steps of a quadratic-ish loss with changing curvature.
    fn run(mut opt: ModuleOptimizer, device: &burn::tensor::Device, steps: usize, reload: bool) -> Two {
        // Big enough for the threaded path (>= PARALLEL_MIN elements); values of both signs.
        let (rows, cols) = (256, 160);
        let values: Vec<f32> = (0..rows * cols)
            .map(|i| ((i * 7919) % 1000) as f32 / 250.0 - 2.0)
            .collect();
        let mut model = Two {
            big: Param::from_tensor(Tensor::from_data(TensorData::new(values, [rows, cols]), device)),
            small: Param::from_tensor(Tensor::from_data(TensorData::new(vec![0.5f32, -2.0, 3.0], [3]), device)),
        };
        // A copy sharing the buffers (as `valid()` does for acting): must not change.
        let shared = model.valid();
        let before = bits(&shared);
        for s in 0..steps {
            let scale = 1.0 + s as f32;
            let loss = (model.big.val().powi_scalar(2) * scale).sum() + (model.small.val().exp() * scale).sum();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = opt.step(1e-2, model, grads);
            if reload {
                let bytes = opt.into_bytes().expect("record");
                opt = FusedAdam::new(1e-8).init().from_bytes(bytes).expect("load");
            }
        }
        assert_eq!(
            bits(&shared),
            before,
            "a tensor sharing the parameter's buffer was written"
        );
        model
    }

    #[test]
    fn same_bits_as_burns_adam_on_one_and_several_threads() {
        let device = device_by_name("flex").unwrap();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let ours = run(FusedAdam::new(1e-8).init(), &device, 5, false);
                let theirs = run(AdamConfig::new().with_epsilon(1e-8).init(), &device, 5, false);
                assert_eq!(bits(&ours), bits(&theirs), "{threads} threads");
                // A checkpoint round trip of the optimiser state between steps changes nothing.
                let reloaded = run(FusedAdam::new(1e-8).init(), &device, 5, true);
                assert_eq!(bits(&reloaded), bits(&theirs), "{threads} threads, reloaded");
            });
        }
    }

    #[test]
    fn flex_tensors_take_the_fused_path_and_others_do_not() {
        let adam = FusedAdam::new(1e-8);
        let make = |name: &str| {
            let device = device_by_name(name).unwrap().inner();
            let t = || Tensor::<1>::from_data(TensorData::new(vec![1.0f32, -2.0], [2]), &device);
            (t(), t())
        };
        let (p, g) = make("flex");
        let (p, state) = adam.fused(1e-3, p, g, None).ok().expect("fused on Flex");
        let (_, g) = make("flex");
        assert!(adam.fused(1e-3, p, g, Some(state)).is_ok(), "second step fused too");
        #[cfg(feature = "ndarray")]
        {
            let (p, g) = make("ndarray");
            assert!(adam.fused(1e-3, p, g, None).is_err(), "ndarray goes to burn's Adam");
        }
    }

    #[test]
    fn module_level_steps_take_the_fused_path() {
        // Through `ModuleOptimizer` on an autodiff Flex module, as the critics and actors step:
        // each of the 2 parameter tensors fused at each of 4 steps. A silent fallback to burn's
        // Adam (same bits, ~25% of a SAC run slower) gives 0 here.
        let device = device_by_name("flex").unwrap();
        let before = FUSED_STEPS.with(|c| c.get());
        run(FusedAdam::new(1e-8).init(), &device, 4, false);
        assert_eq!(FUSED_STEPS.with(|c| c.get()) - before, 8);
        // burn's Adam never counts.
        let before = FUSED_STEPS.with(|c| c.get());
        run(AdamConfig::new().with_epsilon(1e-8).init(), &device, 2, false);
        assert_eq!(FUSED_STEPS.with(|c| c.get()), before);
    }

    #[cfg(feature = "ndarray")]
    #[test]
    fn other_backends_run_burns_adam() {
        let device = device_by_name("ndarray").unwrap();
        let ours = run(FusedAdam::new(1e-8).init(), &device, 3, false);
        let theirs = run(AdamConfig::new().with_epsilon(1e-8).init(), &device, 3, false);
        assert_eq!(bits(&ours), bits(&theirs));
    }

    /// A dead unit's moment decays into the subnormal range; the pass stores 0 there, and the
    /// parameter keeps its bits (the step is far below one ulp). Fails if the flush is removed:
    /// IEEE gives `0.9 * MIN_POSITIVE`, a subnormal.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn moments_that_would_be_subnormal_are_zero_and_the_parameter_keeps_its_bits() {
        let k = StepConstants {
            beta_1: 0.9,
            beta_2: 0.999,
            one_minus_beta_1: 0.1,
            one_minus_beta_2: 0.001,
            combined: 1.0,
            epsilon: 1e-8,
            lr: 3e-4,
        };
        let tiny = f32::MIN_POSITIVE;
        // Elements: a decaying first moment (zero gradient), a gradient whose square
        // underflows, and an ordinary element beside them.
        let mut p = [0.25f32, -0.5, 0.75];
        let g = [0.0f32, 1e-20, 0.01];
        let mut m = [tiny, 0.0, 0.02];
        let mut v = [1e-6f32, 0.0, 4e-4];
        let (p0, m0, v0) = (p, m, v);
        adam_chunk(k, false, &mut p, &g, &mut m, &mut v);
        assert_eq!(
            m[0].to_bits(),
            0,
            "0.9 * MIN_POSITIVE is subnormal: flushed to 0, got {:e}",
            m[0]
        );
        assert_eq!(v[1].to_bits(), 0, "(1e-20)^2 * 0.001 underflows: 0, got {:e}", v[1]);
        assert_eq!(p[0].to_bits(), p0[0].to_bits());
        assert_eq!(p[1].to_bits(), p0[1].to_bits());
        // The ordinary element: exactly the IEEE arithmetic.
        let m2 = m0[2] * k.beta_1 + g[2] * k.one_minus_beta_1;
        let v2 = v0[2] * k.beta_2 + (g[2] * g[2]) * k.one_minus_beta_2;
        let p2 = p0[2] - (m2 * k.combined) / (v2.sqrt() + k.epsilon) * k.lr;
        assert_eq!(
            (m[2].to_bits(), v[2].to_bits(), p[2].to_bits()),
            (m2.to_bits(), v2.to_bits(), p2.to_bits())
        );
    }
}
