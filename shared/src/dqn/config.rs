//! Every DQN learning hyperparameter in one serde struct, each documented with
//! its meaning and default, and the thesis preset (docs/model.md#learning, thesis
//! Table 4.3).

use serde::{Deserialize, Serialize};

use super::DqnError;
use super::epsilon::EpsilonSchedule;
use crate::nn::{AdamConfig, DeepSets, dueling};
use crate::obs::knn::{KNN_OWN_FEATURES, KNN_ROW_FEATURES, KnnShape};

/// The network's input shape (`dqn.encoder`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Encoder {
    /// A plain fully connected network on the whole observation.
    #[default]
    #[serde(rename = "mlp")]
    Mlp,
    /// A shared per-intruder network with mean pooling (nn::deepsets); knn layouts only.
    #[serde(rename = "deepsets")]
    DeepSets,
}

/// DQN hyperparameters. Missing fields in a config file take their defaults;
/// unknown fields are rejected so a misspelt hyperparameter cannot be ignored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DqnConfig {
    /// Sizes of the hidden layers between the observation input and the
    /// Q-value output, each followed by a ReLU. Default `[64, 64, 64]`
    /// (network 35-64-64-64-10).
    pub hidden_sizes: Vec<usize>,
    /// Adam learning rate. Default 1e-4.
    pub lr: f64,
    /// Adam first-moment decay rate. Default 0.9.
    pub adam_beta1: f64,
    /// Adam second-moment decay rate. Default 0.999.
    pub adam_beta2: f64,
    /// Adam denominator epsilon. Default 1e-8.
    pub adam_eps: f64,
    /// Huber (smooth L1) loss threshold between its quadratic and linear
    /// parts, in units of TD error. Default 1.
    pub huber_beta: f64,
    /// Discount factor gamma of the TD target. Default 0.98.
    pub gamma: f64,
    /// Transitions per learn step (minibatch size). Default 64.
    pub batch_size: usize,
    /// Replay buffer capacity in transitions; the oldest is overwritten when
    /// full. Default 10,000.
    pub replay_capacity: usize,
    /// Learn steps between target-network updates. Default 10.
    pub target_update_every: u64,
    /// Target update coefficient: target = tau * online + (1 - tau) * target;
    /// 1 is a hard copy. Default 1.
    pub tau: f64,
    /// Double DQN: the online network picks the next action and the target
    /// network values it, which curbs max-operator overestimation. Default false.
    pub double_dqn: bool,
    /// Dueling heads (Wang et al. 2016): the last hidden layer becomes two streams
    /// of its size, one estimating the state value V(s), one the advantages
    /// A(s, a); Q = V + A - mean(A). Actors receive the equivalent plain network
    /// (one layer wider). Default false.
    pub dueling: bool,
    /// Steps per return: a transition carries `r_t + ... + gamma^(n-1) r_(t+n-1)`
    /// and bootstraps from s_(t+n) with gamma^n, so a late reward (an arrival, an
    /// exit) reaches the action that earned it n times sooner. 1 is plain
    /// one-step DQN. Default 1.
    pub n_step: usize,
    /// Prioritised replay (Schaul et al. 2016, Ape-X): transitions are drawn with
    /// probability proportional to priority^alpha, priority = |TD error| +
    /// priority_eps, first computed by the actor that flew it, then refreshed after
    /// each learn step; importance weights (N P)^-beta correct the bias. Default false.
    pub prioritized: bool,
    /// How strongly priorities skew sampling: 0 is uniform. Default 0.6.
    pub priority_alpha: f64,
    /// Importance-sampling correction exponent: 1 removes all bias. Default 0.4.
    pub priority_beta: f64,
    /// Added to every |TD error| so no transition is never drawn. Default 1e-3.
    pub priority_eps: f64,
    /// Exploration floor, epsilon after infinitely many environment steps. Default 0.1.
    pub eps_min: f64,
    /// Exploration at the first environment step. Default 1.
    pub eps_max: f64,
    /// Exponential decay rate of epsilon per environment step (thesis eq. 1.13). Default 1e-4.
    pub eps_decay: f64,
    /// Replay transitions required before the first learn step, so early
    /// minibatches are not drawn from a handful of correlated transitions.
    /// Default 1,000.
    pub learning_starts: usize,
    /// Network shape: "mlp" (fully connected on the whole observation) or "deepsets"
    /// (the same weights read every intruder row, then a mean over the rows; only for the
    /// knn observation layouts). Default "mlp".
    pub encoder: Encoder,
    /// Widths of the deepsets per-intruder layers (the ownship row gets its own block of
    /// the same widths); `hidden_sizes` follow the pooling. Default `[64]`.
    pub encoder_sizes: Vec<usize>,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self::thesis()
    }
}

