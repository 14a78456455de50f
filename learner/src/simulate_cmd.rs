//! `airsep-learner simulate`: one episode from a seed or a scenario file, with its
//! scenario and trace written out.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use airsep::config::SimConfig;
use airsep::eval::fly_episode;
use airsep::policy::Policy;
use airsep::sim::{Env, Scenario};
use airsep::trace::write_line;

use crate::ConfigArgs;
use crate::policies;

/// The flags that choose one episode: the scenario (seed or file), the policy flying it
/// and the configuration; shared by `simulate` and `render`.
#[derive(Args, Debug)]
pub struct EpisodeArgs {
    /// Scenario seed.
    #[arg(
        long,
        conflicts_with = "scenario",
        required_unless_present = "scenario"
    )]
    pub seed: Option<u64>,
    /// Scenario file (JSON) to fly instead of a seed.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Policy flying every flight: none, roa, mvp, mvp_bs, mvp_bs_veto and mvp_bs_arc (bank dynamics only), dqn; a
    /// `+shield` suffix (e.g. dqn+shield) flies it behind the exit shield.
    #[arg(long, default_value = "none")]
    pub policy: String,
    /// Checkpoint file of the dqn policy.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Flights (with --seed; the sector area scales with it).
    #[arg(long)]
    pub flights: Option<usize>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// An episode ready to fly.
pub struct Episode {
    /// The scenario.
    pub scenario: Scenario,
    /// Its configuration, with the observation layout the policy reads.
    pub sim_cfg: SimConfig,
    /// The policy.
    pub policy: Box<dyn Policy>,
    /// Where the scenario came from, in words (`seed 7`, `scenario FILE`).
    pub origin: String,
}

impl EpisodeArgs {
    /// Resolves the scenario, its configuration and the policy.
    pub fn prepare(&self) -> Result<Episode> {
        let extra: Vec<String> = self
            .flights
            .map(|n| format!("sim.flights={n}"))
            .into_iter()
            .collect();
        let run_cfg = self.cfg.load(&extra)?;
        let (scenario, mut sim_cfg, origin) = match (&self.scenario, self.seed) {
            (Some(path), _) => {
                let (s, c) = Scenario::load(path, &run_cfg.sim)?;
                (s, c, format!("scenario {}", path.display()))
            }
            (None, Some(seed)) => (
                Scenario::generate(&run_cfg.sim, seed)?,
                run_cfg.sim.clone(),
                format!("seed {seed}"),
            ),
            (None, None) => unreachable!("clap requires --seed or --scenario"),
        };
        let (policy, layout) = policies::make_for_model(
            &self.policy,
            self.checkpoint.as_deref(),
            self.cfg.preset.as_deref(),
        )?;
        policy.check_config(&sim_cfg).context("--policy")?;
        sim_cfg.obs_layout = policies::layout_for(sim_cfg.obs_layout, [layout])?;
        Ok(Episode {
            scenario,
            sim_cfg,
            policy,
            origin,
        })
    }
}

/// Flags of `simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub episode: EpisodeArgs,
    /// Write the scenario flown as JSON.
    #[arg(long, value_name = "FILE")]
    pub export_scenario: Option<PathBuf>,
    /// Write the trace, one JSON line per step.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
}

/// Runs `simulate`.
pub fn run(a: SimulateArgs) -> Result<()> {
    let Episode {
        scenario,
        sim_cfg,
        mut policy,
        ..
    } = a.episode.prepare()?;
    if let Some(path) = &a.export_scenario {
        let text = serde_json::to_string_pretty(&scenario.to_json(&sim_cfg))?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("--export-scenario {}", path.display()))?;
    }
    let mut env = Env::new(sim_cfg)?;
    env.reset_to(&scenario);
    let mut trace = match &a.trace {
        Some(p) => Some(BufWriter::new(
            File::create(p).with_context(|| format!("--trace {}", p.display()))?,
        )),
        None => None,
    };
    let mut io_err = None;
    if let Some(w) = trace.as_mut() {
        write_line(w, &env, None)?;
    }
    fly_episode(&mut env, policy.as_mut(), |e, acts| {
        if let (Some(w), None) = (trace.as_mut(), &io_err)
            && let Err(err) = write_line(w, e, Some(acts))
        {
            io_err = Some(err);
        }
    });
    if let Some(e) = io_err {
        return Err(e).context("writing the trace");
    }
    if let Some(mut w) = trace {
        w.flush().context("writing the trace")?;
    }
    let m = env.metrics();
    println!(
        "policy {}: {} steps, success {}, conflicts {} pair-steps / {} pairs, min separation {:.2} NM, \
         arrived {}, exited {}, unfinished {}, reward {:.2}",
        a.episode.policy,
        m.steps,
        m.success(),
        m.simultaneous_conflicts,
        m.aircraft_conflicts,
        m.min_separation_nm,
        m.arrived,
        m.exited,
        m.unfinished,
        m.reward
    );
    Ok(())
}
