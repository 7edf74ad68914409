//! `bc3-bench`: the command line ([`bc3_bench::Cli`]) with the built-in aggregation rules.

fn main() -> anyhow::Result<()> {
    bc3_bench::Cli::default().run()
}
