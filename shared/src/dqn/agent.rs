//! The DQN agent: online and target Q-networks, their Adam state and the
//! learn step (TD target, Huber loss, backpropagation, Adam, periodic target
//! update), plus batched Q-values and greedy actions for acting (exploration itself
//! is `acting::explore`).
//!
//! Options: Double DQN targets, n-step horizons (read from the batch), importance
//! weights of prioritised replay (read from the batch; the new |TD errors| are kept
//! for the priority update), and a dueling head whose Q = V + A - mean(A) is formed
//! from the raw network outputs here and folded into a plain network for acting.
//!
//! Every buffer the learn step touches is preallocated in a workspace that is
//! reused from step to step, so after the first step with a given batch size
//! the hot loop allocates nothing of its own.

use std::borrow::Cow;

use rand::Rng;
use serde::{Deserialize, Serialize};

use std::sync::{Mutex, PoisonError};

use super::DqnError;
use super::config::DqnConfig;
use super::learn_pool::LearnPool;
use super::loss::{Nets, Workspace, compute_targets, gradient};
use super::replay::Batch;
use super::td::{argmax, q_of, td_errors};
use crate::nn::{Adam, DeepSets, DuelingHead, Mlp, dueling};

/// Figures from one learn step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnStats {
    /// Mean Huber loss over the batch, before the update.
    pub loss: f32,
    /// Mean online Q-value of the taken actions, before the update.
    pub mean_q: f32,
}

/// Online network, target network, optimiser state and learn-step counter:
/// everything a checkpoint needs to resume learning exactly.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "AgentData")]
pub struct Agent {
    config: DqnConfig,
    online: Mlp,
    target: Mlp,
    adam: Adam,
    learn_steps: u64,
    /// Present under `dueling`: how raw outputs become Q-values.
    #[serde(skip)]
    head: Option<DuelingHead>,
    /// Present under `encoder = "deepsets"`: the tied blocks a learn step keeps tied.
    #[serde(skip)]
    sets: Option<DeepSets>,
    #[serde(skip)]
    ws: Workspace,
    /// Present when `train.learner_threads` > 1: the threads a learn step spreads over.
    #[serde(skip)]
    parallel: Option<Parallel>,
}

/// Unchecked wire form of [`Agent`], validated on deserialisation.
#[derive(Deserialize)]
struct AgentData {
    config: DqnConfig,
    online: Mlp,
    target: Mlp,
    adam: Adam,
    learn_steps: u64,
}

impl TryFrom<AgentData> for Agent {
    type Error = DqnError;

    fn try_from(d: AgentData) -> Result<Self, DqnError> {
        d.config.validate()?;
        let n_actions = d.online.output_dim() - usize::from(d.config.dueling);
        let sizes = d.config.train_layer_sizes(d.online.input_dim(), n_actions);
        if d.online.sizes() != sizes || d.target.sizes() != sizes {
            return Err(DqnError::Corrupt(format!(
                "networks {:?} / {:?} do not match the configured layers {sizes:?}",
                d.online.sizes(),
                d.target.sizes()
            )));
        }
        if n_actions == 0 || n_actions > usize::from(u8::MAX) + 1 {
            return Err(DqnError::Corrupt(format!(
                "{n_actions} actions do not fit a u8 action index"
            )));
        }
        let head = match d.config.dueling {
            true => Some(
                DuelingHead::for_net(&d.online).map_err(|e| DqnError::Corrupt(e.to_string()))?,
            ),
            false => None,
        };
        let sets = d.config.deepsets(d.online.input_dim()).transpose()?;
        if d.adam.num_params() != d.online.num_params() || *d.adam.config() != d.config.adam() {
            return Err(DqnError::Corrupt(
                "optimiser state does not match the network or config".into(),
            ));
        }
        Ok(Self {
            config: d.config,
            online: d.online,
            target: d.target,
            adam: d.adam,
            learn_steps: d.learn_steps,
            head,
            sets,
            ws: Workspace::default(),
            parallel: None,
        })
    }
}

