//! Acting for training: an [`Actor`] flies K simulators with one Q-network, explores
//! (epsilon-greedy behind the optional exit shield), computes the initial replay
//! priorities and hands every transition and finished episode to a [`TransitionSink`].
//!
//! The one acting path: the inline trainer drives an `Actor` with one simulator and
//! its learner as the sink; an actor process drives one with `train.envs_per_actor`
//! simulators and the iceoryx2 loaned slice as the sink (see docs/architecture.md).

pub mod curriculum;
pub mod explore;
pub mod qnet;

use std::collections::VecDeque;

use rand::Rng;

use crate::dqn::{Batch, DqnError, Transition};
use crate::metrics::EpisodeMetrics;
use crate::policy::dqn::{DqnLevers, LeverState};
use crate::policy::roa::RoaPolicy;
use crate::policy::shield::ShieldMode;
use crate::policy::{Command, NUM_ACTIONS, Policy};
use crate::rollout::{Choice, Returns, Rollout};
use crate::run_config::RunConfig;
use crate::sim::ScenarioError;

pub use curriculum::{Curriculum, training_sim};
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
    /// Residual base and shield of each simulator (`train.residual`, `train.shield`).
    levers: Vec<LeverState>,
    /// The simulator action of each row of the step's batch (its network action is in
    /// `chosen`).
    flown: Vec<u8>,
    /// The continuous command of each row of the step's batch (a residual over
    /// `mvp_bs`; else empty).
    commanded: Vec<Option<Command>>,
    /// Subtracted from the reward of a flight-step whose network action is not 0
    /// (`train.residual_correction_cost`).
    correction_cost: f32,
    /// Residual mode, per simulator and flight: the network actions of the steps whose
    /// transitions the n-step accumulators still hold, oldest first, so that each
    /// transition records the network's action and not MVP's.
    net_actions: Vec<Vec<VecDeque<u8>>>,
    /// The curriculum and what a simulator is rebuilt from when it changes density.
    curriculum: Option<CurriculumState>,
}