impl DqnConfig {
    /// The thesis' own values (docs/model.md#learning).
    pub fn thesis() -> Self {
        let adam = AdamConfig::default();
        Self {
            hidden_sizes: vec![64, 64, 64],
            lr: 1e-4,
            adam_beta1: adam.beta1,
            adam_beta2: adam.beta2,
            adam_eps: adam.eps,
            huber_beta: 1.0,
            gamma: 0.98,
            batch_size: 64,
            replay_capacity: 10_000,
            target_update_every: 10,
            tau: 1.0,
            double_dqn: false,
            dueling: false,
            n_step: 1,
            prioritized: false,
            priority_alpha: 0.6,
            priority_beta: 0.4,
            priority_eps: 1e-3,
            eps_min: 0.1,
            eps_max: 1.0,
            eps_decay: 1e-4,
            learning_starts: 1_000,
            encoder: Encoder::Mlp,
            encoder_sizes: vec![64],
        }
    }

    /// Adam settings taken from this config.
    pub fn adam(&self) -> AdamConfig {
        AdamConfig {
            lr: self.lr,
            beta1: self.adam_beta1,
            beta2: self.adam_beta2,
            eps: self.adam_eps,
        }
    }

    /// Exploration schedule taken from this config.
    pub fn epsilon(&self) -> EpsilonSchedule {
        EpsilonSchedule {
            min: self.eps_min,
            max: self.eps_max,
            decay: self.eps_decay,
        }
    }

    /// Layer sizes of the Q-network for this observation and action count.
    ///
    /// This is the network actors fly and models ship: under `dueling` it is the
    /// plain network equivalent to the two-stream one the learner trains, whose last
    /// hidden layer holds both streams (twice as wide).
    pub fn layer_sizes(&self, obs_dim: usize, n_actions: usize) -> Vec<usize> {
        let shaped = self
            .dueling
            .then(|| dueling::acting_sizes(obs_dim, &self.trunk(obs_dim), n_actions));
        shaped
            .and_then(Result::ok)
            .unwrap_or_else(|| self.plain_sizes(obs_dim, n_actions))
    }

    /// Layer sizes of the network the learner trains: [`Self::layer_sizes`], except
    /// that under `dueling` the output is V(s) followed by the n advantages.
    pub fn train_layer_sizes(&self, obs_dim: usize, n_actions: usize) -> Vec<usize> {
        let shaped = self
            .dueling
            .then(|| dueling::raw_sizes(obs_dim, &self.trunk(obs_dim), n_actions));
        shaped
            .and_then(Result::ok)
            .unwrap_or_else(|| self.plain_sizes(obs_dim, n_actions))
    }

    /// `[obs, hidden.., n_actions]`; also the fallback for a dueling configuration the
    /// head cannot build, which `validate` refuses before any network is made.
    fn plain_sizes(&self, obs_dim: usize, n_actions: usize) -> Vec<usize> {
        let trunk = self.trunk(obs_dim);
        let mut s = Vec::with_capacity(trunk.len() + 2);
        s.push(obs_dim);
        s.extend_from_slice(&trunk);
        s.push(n_actions);
        s
    }

    /// The hidden layers: `hidden_sizes`, after the deepsets encoder's layers under
    /// `encoder = "deepsets"` (when `obs_dim` is a knn observation).
    fn trunk(&self, obs_dim: usize) -> Vec<usize> {
        match self.deepsets(obs_dim) {
            Some(Ok(d)) => {
                let mut t = d.encoder_layer_sizes();
                t.extend_from_slice(&self.hidden_sizes);
                t
            }
            _ => self.hidden_sizes.clone(),
        }
    }

    /// The deepsets structure for `obs_dim`-float observations under `encoder =
    /// "deepsets"` (None under "mlp"); an error names the field when `obs_dim` is not a
    /// knn observation or the widths are invalid.
    pub fn deepsets(&self, obs_dim: usize) -> Option<Result<DeepSets, DqnError>> {
        if self.encoder != Encoder::DeepSets {
            return None;
        }
        let Some(shape) = KnnShape::from_dim(obs_dim) else {
            return Some(Err(DqnError::Config(format!(
                "dqn.encoder = \"deepsets\" reads intruder rows: it needs a knn observation \
                 layout (sim.obs_layout = \"knn8\" or \"knn16\"), got a {obs_dim}-float one"
            ))));
        };
        Some(
            DeepSets::new(
                shape.k,
                KNN_ROW_FEATURES,
                KNN_OWN_FEATURES,
                &self.encoder_sizes,
            )
            .map_err(|e| DqnError::Config(format!("dqn.encoder_sizes: {e}"))),
        )
    }

