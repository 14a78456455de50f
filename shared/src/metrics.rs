//! Episode metrics (docs/model.md, Metrics; thesis section 3.3): the one record an episode
//! fills, the column table every output is drawn from, and summaries over many episodes.
//!
//! [`EpisodeMetrics`] is the only definition of what an episode measured: the simulator
//! fills it, the IPC [`EpisodeReport`](crate::ipc::EpisodeReport) carries it unchanged,
//! and [`COLUMNS`] says how each metric appears in metrics.csv, TensorBoard, the eval
//! table, the eval JSON and the sweep tables. Adding a metric is a field here plus a row
//! in `columns.rs`.

mod columns;

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::sim::NUM_ACTIONS;

pub use columns::{Aggregate, COLUMNS, Column, MEAN, Report, column};

/// What one episode measured.
///
/// Plain `#[repr(C)]` data so it crosses shared memory as it is: 8-byte fields first,
/// then 4-byte ones, `_pad` keeping the 4-byte count even (the layout test in
/// `ipc::messages` checks there are no hidden bytes). A new 4-byte field takes the place
/// of `_pad`, or a second 4-byte field comes with it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default, ZeroCopySend)]
#[type_name("airsep::EpisodeMetrics/v2")]
pub struct EpisodeMetrics {
    /// Sum over steps of the mean reward of the flights that acted in the step.
    pub reward: f64,
    /// Smallest distance between two active flights, NM, capped at the detection radius.
    pub min_separation_nm: f64,
    /// Straight-line NM still to fly for flights not done at the end.
    pub distance_left_nm: f64,
    /// Flown (to the target) minus planned straight-line NM, summed over arrived flights.
    pub extra_distance_nm: f64,
    /// Flight-hours flown (active flights x dt).
    pub flight_hours: f64,
    /// Sum over loss-of-separation events of 1 - (the event's smallest distance) / d_min.
    pub los_severity_sum: f64,
    /// Flight-steps per action taken.
    pub action_counts: [u64; NUM_ACTIONS],
    /// Sum over steps of the pairs in conflict (pair-steps).
    pub simultaneous_conflicts: u32,
    /// Distinct pairs of flights ever in conflict.
    pub aircraft_conflicts: u32,
    /// Flight-steps whose action changed the track.
    pub turns: u32,
    /// Flights that reached their target.
    pub arrived: u32,
    /// Flights that left the sector elsewhere.
    pub exited: u32,
    /// Flights still flying at the end.
    pub unfinished: u32,
    /// Steps flown.
    pub steps: u32,
    /// Loss-of-separation events: a pair entering LoS (again after it separated).
    pub los_events: u32,
    /// Flights that took part (entered the sector).
    pub flights: u32,
    /// LoS events between pairs that had none under `none` on the same scenario (set by
    /// paired evaluation; 0 otherwise).
    pub dep_new_events: u32,
    /// LoS events under `none` on the same scenario (set by paired evaluation).
    pub dep_none_events: u32,
    /// Explicit padding so the layout has no hidden bytes; always 0.
    #[serde(skip)]
    pub _pad: u32,
}

impl EpisodeMetrics {
    /// No conflict at all in the episode.
    pub fn success(&self) -> bool {
        self.simultaneous_conflicts == 0
    }
}

/// A summary over a set of episodes: one value per [`COLUMNS`] entry, aggregated as the
/// column says (a mean over episodes or a ratio of totals).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsSummary {
    /// Episodes aggregated.
    pub episodes: usize,
    values: Vec<f64>,
}

impl MetricsSummary {
    /// The summary of `eps`; all zeros for an empty slice.
    pub fn from_episodes(eps: &[EpisodeMetrics]) -> Self {
        let values = COLUMNS
            .iter()
            .map(|c| c.aggregate.over(c.episode, eps))
            .collect();
        Self {
            episodes: eps.len(),
            values,
        }
    }

    /// The values, in [`COLUMNS`] order.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The value of the column whose `summary_name` is `name`.
    pub fn value(&self, name: &str) -> Option<f64> {
        COLUMNS
            .iter()
            .position(|c| c.summary_name == name)
            .map(|k| self.values[k])
    }

    /// The columns of `report` kind with their values, in table order.
    pub fn of_kind(&self, report: Report) -> impl Iterator<Item = (&'static Column, f64)> + '_ {
        COLUMNS
            .iter()
            .zip(&self.values)
            .filter(move |(c, _)| c.report == report)
            .map(|(c, v)| (c, *v))
    }
}

#[cfg(test)]
mod tests;
