//! Model files (a network and its observation layout, small enough to ship) and reading
//! the network to evaluate from a model file or a training checkpoint.

use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{CheckpointError, Kind, decode};
use crate::nn::Mlp;
use crate::obs::ObsLayout;
use crate::training::TrainState;

/// A trained network for evaluation, small enough to ship.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelFile {
    /// Observation layout name.
    pub layout: String,
    /// The Q-network.
    pub net: Mlp,
    /// How it was made (free text: command, steps).
    pub provenance: String,
}

/// The network to evaluate from a checkpoint or a model file, whichever `path` is.
pub fn load_policy_net(path: &Path) -> Result<Mlp, CheckpointError> {
    load_policy(path).map(|(net, _)| net)
}

/// The network to evaluate and the observation layout it reads, from a checkpoint or a
/// model file: a simulator flying it must write that layout (`SimConfig::obs_layout`).
pub fn load_policy(path: &Path) -> Result<(Mlp, ObsLayout), CheckpointError> {
    let bytes = fs::read(path).map_err(|cause| CheckpointError::Io {
        path: path.display().to_string(),
        cause,
    })?;
    let origin = path.display().to_string();
    let check_layout = |layout: &str, net: &Mlp| {
        let Some(l) = ObsLayout::from_name(layout) else {
            return Err(CheckpointError::Decode {
                path: origin.clone(),
                message: format!("unknown observation layout `{layout}`"),
            });
        };
        if net.input_dim() != l.dim() {
            return Err(CheckpointError::Decode {
                path: origin.clone(),
                message: format!(
                    "the network reads {} inputs, its layout `{layout}` has {}",
                    net.input_dim(),
                    l.dim()
                ),
            });
        }
        Ok(l)
    };
    if bytes.len() > 12 && bytes[12] == Kind::Model as u8 {
        let m: ModelFile = decode(&bytes, Kind::Model, &origin)?;
        let l = check_layout(&m.layout, &m.net)?;
        return Ok((m.net, l));
    }
    let s: TrainState = decode(&bytes, Kind::Train, &origin)?;
    let net = s
        .agent
        .policy_net()
        .map_err(|e| CheckpointError::Decode {
            path: origin.clone(),
            message: e.to_string(),
        })?
        .into_owned();
    let l = check_layout(&s.layout, &net)?;
    Ok((net, l))
}
