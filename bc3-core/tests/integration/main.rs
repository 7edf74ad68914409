//! bc3-core's integration tests, one binary (one link) with a module per concern: filter with
//! `cargo test --release --workspace --test integration MODULE::`, e.g. `actors::`.

mod actors;
mod ensemble_equivalence;
mod first_layer_blocks;
mod leading_members;
mod rule_grammar_fuzz;
mod thread_invariance;
mod thread_invariance_shapes;
