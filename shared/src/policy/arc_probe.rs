//! The arc probe: whether a flight flying toward a command loses separation within a
//! horizon, every flight flown along the simulator's own bank dynamics (the probe of
//! `mvp_bs_arc` and of the `los_arc` shield; docs/model.md#mvp_bs_arc).
//!
//! A straight-line probe misses where flights go under 25 deg of bank: a 90 deg turn
//! swings a flight about 6 NM off its line. Here the ownship flies toward the candidate
//! command (after the response delay, the command in force until then) and each intruder
//! toward the command it has in force, from where surveillance sees it. A pair loses
//! separation where a step's closest approach (the relative motion taken as straight
//! within the step) is under d_min. The intruders' commands are read from the simulator:
//! intent is shared (as ADS-B's target-state reports share it), positions only as
//! surveilled.

use super::roa::Neighbours;
use crate::geometry::{Vec2, cpa};
use crate::sim::Env;
use crate::sim::dynamics::Bank;
use crate::sim::flight::Flight;

/// Every active flight's predicted path under its command in force, and the intruder
/// lists, of one simulator state.
#[derive(Debug, Clone, Default)]
pub struct ArcProbe {
    nb: Neighbours,
    /// `stride` positions a flight (step 0 = now).
    paths: Vec<Vec2>,
    stride: usize,
    own: Vec<Vec2>,
}

/// Where `f` is at each step of `dt_s` for `k` steps: toward `in_force` for the first
/// `delay` steps, then toward `then` (track rad, speed m/s), under `bank`. Into `out`.
#[allow(clippy::too_many_arguments)]
pub fn predict(
    bank: &Bank,
    dt_s: f64,
    f: &Flight,
    in_force: (f64, f64),
    then: (f64, f64),
    delay: usize,
    k: usize,
    out: &mut Vec<Vec2>,
) {
    out.clear();
    let (mut pos, mut track, mut speed) = (f.pos, f.track_rad, f.speed_mps);
    out.push(pos);
    for s in 0..k {
        let (ct, cs) = if s < delay { in_force } else { then };
        let m = bank.fly(pos, track, speed, ct, cs, dt_s);
        (pos, track, speed) = (m.pos, m.track_rad, m.speed_mps);
        out.push(pos);
    }
}

impl ArcProbe {
    /// Reads `env`'s current state for probes of up to `k` steps: the intruder lists and
    /// every active flight's path under its command in force. Does nothing without bank
    /// dynamics (the probe needs them; its users refuse instant turns).
    pub fn prepare(&mut self, env: &Env, k: usize) {
        if env.si().bank.is_none() {
            return;
        }
        self.nb.build(env);
        self.stride = k + 1;
        let flights = env.flights();
        self.paths
            .resize(flights.len() * self.stride, Vec2::default());
        for (i, f) in flights.iter().enumerate() {
            if f.is_active() {
                // Toward the command in force all along: the delay changes nothing.
                self.commit(env, i, (f.cmd_track_rad, f.cmd_speed_mps));
            }
        }
    }

    /// Flight `i`'s path as the others' probes see it, re-predicted toward `then` (track
    /// rad, speed m/s) after the response delay, from where surveillance sees it: a
    /// command given this step is where the flight will go, not the one in force.
    pub fn commit(&mut self, env: &Env, i: usize, then: (f64, f64)) {
        let Some(bank) = env.si().bank else {
            return;
        };
        let (f, seen) = (&env.flights()[i], &env.seen_flights()[i]);
        let delay = env.config().response_delay_steps();
        let mut path = std::mem::take(&mut self.own);
        let in_force = (f.cmd_track_rad, f.cmd_speed_mps);
        predict(
            &bank,
            env.si().dt_s,
            seen,
            in_force,
            then,
            delay,
            self.stride - 1,
            &mut path,
        );
        self.paths[i * self.stride..(i + 1) * self.stride].copy_from_slice(&path);
        self.own = path;
    }

    /// The longest probe [`Self::prepare`] made room for, steps.
    pub fn steps(&self) -> usize {
        self.stride.saturating_sub(1)
    }

    /// Flight `i`'s own path (from its true state) toward `then` (track rad, speed m/s)
    /// after the response delay, the command in force until then, `k` steps; into `out`.
    pub fn own_path(env: &Env, i: usize, then: (f64, f64), k: usize, out: &mut Vec<Vec2>) {
        let f = &env.flights()[i];
        let bank = env
            .si()
            .bank
            .expect("bank dynamics (the probe's users check)");
        let delay = env.config().response_delay_steps();
        let in_force = (f.cmd_track_rad, f.cmd_speed_mps);
        predict(&bank, env.si().dt_s, f, in_force, then, delay, k, out);
    }

    /// Whether two paths of the same steps come closer than d_min within some step (the
    /// relative motion taken as straight within the step).
    pub fn paths_lose(env: &Env, a: &[Vec2], b: &[Vec2]) -> bool {
        let (dt, d_min) = (env.si().dt_s, env.si().d_min_m);
        a.windows(2).zip(b.windows(2)).any(|(o, g)| {
            let r0 = g[0] - o[0];
            let r1 = g[1] - o[1];
            cpa(r0, (r1 - r0) * (1.0 / dt), dt).d_m < d_min
        })
    }

    /// The intruders of `i` (ids), but `except`, whose predicted paths `own` (a path of
    /// flight `i`, at most [`Self::steps`] steps) comes closer than d_min to, lazily.
    pub fn lost_with<'a>(
        &'a self,
        env: &'a Env,
        i: usize,
        own: &'a [Vec2],
        except: Option<u32>,
    ) -> impl Iterator<Item = u32> + 'a {
        self.nb.of(i).iter().copied().filter(move |&j| {
            let at = j as usize * self.stride;
            Some(j) != except && Self::paths_lose(env, own, &self.paths[at..at + own.len()])
        })
    }

    /// Whether flight `i` flying toward `then` (track rad, speed m/s; after the response
    /// delay) comes closer than d_min to some intruder within `k` steps (at most
    /// [`Self::steps`]).
    pub fn loses(&mut self, env: &Env, i: usize, then: (f64, f64), k: usize) -> bool {
        debug_assert!(
            k < self.stride,
            "probe of {k} steps, prepared {}",
            self.steps()
        );
        let mut own = std::mem::take(&mut self.own);
        Self::own_path(env, i, then, k, &mut own);
        let loses = self.lost_with(env, i, &own, None).next().is_some();
        self.own = own;
        loses
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{bank_env_with, flight};

    /// Head-on 30 NM apart at 450 kt: holding its command, the ownship loses separation
    /// from the other within three minutes; once the other's 90 deg right turn is
    /// committed, the same probe sees it turn away and loses nothing.
    #[test]
    fn a_committed_command_is_the_path_the_other_probes_fly() {
        let env = bank_env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(0.0, 30.0, 180.0, 450.0),
        ]);
        let (own, other) = (env.flights()[0], env.flights()[1]);
        let hold = (own.cmd_track_rad, own.cmd_speed_mps);
        let mut probe = ArcProbe::default();
        probe.prepare(&env, 36);
        assert!(probe.loses(&env, 0, hold, 36));
        probe.commit(&env, 1, (270f64.to_radians(), other.cmd_speed_mps));
        assert!(!probe.loses(&env, 0, hold, 36));
        // Committing the command in force puts back the path `prepare` flew.
        probe.commit(&env, 1, (other.cmd_track_rad, other.cmd_speed_mps));
        assert!(probe.loses(&env, 0, hold, 36));
    }
}
