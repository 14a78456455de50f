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
    /// DRLT warm-up (docs/model.md#learning): the first this many episodes fly roa.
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
    /// Product kernel of the networks: `auto` (default: AVX2, else AVX-512, else
    /// portable), `avx512`, `avx2` or `portable`. AVX-512 and AVX2 give the same
    /// bits; `portable` (nalgebra) rounds differently.
    pub kernel: crate::nn::Kernel,
    /// Residual policy (docs/model.md, Levers for dense traffic): `none` (default),
    /// `mvp`, under which the network's action 0 flies MVP's action, or `mvp_bs`,
    /// `mvp_bs_veto`, `mvp_bs_arc`, under which it flies that policy's continuous command
    /// (needs `sim.dynamics = "bank"`).
    pub residual: crate::policy::residual::Residual,
    /// Added to the fresh network's output bias of action 0 under a residual, so that
    /// before any learning the greedy policy is the base itself and learning starts from
    /// the base's flights instead of from arbitrary corrections. Default 0 (none).
    pub residual_keep_bias: f64,
    /// Subtracted from the stored reward of every flight-step whose network action is
    /// not 0 (a correction of the residual's base), so that the network corrects the
    /// base only where the value gained exceeds it: the conservative residual. In reward
    /// units, after `reward_per_hour`; >= 0, default 0; needs a residual.
    pub residual_correction_cost: f64,
    /// Subtracted from both flights' rewards of the step in which a pair enters a loss
    /// of separation: a penalty per LoS event rather than per step inside (the
    /// `k_conflict` term). In reward units; >= 0, default 0 (off).
    pub los_entry_penalty: f64,
    /// Shield of the exploring policy: `none` (default), `exit` (as `exit_shield`) or
    /// `los` (exit, and no action that creates a loss of separation within
    /// `shield_horizon_s` that keeping would not), `los_base` (as `los`, judging a
    /// correction against the residual base's decision), `los_arc` (as `los_base`,
    /// no correction whose bank-turn arc loses separation; needs bank dynamics), or
    /// `los_arc_commit` (as `los_arc`, each flight's path in the probe the one this
    /// step gives it, as `mvp_bs_arc` commits intents). `exit_shield = true` with
    /// `shield = "none"` means `exit`.
    pub shield: crate::policy::shield::ShieldMode,
    /// Look-ahead of the LoS shield, s (default 60).
    pub shield_horizon_s: f64,
    /// Express the per-step reward terms per flight-hour (docs/model.md, Levers for
    /// dense traffic). Default false.
    pub reward_per_hour: bool,
    /// Densities (flights per 10,000 NM^2) the training simulators fly in turn, under
    /// continuous traffic; empty (default): `sim.density` throughout.
    pub curriculum: Vec<f64>,
    /// Run env steps at which the curriculum moves to its next density: one fewer than
    /// `curriculum`, increasing.
    pub curriculum_steps: Vec<u64>,
}

