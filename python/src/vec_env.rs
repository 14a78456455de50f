//! `VecEnv`: K simulators stepped per call into preallocated numpy buffers, with
//! auto-reset, the GIL released while the simulators run.

use std::collections::HashMap;

use airsep::metrics::EpisodeMetrics;
use airsep::run_config::RunConfig;
use airsep::sim::Env;
use airsep::sim::scenario::Scenario;
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::config::run_config;
use crate::input::read_actions;
use crate::policies::{BoxedPolicy, for_sim};

/// Raw pointers into the numpy buffers, for the simulators to write while the GIL is
/// released. The buffers belong to the `VecEnv` (it holds a reference to each) and are
/// C-contiguous of the lengths recorded at construction.
struct Buffers {
    obs: *mut f32,
    final_obs: *mut f32,
    active: *mut bool,
    rewards: *mut f32,
    terminations: *mut bool,
    truncations: *mut bool,
    done: *mut bool,
    seeds: *mut u64,
}

// SAFETY: the pointers are only dereferenced inside `VecEnv::step`/`reset` while `self`
// is mutably borrowed, so no other Rust code touches the buffers; Python code in another
// thread could, as with any numpy operation that releases the GIL.
unsafe impl Send for Buffers {}

/// What a step returns: (obs, active, rewards, terminations, truncations).
type StepOutput<'py> = (
    Bound<'py, PyArray3<f32>>,
    Bound<'py, PyArray2<bool>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<bool>>,
    Bound<'py, PyArray2<bool>>,
);

/// The largest observation buffer a `VecEnv` allocates (4 GiB of float32).
const MAX_OBS_FLOATS: usize = 1 << 30;

/// K simulators of one configuration.
// Python's allocator places a pyclass at 16-byte alignment only: more would fault.
const _: () = assert!(std::mem::align_of::<VecEnv>() <= airsep::sim::env::MAX_ALIGN);

