//! The resolved configuration of a run: what `runs/NAME/config.toml` holds, read by the
//! learner and every actor. Files and `--set` overrides merge onto the defaults, and an
//! error names the field.

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::config::SimConfig;
use crate::dqn::DqnConfig;

/// How training is scheduled: budgets, replay ratio, checkpoints, warm-up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Stop after this many environment steps (0: no step budget).
    pub env_steps: u64,
    /// Stop after this many wall-clock minutes (0: no time budget).
    pub minutes: f64,
    /// Transitions sampled for learning per transition inserted into replay; one learn
    /// step samples `dqn.batch_size`. 6.4 is one learn step per 10-flight env step.
    pub replay_ratio: f64,
    /// Write a checkpoint every this many seconds of training.
    pub checkpoint_every_s: f64,
    /// Checkpoints kept in `runs/NAME/checkpoints` (oldest deleted first).
    pub keep_checkpoints: usize,
    /// DRLT warm-up (SPEC 9): the first this many episodes are flown by the roa policy.
    pub drlt_episodes: u64,
    /// Simulators per actor process.
    pub envs_per_actor: usize,
    /// Learn steps between weight publications to the actors.
    pub publish_every: u64,
    /// Seconds an actor keeps flying without hearing from the learner before it exits.
    pub learner_timeout_s: f64,
    /// Fly the exploring policy behind the exit shield (as `dqn+shield` evaluates): an
    /// action that would leave the sector gives way to the next-best Q-value that stays,
    /// and the transition records the action flown. Default false.
    pub exit_shield: bool,
    /// Threads one learn step spreads over (the batch is split between them and
    /// their gradients summed in a fixed order). 1, the default, is bit-identical to
    /// the single-threaded learner; each other count is deterministic but rounds
    /// differently.
    pub learner_threads: usize,
    /// Product kernel of the networks: `auto` (default: AVX-512, else AVX2, else
    /// portable), `avx512`, `avx2` or `portable`. AVX-512 and AVX2 give the same
    /// bits; `portable` (nalgebra) rounds differently.
    pub kernel: crate::nn::Kernel,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            env_steps: 0,
            minutes: 10.0,
            replay_ratio: 6.4,
            checkpoint_every_s: 60.0,
            keep_checkpoints: 3,
            drlt_episodes: 0,
            envs_per_actor: 1,
            publish_every: 50,
            learner_timeout_s: 30.0,
            exit_shield: false,
            learner_threads: 1,
            kernel: crate::nn::Kernel::Auto,
        }
    }
}

/// Everything a run is made of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// The run's seed: every random draw of the run derives from it.
    pub seed: u64,
    /// Scenario and reward.
    pub sim: SimConfig,
    /// Learning hyperparameters.
    pub dqn: DqnConfig,
    /// Budgets and scheduling.
    pub train: TrainConfig,
}

/// A configuration file or override that cannot be used.
#[derive(Debug, Error)]
pub enum RunConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not fit the schema.
    #[error("{origin}: field `{field}`: {message}")]
    Invalid {
        /// The file, or `--set`.
        origin: String,
        /// The dotted field.
        field: String,
        /// What was wrong.
        message: String,
    },
    /// A `--set` is not of the form key=value.
    #[error("--set `{0}`: expected KEY=VALUE with a dotted key such as sim.flights=20")]
    BadOverride(String),
}

