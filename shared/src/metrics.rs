//! Episode metrics (SPEC 7, thesis section 3.3) and their means over many episodes.

use serde::{Deserialize, Serialize};

use crate::sim::NUM_ACTIONS;

/// What one episode measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EpisodeMetrics {
    /// Sum over steps of the mean reward of the flights that acted in the step.
    pub reward: f64,
    /// Sum over steps of the pairs in conflict (pair-steps).
    pub simultaneous_conflicts: u32,
    /// Distinct pairs ever in conflict.
    pub aircraft_conflicts: u32,
    /// Smallest distance between two active flights, NM, capped at the detection radius.
    pub min_separation_nm: f64,
    /// Flight-steps whose action changed the track.
    pub turns: u32,
    /// Straight-line NM still to fly for flights not done at the end.
    pub distance_left_nm: f64,
    /// Flown (to the target) minus planned straight-line NM, summed over arrived flights.
    pub extra_distance_nm: f64,
    /// Flights that reached their target.
    pub arrived: u32,
    /// Flights that left the sector elsewhere.
    pub exited: u32,
    /// Flights still flying at the end.
    pub unfinished: u32,
    /// Steps flown.
    pub steps: u32,
    /// Flight-steps per action taken.
    pub action_counts: [u64; NUM_ACTIONS],
}

impl EpisodeMetrics {
    /// No conflict at all in the episode.
    pub fn success(&self) -> bool {
        self.simultaneous_conflicts == 0
    }
}

/// Means over a set of episodes, as `eval` reports them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct MetricsSummary {
    /// Episodes aggregated.
    pub episodes: usize,
    /// Share of conflict-free episodes, percent.
    pub success_rate_pct: f64,
    /// Mean episode reward.
    pub reward: f64,
    /// Mean pair-steps in conflict.
    pub simultaneous_conflicts: f64,
    /// Mean distinct pairs in conflict.
    pub aircraft_conflicts: f64,
    /// Mean minimum separation, NM.
    pub min_separation_nm: f64,
    /// Mean turns.
    pub turns: f64,
    /// Mean distance left, NM.
    pub distance_left_nm: f64,
    /// Mean extra distance, NM.
    pub extra_distance_nm: f64,
    /// Mean arrived flights.
    pub arrived: f64,
    /// Mean exited flights.
    pub exited: f64,
    /// Mean unfinished flights.
    pub unfinished: f64,
    /// Share of flight-steps per action, percent.
    pub actions_pct: [f64; NUM_ACTIONS],
}

impl MetricsSummary {
    /// The means of `eps`; all zeros for an empty slice.
    pub fn from_episodes(eps: &[EpisodeMetrics]) -> Self {
        let n = eps.len();
        if n == 0 {
            return Self::default();
        }
        let mean = |f: &dyn Fn(&EpisodeMetrics) -> f64| eps.iter().map(f).sum::<f64>() / n as f64;
        let mut counts = [0u64; NUM_ACTIONS];
        for e in eps {
            for (c, x) in counts.iter_mut().zip(e.action_counts) {
                *c += x;
            }
        }
        let total: u64 = counts.iter().sum();
        let mut actions_pct = [0.0; NUM_ACTIONS];
        if total > 0 {
            for (p, c) in actions_pct.iter_mut().zip(counts) {
                *p = 100.0 * c as f64 / total as f64;
            }
        }
        Self {
            episodes: n,
            success_rate_pct: 100.0 * eps.iter().filter(|e| e.success()).count() as f64 / n as f64,
            reward: mean(&|e| e.reward),
            simultaneous_conflicts: mean(&|e| e.simultaneous_conflicts as f64),
            aircraft_conflicts: mean(&|e| e.aircraft_conflicts as f64),
            min_separation_nm: mean(&|e| e.min_separation_nm),
            turns: mean(&|e| e.turns as f64),
            distance_left_nm: mean(&|e| e.distance_left_nm),
            extra_distance_nm: mean(&|e| e.extra_distance_nm),
            arrived: mean(&|e| e.arrived as f64),
            exited: mean(&|e| e.exited as f64),
            unfinished: mean(&|e| e.unfinished as f64),
            actions_pct,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_means_and_success_rate() {
        let a = EpisodeMetrics {
            reward: 2.0,
            simultaneous_conflicts: 0,
            action_counts: [3, 1, 0, 0, 0, 0, 0, 0, 0, 0],
            ..Default::default()
        };
        let b = EpisodeMetrics {
            reward: 4.0,
            simultaneous_conflicts: 6,
            aircraft_conflicts: 2,
            action_counts: [0, 0, 4, 0, 0, 0, 0, 0, 0, 0],
            ..Default::default()
        };
        let s = MetricsSummary::from_episodes(&[a, b]);
        assert_eq!(s.success_rate_pct, 50.0);
        assert_eq!(s.reward, 3.0);
        assert_eq!(s.simultaneous_conflicts, 3.0);
        assert_eq!(s.aircraft_conflicts, 1.0);
        assert_eq!(s.actions_pct[0], 37.5);
        assert_eq!(s.actions_pct[2], 50.0);
    }
}
