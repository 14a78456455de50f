//! One episode of the simulator: the step of SPEC 3, with observation, reward and metrics.

use super::airspace::Airspace;
use super::scenario::{Scenario, ScenarioError};
use super::spatial::{NeighbourGrid, Pair};
use crate::config::{ConfigError, SimConfig};
use crate::geometry::{Vec2, bearing_rad, velocity};
use crate::metrics::EpisodeMetrics;
use crate::obs::{
    NUM_SECTORS, ObsLayout, ObsScales, SECTOR_FEATURES, THESIS35_DIM, boundary_distances,
    sector_of, write_boundary_row, write_empty_row, write_own_row, write_sector_row,
};
use crate::reward::{shaping_reward, step_reward, workload_penalty};
use crate::sim::action::{Action, NUM_ACTIONS};
use crate::units::{kt_to_mps, m_to_nm, nm_to_m, wrap_2pi, wrap_pi};

/// Where a flight is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FlightStatus {
    /// Flying in the sector.
    Active,
    /// Reached its target within the tolerance.
    Arrived,
    /// Left the sector elsewhere.
    Exited,
}

/// A flight's state, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flight {
    /// Position, m.
    pub pos: Vec2,
    /// Velocity, m/s (kept in step with speed and track).
    pub vel: Vec2,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Compass track, rad in [0, 2pi).
    pub track_rad: f64,
    /// Exit point, m.
    pub target: Vec2,
    /// Life state.
    pub status: FlightStatus,
    /// Distance flown so far, m.
    pub flown_m: f64,
    /// Straight-line distance from start to target, m.
    pub planned_m: f64,
}

impl Flight {
    /// Whether the flight still takes part.
    #[inline]
    pub fn is_active(&self) -> bool {
        self.status == FlightStatus::Active
    }
}

/// The configuration in SI, converted once.
#[derive(Debug, Clone, Copy)]
pub struct SiConfig {
    /// Time step, s.
    pub dt_s: f64,
    /// Minimum separation, m.
    pub d_min_m: f64,
    /// Alert distance, m.
    pub d_alert_m: f64,
    /// Detection radius, m.
    pub d_det_m: f64,
    /// Slowest speed, m/s.
    pub v_min_mps: f64,
    /// Fastest speed, m/s.
    pub v_max_mps: f64,
    /// Turn increment, rad.
    pub turn_step_rad: f64,
    /// Speed increment, m/s.
    pub speed_step_mps: f64,
    /// Arrival tolerance, m.
    pub tol_m: f64,
    /// Observation scales.
    pub scales: ObsScales,
}

impl SiConfig {
    /// The SI form of a configuration.
    pub fn from_config(c: &SimConfig) -> Self {
        let scales = ObsScales {
            d_min_m: nm_to_m(c.min_separation_nm),
            d_det_m: nm_to_m(c.detection_radius_nm),
            v_min_mps: kt_to_mps(c.min_speed_kt),
            v_max_mps: kt_to_mps(c.max_speed_kt),
            tcpa_cap_s: c.tcpa_cap_min * 60.0,
        };
        Self {
            dt_s: c.dt_s,
            d_min_m: scales.d_min_m,
            d_alert_m: nm_to_m(c.alert_distance_nm),
            d_det_m: scales.d_det_m,
            v_min_mps: scales.v_min_mps,
            v_max_mps: scales.v_max_mps,
            turn_step_rad: c.turn_step_deg.to_radians(),
            speed_step_mps: kt_to_mps(c.speed_step_kt),
            tol_m: nm_to_m(c.arrival_tolerance_nm()),
            scales,
        }
    }
}

/// A track change below this (rad) is float noise, not a turn.
const TURN_EPS_RAD: f64 = 1e-6;

/// Track and speed of flight `f` after action `a` (turns and speed changes are
/// instantaneous, SPEC 5).
fn steer(f: &Flight, a: Action, si: &SiConfig) -> (f64, f64) {
    let (track, speed) = (f.track_rad, f.speed_mps);
    match a {
        Action::Keep => (track, speed),
        Action::Direct => (bearing_rad(f.pos, f.target), speed),
        Action::Right(k) => (wrap_2pi(track + k as f64 * si.turn_step_rad), speed),
        Action::Left(k) => (wrap_2pi(track - k as f64 * si.turn_step_rad), speed),
        Action::Faster => (track, (speed + si.speed_step_mps).min(si.v_max_mps)),
        Action::Slower => (track, (speed - si.speed_step_mps).max(si.v_min_mps)),
    }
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
    active_ids: Vec<u32>,
    grid: NeighbourGrid,
    pairs: Vec<Pair>,
    d_closest_m: Vec<f64>,
    /// Per flight and sector: (distance, intruder, theta) of the closest intruder.
    best: Vec<[(f64, u32, f64); NUM_SECTORS]>,
    obs: Vec<f32>,
    rewards: Vec<f32>,
    acted: Vec<bool>,
    terminal: Vec<bool>,
    /// The actions flown in the last step: as given, or "direct" where the exit shield
    /// (`SimConfig::exit_shield`) replaced one.
    flown: Vec<u8>,
    /// Whether flight i's last action changed its track or speed.
    changed: Vec<bool>,
    /// Each flight's distance-to-target reduction in the last step, m.
    progress_m: Vec<f64>,
    conflict_pairs: Vec<(u32, u32)>,
    ever_in_conflict: Vec<u64>,
    metrics: EpisodeMetrics,
}

