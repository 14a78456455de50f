//! The motion half of a step (docs/model.md#step, steps 1-3): which actions and commands
//! take effect, each flight's arc or straight leg, and continuous traffic's entries.

use crate::config::Traffic;
use crate::geometry::{Vec2, velocity};
use crate::sim::action::{Action, NUM_ACTIONS};
use crate::sim::dynamics::{Command, UnitCache, steer};
use crate::units::wrap_pi;

use super::{Env, Flight, FlightStatus, SiConfig, TURN_EPS_RAD};

/// Flight `f`'s motion over one step under action `a`, or under the continuous command
/// `cmd` in its place: new (position, track, speed, commanded track, commanded speed,
/// distance flown). `unit` is the flight's cache of its straight-leg direction.
// Always inlined: called, its six results went through the stack and the step loop
// waited on them (thesis-10 0.92x, realistic-50 0.96x inlined; the same bits).
#[inline(always)]
pub(super) fn advance(
    f: &Flight,
    a: Action,
    cmd: Option<Command>,
    si: &SiConfig,
    unit: &mut UnitCache,
) -> (Vec2, f64, f64, f64, f64, f64) {
    let st = si.steps();
    match si.bank {
        None => {
            // Turns and speed changes are instantaneous (docs/model.md#actions); so is a
            // command, the policies that give them refuse this mode.
            let (track, speed) = match cmd {
                Some(c) => c.applied(&st),
                None => steer(f.track_rad, f.speed_mps, f.pos, f.target, a, &st),
            };
            let vel = if track != f.track_rad || speed != f.speed_mps {
                velocity(speed, track)
            } else {
                f.vel
            };
            (
                f.pos + vel * si.dt_s,
                track,
                speed,
                track,
                speed,
                speed * si.dt_s,
            )
        }
        Some(bank) => {
            let (cmd_track, cmd_speed) = match cmd {
                Some(c) => c.applied(&st),
                None => {
                    // Turns relative to the flown track, speed steps relative to the
                    // command; "keep" leaves the commands in force so a turn in progress
                    // completes.
                    let (turned, _) = steer(f.track_rad, f.cmd_speed_mps, f.pos, f.target, a, &st);
                    let keeps_track =
                        a == Action::Keep || matches!(a, Action::Faster | Action::Slower);
                    let cmd_track = if keeps_track { f.cmd_track_rad } else { turned };
                    let (_, cmd_speed) =
                        steer(f.track_rad, f.cmd_speed_mps, f.pos, f.target, a, &st);
                    (cmd_track, cmd_speed)
                }
            };
            let m = bank.fly_cached(
                f.pos,
                f.track_rad,
                f.speed_mps,
                cmd_track,
                cmd_speed,
                si.dt_s,
                unit,
            );
            (
                m.pos,
                m.track_rad,
                m.speed_mps,
                cmd_track,
                cmd_speed,
                m.flown_m,
            )
        }
    }
}

impl Env {
    /// The actions (and commands) that take effect this step: those given after the
    /// response delay (none yet in effect means "keep"), "direct" for non-responding
    /// flights, then the exit shield.
    pub(super) fn flown_actions_of(&mut self, actions: &[u8], commands: &[Option<Command>]) {
        let n = self.flights.len();
        self.flown.clear();
        self.flown_cmds.clear();
        let delay = self.cfg.response_delay_steps();
        if delay == 0 {
            self.flown.extend_from_slice(&actions[..n]);
            self.flown_cmds.extend_from_slice(commands);
        } else {
            let (mut buf, mut cmds) = if self.delayed.len() > delay {
                self.delayed.pop_front().expect("non-empty")
            } else {
                (Vec::with_capacity(n), Vec::new())
            };
            buf.clear();
            buf.extend_from_slice(&actions[..n]);
            cmds.clear();
            cmds.extend_from_slice(commands);
            self.delayed.push_back((buf, cmds));
            if self.delayed.len() > delay {
                self.flown.extend_from_slice(&self.delayed[0].0);
                self.flown_cmds.extend_from_slice(&self.delayed[0].1);
            } else {
                self.flown.resize(n, Action::Keep.index());
            }
        }
        for &i in &self.active_ids {
            if !self.flights[i as usize].responding {
                self.flown[i as usize] = Action::Direct.index();
                if let Some(c) = self.flown_cmds.get_mut(i as usize) {
                    *c = None;
                }
            }
        }
        if self.cfg.exit_shield {
            let direct = Action::Direct.index();
            for k in 0..self.active_ids.len() {
                let i = self.active_ids[k] as usize;
                if let Some(c) = self.flown_cmds.get(i).copied().flatten() {
                    if self.would_exit_under(i, Action::Keep, Some(c)) {
                        // The shield's "direct" replaces a command that would leave.
                        self.flown_cmds[i] = None;
                        self.flown[i] = direct;
                    }
                    continue;
                }
                let kept = crate::sim::shield::keep_inside(self, i, self.flown[i], [direct]);
                self.flown[i] = kept.unwrap_or(direct);
            }
        }
    }

