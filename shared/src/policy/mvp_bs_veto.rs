//! `mvp_bs_veto`: `mvp_bs` that does not manoeuvre into a third flight (docs/model.md#mvp_bs_veto).
//! Pairwise MVP resolves each predicted conflict on its own, and in a crowd the new
//! velocity can run into a flight the old one would have passed: most of `mvp_bs`'s losses
//! at realistic-50 are such brushes, shallow and with little warning. Here a new command
//! is dropped (the command in force stays) when flying it straight for
//! [`VETO_HORIZON_S`] loses separation from some intruder in detection range while the
//! command in force, flown the same way, loses it from none. A command that trades one
//! loss for another is let through: the veto only refuses to make a clean flight unclean.

use super::mvp_bs::{MvpBsPolicy, needs_bank};
use super::roa::Neighbours;
use super::{Command, Policy, PolicyError};
use crate::config::SimConfig;
use crate::geometry::{Vec2, cpa, velocity};
use crate::sim::Env;

/// How far ahead a command is probed, s: the best of 30-120 s on 100-200 episodes at
/// realistic-25 and -50, plain, noisy and delayed (docs/results-dense.md).
pub const VETO_HORIZON_S: f64 = 60.0;

/// The veto's rule, whatever the probe: a command of `commands` is dropped where its flight
/// flying toward it loses separation and flying toward the command in force does not
/// (`loses(i, (track_rad, speed_mps))` probes flight `i`; the second probe runs only where
/// the first lost). Returns how many commands there were and how many were dropped.
pub(super) fn drop_brushes(
    env: &Env,
    commands: &mut [Option<Command>],
    mut loses: impl FnMut(usize, (f64, f64)) -> bool,
) -> (u64, u64) {
    let st = env.si().steps();
    let (mut given, mut dropped) = (0, 0);
    for (i, f) in env.flights().iter().enumerate().take(commands.len()) {
        let Some(cmd) = commands[i] else {
            continue;
        };
        given += 1;
        if loses(i, cmd.applied(&st)) && !loses(i, (f.cmd_track_rad, f.cmd_speed_mps)) {
            commands[i] = None;
            dropped += 1;
        }
    }
    (given, dropped)
}

/// `mvp_bs` with the brush veto.
#[derive(Debug, Clone)]
pub struct MvpBsVetoPolicy {
    inner: MvpBsPolicy,
    commands: Vec<Option<Command>>,
    nb: Neighbours,
    horizon_s: f64,
    given: u64,
    vetoed: u64,
}

impl Default for MvpBsVetoPolicy {
    fn default() -> Self {
        Self::with_horizon(VETO_HORIZON_S)
    }
}

impl MvpBsVetoPolicy {
    /// The policy probing [`VETO_HORIZON_S`] ahead.
    pub fn new() -> Self {
        Self::default()
    }

    /// The policy probing `horizon_s` ahead (for sweeps; 0 vetoes nothing).
    pub fn with_horizon(horizon_s: f64) -> Self {
        Self {
            inner: MvpBsPolicy::new(),
            commands: Vec::new(),
            nb: Neighbours::default(),
            horizon_s,
            given: 0,
            vetoed: 0,
        }
    }

    /// Commands `mvp_bs` gave and how many of them were vetoed, since construction.
    pub fn veto_counts(&self) -> (u64, u64) {
        (self.given, self.vetoed)
    }

    /// Whether flying `v_mps` from the flight at `pos` loses separation within the horizon
    /// from any of its `intruders` (surveilled states) flying straight on.
    fn loses_any(&self, env: &Env, pos: Vec2, v: Vec2, intruders: &[u32]) -> bool {
        let seen = env.seen_flights();
        intruders.iter().any(|&j| {
            let g = &seen[j as usize];
            cpa(g.pos - pos, g.vel - v, self.horizon_s).d_m < env.si().d_min_m
        })
    }
}

