//! The policies that choose each flight's action (docs/model.md#policies); the actions themselves
//! belong to the simulator (`sim::action`).

pub mod arc_probe;
pub mod dqn;
pub mod mvp;
pub mod mvp_bs;
pub mod mvp_bs_arc;
pub mod mvp_bs_veto;
pub mod none;
pub mod residual;
pub mod roa;
pub mod shield;

use crate::config::SimConfig;
use crate::sim::Env;
pub use crate::sim::action::{Action, NUM_ACTIONS};
pub use crate::sim::dynamics::Command;

/// A policy that cannot fly the configuration it is given.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A policy of continuous commands under instant turns.
    #[error(
        "policy `{policy}` flies continuous track and speed commands, which need \
         `sim.dynamics = \"bank\"` (the configuration has \"instant\"); use a realistic preset \
         (e.g. --preset realistic-25) or --set sim.dynamics=bank"
    )]
    NeedsBank {
        /// The policy's name.
        policy: String,
    },
}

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
    /// The continuous commands of the last `act`, flown in place of the actions where
    /// given (`Env::step_commands`); empty for a policy of discrete actions.
    fn commands(&self) -> &[Option<Command>] {
        &[]
    }
    /// Whether the policy can fly `cfg`; an error names what it needs.
    fn check_config(&self, _cfg: &SimConfig) -> Result<(), PolicyError> {
        Ok(())
    }
    /// Whether `act` reads the observations (`Env::obs`): evaluation skips them for a
    /// policy that does not ([`Env::set_observing`]). A policy that says no and reads
    /// them anyway panics there, so the default is yes.
    fn reads_observations(&self) -> bool {
        true
    }
}

/// The names of the built-in policies; each may carry [`SHIELD_SUFFIX`].
pub const POLICY_NAMES: [&str; 7] = [
    "none",
    "roa",
    "mvp",
    "mvp_bs",
    "mvp_bs_veto",
    "mvp_bs_arc",
    "dqn",
];

/// The suffix that puts a policy behind the exit shield ([`shield`]).
pub const SHIELD_SUFFIX: &str = "+shield";

/// What a built-in policy name stands for.
pub enum Named {
    /// A rule-based policy, ready to fly.
    Rule(Box<dyn Policy + Send + Sync>),
    /// The learned policy, whose network the caller loads; `shield` asks for
    /// [`dqn::DqnPolicy::with_exit_shield`].
    Dqn {
        /// Whether the name carried [`SHIELD_SUFFIX`].
        shield: bool,
    },
}

/// The built-in policy called `name` (one of [`POLICY_NAMES`], optionally with
/// [`SHIELD_SUFFIX`]); `None` for any other name.
pub fn by_name(name: &str) -> Option<Named> {
    let (base, shield) = match name.strip_suffix(SHIELD_SUFFIX) {
        Some(b) => (b, true),
        None => (name, false),
    };
    let rule: Box<dyn Policy + Send + Sync> = match (base, shield) {
        ("none", false) => Box::new(none::NonePolicy),
        ("none", true) => Box::new(shield::Shielded::new(none::NonePolicy)),
        ("roa", false) => Box::new(roa::RoaPolicy::new()),
        ("roa", true) => Box::new(shield::Shielded::new(roa::RoaPolicy::new())),
        ("mvp", false) => Box::new(mvp::MvpPolicy::new()),
        ("mvp", true) => Box::new(shield::Shielded::new(mvp::MvpPolicy::new())),
        ("mvp_bs", false) => Box::new(mvp_bs::MvpBsPolicy::new()),
        ("mvp_bs_veto", false) => Box::new(mvp_bs_veto::MvpBsVetoPolicy::new()),
        ("mvp_bs_arc", false) => Box::new(mvp_bs_arc::MvpBsArcPolicy::new()),
        ("dqn", _) => return Some(Named::Dqn { shield }),
        _ => return None,
    };
    Some(Named::Rule(rule))
}
