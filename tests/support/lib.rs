//! Helpers for the workspace-level integration tests: finding the built binaries,
//! scratch directories, and running commands with their output kept for assertions.

mod procs;

pub use procs::{Guard, read, sigkill, sigterm, wait_exit, wait_for, workspace};

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The directory holding `airsep-learner` and `airsep-actor`: `$AIRSEP_BIN_DIR`, else
/// the workspace's `target/release` (scripts/test.sh builds them there first).
pub fn bin_dir() -> PathBuf {
    match std::env::var_os("AIRSEP_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("target/release"),
    }
}

/// A command for binary `name`, panicking with a hint when it was not built.
pub fn bin(name: &str) -> Command {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} not found: run `cargo build --release --workspace --bins` first",
        p.display()
    );
    Command::new(p)
}

/// A fresh, empty scratch directory unique to this test and process.
pub fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("airsep-it-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// Runs a command to completion and returns its output (never panics on exit status).
pub fn output(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"))
}

/// Stdout and stderr of an output, for failure messages.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Runs a command and asserts it succeeded; returns stdout.
pub fn ok(cmd: &mut Command) -> String {
    let o = output(cmd);
    assert!(o.status.success(), "{cmd:?} failed: {}", text(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs a command and asserts it failed cleanly (non-zero exit, no panic); returns stderr.
pub fn fails(cmd: &mut Command) -> String {
    let o = output(cmd);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        !o.status.success(),
        "{cmd:?} should have failed: {}",
        text(&o)
    );
    assert!(!err.contains("panicked"), "{cmd:?} panicked: {}", text(&o));
    assert_ne!(
        o.status.code(),
        Some(101),
        "exit code 101 is a panic: {}",
        text(&o)
    );
    err
}

/// Runs `airsep-learner eval --policy POLICY --episodes N --seed SEED --json OUT` and
/// asserts it succeeded; returns its stdout and the JSON it wrote.
pub fn eval_json(
    policy: &str,
    episodes: u32,
    seed: u64,
    out: &Path,
) -> (String, serde_json::Value) {
    let stdout = ok(bin("airsep-learner")
        .args([
            "eval",
            "--policy",
            policy,
            "--episodes",
            &episodes.to_string(),
            "--seed",
            &seed.to_string(),
            "--json",
        ])
        .arg(out));
    (stdout, read_json(out))
}

/// A JSON file's value, panicking with the path when it is missing or malformed.
pub fn read_json(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}