impl Policy for MvpBsVetoPolicy {
    fn name(&self) -> &str {
        "mvp_bs_veto"
    }
    fn reads_observations(&self) -> bool {
        false
    }

    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        self.inner.act(env, actions);
        self.commands.clear();
        self.commands.extend_from_slice(self.inner.commands());
        if self.horizon_s <= 0.0 || !self.commands.iter().any(Option::is_some) {
            return;
        }
        self.nb.build(env);
        let mut commands = std::mem::take(&mut self.commands);
        let (given, vetoed) = drop_brushes(env, &mut commands, |i, (track, speed)| {
            let pos = env.flights()[i].pos;
            self.loses_any(env, pos, velocity(speed, track), self.nb.of(i))
        });
        self.commands = commands;
        self.given += given;
        self.vetoed += vetoed;
    }

    fn commands(&self) -> &[Option<Command>] {
        &self.commands
    }

    fn check_config(&self, cfg: &SimConfig) -> Result<(), PolicyError> {
        needs_bank(self.name(), cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::fly_episode;
    use crate::sim::FlightInit;
    use crate::test_util::{bank_env_with, flight};

    /// The first step's commands of `p` in `flights`.
    fn first_commands(p: &mut dyn Policy, flights: Vec<FlightInit>) -> Vec<Option<Command>> {
        let env = bank_env_with(flights);
        let mut actions = vec![0u8; env.flights().len()];
        p.act(&env, &mut actions);
        p.commands().to_vec()
    }

    /// A head-on pair far off, and a third flight sitting where the ownship's resolution
    /// (a turn either way) would take it within a minute, clear of its current track.
    fn brush_scene(third_x_nm: f64) -> Vec<FlightInit> {
        vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(0.0, 24.0, 180.0, 450.0),
            flight(third_x_nm, 4.0, 0.0, 300.0),
        ]
    }

    #[test]
    fn a_command_that_brushes_a_clean_flight_is_dropped_and_others_pass() {
        // Without a third flight the veto passes mvp_bs's resolution through unchanged.
        let pair = brush_scene(0.0)[..2].to_vec();
        let plain = first_commands(&mut MvpBsPolicy::new(), pair.clone());
        assert!(
            plain[0].is_some(),
            "mvp_bs resolves the head-on pair: {plain:?}"
        );
        assert_eq!(first_commands(&mut MvpBsVetoPolicy::new(), pair), plain);
        // A third flight just off the ownship's resolution, on the side it turns to.
        let side = plain[0].unwrap().track_rad.sin().signum() * 7.0;
        let mut veto = MvpBsVetoPolicy::new();
        let cmds = first_commands(&mut veto, brush_scene(side));
        let base = first_commands(&mut MvpBsPolicy::new(), brush_scene(side));
        assert!(
            base[0].is_some(),
            "mvp_bs still turns the ownship: {base:?}"
        );
        assert_eq!(cmds[0], None, "the turn into the third flight is vetoed");
        assert!(veto.veto_counts().1 >= 1);
        // The same third flight on the other side is no brush: the command passes.
        let cmds = first_commands(&mut MvpBsVetoPolicy::new(), brush_scene(-side));
        assert_eq!(
            cmds[0],
            first_commands(&mut MvpBsPolicy::new(), brush_scene(-side))[0]
        );
    }

    #[test]
    fn a_horizon_of_zero_flies_mvp_bs_exactly() {
        let scene = brush_scene(6.0);
        let (mut a, mut b) = (bank_env_with(scene.clone()), bank_env_with(scene));
        let (mut p, mut q) = (MvpBsPolicy::new(), MvpBsVetoPolicy::with_horizon(0.0));
        let (mut sa, mut sb) = (Vec::new(), Vec::new());
        fly_episode(&mut a, &mut p, |e, _| sa.push(e.flights()[0].pos));
        fly_episode(&mut b, &mut q, |e, _| sb.push(e.flights()[0].pos));
        assert_eq!(sa, sb);
        assert_eq!(q.name(), "mvp_bs_veto");
    }

    #[test]
    fn it_is_refused_under_instant_turns_with_the_field_named() {
        let e = MvpBsVetoPolicy::new()
            .check_config(&SimConfig::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mvp_bs_veto") && e.contains("sim.dynamics"),
            "{e}"
        );
    }
}
