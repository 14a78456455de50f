//! Named configurations (`--preset NAME`, files under `configs/`): `thesis` and
//! `realistic-10/25/50`, each optionally followed by `+noise` and/or `+delay`
//! (docs/model.md, Realistic traffic). The files are compiled in, so a binary needs no
//! repository to find them; a preset becomes `--set` overrides applied before the user's.

use thiserror::Error;

/// The base presets and their files.
const BASES: [(&str, &str); 4] = [
    ("thesis", include_str!("../../configs/thesis.toml")),
    (
        "realistic-10",
        include_str!("../../configs/realistic-10.toml"),
    ),
    (
        "realistic-25",
        include_str!("../../configs/realistic-25.toml"),
    ),
    (
        "realistic-50",
        include_str!("../../configs/realistic-50.toml"),
    ),
];

/// The modifiers and their files.
const MODIFIERS: [(&str, &str); 2] = [
    ("noise", include_str!("../../configs/noise.toml")),
    ("delay", include_str!("../../configs/delay.toml")),
];

/// A preset name that does not exist.
#[derive(Debug, Error, Clone, PartialEq)]
#[error(
    "--preset `{name}`: {what}; expected one of thesis, realistic-10, realistic-25, \
     realistic-50, optionally followed by +noise and/or +delay (e.g. realistic-25+noise)"
)]
pub struct PresetError {
    /// The name given.
    pub name: String,
    /// What was wrong with it.
    pub what: String,
}

/// A configuration that `load` could not build.
#[derive(Debug, Error)]
pub enum LoadError {
    /// The preset's name.
    #[error(transparent)]
    Preset(#[from] PresetError),
    /// The file or an override.
    #[error(transparent)]
    Config(#[from] crate::run_config::RunConfigError),
}

/// The configuration of preset `name` (the defaults without one), with `file` and then
/// `sets` on top: `--preset`, then `--config`, then `--set`, each overriding the one
/// before, as the binaries' help says.
pub fn load(
    name: Option<&str>,
    file: Option<&std::path::Path>,
    sets: &[String],
) -> Result<crate::run_config::RunConfig, LoadError> {
    use crate::run_config::RunConfig;
    let base = match name {
        Some(n) => RunConfig::load(None, &overrides(n)?)?,
        None => RunConfig::default(),
    };
    Ok(RunConfig::load_onto(&base, file, sets)?)
}

/// The `--set` overrides (dotted `key=value`, values in TOML syntax) of preset `name`.
pub fn overrides(name: &str) -> Result<Vec<String>, PresetError> {
    let err = |what: String| PresetError {
        name: name.to_string(),
        what,
    };
    let mut parts = name.split('+');
    let base = parts.next().unwrap_or_default();
    let (_, text) = BASES
        .iter()
        .find(|(n, _)| *n == base)
        .ok_or_else(|| err(format!("unknown preset `{base}`")))?;
    let mut texts = vec![*text];
    let mut seen = Vec::new();
    for m in parts {
        let (_, t) = MODIFIERS
            .iter()
            .find(|(n, _)| *n == m)
            .ok_or_else(|| err(format!("unknown modifier `+{m}`")))?;
        if seen.contains(&m) {
            return Err(err(format!("`+{m}` given twice")));
        }
        seen.push(m);
        texts.push(t);
    }
    let mut out = Vec::new();
    for t in texts {
        let table: toml::Table = toml::from_str(t).expect("shipped preset files parse");
        flatten("", &toml::Value::Table(table), &mut out);
    }
    Ok(out)
}

fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        leaf => out.push(format!("{prefix}={leaf}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Dynamics, Traffic};
    use crate::run_config::RunConfig;

    #[test]
    fn every_preset_loads_and_thesis_is_the_default() {
        let thesis = RunConfig::load(None, &overrides("thesis").unwrap()).unwrap();
        assert_eq!(thesis.sim, RunConfig::default().sim);
        for base in ["realistic-10", "realistic-25", "realistic-50"] {
            for m in ["", "+noise", "+delay", "+noise+delay", "+delay+noise"] {
                let name = format!("{base}{m}");
                let c = RunConfig::load(None, &overrides(&name).unwrap()).unwrap();
                assert_eq!(c.sim.dynamics(), Dynamics::Bank, "{name}");
                assert_eq!(c.sim.traffic(), Traffic::Continuous, "{name}");
                assert_eq!(c.sim.noise_pos_nm() > 0.0, m.contains("noise"), "{name}");
                assert_eq!(
                    c.sim.response_delay_s() == 5.0,
                    m.contains("delay"),
                    "{name}"
                );
            }
        }
        let c = RunConfig::load(None, &overrides("realistic-50").unwrap()).unwrap();
        assert_eq!(c.sim.density(), 50.0);
    }

    #[test]
    fn the_dense_presets_train_the_recipe_of_their_shipped_model() {
        // A default training run (`scripts/train.sh --preset realistic-25`) is to fly
        // what the shipped model flies: its layout and its levers.
        let ws = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for (preset, model) in [
            ("realistic-25", "airsep-dqn-realistic-25.bin"),
            ("realistic-50", "airsep-dqn-realistic-50.bin"),
        ] {
            let c = RunConfig::load(None, &overrides(preset).unwrap()).unwrap();
            let m = crate::checkpoint::ModelFile::read(&ws.join("models").join(model)).unwrap();
            assert_eq!(c.sim.obs_layout.name(), m.layout, "{preset}");
            assert_eq!(c.train.levers(), m.levers, "{preset}");
        }
        let thesis = RunConfig::load(None, &overrides("thesis").unwrap()).unwrap();
        assert_eq!(thesis.train, RunConfig::default().train);
        assert_eq!(thesis.dqn, RunConfig::default().dqn);
    }

    #[test]
    fn a_config_file_overrides_the_preset_and_a_set_overrides_both() {
        let dir = std::env::temp_dir().join(format!("airsep-preset-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("c.toml");
        std::fs::write(&file, "[sim]\ndensity = 30.0\n").unwrap();
        let c = load(Some("realistic-25"), Some(&file), &[]).unwrap();
        assert_eq!(c.sim.density(), 30.0, "the file over the preset");
        // What the file does not name stays the preset's.
        assert_eq!(c.sim.dynamics(), Dynamics::Bank);
        let c = load(
            Some("realistic-25"),
            Some(&file),
            &["sim.density=40".into()],
        )
        .unwrap();
        assert_eq!(c.sim.density(), 40.0, "a --set over both");
        assert_eq!(
            load(None, None, &[]).unwrap(),
            RunConfig::default(),
            "no preset: the defaults"
        );
        let e = load(Some("realistic-30"), None, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--preset `realistic-30`"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn unknown_names_are_refused_with_the_flag_named() {
        for bad in ["realistic-30", "thesis+fog", "realistic-25+noise+noise", ""] {
            let e = overrides(bad).unwrap_err().to_string();
            assert!(e.contains("--preset"), "{e}");
        }
    }
}
