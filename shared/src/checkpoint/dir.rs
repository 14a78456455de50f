//! A run's checkpoint directory: `ckpt-<env steps>.bin` files, saved atomically, the
//! newest valid one found on resume, older ones pruned.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

use super::{CheckpointError, Kind, encode, read, verify, write_atomic};
use crate::atomic_file::remove_stale_temporaries;
use crate::training::TrainState;

/// A file's length and modification time: unchanged means still verified.
type FileStamp = (u64, Option<SystemTime>);

/// The checkpoints of one run: `ckpt-<env steps>.bin`, newest few valid ones kept.
#[derive(Debug, Clone)]
pub struct CheckpointDir {
    dir: PathBuf,
    keep: usize,
    // Files already verified, with the length and modification time they had then, so
    // pruning does not read every kept checkpoint again at each save.
    verified: Arc<Mutex<HashMap<PathBuf, FileStamp>>>,
}

impl CheckpointDir {
    /// The directory `dir`, keeping the newest `keep` valid files.
    pub fn new(dir: impl Into<PathBuf>, keep: usize) -> Self {
        Self {
            dir: dir.into(),
            keep: keep.max(1),
            verified: Arc::default(),
        }
    }

    fn stamp(path: &Path) -> Option<FileStamp> {
        let meta = fs::metadata(path).ok()?;
        Some((meta.len(), meta.modified().ok()))
    }

    /// True when `path` holds a whole training checkpoint (its checksum verifies).
    fn verifies(&self, path: &Path) -> bool {
        let Some(stamp) = Self::stamp(path) else {
            return false;
        };
        let mut known = self.verified.lock().unwrap_or_else(|e| e.into_inner());
        if known.get(path) == Some(&stamp) {
            return true;
        }
        let ok = fs::read(path)
            .ok()
            .is_some_and(|b| verify(&b, Kind::Train, &path.display().to_string()).is_ok());
        if ok {
            known.insert(path.to_path_buf(), stamp);
        }
        ok
    }

    /// Removes the temporary files a learner killed mid-write left here; returns them.
    pub fn remove_stale_temporaries(&self) -> Vec<PathBuf> {
        remove_stale_temporaries(&self.dir)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Checkpoint files, oldest first (by the sequence number in the name).
    pub fn list(&self) -> Vec<PathBuf> {
        let mut v: Vec<(u64, PathBuf)> = fs::read_dir(&self.dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let p = e.path();
                let name = p.file_name()?.to_str()?;
                let n = name
                    .strip_prefix("ckpt-")?
                    .strip_suffix(".bin")?
                    .parse()
                    .ok()?;
                Some((n, p))
            })
            .collect();
        v.sort();
        v.into_iter().map(|(_, p)| p).collect()
    }

    /// Writes `state` as checkpoint `seq` and prunes.
    pub fn save(&self, seq: u64, state: &TrainState) -> Result<PathBuf, CheckpointError> {
        let path = self.dir.join(format!("ckpt-{seq:012}.bin"));
        write_atomic(&path, &encode(Kind::Train, state))?;
        if let Some(stamp) = Self::stamp(&path) {
            let mut known = self.verified.lock().unwrap_or_else(|e| e.into_inner());
            known.insert(path.clone(), stamp);
        }
        self.prune();
        Ok(path)
    }

    /// Deletes the valid checkpoints older than the newest `keep` valid ones. Only files
    /// that verify count: a damaged file (even one named newer) is neither counted nor
    /// deleted, so the newest valid checkpoint always survives, and the damaged one stays
    /// for [`CheckpointDir::newest_valid`] to skip with a warning.
    pub fn prune(&self) -> Vec<PathBuf> {
        let valid: Vec<PathBuf> = self
            .list()
            .into_iter()
            .filter(|p| self.verifies(p))
            .collect();
        let excess = valid.len().saturating_sub(self.keep);
        let mut removed = Vec::new();
        for old in &valid[..excess] {
            if fs::remove_file(old).is_ok() {
                removed.push(old.clone());
            }
            let mut known = self.verified.lock().unwrap_or_else(|e| e.into_inner());
            known.remove(old);
        }
        removed
    }

    /// The newest checkpoint that reads back whole; every newer one that does not is
    /// reported in the returned warnings and skipped.
    pub fn newest_valid(&self) -> (Option<(PathBuf, TrainState)>, Vec<String>) {
        let mut warnings = Vec::new();
        for p in self.list().into_iter().rev() {
            match read::<TrainState>(&p, Kind::Train) {
                Ok(s) => return (Some((p, s)), warnings),
                Err(e) => warnings.push(format!("skipping invalid checkpoint: {e}")),
            }
        }
        (None, warnings)
    }
}
