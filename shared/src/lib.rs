//! airsep: a 2D airspace simulator for aircraft conflict avoidance, its baseline
//! policies, and the DQN maths and messages shared by the learner and the actors.
//!
//! The data path is visible from the module tree:
//! `acting` (an actor flies `sim`; `obs`/`reward`) -> `ipc` (transitions; inline:
//! straight into) `dqn::replay` -> `dqn` learn step on `nn` -> `ipc` (weights) ->
//! `acting::PolicyNet` (the actor flies them).

pub mod acting;
pub mod atomic_file;
pub mod checkpoint;
pub mod config;
pub mod dqn;
pub mod eval;
pub mod geometry;
pub mod ipc;
pub mod memory;
pub mod metrics;
pub mod nn;
pub mod obs;
pub mod policy;
pub mod preset;
pub mod reward;
pub mod rollout;
pub mod run_config;
pub mod run_dir;
pub mod sim;
pub mod trace;
pub mod training;
pub mod units;

#[cfg(test)]
pub(crate) mod test_util;
