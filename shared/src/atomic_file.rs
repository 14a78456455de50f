//! Atomic file writing: checkpoints, model files, the run's `config.toml`, CSV rewrites and
//! the actor's incarnation counter all go through it, so a crash leaves the old file or the
//! new one, never half of one.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically: a temporary file beside it, fsync, rename, and an
/// fsync of the directory, so a crash leaves the old file or the new one, never half.
/// A failed write (a full disk) removes its temporary file; one left by a process killed
/// mid-write is removed by [`remove_stale_temporaries`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(dir)?;
    let tmp = temporary_path(path);
    let written = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// The temporary file [`write_atomic`] writes `path` through: `path` with its extension
/// replaced by `tmp<PID>` of this process.
fn temporary_path(path: &Path) -> PathBuf {
    path.with_extension(format!("tmp{}", std::process::id()))
}

/// The writer's process id of a temporary file of [`write_atomic`] (`NAME.tmp<PID>`).
fn temporary_owner(path: &Path) -> Option<u32> {
    path.extension()?
        .to_str()?
        .strip_prefix("tmp")?
        .parse()
        .ok()
}

/// True when a process `pid` is alive on this machine (Linux: `/proc/PID` exists).
fn process_alive(pid: u32) -> bool {
    pid == std::process::id() || Path::new("/proc").join(pid.to_string()).exists()
}

/// Removes the temporary files of [`write_atomic`] in `dir` whose writer is no longer
/// alive (killed mid-write); returns the files removed. A live writer's are left alone.
pub fn remove_stale_temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut removed = Vec::new();
    for entry in fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = entry.path();
        let stale =
            temporary_owner(&p).is_some_and(|pid| pid != std::process::id() && !process_alive(pid));
        if stale && p.is_file() && fs::remove_file(&p).is_ok() {
            removed.push(p);
        }
    }
    removed
}
