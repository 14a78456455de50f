//! One episode of the simulator: the step of docs/model.md#step, with observation, reward and
//! metrics, and the realistic-traffic mechanics (docs/model.md, Realistic traffic):
//! bank dynamics, response delay, continuous entries, surveillance noise, non-responding
//! flights and loss-of-separation events.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::airspace::Airspace;
use super::dynamics::{Command, steer};
use super::los::TrafficStats;
use super::noise::Surveillance;
use super::scenario::{Scenario, ScenarioError};
use super::spatial::{NeighbourGrid, Pair};
use crate::config::{ConfigError, SimConfig, Traffic};
use crate::geometry::{Vec2, bearing_rad, velocity};
use crate::metrics::EpisodeMetrics;
use crate::obs::knn::{KnnPass, KnnScene, KnnShape};
use crate::obs::{
    Contact, NUM_SECTORS, ObsLayout, OwnView, sector_of, sector_of_offset, write_observation,
};
use crate::reward::{shaping_reward, step_reward, workload_penalty};
use crate::sim::action::{Action, NUM_ACTIONS};
use crate::units::{kt_to_mps, m_to_nm, nm_to_m, wrap_2pi, wrap_pi};

pub use super::flight::{Flight, FlightStatus};
pub use super::si_config::SiConfig;

/// A track change below this (rad) is float noise, not a turn.
const TURN_EPS_RAD: f64 = 1e-6;

