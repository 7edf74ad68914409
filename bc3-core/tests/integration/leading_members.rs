//! `CriticEnsemble::leading(m)`, the members an actor rule reads alone (TD3's Q_1), gives the
//! same bits as those members inside the whole ensemble: the critics' values on the actor's
//! batch and the action's gradient through them, on every paper task's shapes, at 1-4 threads,
//! on both kernels. And it never tracks the critics' weights: the actor step must not compute
//! their gradients.

use bc3_core::burn::module::Module;
use bc3_core::burn::tensor::{Distribution, Tensor};
use bc3_core::{AggregateRule, CriticEnsembleConfig};

use crate::thread_invariance::{TASKS, mkl_loaded_or_skip, on_pool};

const BATCH: usize = 256;

fn bits<const D: usize>(t: Tensor<D>) -> Vec<u32> {
    t.into_data().iter::<f32>().map(f32::to_bits).collect()
}

fn check(gemm: bool) {
    let kernel = if gemm { "gemm crate" } else { "MKL" };
    let device = bc3_core::device_by_name("flex").unwrap();
    let mut failures = Vec::new();
    // (K, m): TD3's two critics read by Q_1, and a prefix of a larger ensemble.
    for (k, m) in [(2, 1), (5, 3)] {
        for (task, obs_dim, act_dim) in TASKS {
            let critics = CriticEnsembleConfig::new(k, obs_dim, act_dim)
                .init(
                    &mut <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1),
                    &device,
                )
                .no_grad();
            let obs = Tensor::<2>::random([BATCH, obs_dim], Distribution::Normal(0.0, 1.0), &device);
            let act = Tensor::<2>::random([BATCH, act_dim], Distribution::Uniform(-1.0, 1.0), &device);
            // The actor step's use: the rows the rule reads, summed, back to the action.
            let run = |leading: bool| {
                let act = act.clone().require_grad();
                let q = if leading {
                    critics.leading(m).forward_shared(obs.clone(), act.clone())
                } else {
                    critics.forward_shared(obs.clone(), act.clone()).narrow(0, 0, m)
                };
                let grads = q.clone().sum().backward();
                let weights_tracked = critics
                    .leading(m)
                    .layers
                    .iter()
                    .any(|l| l.weight.val().is_require_grad() || l.bias.val().is_require_grad());
                (bits(q), bits(act.grad(&grads).expect("d act")), weights_tracked)
            };
            for threads in 1..=4 {
                let (whole, part) = on_pool(threads, gemm, || (run(false), run(true)));
                let case = format!("{task} K {k}, members 0..{m}, {threads} threads, {kernel}");
                if part.2 {
                    failures.push(format!("{case}: the leading members' weights are tracked"));
                }
                for (what, (p, w)) in [("q", (&part.0, &whole.0)), ("d act", (&part.1, &whole.1))] {
                    if p != w {
                        let differ = p.iter().zip(w).filter(|(a, b)| a != b).count();
                        failures.push(format!("{case}: {what}: {differ} of {} values differ", w.len()));
                    }
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} cases:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn the_leading_members_alone_give_their_bits_in_the_whole_ensemble_with_the_gemm_crate() {
    check(true);
}

#[test]
fn the_leading_members_alone_give_their_bits_in_the_whole_ensemble_with_mkl() {
    if mkl_loaded_or_skip() {
        check(false);
    }
}

#[test]
fn only_td3s_first_member_rule_reads_fewer_than_all() {
    use bc3_core::Aggregate;
    let first = AggregateRule::First;
    assert_eq!(first.members_read(2), 1);
    assert_eq!(first.members_read(1), 1);
    for rule in ["min", "mean", "max", "redq(2)", "trimmed-mean(1,1)", "mean-std(0.5)"] {
        let rule: AggregateRule = rule.parse().unwrap();
        assert_eq!(rule.members_read(5), 5, "{rule}");
    }
    // A combination reads what either side reads.
    let mix = AggregateRule::Lerp(Box::new(AggregateRule::First), Box::new(AggregateRule::Min), 0.5);
    assert_eq!(mix.members_read(4), 4);
    let both_first = AggregateRule::Lerp(Box::new(AggregateRule::First), Box::new(AggregateRule::First), 0.5);
    assert_eq!(both_first.members_read(4), 1);
}
