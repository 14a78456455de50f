//! Acting for training: an [`Actor`] flies K simulators with one Q-network, explores
//! (epsilon-greedy behind the optional exit shield), computes the initial replay
//! priorities and hands every transition and finished episode to a [`TransitionSink`].
//!
//! The one acting path: the inline trainer drives an `Actor` with one simulator and
//! its learner as the sink; an actor process drives one with `train.envs_per_actor`
//! simulators and the iceoryx2 loaned slice as the sink (see docs/architecture.md).

pub mod explore;
pub mod qnet;

use rand::Rng;

use crate::dqn::{Batch, DqnError, Transition};
use crate::metrics::EpisodeMetrics;
use crate::policy::roa::RoaPolicy;
use crate::policy::{NUM_ACTIONS, Policy, shield};
use crate::rollout::{Returns, Rollout};
use crate::run_config::RunConfig;
use crate::sim::ScenarioError;

pub use qnet::{PolicyNet, QNetwork};

/// Where an actor's output goes: the learner's replay (inline) or shared memory.
pub trait TransitionSink {
    /// What the sink fails with; acting's own failures convert into it.
    type Error: From<DqnError> + From<ScenarioError>;
    /// One transition and, under prioritised replay, its initial priority (the |TD
    /// error| under the acting network).
    fn transition(
        &mut self,
        transition: &Transition<'_>,
        priority: Option<f32>,
    ) -> Result<(), Self::Error>;
    /// An episode ended (after the step's transitions were handed over).
    fn episode_end(&mut self, end: &EpisodeEnd<'_>) -> Result<(), Self::Error>;
}

/// A finished episode, as a sink receives it.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeEnd<'a> {
    /// Which of the actor's simulators flew it.
    pub env: usize,
    /// The actor's environment steps (over all its simulators) once this step is done.
    pub env_steps: u64,
    /// Its metrics.
    pub metrics: &'a EpisodeMetrics,
}

/// How the actor chooses this step's actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Behaviour {
    /// Epsilon-greedy on the network's Q-values.
    Explore {
        /// Probability of a uniformly random action, per flight.
        epsilon: f64,
    },
    /// The Rules of the Air (the DRLT warm-up, `train.drlt_episodes`): no network, no
    /// random draw.
    RulesOfTheAir,
}

/// What one step did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepSummary {
    /// Transitions handed to the sink.
    pub transitions: usize,
    /// Episodes that ended (each already handed to the sink).
    pub episodes_ended: usize,
}

/// K simulators flown with one network: one forward pass per step over every active
/// flight of every simulator.
#[derive(Debug)]
pub struct Actor {
    rollouts: Vec<Rollout>,
    exit_shield: bool,
    prioritized: bool,
    roa: RoaPolicy,
    /// (simulator, flight) of each row of the step's batch.
    rows: Vec<(usize, usize)>,
    obs_batch: Vec<f32>,
    chosen: Vec<u8>,
    /// The step's transitions, held until their priorities are known.
    pending: Batch,
    priorities: Vec<f32>,
    ended: Vec<(usize, EpisodeMetrics)>,
    env_steps: u64,
}

impl Actor {
    /// An actor flying `rollouts` (at least one); `exit_shield` puts exploration behind
    /// the exit shield (`train.exit_shield`), `prioritized` computes initial priorities
    /// (`dqn.prioritized`).
    pub fn new(rollouts: Vec<Rollout>, exit_shield: bool, prioritized: bool) -> Self {
        assert!(
            !rollouts.is_empty(),
            "an actor flies at least one simulator"
        );
        Self {
            rollouts,
            exit_shield,
            prioritized,
            roa: RoaPolicy::new(),
            rows: Vec::new(),
            obs_batch: Vec::new(),
            chosen: Vec::new(),
            pending: Batch::default(),
            priorities: Vec::new(),
            ended: Vec::new(),
            env_steps: 0,
        }
    }

