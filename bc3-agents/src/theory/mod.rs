//! The paper's theorems in finite MDPs, where Q* is exact and seeds are cheap: finite MDPs and
//! value iteration ([`mdp`]), tabular agents on bc3-core's own aggregation rules ([`tabular`]),
//! the theorems' verdicts with their intervals ([`verdict`]) and the experiment that runs them
//! all ([`suite`]; `bc3-bench theory`).
//!
//! Modules in reading order (each uses only those before it): `mdp`, `tabular`, `verdict`,
//! `suite`.

pub mod mdp;
pub mod suite;
pub mod tabular;
pub mod verdict;

pub use mdp::{FiniteMdp, Successor};
pub use suite::{Case, Cell, Drift, SuiteConfig, Verdicts, run_suite, verdicts};
pub use tabular::{Curves, Draws, Estimator, Init, Protocol, Snapshot, StepSize, TheoryError, World};
pub use verdict::{Comparison, Convergence, Outcome};