#[pyclass(module = "airsep._airsep", subclass)]
pub struct VecEnv {
    envs: Vec<Env>,
    cfg: RunConfig,
    max_flights: usize,
    obs_dim: usize,
    next_seed: u64,
    actions: Vec<u8>,
    obs: Py<PyArray3<f32>>,
    final_obs: Py<PyArray3<f32>>,
    active: Py<PyArray2<bool>>,
    rewards: Py<PyArray2<f32>>,
    terminations: Py<PyArray2<bool>>,
    truncations: Py<PyArray2<bool>>,
    done: Py<PyArray1<bool>>,
    seeds: Py<PyArray1<u64>>,
    finished: Vec<(u64, EpisodeMetrics)>,
    policies: HashMap<String, Vec<BoxedPolicy>>,
    started: bool,
}

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (num_envs, config=None, seed=0, **overrides))]
    fn new(
        py: Python<'_>,
        num_envs: i64,
        config: Option<&Bound<'_, PyAny>>,
        seed: u64,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        if !(1..=65_536).contains(&num_envs) {
            return Err(PyValueError::new_err(format!(
                "num_envs: expected 1 to 65536 simulators, got {num_envs}"
            )));
        }
        let k = num_envs as usize;
        let cfg = run_config(config, overrides)?;
        let env = Env::new(cfg.sim.clone()).map_err(|e| PyValueError::new_err(e.to_string()))?;
        // Under continuous traffic `flights` is only a floor: the slots hold any episode.
        let most =
            Scenario::max_flights(&cfg.sim).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let (f, d) = (most.max(cfg.sim.flights), env.obs_dim());
        if k.saturating_mul(f).saturating_mul(d) > MAX_OBS_FLOATS {
            return Err(PyValueError::new_err(format!(
                "num_envs x flights: {k} x {f} observations of {d} floats exceed the \
                 {MAX_OBS_FLOATS} floats a VecEnv buffer may hold"
            )));
        }
        Ok(Self {
            envs: vec![env; k],
            max_flights: f,
            obs_dim: d,
            next_seed: seed,
            actions: vec![0; k * f],
            obs: PyArray3::zeros(py, [k, f, d], false).unbind(),
            final_obs: PyArray3::zeros(py, [k, f, d], false).unbind(),
            active: PyArray2::from_vec2(py, &vec![vec![false; f]; k])?.unbind(),
            rewards: PyArray2::zeros(py, [k, f], false).unbind(),
            terminations: PyArray2::from_vec2(py, &vec![vec![false; f]; k])?.unbind(),
            truncations: PyArray2::from_vec2(py, &vec![vec![false; f]; k])?.unbind(),
            done: PyArray1::from_vec(py, vec![false; k]).unbind(),
            seeds: PyArray1::zeros(py, [k], false).unbind(),
            finished: Vec::new(),
            policies: HashMap::new(),
            cfg,
            started: false,
        })
    }

    /// Number of simulators K.
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }
    /// Flight slots per simulator.
    #[getter]
    fn max_flights(&self) -> usize {
        self.max_flights
    }
    /// Floats per flight observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Number of discrete actions.
    #[getter]
    fn num_actions(&self) -> usize {
        airsep::sim::NUM_ACTIONS
    }
    /// The observation layout's name.
    #[getter]
    fn obs_layout(&self) -> &'static str {
        self.cfg.sim.obs_layout.name()
    }
    /// The resolved configuration as TOML.
    #[getter]
    fn config_toml(&self) -> String {
        self.cfg.to_toml()
    }
    /// Observations, float32 [K, max_flights, obs_dim] (zeros for flights not flying); the same array on every call.
    #[getter]
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        self.obs.bind(py).clone()
    }
    /// The last observation of the episodes that ended in the last step (see `episode_done`).
    #[getter]
    fn final_obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        self.final_obs.bind(py).clone()
    }
    /// Flights that act on the next step, bool [K, max_flights].
    #[getter]
    fn active<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        self.active.bind(py).clone()
    }
    /// Each flight's reward for the last step, float32 [K, max_flights] (0 where it did not act).
    #[getter]
    fn rewards<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.rewards.bind(py).clone()
    }
    /// Flights that arrived or exited in the last step, bool [K, max_flights].
    #[getter]
    fn terminations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        self.terminations.bind(py).clone()
    }
    /// Flights still flying when the step limit ended their episode in the last step.
    #[getter]
    fn truncations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        self.truncations.bind(py).clone()
    }
    /// Simulators whose episode ended in the last step (and were reset), bool [K].
    #[getter]
    fn episode_done<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.done.bind(py).clone()
    }
    /// Each simulator's current scenario seed, uint64 [K].
    #[getter]
    fn episode_seeds<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        self.seeds.bind(py).clone()
    }

    /// Starts every simulator on a fresh scenario: env k flies seed `seed + k` (or the
    /// next unused seeds when `seed` is None). Returns (obs, active).
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyArray2<bool>>)> {
        if let Some(s) = seed {
            self.next_seed = s;
        }
        let bufs = self.buffers(py);
        let (f, d) = (self.max_flights, self.obs_dim);
        let envs = &mut self.envs;
        let next = &mut self.next_seed;
        py.detach(move || -> Result<(), String> {
            for (k, env) in envs.iter_mut().enumerate() {
                // SAFETY: see `Buffers`; every index is within the buffers' lengths.
                unsafe {
                    start(env, k, f, d, next, &bufs)?;
                    std::ptr::write_bytes(bufs.rewards.add(k * f), 0, f);
                    std::ptr::write_bytes(bufs.terminations.add(k * f), 0, f);
                    std::ptr::write_bytes(bufs.truncations.add(k * f), 0, f);
                    *bufs.done.add(k) = false;
                }
            }
            Ok(())
        })
        .map_err(PyValueError::new_err)?;
        self.started = true;
        Ok((self.obs(py), self.active(py)))
    }

    /// Steps every simulator with `actions` (integers, shape [K, max_flights]; entries of
    /// flights not active are ignored). A simulator whose episode ends is reset on the next
    /// seed. Returns (obs, active, rewards, terminations, truncations).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<StepOutput<'py>> {
        if !self.started {
            return Err(PyValueError::new_err(
                "step before reset: call reset() first",
            ));
        }
        let (k_envs, f) = (self.envs.len(), self.max_flights);
        {
            let active = self.active.bind(py).readonly();
            let mask = active.as_slice().expect("own contiguous buffer");
            read_actions(
                actions,
                &[k_envs, f],
                "actions",
                |i| mask[i],
                &mut self.actions,
            )?;
        }
        let acts = std::mem::take(&mut self.actions);
        let out = self.advance(py, |k, env| {
            let n = env.flights().len();
            env.step(&acts[k * f..k * f + n]);
        });
        self.actions = acts;
        out
    }

    /// Steps every simulator one step flown by a built-in policy (`none`, `roa`, `mvp`,
    /// `mvp_bs`, `dqn`, optionally `+shield`), with its continuous commands where it gives
    /// them (the way `airsep-learner eval` flies it). Returns what `step` returns.
    fn step_policy<'py>(&mut self, py: Python<'py>, name: &str) -> PyResult<StepOutput<'py>> {
        if !self.started {
            return Err(PyValueError::new_err(
                "step_policy before reset: call reset() first",
            ));
        }
        self.load_policy(name)?;
        let mut pols = self.policies.remove(name).expect("loaded above");
        let out = self.advance(py, |k, env| {
            let p = &mut pols[k];
            let mut acts = vec![0u8; env.flights().len()];
            p.act(env, &mut acts);
            env.step_commands(&acts, p.commands());
        });
        self.policies.insert(name.to_string(), pols);
        out
    }

    /// The actions of a built-in policy (`none`, `roa`, `mvp`, `dqn`, optionally
    /// `+shield`) for every simulator's current state, shape [K, max_flights], int64; a
    /// policy of continuous commands (`mvp_bs`) is refused (its actions would all be
    /// "keep"): `step_policy` flies it.
    fn policy_actions<'py>(
        &mut self,
        py: Python<'py>,
        name: &str,
    ) -> PyResult<Bound<'py, PyArray2<i64>>> {
        if !self.started {
            return Err(PyValueError::new_err(
                "policy_actions before reset: call reset() first",
            ));
        }
        self.load_policy(name)?;
        let f = self.max_flights;
        let pols = self.policies.get_mut(name).expect("loaded above");
        let envs = &self.envs;
        let (out, commands) = py.detach(|| {
            let mut out = vec![0i64; envs.len() * f];
            let mut acts = vec![0u8; f];
            let mut commands = false;
            for (k, (env, p)) in envs.iter().zip(pols.iter_mut()).enumerate() {
                acts.fill(0);
                p.act(env, &mut acts);
                commands |= !p.commands().is_empty();
                for (i, f_) in env.flights().iter().enumerate() {
                    out[k * f + i] = if f_.is_active() { acts[i] as i64 } else { 0 };
                }
            }
            (out, commands)
        });
        if commands {
            return Err(PyValueError::new_err(crate::simulator::commands_refusal(
                name,
                "VecEnv.step_policy",
            )));
        }
        numpy::PyArray1::from_vec(py, out).reshape([self.envs.len(), f])
    }

    /// Metrics of the episodes finished since the last call, as a JSON list of
    /// `{"seed": S, "metrics": {...}}` (the Python wrapper parses it).
    fn pop_finished_json(&mut self) -> String {
        let v: Vec<serde_json::Value> = self
            .finished
            .drain(..)
            .map(|(seed, m)| serde_json::json!({"seed": seed, "metrics": m}))
            .collect();
        serde_json::Value::Array(v).to_string()
    }
}

