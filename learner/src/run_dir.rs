//! The run directory `runs/NAME/`: configuration, checkpoints, metrics files and logs.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use airsep::checkpoint::CheckpointDir;

/// Paths of one run.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// `runs/NAME`.
    pub root: PathBuf,
}

impl RunDir {
    /// The run `name` under `runs_dir`, created if missing.
    pub fn create(runs_dir: &Path, name: &str) -> Result<Self> {
        let root = runs_dir.join(name);
        fs::create_dir_all(root.join("checkpoints"))
            .with_context(|| format!("creating the run directory {}", root.display()))?;
        Ok(Self { root })
    }
    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    /// The checkpoint directory, keeping `keep` files.
    pub fn checkpoints(&self, keep: usize) -> CheckpointDir {
        CheckpointDir::new(self.root.join("checkpoints"), keep)
    }
    /// `metrics.csv`: one row per finished episode.
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.csv")
    }
    /// `learner.csv`: periodic learner rows.
    pub fn learner_metrics(&self) -> PathBuf {
        self.root.join("learner.csv")
    }
    /// `learner.log`.
    pub fn log(&self) -> PathBuf {
        self.root.join("learner.log")
    }
}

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
        if let Some(f) = &mut self.file {
            let _ = writeln!(f, "{msg}");
        }
    }
}
