//! Where training events go: files in the run directory (always).

pub mod files;

pub use files::FileSink;