/// The networks of an agent as a learn step reads them: a macro rather than a method so
/// that the borrow stays on these fields and the workspace can be borrowed mutably beside.
macro_rules! nets_of {
    ($a:expr) => {
        Nets::of(
            &$a.online,
            &$a.target,
            $a.head,
            $a.sets.as_ref(),
            &$a.config,
        )
    };
}

impl Agent {
    /// A fresh agent for `obs_dim`-float observations and `n_actions`
    /// actions; the target network starts as an exact copy of the online one.
    pub fn new<R: Rng + ?Sized>(
        config: DqnConfig,
        obs_dim: usize,
        n_actions: usize,
        rng: &mut R,
    ) -> Result<Self, DqnError> {
        config.validate()?;
        if n_actions == 0 || n_actions > usize::from(u8::MAX) + 1 {
            return Err(DqnError::Config(format!(
                "{n_actions} actions do not fit a u8 action index"
            )));
        }
        let sets = config.deepsets(obs_dim).transpose()?;
        let sizes = config.train_layer_sizes(obs_dim, n_actions);
        let (mut online, head) = if config.dueling {
            let net = dueling::init(&sizes, rng)?;
            let head = DuelingHead::for_net(&net)?;
            (net, Some(head))
        } else {
            (Mlp::new(&sizes, rng)?, None)
        };
        if let Some(s) = &sets {
            s.init(&mut online, rng)?;
        }
        let adam = Adam::new(online.num_params(), config.adam())?;
        Ok(Self {
            target: online.clone(),
            online,
            adam,
            config,
            learn_steps: 0,
            head,
            sets,
            ws: Workspace::default(),
            parallel: None,
        })
    }

    /// The hyperparameters.
    pub fn config(&self) -> &DqnConfig {
        &self.config
    }

    /// Adds `delta` to the output bias of action `action` in the online and the target
    /// network (a fresh agent's prior for one action; plain heads only).
    pub fn add_output_bias(&mut self, action: usize, delta: f32) -> Result<(), DqnError> {
        let n = self.n_actions();
        if self.head.is_some() || action >= n {
            return Err(DqnError::Config(format!(
                "an output bias for action {action} needs a plain head of more than {action} actions"
            )));
        }
        // The last layer's bias is the last n_actions parameters (weights, then bias).
        for net in [&mut self.online, &mut self.target] {
            let p = net.params_mut();
            let len = p.len();
            p[len - n + action] += delta;
        }
        Ok(())
    }

    /// The network being trained (under `dueling`, its raw outputs are V then A).
    pub fn online(&self) -> &Mlp {
        &self.online
    }