/// How an actor's simulators are rebuilt at a new density.
#[derive(Debug, Clone)]
struct CurriculumState {
    schedule: Curriculum,
    config: RunConfig,
    /// The scenario stream of each simulator.
    streams: Vec<u32>,
    /// The run's env steps when this actor started (inline training's resumed count).
    step_base: u64,
    /// Run env steps per step of this actor: 1 inline, the actor count for an actor
    /// process (the estimate its epsilon schedule uses too).
    step_scale: u64,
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
            prioritized,
            roa: RoaPolicy::new(),
            rows: Vec::new(),
            obs_batch: Vec::new(),
            chosen: Vec::new(),
            pending: Batch::default(),
            priorities: Vec::new(),
            ended: Vec::new(),
            env_steps: 0,
            levers: Vec::new(),
            flown: Vec::new(),
            commanded: Vec::new(),
            correction_cost: 0.0,
            net_actions: Vec::new(),
            curriculum: None,
        }
        .with_levers(if exit_shield {
            DqnLevers::default().with_exit_shield()
        } else {
            DqnLevers::default()
        })
    }

    /// The same actor flying `levers` (residual base, shield) in every simulator.
    pub fn with_levers(mut self, levers: DqnLevers) -> Self {
        self.levers = (0..self.rollouts.len())
            .map(|_| LeverState::new(levers))
            .collect();
        self.net_actions = if levers.residual.is_set() {
            vec![Vec::new(); self.rollouts.len()]
        } else {
            Vec::new()
        };
        self
    }

    /// The same actor with `cost` subtracted from the reward of every flight-step whose
    /// network action is not 0 (a residual's correction cost; 0: none).
    pub fn with_correction_cost(mut self, cost: f32) -> Self {
        self.correction_cost = cost;
        self
    }

    /// The same actor configured as `config`'s `[train]` asks: its levers, the
    /// residual's correction cost, the LoS entry penalty and, with
    /// `train.curriculum`, simulators that change density between episodes as the run's
    /// env steps pass. `streams` are the simulators' scenario streams; `step_base` the
    /// run's env steps already taken (a resumed inline run).
    pub fn configured(self, config: &RunConfig, streams: Vec<u32>, step_base: u64) -> Self {
        assert_eq!(
            streams.len(),
            self.rollouts.len(),
            "one stream per simulator"
        );
        let mut actor = self
            .with_levers(config.train.levers())
            .with_correction_cost(config.train.residual_correction_cost as f32);
        for r in &mut actor.rollouts {
            r.set_los_entry_penalty(config.train.los_entry_penalty as f32);
        }
        actor.curriculum = Curriculum::of(&config.train).map(|schedule| CurriculumState {
            schedule,
            config: config.clone(),
            streams,
            step_base,
            step_scale: 1,
        });
        actor
    }

    /// Sets how many run env steps one step of this actor stands for (an actor
    /// process: the number of actors), for the curriculum.
    pub fn set_step_scale(&mut self, scale: u64) {
        if let Some(c) = &mut self.curriculum {
            c.step_scale = scale.max(1);
        }
    }

    /// The run's env steps as this actor counts them (the curriculum's clock).
    pub fn run_env_steps(&self) -> u64 {
        self.curriculum.as_ref().map_or(self.env_steps, |c| {
            c.step_base
                .saturating_add(self.env_steps.saturating_mul(c.step_scale))
        })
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
        let streams: Vec<u32> = (0..envs).map(|k| actor_id * 1024 + k as u32).collect();
        let rollouts = streams
            .iter()
            .map(|&stream| {
                Rollout::new(
                    training_sim(config, 0),
                    Returns::of(&config.dqn),
                    config.seed,
                    stream,
                    first_episode,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::new(rollouts, false, config.dqn.prioritized).configured(config, streams, 0))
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
            let explore = matches!(behaviour, Behaviour::Explore { .. });
            let mut net_actions = self.net_actions.get_mut(env_index);
            if let Some(queues) = net_actions.as_deref_mut() {
                queues.resize_with(rollout.env().flights().len(), VecDeque::new);
                if explore {
                    for (k, &(e, flight)) in self.rows.iter().enumerate() {
                        if e == env_index {
                            queues[flight].push_back(self.chosen[k]);
                        }
                    }
                }
            }
            let (rows, flown, roa, pending) =
                (&self.rows, &self.flown, &mut self.roa, &mut self.pending);
            let (net_chosen, commanded, cost) =
                (&self.chosen, &self.commanded, self.correction_cost);
            let choose = |env: &crate::sim::Env, c: Choice<'_>| match behaviour {
                Behaviour::RulesOfTheAir => roa.act(env, c.actions),
                Behaviour::Explore { .. } => {
                    let n = env.flights().len();
                    // Only active flights' entries are written: the others keep theirs,
                    // which the episode record (and so a resume) carries.
                    while let Some(&(e, flight)) = rows.get(row) {
                        if e != env_index {
                            break;
                        }
                        c.actions[flight] = flown[row];
                        if let Some(&Some(cmd)) = commanded.get(row) {
                            c.commands.resize(n, None);
                            c.commands[flight] = Some(cmd);
                        }
                        if cost != 0.0 && net_chosen[row] != 0 {
                            c.reward_offsets.resize(n, 0.0);
                            c.reward_offsets[flight] = -cost;
                        }
                        row += 1;
                    }
                }
            };
            let ended = rollout.step_with(choose, |t| {
                let mut transition = t.transition;
                // Rules-of-the-Air steps queue nothing: their action is the one flown.
                if let Some(net) = net_actions
                    .as_deref_mut()
                    .and_then(|q| q.get_mut(t.flight))
                    .and_then(VecDeque::pop_front)
                {
                    transition.action = net;
                }
                if let Err(e) = pending.push(&transition) {
                    push_err.get_or_insert(e);
                }
            })?;
            self.env_steps += 1;
            if let Some(metrics) = ended {
                self.ended.push((env_index, metrics));
                if let Some(queues) = self.net_actions.get_mut(env_index) {
                    queues.iter_mut().for_each(VecDeque::clear);
                }
            }
        }
        self.follow_curriculum()?;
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

    /// Rebuilds every simulator that just started an episode at a density other than
    /// the curriculum's for the run's env steps now; the episode it had started (not yet
    /// flown) starts again at the new density.
    fn follow_curriculum(&mut self) -> Result<(), ScenarioError> {
        let Some(c) = &self.curriculum else {
            return Ok(());
        };
        let density = c.schedule.density_at(self.run_env_steps());
        for (k, rollout) in self.rollouts.iter_mut().enumerate() {
            let env = rollout.env();
            if env.step_count() != 0 || env.config().density() == density {
                continue;
            }
            let mut sim = training_sim(&c.config, 0);
            sim.density = Some(density);
            *rollout = Rollout::new(
                sim,
                Returns::of(&c.config.dqn),
                c.config.seed,
                c.streams[k],
                rollout.episode(),
            )?;
            rollout.set_los_entry_penalty(c.config.train.los_entry_penalty as f32);
        }
        Ok(())
    }

    /// Gathers every simulator's active flights, takes one forward pass and explores;
    /// behind the shield, an action that would leave the sector (or, under the LoS
    /// shield, create a loss of separation) gives way to the best-valued one that does
    /// not (the transition records the network's action the shield let through), and a
    /// residual network's action 0 becomes the base's (MVP's action, or `mvp_bs`'s
    /// command).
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
            self.levers[env_index].prepare(env);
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
        self.flown.clear();
        self.commanded.clear();
        if n == 0 {
            return Ok(());
        }
        let q = net.q_values(&self.obs_batch, n)?;
        explore::epsilon_greedy(q, epsilon, rng, &mut self.chosen);
        if self.levers[0].levers().shield != ShieldMode::None {
            for (k, &(env_index, flight)) in self.rows.iter().enumerate() {
                let env = self.rollouts[env_index].env();
                let values = &q[k * NUM_ACTIONS..(k + 1) * NUM_ACTIONS];
                self.chosen[k] =
                    self.levers[env_index].shielded(env, flight, self.chosen[k], values);
            }
        }
        for (k, &(env_index, flight)) in self.rows.iter().enumerate() {
            self.flown
                .push(self.levers[env_index].flown(flight, self.chosen[k]));
        }
        if self.levers[0].commands_flown() {
            for (k, &(env_index, flight)) in self.rows.iter().enumerate() {
                self.commanded
                    .push(self.levers[env_index].command(flight, self.chosen[k]));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
