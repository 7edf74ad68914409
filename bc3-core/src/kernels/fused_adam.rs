//! Adam as ONE pass over each parameter tensor: parameter, gradient and both moments are read
//! and written in place, instead of burn's ten element-wise ops with a fresh tensor each.
//!
//! Profiles of a SAC Hopper `train` put burn's Adam at ~25% of the run; this step is the same
//! arithmetic in the same order (so the same bits as `burn::optim::Adam`, which the tests
//! check), with the state in burn's own [`AdamState`], so checkpoints store and restore the
//! optimiser exactly as before. One difference: values that would be subnormal (< 1.18e-38)
//! are taken as zero (see [`adam_chunk`]); decaying moments of dead units otherwise made this
//! pass a third of a SAC run. Tensors that are not
//! Flex `f32` (ndarray, GPU backends) run burn's Adam itself. Large tensors are split across
//! the current rayon pool's threads: element-wise, so the result does not depend on the thread
//! count.

use burn::optim::{Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer};
use burn::tensor::{Device, Tensor};
use rayon::prelude::*;

use crate::kernels::flex_storage::FlexF32;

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
///
/// Subnormal gradients are read as zero and moments that would be stored subnormal are stored
/// as zero ([`flush`]): ordinary selects, where the pass once set x86's flush-to-zero and
/// denormals-are-zero modes in MXCSR around it (undefined behaviour by `_mm_setcsr`'s own
/// documentation, since Rust float code then ran under a mode the compiler assumes is not
/// set). Compiled three times, for AVX-512, AVX2 and the x86-64 baseline, and the widest this
/// CPU has runs: the same IEEE operations in the same order (Rust never contracts `a * b + c`
/// into an FMA), so the same bits on each, which a test checks.
fn adam_chunk(k: StepConstants, first: bool, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F, the only feature the function is compiled for.
            return unsafe { adam_chunk_avx512(k, first, p, g, m, v) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { adam_chunk_avx2(k, first, p, g, m, v) };
        }
    }
    adam_elements(k, first, p, g, m, v)
}

/// [`adam_elements`] compiled for AVX-512 (16 lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn adam_chunk_avx512(k: StepConstants, first: bool, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    adam_elements(k, first, p, g, m, v);
}

/// [`adam_elements`] compiled for AVX2 (8 lanes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn adam_chunk_avx2(k: StepConstants, first: bool, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    adam_elements(k, first, p, g, m, v);
}

