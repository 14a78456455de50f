//! Model files (a network and its observation layout, small enough to ship) and reading
//! the network to evaluate from a model file or a training checkpoint.

use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{CheckpointError, Kind, decode};
use crate::nn::Mlp;
use crate::obs::ObsLayout;
use crate::policy::dqn::DqnLevers;
use crate::training::TrainState;

/// The first format version whose `ModelFile` records the levers; older model files
/// are read as [`ModelFileV2`] and fly with none.
pub const LEVERS_MODEL_VERSION: u32 = 6;

/// A trained network for evaluation, small enough to ship.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelFile {
    /// Observation layout name.
    pub layout: String,
    /// The Q-network.
    pub net: Mlp,
    /// How it was made (free text: command, steps).
    pub provenance: String,
    /// How its actions are flown (residual base, shield), as it was trained.
    pub levers: DqnLevers,
}

/// A model file of format versions 2 to 5, before the levers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelFileV2 {
    /// Observation layout name.
    pub layout: String,
    /// The Q-network.
    pub net: Mlp,
    /// How it was made.
    pub provenance: String,
}

impl ModelFile {
    /// A model flown without levers (as every model before format version 6).
    pub fn new(layout: String, net: Mlp, provenance: String) -> Self {
        Self {
            layout,
            net,
            provenance,
            levers: DqnLevers::default(),
        }
    }

    /// Decodes a model file of any readable version (`origin` names it in errors).
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Self, CheckpointError> {
        let version = bytes
            .get(8..12)
            .map_or(0, |v| u32::from_le_bytes(v.try_into().expect("4 bytes")));
        if version < LEVERS_MODEL_VERSION {
            let old: ModelFileV2 = decode(bytes, Kind::Model, origin)?;
            return Ok(Self::new(old.layout, old.net, old.provenance));
        }
        decode(bytes, Kind::Model, origin)
    }

    /// Reads a model file of any readable version.
    pub fn read(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = fs::read(path).map_err(|cause| CheckpointError::Io {
            path: path.display().to_string(),
            cause,
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }
}

/// What evaluation flies from a checkpoint or a model file.
#[derive(Debug, Clone)]
pub struct LoadedPolicy {
    /// The network.
    pub net: Mlp,
    /// The observation layout it reads.
    pub layout: ObsLayout,
    /// How its actions are flown: a model file's record, a checkpoint's `[train]`.
    pub levers: DqnLevers,
}

/// The network to evaluate from a checkpoint or a model file, whichever `path` is.
pub fn load_policy_net(path: &Path) -> Result<Mlp, CheckpointError> {
    load_policy(path).map(|(net, _)| net)
}

/// The network to evaluate and the observation layout it reads, from a checkpoint or a
/// model file: a simulator flying it must write that layout (`SimConfig::obs_layout`).
pub fn load_policy(path: &Path) -> Result<(Mlp, ObsLayout), CheckpointError> {
    load_policy_with_levers(path).map(|p| (p.net, p.layout))
}

/// As [`load_policy`], with the levers the policy was trained with.
pub fn load_policy_with_levers(path: &Path) -> Result<LoadedPolicy, CheckpointError> {
    let bytes = fs::read(path).map_err(|cause| CheckpointError::Io {
        path: path.display().to_string(),
        cause,
    })?;
    let origin = path.display().to_string();
    if bytes.len() > 12 && bytes[12] == Kind::Model as u8 {
        let m = ModelFile::from_bytes(&bytes, &origin)?;
        let layout =
            checked_layout(&m.layout, &m.net).map_err(|message| CheckpointError::Decode {
                path: origin.clone(),
                message,
            })?;
        return Ok(LoadedPolicy {
            net: m.net,
            layout,
            levers: m.levers,
        });
    }
    let s: TrainState = decode(&bytes, Kind::Train, &origin)?;
    LoadedPolicy::of_train_state(&s, &origin)
}

impl LoadedPolicy {
    /// The policy a decoded training checkpoint flies (`origin` names it in errors): for a
    /// caller that has the state already and should not read the file again.
    pub fn of_train_state(s: &TrainState, origin: &str) -> Result<Self, CheckpointError> {
        let decode_err = |message: String| CheckpointError::Decode {
            path: origin.to_string(),
            message,
        };
        let net = s
            .agent
            .policy_net()
            .map_err(|e| decode_err(e.to_string()))?
            .into_owned();
        let layout = checked_layout(&s.layout, &net).map_err(decode_err)?;
        Ok(LoadedPolicy {
            net,
            layout,
            levers: s.config.train.levers(),
        })
    }
}

/// The layout called `layout`, if it exists and `net` reads its size.
fn checked_layout(layout: &str, net: &Mlp) -> Result<ObsLayout, String> {
    let l = ObsLayout::from_name(layout)
        .ok_or_else(|| format!("unknown observation layout `{layout}`"))?;
    if net.input_dim() != l.dim() {
        return Err(format!(
            "the network reads {} inputs, its layout `{layout}` has {}",
            net.input_dim(),
            l.dim()
        ));
    }
    Ok(l)
}