    /// Checks every value is in its valid range.
    pub fn validate(&self) -> Result<(), DqnError> {
        let bad = |msg: String| Err(DqnError::Config(msg));
        if self.hidden_sizes.contains(&0) {
            return bad(format!(
                "hidden_sizes {:?} contains a zero",
                self.hidden_sizes
            ));
        }
        self.adam()
            .validate()
            .map_err(|e| DqnError::Config(e.to_string()))?;
        if !(self.huber_beta >= 0.0 && self.huber_beta.is_finite()) {
            return bad(format!(
                "huber_beta {} must be finite and >= 0",
                self.huber_beta
            ));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad(format!("gamma {} must be in [0, 1]", self.gamma));
        }
        if self.batch_size == 0 {
            return bad("batch_size must be positive".into());
        }
        if self.replay_capacity == 0 {
            return bad("replay_capacity must be positive".into());
        }
        if self.target_update_every == 0 {
            return bad("target_update_every must be at least 1".into());
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad(format!("tau {} must be in (0, 1]", self.tau));
        }
        if !(1..=64).contains(&self.n_step) {
            return bad(format!("n_step {} must be between 1 and 64", self.n_step));
        }
        if self.encoder == Encoder::DeepSets
            && (self.encoder_sizes.is_empty() || self.encoder_sizes.contains(&0))
        {
            return bad(format!(
                "dqn.encoder_sizes {:?} must be a non-empty list of positive widths",
                self.encoder_sizes
            ));
        }
        if self.dueling && self.hidden_sizes.is_empty() {
            return bad("dueling needs at least one hidden layer to split into streams".into());
        }
        for (name, v, lo, hi) in [
            ("priority_alpha", self.priority_alpha, 0.0, 1.0),
            ("priority_beta", self.priority_beta, 0.0, 1.0),
        ] {
            if !(lo..=hi).contains(&v) {
                return bad(format!("{name} {v} must be in [{lo}, {hi}]"));
            }
        }
        if !(self.priority_eps > 0.0 && self.priority_eps.is_finite()) {
            return bad(format!(
                "priority_eps {} must be finite and > 0",
                self.priority_eps
            ));
        }
        self.epsilon().validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_preset_matches_spec_section_9() {
        let c = DqnConfig::thesis();
        assert_eq!(c.layer_sizes(35, 10), vec![35, 64, 64, 64, 10]);
        assert_eq!((c.lr, c.gamma, c.tau, c.huber_beta), (1e-4, 0.98, 1.0, 1.0));
        assert_eq!(
            (c.batch_size, c.replay_capacity, c.target_update_every),
            (64, 10_000, 10)
        );
        assert_eq!((c.eps_min, c.eps_max, c.eps_decay), (0.1, 1.0, 1e-4));
        assert!(!c.double_dqn && !c.dueling && !c.prioritized);
        assert_eq!(c.n_step, 1);
        c.validate().unwrap();
        assert_eq!(DqnConfig::default(), c);
    }

    #[test]
    fn dueling_widens_the_last_hidden_layer_and_trains_v_plus_a() {
        let c = DqnConfig {
            dueling: true,
            ..DqnConfig::default()
        };
        assert_eq!(c.layer_sizes(35, 10), [35, 64, 64, 128, 10]);
        assert_eq!(c.train_layer_sizes(35, 10), [35, 64, 64, 128, 11]);
        let plain = DqnConfig::default();
        assert_eq!(plain.train_layer_sizes(35, 10), plain.layer_sizes(35, 10));
    }

    #[test]
    fn invalid_values_are_rejected() {
        for c in [
            DqnConfig {
                gamma: 1.5,
                ..DqnConfig::default()
            },
            DqnConfig {
                tau: 0.0,
                ..DqnConfig::default()
            },
            DqnConfig {
                batch_size: 0,
                ..DqnConfig::default()
            },
            DqnConfig {
                target_update_every: 0,
                ..DqnConfig::default()
            },
            DqnConfig {
                hidden_sizes: vec![64, 0],
                ..DqnConfig::default()
            },
            DqnConfig {
                lr: 0.0,
                ..DqnConfig::default()
            },
            DqnConfig {
                n_step: 0,
                ..DqnConfig::default()
            },
            DqnConfig {
                n_step: 65,
                ..DqnConfig::default()
            },
            DqnConfig {
                dueling: true,
                hidden_sizes: vec![],
                ..DqnConfig::default()
            },
            DqnConfig {
                priority_alpha: 1.5,
                ..DqnConfig::default()
            },
            DqnConfig {
                priority_eps: 0.0,
                ..DqnConfig::default()
            },
            DqnConfig {
                eps_min: 0.5,
                eps_max: 0.2,
                ..DqnConfig::default()
            },
        ] {
            assert!(matches!(c.validate(), Err(DqnError::Config(_))), "{c:?}");
        }
    }

    #[test]
    fn serde_round_trip_and_partial_files_take_defaults() {
        let c = DqnConfig {
            double_dqn: true,
            tau: 0.005,
            ..DqnConfig::default()
        };
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&c, cfg).unwrap();
        let (back, _): (DqnConfig, _) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, c);
        let partial: DqnConfig =
            serde_json::from_str(r#"{"gamma": 0.9, "double_dqn": true}"#).unwrap();
        assert_eq!(
            partial,
            DqnConfig {
                gamma: 0.9,
                double_dqn: true,
                ..DqnConfig::default()
            }
        );
        assert!(serde_json::from_str::<DqnConfig>(r#"{"gama": 0.9}"#).is_err());
    }
}
