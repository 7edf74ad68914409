//! A binary with aggregation rules of its own: the whole `bc3-bench` command line, where configs,
//! `--set`, sweeps and SLURM scripts may also name `median` and `quantile(P)`:
//!
//! ```sh
//! cargo run --release -p bc3-bench --example user_rule -- train configs/quick/bc3-pendulum.toml \
//!     --set agent.target_rule=median
//! cargo run --release -p bc3-bench --example user_rule -- sweep my-sweep.toml --jobs 2
//! ```

use bc3_core::burn::tensor::Tensor;
use bc3_core::{Aggregate, AggregateCtx};

/// The median of the K critics (the mean of the middle two for even K).
struct Median;

impl Aggregate for Median {
    fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
        let k = q.dims()[0];
        q.sort(0)
            .narrow(0, (k - 1) / 2, 2 - k % 2)
            .mean_dim(0)
            .squeeze_dim::<1>(0)
    }

    fn name(&self) -> String {
        "median".into()
    }
}

/// The `p`-quantile of the K critics, the sorted member at `round(p (K - 1))`: 0 is the min,
/// 1 the max (a pessimism dial).
struct Quantile(f64);

impl Aggregate for Quantile {
    fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
        let k = q.dims()[0];
        let at = (self.0 * (k - 1) as f64).round() as usize;
        q.sort(0).narrow(0, at.min(k - 1), 1).squeeze_dim::<1>(0)
    }

    fn name(&self) -> String {
        format!("quantile({})", self.0)
    }
}

fn main() -> anyhow::Result<()> {
    bc3_bench::Cli::default()
        .with_rule("median", |params| match params {
            [] => Ok(Box::new(Median)),
            _ => Err("median takes no parameters".into()),
        })
        .with_rule("quantile", |params| match params {
            [p] if (0.0..=1.0).contains(p) => Ok(Box::new(Quantile(*p))),
            _ => Err("quantile takes one parameter P in [0, 1], e.g. quantile(0.25)".into()),
        })
        .run()
}
