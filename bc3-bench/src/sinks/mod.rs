//! Where training events go: files in the run directory (always) and the progress bar.

pub mod files;
pub mod progress;

pub use files::FileSink;
pub use progress::ProgressSink;
