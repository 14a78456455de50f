//! The learner process fed by actors over iceoryx2.

use std::sync::atomic::AtomicBool;

use anyhow::{Result, bail};

use crate::train_cmd::Setup;

/// Trains from actors until the budget is spent or a stop is asked for.
pub fn run(_s: Setup, _stop: &AtomicBool) -> Result<()> {
    bail!("training with actors is not wired yet; use --inline")
}