    /// The plain network whose outputs are the online Q-values: what actors fly and
    /// models ship (the online network itself, or its dueling head folded in).
    pub fn policy_net(&self) -> Result<Cow<'_, Mlp>, DqnError> {
        Ok(match self.head {
            None => Cow::Borrowed(&self.online),
            Some(h) => Cow::Owned(h.collapse(&self.online)?),
        })
    }

    /// Initial replay priorities of fresh transitions under the online network, the
    /// way an actor computes them with its copy ([`td_errors`]).
    pub fn estimate_td_errors(
        &mut self,
        batch: &Batch,
        out: &mut Vec<f32>,
    ) -> Result<(), DqnError> {
        if !batch.is_empty() {
            self.check_batch(batch)?;
        }
        let gamma = self.config.gamma as f32;
        let ws = &mut self.ws;
        td_errors(
            &self.online,
            self.head,
            gamma,
            batch,
            &mut ws.act,
            &mut ws.q_act,
            out,
        )
    }

    /// |TD error| of each sample of the last learn step (new replay priorities).
    pub fn last_td_errors(&self) -> &[f32] {
        &self.ws.td_abs
    }

    /// The slowly updated network the TD targets bootstrap from.
    pub fn target(&self) -> &Mlp {
        &self.target
    }

    /// The optimiser state.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// Learn steps taken so far.
    pub fn learn_steps(&self) -> u64 {
        self.learn_steps
    }

    /// Floats per observation.
    pub fn obs_dim(&self) -> usize {
        self.online.input_dim()
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.online.output_dim() - usize::from(self.head.is_some())
    }

    /// Exploration rate after `env_steps` environment steps (thesis eq. 1.13).
    pub fn epsilon(&self, env_steps: u64) -> f64 {
        self.config.epsilon().value(env_steps)
    }

    fn check_batch(&self, batch: &Batch) -> Result<(), DqnError> {
        if batch.is_empty() {
            return Err(crate::nn::NnError::EmptyBatch.into());
        }
        if batch.obs_dim() != self.obs_dim() {
            return Err(DqnError::Length {
                what: "batch obs_dim",
                expected: self.obs_dim(),
                got: batch.obs_dim(),
            });
        }
        Ok(())
    }

    /// TD targets `y = r + gamma^k (1 - done) Q_target(s', a*)` for the batch, with
    /// `k` the transition's horizon (1, or n for n-step returns) and
    /// `a* = argmax_a Q_target(s', a)`, or `argmax_a Q_online(s', a)` under Double DQN.
    pub fn td_targets(&mut self, batch: &Batch) -> Result<&[f32], DqnError> {
        self.check_batch(batch)?;
        self.compute_targets(batch)?;
        Ok(&self.ws.targets)
    }

    fn compute_targets(&mut self, batch: &Batch) -> Result<(), DqnError> {
        let nets = nets_of!(self);
        compute_targets(&nets, batch, &mut self.ws)
    }

    /// Spreads every following learn step over `threads` threads (1: on the caller
    /// alone, as before). Each thread takes a contiguous share of the batch and the
    /// shares' gradients are summed in thread order, so a given thread count is
    /// deterministic; more than one thread rounds differently from one.
    pub fn set_learner_threads(&mut self, threads: usize) -> Result<(), DqnError> {
        if threads == 0 {
            return Err(DqnError::Config(
                "learner_threads must be at least 1".into(),
            ));
        }
        self.parallel = match threads {
            1 => None,
            _ => Some(Parallel::new(threads).map_err(|e| {
                DqnError::Config(format!("cannot start {threads} learner threads: {e}"))
            })?),
        };
        Ok(())
    }

    /// Threads a learn step runs on.
    pub fn learner_threads(&self) -> usize {
        self.parallel.as_ref().map_or(1, |p| p.pool.threads())
    }

    /// One learn step on `batch`: TD targets from the target network, Huber
    /// loss (scaled by the batch's importance weights) on the taken actions'
    /// online Q-values, backpropagation, one Adam step, and every
    /// `target_update_every` steps a target update with coefficient `tau`. The
    /// samples' new |TD errors| are then in [`Agent::last_td_errors`]. On error
    /// nothing is changed.
    pub fn learn(&mut self, batch: &Batch) -> Result<LearnStats, DqnError> {
        self.check_batch(batch)?;
        let n = batch.len();
        let k = self.n_actions();
        if let Some((row, &action)) = batch
            .actions()
            .iter()
            .enumerate()
            .find(|&(_, &a)| usize::from(a) >= k)
        {
            return Err(crate::nn::NnError::ActionOutOfRange {
                action,
                row,
                outputs: k,
            }
            .into());
        }
        if self.parallel.is_some() && n > 1 {
            return self.learn_parallel(batch);
        }
        let nets = nets_of!(self);
        let (loss, q_taken) = gradient(&nets, batch, n, &mut self.ws)?;
        self.adam
            .step(self.online.params_mut(), self.ws.online.grads())?;
        Ok(self.finish_step(loss, q_taken, n))
    }

    /// Counts the step, updates the target network when due, and forms the statistics.
    fn finish_step(&mut self, loss: f32, q_taken: f64, n: usize) -> LearnStats {
        self.learn_steps += 1;
        if self
            .learn_steps
            .is_multiple_of(self.config.target_update_every)
        {
            self.update_target();
        }
        LearnStats {
            loss,
            mean_q: (q_taken / n as f64) as f32,
        }
    }

    /// [`Agent::learn`] over the threads of `set_learner_threads`: each thread
    /// computes the gradient of its share of the batch, then each sums its range of
    /// the parameters over the shares (in share order) and runs Adam on it.
    fn learn_parallel(&mut self, batch: &Batch) -> Result<LearnStats, DqnError> {
        let n = batch.len();
        let Some(par) = self.parallel.as_mut() else {
            unreachable!("learn_parallel without threads");
        };
        let shares = par.pool.threads().min(n);
        let nets = nets_of!(self);
        let share_range = |i: usize| i * n / shares..(i + 1) * n / shares;
        let chunks = &par.chunks;
        par.pool.run(shares, &|i| {
            let mut chunk = chunks[i].lock().unwrap_or_else(PoisonError::into_inner);
            let chunk = &mut *chunk;
            batch.copy_range_into(share_range(i), &mut chunk.batch);
            chunk.result = Some(gradient(&nets, &chunk.batch, n, &mut chunk.ws));
        });
        let (mut loss, mut q_taken) = (0.0f32, 0.0f64);
        self.ws.td_abs.clear();
        for chunk in par.chunks.iter_mut().take(shares) {
            let chunk = chunk.get_mut().unwrap_or_else(PoisonError::into_inner);
            let (l, q) = chunk.result.take().unwrap_or(Err(DqnError::Corrupt(
                "a learner thread produced no gradient".into(),
            )))?;
            // Each share's loss is its own mean; weigh it by its share of the batch.
            loss += l * (chunk.batch.len() as f32 / n as f32);
            q_taken += q;
            self.ws.td_abs.extend_from_slice(&chunk.ws.td_abs);
        }
        par.grads.clear();
        for chunk in par.chunks.iter_mut().take(shares) {
            let grads = chunk
                .get_mut()
                .unwrap_or_else(PoisonError::into_inner)
                .ws
                .online
                .grads_mut();
            par.grads.push(SendPtr(grads.as_mut_ptr()));
        }
        let step = self.adam.begin_step();
        let params = self.online.params_mut();
        let n_params = params.len();
        let (m, v) = self.adam.moments_mut();
        let targets = [
            SendPtr(params.as_mut_ptr()),
            SendPtr(m.as_mut_ptr()),
            SendPtr(v.as_mut_ptr()),
        ];
        let threads = par.pool.threads();
        // Ranges of whole cache lines, one per thread.
        let per_thread = n_params.div_ceil(threads).div_ceil(16) * 16;
        let share_grads = &par.grads;
        par.pool.run(threads, &|i| {
            let range = (i * per_thread).min(n_params)..((i + 1) * per_thread).min(n_params);
            if range.is_empty() {
                return;
            }
            // SAFETY: every pointer addresses `n_params` floats that outlive this call
            // (`run` returns only when every thread is done); each thread touches only
            // its own `range` of them, so no two threads alias mutably.
            let part = |p: &SendPtr| unsafe {
                std::slice::from_raw_parts_mut(p.0.add(range.start), range.len())
            };
            let sum = part(&share_grads[0]);
            for other in &share_grads[1..] {
                sum.iter_mut()
                    .zip(part(other).iter())
                    .for_each(|(s, g)| *s += g);
            }
            step.apply(part(&targets[0]), sum, part(&targets[1]), part(&targets[2]));
        });
        Ok(self.finish_step(loss, q_taken, n))
    }

    /// Moves the target network towards the online one:
    /// `target = tau * online + (1 - tau) * target`, an exact copy when tau = 1.
    pub fn update_target(&mut self) {
        let tau = self.config.tau as f32;
        if tau == 1.0 {
            self.target
                .params_mut()
                .copy_from_slice(self.online.params_slice());
        } else {
            for (t, &o) in self
                .target
                .params_mut()
                .iter_mut()
                .zip(self.online.params_slice())
            {
                *t = tau * o + (1.0 - tau) * *t;
            }
        }
    }

    /// Online Q-values (`n_actions x n`) of `n` observations stored back to back.
    pub fn q_values(
        &mut self,
        obs_flat: &[f32],
        n: usize,
    ) -> Result<nalgebra::DMatrixView<'_, f32>, DqnError> {
        let k = self.n_actions();
        self.online.forward(obs_flat, n, &mut self.ws.act)?;
        let q = q_of(self.head, &self.ws.act, n, &mut self.ws.q_act)?;
        Ok(nalgebra::DMatrixView::from_slice(q, k, n))
    }

    /// Greedy action of each of `n` observations stored back to back in
    /// `obs_flat`, from one batched forward pass; `out` must be `n` long.
    pub fn greedy_actions(
        &mut self,
        obs_flat: &[f32],
        n: usize,
        out: &mut [u8],
    ) -> Result<(), DqnError> {
        if out.len() != n {
            return Err(DqnError::Length {
                what: "action buffer",
                expected: n,
                got: out.len(),
            });
        }
        let k = self.n_actions();
        self.online.forward(obs_flat, n, &mut self.ws.act)?;
        let q = q_of(self.head, &self.ws.act, n, &mut self.ws.q_act)?;
        for (a, col) in out.iter_mut().zip(q.chunks_exact(k)) {
            // n_actions <= 256 is checked at construction.
            *a = argmax(col) as u8;
        }
        Ok(())
    }

    /// The online Q-values (`n_actions` per observation, back to back) that the last
    /// [`Agent::greedy_actions`] or [`Agent::q_values`] computed (what an actor explores
    /// from, `acting::explore`); valid
    /// until the next call that evaluates the online network for acting or estimating.
    pub fn last_action_q(&self) -> &[f32] {
        match self.head {
            None => self.ws.act.output_slice(),
            Some(_) => &self.ws.q_act,
        }
    }
}

