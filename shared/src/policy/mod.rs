//! The policies that choose each flight's action (docs/model.md#policies); the actions themselves
//! belong to the simulator (`sim::action`).

pub mod dqn;
pub mod mvp;
pub mod none;
pub mod roa;
pub mod shield;

use crate::sim::Env;
pub use crate::sim::action::{Action, NUM_ACTIONS};

/// Writes `decide(i)` for every active flight i and action 0 for done ones: the loop
/// of a policy that decides one flight at a time.
pub fn act_each_active(env: &Env, actions: &mut [u8], mut decide: impl FnMut(usize) -> u8) {
    for (i, f) in env.flights().iter().enumerate() {
        actions[i] = if f.is_active() { decide(i) } else { 0 };
    }
}

/// Chooses every active flight's action from the simulator's current state.
pub trait Policy {
    /// The policy's name as `eval` prints it.
    fn name(&self) -> &str;
    /// Writes an action for each flight into `actions` (entries of done flights are ignored).
    fn act(&mut self, env: &Env, actions: &mut [u8]);
}