    /// Actor `actor_id` of a run with `envs` simulators, starting at episode
    /// `first_episode` of each: simulator k flies the scenario stream of actor
    /// `actor_id * 1024 + k`, so no two simulators of a run share one.
    pub fn for_run(
        config: &RunConfig,
        actor_id: u32,
        envs: usize,
        first_episode: u64,
    ) -> Result<Self, ScenarioError> {
        let rollouts = (0..envs)
            .map(|k| {
                Rollout::new(
                    config.sim.clone(),
                    Returns::of(&config.dqn),
                    config.seed,
                    actor_id * 1024 + k as u32,
                    first_episode,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::new(
            rollouts,
            config.train.exit_shield,
            config.dqn.prioritized,
        ))
    }

    /// The simulators with their episodes in flight.
    pub fn rollouts(&self) -> &[Rollout] {
        &self.rollouts
    }

    /// Environment steps taken, summed over the simulators.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// One step of every simulator: choose (one forward pass of `net` over every
    /// active flight), fly, then hand the transitions (with priorities from `net`)
    /// and the finished episodes to `sink`. `rng` is drawn from only when exploring,
    /// in simulator then flight order.
    pub fn step<N, R, S>(
        &mut self,
        net: &mut N,
        behaviour: Behaviour,
        rng: &mut R,
        sink: &mut S,
    ) -> Result<StepSummary, S::Error>
    where
        N: QNetwork + ?Sized,
        R: Rng + ?Sized,
        S: TransitionSink,
    {
        if let Behaviour::Explore { epsilon } = behaviour {
            self.explore(net, epsilon, rng)?;
        }
        let obs_dim = self.rollouts[0].env().obs_dim();
        self.pending.clear(obs_dim);
        self.ended.clear();
        let mut push_err = None;
        let mut row = 0;
        for (env_index, rollout) in self.rollouts.iter_mut().enumerate() {
            let (rows, chosen, roa, pending) =
                (&self.rows, &self.chosen, &mut self.roa, &mut self.pending);
            let choose = |env: &crate::sim::Env, actions: &mut [u8]| match behaviour {
                Behaviour::RulesOfTheAir => roa.act(env, actions),
                Behaviour::Explore { .. } => {
                    // Only active flights' entries are written: the others keep theirs,
                    // which the episode record (and so a resume) carries.
                    while let Some(&(e, flight)) = rows.get(row) {
                        if e != env_index {
                            break;
                        }
                        actions[flight] = chosen[row];
                        row += 1;
                    }
                }
            };
            let ended = rollout.step(choose, |t| {
                if let Err(e) = pending.push(&t.transition) {
                    push_err.get_or_insert(e);
                }
            })?;
            self.env_steps += 1;
            if let Some(metrics) = ended {
                self.ended.push((env_index, metrics));
            }
        }
        if let Some(e) = push_err {
            return Err(e.into());
        }
        if self.prioritized {
            net.td_errors(&self.pending, &mut self.priorities)?;
        }
        for k in 0..self.pending.len() {
            let transition = self.pending.get(k).expect("k < len");
            let priority = self
                .prioritized
                .then(|| self.priorities.get(k).copied())
                .flatten();
            sink.transition(&transition, priority)?;
        }
        for (env, metrics) in &self.ended {
            sink.episode_end(&EpisodeEnd {
                env: *env,
                env_steps: self.env_steps,
                metrics,
            })?;
        }
        Ok(StepSummary {
            transitions: self.pending.len(),
            episodes_ended: self.ended.len(),
        })
    }

    /// Gathers every simulator's active flights, takes one forward pass and explores;
    /// behind the shield, an action that would leave the sector gives way to the
    /// best-valued one that stays (the transition records the action flown).
    fn explore<N: QNetwork + ?Sized, R: Rng + ?Sized>(
        &mut self,
        net: &mut N,
        epsilon: f64,
        rng: &mut R,
    ) -> Result<(), DqnError> {
        self.rows.clear();
        self.obs_batch.clear();
        for (env_index, rollout) in self.rollouts.iter().enumerate() {
            let env = rollout.env();
            for (flight, f) in env.flights().iter().enumerate() {
                if f.is_active() {
                    self.rows.push((env_index, flight));
                    self.obs_batch.extend_from_slice(env.obs(flight));
                }
            }
        }
        let n = self.rows.len();
        self.chosen.clear();
        self.chosen.resize(n, 0);
        if n == 0 {
            return Ok(());
        }
        let q = net.q_values(&self.obs_batch, n)?;
        explore::epsilon_greedy(q, epsilon, rng, &mut self.chosen);
        if self.exit_shield {
            for (k, &(env_index, flight)) in self.rows.iter().enumerate() {
                let env = self.rollouts[env_index].env();
                let values = &q[k * NUM_ACTIONS..(k + 1) * NUM_ACTIONS];
                self.chosen[k] = shield::keep_inside_by_value(env, flight, self.chosen[k], values);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
