//! What every training path shares: the invocation's budget, the resolved run, the stop
//! flag. A module of its own so the command, the inline loop, the IPC loop and the reporter
//! all depend on it and not on each other.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};

use airsep::ipc::RunName;
use airsep::run_dir::RunLock;
use airsep::training::Learner;

use crate::run_dir::{Log, RunDir};

/// Set by Ctrl-C or SIGTERM: finish the step, checkpoint, exit 0.
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    ctrlc::set_handler(move || f.store(true, Ordering::SeqCst))
        .context("installing the signal handler")?;
    Ok(flag)
}

/// Budgets of one invocation.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    /// Environment steps (0: none).
    pub env_steps: u64,
    /// Seconds (0: none).
    pub seconds: f64,
}

impl Budget {
    /// Whether the budget is spent after `steps` steps and `secs` seconds.
    pub fn spent(&self, steps: u64, secs: f64) -> bool {
        (self.env_steps > 0 && steps >= self.env_steps)
            || (self.seconds > 0.0 && secs >= self.seconds)
    }
    /// Progress units: steps if budgeted, else seconds.
    pub fn total(&self) -> u64 {
        if self.env_steps > 0 {
            self.env_steps
        } else {
            self.seconds as u64
        }
    }
}

/// What `train` resolved before training starts.
pub struct Setup {
    /// Run name (validated).
    pub run: RunName,
    /// The run directory.
    pub dir: RunDir,
    /// Fresh or resumed learner.
    pub learner: Learner,
    /// This invocation's budget.
    pub budget: Budget,
    /// Log.
    pub log: Log,
    /// The run directory's lock, held until training ends.
    pub lock: RunLock,
}

/// The budget in words.
pub fn describe(b: &Budget) -> String {
    match (b.env_steps, b.seconds) {
        (0, s) => format!("{:.1} min", s / 60.0),
        (n, 0.0) => format!("{n} env steps"),
        (n, s) => format!("{n} env steps or {:.1} min", s / 60.0),
    }
}
