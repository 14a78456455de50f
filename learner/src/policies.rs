//! Policies by name, as the command line gives them.

use std::path::{Path, PathBuf};

use airsep::policy::{Policy, dqn::DqnPolicy, mvp::MvpPolicy, none::NonePolicy, roa::RoaPolicy};
use anyhow::{Context, Result, bail};

/// The names `--policy` accepts.
pub const POLICY_NAMES: [&str; 4] = ["none", "roa", "mvp", "dqn"];

/// File name of the shipped model in the workspace's `models/` directory.
pub const SHIPPED_MODEL: &str = "airsep-dqn.bin";

/// The shipped model `dqn` flies when no checkpoint is given: `$AIRSEP_MODEL` if set,
/// else `models/airsep-dqn.bin` of the workspace the executable was built in (found
/// from the executable's own path, `target/<profile>/`, then from the source tree).
pub fn shipped_model() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("AIRSEP_MODEL") {
        return Some(PathBuf::from(p));
    }
    let mut candidates = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1).take(4) {
            candidates.push(dir.join("models").join(SHIPPED_MODEL));
        }
    }
    candidates.push(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("models")
            .join(SHIPPED_MODEL),
    );
    candidates.into_iter().find(|p| p.is_file())
}

/// The policy called `name`; `dqn` loads its network from `checkpoint`, or from the
/// shipped model when there is none.
pub fn make(name: &str, checkpoint: Option<&Path>, obs_dim: usize) -> Result<Box<dyn Policy>> {
    Ok(match name {
        "none" => Box::new(NonePolicy),
        "roa" => Box::new(RoaPolicy::new()),
        "mvp" => Box::new(MvpPolicy::new()),
        "dqn" => {
            let shipped = shipped_model();
            let path = checkpoint.or(shipped.as_deref()).context(
                "--policy dqn needs --checkpoint FILE (a checkpoint of `airsep-learner train` or a \
                 model file), or the shipped models/airsep-dqn.bin (or $AIRSEP_MODEL)",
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dqn_without_checkpoint_uses_the_model_named_by_airsep_model() {
        // A missing file named by AIRSEP_MODEL is the one tried (and reported).
        // SAFETY: the only test of this binary that touches the environment.
        unsafe { std::env::set_var("AIRSEP_MODEL", "/nonexistent/airsep-model.bin") };
        let e = make("dqn", None, 35).err().unwrap();
        assert!(
            format!("{e:#}").contains("/nonexistent/airsep-model.bin"),
            "{e:#}"
        );
        unsafe { std::env::remove_var("AIRSEP_MODEL") };
    }
}
