//! The learning loop's core, shared by the inline trainer and the learner process:
//! transitions into replay, a rate limiter that holds the replay ratio, learn steps.
//!
//! Inline mode (`InlineTrainer`) is that core plus an [`Actor`] with one simulator,
//! flown by the network being trained: the deterministic reference the multi-process
//! system is compared with, acting through the same code as an actor process.

mod state;

pub use state::{EpisodeInFlight, TrainState};

use std::borrow::Cow;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use crate::acting::{Actor, Behaviour, EpisodeEnd, TransitionSink};
use crate::dqn::{Agent, Batch, DqnError, LearnStats, Prioritization, ReplayBuffer, Transition};
use crate::metrics::EpisodeMetrics;
use crate::nn::Mlp;
use crate::obs::ObsLayout;
use crate::policy::NUM_ACTIONS;
use crate::rollout::{Returns, Rollout};
use crate::run_config::RunConfig;
use crate::sim::ScenarioError;

/// A failure inside training.
#[derive(Debug, Error)]
pub enum TrainError {
    /// Learning maths or replay.
    #[error(transparent)]
    Dqn(#[from] DqnError),
    /// The simulator could not start an episode.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A checkpoint belongs to another configuration.
    #[error("{0}")]
    Mismatch(String),
}

/// Sub-seeds of the run seed, one per independent stream.
fn sub_rng(run_seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(run_seed);
    r.set_stream(stream);
    r
}

/// Applies the `[train]` settings that choose how, not what, the learner computes:
/// `train.kernel` (process-wide) and `train.learner_threads`.
fn apply_machine_settings(state: &mut TrainState) -> Result<(), TrainError> {
    let train = &state.config.train;
    crate::nn::use_kernel(train.kernel).map_err(DqnError::from)?;
    state.agent.set_learner_threads(train.learner_threads)?;
    Ok(())
}

/// Replay, agent and rate limiter: the learner's state and its one operation.
#[derive(Debug)]
pub struct Learner {
    /// Everything that is checkpointed.
    pub state: TrainState,
    batch: Batch,
}

impl Learner {
    /// A fresh learner for `config`; all randomness derives from `config.seed`.
    pub fn new(config: RunConfig) -> Result<Self, TrainError> {
        let layout = config.obs_layout();
        let mut init = sub_rng(config.seed, 1);
        let mut agent = Agent::new(config.dqn.clone(), layout.dim(), NUM_ACTIONS, &mut init)?;
        if config.train.residual_keep_bias != 0.0 {
            agent.add_output_bias(0, config.train.residual_keep_bias as f32)?;
        }
        let d = &config.dqn;
        let replay = if d.prioritized {
            let p = Prioritization {
                alpha: d.priority_alpha,
                beta: d.priority_beta,
                eps: d.priority_eps,
            };
            ReplayBuffer::prioritized(layout.dim(), d.replay_capacity, p)?
        } else {
            ReplayBuffer::new(layout.dim(), d.replay_capacity)?
        };
        let mut state = TrainState {
            layout: layout.name().to_string(),
            agent,
            replay,
            env_steps: 0,
            episodes: 0,
            transitions: 0,
            learn_credit: 0.0,
            weights_version: 0,
            explore_rng: sub_rng(config.seed, 2),
            sample_rng: sub_rng(config.seed, 3),
            episode: None,
            elapsed_s: 0.0,
            config,
        };
        apply_machine_settings(&mut state)?;
        Ok(Self {
            state,
            batch: Batch::default(),
        })
    }

    /// A learner continuing from a checkpointed state.
    pub fn from_state(mut state: TrainState) -> Result<Self, TrainError> {
        let want = state.config.obs_layout();
        if ObsLayout::from_name(&state.layout) != Some(want) {
            return Err(TrainError::Mismatch(format!(
                "checkpoint observation layout `{}`, its configuration flies `{}`",
                state.layout,
                want.name()
            )));
        }
        apply_machine_settings(&mut state)?;
        Ok(Self {
            state,
            batch: Batch::default(),
        })
    }

    /// Stores a transition with the TD error its actor estimated (the initial replay
    /// priority, if prioritised); once learning has started it earns
    /// `replay_ratio / batch` learn steps.
    pub fn insert(
        &mut self,
        transition: &Transition<'_>,
        td_error: Option<f32>,
    ) -> Result<(), TrainError> {
        let state = &mut self.state;
        ReplayIntake {
            replay: &mut state.replay,
            transitions: &mut state.transitions,
            learn_credit: &mut state.learn_credit,
            config: &state.config,
            ended: None,
        }
        .store(transition, td_error)
    }

