//! The Q-network an actor flies: the learner's own agent (inline training) or a copy
//! of the published policy network (an actor process).

use crate::dqn::{Agent, Batch, DqnError, td_errors};
use crate::nn::{Mlp, MlpWorkspace, NnError};
use crate::policy::dqn::ShapeMismatch;

/// Q-values for acting and |TD errors| for initial replay priorities.
pub trait QNetwork {
    /// Q-values of `n` observations stored back to back: `NUM_ACTIONS` per observation.
    fn q_values(&mut self, obs: &[f32], n: usize) -> Result<&[f32], DqnError>;
    /// The |TD error| of each transition of `batch` under this network (see
    /// `dqn::td_errors`), written to `out`.
    fn td_errors(&mut self, batch: &Batch, out: &mut Vec<f32>) -> Result<(), DqnError>;
}

/// Inline training acts with the online network itself (its dueling head applied as
/// the learn step applies it).
impl QNetwork for Agent {
    fn q_values(&mut self, obs: &[f32], n: usize) -> Result<&[f32], DqnError> {
        Agent::q_values(self, obs, n)?;
        Ok(self.last_action_q())
    }

    fn td_errors(&mut self, batch: &Batch, out: &mut Vec<f32>) -> Result<(), DqnError> {
        self.estimate_td_errors(batch, out)
    }
}

/// An actor process's copy of the published policy network (plain: a dueling head
/// arrives folded in).
#[derive(Debug, Clone)]
pub struct PolicyNet {
    net: Mlp,
    gamma: f32,
    ws: MlpWorkspace,
    dueling_buf: Vec<f32>,
}

impl PolicyNet {
    /// A network mapping `obs_dim` inputs to the actions; `gamma` discounts the TD
    /// errors it estimates.
    pub fn new(net: Mlp, obs_dim: usize, gamma: f32) -> Result<Self, ShapeMismatch> {
        ShapeMismatch::check(&net, obs_dim)?;
        Ok(Self {
            net,
            gamma,
            ws: MlpWorkspace::new(),
            dueling_buf: Vec::new(),
        })
    }

    /// The network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// Replaces the weights (same shape), as published by the learner.
    pub fn set_params(&mut self, params: &[f32]) -> Result<(), NnError> {
        self.net.set_params(params)
    }
}

impl QNetwork for PolicyNet {
    fn q_values(&mut self, obs: &[f32], n: usize) -> Result<&[f32], DqnError> {
        self.net.forward(obs, n, &mut self.ws)?;
        Ok(self.ws.output_slice())
    }

    fn td_errors(&mut self, batch: &Batch, out: &mut Vec<f32>) -> Result<(), DqnError> {
        td_errors(
            &self.net,
            None,
            self.gamma,
            batch,
            &mut self.ws,
            &mut self.dueling_buf,
            out,
        )
    }
}
