//! Policies by name, as the command line gives them.

use std::path::{Path, PathBuf};

use airsep::obs::ObsLayout;
use airsep::policy::{Named, Policy, by_name, dqn::DqnPolicy};
use anyhow::{Context, Result, bail};

pub use airsep::policy::{POLICY_NAMES, SHIELD_SUFFIX};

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

/// The policy called `name` and, for `dqn`, the observation layout its network reads:
/// the simulator that flies it must write that layout (`SimConfig::obs_layout`).
pub fn make_for_model(
    name: &str,
    checkpoint: Option<&Path>,
) -> Result<(Box<dyn Policy + Send>, Option<ObsLayout>)> {
    let mut layout = None;
    let p: Box<dyn Policy + Send> = match by_name(name) {
        Some(Named::Rule(p)) => p,
        Some(Named::Dqn { shield }) => {
            let shipped = shipped_model();
            let path = checkpoint.or(shipped.as_deref()).context(
                "--policy dqn needs --checkpoint FILE (a checkpoint of `airsep-learner train` or a \
                 model file), or the shipped models/airsep-dqn.bin (or $AIRSEP_MODEL)",
            )?;
            let m = airsep::checkpoint::load_policy_with_levers(path)
                .with_context(|| format!("loading the dqn policy from {}", path.display()))?;
            layout = Some(m.layout);
            let p = DqnPolicy::new(m.net, m.layout.dim())
                .with_context(|| path.display().to_string())?;
            // The levers it was trained with (residual base, shield) fly with it.
            let p = if shield { p.with_exit_shield() } else { p };
            Box::new(p.with_levers(m.levers))
        }
        None => bail!(
            "--policy `{name}`: expected one of {}, each optionally with `{SHIELD_SUFFIX}`",
            POLICY_NAMES.join(", ")
        ),
    };
    Ok((p, layout))
}

/// The layout `sim` must write to fly every policy of `layouts` (the `make_for_model`
/// answers): the models' own layout, or `sim`'s when no model is flown; two models of
/// different layouts cannot share one simulator.
pub fn layout_for(
    configured: ObsLayout,
    layouts: impl IntoIterator<Item = Option<ObsLayout>>,
) -> Result<ObsLayout> {
    let mut want: Option<ObsLayout> = None;
    for l in layouts.into_iter().flatten() {
        match want {
            Some(w) if w != l => bail!(
                "the models read different observation layouts (`{}` and `{}`)",
                w.name(),
                l.name()
            ),
            _ => want = Some(l),
        }
    }
    Ok(want.unwrap_or(configured))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dqn_without_checkpoint_uses_the_model_named_by_airsep_model() {
        // A missing file named by AIRSEP_MODEL is the one tried (and reported).
        // SAFETY: the only test of this binary that touches the environment.
        unsafe { std::env::set_var("AIRSEP_MODEL", "/nonexistent/airsep-model.bin") };
        let e = make_for_model("dqn", None).err().unwrap();
        assert!(
            format!("{e:#}").contains("/nonexistent/airsep-model.bin"),
            "{e:#}"
        );
        unsafe { std::env::remove_var("AIRSEP_MODEL") };
    }

    #[test]
    fn a_model_sets_the_layout_the_simulator_writes() {
        use ObsLayout::*;
        assert_eq!(layout_for(Thesis35, [None, None]).unwrap(), Thesis35);
        assert_eq!(
            layout_for(Thesis35, [None, Some(Boundary40)]).unwrap(),
            Boundary40
        );
        assert_eq!(layout_for(Boundary40, [Some(Thesis35)]).unwrap(), Thesis35);
        assert!(layout_for(Thesis35, [Some(Thesis35), Some(Boundary40)]).is_err());
    }
}
