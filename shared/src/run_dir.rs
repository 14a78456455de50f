//! The run directory `RUNS_DIR/NAME/`, the one place its layout is spelt out: the
//! learner writes it, the actors, `sweep`, `plot` and the TensorBoard export read it.
//!
//! ```text
//! runs/NAME/
//!   config.toml        the run's resolved configuration (written by the learner)
//!   checkpoints/       ckpt-<env steps>.bin, the newest few valid ones kept
//!   metrics.csv        one row per finished episode
//!   learner.csv        periodic learner rows
//!   learner.log        the learner's log lines (errors included)
//!   learner.lock       advisory lock held by the one learner training the run
//!   actors/            actor-<id>.starts: how often each actor has started
//!   plots/             `plot`'s default output
//!   eval.json          `sweep`'s evaluation of the run's newest checkpoint
//! ```

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use fs4::fs_std::FileExt;
use thiserror::Error;

use crate::atomic_file::remove_stale_temporaries;
use crate::checkpoint::CheckpointDir;

/// Why a run directory cannot be used.
#[derive(Debug, Error)]
pub enum RunDirError {
    /// A file or directory of the run could not be created, read or locked.
    #[error("{path}: {cause}")]
    Io {
        /// The path.
        path: String,
        /// The cause (shown in the message, not chained, so it is printed once).
        cause: std::io::Error,
    },
    /// Another learner holds the run's lock.
    #[error(
        "run directory {dir} is in use by another learner ({holder}); stop it first (scripts/stop.sh --run NAME) or choose another --run"
    )]
    Locked {
        /// The run directory.
        dir: String,
        /// Who holds the lock, in words (`pid 1234`, or why that is unknown).
        holder: String,
    },
}

/// Paths of one run.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// `RUNS_DIR/NAME`.
    pub root: PathBuf,
}

impl RunDir {
    /// The run `name` under `runs_dir`, without touching the disk (readers).
    pub fn at(runs_dir: &Path, name: &str) -> Self {
        Self {
            root: runs_dir.join(name),
        }
    }

    /// The run directory `root` itself (a path given by the user).
    pub fn from_root(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The run `name` under `runs_dir`, its `checkpoints/` created if missing.
    pub fn create(runs_dir: &Path, name: &str) -> Result<Self, RunDirError> {
        let dir = Self::at(runs_dir, name);
        let ckpts = dir.checkpoints_dir();
        std::fs::create_dir_all(&ckpts).map_err(|cause| RunDirError::Io {
            path: ckpts.display().to_string(),
            cause,
        })?;
        Ok(dir)
    }

    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    /// `checkpoints/`.
    pub fn checkpoints_dir(&self) -> PathBuf {
        self.root.join("checkpoints")
    }
    /// The checkpoint directory, keeping `keep` valid files.
    pub fn checkpoints(&self, keep: usize) -> CheckpointDir {
        CheckpointDir::new(self.checkpoints_dir(), keep)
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
    /// `learner.lock`: the advisory lock of [`RunDir::lock`].
    pub fn lock_path(&self) -> PathBuf {
        self.root.join("learner.lock")
    }
    /// `actors/`: per-actor files (start counters).
    pub fn actors_dir(&self) -> PathBuf {
        self.root.join("actors")
    }
    /// `actors/actor-<id>.starts`: how many times actor `actor_id` has started.
    pub fn actor_starts(&self, actor_id: u32) -> PathBuf {
        self.actors_dir().join(format!("actor-{actor_id}.starts"))
    }
    /// `plots/`: where `plot` writes when no `--out` is given.
    pub fn plots_dir(&self) -> PathBuf {
        self.root.join("plots")
    }
    /// `eval.json`: the evaluation `sweep` writes of the run's newest checkpoint.
    pub fn eval_report(&self) -> PathBuf {
        self.root.join("eval.json")
    }

    /// Takes the run's advisory lock (`flock` on `learner.lock`, released by the kernel
    /// when the process ends however it ends), refusing when another process holds it
    /// and naming that process. The lock file records the holder's pid.
    pub fn lock(&self) -> Result<RunLock, RunDirError> {
        let path = self.lock_path();
        let io = |cause| RunDirError::Io {
            path: path.display().to_string(),
            cause,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        if !FileExt::try_lock_exclusive(&file).map_err(io)? {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            let holder = match text.trim().parse::<u32>() {
                Ok(pid) => format!("pid {pid}"),
                Err(_) => "a process whose pid is not recorded yet".to_string(),
            };
            return Err(RunDirError::Locked {
                dir: self.root.display().to_string(),
                holder,
            });
        }
        let record = (|| {
            file.set_len(0)?;
            file.seek(SeekFrom::Start(0))?;
            writeln!(file, "{}", std::process::id())?;
            file.sync_all()
        })();
        record.map_err(io)?;
        Ok(RunLock { _file: file })
    }

    /// Removes the temporary files of atomic writes that a process killed mid-write
    /// left in the run directory and its checkpoints; returns them. Files of writers
    /// still alive are left alone.
    pub fn remove_stale_temporaries(&self) -> Vec<PathBuf> {
        let mut removed = remove_stale_temporaries(&self.root);
        removed.extend(remove_stale_temporaries(&self.checkpoints_dir()));
        removed
    }
}

/// The held lock of a run directory; dropping it (or the process ending) releases it.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("airsep-rundir-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_second_lock_is_refused_naming_the_holder_and_released_on_drop() {
        let runs = tmp("lock");
        let dir = RunDir::create(&runs, "r").unwrap();
        let held = dir.lock().unwrap();
        let e = dir.lock().unwrap_err().to_string();
        assert!(
            e.contains(&format!("pid {}", std::process::id())) && e.contains("in use"),
            "{e}"
        );
        drop(held);
        dir.lock().unwrap();
        std::fs::remove_dir_all(&runs).ok();
    }

    #[test]
    fn layout_is_spelt_out_once() {
        let dir = RunDir::at(Path::new("runs"), "x");
        assert_eq!(dir.config(), Path::new("runs/x/config.toml"));
        assert_eq!(dir.checkpoints_dir(), Path::new("runs/x/checkpoints"));
        assert_eq!(dir.metrics(), Path::new("runs/x/metrics.csv"));
        assert_eq!(dir.learner_metrics(), Path::new("runs/x/learner.csv"));
        assert_eq!(dir.log(), Path::new("runs/x/learner.log"));
        assert_eq!(dir.lock_path(), Path::new("runs/x/learner.lock"));
        assert_eq!(
            dir.actor_starts(3),
            Path::new("runs/x/actors/actor-3.starts")
        );
        assert_eq!(dir.plots_dir(), Path::new("runs/x/plots"));
        assert_eq!(dir.eval_report(), Path::new("runs/x/eval.json"));
    }
}