impl VecEnv {
    /// One copy of the built-in policy `name` per simulator, made once and kept.
    fn load_policy(&mut self, name: &str) -> PyResult<()> {
        if !self.policies.contains_key(name) {
            let v = (0..self.envs.len())
                .map(|_| for_sim(name, &self.cfg.sim, "this VecEnv"))
                .collect::<PyResult<Vec<_>>>()?;
            self.policies.insert(name.to_string(), v);
        }
        Ok(())
    }

    /// Steps simulator k with `fly(k, env)`, then fills the buffers, auto-resetting the
    /// simulators whose episode ended; the GIL is released meanwhile.
    fn advance<'py>(
        &mut self,
        py: Python<'py>,
        mut fly: impl FnMut(usize, &mut Env) + Send,
    ) -> PyResult<StepOutput<'py>> {
        let (f, d) = (self.max_flights, self.obs_dim);
        let bufs = self.buffers(py);
        let envs = &mut self.envs;
        let next = &mut self.next_seed;
        let finished = &mut self.finished;
        py.detach(move || -> Result<(), String> {
            for (k, env) in envs.iter_mut().enumerate() {
                fly(k, env);
                let n = env.flights().len();
                let over = env.is_over();
                // SAFETY: see `Buffers`; every index is within the buffers' lengths.
                unsafe {
                    for i in 0..f {
                        let at = k * f + i;
                        let flying = i < n && env.acted(i);
                        *bufs.rewards.add(at) = if flying { env.rewards()[i] } else { 0.0 };
                        *bufs.terminations.add(at) = flying && env.terminal(i);
                        *bufs.truncations.add(at) = over && i < n && env.flights()[i].is_active();
                    }
                    *bufs.done.add(k) = over;
                    if over {
                        finished.push((*bufs.seeds.add(k), *env.metrics()));
                        write_obs(env, bufs.final_obs.add(k * f * d), f, d);
                        start(env, k, f, d, next, &bufs)?;
                    } else {
                        write_obs(env, bufs.obs.add(k * f * d), f, d);
                        write_active(env, bufs.active.add(k * f), f);
                    }
                }
            }
            Ok(())
        })
        .map_err(PyValueError::new_err)?;
        Ok((
            self.obs(py),
            self.active(py),
            self.rewards(py),
            self.terminations(py),
            self.truncations(py),
        ))
    }

    fn buffers(&self, py: Python<'_>) -> Buffers {
        Buffers {
            obs: self.obs.bind(py).data(),
            final_obs: self.final_obs.bind(py).data(),
            active: self.active.bind(py).data(),
            rewards: self.rewards.bind(py).data(),
            terminations: self.terminations.bind(py).data(),
            truncations: self.truncations.bind(py).data(),
            done: self.done.bind(py).data(),
            seeds: self.seeds.bind(py).data(),
        }
    }
}

