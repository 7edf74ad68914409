//! Where training events go: files in the run directory (always), the progress bar, and Rerun.

pub mod files;
pub mod progress;
pub mod rerun;

pub use files::FileSink;
pub use progress::ProgressSink;
pub use rerun::{RerunMode, RerunSink};
