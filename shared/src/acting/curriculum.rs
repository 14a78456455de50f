//! What the training simulators fly as a run goes on: the reward per flight-hour
//! (`train.reward_per_hour`) and the curriculum over density (`train.curriculum`,
//! `train.curriculum_steps`; docs/model.md, Levers for dense traffic). Evaluation flies
//! `[sim]` as written: these are training's choices, not the scenario's.

use crate::config::SimConfig;
use crate::run_config::{RunConfig, TrainConfig};

/// Densities by run env step: `densities[k]` from `steps[k - 1]` (0 for k = 0) on.
#[derive(Debug, Clone, PartialEq)]
pub struct Curriculum {
    densities: Vec<f64>,
    steps: Vec<u64>,
}

impl Curriculum {
    /// The run's curriculum, if it has one (`RunConfig::validate` checked its shape).
    pub fn of(train: &TrainConfig) -> Option<Self> {
        (!train.curriculum.is_empty()).then(|| Self {
            densities: train.curriculum.clone(),
            steps: train.curriculum_steps.clone(),
        })
    }

    /// The density an episode starting at run env step `env_steps` flies.
    pub fn density_at(&self, env_steps: u64) -> f64 {
        let passed = self.steps.iter().take_while(|&&s| env_steps >= s).count();
        self.densities[passed.min(self.densities.len() - 1)]
    }
}

/// The simulator configuration a training episode starting at run env step
/// `env_steps` flies: `[sim]` with the reward per flight-hour and the curriculum's
/// density when those are on, else `[sim]` unchanged.
pub fn training_sim(config: &RunConfig, env_steps: u64) -> SimConfig {
    let mut sim = config.sim.clone();
    if config.train.reward_per_hour {
        sim.reward = crate::reward::per_flight_hour(&sim.reward, sim.dt_s);
    }
    if let Some(c) = Curriculum::of(&config.train) {
        sim.density = Some(c.density_at(env_steps));
    }
    sim
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_density_follows_the_schedule() {
        let train = TrainConfig {
            curriculum: vec![5.0, 15.0, 25.0],
            curriculum_steps: vec![1000, 5000],
            ..TrainConfig::default()
        };
        let c = Curriculum::of(&train).unwrap();
        let at: Vec<f64> = [0, 999, 1000, 4999, 5000, u64::MAX]
            .iter()
            .map(|&s| c.density_at(s))
            .collect();
        assert_eq!(at, [5.0, 5.0, 15.0, 15.0, 25.0, 25.0]);
        assert!(Curriculum::of(&TrainConfig::default()).is_none());
    }

    #[test]
    fn off_by_default_the_training_sim_is_the_config_sim() {
        let c = RunConfig::default();
        assert_eq!(training_sim(&c, 123), c.sim);
        let mut per_hour = c.clone();
        per_hour.train.reward_per_hour = true;
        let sim = training_sim(&per_hour, 0);
        let want = c.sim.reward.k_conflict * 5.0 / 3600.0;
        assert!((sim.reward.k_conflict - want).abs() < 1e-12 * want);
        assert_eq!(sim.reward.k_arrive, c.sim.reward.k_arrive);
    }
}
