//! Tests of the tabular learners: convergence, the per-seed context, the BC3 target, bad input.

use super::*;

fn device() -> Device {
    Device::flex()
}

fn seeds(n: u64) -> Vec<u64> {
    (0..n).collect()
}

#[test]
fn q_learning_converges_on_a_deterministic_mdp() {
    // A two-state loop with an exit, gamma 0.5 (the initial error decays like
    // exp(-(1 - gamma) sum of steps), so a small gamma converges within the test's steps).
    let mdp = FiniteMdp::deterministic(
        "loop",
        &[vec![Some(1), None], vec![Some(0), Some(1)]],
        &[vec![0.5, 1.0], vec![0.0, 0.2]],
        0.5,
    );
    let world = [World::new(mdp)];
    let protocol = Protocol {
        name: "convergence".into(),
        init: Init::Far { range: 5.0 },
        step_size: StepSize::Polynomial { exponent: 0.8 },
        epsilon: 1.0,
        steps: 4000,
        snapshots: 4,
    };
    let curves = run(&world, &Estimator::ddpg(), &protocol, &seeds(8), 3, &device()).expect("runs");
    let start = curves.metric(0, |s| s.max_error);
    let end = curves.metric(4, |s| s.max_error);
    assert!(start.iter().all(|&e| e > 0.5), "{start:?}");
    assert!(
        end.iter().all(|&e| e < 1e-3),
        "Q-learning converges without noise: {end:?}"
    );
}

/// The bias protocol's tables and steps (Q* + N(0, 0.1^2), constant step 0.1) at a test's size.
fn bias_protocol(epsilon: f64, steps: usize, snapshots: usize) -> Protocol {
    Protocol {
        name: "bias".into(),
        init: Init::NearOptimal { std: 0.1 },
        step_size: StepSize::Constant(0.1),
        epsilon,
        steps,
        snapshots,
    }
}

/// Seed i's own random 5-state, 3-action MDP (MDP seed `100 + i`).
fn own_worlds(n: u64) -> Vec<World> {
    (0..n)
        .map(|i| World::new(FiniteMdp::random(5, 3, 2, 1.0, 0.9, 20, 100 + i)))
        .collect()
}

#[test]
fn results_do_not_depend_on_the_chunk_size() {
    let worlds = own_worlds(9);
    let protocol = bias_protocol(0.2, 200, 2);
    for est in [
        Estimator::bc3(3),
        // A randomised rule draws from its seed's own context.
        Estimator::new("redq", 3, Draws::Own, AggregateRule::SubsetMin { m: 2 }),
    ] {
        let runs: Vec<Curves> = [1, 7, 125]
            .into_iter()
            .map(|chunk| run(&worlds, &est, &protocol, &seeds(9), chunk, &device()).expect("runs"))
            .collect();
        assert_eq!(runs[0], runs[1], "{}: chunk 1 against 7", est.name);
        assert_eq!(runs[0], runs[2], "{}: chunk 1 against 125", est.name);
    }
}

#[test]
fn each_seed_learns_on_its_own_mdp() {
    let worlds = own_worlds(3);
    assert_ne!(worlds[0].q_star, worlds[1].q_star, "different MDPs");
    let protocol = bias_protocol(0.2, 100, 1);
    let est = Estimator::bc3(2);
    let all = run(&worlds, &est, &protocol, &[5, 6, 7], 3, &device()).expect("runs");
    for (i, world) in worlds.iter().enumerate() {
        let alone = run(
            std::slice::from_ref(world),
            &est,
            &protocol,
            &[5 + i as u64],
            1,
            &device(),
        )
        .expect("runs");
        assert_eq!(all.snapshots[1][i], alone.snapshots[1][0], "seed {i} on its own MDP");
    }
    let shared = run(&worlds[..1], &est, &protocol, &[5, 6, 7], 3, &device()).expect("runs");
    assert_eq!(shared.snapshots[1][0], all.snapshots[1][0]);
    assert_ne!(
        shared.snapshots[1][1], all.snapshots[1][1],
        "seed 6 learns on MDP 1, not 0"
    );
    let e = run(&worlds[..2], &est, &protocol, &[5, 6, 7], 3, &device()).unwrap_err();
    assert!(e.to_string().contains("2 MDPs for 3 seeds"), "{e}");
    let other = [
        World::new(FiniteMdp::random(6, 3, 2, 1.0, 0.9, 20, 0)),
        worlds[1].clone(),
    ];
    let e = run(&other, &est, &protocol, &[5, 6], 2, &device()).unwrap_err();
    assert!(
        e.to_string()
            .contains("5 states x 3 actions, where the first MDP has 6 x 3"),
        "{e}"
    );
}