impl RunConfig {
    /// The configuration from an optional TOML file with `KEY=VALUE` overrides
    /// (dotted keys; values in TOML syntax, bare words taken as strings), validated.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> Result<Self, RunConfigError> {
        Self::load_onto(&RunConfig::default(), file, overrides)
    }

    /// As `load`, with `base` in place of the defaults (a resumed run's own config).
    pub fn load_onto(
        base: &RunConfig,
        file: Option<&Path>,
        overrides: &[String],
    ) -> Result<Self, RunConfigError> {
        let mut value = toml::Value::try_from(base.clone()).expect("config serialises");
        let mut origin = "defaults".to_string();
        if let Some(path) = file {
            origin = path.display().to_string();
            let text = std::fs::read_to_string(path).map_err(|source| RunConfigError::Io {
                path: origin.clone(),
                source,
            })?;
            let over: toml::Value = toml::from_str(&text).map_err(|e| RunConfigError::Invalid {
                origin: origin.clone(),
                field: "(syntax)".into(),
                message: e.message().to_string(),
            })?;
            merge(&mut value, over);
        }
        for o in overrides {
            let (key, raw) = o
                .split_once('=')
                .ok_or_else(|| RunConfigError::BadOverride(o.clone()))?;
            let key = key.trim();
            if key.is_empty() {
                return Err(RunConfigError::BadOverride(o.clone()));
            }
            let v: toml::Value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(raw.to_string()));
            let mut over = v;
            for part in key.split('.').rev() {
                let mut t = toml::Table::new();
                t.insert(part.to_string(), over);
                over = toml::Value::Table(t);
            }
            merge(&mut value, over);
            if origin == "defaults" {
                origin = "--set".into();
            }
        }
        let cfg: RunConfig =
            serde_path_to_error::deserialize(value).map_err(|e| RunConfigError::Invalid {
                origin: origin.clone(),
                field: e.path().to_string(),
                message: e.into_inner().to_string(),
            })?;
        cfg.validate()
            .map_err(|(field, message)| RunConfigError::Invalid {
                origin,
                field,
                message,
            })?;
        Ok(cfg)
    }

    /// Checks every section; returns the bad field and what was expected.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.sim
            .validate()
            .map_err(|e| (format!("sim.{}", e.field), e.to_string()))?;
        self.dqn
            .validate()
            .map_err(|e| ("dqn".to_string(), e.to_string()))?;
        let t = &self.train;
        let bad = |f: &str, m: &str| Err((format!("train.{f}"), m.to_string()));
        if !(t.minutes.is_finite() && t.minutes >= 0.0) {
            return bad("minutes", "a number of minutes >= 0");
        }
        if !(t.replay_ratio.is_finite() && t.replay_ratio > 0.0) {
            return bad("replay_ratio", "a number > 0");
        }
        if !(t.checkpoint_every_s.is_finite() && t.checkpoint_every_s > 0.0) {
            return bad("checkpoint_every_s", "a number of seconds > 0");
        }
        if t.keep_checkpoints == 0 {
            return bad("keep_checkpoints", "at least 1");
        }
        if t.envs_per_actor == 0 || t.envs_per_actor > 1024 {
            return bad("envs_per_actor", "between 1 and 1024");
        }
        if t.publish_every == 0 {
            return bad("publish_every", "at least 1");
        }
        if !(t.learner_timeout_s.is_finite() && t.learner_timeout_s > 0.0) {
            return bad("learner_timeout_s", "a number of seconds > 0");
        }
        if t.learner_threads == 0 || t.learner_threads > 256 {
            return bad("learner_threads", "between 1 and 256");
        }
        if !t.kernel.available() {
            let have: Vec<&str> = crate::nn::Kernel::available_kernels()
                .iter()
                .map(|k| k.name())
                .collect();
            return bad(
                "kernel",
                &format!(
                    "a kernel this CPU runs: auto, {} (`{}` needs CPU features it lacks)",
                    have.join(", "),
                    t.kernel.name()
                ),
            );
        }
        Ok(())
    }

    /// The handshake description of a process flying or training this configuration:
    /// actors and learner must agree on it before they talk.
    pub fn hello(&self, actor_id: u32) -> Result<crate::ipc::Hello, crate::ipc::HelloError> {
        let layout = self.obs_layout();
        let n = crate::policy::NUM_ACTIONS;
        let layers: Vec<u32> = self.layer_sizes().iter().map(|&x| x as u32).collect();
        crate::ipc::Hello::new(
            actor_id,
            layout.name(),
            layout.dim() as u32,
            n as u32,
            &layers,
        )
    }

    /// The observation layout this run's simulators produce and its network reads.
    /// Set by `sim.obs_layout` (default `thesis35`).
    pub fn obs_layout(&self) -> crate::obs::ObsLayout {
        self.sim.obs_layout
    }

    /// The network's layer sizes, input first.
    pub fn layer_sizes(&self) -> Vec<usize> {
        self.dqn
            .layer_sizes(self.obs_layout().dim(), crate::policy::NUM_ACTIONS)
    }

    /// The configuration as TOML text, as written to `config.toml`.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("RunConfig serialises")
    }
}

fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot @ toml::Value::Table(_)) if v.is_table() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_and_round_trip() {
        let c = RunConfig::load(
            None,
            &[
                "sim.flights=20".into(),
                "dqn.double_dqn=true".into(),
                "seed=7".into(),
            ],
        )
        .unwrap();
        assert_eq!(c.sim.flights, 20);
        assert!(c.dqn.double_dqn);
        assert_eq!(c.seed, 7);
        let back: RunConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn obs_layout_is_configurable() {
        let d = RunConfig::load(None, &[]).unwrap();
        assert_eq!(d.obs_layout(), crate::obs::ObsLayout::Thesis35);
        assert_eq!(d.layer_sizes()[0], 35);
        let c = RunConfig::load(None, &["sim.obs_layout=\"boundary40\"".into()]).unwrap();
        assert_eq!(c.obs_layout(), crate::obs::ObsLayout::Boundary40);
        assert_eq!(c.layer_sizes()[0], 40);
        assert_eq!(c.hello(0).unwrap().layout_name(), "boundary40");
    }

    #[test]
    fn errors_name_the_field() {
        let e = RunConfig::load(None, &["sim.flightz=3".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("flightz"), "{e}");
        let e = RunConfig::load(None, &["sim.flights=\"many\"".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("sim.flights"), "{e}");
        let e = RunConfig::load(None, &["sim.min_speed_kt=900".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("sim.min_speed_kt"), "{e}");
        let e = RunConfig::load(None, &["nonsense".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("KEY=VALUE"), "{e}");
        let dir = std::env::temp_dir().join(format!("airsep-cfg-{}", std::process::id()));
        std::fs::write(&dir, "[train]\nkeep_checkpoints = 0\n").unwrap();
        let e = RunConfig::load(Some(&dir), &[]).unwrap_err().to_string();
        assert!(
            e.contains("train.keep_checkpoints") && e.contains(&dir.display().to_string()),
            "{e}"
        );
        std::fs::remove_file(&dir).ok();
    }
}
