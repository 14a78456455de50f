//! What the examples share: the command line `POSITIONAL... [--set K=V ...]`, the
//! configuration of a preset with those `--set`s on top, and the traffic figures
//! over episodes as `eval` computes them.

// Compiled into each example on its own, and no example uses every method.
#![allow(dead_code)]

use airsep::config::SimConfig;
use airsep::metrics::{EpisodeMetrics, MetricsSummary};
use airsep::policy::Policy;
use airsep::run_config::RunConfig;
use airsep::sim::Env;

/// The traffic figures of `eps` (each from `Env::metrics` after an episode), by `eval`'s
/// own definitions (ratios of totals).
pub struct Traffic {
    summary: MetricsSummary,
    /// LoS events in all episodes.
    pub events: u64,
}

impl Traffic {
    /// The figures of `eps`.
    pub fn of(eps: &[EpisodeMetrics]) -> Self {
        Self {
            summary: MetricsSummary::from_episodes(eps),
            events: eps.iter().map(|m| u64::from(m.los_events)).sum(),
        }
    }

    /// The figures of `policy` flown on seeds 1..=`episodes` of `sim`.
    pub fn flown(sim: &SimConfig, policy: &mut dyn Policy, episodes: u64) -> Self {
        let mut env = Env::new(sim.clone()).expect("config");
        let eps: Vec<EpisodeMetrics> = (1..=episodes)
            .map(|seed| {
                env.reset(seed).expect("scenario");
                airsep::eval::fly_episode(&mut env, policy, |_, _| {});
                *env.metrics()
            })
            .collect();
        Self::of(&eps)
    }

    /// The value of `eval`'s column `name` (e.g. `los_per_flight_hour`).
    pub fn get(&self, name: &str) -> f64 {
        self.summary.value(name).expect("an eval column")
    }
}

/// An example's arguments: the positional ones, then everything after `--set`.
pub struct Args {
    positional: Vec<String>,
    sets: Vec<String>,
}

impl Args {
    /// The process's arguments.
    pub fn from_env() -> Self {
        let mut positional: Vec<String> = std::env::args().skip(1).collect();
        let mut sets = Vec::new();
        if let Some(k) = positional.iter().position(|a| a == "--set") {
            sets = positional.split_off(k)[1..].to_vec();
        }
        Self { positional, sets }
    }

    /// Positional argument `k`, or `default`.
    pub fn get(&self, k: usize, default: &str) -> String {
        self.positional
            .get(k)
            .cloned()
            .unwrap_or_else(|| default.into())
    }

    /// The positional arguments from `k` on.
    pub fn rest(&self, k: usize) -> &[String] {
        self.positional.get(k..).unwrap_or(&[])
    }

    /// The first positional argument as an episode count, or `default`.
    pub fn episodes(&self, default: u64) -> u64 {
        self.positional
            .first()
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    }

    /// The `--set`s given.
    pub fn sets(&self) -> &[String] {
        &self.sets
    }

    /// The configuration of `preset` with the `--set`s on top.
    pub fn config(&self, preset: &str) -> RunConfig {
        let mut all = airsep::preset::overrides(preset).expect("a preset name");
        all.extend(self.sets.iter().cloned());
        RunConfig::load(None, &all).expect("a valid configuration")
    }
}