    /// Whether a learn step is owed.
    pub fn learn_due(&self) -> bool {
        self.state.learn_credit >= 1.0
            && self.state.replay.len() >= self.state.config.dqn.learning_starts.max(1)
    }

    /// One learn step on a sampled minibatch (uniform or prioritised), then the
    /// sampled transitions' priorities refreshed with their new TD errors.
    pub fn learn_once(&mut self) -> Result<LearnStats, TrainError> {
        let state = &mut self.state;
        state.replay.sample(
            &mut state.sample_rng,
            state.config.dqn.batch_size,
            &mut self.batch,
        )?;
        let stats = state.agent.learn(&self.batch)?;
        state
            .replay
            .update_priorities(self.batch.slots(), state.agent.last_td_errors())?;
        state.learn_credit -= 1.0;
        Ok(stats)
    }

    /// Takes every learn step owed; returns the last step's statistics.
    pub fn learn_owed(&mut self) -> Result<Option<LearnStats>, TrainError> {
        let mut last = None;
        while self.learn_due() {
            last = Some(self.learn_once()?);
        }
        Ok(last)
    }

    /// Exploration rate now.
    pub fn epsilon(&self) -> f64 {
        self.state.epsilon()
    }

    /// The run's resolved configuration.
    pub fn config(&self) -> &RunConfig {
        &self.state.config
    }

    /// Environment steps taken so far (over every incarnation).
    pub fn env_steps(&self) -> u64 {
        self.state.env_steps
    }

    /// Episodes finished so far.
    pub fn episodes(&self) -> u64 {
        self.state.episodes
    }

    /// Learn steps taken so far.
    pub fn learn_steps(&self) -> u64 {
        self.state.learn_steps()
    }

    /// Version of the weights last published.
    pub fn weights_version(&self) -> u64 {
        self.state.weights_version
    }

    /// The network actors fly (the online one), to publish as version `version`; the
    /// version is recorded as published.
    pub fn publish(&mut self, version: u64) -> Result<Cow<'_, Mlp>, TrainError> {
        self.state.weights_version = version;
        Ok(self.state.agent.policy_net()?)
    }

    /// Counts an episode that an actor finished after `env_steps` steps of its own.
    pub fn episode_finished(&mut self, env_steps: u64) {
        self.state.env_steps += env_steps;
        self.state.episodes += 1;
    }

    /// The state to checkpoint after `elapsed_s` seconds of training, with no episode in
    /// flight (actors' episodes are not resumed).
    pub fn checkpoint_state(&mut self, elapsed_s: f64) -> &TrainState {
        self.state.elapsed_s = elapsed_s;
        self.state.episode = None;
        &self.state
    }

    /// The whole state (read only).
    pub fn state(&self) -> &TrainState {
        &self.state
    }
}

/// What one inline step produced.
#[derive(Debug, Clone, Default)]
pub struct InlineStep {
    /// Metrics of the episode that ended in this step, if any.
    pub episode: Option<EpisodeMetrics>,
    /// Statistics of the last learn step taken in this step, if any.
    pub learn: Option<LearnStats>,
    /// Whether the Rules-of-the-Air warm-up flew this step.
    pub drlt: bool,
}

/// The learner's replay as an actor's sink: each transition stored (earning learn
/// credit), the episode that ended kept for the caller.
struct ReplayIntake<'a> {
    replay: &'a mut ReplayBuffer,
    transitions: &'a mut u64,
    learn_credit: &'a mut f64,
    config: &'a RunConfig,
    ended: Option<EpisodeMetrics>,
}

impl ReplayIntake<'_> {
    fn store(
        &mut self,
        transition: &Transition<'_>,
        td_error: Option<f32>,
    ) -> Result<(), TrainError> {
        self.replay.push_transition(transition, td_error)?;
        *self.transitions += 1;
        let dqn = &self.config.dqn;
        if self.replay.len() >= dqn.learning_starts {
            *self.learn_credit += self.config.train.replay_ratio / dqn.batch_size as f64;
        }
        Ok(())
    }
}

impl TransitionSink for ReplayIntake<'_> {
    type Error = TrainError;

    fn transition(
        &mut self,
        transition: &Transition<'_>,
        priority: Option<f32>,
    ) -> Result<(), TrainError> {
        self.store(transition, priority)
    }

    fn episode_end(&mut self, end: &EpisodeEnd<'_>) -> Result<(), TrainError> {
        self.ended = Some(*end.metrics);
        Ok(())
    }
}

