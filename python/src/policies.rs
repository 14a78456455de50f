//! Policies by name, as `airsep-learner eval --policy` accepts them: none, roa, mvp, dqn
//! (the shipped model, or a model/checkpoint file), each optionally `+shield`.

use std::path::Path;

use airsep::checkpoint::{ModelFile, load_policy, load_policy_with_levers};
use airsep::config::SimConfig;
use airsep::nn::Mlp;
use airsep::obs::ObsLayout;
use airsep::policy::{Named, Policy, SHIELD_SUFFIX, dqn::DqnPolicy};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub use airsep::policy::POLICY_NAMES;

/// The shipped model (`models/airsep-dqn.bin`), compiled in so the wheel carries it.
pub const SHIPPED_MODEL: &[u8] = include_bytes!("../../models/airsep-dqn.bin");

/// A policy that can move to another thread with its simulator.
pub type BoxedPolicy = Box<dyn Policy + Send + Sync>;

/// The network and layout of the shipped model, or of `$AIRSEP_MODEL` when set (as the
/// CLI's `dqn` without `--checkpoint` does).
pub fn shipped_net() -> PyResult<(Mlp, ObsLayout)> {
    if let Some(p) = std::env::var_os("AIRSEP_MODEL") {
        return model_net(Path::new(&p));
    }
    let m = ModelFile::from_bytes(SHIPPED_MODEL, "shipped airsep-dqn.bin")
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let layout = ObsLayout::from_name(&m.layout)
        .ok_or_else(|| PyValueError::new_err("shipped model: unknown layout"))?;
    Ok((m.net, layout))
}

/// The network and layout of a model file or training checkpoint.
pub fn model_net(path: &Path) -> PyResult<(Mlp, ObsLayout)> {
    load_policy(path).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The policy called `name` (a built-in name, optionally `+shield`), flying the model at
/// `checkpoint` (or the shipped one) for `dqn`; with the layout the model reads.
pub fn by_name(
    name: &str,
    checkpoint: Option<&Path>,
) -> PyResult<(BoxedPolicy, Option<ObsLayout>)> {
    let p: BoxedPolicy = match airsep::policy::by_name(name) {
        Some(Named::Rule(p)) => p,
        Some(Named::Dqn { shield }) => {
            if let Some(p) = checkpoint {
                let (policy, layout) = model_policy(p, shield)?;
                return Ok((policy, Some(layout)));
            }
            let (net, layout) = shipped_net()?;
            return Ok((dqn(net, layout, shield)?, Some(layout)));
        }
        None => {
            return Err(PyValueError::new_err(format!(
                "policy `{name}`: expected one of {}, each optionally with `{SHIELD_SUFFIX}`, \
                 a model file path, or a callable obs[N, obs_dim] -> actions[N]",
                POLICY_NAMES.join(", ")
            )));
        }
    };
    Ok((p, None))
}

/// The built-in policy `name` for simulators of configuration `sim` (`who` names them in
/// errors): refused when its model reads another observation layout than `sim` writes, or
/// when it cannot fly `sim` (e.g. `mvp_bs` under instant turns).
pub fn for_sim(name: &str, sim: &SimConfig, who: &str) -> PyResult<BoxedPolicy> {
    let (p, layout) = by_name(name, None)?;
    if let Some(l) = layout.filter(|&l| l != sim.obs_layout) {
        return Err(PyValueError::new_err(format!(
            "policy `{name}` reads the `{}` observation, {who} writes `{}`: create it with \
             obs_layout=\"{}\"",
            l.name(),
            sim.obs_layout.name(),
            l.name()
        )));
    }
    p.check_config(sim)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(p)
}

/// The DQN policy of the model file or checkpoint at `path`, flown with the levers it
/// was trained with (residual base, shield); and the layout it reads.
pub fn model_policy(path: &Path, shield: bool) -> PyResult<(BoxedPolicy, ObsLayout)> {
    let m = load_policy_with_levers(path).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let p =
        DqnPolicy::new(m.net, m.layout.dim()).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let p = if shield { p.with_exit_shield() } else { p };
    Ok((Box::new(p.with_levers(m.levers)), m.layout))
}

/// The greedy DQN policy of `net`, which must read `layout`.
pub fn dqn(net: Mlp, layout: ObsLayout, shield: bool) -> PyResult<BoxedPolicy> {
    let p = DqnPolicy::new(net, layout.dim()).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(Box::new(if shield { p.with_exit_shield() } else { p }))
}