/// Flight `f`'s motion over one step under action `a`, or under the continuous command
/// `cmd` in its place: new (position, track, speed, commanded track, commanded speed,
/// distance flown).
fn advance(
    f: &Flight,
    a: Action,
    cmd: Option<Command>,
    si: &SiConfig,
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
        Some(bank) if cmd.is_some() => {
            let (cmd_track, cmd_speed) = cmd.expect("matched Some").applied(&st);
            let m = bank.fly(
                f.pos,
                f.track_rad,
                f.speed_mps,
                cmd_track,
                cmd_speed,
                si.dt_s,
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
        Some(bank) => {
            // Turns relative to the flown track, speed steps relative to the command;
            // "keep" leaves the commands in force so a turn in progress completes.
            let (cmd_track, _) = steer(f.track_rad, f.cmd_speed_mps, f.pos, f.target, a, &st);
            let cmd_track = if a == Action::Keep || matches!(a, Action::Faster | Action::Slower) {
                f.cmd_track_rad
            } else {
                cmd_track
            };
            let (_, cmd_speed) = steer(f.track_rad, f.cmd_speed_mps, f.pos, f.target, a, &st);
            let m = bank.fly(
                f.pos,
                f.track_rad,
                f.speed_mps,
                cmd_track,
                cmd_speed,
                si.dt_s,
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

/// The relative bearing of a flight seen at `seen` from ownship `own`, rad in (-pi, pi].
#[inline]
fn theta_rad(own: &Flight, seen: Vec2) -> f64 {
    wrap_pi(bearing_rad(own.pos, seen) - own.track_rad)
}

/// The simulator: one episode at a time, reused across resets without reallocating.
#[derive(Debug, Clone)]
pub struct Env {
    cfg: SimConfig,
    si: SiConfig,
    layout: ObsLayout,
    airspace: Option<Airspace>,
    flights: Vec<Flight>,
    step: u32,
    over: bool,
    positions: Vec<Vec2>,
    /// Active flights, ascending; only they (and those just done) cost work per step.
    active_ids: Vec<u32>,
    /// Flights that acted in the last step, ascending.
    acted_ids: Vec<u32>,
    grid: NeighbourGrid,
    pairs: Vec<Pair>,
    d_closest_m: Vec<f64>,
    /// Per flight and sector: (distance, intruder, theta) of the closest intruder, as seen.
    best: Vec<[(f64, u32, f64); NUM_SECTORS]>,
    /// Per flight: the closest intruder as seen (differs from `d_closest_m` under noise).
    d_closest_seen_m: Vec<f64>,
    /// Per flight: the bearing to its target as of its last reward, rad.
    bearing_tgt_rad: Vec<f64>,
    obs: Vec<f32>,
    /// Buffers of the knn layouts' observation pass.
    knn: KnnPass,
    rewards: Vec<f32>,
    acted: Vec<bool>,
    terminal: Vec<bool>,
    /// The actions flown in the last step: as given (after the response delay), "direct"
    /// for non-responding flights, or "direct" where the exit shield replaced one.
    flown: Vec<u8>,
    /// The continuous commands flown in the last step in place of `flown` (empty when
    /// none were given: every flight flew its action).
    flown_cmds: Vec<Option<Command>>,
    /// Actions and commands given but not yet in effect (response delay), oldest first.
    delayed: std::collections::VecDeque<(Vec<u8>, Vec<Option<Command>>)>,
    /// Whether flight i's last action changed its track or speed (or their commands).
    changed: Vec<bool>,
    /// Each flight's distance-to-target reduction in the last step, m.
    progress_m: Vec<f64>,
    conflict_pairs: Vec<(u32, u32)>,
    /// This step's conflict pairs with their distances, for LoS events.
    conflict_d: Vec<((u32, u32), f64)>,
    ever_in_conflict: Vec<u64>,
    /// The first flight not yet entered (flights are in order of entry step).
    next_entry: usize,
    surveillance: Surveillance,
    traffic: TrafficStats,
    metrics: EpisodeMetrics,
}

impl Env {
    /// A simulator for `cfg` (validated); call `reset` before stepping.
    pub fn new(cfg: SimConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let si = SiConfig::from_config(&cfg);
        let layout = cfg.obs_layout;
        let surveillance =
            Surveillance::new(nm_to_m(cfg.noise_pos_nm()), kt_to_mps(cfg.noise_vel_kt()));
        Ok(Self {
            cfg,
            si,
            layout,
            airspace: None,
            flights: Vec::new(),
            step: 0,
            over: true,
            positions: Vec::new(),
            active_ids: Vec::new(),
            acted_ids: Vec::new(),
            grid: NeighbourGrid::default(),
            pairs: Vec::new(),
            d_closest_m: Vec::new(),
            best: Vec::new(),
            d_closest_seen_m: Vec::new(),
            bearing_tgt_rad: Vec::new(),
            obs: Vec::new(),
            knn: KnnPass::default(),
            rewards: Vec::new(),
            acted: Vec::new(),
            terminal: Vec::new(),
            flown: Vec::new(),
            flown_cmds: Vec::new(),
            delayed: std::collections::VecDeque::new(),
            changed: Vec::new(),
            progress_m: Vec::new(),
            conflict_pairs: Vec::new(),
            conflict_d: Vec::new(),
            ever_in_conflict: Vec::new(),
            next_entry: 0,
            surveillance,
            traffic: TrafficStats::default(),
            metrics: EpisodeMetrics::default(),
        })
    }

    /// Starts the episode of `seed`: the scenario is a pure function of (seed, config).
    pub fn reset(&mut self, seed: u64) -> Result<(), ScenarioError> {
        let s = Scenario::generate(&self.cfg, seed)?;
        self.reset_to(&s);
        Ok(())
    }

    /// Starts an episode from a given scenario (its flight count replaces the config's).
    pub fn reset_to(&mut self, s: &Scenario) {
        let n = s.flights.len();
        self.cfg.flights = n;
        self.flights.clear();
        self.flights.extend(s.flights.iter().map(|f| Flight {
            pos: f.position,
            vel: velocity(f.speed_mps, f.track_rad),
            speed_mps: f.speed_mps,
            track_rad: wrap_2pi(f.track_rad),
            target: f.target,
            status: if f.entry_step == 0 {
                FlightStatus::Active
            } else {
                FlightStatus::Pending
            },
            flown_m: 0.0,
            planned_m: (f.target - f.position).norm(),
            cmd_track_rad: wrap_2pi(f.track_rad),
            cmd_speed_mps: f.speed_mps,
            entry_step: f.entry_step,
            responding: f.responding,
        }));
        self.next_entry = self
            .flights
            .iter()
            .position(|f| f.status == FlightStatus::Pending)
            .unwrap_or(n);
        self.airspace = Some(s.airspace.clone());
        self.step = 0;
        self.over = false;
        self.positions.clear();
        self.positions.extend(self.flights.iter().map(|f| f.pos));
        self.active_ids.clear();
        self.active_ids
            .extend((0..n as u32).filter(|&i| self.flights[i as usize].is_active()));
        self.acted_ids.clear();
        self.d_closest_m.resize(n, 0.0);
        self.d_closest_seen_m.resize(n, 0.0);
        self.bearing_tgt_rad.resize(n, 0.0);
        self.best.resize(n, [(0.0, 0, 0.0); NUM_SECTORS]);
        self.obs.clear();
        self.obs.resize(n * self.layout.dim(), 0.0);
        self.rewards.clear();
        self.rewards.resize(n, 0.0);
        self.acted.clear();
        self.acted.resize(n, false);
        self.terminal.clear();
        self.terminal.resize(n, false);
        self.changed.clear();
        self.changed.resize(n, false);
        self.progress_m.clear();
        self.progress_m.resize(n, 0.0);
        self.ever_in_conflict.clear();
        self.ever_in_conflict.resize((n * n).div_ceil(64), 0);
        self.delayed.clear();
        self.surveillance
            .reset(ChaCha8Rng::seed_from_u64(s.noise_seed), n);
        self.traffic.clear();
        self.traffic.flights = (self.next_entry) as u32;
        self.traffic.responding_flights = self.flights[..self.next_entry]
            .iter()
            .filter(|f| f.responding)
            .count() as u32;
        self.metrics = EpisodeMetrics {
            min_separation_nm: self.cfg.detection_radius_nm,
            ..Default::default()
        };
        self.surveillance.observe(&self.flights, &self.active_ids);
        self.observe();
        self.over = self.active_ids.is_empty() && self.next_entry == n;
        if self.over {
            self.finish();
        }
    }

    /// The actions (and commands) that take effect this step: those given after the
    /// response delay (none yet in effect means "keep"), "direct" for non-responding
    /// flights, then the exit shield.
    fn flown_actions_of(&mut self, actions: &[u8], commands: &[Option<Command>]) {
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
                let kept = super::shield::keep_inside(self, i, self.flown[i], [direct]);
                self.flown[i] = kept.unwrap_or(direct);
            }
        }
    }

    /// Advances one step. `actions[i]` is flight i's action; done flights ignore theirs.
    ///
    /// # Panics
    /// If the episode is over, `actions` is shorter than the flight count, or an action
    /// is not below `NUM_ACTIONS`: these are caller bugs, not user input.
    pub fn step(&mut self, actions: &[u8]) {
        self.step_commands(actions, &[]);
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
                advance(f, Action::from_index(a), cmd, &si);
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
            let before = (f.target - f.pos).norm();
            f.pos = pos;
            self.progress_m[i] = before - (f.target - f.pos).norm();
            f.flown_m += flown;
        }
        let airspace = self.airspace.as_ref().expect("reset before step");
        self.active_ids.clear();
        for &id in &self.acted_ids {
            let i = id as usize;
            let f = &mut self.flights[i];
            self.positions[i] = f.pos;
            if (f.target - f.pos).norm2() <= si.tol_m * si.tol_m {
                f.status = FlightStatus::Arrived;
                self.terminal[i] = true;
            } else if !airspace.contains(f.pos) {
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
    fn enter_due(&mut self) {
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

    /// docs/model.md#step, steps 4-5: separation, conflicts and reward from the true state; the
    /// observation from what each flight perceives of the others.
    fn observe(&mut self) {
        let si = self.si;
        let n = self.flights.len();
        self.grid.pairs_within(
            &self.positions,
            &self.active_ids,
            si.d_det_m,
            &mut self.pairs,
        );
        self.conflict_pairs.clear();
        self.conflict_d.clear();
        const EMPTY: (f64, u32, f64) = (f64::INFINITY, u32::MAX, 0.0);
        for &i in &self.active_ids {
            self.d_closest_m[i as usize] = si.d_det_m;
            self.d_closest_seen_m[i as usize] = si.d_det_m;
            self.best[i as usize] = [EMPTY; NUM_SECTORS];
        }
        let noisy = self.surveillance.is_on();
        let mut min_sep_m = f64::INFINITY;
        for p in &self.pairs {
            let (i, j, d) = (p.i as usize, p.j as usize, p.d_m);
            min_sep_m = min_sep_m.min(d);
            self.d_closest_m[i] = self.d_closest_m[i].min(d);
            self.d_closest_m[j] = self.d_closest_m[j].min(d);
            if d < si.d_min_m {
                self.conflict_pairs.push((p.i, p.j));
                self.conflict_d.push(((p.i.min(p.j), p.i.max(p.j)), d));
                let bit = i * n + j;
                self.ever_in_conflict[bit / 64] |= 1 << (bit % 64);
            }
            for (own, other) in [(i, j), (j, i)] {
                let fo = &self.flights[own];
                let seen = if noisy {
                    self.surveillance.seen(other).pos
                } else {
                    self.flights[other].pos
                };
                let rel = seen - fo.pos;
                let d_seen = if noisy { rel.norm() } else { d };
                self.d_closest_seen_m[own] = self.d_closest_seen_m[own].min(d_seen);
                // The sector from products with the velocity; atan2 only on a boundary.
                let sector = sector_of_offset(rel, fo.vel, d_seen * fo.speed_mps)
                    .unwrap_or_else(|| sector_of(theta_rad(fo, seen)));
                let slot = &mut self.best[own][sector];
                // Ties broken by id so the grid's pair order cannot change the result.
                if d_seen < slot.0 || (d_seen == slot.0 && (other as u32) < slot.1) {
                    *slot = (d_seen, other as u32, 0.0);
                }
            }
        }
        // The relative bearing of each sector's closest intruder, by the same expression
        // a boundary case classifies with.
        for &id in &self.active_ids {
            let fo = &self.flights[id as usize];
            debug_assert!(
                (fo.vel - velocity(fo.speed_mps, fo.track_rad)).norm() <= 1e-9 * fo.speed_mps,
                "velocity out of step with track and speed: sectors would be misread"
            );
            for slot in self.best[id as usize].iter_mut() {
                if slot.1 != u32::MAX {
                    let seen = if noisy {
                        self.surveillance.seen(slot.1 as usize).pos
                    } else {
                        self.flights[slot.1 as usize].pos
                    };
                    slot.2 = theta_rad(fo, seen);
                }
            }
        }
        self.metrics.simultaneous_conflicts += self.conflict_pairs.len() as u32;
        self.metrics.min_separation_nm = self.metrics.min_separation_nm.min(m_to_nm(min_sep_m));
        self.traffic.update_los(&self.conflict_d, self.step);
        self.rewards_and_observations();
        if let Some(shape) = self.layout.knn_shape() {
            self.knn_observations(shape);
        }
    }

    /// The knn layouts' rows (docs/model.md#knn-layouts): candidates are the detection-range
    /// pairs, intruders are read as perceived (with surveillance noise when it is on).
    fn knn_observations(&mut self, shape: KnnShape) {
        let seen = if self.surveillance.is_on() {
            self.surveillance.seen_all()
        } else {
            &self.flights
        };
        let scene = KnnScene {
            flights: &self.flights,
            seen,
            vertices: self
                .airspace
                .as_ref()
                .expect("reset before observe")
                .vertices(),
            scales: &self.si.scales,
        };
        self.knn.fill(
            &mut self.obs,
            shape,
            &scene,
            &self.active_ids,
            self.pairs.iter().map(|p| (p.i, p.j)),
        );
    }

    /// Each acting flight's reward and each active flight's observation row.
    fn rewards_and_observations(&mut self) {
        let si = self.si;
        let dim = self.layout.dim();
        let k = &self.cfg.reward;
        let airspace = self.airspace.as_ref().expect("reset before observe");
        let noisy = self.surveillance.is_on();
        for &id in &self.acted_ids {
            let i = id as usize;
            let f = &self.flights[i];
            let bearing = bearing_rad(f.pos, f.target);
            self.bearing_tgt_rad[i] = bearing;
            let err = wrap_pi(f.track_rad - bearing).abs();
            let r = step_reward(
                k,
                err,
                self.d_closest_m[i],
                si.d_min_m,
                si.d_alert_m,
                self.terminal[i],
            ) + shaping_reward(
                k,
                self.progress_m[i] / (si.v_max_mps * si.dt_s),
                f.status == FlightStatus::Arrived,
                f.status == FlightStatus::Exited,
            ) - workload_penalty(k, self.changed[i]);
            self.rewards[i] = r as f32;
            if !f.is_active() {
                self.obs[i * dim..(i + 1) * dim].fill(0.0);
            }
        }
        for &id in &self.active_ids {
            let i = id as usize;
            let f = self.flights[i];
            let row = &mut self.obs[i * dim..(i + 1) * dim];
            // A flight that acted has not moved since its reward took the bearing.
            let bearing = if self.acted[i] {
                self.bearing_tgt_rad[i]
            } else {
                bearing_rad(f.pos, f.target)
            };
            let mut contacts = [None; NUM_SECTORS];
            for (c, &(d, j, theta)) in contacts.iter_mut().zip(&self.best[i]) {
                if j != u32::MAX {
                    let g = if noisy {
                        self.surveillance.seen(j as usize)
                    } else {
                        &self.flights[j as usize]
                    };
                    *c = Some(Contact {
                        rel_pos: g.pos - f.pos,
                        rel_vel: g.vel - f.vel,
                        theta_rad: theta,
                        d_m: d,
                        speed_mps: g.speed_mps,
                    });
                }
            }
            let own = OwnView {
                pos: f.pos,
                d_target_m: (f.target - f.pos).norm(),
                bearing_rad: bearing,
                track_rad: f.track_rad,
                speed_mps: f.speed_mps,
                d_closest_m: if noisy {
                    self.d_closest_seen_m[i]
                } else {
                    self.d_closest_m[i]
                },
                vertices: airspace.vertices(),
            };
            write_observation(row, self.layout, &si.scales, &own, &contacts);
        }
    }

    /// Episode-end metrics that need the final state.
    fn finish(&mut self) {
        let m = &mut self.metrics;
        m.aircraft_conflicts = self.ever_in_conflict.iter().map(|w| w.count_ones()).sum();
        m.distance_left_nm = 0.0;
        m.extra_distance_nm = 0.0;
        m.arrived = 0;
        m.exited = 0;
        m.unfinished = 0;
        let t = &mut self.traffic;
        m.los_events = t.events.len() as u32;
        m.los_severity_sum = t.severity_sum(self.si.d_min_m);
        m.flight_hours = t.flight_hours();
        m.flights = t.flights;
        (t.arrived, t.arrived_all, t.exited, t.extra_nm) = (0, 0, 0, 0.0);
        for f in &self.flights {
            match f.status {
                FlightStatus::Active => {
                    m.unfinished += 1;
                    m.distance_left_nm += m_to_nm((f.target - f.pos).norm());
                }
                FlightStatus::Arrived => {
                    m.arrived += 1;
                    t.arrived_all += 1;
                    // The last leg inside the tolerance counts as flown, so a straight
                    // flight shows zero extra distance rather than minus the tolerance.
                    let flown = f.flown_m + (f.target - f.pos).norm();
                    let extra = m_to_nm(flown - f.planned_m);
                    m.extra_distance_nm += extra;
                    if f.responding {
                        t.arrived += 1;
                        t.extra_nm += extra;
                    }
                }
                FlightStatus::Exited => {
                    m.exited += 1;
                    t.exited += 1;
                }
                FlightStatus::Pending => {}
            }
        }
    }

    /// The configuration in force (flight count as of the last reset).
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
    /// The configuration in SI.
    pub fn si(&self) -> &SiConfig {
        &self.si
    }
    /// The observation layout.
    pub fn layout(&self) -> ObsLayout {
        self.layout
    }
    /// Floats per flight observation.
    pub fn obs_dim(&self) -> usize {
        self.layout.dim()
    }
    /// The sector of the current episode.
    pub fn airspace(&self) -> &Airspace {
        self.airspace.as_ref().expect("reset first")
    }
    /// Whether active flight `i` taking action `a` now would leave the sector in the
    /// next step (without arriving first): the one-step look-ahead of an exit shield.
    pub fn would_exit(&self, i: usize, a: u8) -> bool {
        self.would_exit_under(i, Action::from_index(a), None)
    }
    /// `would_exit` for action `a` or the command `cmd` in its place.
    fn would_exit_under(&self, i: usize, a: Action, cmd: Option<Command>) -> bool {
        let f = &self.flights[i];
        let (pos, ..) = advance(f, a, cmd, &self.si);
        let tol = self.si.tol_m;
        (f.target - pos).norm2() > tol * tol && !self.airspace().contains(pos)
    }
    /// All flights, by id (the true state).
    pub fn flights(&self) -> &[Flight] {
        &self.flights
    }
    /// All flights as the others perceive them (the true state plus surveillance noise;
    /// the true state itself when there is none). Policies read intruders from here.
    pub fn seen_flights(&self) -> &[Flight] {
        if self.surveillance.is_on() {
            self.surveillance.seen_all()
        } else {
            &self.flights
        }
    }
    /// The episode's loss-of-separation events and per-flight traffic figures so far
    /// (final once `is_over`).
    pub fn traffic_stats(&self) -> &TrafficStats {
        &self.traffic
    }
    /// Steps taken in this episode.
    pub fn step_count(&self) -> u32 {
        self.step
    }
    /// Whether the episode has ended (every flight done or the step limit reached).
    pub fn is_over(&self) -> bool {
        self.over
    }
    /// Every flight's observation, flat (zeros for done flights).
    pub fn obs_all(&self) -> &[f32] {
        &self.obs
    }
    /// Flight i's observation.
    pub fn obs(&self, i: usize) -> &[f32] {
        let d = self.layout.dim();
        &self.obs[i * d..(i + 1) * d]
    }
    /// Each flight's reward for the last step (0 for flights that did not act).
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
    /// The action each flight flew in the last step: the one given, or "direct" where
    /// the exit shield replaced it.
    pub fn flown_actions(&self) -> &[u8] {
        &self.flown
    }
    /// Whether flight i acted in the last step (it was active before it).
    pub fn acted(&self, i: usize) -> bool {
        self.acted[i]
    }
    /// Whether flight i became done in the last step: its transition is terminal.
    pub fn terminal(&self, i: usize) -> bool {
        self.terminal[i]
    }
    /// Smallest distance from flight i to another active flight, m (capped at d_det).
    pub fn d_closest_m(&self, i: usize) -> f64 {
        self.d_closest_m[i]
    }
    /// Pairs of active flights within the detection radius, as of the last step.
    pub fn neighbour_pairs(&self) -> &[Pair] {
        &self.pairs
    }
    /// Pairs in conflict in the current state.
    pub fn conflict_pairs(&self) -> &[(u32, u32)] {
        &self.conflict_pairs
    }
    /// The episode's metrics so far; final once `is_over`.
    pub fn metrics(&self) -> &EpisodeMetrics {
        &self.metrics
    }
}

#[cfg(test)]
#[path = "env_tests.rs"]
mod tests;

#[cfg(test)]
#[path = "realistic_tests.rs"]
mod realistic_tests;
