//! `Simulator`: one simulator, one episode at a time, no auto-reset; what the
//! PettingZoo `parallel_env` steps. It also keeps the episode's snapshots for rendering.

use std::collections::HashMap;

use airsep::run_config::RunConfig;
use airsep::sim::Env;
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::config::run_config;
use crate::input::read_actions;
use crate::policies::{BoxedPolicy, for_sim};
use crate::render_scene::{Snap, layout, scene, snapshot};

/// One simulator of one configuration.
// Python's allocator places a pyclass at 16-byte alignment only: more would fault.
const _: () = assert!(std::mem::align_of::<Simulator>() <= airsep::sim::env::MAX_ALIGN);

#[pyclass(module = "airsep._airsep", subclass)]
pub struct Simulator {
    env: Env,
    cfg: RunConfig,
    seed: Option<u64>,
    actions: Vec<u8>,
    record: bool,
    snaps: Vec<Snap>,
    policies: HashMap<String, BoxedPolicy>,
}

#[pymethods]
impl Simulator {
    #[new]
    #[pyo3(signature = (config=None, record_frames=false, **overrides))]
    fn new(
        config: Option<&Bound<'_, PyAny>>,
        record_frames: bool,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let cfg = run_config(config, overrides)?;
        let env = Env::new(cfg.sim.clone()).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self {
            env,
            cfg,
            seed: None,
            actions: Vec::new(),
            record: record_frames,
            snaps: Vec::new(),
            policies: HashMap::new(),
        })
    }

    /// Flights per scenario as configured.
    #[getter]
    fn max_flights(&self) -> usize {
        self.cfg.sim.flights
    }
    /// Floats per flight observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    /// The observation layout's name.
    #[getter]
    fn obs_layout(&self) -> &'static str {
        self.cfg.sim.obs_layout.name()
    }
    /// Episode length limit, steps.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.cfg.sim.max_steps
    }
    /// The run seed of the configuration (`seed = ...` in the TOML).
    #[getter]
    fn config_seed(&self) -> u64 {
        self.cfg.seed
    }
    /// The resolved configuration as TOML.
    #[getter]
    fn config_toml(&self) -> String {
        self.cfg.to_toml()
    }
    /// The scenario seed of the current episode (None before the first reset).
    #[getter]
    fn seed(&self) -> Option<u64> {
        self.seed
    }
    /// Steps taken in the current episode.
    #[getter]
    fn step_count(&self) -> u32 {
        self.env.step_count()
    }
    /// Whether the episode has ended.
    #[getter]
    fn is_over(&self) -> bool {
        self.seed.is_none() || self.env.is_over()
    }
    /// Flights in the current episode.
    #[getter]
    fn num_flights(&self) -> usize {
        self.env.flights().len()
    }

    /// Starts the episode of scenario `seed`.
    fn reset(&mut self, seed: u64) -> PyResult<()> {
        self.env
            .reset(seed)
            .map_err(|e| PyValueError::new_err(format!("scenario seed {seed}: {e}")))?;
        self.seed = Some(seed);
        self.actions = vec![0; self.env.flights().len()];
        self.snaps.clear();
        if self.record {
            self.snaps.push(snapshot(&self.env));
        }
        Ok(())
    }

    /// One step; `actions[i]` is flight i's action (ignored for flights done).
    fn step(&mut self, actions: &Bound<'_, PyAny>) -> PyResult<()> {
        if self.is_over() {
            return Err(PyValueError::new_err(
                "step after the episode ended (or before reset): call reset(seed)",
            ));
        }
        let flights = self.env.flights();
        read_actions(
            actions,
            &[flights.len()],
            "actions",
            |i| flights[i].is_active(),
            &mut self.actions,
        )?;
        self.env.step(&self.actions);
        if self.record {
            self.snaps.push(snapshot(&self.env));
        }
        Ok(())
    }

    /// Every flight's observation, shape [flights, obs_dim] (zeros for flights done).
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let n = self.env.flights().len();
        PyArray1::from_slice(py, self.env.obs_all()).reshape([n, self.env.obs_dim()])
    }
    /// Whether each flight still flies.
    fn active<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        let v: Vec<bool> = self.env.flights().iter().map(|f| f.is_active()).collect();
        PyArray1::from_vec(py, v)
    }
    /// Each flight's reward for the last step (0 for flights that did not act).
    fn rewards<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, self.env.rewards())
    }
    /// Whether each flight acted in the last step.
    fn acted<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        let n = self.env.flights().len();
        PyArray1::from_vec(py, (0..n).map(|i| self.env.acted(i)).collect())
    }
    /// Whether each flight ended (arrived or exited) in the last step.
    fn terminal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        let n = self.env.flights().len();
        PyArray1::from_vec(py, (0..n).map(|i| self.env.terminal(i)).collect())
    }
    /// Each flight's status: "active", "arrived" or "exited".
    fn statuses(&self) -> Vec<&'static str> {
        use airsep::sim::FlightStatus::*;
        self.env
            .flights()
            .iter()
            .map(|f| match f.status {
                Active => "active",
                Arrived => "arrived",
                Exited => "exited",
                Pending => "pending",
            })
            .collect()
    }
    /// The episode's metrics so far (final once over), as JSON.
    fn metrics_json(&self) -> String {
        serde_json::to_string(self.env.metrics()).expect("metrics serialise")
    }

    /// The actions of a built-in policy for the current state, int64 [flights]. A policy
    /// that flies continuous commands (`mvp_bs`, a model trained over it) is refused: its
    /// actions would all be "keep"; `step_policy(name)` flies it.
    fn policy_actions<'py>(
        &mut self,
        py: Python<'py>,
        name: &str,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        if self.seed.is_none() {
            return Err(PyValueError::new_err("policy_actions before reset"));
        }
        let acts = self.decide(name)?;
        if !self.policies[name].commands().is_empty() {
            return Err(PyValueError::new_err(commands_refusal(name, "step_policy")));
        }
        let out: Vec<i64> = self
            .env
            .flights()
            .iter()
            .zip(&acts)
            .map(|(f, &a)| if f.is_active() { a as i64 } else { 0 })
            .collect();
        Ok(PyArray1::from_vec(py, out))
    }

    /// One step flown by a built-in policy, with its continuous commands where it gives
    /// them (the way `airsep-learner eval` flies it).
    fn step_policy(&mut self, name: &str) -> PyResult<()> {
        if self.is_over() {
            return Err(PyValueError::new_err(
                "step_policy after the episode ended (or before reset): call reset(seed)",
            ));
        }
        let acts = self.decide(name)?;
        self.env
            .step_commands(&acts, self.policies[name].commands());
        self.actions = acts;
        if self.record {
            self.snaps.push(snapshot(&self.env));
        }
        Ok(())
    }

    /// The picture of the current step as `airsep-learner render` draws it, RGB uint8
    /// [height, width, 3]; `policy` is the name its title shows and `last_step` the
    /// episode length its header shows (default: the configured step limit).
    #[pyo3(signature = (size=720, policy="python", last_step=None))]
    fn render_rgb<'py>(
        &self,
        py: Python<'py>,
        size: u32,
        policy: &str,
        last_step: Option<u32>,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if !self.record {
            return Err(PyValueError::new_err(
                "render: this simulator was made without record_frames=True \
                 (use render_mode=\"rgb_array\")",
            ));
        }
        if self.snaps.is_empty() {
            return Err(PyValueError::new_err("render before reset"));
        }
        if !(200..=4000).contains(&size) {
            return Err(PyValueError::new_err(format!(
                "render size: expected 200 to 4000 pixels, got {size}"
            )));
        }
        let title = crate::render::title(self.seed.unwrap_or(0), policy, &self.env);
        let last = last_step.unwrap_or(self.cfg.sim.max_steps);
        let l = layout(&self.env, size, title, last);
        let k = self.snaps.len() - 1;
        let rgb = scene(&l, &self.snaps, k)
            .rasterise()
            .map_err(|e| PyValueError::new_err(format!("render: {e:#}")))?;
        let (w, h) = (l.width as usize, l.height as usize);
        PyArray1::from_vec(py, rgb).reshape([h, w, 3])
    }
}

impl Simulator {
    /// Policy `name`'s actions for the current state (built on first use and kept, since
    /// MVP holds resolutions across steps).
    fn decide(&mut self, name: &str) -> PyResult<Vec<u8>> {
        if !self.policies.contains_key(name) {
            let p = for_sim(name, &self.cfg.sim, "this simulator")?;
            self.policies.insert(name.to_string(), p);
        }
        let p = self.policies.get_mut(name).expect("inserted above");
        let mut acts = vec![0u8; self.env.flights().len()];
        p.act(&self.env, &mut acts);
        Ok(acts)
    }
}

/// Why `policy_actions` refuses a policy of continuous commands, and what flies it.
pub(crate) fn commands_refusal(name: &str, instead: &str) -> String {
    format!(
        "policy `{name}` flies continuous track and speed commands, which actions cannot \
         carry (they would all be \"keep\"): fly it with {instead}(\"{name}\")"
    )
}