/// The simulator inside the learner: fly, store, learn, in one deterministic loop.
#[derive(Debug)]
pub struct InlineTrainer {
    /// Replay, agent, counters.
    learner: Learner,
    /// One simulator, flown by the agent's online network.
    actor: Actor,
}

impl InlineTrainer {
    /// Starts (or, from a state with an episode in flight, continues) inline training.
    pub fn new(learner: Learner) -> Result<Self, TrainError> {
        let state = &learner.state;
        let sim = crate::acting::training_sim(&state.config, state.env_steps);
        let returns = Returns::of(&state.config.dqn);
        let (seed, episodes) = (state.config.seed, state.episodes);
        let rollout = match &state.episode {
            Some(in_flight) => Rollout::resume(sim, returns, seed, 0, episodes, in_flight)?,
            None => Rollout::new(sim, returns, seed, 0, episodes)?,
        };
        let actor = Actor::new(vec![rollout], false, state.replay.is_prioritized()).configured(
            &state.config,
            vec![0],
            state.env_steps,
        );
        Ok(Self { learner, actor })
    }

    /// One environment step with the exploring policy (or roa during the DRLT warm-up),
    /// its transitions stored, and the learn steps they earned taken.
    pub fn step(&mut self) -> Result<InlineStep, TrainError> {
        let state = &mut self.learner.state;
        let drlt = state.episodes < state.config.train.drlt_episodes;
        let behaviour = if drlt {
            Behaviour::RulesOfTheAir
        } else {
            Behaviour::Explore {
                epsilon: state.epsilon(),
            }
        };
        let TrainState {
            agent,
            replay,
            transitions,
            learn_credit,
            explore_rng,
            config,
            ..
        } = state;
        let mut intake = ReplayIntake {
            replay,
            transitions,
            learn_credit,
            config,
            ended: None,
        };
        self.actor
            .step(agent, behaviour, explore_rng, &mut intake)?;
        let ended = intake.ended.take();
        state.env_steps += 1;
        if ended.is_some() {
            state.episodes += 1;
        }
        let learn = self.learner.learn_owed()?;
        Ok(InlineStep {
            episode: ended,
            learn,
            drlt,
        })
    }

    /// The state (its episode in flight as of the last `checkpoint_state`).
    pub fn state(&self) -> &TrainState {
        &self.learner.state
    }

    /// Exploration rate of the next step (outside the DRLT warm-up).
    pub fn epsilon(&self) -> f64 {
        self.learner.epsilon()
    }

    /// Environment steps taken so far (over every incarnation).
    pub fn env_steps(&self) -> u64 {
        self.learner.env_steps()
    }

    /// Episodes finished so far.
    pub fn episodes(&self) -> u64 {
        self.learner.episodes()
    }

    /// Learn steps taken so far.
    pub fn learn_steps(&self) -> u64 {
        self.learner.learn_steps()
    }

