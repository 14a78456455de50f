//! One episode of the simulator: the step of docs/model.md#step, with observation, reward and
//! metrics, and the realistic-traffic mechanics (docs/model.md, Realistic traffic):
//! bank dynamics, response delay, continuous entries, surveillance noise, non-responding
//! flights and loss-of-separation events.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::airspace::Airspace;
use super::dynamics::{Command, UnitCache};
use super::inner_disk::InnerDisk;
use super::los::TrafficStats;
use super::noise::Surveillance;
use super::scenario::{Scenario, ScenarioError};
use super::spatial::{NeighbourGrid, Pair};
use crate::config::{ConfigError, SimConfig};
use crate::geometry::{Vec2, velocity};
use crate::metrics::EpisodeMetrics;
use crate::obs::BoundaryEdges;
use crate::obs::knn::KnnPass;
use crate::obs::{NUM_SECTORS, ObsLayout, SECTOR_FEATURES, write_empty_row};
use crate::sim::action::Action;
use crate::units::{kt_to_mps, m_to_nm, nm_to_m, wrap_2pi};

mod motion;
use motion::advance;
mod bearings;
#[cfg(target_arch = "x86_64")]
mod lanes;
mod observe;
mod rows;
mod sightings;
pub(crate) use sightings::Simd;

pub use super::flight::{Flight, FlightStatus};
pub use super::si_config::SiConfig;

/// A track change below this (rad) is float noise, not a turn.
pub(super) const TURN_EPS_RAD: f64 = 1e-6;

/// The most an `Env` may be aligned to: Python's allocator, where pyo3 places the Python
/// package's `Simulator` (an `Env` inline), guarantees 16 bytes, and an over-aligned field
/// would fault its aligned loads there. SIMD constants belong behind a `Box`.
pub const MAX_ALIGN: usize = 16;
const _: () = assert!(std::mem::align_of::<Env>() <= MAX_ALIGN);

