//! The whole training state, checkpointed and resumed: configuration, agent, replay,
//! counters, generators, the inline episode in flight. Its field order is its bincode
//! layout (checkpoint format 7, see docs/architecture.md): do not reorder.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dqn::{Agent, ReplayBuffer};
use crate::run_config::RunConfig;

/// The episode the inline trainer was flying when the checkpoint was taken: its seed and
/// the actions (and continuous commands) so far, replayed on resume to restore the
/// simulator exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EpisodeInFlight {
    /// Scenario seed.
    pub seed: u64,
    /// Actions of every step so far, flights x steps, step-major.
    pub actions: Vec<u8>,
    /// The continuous commands flown so far (a residual over `mvp_bs`), in order: the
    /// index into `actions` of the flight-step, commanded track (rad), speed (m/s).
    pub commands: Vec<(u64, f64, f64)>,
}

/// Everything training needs to continue as if it had never stopped.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainState {
    /// The run's resolved configuration.
    pub config: RunConfig,
    /// Observation layout name the network reads (a name no layout has is refused when
    /// the checkpoint is read, so a damaged one never reaches the learner).
    #[serde(deserialize_with = "known_layout")]
    pub layout: String,
    /// Online and target networks, Adam moments and step, learn-step count.
    pub agent: Agent,
    /// The replay buffer's whole contents.
    pub replay: ReplayBuffer,
    /// Environment steps taken (drives epsilon).
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Transitions inserted into replay.
    pub transitions: u64,
    /// Rate limiter: learn steps owed but not yet taken (fractional).
    pub learn_credit: f64,
    /// Weight version last published.
    pub weights_version: u64,
    /// Exploration draws.
    pub explore_rng: ChaCha8Rng,
    /// Replay sampling draws.
    pub sample_rng: ChaCha8Rng,
    /// Inline mode: the episode in flight.
    pub episode: Option<EpisodeInFlight>,
    /// Training wall-clock seconds so far.
    pub elapsed_s: f64,
}

impl TrainState {
    /// Learn steps taken so far.
    pub fn learn_steps(&self) -> u64 {
        self.agent.learn_steps()
    }

    /// Exploration rate after the environment steps taken so far.
    pub fn epsilon(&self) -> f64 {
        self.agent.epsilon(self.env_steps)
    }
}

/// A layout name as stored, refused unless some observation layout has it.
fn known_layout<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    let name = <String as serde::Deserialize>::deserialize(d)?;
    match crate::obs::ObsLayout::from_name(&name) {
        Some(_) => Ok(name),
        None => Err(serde::de::Error::custom(format!(
            "observation layout `{name}` is none this build knows"
        ))),
    }
}