#[test]
fn shared_draws_collapse_the_members_and_own_draws_do_not() {
    let world = [World::new(FiniteMdp::random(5, 2, 2, 1.0, 0.9, 20, 2))];
    let protocol = bias_protocol(1.0, 1500, 1);
    let shared = run(
        &world,
        &Estimator::bc3_random_init(5),
        &protocol,
        &seeds(4),
        4,
        &device(),
    )
    .expect("runs");
    let own = run(&world, &Estimator::bc3(5), &protocol, &seeds(4), 4, &device()).expect("runs");
    let start = bc3_core::stats::mean(&shared.metric(0, |s| s.member_std));
    let shared_end = bc3_core::stats::mean(&shared.metric(1, |s| s.member_std));
    let own_end = bc3_core::stats::mean(&own.metric(1, |s| s.member_std));
    assert!((start - 0.1).abs() < 0.03, "the initial noise's std: {start}");
    // Every shared update shrinks a pair's member differences by (1 - alpha).
    assert!(shared_end < 1e-3 * start, "{shared_end}");
    assert!(own_end > 0.1 * start, "own draws keep the members apart: {own_end}");
}

/// State 0 (one action) leads to state 1, whose three actions terminate. Member tables at
/// state 1 set by hand to `[10, 6, 0]`, `[0, 6, 10]` and `[8, 7, 0]`: the members' own
/// argmaxes are actions 0, 2 and 0, the mean `[6, 6.33, 3.33]`'s argmax is action 1, and the
/// mean of the members' maxima is 9.33. One stored transition `(0, 0, r = 1, 1)`, one update
/// at step size 1: every member's new (0, 0) entry, the target itself.
fn one_update(rule: AggregateRule) -> Vec<f64> {
    let mdp = FiniteMdp::deterministic(
        "fork",
        &[vec![Some(1)], vec![None, None, None]],
        &[vec![0.0], vec![0.0, 0.0, 0.0]],
        1.0,
    );
    let world = World::new(mdp);
    let est = Estimator::new("rule", 3, Draws::Own, rule);
    let protocol = Protocol {
        name: "t".into(),
        init: Init::NearOptimal { std: 1e-9 },
        step_size: StepSize::Constant(1.0),
        epsilon: 1.0,
        steps: 1,
        snapshots: 1,
    };
    let mut chunk = Chunk::new(&est, &protocol, &[(0, &world)]);
    for (j, values) in [[10.0, 6.0, 0.0], [0.0, 6.0, 10.0], [8.0, 7.0, 0.0]]
        .into_iter()
        .enumerate()
    {
        chunk.tables[j * 6 + 3..j * 6 + 6].copy_from_slice(&values);
    }
    chunk.buffers[0].push(Stored {
        reward: 1.0,
        state: 0,
        action: 0,
        next: 1,
    });
    chunk.update(&device());
    (0..3).map(|j| chunk.tables[j * 6]).collect()
}

#[test]
fn the_bc3_target_is_the_mean_at_the_means_argmax() {
    // r + gamma * rule(Q_1..3(s', a*)) with a* the rule's own argmax: the mean at action 1
    // (not the mean of the members' maxima, 1 + 9.33, nor any member's own argmax), the min
    // [0, 6, 0] at action 1, the max [10, 7, 10] at action 0 (ties to the lowest).
    for (rule, want) in [
        (AggregateRule::Mean, 1.0 + 19.0 / 3.0),
        (AggregateRule::Min, 7.0),
        (AggregateRule::Max, 11.0),
    ] {
        for (j, v) in one_update(rule.clone()).into_iter().enumerate() {
            assert!((v - want).abs() < 1e-5, "{rule:?}, member {j}: {v} against {want}");
        }
    }
}

#[test]
fn bad_estimators_are_refused() {
    let world = [World::new(FiniteMdp::maximisation_bias(4))];
    let protocol = Protocol {
        name: "t".into(),
        init: Init::NearOptimal { std: 0.1 },
        step_size: StepSize::Constant(0.1),
        epsilon: 0.1,
        steps: 10,
        snapshots: 1,
    };
    let zero = Estimator::new("none", 0, Draws::Own, AggregateRule::Mean);
    assert!(run(&world, &zero, &protocol, &[0], 1, &device()).is_err());
    let redq = Estimator::new("redq", 2, Draws::Own, AggregateRule::SubsetMin { m: 3 });
    let e = run(&world, &redq, &protocol, &[0], 1, &device()).unwrap_err();
    assert!(e.to_string().contains("redq(3)"), "{e}");
}
