//! The native peer of `python/bench/vecenv_bench.py`: the same K simulators stepped with
//! the same actions and auto-reset as `VecEnv`, in a plain Rust loop without Python or
//! numpy, so the script can report VecEnv's throughput as a ratio to it in one run.

use std::time::Instant;

use airsep::sim::Env;
use numpy::{PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::config::run_config;

/// Steps `num_envs` simulators `actions.shape[0]` times with `actions[t, k, i]` (uint8),
/// resetting an ended episode on the next seed from `seed`; returns (aircraft-steps,
/// seconds), counting the flights that acted.
#[pyfunction]
#[pyo3(signature = (actions, seed=0, config=None, **overrides))]
pub fn bench_native(
    py: Python<'_>,
    actions: &Bound<'_, PyArray3<u8>>,
    seed: u64,
    config: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<(u64, f64)> {
    let cfg = run_config(config, overrides)?;
    let [steps, k_envs, f] = <[usize; 3]>::try_from(actions.shape()).expect("3-D array");
    if f != cfg.sim.flights || k_envs == 0 {
        return Err(PyValueError::new_err(format!(
            "actions: expected shape (T, K, {}), got {:?}",
            cfg.sim.flights,
            actions.shape()
        )));
    }
    let table: Vec<u8> = actions
        .readonly()
        .as_array()
        .iter()
        .map(|&a| a % 10)
        .collect();
    let proto = Env::new(cfg.sim.clone()).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let mut envs = vec![proto; k_envs];
    let mut next = seed;
    for env in &mut envs {
        env.reset(next)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        next += 1;
    }
    py.detach(move || -> PyResult<(u64, f64)> {
        let mut aircraft_steps = 0u64;
        let t = Instant::now();
        for step in 0..steps {
            for (k, env) in envs.iter_mut().enumerate() {
                aircraft_steps += env.flights().iter().filter(|f| f.is_active()).count() as u64;
                let at = (step * k_envs + k) * f;
                env.step(&table[at..at + f]);
                if env.is_over() {
                    env.reset(next)
                        .map_err(|e| PyValueError::new_err(e.to_string()))?;
                    next += 1;
                }
                std::hint::black_box(env.obs_all());
            }
        }
        Ok((aircraft_steps, t.elapsed().as_secs_f64()))
    })
}