    /// The state to checkpoint after `elapsed_s` seconds of training, with the episode in
    /// flight recorded.
    pub fn checkpoint_state(&mut self, elapsed_s: f64) -> &TrainState {
        self.learner.state.elapsed_s = elapsed_s;
        self.learner.state.episode = Some(self.actor.rollouts()[0].in_flight().clone());
        &self.learner.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> RunConfig {
        let mut c = RunConfig {
            seed: 11,
            ..RunConfig::default()
        };
        c.dqn.learning_starts = 200;
        c.dqn.replay_capacity = 2000;
        c
    }

    fn train(c: RunConfig, steps: u64) -> TrainState {
        let mut t = InlineTrainer::new(Learner::new(c).unwrap()).unwrap();
        for _ in 0..steps {
            t.step().unwrap();
        }
        let elapsed_s = t.state().elapsed_s;
        t.checkpoint_state(elapsed_s).clone()
    }

    #[test]
    fn same_seed_gives_bit_identical_weights() {
        let a = train(small(), 300);
        let b = train(small(), 300);
        assert!(a.agent.learn_steps() > 0);
        let bits = |s: &TrainState| {
            s.agent
                .online()
                .params()
                .iter()
                .map(|x| x.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
        let mut other = small();
        other.seed = 12;
        assert_ne!(bits(&a), bits(&train(other, 300)));
    }

    #[test]
    fn stop_and_resume_equals_one_go_through_a_checkpoint() {
        for n_step in [1, 3] {
            let mut c = small();
            c.dqn.n_step = n_step;
            let whole = train(c.clone(), 400);
            let first = train(c.clone(), 250);
            let bytes = crate::checkpoint::encode(crate::checkpoint::Kind::Train, &first);
            let back: TrainState =
                crate::checkpoint::decode(&bytes, crate::checkpoint::Kind::Train, "mem").unwrap();
            let mut t = InlineTrainer::new(Learner::from_state(back).unwrap()).unwrap();
            for _ in 0..150 {
                t.step().unwrap();
            }
            let resumed = t.state();
            assert_eq!(resumed.env_steps, whole.env_steps);
            assert_eq!(resumed.transitions, whole.transitions, "n_step {n_step}");
            assert_eq!(resumed.agent.learn_steps(), whole.agent.learn_steps());
            assert_eq!(
                resumed.agent.online().params(),
                whole.agent.online().params()
            );
            assert_eq!(
                resumed.agent.target().params(),
                whole.agent.target().params()
            );
            assert_eq!(resumed.replay, whole.replay);
        }
    }

    #[test]
    fn every_lever_together_trains_deterministically_and_refreshes_priorities() {
        let mut c = small();
        c.dqn.double_dqn = true;
        c.dqn.dueling = true;
        c.dqn.n_step = 3;
        c.dqn.prioritized = true;
        let (a, b) = (train(c.clone(), 300), train(c.clone(), 300));
        assert!(a.agent.learn_steps() > 0);
        assert_eq!(a.agent.online().params(), b.agent.online().params());
        assert_eq!(a.replay, b.replay);
        let p: Vec<f64> = (0..a.replay.len())
            .map(|i| a.replay.priority(i).unwrap())
            .collect();
        let distinct = p
            .iter()
            .map(|x| x.to_bits())
            .collect::<std::collections::HashSet<_>>();
        assert!(
            distinct.len() > p.len() / 2,
            "priorities are per transition"
        );
        // One more learn step sets the sampled slots to (|TD error| + eps)^alpha.
        let mut l = Learner::from_state(a).unwrap();
        l.state.learn_credit = 1.0;
        l.learn_once().unwrap();
        let (alpha, eps) = (c.dqn.priority_alpha, c.dqn.priority_eps);
        for (&slot, &td) in l.batch.slots().iter().zip(l.state.agent.last_td_errors()) {
            let want = (f64::from(td) + eps).powf(alpha);
            assert!((l.state.replay.priority(slot).unwrap() - want).abs() < 1e-9);
        }
    }

    #[test]
    fn exploring_behind_the_shield_loses_no_flight_to_the_boundary() {
        // Early training explores almost uniformly: unshielded, flights leave the sector.
        let exits = |shield: bool| {
            let mut c = small();
            c.train.exit_shield = shield;
            let mut t = InlineTrainer::new(Learner::new(c).unwrap()).unwrap();
            let (mut exited, mut episodes) = (0, 0);
            while episodes < 4 {
                if let Some(m) = t.step().unwrap().episode {
                    exited += m.exited;
                    episodes += 1;
                }
            }
            exited
        };
        assert!(exits(false) > 0);
        assert_eq!(exits(true), 0);
    }

    #[test]
    fn n_step_training_stores_multi_step_transitions() {
        let mut c = small();
        c.dqn.n_step = 5;
        let s = train(c, 300);
        let horizons: Vec<u8> = (0..s.replay.len())
            .map(|i| s.replay.get(i).unwrap().horizon)
            .collect();
        assert!(horizons.iter().all(|&h| (1..=5).contains(&h)));
        assert!(horizons.iter().filter(|&&h| h == 5).count() > horizons.len() / 2);
        assert!(
            horizons.contains(&1),
            "terminal flights flush short returns"
        );
    }

    #[test]
    fn rate_limiter_holds_the_replay_ratio() {
        let c = small();
        let s = train(c.clone(), 300);
        let after_start = s.transitions - c.dqn.learning_starts as u64;
        let want = after_start as f64 * c.train.replay_ratio / c.dqn.batch_size as f64;
        let got = s.agent.learn_steps() as f64;
        assert!(
            (got - want).abs() <= 1.5,
            "learn steps {got}, ratio wants {want}"
        );
    }

    #[test]
    fn drlt_warm_up_flies_roa() {
        let mut c = small();
        c.train.drlt_episodes = 1;
        let mut t = InlineTrainer::new(Learner::new(c).unwrap()).unwrap();
        assert!(t.step().unwrap().drlt);
        while t.state().episodes < 1 {
            t.step().unwrap();
        }
        assert!(!t.step().unwrap().drlt);
    }
}
