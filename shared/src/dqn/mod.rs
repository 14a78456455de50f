//! Deep Q-Network learning: the replay buffer, the exploration schedule, the
//! hyperparameters and the agent whose learn step trains the one Q-network
//! shared by every aircraft (docs/model.md#learning).

pub mod agent;
pub mod config;
pub mod epsilon;
mod learn_pool;
mod loss;
pub mod nstep;
pub mod priority;
pub mod replay;
pub mod td;

pub use agent::{Agent, LearnStats};
pub use config::DqnConfig;
pub use epsilon::EpsilonSchedule;
pub use nstep::NStep;
pub use priority::SumTree;
pub use replay::{Batch, Prioritization, ReplayBuffer, Transition};
pub use td::td_errors;

use crate::nn::NnError;

/// Errors from the replay buffer, the agent and its configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DqnError {
    /// The network maths rejected its input.
    #[error(transparent)]
    Nn(#[from] NnError),
    /// A hyperparameter is outside its valid range.
    #[error("invalid DQN configuration: {0}")]
    Config(String),
    /// A slice argument has the wrong length.
    #[error("{what} has {got} values, expected {expected}")]
    Length {
        /// Which argument was wrong.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Length that was supplied.
        got: usize,
    },
    /// An index past the end of a batch.
    #[error("index {index} is out of range for a batch of {len}")]
    IndexOutOfRange {
        /// The index that was supplied.
        index: usize,
        /// The batch length.
        len: usize,
    },
    /// A NaN or infinity in data that would poison training.
    #[error("{what} contains a non-finite value")]
    NonFinite {
        /// Which argument held it.
        what: &'static str,
    },
    /// Sampling was asked of a buffer holding no transition.
    #[error("replay buffer is empty")]
    EmptyReplay,
    /// A deserialised value is internally inconsistent.
    #[error("corrupt DQN state: {0}")]
    Corrupt(String),
}