    /// Advances one step like [`Env::step`], with `commands[i]`, where given, flown by
    /// flight i in place of its action: commanded track and speed set directly (speed
    /// clamped to the flight's range), subject to the response delay like an action.
    /// `commands` is empty or has one entry per flight.
    ///
    /// # Panics
    /// As [`Env::step`], and if `commands` is neither empty nor one per flight.
    pub fn step_commands(&mut self, actions: &[u8], commands: &[Option<Command>]) {
        assert!(!self.over, "Env::step after the episode ended; call reset");
        assert!(actions.len() >= self.flights.len(), "one action per flight");
        assert!(
            commands.is_empty() || commands.len() == self.flights.len(),
            "no command or one per flight"
        );
        let si = self.si;
        let mut acted_count = 0usize;
        self.flown_actions_of(actions, commands);
        // Flights that acted last step return to "did not act" unless they act again.
        for &i in &self.acted_ids {
            let i = i as usize;
            self.acted[i] = false;
            self.terminal[i] = false;
            self.changed[i] = false;
            self.rewards[i] = 0.0;
        }
        std::mem::swap(&mut self.acted_ids, &mut self.active_ids);
        for &id in &self.acted_ids {
            let i = id as usize;
            let f = &mut self.flights[i];
            self.acted[i] = true;
            acted_count += 1;
            let a = self.flown[i];
            assert!((a as usize) < NUM_ACTIONS, "action {a} out of range");
            let old_track = f.track_rad;
            let old_speed = f.speed_mps;
            let (old_cmd_track, old_cmd_speed) = (f.cmd_track_rad, f.cmd_speed_mps);
            let cmd = self.flown_cmds.get(i).copied().flatten();
            let (pos, track, speed, cmd_track, cmd_speed, flown) =
                advance(f, Action::from_index(a), cmd, &si, &mut self.unit_track[i]);
            // Under bank dynamics a turn is a command that changes the commanded track;
            // under instant ones the two are the same thing.
            let turned = wrap_pi(cmd_track - old_cmd_track).abs() > TURN_EPS_RAD;
            if f.responding {
                self.metrics.action_counts[a as usize] += 1;
                if turned {
                    self.metrics.turns += 1;
                    self.traffic.turns += 1;
                }
            }
            self.changed[i] = turned || cmd_speed != old_cmd_speed;
            (f.track_rad, f.speed_mps) = (track, speed);
            (f.cmd_track_rad, f.cmd_speed_mps) = (cmd_track, cmd_speed);
            if f.track_rad != old_track || f.speed_mps != old_speed {
                f.vel = velocity(f.speed_mps, f.track_rad);
            }
            debug_assert_eq!(
                self.d_target_m[i].to_bits(),
                (f.target - f.pos).norm().to_bits()
            );
            f.pos = pos;
            f.flown_m += flown;
        }
        let airspace = self.airspace.as_ref().expect("reset before step");
        let inner = self.inner;
        self.active_ids.clear();
        for &id in &self.acted_ids {
            let i = id as usize;
            let f = &mut self.flights[i];
            self.positions[i] = f.pos;
            // The distance to the target after the move, from the square the arrival
            // test takes (`norm` is its root): one pass over the flight, not two.
            let d2_m2 = (f.target - f.pos).norm2();
            let after = d2_m2.sqrt();
            self.progress_m[i] = self.d_target_m[i] - after;
            self.d_target_m[i] = after;
            if d2_m2 <= si.tol_m * si.tol_m {
                f.status = FlightStatus::Arrived;
                self.terminal[i] = true;
            } else if !(inner.surely_inside(f.pos) || airspace.contains(f.pos)) {
                f.status = FlightStatus::Exited;
                self.terminal[i] = true;
            } else {
                self.active_ids.push(id);
            }
        }
        self.traffic.flight_s += acted_count as f64 * si.dt_s;
        self.traffic.responding_flight_s += self
            .acted_ids
            .iter()
            .filter(|&&i| self.flights[i as usize].responding)
            .count() as f64
            * si.dt_s;
        self.step += 1;
        self.enter_due();
        self.surveillance.observe(&self.flights, &self.active_ids);
        self.observe();
        if acted_count > 0 {
            // In id order, as a sum over every flight (the others hold 0) would be.
            let sum: f64 = self
                .acted_ids
                .iter()
                .map(|&i| self.rewards[i as usize] as f64)
                .sum();
            self.metrics.reward += sum / acted_count as f64;
        }
        self.metrics.steps = self.step;
        let all_done = self.active_ids.is_empty();
        let ended = match self.cfg.traffic() {
            Traffic::Snapshot => all_done || self.step >= self.cfg.max_steps,
            Traffic::Continuous => self.step >= self.cfg.episode_steps(),
        };
        if ended {
            self.over = true;
            self.finish();
        }
    }

    /// Continuous traffic: flights due by this step enter unless an active flight is
    /// within the entry separation, in which case they wait a step (counted).
    pub(super) fn enter_due(&mut self) {
        let sep2 = self.si.entry_sep_m * self.si.entry_sep_m;
        let mut entered = false;
        let mut i = self.next_entry;
        while i < self.flights.len() && self.flights[i].entry_step <= self.step {
            if self.flights[i].status == FlightStatus::Pending {
                let p = self.flights[i].pos;
                let clear = self
                    .active_ids
                    .iter()
                    .all(|&g| (self.flights[g as usize].pos - p).norm2() >= sep2);
                if clear {
                    self.flights[i].status = FlightStatus::Active;
                    self.active_ids.push(i as u32);
                    self.positions[i] = p;
                    entered = true;
                    self.traffic.flights += 1;
                    self.traffic.responding_flights += u32::from(self.flights[i].responding);
                } else {
                    self.traffic.entry_waits += 1;
                }
            }
            i += 1;
        }
        while self.next_entry < self.flights.len()
            && self.flights[self.next_entry].status != FlightStatus::Pending
        {
            self.next_entry += 1;
        }
        if entered {
            // A flight held back by the entry separation can enter after a later one.
            self.active_ids.sort_unstable();
        }
    }
}
