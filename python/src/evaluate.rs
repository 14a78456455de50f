//! `evaluate`: the paired evaluation of `airsep-learner eval` (same seeds, same
//! configuration resolution, same report), for a built-in policy, a model file, or a
//! Python callable.

use std::path::PathBuf;

use airsep::eval::{EvalReport, evaluate as fly_all};
use airsep::metrics::{EpisodeMetrics, MetricsSummary};
use airsep::run_config::RunConfig;
use airsep::sim::Env;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::config::{run_config, type_name};
use crate::input::read_actions;
use crate::policies::{BoxedPolicy, by_name};

/// Flies `episodes` episodes on seeds `seed, seed+1, ...` with `policy` and returns the
/// report `airsep-learner eval --json` writes for it, as JSON text.
#[pyfunction]
#[pyo3(signature = (policy, episodes, seed=1, config=None, checkpoint=None, name=None, **overrides))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    py: Python<'_>,
    policy: &Bound<'_, PyAny>,
    episodes: i64,
    seed: u64,
    config: Option<&Bound<'_, PyAny>>,
    checkpoint: Option<PathBuf>,
    name: Option<String>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<String> {
    if episodes < 1 {
        return Err(PyValueError::new_err(format!(
            "episodes: expected at least 1, got {episodes}"
        )));
    }
    let episodes = episodes as usize;
    let mut cfg = run_config(config, overrides)?;
    let (label, eps) = if policy.is_callable() && !policy.is_instance_of::<PyString>() {
        let label = name.unwrap_or_else(|| {
            policy
                .getattr("__name__")
                .and_then(|n| n.extract::<String>())
                .unwrap_or_else(|_| "python".into())
        });
        (label, fly_callable(policy, &cfg, seed, episodes)?)
    } else {
        let (mut pol, label) = built_in(policy, checkpoint, &mut cfg)?;
        let label = name.unwrap_or(label);
        let sim = cfg.sim.clone();
        let eps = py
            .detach(|| fly_all(&sim, pol.as_mut(), seed, episodes, |_, _| {}))
            .map_err(|e| PyValueError::new_err(format!("evaluating {label}: {e}")))?;
        (label, eps)
    };
    let s = MetricsSummary::from_episodes(&eps);
    let report = EvalReport::new(&label, seed, cfg.sim.flights, s);
    Ok(serde_json::to_string(&report).expect("report serialises"))
}

/// The policy a string (or path) names, with the name the CLI prints for it; a model
/// sets the observation layout of `cfg` as the CLI's `eval` does.
fn built_in(
    policy: &Bound<'_, PyAny>,
    checkpoint: Option<PathBuf>,
    cfg: &mut RunConfig,
) -> PyResult<(BoxedPolicy, String)> {
    let text: String = match policy.extract::<String>() {
        Ok(s) => s,
        Err(_) => match policy.extract::<PathBuf>() {
            Ok(p) => p.display().to_string(),
            Err(_) => {
                return Err(PyValueError::new_err(format!(
                    "policy: expected a name (none, roa, mvp, dqn, optionally +shield), a \
                     model file path or a callable, got {}",
                    type_name(policy)
                )));
            }
        },
    };
    let base = text.strip_suffix("+shield").unwrap_or(&text);
    let known = crate::policies::POLICY_NAMES.contains(&base);
    let (pol, layout, label) = if known {
        let (p, l) = by_name(&text, checkpoint.as_deref())?;
        (p, l, text.clone())
    } else {
        let path = PathBuf::from(&text);
        if !path.is_file() {
            return Err(PyValueError::new_err(format!(
                "policy `{text}`: neither a policy name ({}, optionally +shield) nor an \
                 existing model file",
                crate::policies::POLICY_NAMES.join(", ")
            )));
        }
        let (p, l) = crate::policies::model_policy(&path, false)?;
        (p, Some(l), "dqn".to_string())
    };
    if let Some(l) = layout {
        cfg.sim.obs_layout = l;
    }
    Ok((pol, label))
}

/// Flies the episodes with a Python callable `obs[N, obs_dim] float32 -> actions[N]`
/// over the N active flights, the loop of `airsep::eval::evaluate`.
fn fly_callable(
    policy: &Bound<'_, PyAny>,
    cfg: &RunConfig,
    seed: u64,
    episodes: usize,
) -> PyResult<Vec<EpisodeMetrics>> {
    let py = policy.py();
    let mut env = Env::new(cfg.sim.clone()).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let d = env.obs_dim();
    let mut out = Vec::with_capacity(episodes);
    let mut batch: Vec<f32> = Vec::new();
    let mut ids: Vec<usize> = Vec::new();
    let mut chosen: Vec<u8> = Vec::new();
    for e in 0..episodes {
        let s = seed.wrapping_add(e as u64);
        env.reset(s)
            .map_err(|err| PyValueError::new_err(format!("scenario seed {s}: {err}")))?;
        let mut actions = vec![0u8; env.flights().len()];
        while !env.is_over() {
            ids.clear();
            batch.clear();
            for (i, f) in env.flights().iter().enumerate() {
                if f.is_active() {
                    ids.push(i);
                    batch.extend_from_slice(env.obs(i));
                }
            }
            let obs = PyArray1::from_slice(py, &batch).reshape([ids.len(), d])?;
            let result = policy.call1((obs,))?;
            chosen.resize(ids.len(), 0);
            read_actions(
                &result,
                &[ids.len()],
                "policy(obs) result",
                |_| true,
                &mut chosen,
            )?;
            actions.fill(0);
            for (&i, &a) in ids.iter().zip(&chosen) {
                actions[i] = a;
            }
            env.step(&actions);
        }
        out.push(*env.metrics());
    }
    Ok(out)
}
