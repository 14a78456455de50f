//! Flying episodes for training: a simulator, its stream of scenario seeds, and the
//! transitions each step yields (one per flight that acted). Used the same way by the
//! inline trainer and by every actor process.

use crate::checkpoint::EpisodeInFlight;
use crate::config::SimConfig;
use crate::metrics::EpisodeMetrics;
use crate::sim::{Env, ScenarioError};

/// The scenario seed of training episode `episode` of actor `actor` in a run.
///
/// Bit 63 is always set, so training never flies the small seeds (1, 2, ...) that
/// evaluation uses: the evaluation scenarios are ones the training never saw.
pub fn scenario_seed(run_seed: u64, actor: u32, episode: u64) -> u64 {
    let mut z = run_seed ^ (u64::from(actor) << 40) ^ episode.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    // splitmix64 finaliser: neighbouring inputs give unrelated seeds.
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) | (1 << 63)
}

/// One transition as a step yields it.
#[derive(Debug, Clone, Copy)]
pub struct StepTransition<'a> {
    /// The flight.
    pub flight: usize,
    /// Observation before the step.
    pub obs: &'a [f32],
    /// Action taken.
    pub action: u8,
    /// Reward of the step.
    pub reward: f32,
    /// Observation after the step (zeros when terminal).
    pub next_obs: &'a [f32],
    /// The flight became done in this step.
    pub done: bool,
}

/// A simulator flying consecutive training episodes.
#[derive(Debug, Clone)]
pub struct Rollout {
    env: Env,
    run_seed: u64,
    actor: u32,
    episode: u64,
    prev_obs: Vec<f32>,
    actions: Vec<u8>,
    record: EpisodeInFlight,
}

impl Rollout {
    /// Starts episode `episode` of actor `actor`.
    pub fn new(
        cfg: SimConfig,
        run_seed: u64,
        actor: u32,
        episode: u64,
    ) -> Result<Self, ScenarioError> {
        let env = Env::new(cfg)?;
        let mut r = Self {
            env,
            run_seed,
            actor,
            episode,
            prev_obs: Vec::new(),
            actions: Vec::new(),
            record: EpisodeInFlight::default(),
        };
        r.start_episode()?;
        Ok(r)
    }

    /// Restores episode `episode` part-way through by replaying its recorded actions, so
    /// a resumed run continues from exactly the state it stopped in.
    pub fn resume(
        cfg: SimConfig,
        run_seed: u64,
        actor: u32,
        episode: u64,
        in_flight: &EpisodeInFlight,
    ) -> Result<Self, ScenarioError> {
        let mut r = Self::new(cfg, run_seed, actor, episode)?;
        let n = r.env.flights().len();
        // `%` rather than `is_multiple_of`, which is newer than the crate's MSRV (1.85).
        #[allow(clippy::manual_is_multiple_of)]
        if in_flight.seed != r.record.seed || n == 0 || in_flight.actions.len() % n != 0 {
            return Err(ScenarioError::Invalid {
                path: "checkpoint".into(),
                field: "episode".into(),
                message: "the episode in flight does not match the run's seeds".into(),
            });
        }
        for acts in in_flight.actions.chunks_exact(n) {
            if r.env.is_over() {
                break;
            }
            r.env.step(acts);
        }
        r.record.actions.clone_from(&in_flight.actions);
        r.prev_obs.clear();
        r.prev_obs.extend_from_slice(r.env.obs_all());
        Ok(r)
    }

    fn start_episode(&mut self) -> Result<(), ScenarioError> {
        let seed = scenario_seed(self.run_seed, self.actor, self.episode);
        self.env.reset(seed)?;
        self.record = EpisodeInFlight {
            seed,
            actions: Vec::new(),
        };
        self.prev_obs.clear();
        self.prev_obs.extend_from_slice(self.env.obs_all());
        self.actions.clear();
        self.actions.resize(self.env.flights().len(), 0);
        Ok(())
    }

    /// The simulator (its current state is what the policy should act on).
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// Index of the episode being flown.
    pub fn episode(&self) -> u64 {
        self.episode
    }

    /// The episode in flight, for a checkpoint.
    pub fn in_flight(&self) -> &EpisodeInFlight {
        &self.record
    }

    /// One step: `choose` writes the actions, `emit` receives each acting flight's
    /// transition. Returns the episode's metrics when it ended (the next one has then
    /// already started).
    pub fn step(
        &mut self,
        choose: impl FnOnce(&Env, &mut [u8]),
        mut emit: impl FnMut(StepTransition<'_>),
    ) -> Result<Option<EpisodeMetrics>, ScenarioError> {
        choose(&self.env, &mut self.actions);
        self.env.step(&self.actions);
        self.record.actions.extend_from_slice(&self.actions);
        let d = self.env.obs_dim();
        for i in 0..self.env.flights().len() {
            if !self.env.acted(i) {
                continue;
            }
            emit(StepTransition {
                flight: i,
                obs: &self.prev_obs[i * d..(i + 1) * d],
                action: self.actions[i],
                reward: self.env.rewards()[i],
                next_obs: self.env.obs(i),
                done: self.env.terminal(i),
            });
        }
        if self.env.is_over() {
            let m = self.env.metrics().clone();
            self.episode += 1;
            self.start_episode()?;
            return Ok(Some(m));
        }
        self.prev_obs.copy_from_slice(self.env.obs_all());
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_seeds_avoid_evaluation_seeds_and_differ() {
        let a = scenario_seed(1, 0, 0);
        assert!(a >= 1 << 63);
        assert_ne!(a, scenario_seed(1, 0, 1));
        assert_ne!(a, scenario_seed(1, 1, 0));
        assert_ne!(a, scenario_seed(2, 0, 0));
    }

    #[test]
    fn transitions_chain_and_resume_replays_exactly() {
        let cfg = SimConfig::default();
        let mut r = Rollout::new(cfg.clone(), 9, 0, 0).unwrap();
        let mut k = 0u8;
        let mut last_next: Vec<Vec<f32>> = vec![Vec::new(); 10];
        let mut n = 0;
        for _ in 0..40 {
            r.step(
                |_, a| {
                    for x in a.iter_mut() {
                        k = k.wrapping_add(7);
                        *x = k % 10;
                    }
                },
                |t| {
                    if !last_next[t.flight].is_empty() {
                        assert_eq!(
                            last_next[t.flight], t.obs,
                            "s' of one step is s of the next"
                        );
                    }
                    last_next[t.flight] = t.next_obs.to_vec();
                    n += 1;
                },
            )
            .unwrap();
        }
        assert!(n > 0);
        let back = Rollout::resume(cfg, 9, 0, r.episode(), r.in_flight()).unwrap();
        assert_eq!(back.env().obs_all(), r.env().obs_all());
        assert_eq!(back.env().metrics(), r.env().metrics());
    }
}