/// Resets env `k` on seed `*next` (then advances it) and writes its first observation,
/// active mask and seed.
///
/// # Safety
/// The buffers must be those of a VecEnv of at least k+1 envs of `f` flights of `d` floats.
unsafe fn start(
    env: &mut Env,
    k: usize,
    f: usize,
    d: usize,
    next: &mut u64,
    bufs: &Buffers,
) -> Result<(), String> {
    let seed = *next;
    *next = next.wrapping_add(1);
    env.reset(seed)
        .map_err(|e| format!("scenario seed {seed}: {e}"))?;
    if env.flights().len() > f {
        return Err(format!(
            "scenario seed {seed} has {} flights, more than the {f} slots (`flights`): give \
             flights=N with N at least the most an episode holds (under continuous traffic its \
             initial flights and every entry, which the default slots bound from sample \
             scenarios)",
            env.flights().len()
        ));
    }
    // SAFETY: forwarded from the caller.
    unsafe {
        *bufs.seeds.add(k) = seed;
        write_obs(env, bufs.obs.add(k * f * d), f, d);
        write_active(env, bufs.active.add(k * f), f);
    }
    Ok(())
}

/// Copies `env`'s observation into `f * d` floats at `out`, zero rows past its flights.
///
/// # Safety
/// `out` must be valid for `f * d` writes.
unsafe fn write_obs(env: &Env, out: *mut f32, f: usize, d: usize) {
    let src = env.obs_all();
    // SAFETY: the caller guarantees f * d floats; src has flights * d <= f * d.
    unsafe {
        std::ptr::copy_nonoverlapping(src.as_ptr(), out, src.len());
        std::ptr::write_bytes(out.add(src.len()), 0, f * d - src.len());
    }
}

/// Writes each slot's "active" flag (flight exists and flies) into `f` bools at `out`.
///
/// # Safety
/// `out` must be valid for `f` writes.
unsafe fn write_active(env: &Env, out: *mut bool, f: usize) {
    let flights = env.flights();
    for i in 0..f {
        // SAFETY: i < f.
        unsafe { *out.add(i) = i < flights.len() && flights[i].is_active() };
    }
}
