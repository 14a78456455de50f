//! Helpers for the tests that drive real processes: the workspace root, files read while
//! they are still being written, waiting on a condition or an exit, signals, and a guard
//! that kills a child when the test ends.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// The workspace root (scripts and models are found from here).
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A file's text, or "" while it does not exist yet (logs of processes still starting).
pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// Waits until `cond` holds, up to `secs`; panics with `what` and `dump` otherwise.
pub fn wait_for(secs: f64, what: &str, dump: impl Fn() -> String, mut cond: impl FnMut() -> bool) {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < end {
        if cond() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("timed out waiting for {what}\n{}", dump());
}

/// Waits up to `secs` for `child` to exit and returns its exit code (-1 for a signal);
/// past the limit it kills the child and panics.
pub fn wait_exit(child: &mut Child, secs: u64) -> i32 {
    let end = Instant::now() + Duration::from_secs(secs);
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st.code().unwrap_or(-1);
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!("process {} did not exit within {secs} s", child.id());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn signal(sig: &str, pid: u32) {
    Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
}

/// Sends SIGTERM to process `pid` (a gone process is not an error).
pub fn sigterm(pid: u32) {
    signal("-TERM", pid);
}

/// Sends SIGKILL to process `pid` (a gone process is not an error).
pub fn sigkill(pid: u32) {
    signal("-KILL", pid);
}

/// Kills the process when the test ends, passed or not, so a failure leaves nothing
/// running.
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl std::ops::Deref for Guard {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Guard {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}
