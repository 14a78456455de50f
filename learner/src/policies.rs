//! Policies by name, as the command line gives them.

use std::path::Path;

use airsep::policy::{Policy, dqn::DqnPolicy, mvp::MvpPolicy, none::NonePolicy, roa::RoaPolicy};
use anyhow::{Context, Result, bail};

/// The names `--policy` accepts.
pub const POLICY_NAMES: [&str; 4] = ["none", "roa", "mvp", "dqn"];

/// The policy called `name`; `dqn` loads its network from `checkpoint`.
pub fn make(name: &str, checkpoint: Option<&Path>, obs_dim: usize) -> Result<Box<dyn Policy>> {
    Ok(match name {
        "none" => Box::new(NonePolicy),
        "roa" => Box::new(RoaPolicy::new()),
        "mvp" => Box::new(MvpPolicy::new()),
        "dqn" => {
            let path = checkpoint.context(
                "--policy dqn needs --checkpoint FILE (a checkpoint of `airsep-learner train`)",
            )?;
            let net = airsep::checkpoint::load_policy_net(path)
                .with_context(|| format!("loading the dqn policy from {}", path.display()))?;
            Box::new(DqnPolicy::new(net, obs_dim).with_context(|| path.display().to_string())?)
        }
        other => bail!(
            "--policy `{other}`: expected one of {}",
            POLICY_NAMES.join(", ")
        ),
    })
}
