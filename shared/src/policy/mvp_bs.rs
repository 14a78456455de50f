//! `mvp_bs`: MVP as BlueSky flies it (docs/model.md#mvp_bs): the wanted velocity of
//! every predicted conflict's resolution becomes a continuous track and speed command,
//! not the nearest of the ten actions. Only meaningful under bank dynamics, where a
//! command is a target the flight turns and accelerates toward.

use super::mvp::{MvpConfig, MvpCore, Wanted};
use super::{Action, Policy, PolicyError};
use crate::config::{Dynamics, SimConfig};
use crate::geometry::{Vec2, bearing_rad};
use crate::sim::Env;
use crate::sim::dynamics::Command;
use crate::units::wrap_pi;

/// A new track command closer than this to the one in force is not given (rad): an
/// autopilot target moved by a fraction of a degree is no instruction, and would count
/// as a turn every step.
const MIN_TRACK_CHANGE_RAD: f64 = 1.0 * std::f64::consts::PI / 180.0;
/// Likewise for speed, m/s (about 1 kt).
const MIN_SPEED_CHANGE_MPS: f64 = 0.514_444;

/// MVP flying continuous commands: resolution velocity as commanded track and speed,
/// held until past CPA, then direct to target at the speed the flight entered with.
#[derive(Debug, Default, Clone)]
pub struct MvpBsPolicy {
    core: MvpCore,
    commands: Vec<Option<Command>>,
    /// Per flight: the speed it was first seen with, m/s (NaN before), flown again once
    /// clear so that resolutions do not leave flights at the edges of the speed range.
    cruise_mps: Vec<f64>,
}

impl MvpBsPolicy {
    /// A policy with the default tuning (the configuration's `mvp_*` settings apply).
    pub fn new() -> Self {
        Self::default()
    }

    /// A policy with the given tuning.
    pub fn with_config(cfg: MvpConfig) -> Self {
        Self {
            core: MvpCore::with_config(cfg),
            ..Self::default()
        }
    }
}

/// The compass track of velocity `v`, rad.
fn track_of(v: Vec2) -> f64 {
    bearing_rad(Vec2::default(), v)
}

impl Policy for MvpBsPolicy {
    fn name(&self) -> &str {
        "mvp_bs"
    }
    fn reads_observations(&self) -> bool {
        false
    }

    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        // `mvp_bs` may have its own look-ahead and margin (its best in the sweep differs
        // from mvp's).
        let c = env.config();
        let e = self
            .core
            .prepare_with(env, c.mvp_bs_lookahead_s, c.mvp_bs_margin);
        let n = env.flights().len();
        if env.step_count() == 0 || self.cruise_mps.len() != n {
            self.cruise_mps.clear();
            self.cruise_mps.resize(n, f64::NAN);
        }
        self.commands.clear();
        self.commands.resize(n, None);
        for (i, f) in env.flights().iter().enumerate() {
            // Every flight "keeps" as far as actions go; its commands carry the decision.
            actions[i] = Action::Keep.index();
            if !f.is_active() {
                continue;
            }
            if self.cruise_mps[i].is_nan() {
                self.cruise_mps[i] = f.speed_mps;
            }
            let (track, speed) = match self.core.wanted(env, i, &e) {
                Wanted::Velocity(v) => (track_of(v), v.norm()),
                Wanted::Direct => (bearing_rad(f.pos, f.target), self.cruise_mps[i]),
                Wanted::Keep => continue,
            };
            let si = env.si();
            let speed = speed.clamp(si.v_min_mps, si.v_max_mps);
            if wrap_pi(track - f.cmd_track_rad).abs() >= MIN_TRACK_CHANGE_RAD
                || (speed - f.cmd_speed_mps).abs() >= MIN_SPEED_CHANGE_MPS
            {
                self.commands[i] = Some(Command {
                    track_rad: track,
                    speed_mps: speed,
                });
            }
        }
    }

    fn commands(&self) -> &[Option<Command>] {
        &self.commands
    }

    fn check_config(&self, cfg: &SimConfig) -> Result<(), PolicyError> {
        needs_bank(self.name(), cfg)
    }
}

/// Refuses a policy of continuous commands under instant turns.
pub(crate) fn needs_bank(policy: &str, cfg: &SimConfig) -> Result<(), PolicyError> {
    match cfg.dynamics() {
        Dynamics::Bank => Ok(()),
        Dynamics::Instant => Err(PolicyError::NeedsBank {
            policy: policy.to_string(),
        }),
    }
}

#[cfg(test)]
#[path = "mvp_bs_tests.rs"]
mod tests;
