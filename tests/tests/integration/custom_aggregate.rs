//! A user's own aggregation rule is a struct implementing `Aggregate`; it is used exactly where
//! a built-in rule is, without touching bc3-core.

use bc3_core::burn::tensor::{Device, Distribution, Tensor};
use bc3_core::{Aggregate, AggregateCtx, AggregateRule, CriticEnsembleConfig};

/// A seeded generator for network initialisation.
fn rng() -> rand_chacha::ChaCha8Rng {
    rand::SeedableRng::seed_from_u64(0)
}

/// Optimistic-pessimistic mix: the second-smallest estimate.
struct SecondLowest;

impl Aggregate for SecondLowest {
    fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
        q.sort(0).narrow(0, 1, 1).squeeze_dim::<1>(0)
    }
    fn name(&self) -> String {
        "second-lowest".into()
    }
}

#[test]
fn a_user_rule_plugs_in_beside_the_built_in_ones() {
    let device = Device::flex();
    let critics = CriticEnsembleConfig::new(5, 3, 1)
        .with_hidden(vec![8])
        .init(&mut rng(), &device);
    let obs = Tensor::<2>::random([16, 3], Distribution::Normal(0.0, 1.0), &device);
    let act = Tensor::<2>::random([16, 1], Distribution::Normal(0.0, 1.0), &device);
    let q = critics.forward_shared(obs, act);
    let rules: Vec<Box<dyn Aggregate>> = vec![
        Box::new(SecondLowest),
        Box::new("min".parse::<AggregateRule>().unwrap()),
    ];
    let mut ctx = AggregateCtx::new(0);
    let values: Vec<Vec<f32>> = rules
        .iter()
        .map(|r| {
            r.aggregate(q.clone(), &mut ctx)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()
        })
        .collect();
    let q = q.into_data().try_to_vec::<f32>().unwrap();
    for n in 0..16 {
        let mut column: Vec<f32> = (0..5).map(|k| q[k * 16 + n]).collect();
        column.sort_by(f32::total_cmp);
        assert_eq!(values[0][n], column[1], "second-lowest of sample {n}");
        assert_eq!(values[1][n], column[0], "min of sample {n}");
    }
    assert_eq!(rules[0].name(), "second-lowest");
}

/// Counts how often the agent consults it, so the test can prove the rule is really used.
struct Counting(std::sync::Arc<std::sync::atomic::AtomicUsize>);

impl Aggregate for Counting {
    fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
        self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        q.mean_dim(0).squeeze_dim::<1>(0)
    }
    fn name(&self) -> String {
        "counting-mean".into()
    }
}

#[test]
fn a_user_rule_replaces_the_target_rule_through_the_agent_builder() {
    use bc3_agents::{AgentBuilder, AgentConfig};
    use bc3_core::{BoxSpace, ReplayBuffer, Transition, device_by_name};

    let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let device = device_by_name("flex").unwrap();
    let space = BoxSpace::new(vec![-1.0], vec![1.0]);
    let config = AgentConfig {
        hidden: vec![16],
        batch_size: 8,
        ..AgentConfig::bc3()
    };
    let mut agent = AgentBuilder::new(config)
        .target_rule(Box::new(Counting(calls.clone())))
        .build(2, &space, 0, &device)
        .unwrap();
    let mut buffer = ReplayBuffer::new(100, 2, 1, false);
    for i in 0..50 {
        let x = f64::from(i) / 50.0;
        buffer.push(Transition {
            obs: &[x, -x],
            action: &[0.5],
            reward: x,
            next_obs: &[x, x],
            terminated: false,
            state: None,
        });
    }
    for _ in 0..3 {
        let m = agent.update(&buffer).resolve();
        assert!(m.critic_loss.is_finite());
    }
    assert_eq!(
        calls.load(std::sync::atomic::Ordering::Relaxed),
        3,
        "the user's rule must form every target"
    );
}
