//! Policies by name, as the command line gives them.

use std::path::{Path, PathBuf};

use airsep::checkpoint::LoadedPolicy;
use airsep::obs::ObsLayout;
use airsep::policy::{Named, Policy, by_name, dqn::DqnPolicy};
use airsep::training::TrainState;
use anyhow::{Context, Result, bail};

pub use airsep::policy::{POLICY_NAMES, SHIELD_SUFFIX};

/// File name of the shipped model in the workspace's `models/` directory.
pub const SHIPPED_MODEL: &str = "airsep-dqn.bin";

/// The preset whose shipped model flies every realistic preset that has none of its own.
pub const REALISTIC_FALLBACK: &str = "realistic-25";

/// The file name of the model shipped for `preset`'s base (`+noise`/`+delay` stripped):
/// `airsep-dqn.bin` for `thesis`, `airsep-dqn-<base>.bin` otherwise.
pub fn shipped_model_name(preset: &str) -> String {
    match preset.split('+').next().unwrap_or_default() {
        "" | "thesis" => SHIPPED_MODEL.to_string(),
        base => format!("airsep-dqn-{base}.bin"),
    }
}

/// The directories searched for shipped models: `models/` beside the executable
/// (`target/<profile>/` and up), then the source tree's.
fn model_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1).take(4) {
            dirs.push(dir.join("models"));
        }
    }
    dirs.push(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("models"),
    );
    dirs
}

fn find_model(file: &str) -> Option<PathBuf> {
    model_dirs()
        .into_iter()
        .map(|d| d.join(file))
        .find(|p| p.is_file())
}

/// The shipped model `dqn` flies when no checkpoint is given: `$AIRSEP_MODEL` if set,
/// else, from `models/` of the workspace the executable was built in (found from the
/// executable's own path, `target/<profile>/`, then from the source tree),
/// `airsep-dqn.bin` without a preset and the model trained at the preset's density
/// under one (`models/airsep-dqn-realistic-25.bin` for `realistic-25+noise`); a realistic
/// preset without one of its own flies the [`REALISTIC_FALLBACK`] model, and says so.
pub fn shipped_model_for(preset: Option<&str>) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("AIRSEP_MODEL") {
        return Some(PathBuf::from(p));
    }
    let Some(preset) = preset else {
        return find_model(SHIPPED_MODEL);
    };
    let own = shipped_model_name(preset);
    if let Some(p) = find_model(&own) {
        return Some(p);
    }
    if own == SHIPPED_MODEL {
        return None;
    }
    let fallback = find_model(&shipped_model_name(REALISTIC_FALLBACK))?;
    eprintln!(
        "note: no model trained at `{preset}` is shipped (models/{own}); flying the \
         {REALISTIC_FALLBACK} model {}",
        fallback.display()
    );
    Some(fallback)
}

/// The policy called `name` and, for `dqn`, the observation layout its network reads:
/// the simulator that flies it must write that layout (`SimConfig::obs_layout`).
pub fn make_for_model(
    name: &str,
    checkpoint: Option<&Path>,
    preset: Option<&str>,
) -> Result<(Box<dyn Policy + Send>, Option<ObsLayout>)> {
    let named = NamedPolicy::load(name, checkpoint, preset)?;
    Ok((named.build()?, named.layout()))
}

/// A policy the command line named, its model (for `dqn`) read once, from which any
/// number of copies are built (one per worker thread).
pub struct NamedPolicy {
    name: String,
    /// For `dqn`: the model, whether the name asked for the exit shield, and its file.
    model: Option<(LoadedPolicy, bool, PathBuf)>,
}

impl NamedPolicy {
    /// The policy called `name`; `dqn` reads `checkpoint`, else the model shipped for
    /// `preset` (see [`shipped_model_for`]).
    pub fn load(name: &str, checkpoint: Option<&Path>, preset: Option<&str>) -> Result<Self> {
        let model = match by_name(name) {
            Some(Named::Rule(_)) => None,
            Some(Named::Dqn { shield }) => {
                let shipped = match checkpoint {
                    Some(_) => None,
                    None => shipped_model_for(preset),
                };
                let path = checkpoint.or(shipped.as_deref()).with_context(|| {
                    format!(
                        "--policy dqn needs --checkpoint FILE (a checkpoint of `airsep-learner \
                         train` or a model file), or the shipped models/{} (or $AIRSEP_MODEL)",
                        shipped_model_name(preset.unwrap_or("thesis"))
                    )
                })?;
                let m = airsep::checkpoint::load_policy_with_levers(path)
                    .with_context(|| format!("loading the dqn policy from {}", path.display()))?;
                Some((m, shield, path.to_path_buf()))
            }
            None => bail!(
                "--policy `{name}`: expected one of {}, each optionally with `{SHIELD_SUFFIX}`",
                POLICY_NAMES.join(", ")
            ),
        };
        Ok(Self {
            name: name.to_string(),
            model,
        })
    }

    /// The dqn policy of an already decoded checkpoint (`path` names it in errors).
    pub fn of_checkpoint(state: &TrainState, path: &Path) -> Result<Self> {
        let m = LoadedPolicy::of_train_state(state, &path.display().to_string())?;
        Ok(Self {
            name: "dqn".to_string(),
            model: Some((m, false, path.to_path_buf())),
        })
    }

    /// The observation layout the model reads (`None` for a rule-based policy).
    pub fn layout(&self) -> Option<ObsLayout> {
        self.model.as_ref().map(|(m, _, _)| m.layout)
    }

    /// A fresh copy of the policy.
    pub fn build(&self) -> Result<Box<dyn Policy + Send>> {
        let Some((m, shield, path)) = &self.model else {
            return match by_name(&self.name) {
                Some(Named::Rule(p)) => Ok(p),
                _ => bail!("--policy `{}`: not a rule-based policy", self.name),
            };
        };
        let p = DqnPolicy::new(m.net.clone(), m.layout.dim())
            .with_context(|| path.display().to_string())?;
        // The levers it was trained with (residual base, shield) fly with it.
        let p = if *shield { p.with_exit_shield() } else { p };
        Ok(Box::new(p.with_levers(m.levers)))
    }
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
        let e = make_for_model("dqn", None, None).err().unwrap();
        assert!(
            format!("{e:#}").contains("/nonexistent/airsep-model.bin"),
            "{e:#}"
        );
        unsafe { std::env::remove_var("AIRSEP_MODEL") };
    }

    #[test]
    fn each_preset_names_the_model_shipped_for_its_density() {
        assert_eq!(shipped_model_name("thesis"), SHIPPED_MODEL);
        assert_eq!(
            shipped_model_name("realistic-25+noise+delay"),
            "airsep-dqn-realistic-25.bin"
        );
        assert_eq!(
            shipped_model_name("realistic-50"),
            "airsep-dqn-realistic-50.bin"
        );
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
