//! Configuration from Python: a TOML file or a dict, then keyword overrides, resolved
//! by the library's own `RunConfig::load` (the `--set section.key=value` machinery), so
//! every value of `config.toml` is settable and every error names its field.

use std::path::PathBuf;

use airsep::run_config::RunConfig;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// The sections a bare keyword is looked up in, in order: `exit_shield` (in both `sim`
/// and `train`) therefore means the simulator's, which is what an environment user sets.
const SECTIONS: [&str; 4] = ["sim", "sim.reward", "dqn", "train"];

/// The resolved configuration of `config` (None, a TOML file path, or a dict shaped like
/// the TOML) with `overrides` (keywords: bare field names, `reward={...}` or
/// `sim={...}` sub-dicts, or dotted keys) applied on top. The keyword `preset="NAME"`
/// (as `--preset`: `thesis`, `realistic-25+noise`, ...) lies under both.
pub fn run_config(
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<RunConfig> {
    let mut file: Option<PathBuf> = None;
    let mut sets: Vec<String> = Vec::new();
    let defaults = known_keys();
    let mut preset: Option<String> = None;
    if let Some(p) = overrides.and_then(|o| o.get_item("preset").ok().flatten()) {
        preset = Some(p.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "preset: expected a preset name such as \"realistic-25\", got {}",
                type_name(&p)
            ))
        })?);
    }
    if let Some(c) = config.filter(|c| !c.is_none()) {
        if let Ok(d) = c.cast::<PyDict>() {
            for (k, v) in d.iter() {
                let key: String = k.extract().map_err(|_| {
                    PyValueError::new_err("config: dict keys must be strings (field names)")
                })?;
                flatten(&defaults, &key, &v, false, &mut sets)?;
            }
        } else if let Ok(p) = c.extract::<PathBuf>() {
            file = Some(p);
        } else {
            return Err(PyValueError::new_err(format!(
                "config: expected None, a TOML file path or a dict, got {}",
                type_name(c)
            )));
        }
    }
    if let Some(o) = overrides {
        for (k, v) in o.iter() {
            let key: String = k.extract()?;
            if key == "preset" {
                continue;
            }
            flatten(&defaults, &key, &v, false, &mut sets)?;
        }
    }
    airsep::preset::load(preset.as_deref(), file.as_deref(), &sets).map_err(|e| {
        PyValueError::new_err(match e {
            // The preset's own message names the CLI's flag; here it is a keyword.
            airsep::preset::LoadError::Preset(p) => p.to_string().replace("--preset", "preset"),
            airsep::preset::LoadError::Config(c) => c.to_string(),
        })
    })
}

/// The resolved configuration as TOML text (what `runs/NAME/config.toml` would hold).
#[pyfunction]
#[pyo3(signature = (config=None, **overrides))]
pub fn resolve_config(
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<String> {
    Ok(run_config(config, overrides)?.to_toml())
}

/// Appends the `--set` strings of `key = value`. `key` is dotted, a section name with a
/// dict value, or (at top level) a bare field name found in `SECTIONS`; `nested` keys
/// are already full paths.
fn flatten(
    defaults: &toml::Value,
    key: &str,
    value: &Bound<'_, PyAny>,
    nested: bool,
    out: &mut Vec<String>,
) -> PyResult<()> {
    let dotted = resolve_key(defaults, key, nested)?;
    if let Ok(d) = value.cast::<PyDict>()
        && lookup(defaults, &dotted).is_some_and(|v| v.is_table())
    {
        for (k, v) in d.iter() {
            let sub: String = k.extract().map_err(|_| {
                PyValueError::new_err(format!("{key}: dict keys must be field names"))
            })?;
            flatten(defaults, &format!("{dotted}.{sub}"), &v, true, out)?;
        }
        return Ok(());
    }
    let v = to_toml(value, &dotted)?;
    out.push(format!("{dotted}={v}"));
    Ok(())
}

/// Every configuration key a keyword may name, as a TOML tree: the defaults, plus the
/// optional fields the defaults leave unset (`dynamics`, `density`, the noise and delay
/// settings...), taken from the densest realistic preset with noise and delay, so
/// `Simulator(dynamics="bank")` resolves like `flights=20`.
fn known_keys() -> toml::Value {
    let mut keys = toml::Value::try_from(RunConfig::default()).expect("config serialises");
    let mut set_all = airsep::preset::load(Some("realistic-50+noise+delay"), None, &[])
        .expect("a shipped preset");
    set_all.sim.non_responding.get_or_insert(0.0);
    let extra = toml::Value::try_from(set_all).expect("config serialises");
    merge_missing(&mut keys, &extra);
    keys
}

/// Adds to `into` every key of `from` it lacks (values of `into` stand).
fn merge_missing(into: &mut toml::Value, from: &toml::Value) {
    if let (Some(a), Some(b)) = (into.as_table_mut(), from.as_table()) {
        for (k, v) in b {
            match a.get_mut(k) {
                Some(mine) => merge_missing(mine, v),
                None => {
                    a.insert(k.clone(), v.clone());
                }
            }
        }
    }
}

/// The dotted path of `key`: itself when dotted or a top-level name (`seed`, `sim`...),
/// else (keywords only) the first section of `SECTIONS` that has such a field.
fn resolve_key(defaults: &toml::Value, key: &str, exact: bool) -> PyResult<String> {
    if key.contains('.') || lookup(defaults, key).is_some() || exact {
        return Ok(key.to_string());
    }
    if key == "reward" {
        return Ok("sim.reward".into());
    }
    for s in SECTIONS {
        let dotted = format!("{s}.{key}");
        if lookup(defaults, &dotted).is_some() {
            return Ok(dotted);
        }
    }
    Err(PyValueError::new_err(format!(
        "unknown configuration key `{key}`: expected a field of {} (e.g. flights=20, \
         obs_layout=\"boundary40\", k_track=0.1, reward={{...}}), a section (sim, dqn, \
         train) given as a dict, or a dotted key such as \"train.exit_shield\"",
        SECTIONS.join(", ")
    )))
}

fn lookup<'a>(v: &'a toml::Value, dotted: &str) -> Option<&'a toml::Value> {
    dotted.split('.').try_fold(v, |v, part| v.get(part))
}

/// A Python value as TOML value syntax; `field` names it in errors.
fn to_toml(v: &Bound<'_, PyAny>, field: &str) -> PyResult<String> {
    Ok(to_value(v, field)?.to_string())
}

fn to_value(v: &Bound<'_, PyAny>, field: &str) -> PyResult<toml::Value> {
    // bool before int: Python's bool is an int.
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract::<i64>().map(toml::Value::Integer).map_err(|_| {
            PyValueError::new_err(format!("{field}: integer out of the 64-bit range"))
        });
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut items = Vec::new();
        for item in v.try_iter()? {
            items.push(to_value(&item?, field)?);
        }
        return Ok(toml::Value::Array(items));
    }
    // numpy scalars and other number-likes.
    if let Ok(i) = v.call_method0("__index__").and_then(|i| i.extract::<i64>()) {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = v.call_method0("__float__").and_then(|f| f.extract::<f64>()) {
        return Ok(toml::Value::Float(f));
    }
    Err(PyValueError::new_err(format!(
        "{field}: expected a bool, int, float, str or list, got {}",
        type_name(v)
    )))
}

/// The Python type name of `v`, for messages.
pub fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}
