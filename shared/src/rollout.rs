//! Flying episodes for training: a simulator, its stream of scenario seeds, and the
//! transitions each step yields (one per flight that acted, or with n-step returns one
//! per flight once n steps of it are known). Used the same way by the inline trainer
//! and by every actor process.

use crate::config::SimConfig;
use crate::dqn::{DqnConfig, NStep, Transition};
use crate::metrics::EpisodeMetrics;
use crate::sim::dynamics::Command;
use crate::sim::{Env, ScenarioError};
use crate::training::EpisodeInFlight;

/// How transitions accumulate rewards: over `n_step` steps discounted by `gamma`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Returns {
    /// Steps per return (1: plain one-step transitions).
    pub n_step: usize,
    /// Discount between the summed rewards.
    pub gamma: f32,
}

impl Returns {
    /// Plain one-step transitions.
    pub const ONE_STEP: Returns = Returns {
        n_step: 1,
        gamma: 1.0,
    };

    /// The returns a DQN configuration learns from.
    pub fn of(dqn: &DqnConfig) -> Self {
        Self {
            n_step: dqn.n_step,
            gamma: dqn.gamma as f32,
        }
    }
}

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

/// One transition as a step yields it: whose, and what replay stores.
#[derive(Debug, Clone, Copy)]
pub struct StepTransition<'a> {
    /// The flight.
    pub flight: usize,
    /// Its transition (`horizon` steps long under n-step returns).
    pub transition: Transition<'a>,
}

/// What the chooser of one step writes ([`Rollout::step_with`]).
#[derive(Debug)]
pub struct Choice<'a> {
    /// One action per flight (the previous step's, until written).
    pub actions: &'a mut [u8],
    /// Continuous commands flown in place of the actions where given
    /// (`Env::step_commands`): empty (none) or one per flight. Empty on entry.
    pub commands: &'a mut Vec<Option<Command>>,
    /// Added to each flight's reward of this step before the n-step returns accumulate
    /// it (a residual's correction cost): empty (nothing) or one per flight. Empty on entry.
    pub reward_offsets: &'a mut Vec<f32>,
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
    commands: Vec<Option<Command>>,
    reward_offsets: Vec<f32>,
    /// Subtracted from a flight's reward for each pair it enters a loss of separation
    /// with (`train.los_entry_penalty`; 0: off).
    los_entry_penalty: f32,
    /// Per flight: the pairs it entered LoS with this step.
    los_entries: Vec<u16>,
    record: EpisodeInFlight,
    nstep: NStep,
}

impl Rollout {
    /// Starts episode `episode` of actor `actor`.
    pub fn new(
        cfg: SimConfig,
        returns: Returns,
        run_seed: u64,
        actor: u32,
        episode: u64,
    ) -> Result<Self, ScenarioError> {
        let env = Env::new(cfg)?;
        let nstep = NStep::new(returns.n_step, returns.gamma, env.obs_dim()).map_err(|e| {
            ScenarioError::Invalid {
                path: "config".into(),
                field: "dqn.n_step".into(),
                message: e.to_string(),
            }
        })?;
        let mut r = Self {
            env,
            run_seed,
            actor,
            episode,
            prev_obs: Vec::new(),
            actions: Vec::new(),
            commands: Vec::new(),
            reward_offsets: Vec::new(),
            los_entry_penalty: 0.0,
            los_entries: Vec::new(),
            record: EpisodeInFlight::default(),
            nstep,
        };
        r.start_episode()?;
        Ok(r)
    }

    /// Restores episode `episode` part-way through by replaying its recorded actions, so
    /// a resumed run continues from exactly the state it stopped in (the n-step
    /// accumulators refill; the transitions they complete were stored before the stop).
    pub fn resume(
        cfg: SimConfig,
        returns: Returns,
        run_seed: u64,
        actor: u32,
        episode: u64,
        in_flight: &EpisodeInFlight,
    ) -> Result<Self, ScenarioError> {
        let mut r = Self::new(cfg, returns, run_seed, actor, episode)?;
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
        let mut recorded = in_flight.commands.iter().peekable();
        for (step, acts) in in_flight.actions.chunks_exact(n).enumerate() {
            if r.env.is_over() {
                break;
            }
            r.actions.copy_from_slice(acts);
            r.commands.clear();
            let step_end = ((step + 1) * n) as u64;
            while let Some(&&(at, track_rad, speed_mps)) = recorded.peek() {
                if at >= step_end {
                    break;
                }
                r.commands.resize(n, None);
                r.commands[(at % n as u64) as usize] = Some(Command {
                    track_rad,
                    speed_mps,
                });
                recorded.next();
            }
            r.advance(|_| {});
        }
        r.record.actions.clone_from(&in_flight.actions);
        r.record.commands.clone_from(&in_flight.commands);
        Ok(r)
    }

    fn start_episode(&mut self) -> Result<(), ScenarioError> {
        let seed = scenario_seed(self.run_seed, self.actor, self.episode);
        self.env.reset(seed)?;
        self.record = EpisodeInFlight {
            seed,
            ..EpisodeInFlight::default()
        };
        self.prev_obs.clear();
        self.prev_obs.extend_from_slice(self.env.obs_all());
        self.actions.clear();
        self.actions.resize(self.env.flights().len(), 0);
        self.nstep.clear();
        Ok(())
    }

