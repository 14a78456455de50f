//! The exit codes of `airsep-learner`, which a supervisor (scripts/train.sh) reads to
//! decide whether to start the learner again:
//!
//! | code | meaning | retry? |
//! |---|---|---|
//! | 0 | budget spent or stopped on request, final checkpoint written | no |
//! | 1 | failed while running (I/O such as a full disk, shared memory); the message is also in `learner.log` | a crash-like failure; a full disk will fail again |
//! | 2 | bad command line (clap) | no |
//! | 3 | configuration refused: a bad value, a configuration that needs more memory than the limit, a checkpoint of another shape, a resume that changes `[sim]`/`[dqn]`, a run that exists without `--resume` | no |
//! | 4 | the run directory is locked by another learner (`learner.lock` names its pid) | no |
//!
//! A panic exits with 101 and a signal with 128 + its number: those are crashes worth
//! resuming from.

use airsep::memory::MemoryError;
use airsep::run_config::RunConfigError;
use airsep::run_dir::RunDirError;

/// Failed while running.
pub const RUNTIME: u8 = 1;
/// The configuration (or the run's state on disk) was refused before training started.
pub const CONFIG: u8 = 3;
/// Another learner holds the run directory's lock.
pub const LOCKED: u8 = 4;

/// A refusal to start that no retry can fix, with its message.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Refusal(pub String);

/// The exit code for an error: [`CONFIG`] or [`LOCKED`] when any cause in its chain is a
/// refusal of that kind, [`RUNTIME`] otherwise.
pub fn of(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if matches!(cause.downcast_ref(), Some(RunDirError::Locked { .. })) {
            return LOCKED;
        }
        if cause.is::<Refusal>() || cause.is::<RunConfigError>() || cause.is::<MemoryError>() {
            return CONFIG;
        }
    }
    RUNTIME
}

/// True when `e` is the refusal of a run locked by another learner.
pub fn is_locked(e: &anyhow::Error) -> bool {
    of(e) == LOCKED
}