/// One thread's share of a parallel learn step.
#[derive(Debug, Default)]
struct Chunk {
    batch: Batch,
    ws: Workspace,
    result: Option<Result<(f32, f64), DqnError>>,
}

/// A raw pointer to floats a parallel learn step shares out by disjoint ranges.
#[derive(Clone, Copy, Debug)]
struct SendPtr(*mut f32);

// SAFETY: only dereferenced inside `LearnPool::run`, by ranges no two threads share.
unsafe impl Send for SendPtr {}
// SAFETY: as above.
unsafe impl Sync for SendPtr {}

/// The threads of a parallel learn step and their per-thread buffers.
#[derive(Debug)]
struct Parallel {
    pool: LearnPool,
    chunks: Vec<Mutex<Chunk>>,
    /// Each share's gradient buffer, refilled every step (kept to avoid allocating).
    grads: Vec<SendPtr>,
}

impl Parallel {
    fn new(threads: usize) -> std::io::Result<Self> {
        Ok(Self {
            pool: LearnPool::new(threads)?,
            chunks: (0..threads).map(|_| Mutex::default()).collect(),
            grads: Vec::with_capacity(threads),
        })
    }
}

impl Clone for Parallel {
    /// A clone gets threads of its own: two agents never share a pool's buffers.
    fn clone(&self) -> Self {
        Self::new(self.pool.threads()).expect("threads for a cloned agent")
    }
}

#[cfg(test)]
#[path = "agent_tests.rs"]
mod tests;
