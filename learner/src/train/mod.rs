//! `airsep-learner train`: trains the shared DQN until a budget is spent, inline (the
//! simulator in this process) or fed by actor processes over iceoryx2.

mod csv_log;
mod inline;
mod ipc;
mod reporter;
mod setup;

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use airsep::ipc::RunName;
use airsep::memory::MemoryNeed;
use airsep::run_config::{RunConfig, describe_differences};
use airsep::training::Learner;
use airsep::training::TrainState;

use crate::ConfigArgs;
use crate::exit_code::{self, Refusal};
use crate::run_dir::{Log, RunDir};
use setup::{Budget, Setup, stop_flag};

/// Flags of `train`.
#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Run name: files go to RUNS_DIR/NAME, iceoryx2 services are named after it.
    #[arg(long)]
    pub run: String,
    /// The run seed (every random draw of the run derives from it).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Continue the run from its newest valid checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Budget: environment steps to take in this invocation (0: none).
    #[arg(long, value_name = "N")]
    pub env_steps: Option<u64>,
    /// Budget: wall-clock minutes for this invocation (0: none).
    #[arg(long, value_name = "M")]
    pub minutes: Option<f64>,
    /// Fly the simulator inside the learner (no actors, no iceoryx2): deterministic.
    #[arg(long)]
    pub inline: bool,
    /// Where runs live.
    #[arg(long, default_value = "runs", value_name = "DIR")]
    pub runs_dir: PathBuf,
    /// Refuse a configuration that needs more memory than this (MB; default 80% of the
    /// machine's memory).
    #[arg(long, value_name = "MB")]
    pub max_memory_mb: Option<u64>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Resolves the run: configuration, resume, directory, budget.
pub fn setup(a: &TrainArgs) -> Result<Setup> {
    let run = RunName::new(&a.run).with_context(|| format!("--run `{}`", a.run))?;
    let dir = RunDir::create(&a.runs_dir, run.as_str())?;
    // Before anything else is touched: one learner per run directory.
    let lock = dir.lock()?;
    let mut log = Log::open(&dir.log());
    for p in dir.remove_stale_temporaries() {
        log.line(&format!(
            "removed {}: left by a writer killed mid-write",
            p.display()
        ));
    }
    let mut extra = Vec::new();
    if let Some(s) = a.seed {
        extra.push(format!("seed={s}"));
    }
    if let Some(n) = a.env_steps {
        extra.push(format!("train.env_steps={n}"));
    }
    if let Some(m) = a.minutes {
        extra.push(format!("train.minutes={m}"));
    }
    let probe = dir.checkpoints(usize::MAX);
    let learner = if a.resume {
        let (found, warnings) = probe.newest_valid();
        for w in warnings {
            log.line(&format!("warning: {w}"));
        }
        match found {
            Some((path, state)) => {
                refuse_foreign_checkpoint(&dir, &path, &state)?;
                let cfg = resumed_config(a, &state, &extra)?;
                check_memory(a, &cfg)?;
                log.line(&format!(
                    "resuming {} from {} (env steps {}, episodes {}, learn steps {})",
                    run.as_str(),
                    path.display(),
                    state.env_steps,
                    state.episodes,
                    state.learn_steps()
                ));
                let mut state = state;
                state.config = cfg;
                Learner::from_state(state)?
            }
            None => {
                log.line(&format!(
                    "warning: run {} has no valid checkpoint; starting it afresh",
                    run.as_str()
                ));
                let cfg = if a.cfg.config.is_none() && dir.config().exists() {
                    RunConfig::load(Some(&dir.config()), &[a.cfg.set.clone(), extra].concat())?
                } else {
                    a.cfg.load(&extra)?
                };
                check_memory(a, &cfg)?;
                Learner::new(cfg).map_err(|e| Refusal(e.to_string()))?
            }
        }
    } else {
        if !probe.list().is_empty() {
            return Err(Refusal(format!(
                "run `{}` already has checkpoints in {}: pass --resume to continue it, or choose another --run",
                run.as_str(),
                probe.path().display()
            ))
            .into());
        }
        let cfg = a.cfg.load(&extra)?;
        check_memory(a, &cfg)?;
        Learner::new(cfg).map_err(|e| Refusal(e.to_string()))?
    };
    let t = &learner.config().train;
    let budget = Budget {
        env_steps: t.env_steps,
        seconds: t.minutes * 60.0,
    };
    if budget.env_steps == 0 && budget.seconds == 0.0 {
        return Err(Refusal(
            "no budget: set --env-steps N or --minutes M (or train.env_steps / train.minutes)"
                .into(),
        )
        .into());
    }
    airsep::atomic_file::write_atomic(&dir.config(), learner.config().to_toml().as_bytes())
        .with_context(|| format!("writing {}", dir.config().display()))?;
    Ok(Setup {
        run,
        dir,
        learner,
        budget,
        log,
        lock,
    })
}