impl TrainConfig {
    /// The acting levers of this run (the alias `exit_shield` folded into `shield`).
    pub fn levers(&self) -> crate::policy::dqn::DqnLevers {
        let mut levers = crate::policy::dqn::DqnLevers {
            residual: self.residual,
            shield: self.shield,
            shield_horizon_s: self.shield_horizon_s,
        };
        if self.exit_shield {
            levers = levers.with_exit_shield();
        }
        levers
    }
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
            residual: crate::policy::residual::Residual::None,
            residual_keep_bias: 0.0,
            residual_correction_cost: 0.0,
            los_entry_penalty: 0.0,
            shield: crate::policy::shield::ShieldMode::None,
            shield_horizon_s: 60.0,
            reward_per_hour: false,
            curriculum: Vec::new(),
            curriculum_steps: Vec::new(),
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
    /// The file could not be read (the cause is in the message, not chained, so it is
    /// printed once).
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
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
            let text = std::fs::read_to_string(path).map_err(|cause| RunConfigError::Io {
                path: origin.clone(),
                cause,
            })?;
            let over: toml::Value = toml::from_str(&text).map_err(|e| RunConfigError::Invalid {
                origin: origin.clone(),
                field: "(syntax)".into(),
                message: syntax_message(&text, &e),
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
        if let Some(Err(e)) = self.dqn.deepsets(self.obs_layout().dim()) {
            return Err(("dqn.encoder".into(), e.to_string()));
        }
        let d = &self.dqn;
        if d.replay_capacity < d.batch_size {
            return Err((
                "dqn.replay_capacity".into(),
                format!(
                    "at least dqn.batch_size ({}): a learn step samples that many records, got {}",
                    d.batch_size, d.replay_capacity
                ),
            ));
        }
        if d.learning_starts > d.replay_capacity {
            return Err((
                "dqn.learning_starts".into(),
                format!(
                    "at most dqn.replay_capacity ({}): replay never holds more, so learning would never start; got {}",
                    d.replay_capacity, d.learning_starts
                ),
            ));
        }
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
        if !t.residual_keep_bias.is_finite() {
            return bad("residual_keep_bias", "a finite number");
        }
        if t.residual.flies_commands() && self.sim.dynamics() != crate::config::Dynamics::Bank {
            return bad(
                "residual",
                "not \"mvp_bs\", \"mvp_bs_veto\" or \"mvp_bs_arc\" under sim.dynamics = \"instant\": they fly \
                 continuous commands, which need sim.dynamics = \"bank\" (e.g. --preset realistic-25)",
            );
        }
        if !(t.residual_correction_cost.is_finite() && t.residual_correction_cost >= 0.0) {
            return bad("residual_correction_cost", "a number >= 0");
        }
        if !(t.los_entry_penalty.is_finite() && t.los_entry_penalty >= 0.0) {
            return bad("los_entry_penalty", "a number >= 0");
        }
        if t.residual_correction_cost != 0.0 && !t.residual.is_set() {
            return bad(
                "residual_correction_cost",
                "0 unless train.residual is set (e.g. \"mvp\" or \"mvp_bs_arc\")",
            );
        }
        if t.residual_keep_bias != 0.0 {
            if !t.residual.is_set() {
                return bad("residual_keep_bias", "0 unless train.residual is set");
            }
            if self.dqn.dueling {
                return bad(
                    "residual_keep_bias",
                    "0 with dqn.dueling (no single output bias)",
                );
            }
        }
        if t.shield.probes_arcs() && self.sim.dynamics() != crate::config::Dynamics::Bank {
            return bad(
                "shield",
                "not \"los_arc\" or \"los_arc_commit\" under sim.dynamics = \"instant\": it probes bank-turn arcs, \
                 which need sim.dynamics = \"bank\" (e.g. --preset realistic-25)",
            );
        }
        if !(t.shield_horizon_s.is_finite() && t.shield_horizon_s > 0.0) {
            return bad("shield_horizon_s", "a number of seconds > 0");
        }
        if !t.curriculum.is_empty() {
            if self.sim.traffic.unwrap_or_default() != crate::config::Traffic::Continuous {
                return bad(
                    "curriculum",
                    "empty unless sim.traffic = \"continuous\" (the curriculum sets sim.density)",
                );
            }
            if t.curriculum_steps.len() + 1 != t.curriculum.len() {
                return bad(
                    "curriculum_steps",
                    &format!(
                        "one fewer entry than train.curriculum ({} densities, so {} switch steps), got {}",
                        t.curriculum.len(),
                        t.curriculum.len() - 1,
                        t.curriculum_steps.len()
                    ),
                );
            }
            if t.curriculum_steps.windows(2).any(|w| w[0] >= w[1]) {
                return bad("curriculum_steps", "strictly increasing env-step counts");
            }
            for &d in &t.curriculum {
                let sim = crate::config::SimConfig {
                    density: Some(d),
                    ..self.sim.clone()
                };
                if let Err(e) = sim.validate() {
                    return bad(
                        "curriculum",
                        &format!("densities the simulator accepts: {d}: {e}"),
                    );
                }
            }
        } else if !t.curriculum_steps.is_empty() {
            return bad("curriculum_steps", "empty when train.curriculum is empty");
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
        let mut hello = crate::ipc::Hello::new(
            actor_id,
            layout.name(),
            layout.dim() as u32,
            n as u32,
            &layers,
        )?;
        hello.config_digest = self.digest();
        Ok(hello)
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

    /// A digest of what actors and learner must share: `[sim]`, `[dqn]` and the seed
    /// (FNV-1a over their TOML text). The handshake compares it, so an actor started
    /// with other dynamics or hyperparameters is refused.
    pub fn digest(&self) -> u64 {
        let shared = toml::Value::try_from((self.seed, &self.sim, &self.dqn))
            .expect("config serialises")
            .to_string();
        shared.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
    }

    /// Every value that differs between `self` and `other` within `[sim]`, `[dqn]` and
    /// the seed, as dotted field names with both values, in field order.
    pub fn shared_differences(&self, other: &RunConfig) -> Vec<FieldDifference> {
        let as_value = |c: &RunConfig| {
            let mut t = toml::Table::new();
            let v = toml::Value::try_from(c).expect("config serialises");
            for key in ["seed", "sim", "dqn"] {
                if let Some(x) = v.get(key) {
                    t.insert(key.to_string(), x.clone());
                }
            }
            toml::Value::Table(t)
        };
        let mut out = Vec::new();
        diff_values("", &as_value(self), &as_value(other), &mut out);
        out
    }
}

/// One configuration value that differs between two configurations.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldDifference {
    /// Dotted field name, e.g. `sim.dt_s`.
    pub field: String,
    /// Its value on the first side (TOML syntax; `(absent)` when missing).
    pub left: String,
    /// Its value on the second side.
    pub right: String,
}

impl std::fmt::Display for FieldDifference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} = {} vs {}", self.field, self.left, self.right)
    }
}

