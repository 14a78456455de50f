//! What the learner writes into its run directory: the metrics files and the log. The
//! directory's layout itself is [`airsep::run_dir::RunDir`].

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;

pub use airsep::run_dir::RunDir;

/// Log lines to stderr and to the run's log file.
pub struct Log {
    file: Option<File>,
}

impl Log {
    /// Logs into `path` (appending) as well as stderr.
    pub fn open(path: &Path) -> Self {
        Self {
            file: OpenOptions::new().create(true).append(true).open(path).ok(),
        }
    }
    /// Writes a line.
    pub fn line(&mut self, msg: &str) {
        eprintln!("{msg}");
        self.file_only(msg);
    }
    /// Writes a line to the log file only (what stderr shows anyway, such as the
    /// final error).
    pub fn file_only(&mut self, msg: &str) {
        if let Some(f) = &mut self.file {
            let _ = writeln!(f, "{msg}");
        }
    }
}