/// Refuses a configuration whose memory need exceeds `--max-memory-mb` or, without it,
/// [`airsep::memory::DEFAULT_MEMORY_FRACTION`] of the machine's memory; before anything
/// is allocated.
fn check_memory(a: &TrainArgs, cfg: &RunConfig) -> Result<()> {
    let limit = match a.max_memory_mb {
        Some(mb) => Some((mb.saturating_mul(1 << 20), format!("--max-memory-mb {mb}"))),
        None => airsep::memory::default_limit()
            .map(|(b, origin)| (b, format!("{origin}; raise it with --max-memory-mb"))),
    };
    if let Some((bytes, origin)) = limit {
        MemoryNeed::of(cfg).check(cfg, bytes, &origin)?;
    }
    Ok(())
}

/// A checkpoint must belong to the run it is found in: when the run's `config.toml`
/// (written by the learner that made the run) disagrees with the checkpoint's own
/// `[sim]`, `[dqn]` or seed, the checkpoint was copied in from another run and resuming
/// from it would silently turn this run into that one.
fn refuse_foreign_checkpoint(
    dir: &RunDir,
    path: &std::path::Path,
    state: &TrainState,
) -> Result<()> {
    if !dir.config().exists() {
        return Ok(());
    }
    let run_cfg = RunConfig::load(Some(&dir.config()), &[])
        .with_context(|| format!("reading the run's {}", dir.config().display()))?;
    let differences = run_cfg.shared_differences(&state.config);
    if differences.is_empty() {
        return Ok(());
    }
    let shape = |c: &RunConfig| format!("{:?}", c.layer_sizes());
    let (run_shape, ckpt_shape) = (shape(&run_cfg), shape(&state.config));
    let shapes = if run_shape == ckpt_shape {
        String::new()
    } else {
        format!("the run's network is {run_shape}, the checkpoint's is {ckpt_shape}; ")
    };
    Err(Refusal(format!(
        "{} does not belong to this run: {shapes}{} differ from {} ({}); move it away or resume the run it came from",
        path.display(),
        if differences.len() == 1 { "one value does" } else { "values" },
        dir.config().display(),
        describe_differences(&differences)
    ))
    .into())
}

/// On resume the run keeps its configuration; only `train.*` (budgets, scheduling) may
/// change, from `--config` or `--set`.
fn resumed_config(a: &TrainArgs, state: &TrainState, extra: &[String]) -> Result<RunConfig> {
    let mut sets = a.cfg.set.clone();
    sets.extend_from_slice(extra);
    let cfg = RunConfig::load_onto(&state.config, a.cfg.config.as_deref(), &sets)?;
    let differences = state.config.shared_differences(&cfg);
    if !differences.is_empty() {
        return Err(Refusal(format!(
            "a resumed run keeps its [sim], [dqn] and seed; only train.* values may change, but {} (the run's value vs the new one)",
            describe_differences(&differences)
        ))
        .into());
    }
    Ok(cfg)
}

/// Runs `train`. Whatever error ends it is also appended to the run's `learner.log`
/// (a supervisor's log then holds the reason a learner stopped), except a refusal for a
/// run locked by another learner, which touches nothing of that run.
pub fn run(a: TrainArgs) -> Result<()> {
    let result = run_logged(&a);
    if let Err(e) = &result
        && !exit_code::is_locked(e)
        && let Ok(name) = RunName::new(&a.run)
    {
        let dir = RunDir::at(&a.runs_dir, name.as_str());
        if dir.root.is_dir() {
            Log::open(&dir.log()).file_only(&format!("error: {e:#}"));
        }
    }
    result
}

fn run_logged(a: &TrainArgs) -> Result<()> {
    let stop = stop_flag()?;
    let s = setup(a)?;
    if a.inline {
        inline::run(s, &stop)
    } else {
        ipc::run(s, &stop)
    }
}
