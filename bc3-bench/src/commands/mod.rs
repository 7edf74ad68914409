//! The commands that make and use runs: `train` (and the run directory's config), `eval`,
//! `export`, `bias`, `sweep`, `demo` and `replay`.

pub mod bias;
pub mod demo;
pub mod eval;
pub mod export;
pub mod replay;
pub mod sweep;
pub mod train;