/// The simulator: one episode at a time, reused across resets without reallocating.
#[derive(Debug, Clone)]
pub struct Env {
    cfg: SimConfig,
    si: SiConfig,
    layout: ObsLayout,
    airspace: Option<Airspace>,
    /// A disk surely inside `airspace`: the exit test skips the edges for flights in it.
    inner: InnerDisk,
    /// The sector's edges, for the boundary40 and knn rows.
    edges: BoundaryEdges,
    flights: Vec<Flight>,
    step: u32,
    over: bool,
    positions: Vec<Vec2>,
    /// Active flights, ascending; only they (and those just done) cost work per step.
    active_ids: Vec<u32>,
    /// Flights that acted in the last step, ascending.
    acted_ids: Vec<u32>,
    /// The neighbour search, and this step's pairs within detection range (`pairs()`).
    grid: NeighbourGrid,
    /// The sector of each sighting of the grid's pairs, classified before the pair loop.
    sightings: sightings::Sightings,
    d_closest_m: Vec<f64>,
    /// Per flight and sector: the closest intruder as seen (`observe::Winner`: distance, id).
    best: Vec<[observe::Winner; NUM_SECTORS]>,
    /// Per flight: the closest intruder as seen (differs from `d_closest_m` under noise).
    d_closest_seen_m: Vec<f64>,
    /// Each sector's empty-row filler, written once here rather than once a row (two
    /// divisions each, for five constants of the configuration).
    empty_rows: [[f32; SECTOR_FEATURES]; NUM_SECTORS],
    /// Per flight: its distance to its target, m, `(target - pos).norm()` kept as it
    /// moves: one square root a flight and step, where the step's progress and the
    /// observation took three of the same.
    d_target_m: Vec<f64>,
    /// Per flight: the bearing to its target as of its last reward, rad.
    bearing_tgt_rad: Vec<f64>,
    /// Whether each acting flight's track is on its bearing to the target, as
    /// `bearings::bearings` found it this step (`ON`, `OFF` or `UNSURE`).
    on_track: Vec<u8>,
    /// This step's filled sector rows, written after the walk over the sectors.
    filled: Vec<rows::FilledRow>,
    obs: Vec<f32>,
    /// Whether steps write `obs` (`set_observing`): a rule-based policy never reads it.
    observing: bool,
    /// Whether `obs` is out of date: a step skipped it, and none has written it since.
    obs_stale: bool,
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
    /// Each flight's straight-leg direction under bank dynamics, kept between steps.
    unit_track: Vec<UnitCache>,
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
        let mut empty_rows = [[0.0; SECTOR_FEATURES]; NUM_SECTORS];
        for (s, row) in empty_rows.iter_mut().enumerate() {
            write_empty_row(row, &si.scales, s);
        }
        Ok(Self {
            cfg,
            si,
            layout,
            airspace: None,
            inner: InnerDisk::default(),
            edges: BoundaryEdges::default(),
            flights: Vec::new(),
            step: 0,
            over: true,
            positions: Vec::new(),
            active_ids: Vec::new(),
            acted_ids: Vec::new(),
            grid: NeighbourGrid::default(),
            sightings: sightings::Sightings::default(),
            d_closest_m: Vec::new(),
            best: Vec::new(),
            d_closest_seen_m: Vec::new(),
            empty_rows,
            d_target_m: Vec::new(),
            bearing_tgt_rad: Vec::new(),
            on_track: Vec::new(),
            filled: Vec::new(),
            obs: Vec::new(),
            observing: true,
            obs_stale: false,
            knn: KnnPass::default(),
            rewards: Vec::new(),
            acted: Vec::new(),
            terminal: Vec::new(),
            flown: Vec::new(),
            flown_cmds: Vec::new(),
            delayed: std::collections::VecDeque::new(),
            changed: Vec::new(),
            progress_m: Vec::new(),
            unit_track: Vec::new(),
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
        self.inner = InnerDisk::of(&s.airspace);
        self.edges = BoundaryEdges::of(s.airspace.vertices());
        self.step = 0;
        self.over = false;
        self.positions.clear();
        self.positions.extend(self.flights.iter().map(|f| f.pos));
        // The planned distance is the same expression of the same position.
        self.d_target_m.clear();
        self.d_target_m
            .extend(self.flights.iter().map(|f| f.planned_m));
        self.active_ids.clear();
        self.active_ids
            .extend((0..n as u32).filter(|&i| self.flights[i as usize].is_active()));
        self.acted_ids.clear();
        self.d_closest_m.resize(n, 0.0);
        self.d_closest_seen_m.resize(n, 0.0);
        self.bearing_tgt_rad.resize(n, 0.0);
        self.on_track.resize(n, bearings::UNSURE);
        self.best.resize(n, [observe::NO_WINNER; NUM_SECTORS]);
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
        self.unit_track.clear();
        self.unit_track.resize(n, UnitCache::default());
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

    /// Advances one step. `actions[i]` is flight i's action; done flights ignore theirs.
    ///
    /// # Panics
    /// If the episode is over, `actions` is shorter than the flight count, or an action
    /// is not below `NUM_ACTIONS`: these are caller bugs, not user input.
    pub fn step(&mut self, actions: &[u8]) {
        self.step_commands(actions, &[]);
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
        // A copy of the flight's cache: a look-ahead must not change the state.
        let mut unit = self.unit_track[i];
        let (pos, ..) = advance(f, a, cmd, &self.si, &mut unit);
        let tol = self.si.tol_m;
        (f.target - pos).norm2() > tol * tol
            && !(self.inner.surely_inside(pos) || self.airspace().contains(pos))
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
    ///
    /// # Panics
    /// If the last step or reset skipped the observations (`set_observing(false)`).
    pub fn obs_all(&self) -> &[f32] {
        self.check_fresh();
        &self.obs
    }
    /// Flight i's observation.
    ///
    /// # Panics
    /// As `obs_all`.
    pub fn obs(&self, i: usize) -> &[f32] {
        self.check_fresh();
        let d = self.layout.dim();
        &self.obs[i * d..(i + 1) * d]
    }
    /// Whether the next steps and resets write the observations (on from `new`). A policy
    /// that never reads them (the rule-based ones) flies the same episode without them:
    /// flights, pairs, rewards and metrics keep every bit, and at realistic densities the
    /// observation is most of a step's cost. `obs` and `obs_all` refuse to answer until a
    /// step or reset has written them again.
    pub fn set_observing(&mut self, on: bool) {
        self.observing = on;
    }
    /// `obs_all`'s guard: observations skipped are not to be read as if current.
    fn check_fresh(&self) {
        assert!(
            !self.obs_stale,
            "observations were skipped (Env::set_observing(false)); turn them on and step or reset first"
        );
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
        self.grid.pairs()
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
mod tests;

#[cfg(test)]
mod observing_tests;
#[cfg(test)]
mod realistic_tests;