impl Env {
    /// A simulator for `cfg` (validated); call `reset` before stepping.
    pub fn new(cfg: SimConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let si = SiConfig::from_config(&cfg);
        let layout = cfg.obs_layout;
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
            grid: NeighbourGrid::default(),
            pairs: Vec::new(),
            d_closest_m: Vec::new(),
            best: Vec::new(),
            obs: Vec::new(),
            rewards: Vec::new(),
            acted: Vec::new(),
            terminal: Vec::new(),
            flown: Vec::new(),
            changed: Vec::new(),
            progress_m: Vec::new(),
            conflict_pairs: Vec::new(),
            ever_in_conflict: Vec::new(),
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
            status: FlightStatus::Active,
            flown_m: 0.0,
            planned_m: (f.target - f.position).norm(),
        }));
        self.airspace = Some(s.airspace.clone());
        self.step = 0;
        self.over = false;
        self.positions.resize(n, Vec2::default());
        self.d_closest_m.resize(n, 0.0);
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
        self.metrics = EpisodeMetrics {
            min_separation_nm: self.cfg.detection_radius_nm,
            ..Default::default()
        };
        self.observe();
        self.over = self.flights.iter().all(|f| !f.is_active());
        if self.over {
            self.finish();
        }
    }

    /// Advances one step. `actions[i]` is flight i's action; done flights ignore theirs.
    ///
    /// # Panics
    /// If the episode is over, `actions` is shorter than the flight count, or an action
    /// is not below `NUM_ACTIONS`: these are caller bugs, not user input.
    pub fn step(&mut self, actions: &[u8]) {
        assert!(!self.over, "Env::step after the episode ended; call reset");
        assert!(actions.len() >= self.flights.len(), "one action per flight");
        let si = self.si;
        let mut acted_count = 0usize;
        self.flown.clear();
        self.flown.extend_from_slice(&actions[..self.flights.len()]);
        if self.cfg.exit_shield {
            let direct = Action::Direct.index();
            for i in 0..self.flights.len() {
                if self.flights[i].is_active() {
                    let kept = super::shield::keep_inside(self, i, self.flown[i], [direct]);
                    self.flown[i] = kept.unwrap_or(direct);
                }
            }
        }
        for (i, f) in self.flights.iter_mut().enumerate() {
            self.acted[i] = f.is_active();
            self.terminal[i] = false;
            self.changed[i] = false;
            self.rewards[i] = 0.0;
            if !f.is_active() {
                continue;
            }
            acted_count += 1;
            let a = self.flown[i];
            assert!((a as usize) < NUM_ACTIONS, "action {a} out of range");
            self.metrics.action_counts[a as usize] += 1;
            let old_track = f.track_rad;
            let old_speed = f.speed_mps;
            (f.track_rad, f.speed_mps) = steer(f, Action::from_index(a), &si);
            let turned = wrap_pi(f.track_rad - old_track).abs() > TURN_EPS_RAD;
            if turned {
                self.metrics.turns += 1;
            }
            self.changed[i] = turned || f.speed_mps != old_speed;
            if f.track_rad != old_track || f.speed_mps != old_speed {
                f.vel = velocity(f.speed_mps, f.track_rad);
            }
            let before = (f.target - f.pos).norm();
            f.pos = f.pos + f.vel * si.dt_s;
            self.progress_m[i] = before - (f.target - f.pos).norm();
            f.flown_m += f.speed_mps * si.dt_s;
        }
        let airspace = self.airspace.as_ref().expect("reset before step");
        for (i, f) in self.flights.iter_mut().enumerate() {
            if !self.acted[i] {
                continue;
            }
            if (f.target - f.pos).norm2() <= si.tol_m * si.tol_m {
                f.status = FlightStatus::Arrived;
                self.terminal[i] = true;
            } else if !airspace.contains(f.pos) {
                f.status = FlightStatus::Exited;
                self.terminal[i] = true;
            }
        }
        self.step += 1;
        self.observe();
        if acted_count > 0 {
            let sum: f64 = self.rewards.iter().map(|&r| r as f64).sum();
            self.metrics.reward += sum / acted_count as f64;
        }
        self.metrics.steps = self.step;
        let all_done = self.flights.iter().all(|f| !f.is_active());
        if all_done || self.step >= self.cfg.max_steps {
            self.over = true;
            self.finish();
        }
    }

    /// SPEC 3 steps 4-5: separation, conflicts, observation and reward.
    fn observe(&mut self) {
        let si = self.si;
        let n = self.flights.len();
        self.active_ids.clear();
        for (i, f) in self.flights.iter().enumerate() {
            self.positions[i] = f.pos;
            if f.is_active() {
                self.active_ids.push(i as u32);
            }
        }
        self.grid.pairs_within(
            &self.positions,
            &self.active_ids,
            si.d_det_m,
            &mut self.pairs,
        );
        self.conflict_pairs.clear();
        const EMPTY: (f64, u32, f64) = (f64::INFINITY, u32::MAX, 0.0);
        for &i in &self.active_ids {
            self.d_closest_m[i as usize] = si.d_det_m;
            self.best[i as usize] = [EMPTY; NUM_SECTORS];
        }
        let mut min_sep_m = f64::INFINITY;
        for p in &self.pairs {
            let (i, j, d) = (p.i as usize, p.j as usize, p.d_m);
            min_sep_m = min_sep_m.min(d);
            self.d_closest_m[i] = self.d_closest_m[i].min(d);
            self.d_closest_m[j] = self.d_closest_m[j].min(d);
            if d < si.d_min_m {
                self.conflict_pairs.push((p.i, p.j));
                let bit = i * n + j;
                self.ever_in_conflict[bit / 64] |= 1 << (bit % 64);
            }
            for (own, other) in [(i, j), (j, i)] {
                let fo = &self.flights[own];
                let theta = wrap_pi(bearing_rad(fo.pos, self.flights[other].pos) - fo.track_rad);
                let slot = &mut self.best[own][sector_of(theta)];
                // Ties broken by id so the grid's pair order cannot change the result.
                if d < slot.0 || (d == slot.0 && (other as u32) < slot.1) {
                    *slot = (d, other as u32, theta);
                }
            }
        }
        self.metrics.simultaneous_conflicts += self.conflict_pairs.len() as u32;
        self.metrics.min_separation_nm = self.metrics.min_separation_nm.min(m_to_nm(min_sep_m));

        let dim = self.layout.dim();
        let k = self.cfg.reward.clone();
        for i in 0..n {
            let f = self.flights[i];
            let row = &mut self.obs[i * dim..(i + 1) * dim];
            let bearing = bearing_rad(f.pos, f.target);
            if self.acted[i] {
                let err = wrap_pi(f.track_rad - bearing).abs();
                let r = step_reward(
                    &k,
                    err,
                    self.d_closest_m[i],
                    si.d_min_m,
                    si.d_alert_m,
                    self.terminal[i],
                ) + shaping_reward(
                    &k,
                    self.progress_m[i] / (si.v_max_mps * si.dt_s),
                    f.status == FlightStatus::Arrived,
                    f.status == FlightStatus::Exited,
                ) - workload_penalty(&k, self.changed[i]);
                self.rewards[i] = r as f32;
            }
            if !f.is_active() {
                row.fill(0.0);
                continue;
            }
            for (s, &(d, j, theta)) in self.best[i].iter().enumerate() {
                let out = &mut row[s * SECTOR_FEATURES..(s + 1) * SECTOR_FEATURES];
                if j == u32::MAX {
                    write_empty_row(out, &si.scales, s);
                } else {
                    let g = &self.flights[j as usize];
                    write_sector_row(
                        out,
                        &si.scales,
                        g.pos - f.pos,
                        g.vel - f.vel,
                        theta,
                        d,
                        f.speed_mps,
                        g.speed_mps,
                    );
                }
            }
            let d_target = (f.target - f.pos).norm();
            write_own_row(
                &mut row[NUM_SECTORS * SECTOR_FEATURES..THESIS35_DIM],
                &si.scales,
                d_target,
                self.d_closest_m[i],
                f.track_rad,
                bearing,
                f.speed_mps,
            );
            if self.layout == ObsLayout::Boundary40 {
                let airspace = self.airspace.as_ref().expect("reset before observe");
                let (d_exit, d_edge) = boundary_distances(
                    airspace.vertices(),
                    f.pos,
                    crate::geometry::Vec2::from_compass(f.track_rad),
                );
                write_boundary_row(
                    &mut row[THESIS35_DIM..],
                    &si.scales,
                    wrap_pi(f.track_rad - bearing),
                    d_exit,
                    d_target,
                    d_edge,
                );
            }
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
        for f in &self.flights {
            match f.status {
                FlightStatus::Active => {
                    m.unfinished += 1;
                    m.distance_left_nm += m_to_nm((f.target - f.pos).norm());
                }
                FlightStatus::Arrived => {
                    m.arrived += 1;
                    // The last leg inside the tolerance counts as flown, so a straight
                    // flight shows zero extra distance rather than minus the tolerance.
                    let flown = f.flown_m + (f.target - f.pos).norm();
                    m.extra_distance_nm += m_to_nm(flown - f.planned_m);
                }
                FlightStatus::Exited => m.exited += 1,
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
        let f = &self.flights[i];
        let (track, speed) = steer(f, Action::from_index(a), &self.si);
        let pos = f.pos + velocity(speed, track) * self.si.dt_s;
        let tol = self.si.tol_m;
        (f.target - pos).norm2() > tol * tol && !self.airspace().contains(pos)
    }
    /// All flights, by id.
    pub fn flights(&self) -> &[Flight] {
        &self.flights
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