    /// Penalises every entry into a loss of separation by `penalty` in the rewards of
    /// both flights of the pair (a reward per LoS event rather than per step inside;
    /// 0: off). Pairs already in LoS now are not entries.
    pub fn set_los_entry_penalty(&mut self, penalty: f32) {
        self.los_entry_penalty = penalty;
    }

    /// Counts, per flight, the LoS events the last step opened (the simulator opens one
    /// for each pair in LoS that was not on the step before), while the penalty is on.
    fn count_los_entries(&mut self) -> bool {
        if self.los_entry_penalty == 0.0 {
            return false;
        }
        self.los_entries.clear();
        self.los_entries.resize(self.env.flights().len(), 0);
        let step = self.env.step_count();
        let events = &self.env.traffic_stats().events;
        // Events are pushed as they open, so this step's are the last ones.
        for e in events.iter().rev().take_while(|e| e.start_step == step) {
            self.los_entries[e.pair.0 as usize] += 1;
            self.los_entries[e.pair.1 as usize] += 1;
        }
        true
    }

    /// Steps the simulator with `self.actions` (and `self.commands`) and feeds every
    /// acting flight's one-step transition (its reward moved by `self.reward_offsets`)
    /// through the n-step accumulators.
    fn advance(&mut self, mut emit: impl FnMut(StepTransition<'_>)) {
        self.env.step_commands(&self.actions, &self.commands);
        let los_tracked = self.count_los_entries();
        let d = self.env.obs_dim();
        for i in 0..self.env.flights().len() {
            if !self.env.acted(i) {
                continue;
            }
            let reward = self.env.rewards()[i];
            // Only a written offset touches the reward (adding 0 would turn -0 into +0).
            let reward = match self.reward_offsets.get(i) {
                Some(&o) if o != 0.0 => reward + o,
                _ => reward,
            };
            let reward = match los_tracked.then(|| self.los_entries[i]) {
                Some(entries) if entries > 0 => {
                    reward - self.los_entry_penalty * f32::from(entries)
                }
                _ => reward,
            };
            self.nstep.push(
                i,
                &self.prev_obs[i * d..(i + 1) * d],
                self.actions[i],
                reward,
                self.env.obs(i),
                self.env.terminal(i),
                |flight, transition| emit(StepTransition { flight, transition }),
            );
        }
        if self.env.is_over() {
            self.nstep
                .end_episode(|flight, transition| emit(StepTransition { flight, transition }));
        }
        self.prev_obs.copy_from_slice(self.env.obs_all());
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
        emit: impl FnMut(StepTransition<'_>),
    ) -> Result<Option<EpisodeMetrics>, ScenarioError> {
        self.step_with(|env, c| choose(env, c.actions), emit)
    }

    /// As [`Self::step`], with a chooser that may also give continuous commands and
    /// reward offsets ([`Choice`]); the commands are recorded for a resume.
    pub fn step_with(
        &mut self,
        choose: impl FnOnce(&Env, Choice<'_>),
        emit: impl FnMut(StepTransition<'_>),
    ) -> Result<Option<EpisodeMetrics>, ScenarioError> {
        self.commands.clear();
        self.reward_offsets.clear();
        choose(
            &self.env,
            Choice {
                actions: &mut self.actions,
                commands: &mut self.commands,
                reward_offsets: &mut self.reward_offsets,
            },
        );
        let first = self.record.actions.len() as u64;
        for (i, c) in self.commands.iter().enumerate() {
            if let Some(c) = c {
                let at = first + i as u64;
                self.record.commands.push((at, c.track_rad, c.speed_mps));
            }
        }
        self.advance(emit);
        self.record.actions.extend_from_slice(&self.actions);
        if self.env.is_over() {
            let m = *self.env.metrics();
            self.episode += 1;
            self.start_episode()?;
            return Ok(Some(m));
        }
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
        let mut r = Rollout::new(cfg.clone(), Returns::ONE_STEP, 9, 0, 0).unwrap();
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
                |StepTransition {
                     flight,
                     transition: t,
                 }| {
                    if !last_next[flight].is_empty() {
                        assert_eq!(last_next[flight], t.obs, "s' of one step is s of the next");
                    }
                    last_next[flight] = t.next_obs.to_vec();
                    n += 1;
                },
            )
            .unwrap();
        }
        assert!(n > 0);
        let back =
            Rollout::resume(cfg, Returns::ONE_STEP, 9, 0, r.episode(), r.in_flight()).unwrap();
        assert_eq!(back.env().obs_all(), r.env().obs_all());
        assert_eq!(back.env().metrics(), r.env().metrics());
    }

    /// Every transition of a run, as owned values.
    type Owned = (usize, Vec<f32>, u8, f32, Vec<f32>, bool, u8);

    fn fly(r: &mut Rollout, steps: usize, out: &mut Vec<Owned>) -> usize {
        let mut acted = 0;
        for s in 0..steps {
            r.step(
                |env, a| {
                    for (i, x) in a.iter_mut().enumerate() {
                        *x = ((s * 3 + i * 7) % 10) as u8;
                    }
                    acted += env.flights().iter().filter(|f| f.is_active()).count();
                },
                |StepTransition {
                     flight,
                     transition: t,
                 }| {
                    out.push((
                        flight,
                        t.obs.to_vec(),
                        t.action,
                        t.reward,
                        t.next_obs.to_vec(),
                        t.done,
                        t.horizon,
                    ))
                },
            )
            .unwrap();
        }
        acted
    }

    #[test]
    fn the_los_entry_penalty_is_charged_once_per_pair_entering_los() {
        // Dense traffic flown straight (every action keep): losses of separation.
        let mut set = crate::preset::overrides("realistic-25").unwrap();
        set.push("sim.duration_min=20.0".into());
        let cfg = crate::run_config::RunConfig::load(None, &set).unwrap().sim;
        // Per step (but the episode's last): each acting flight's reward, and the LoS
        // pairs it entered, counted by hand.
        type Step = (Vec<(usize, f32)>, Vec<u16>);
        let fly = |penalty: f32| -> Vec<Step> {
            let mut r = Rollout::new(cfg.clone(), Returns::ONE_STEP, 3, 0, 0).unwrap();
            r.set_los_entry_penalty(penalty);
            let mut steps = Vec::new();
            loop {
                let before = r.env().conflict_pairs().to_vec();
                let mut rewards = Vec::new();
                r.step(
                    |_, a| a.fill(0),
                    |t| rewards.push((t.flight, t.transition.reward)),
                )
                .unwrap();
                if r.episode() != 0 {
                    return steps;
                }
                let mut entries = vec![0u16; r.env().flights().len()];
                for &(i, j) in r.env().conflict_pairs() {
                    if !before.contains(&(i, j)) && !before.contains(&(j, i)) {
                        entries[i as usize] += 1;
                        entries[j as usize] += 1;
                    }
                }
                steps.push((rewards, entries));
            }
        };
        let (free, charged) = (fly(0.0), fly(2.5));
        assert_eq!(free.len(), charged.len());
        let mut entered = 0;
        for ((a, entries), (b, _)) in free.iter().zip(&charged) {
            assert_eq!(a.len(), b.len());
            for (&(f, r0), &(g, r1)) in a.iter().zip(b) {
                assert_eq!(f, g);
                let e = entries[f];
                if e == 0 {
                    assert_eq!(r1.to_bits(), r0.to_bits(), "no entry, no charge");
                } else {
                    entered += 1;
                    assert_eq!(r1, r0 - 2.5 * f32::from(e), "2.5 per pair entered");
                }
            }
        }
        assert!(entered > 0, "flights entered LoS");
    }

    #[test]
    fn n_step_rollouts_emit_every_step_once_and_resume_exactly() {
        let cfg = SimConfig::default();
        let returns = Returns {
            n_step: 4,
            gamma: 0.9,
        };
        let mut r = Rollout::new(cfg.clone(), returns, 5, 0, 0).unwrap();
        let mut all = Vec::new();
        // Several whole episodes: each acting flight-step leaves exactly one transition.
        let mut acted = 0;
        while r.episode() < 3 {
            acted += fly(&mut r, 1, &mut all);
        }
        let mut one = Rollout::new(cfg.clone(), Returns::ONE_STEP, 5, 0, 0).unwrap();
        let mut ones = Vec::new();
        while one.episode() < 3 {
            fly(&mut one, 1, &mut ones);
        }
        assert_eq!(all.len(), acted, "one n-step transition per flight-step");
        assert_eq!(all.len(), ones.len());
        assert!(all.iter().all(|t| (1..=4).contains(&t.6)));
        assert!(all.iter().any(|t| t.6 == 4) && all.iter().any(|t| t.6 < 4));
        // A 4-step return is the discounted sum of the 4 one-step rewards it spans.
        let first = &all[0];
        let f = first.0;
        let rewards: Vec<f32> = ones.iter().filter(|t| t.0 == f).map(|t| t.3).collect();
        let want: f32 = (0..usize::from(first.6))
            .map(|k| 0.9f32.powi(k as i32) * rewards[k])
            .sum();
        assert!((first.3 - want).abs() < 1e-5, "{} vs {want}", first.3);

        // Stop part-way through an episode, resume, and the rest is identical.
        let mut a = Rollout::new(cfg.clone(), returns, 6, 1, 0).unwrap();
        let mut head = Vec::new();
        fly(&mut a, 7, &mut head);
        let mut b = Rollout::resume(cfg, returns, 6, 1, a.episode(), a.in_flight()).unwrap();
        let (mut rest_a, mut rest_b) = (Vec::new(), Vec::new());
        fly(&mut a, 200, &mut rest_a);
        fly(&mut b, 200, &mut rest_b);
        assert!(!rest_a.is_empty());
        assert_eq!(rest_a, rest_b);
    }
}
