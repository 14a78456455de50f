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

use super::DqnError;
use super::config::DqnConfig;
use super::replay::Batch;
use super::td::{argmax, discount, q_of, taken, td_errors};
use crate::nn::{Adam, DuelingHead, Mlp, MlpWorkspace, dueling, huber_selected_weighted};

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
    #[serde(skip)]
    ws: Workspace,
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
            ws: Workspace::default(),
        })
    }
}

/// Scratch buffers reused across calls; rebuilt lazily after deserialisation.
#[derive(Clone, Debug, Default)]
struct Workspace {
    /// Online network on s (kept for backward), and on s' for Double DQN.
    online: MlpWorkspace,
    /// Target network on s'.
    target: MlpWorkspace,
    /// Online network for action selection, so acting never clobbers a learn step.
    act: MlpWorkspace,
    /// TD targets y, one per sample.
    targets: Vec<f32>,
    /// |y - Q(s, a)| of the last learn step, one per sample.
    td_abs: Vec<f32>,
    /// Dueling Q-values formed from raw outputs: target on s', online on s' (Double
    /// DQN), online on s (the learn step), and for acting.
    q_target: Vec<f32>,
    q_next: Vec<f32>,
    q_online: Vec<f32>,
    q_act: Vec<f32>,
    /// dLoss/dQ before the dueling head's chain rule.
    grad_q: Vec<f32>,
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
        let sizes = config.train_layer_sizes(obs_dim, n_actions);
        let (online, head) = if config.dueling {
            let net = dueling::init(&sizes, rng)?;
            let head = DuelingHead::for_net(&net)?;
            (net, Some(head))
        } else {
            (Mlp::new(&sizes, rng)?, None)
        };
        let adam = Adam::new(online.num_params(), config.adam())?;
        Ok(Self {
            target: online.clone(),
            online,
            adam,
            config,
            learn_steps: 0,
            head,
            ws: Workspace::default(),
        })
    }

    /// The hyperparameters.
    pub fn config(&self) -> &DqnConfig {
        &self.config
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
        let n = batch.len();
        let k = self.n_actions();
        let gamma = self.config.gamma as f32;
        let head = self.head;
        let ws = &mut self.ws;
        ws.targets.resize(n, 0.0);
        self.target.forward(batch.next_obs(), n, &mut ws.target)?;
        let qt = q_of(head, &ws.target, n, &mut ws.q_target)?;
        let bootstrap = batch
            .rewards()
            .iter()
            .zip(batch.dones())
            .zip(batch.horizons())
            .zip(&mut ws.targets);
        if self.config.double_dqn {
            self.online.forward(batch.next_obs(), n, &mut ws.online)?;
            let qo = q_of(head, &ws.online, n, &mut ws.q_next)?;
            let cols = qo.chunks_exact(k).zip(qt.chunks_exact(k));
            for ((((&r, &d), &h), y), (co, ct)) in bootstrap.zip(cols) {
                *y = r + discount(gamma, h) * (1.0 - d) * ct[argmax(co)];
            }
        } else {
            for ((((&r, &d), &h), y), ct) in bootstrap.zip(qt.chunks_exact(k)) {
                *y = r + discount(gamma, h) * (1.0 - d) * ct[argmax(ct)];
            }
        }
        Ok(())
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
        self.compute_targets(batch)?;
        let head = self.head;
        let ws = &mut self.ws;
        self.online.forward(batch.obs(), n, &mut ws.online)?;
        let beta = self.config.huber_beta as f32;
        let (loss, q_taken) = match head {
            None => {
                let (q, grad) = ws.online.output_and_grad_mut();
                let loss = huber_selected_weighted(
                    q,
                    k,
                    batch.actions(),
                    &ws.targets,
                    batch.weights(),
                    beta,
                    grad,
                )?;
                (
                    loss,
                    taken(q, k, batch.actions(), &ws.targets, &mut ws.td_abs),
                )
            }
            Some(h) => {
                h.combine(ws.online.output_slice(), n, &mut ws.q_online)?;
                ws.grad_q.resize(k * n, 0.0);
                let loss = huber_selected_weighted(
                    &ws.q_online,
                    k,
                    batch.actions(),
                    &ws.targets,
                    batch.weights(),
                    beta,
                    &mut ws.grad_q,
                )?;
                h.combine_backward(&ws.grad_q, n, ws.online.output_grad_mut())?;
                let q_taken = taken(
                    &ws.q_online,
                    k,
                    batch.actions(),
                    &ws.targets,
                    &mut ws.td_abs,
                );
                (loss, q_taken)
            }
        };
        self.online.backward(batch.obs(), &mut ws.online)?;
        if let Some(h) = head {
            // The cross-stream weights start at zero; a zero gradient keeps Adam from moving them.
            h.zero_masked_grads(&self.online, ws.online.grads_mut())?;
        }
        self.adam
            .step(self.online.params_mut(), ws.online.grads())?;
        self.learn_steps += 1;
        // `%` rather than `is_multiple_of`, which is newer than the crate's MSRV (1.85).
        #[allow(clippy::manual_is_multiple_of)]
        if self.learn_steps % self.config.target_update_every == 0 {
            self.update_target();
        }
        Ok(LearnStats {
            loss,
            mean_q: (q_taken / n as f64) as f32,
        })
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

#[cfg(test)]
#[path = "agent_tests.rs"]
mod tests;