/// The differences in words: `sim.dt_s = 5.0 vs 1.0; dqn.lr = ...`.
pub fn describe_differences(d: &[FieldDifference]) -> String {
    d.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

fn diff_values(path: &str, a: &toml::Value, b: &toml::Value, out: &mut Vec<FieldDifference>) {
    let join = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match (a, b) {
        (toml::Value::Table(ta), toml::Value::Table(tb)) => {
            for (k, va) in ta {
                match tb.get(k) {
                    Some(vb) => diff_values(&join(k), va, vb, out),
                    None => out.push(FieldDifference {
                        field: join(k),
                        left: va.to_string(),
                        right: "(absent)".into(),
                    }),
                }
            }
            for (k, vb) in tb {
                if !ta.contains_key(k) {
                    out.push(FieldDifference {
                        field: join(k),
                        left: "(absent)".into(),
                        right: vb.to_string(),
                    });
                }
            }
        }
        _ if a != b => out.push(FieldDifference {
            field: path.to_string(),
            left: a.to_string(),
            right: b.to_string(),
        }),
        _ => {}
    }
}

/// A TOML syntax error with its line and column and, for a duplicate key, the key: the
/// parser's own message alone says neither.
fn syntax_message(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().to_string();
    let Some(span) = e.span() else {
        return message;
    };
    let start = span.start.min(text.len());
    let line = text[..start].matches('\n').count() + 1;
    let column = start - text[..start].rfind('\n').map_or(0, |i| i + 1) + 1;
    let snippet: String = text[start..span.end.clamp(start, text.len())]
        .chars()
        .take(60)
        .collect();
    let snippet = snippet.trim();
    if snippet.is_empty() || message.contains(snippet) {
        format!("line {line}, column {column}: {message}")
    } else {
        format!("line {line}, column {column}: {message} (`{snippet}`)")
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

    #[test]
    fn a_duplicate_key_is_named_with_its_line() {
        let p = std::env::temp_dir().join(format!("airsep-dup-{}.toml", std::process::id()));
        std::fs::write(&p, "[sim]\nflights = 10\ndt_s = 5\nflights = 12\n").unwrap();
        let e = RunConfig::load(Some(&p), &[]).unwrap_err().to_string();
        assert!(
            e.contains("duplicate key") && e.contains("line 4") && e.contains("flights"),
            "{e}"
        );
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn replay_smaller_than_a_batch_is_refused() {
        let e = RunConfig::load(
            None,
            &["dqn.replay_capacity=10".into(), "dqn.batch_size=64".into()],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("dqn.replay_capacity") && e.contains("batch_size (64)"),
            "{e}"
        );
        let e = RunConfig::load(
            None,
            &[
                "dqn.replay_capacity=100".into(),
                "dqn.learning_starts=500".into(),
            ],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("dqn.learning_starts"), "{e}");
    }

    #[test]
    fn digest_and_differences_follow_sim_dqn_and_seed_only() {
        let base = RunConfig::default();
        let mut dt = base.clone();
        dt.sim.dt_s = 1.0;
        let mut budget = base.clone();
        budget.train.minutes = 3.0;
        assert_ne!(base.digest(), dt.digest());
        assert_eq!(base.digest(), budget.digest());
        let d = base.shared_differences(&dt);
        assert_eq!(d.len(), 1, "{d:?}");
        assert_eq!(d[0].field, "sim.dt_s");
        assert!(describe_differences(&d).contains("sim.dt_s = 5"), "{d:?}");
        assert!(base.shared_differences(&budget).is_empty());
    }

    #[test]
    fn the_levers_are_off_by_default_and_bad_values_name_their_field() {
        use crate::policy::residual::Residual;
        use crate::policy::shield::ShieldMode;
        let base = RunConfig::default();
        assert_eq!(
            base.train.levers(),
            crate::policy::dqn::DqnLevers::default()
        );
        let set = |kv: &[&str]| {
            let v: Vec<String> = kv.iter().map(|s| s.to_string()).collect();
            RunConfig::load(None, &v)
        };
        // The old flag is an alias of shield = "exit".
        let old = set(&["train.exit_shield=true"]).unwrap();
        assert_eq!(old.train.levers().shield, ShieldMode::Exit);
        let c = set(&["train.residual=mvp", "train.shield=los"]).unwrap();
        let l = c.train.levers();
        assert_eq!((l.residual, l.shield), (Residual::Mvp, ShieldMode::Los));
        for (kv, field) in [
            (&["train.residual=roa"][..], "train.residual"),
            (&["train.shield=wall"], "train.shield"),
            (&["train.shield_horizon_s=0"], "train.shield_horizon_s"),
            (
                &[
                    "train.curriculum=[5.0, 10.0]",
                    "train.curriculum_steps=[100]",
                ],
                "train.curriculum",
            ),
            (
                &["sim.traffic=continuous", "train.curriculum=[5.0, 10.0]"],
                "train.curriculum_steps",
            ),
            (
                &[
                    "sim.traffic=continuous",
                    "train.curriculum=[5.0, 10.0, 20.0]",
                    "train.curriculum_steps=[100, 100]",
                ],
                "train.curriculum_steps",
            ),
            (&["train.curriculum_steps=[100]"], "train.curriculum_steps"),
            // mvp_bs flies commands: refused under instant turns (the default).
            (&["train.residual=mvp_bs"], "train.residual"),
            // So does the arc shield, which probes bank turns.
            (
                &["train.residual=mvp", "train.shield=los_arc"],
                "train.shield",
            ),
            (
                &["train.residual=mvp", "train.shield=los_arc_commit"],
                "train.shield",
            ),
            (
                &["train.residual_correction_cost=1"],
                "train.residual_correction_cost",
            ),
            (
                &["train.residual=mvp", "train.residual_correction_cost=-1"],
                "train.residual_correction_cost",
            ),
            (&["train.los_entry_penalty=-2"], "train.los_entry_penalty"),
        ] {
            let e = set(kv).unwrap_err().to_string();
            assert!(e.contains(field), "{kv:?}: {e}");
        }
        set(&[
            "sim.traffic=continuous",
            "train.curriculum=[5.0, 10.0]",
            "train.curriculum_steps=[100]",
        ])
        .unwrap();
        let c = set(&[
            "sim.dynamics=bank",
            "train.residual=mvp_bs",
            "train.residual_correction_cost=0.5",
        ])
        .unwrap();
        assert_eq!(c.train.levers().residual, Residual::MvpBs);
        assert_eq!(c.train.residual_correction_cost, 0.5);
        let c = set(&["sim.dynamics=bank", "train.shield=los_arc"]).unwrap();
        assert_eq!(c.train.levers().shield, ShieldMode::LosArc);
        let c = set(&["sim.dynamics=bank", "train.shield=los_arc_commit"]).unwrap();
        assert_eq!(c.train.levers().shield, ShieldMode::LosArcCommit);
    }
}
