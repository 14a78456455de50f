//! Neural-network maths for the DQN: a batched f32 multilayer perceptron on
//! nalgebra, the Huber loss on selected outputs, and the Adam optimiser.
//!
//! Activations are stored as (features x batch) column-major matrices, so one
//! observation is one contiguous column and every layer is a single
//! `W (out x in) * X (in x batch)` product on one of the [`kernel`]s.

pub mod adam;
pub mod deepsets;
pub mod dueling;
pub mod kernel;
pub mod loss;
pub mod mlp;

pub use adam::{Adam, AdamConfig, AdamStep};
pub use deepsets::DeepSets;
pub use dueling::DuelingHead;
pub use kernel::{Kernel, active_kernel, use_kernel};
pub use loss::{huber, huber_grad, huber_selected, huber_selected_weighted};
pub use mlp::{Mlp, MlpWorkspace};

/// Errors from building, feeding or updating a network.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NnError {
    /// The layer list must name at least the input and the output layer.
    #[error("a network needs at least an input and an output size, got {0} sizes")]
    TooFewLayers(usize),
    /// Every layer must have at least one unit.
    #[error("layer sizes must all be positive, got {0:?}")]
    ZeroSizedLayer(Vec<usize>),
    /// A flat parameter (or gradient) vector does not match the network.
    #[error("parameter vector has {got} values, the network has {expected}")]
    ParamLength {
        /// Number of parameters of the network.
        expected: usize,
        /// Length that was supplied.
        got: usize,
    },
    /// An input slice is not `input_dim * n` long.
    #[error("input has {got} values, expected {expected} ({n} rows of {dim})")]
    InputLength {
        /// `dim * n`.
        expected: usize,
        /// Length that was supplied.
        got: usize,
        /// Declared number of rows (batch size).
        n: usize,
        /// Input dimension of the network.
        dim: usize,
    },
    /// A per-sample slice (actions, targets) does not match the batch size.
    #[error("{what} has {got} entries, the batch has {expected}")]
    BatchLength {
        /// Which argument was wrong.
        what: &'static str,
        /// Batch size.
        expected: usize,
        /// Length that was supplied.
        got: usize,
    },
    /// An action index does not name an output of the network.
    #[error("action {action} at batch row {row} is out of range for {outputs} outputs")]
    ActionOutOfRange {
        /// The offending action.
        action: u8,
        /// Its row in the batch.
        row: usize,
        /// Number of network outputs.
        outputs: usize,
    },
    /// Training needs at least one sample.
    #[error("empty batch")]
    EmptyBatch,
    /// `backward` was called on a workspace that holds no matching forward pass.
    #[error("workspace holds no forward pass of this network with batch {batch}")]
    NoForwardPass {
        /// Batch size that `backward` was given.
        batch: usize,
    },
    /// An optimiser or loss hyperparameter is outside its valid range.
    #[error("invalid hyperparameter: {0}")]
    InvalidHyperparameter(String),
    /// A deserialised value is internally inconsistent.
    #[error("corrupt network data: {0}")]
    Corrupt(String),
}
