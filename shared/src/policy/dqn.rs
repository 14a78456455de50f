//! The learned policy: each active flight's greedy (or epsilon-greedy) action from one
//! batched forward pass of the shared Q-network over every flight's own observation.

use rand::Rng;

use super::{NUM_ACTIONS, Policy};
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

/// Acts with a Q-network; `epsilon` 0 (evaluation) is purely greedy.
#[derive(Debug, Clone)]
pub struct DqnPolicy {
    net: Mlp,
    ws: MlpWorkspace,
    batch: Vec<f32>,
    ids: Vec<usize>,
    /// Exploration rate used by `act_explore`.
    pub epsilon: f64,
    /// Behind the exit shield: an action that would leave the sector gives way to the
    /// best-valued one that does not ([`super::shield`]).
    shield: bool,
}

impl DqnPolicy {
    /// A greedy policy from a network that maps `obs_dim` inputs to the 10 actions.
    pub fn new(net: Mlp, obs_dim: usize) -> Result<Self, ShapeMismatch> {
        if net.output_dim() != NUM_ACTIONS || net.input_dim() != obs_dim {
            return Err(ShapeMismatch {
                inputs: net.input_dim(),
                outputs: net.output_dim(),
                obs_dim,
            });
        }
        Ok(Self {
            net,
            ws: MlpWorkspace::new(),
            batch: Vec::new(),
            ids: Vec::new(),
            epsilon: 0.0,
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

    /// Greedy actions, then each active flight independently explores with probability
    /// `epsilon` (behind the shield, an explored action that would leave the sector gives
    /// way like a greedy one).
    pub fn act_explore(&mut self, env: &Env, epsilon: f64, rng: &mut impl Rng, actions: &mut [u8]) {
        self.act(env, actions);
        for (k, &i) in self.ids.iter().enumerate() {
            if rng.random::<f64>() < epsilon {
                actions[i] = rng.random_range(0..NUM_ACTIONS as u8);
                if self.shield {
                    // The workspace still holds `act`'s forward pass: the flights' Q-values.
                    let q = &self.ws.output_slice()[k * NUM_ACTIONS..(k + 1) * NUM_ACTIONS];
                    actions[i] =
                        super::shield::keep_inside(env, i, actions[i], super::shield::ranked_by(q));
                }
            }
        }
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
        let q = self
            .net
            .forward(&self.batch, self.ids.len(), &mut self.ws)
            .expect("network input checked against the layout at load");
        for (k, &i) in self.ids.iter().enumerate() {
            let col = q.column(k);
            let mut best = 0;
            for a in 1..NUM_ACTIONS {
                if col[a] > col[best] {
                    best = a;
                }
            }
            actions[i] = best as u8;
        }
        if self.shield {
            for (k, &i) in self.ids.iter().enumerate() {
                let q = &self.ws.output_slice()[k * NUM_ACTIONS..(k + 1) * NUM_ACTIONS];
                actions[i] =
                    super::shield::keep_inside(env, i, actions[i], super::shield::ranked_by(q));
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

    /// Exits over `episodes` episodes of purely random exploration (epsilon 1).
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
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut acts = vec![0u8; 10];
        let mut n = 0;
        for seed in 1..=episodes {
            env.reset(seed).unwrap();
            while !env.is_over() {
                p.act_explore(&env, 1.0, &mut rng, &mut acts);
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
    fn explored_actions_stay_behind_the_shield() {
        assert!(exits(false, 3) > 0);
        assert_eq!(exits(true, 3), 0);
    }
}
