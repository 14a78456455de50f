//! The learned policy: each active flight's greedy action from one batched forward pass
//! of the shared Q-network over every flight's own observation (training explores
//! with the same network through `acting::Actor`).

use super::{NUM_ACTIONS, Policy};
use crate::acting::explore::greedy;
use crate::nn::{Mlp, MlpWorkspace, NnError};
use crate::sim::Env;

/// A network that does not fit the simulator.
#[derive(Debug, thiserror::Error)]
#[error(
    "the network maps {inputs} inputs to {outputs} outputs; this simulator needs \
     {obs_dim} inputs (its observation layout) and {NUM_ACTIONS} outputs (its actions)"
)]
pub struct ShapeMismatch {
    /// The network's input size.
    pub inputs: usize,
    /// The network's output size.
    pub outputs: usize,
    /// The observation size required.
    pub obs_dim: usize,
}

impl ShapeMismatch {
    /// `Ok` when `net` maps `obs_dim` inputs to the [`NUM_ACTIONS`] actions.
    pub fn check(net: &Mlp, obs_dim: usize) -> Result<(), ShapeMismatch> {
        if net.output_dim() != NUM_ACTIONS || net.input_dim() != obs_dim {
            return Err(ShapeMismatch {
                inputs: net.input_dim(),
                outputs: net.output_dim(),
                obs_dim,
            });
        }
        Ok(())
    }
}

/// Acts with a Q-network; `epsilon` 0 (evaluation) is purely greedy.
#[derive(Debug, Clone)]
pub struct DqnPolicy {
    net: Mlp,
    ws: MlpWorkspace,
    batch: Vec<f32>,
    ids: Vec<usize>,
    /// Behind the exit shield: an action that would leave the sector gives way to the
    /// best-valued one that does not ([`super::shield`]).
    shield: bool,
}

impl DqnPolicy {
    /// A greedy policy from a network that maps `obs_dim` inputs to the 10 actions.
    pub fn new(net: Mlp, obs_dim: usize) -> Result<Self, ShapeMismatch> {
        ShapeMismatch::check(&net, obs_dim)?;
        Ok(Self {
            net,
            ws: MlpWorkspace::new(),
            batch: Vec::new(),
            ids: Vec::new(),
            shield: false,
        })
    }

    /// The same policy behind the exit shield (named `dqn+shield`).
    pub fn with_exit_shield(mut self) -> Self {
        self.shield = true;
        self
    }

    /// The network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// Replaces the weights (same shape), as published by the learner.
    pub fn set_params(&mut self, p: &[f32]) -> Result<(), NnError> {
        self.net.set_params(p)
    }
}

impl Policy for DqnPolicy {
    fn name(&self) -> &str {
        if self.shield { "dqn+shield" } else { "dqn" }
    }

    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        assert_eq!(
            env.obs_dim(),
            self.net.input_dim(),
            "the simulator writes the `{}` observation, the network reads {} floats: \
             set sim.obs_layout to the model's layout",
            env.layout().name(),
            self.net.input_dim()
        );
        self.ids.clear();
        self.batch.clear();
        for (i, f) in env.flights().iter().enumerate() {
            if f.is_active() {
                self.ids.push(i);
                self.batch.extend_from_slice(env.obs(i));
            }
        }
        if self.ids.is_empty() {
            return;
        }
        self.net
            .forward(&self.batch, self.ids.len(), &mut self.ws)
            .expect("network input checked against the layout at load");
        let q = self.ws.output_slice();
        for (k, &i) in self.ids.iter().enumerate() {
            let values = &q[k * NUM_ACTIONS..(k + 1) * NUM_ACTIONS];
            actions[i] = greedy(values);
            if self.shield {
                actions[i] = super::shield::keep_inside_by_value(env, i, actions[i], values);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;
    use crate::sim::FlightStatus;
    use rand::SeedableRng;

    /// Exits over `episodes` episodes of an untrained network's greedy policy.
    fn exits(shield: bool, episodes: u64) -> usize {
        let net = Mlp::new(
            &[35, 8, NUM_ACTIONS],
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        let mut p = DqnPolicy::new(net, 35).unwrap();
        if shield {
            p = p.with_exit_shield();
        }
        assert_eq!(p.name(), if shield { "dqn+shield" } else { "dqn" });
        let mut env = Env::new(SimConfig::default()).unwrap();
        let mut acts = vec![0u8; 10];
        let mut n = 0;
        for seed in 1..=episodes {
            env.reset(seed).unwrap();
            while !env.is_over() {
                p.act(&env, &mut acts);
                env.step(&acts);
            }
            n += env
                .flights()
                .iter()
                .filter(|f| f.status == FlightStatus::Exited)
                .count();
        }
        n
    }

    #[test]
    fn greedy_actions_stay_behind_the_shield() {
        assert!(exits(false, 5) > 0);
        assert_eq!(exits(true, 5), 0);
    }
}