/// [`adam_chunk`]'s arithmetic, element by element (inlined into each compiled variant).
#[inline(always)]
fn adam_elements(k: StepConstants, first: bool, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((p, g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let g = flush(*g);
        if first {
            *m = flush(g * k.one_minus_beta_1);
            *v = flush((g * g) * k.one_minus_beta_2);
        } else {
            *m = flush(*m * k.beta_1 + g * k.one_minus_beta_1);
            *v = flush(*v * k.beta_2 + (g * g) * k.one_minus_beta_2);
        }
        let update = (*m * k.combined) / (v.sqrt() + k.epsilon);
        *p -= update * k.lr;
    }
}

/// `x`, or zero with `x`'s sign where `x` is subnormal (|x| < 1.18e-38): integer masks, which
/// vectorise to a compare and two logic operations.
///
/// Why: Adam's moments of a parameter whose gradient has become zero (a dead ReLU unit) decay
/// geometrically (`m <- 0.9 m`) and would spend ~150 steps in the subnormal range before they
/// reach zero; on x86 (Intel's cores above all) each operation on a subnormal takes a microcode
/// assist (~100+ cycles instead of ~4): in a SAC Hopper `train` run on an Intel Xeon this put
/// the Adam pass at a third of the run (docs/bench/subnormal-adam-2026-12-15.md). Stored as
/// zero, a decaying moment costs one slow operation instead of one a step. TensorFlow runs its
/// CPU kernels in flush-to-zero mode; PyTorch offers it (`torch.set_flush_denormal`).
///
/// What it changes against IEEE: only values below 1.18e-38. Against the hardware modes the
/// pass used before (which flushed every intermediate result too): the parameters keep their
/// bits (an Adam step from a moment that small is far under one ulp of any weight not itself
/// below ~1e-26), and a stored moment can differ only by the intermediate products below
/// 1.18e-38 that the hardware dropped and IEEE keeps (so by less than 2.4e-38, and only for
/// moments themselves below ~1e-31); a test measures both against the hardware.
#[inline(always)]
fn flush(x: f32) -> f32 {
    const SIGN: u32 = 1 << 31;
    let bits = x.to_bits();
    let normal = u32::from((bits & !SIGN) >= f32::MIN_POSITIVE.to_bits());
    f32::from_bits(bits & (SIGN | normal.wrapping_neg()))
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

    /// The flush at its edges: the smallest normal and everything above keep their bits, every
    /// subnormal becomes zero of its sign, and zeros, infinities and NaN pass unchanged.
    #[test]
    fn flush_zeroes_exactly_the_subnormals_and_keeps_their_sign() {
        let tiny = f32::MIN_POSITIVE;
        for x in [tiny, -tiny, 1.0, -3.4e38, f32::INFINITY, f32::NEG_INFINITY, 0.0, -0.0] {
            assert_eq!(flush(x).to_bits(), x.to_bits(), "{x:e} is kept");
        }
        assert!(flush(f32::NAN).is_nan());
        let largest_subnormal = f32::from_bits(tiny.to_bits() - 1);
        for (x, zero) in [
            (largest_subnormal, 0.0f32),
            (-largest_subnormal, -0.0),
            (f32::from_bits(1), 0.0),
            (-f32::from_bits(1), -0.0),
            (tiny * 0.5, 0.0),
        ] {
            assert!(x != 0.0 && x.abs() < tiny, "{x:e} is subnormal");
            assert_eq!(flush(x).to_bits(), zero.to_bits(), "{x:e} flushes to {zero:e}");
        }
    }

    /// The hardware modes as an independent reference, in this test only: x86's MXCSR with
    /// flush-to-zero (bit 15) and denormals-are-zero (bit 6) around plain IEEE code. (The
    /// library no longer does this: changing MXCSR around Rust float code is undefined
    /// behaviour by `_mm_setcsr`'s documentation; a test may take the risk a library may not.)
    #[cfg(target_arch = "x86_64")]
    #[inline(never)]
    fn reference_under_mxcsr(k: StepConstants, first: bool, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
        fn mxcsr_swap(value: u32) -> u32 {
            let mut old: u32 = 0;
            // SAFETY: `stmxcsr`/`ldmxcsr` store and load 4 bytes at valid, aligned addresses; the
            // value loaded is the register as read with only bits 6 and 15 changed.
            unsafe {
                std::arch::asm!("stmxcsr [{}]", in(reg) &mut old as *mut u32, options(nostack, preserves_flags));
                std::arch::asm!("ldmxcsr [{}]", in(reg) &value as *const u32, options(nostack, preserves_flags));
            }
            old
        }
        let mut probe: u32 = 0;
        // SAFETY: as above.
        unsafe { std::arch::asm!("stmxcsr [{}]", in(reg) &mut probe as *mut u32, options(nostack, preserves_flags)) };
        let saved = mxcsr_swap(probe | (1 << 15) | (1 << 6));
        for (((p, g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            let g = std::hint::black_box(*g);
            if first {
                *m = g * k.one_minus_beta_1;
                *v = (g * g) * k.one_minus_beta_2;
            } else {
                *m = *m * k.beta_1 + g * k.one_minus_beta_1;
                *v = *v * k.beta_2 + (g * g) * k.one_minus_beta_2;
            }
            let update = (*m * k.combined) / (v.sqrt() + k.epsilon);
            *p = std::hint::black_box(*p - update * k.lr);
            *m = std::hint::black_box(*m);
            *v = std::hint::black_box(*v);
        }
        mxcsr_swap(saved);
    }

    /// Values drawn across the subnormal boundary: zeros, subnormals, the smallest normals,
    /// tiny and ordinary magnitudes, both signs.
    fn boundary_values(rng: &mut rand_chacha::ChaCha8Rng, n: usize) -> Vec<f32> {
        use rand::Rng;
        let tiny = f32::MIN_POSITIVE;
        (0..n)
            .map(|_| {
                let magnitude = match rng.random_range(0..7) {
                    0 => 0.0,
                    1 => f32::from_bits(rng.random_range(1..tiny.to_bits())), // subnormal
                    2 => tiny * rng.random_range(1.0f32..4.0),
                    3 => tiny * rng.random_range(1.0f32..1e7),
                    4 => rng.random_range(1e-20f32..1e-18),
                    5 => rng.random_range(1e-12f32..1e-6),
                    _ => rng.random_range(1e-3f32..2.0),
                };
                if rng.random_bool(0.5) { -magnitude } else { magnitude }
            })
            .collect()
    }

    /// The pass against the hardware's flush-to-zero and denormals-are-zero modes on values
    /// drawn across the subnormal boundary (parameters drawn normal, as weights are), on first
    /// and later steps: the parameters have the hardware's bits exactly, no stored moment is
    /// subnormal, and a stored moment differs from the hardware's only by the intermediate terms
    /// below the smallest normal that the hardware dropped (less than 2.4e-38 in all).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_pass_matches_the_hardware_flush_modes_on_the_parameters_and_stores_no_subnormal() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let n = 20_000;
        let (mut moment_mismatches, mut compared) = (0usize, 0usize);
        for (first, combined, lr) in [(true, 0.316, 3e-4), (false, 0.95, 3e-4), (false, 1.0, 1e-3)] {
            let k = StepConstants {
                beta_1: 0.9,
                beta_2: 0.999,
                one_minus_beta_1: 0.1,
                one_minus_beta_2: 0.001,
                combined,
                epsilon: 1e-8 * 0.5,
                lr,
            };
            let p: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0f32..2.0)).collect();
            let g = boundary_values(&mut rng, n);
            let m = boundary_values(&mut rng, n).into_iter().map(flush).collect::<Vec<_>>();
            let v = boundary_values(&mut rng, n)
                .into_iter()
                .map(|x| flush(x.abs()))
                .collect::<Vec<_>>();
            let (mut p1, mut m1, mut v1) = (p.clone(), m.clone(), v.clone());
            adam_chunk(k, first, &mut p1, &g, &mut m1, &mut v1);
            let (mut p2, mut m2, mut v2) = (p.clone(), m.clone(), v.clone());
            reference_under_mxcsr(k, first, &mut p2, &g, &mut m2, &mut v2);
            for i in 0..n {
                assert_eq!(
                    p1[i].to_bits(),
                    p2[i].to_bits(),
                    "parameter {i}: g {:e} m {:e} v {:e}",
                    g[i],
                    m[i],
                    v[i]
                );
                for (what, ours, hardware) in [("m", m1[i], m2[i]), ("v", v1[i], v2[i])] {
                    assert!(
                        ours == 0.0 || ours.abs() >= f32::MIN_POSITIVE,
                        "{what} {i} stored subnormal: {ours:e}"
                    );
                    compared += 1;
                    if ours.to_bits() != hardware.to_bits() {
                        moment_mismatches += 1;
                        // The hardware dropped intermediate terms below the smallest normal
                        // that IEEE keeps: the two differ by less than two such terms.
                        assert!(
                            f64::from(ours - hardware).abs() < 2.0 * f64::from(f32::MIN_POSITIVE),
                            "{what} {i}: ours {ours:e}, hardware {hardware:e} (g {:e} m {:e} v {:e})",
                            g[i],
                            m[i],
                            v[i]
                        );
                    }
                }
            }
        }
        eprintln!(
            "{moment_mismatches} of {compared} stored moments (drawn at the boundary) differ from the hardware modes, each by less than 2.4e-38"
        );
    }

    /// The AVX-512, AVX2 and baseline builds of the pass give the same bits (where this CPU
    /// runs them), on ordinary and boundary values: the dispatch cannot change a run.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn every_compiled_variant_gives_the_same_bits() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 4099; // not a multiple of any vector width: the tails run too
        let k = StepConstants {
            beta_1: 0.9,
            beta_2: 0.999,
            one_minus_beta_1: 0.1,
            one_minus_beta_2: 0.001,
            combined: 0.8,
            epsilon: 1e-8 * 0.7,
            lr: 3e-4,
        };
        let p = boundary_values(&mut rng, n);
        let g = boundary_values(&mut rng, n);
        let m = boundary_values(&mut rng, n);
        let v: Vec<f32> = boundary_values(&mut rng, n).into_iter().map(f32::abs).collect();
        /// One variant of the pass on (parameters, first moments, second moments).
        type Pass<'a> = &'a dyn Fn(&mut [f32], &mut [f32], &mut [f32]);
        let run = |f: Pass<'_>| {
            let (mut p, mut m, mut v) = (p.clone(), m.clone(), v.clone());
            f(&mut p, &mut m, &mut v);
            [p, m, v].map(|x| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>())
        };
        for first in [true, false] {
            let baseline = run(&|p, m, v| adam_elements(k, first, p, &g, m, v));
            let mut ran = 0;
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2.
                let avx2 = run(&|p, m, v| unsafe { adam_chunk_avx2(k, first, p, &g, m, v) });
                assert_eq!(avx2, baseline, "AVX2 against the baseline (first {first})");
                ran += 1;
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F.
                let avx512 = run(&|p, m, v| unsafe { adam_chunk_avx512(k, first, p, &g, m, v) });
                assert_eq!(avx512, baseline, "AVX-512 against the baseline (first {first})");
                ran += 1;
            }
            eprintln!("first {first}: {ran} wide variants compared with the baseline");
        }
    }
}
