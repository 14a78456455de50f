//! The `airsep` Python package's native module, `airsep._airsep`: the library's
//! simulator, baselines, evaluation and model files behind pyo3. It wraps the `airsep`
//! crate and re-implements none of it; the Python side (python/python/airsep) adds the
//! PettingZoo wrapper, the policy functions and the docstrings users read.
//!
//! Every error a caller can cause comes back as a Python `ValueError` naming the field;
//! nothing panics across the FFI boundary (pyo3 would turn a panic into a
//! `PanicException`, which the tests treat as a failure).

use pyo3::prelude::*;

mod bench;
mod config;
mod evaluate;
mod input;
mod model;
mod policies;
mod render;
mod simulator;
mod vec_env;

// The render command's own scene code, compiled into this module so that
// `render_mode="rgb_array"` draws the picture `airsep-learner render` draws.
#[allow(dead_code)]
#[path = "../../learner/src/plot_common.rs"]
mod plot_common;
#[allow(dead_code, unused_imports)]
#[path = "../../learner/src/plot_scene/mod.rs"]
mod plot_scene;
#[allow(dead_code)]
#[path = "../../learner/src/render_scene.rs"]
mod render_scene;

/// The native module; `airsep/__init__.py` re-exports what users call.
#[pymodule]
fn _airsep(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<vec_env::VecEnv>()?;
    m.add_class::<simulator::Simulator>()?;
    m.add_function(wrap_pyfunction!(config::resolve_config, m)?)?;
    m.add_function(wrap_pyfunction!(bench::bench_native, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(model::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(model::save_model, m)?)?;
    m.add_function(wrap_pyfunction!(model::shipped_model_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(render::decode_gif_frames, m)?)?;
    m.add("NUM_ACTIONS", airsep::sim::NUM_ACTIONS)?;
    m.add(
        "ACTION_NAMES",
        vec![
            "keep", "direct", "right 15", "right 30", "right 45", "left 15", "left 30", "left 45",
            "faster", "slower",
        ],
    )?;
    m.add("POLICY_NAMES", policies::POLICY_NAMES.to_vec())?;
    Ok(())
}
