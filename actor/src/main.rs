//! `airsep-actor`: flies K simulators with the newest published policy (epsilon-greedy)
//! and streams every flight's transitions to the learner through iceoryx2.
//!
//! Life: read the run's config.toml, connect, handshake (a mismatched build is refused),
//! take the newest weights, then fly; new weights are picked up between steps without
//! waiting. Exits 0 on the learner's stop signal, and on its own (exit 3) when the learner
//! has been gone for `train.learner_timeout_s`. The flying itself is the library's
//! `acting::Actor`, the same as inline training's; this binary is its glue: arguments,
//! connection, signals, and the sink that writes into shared memory.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use airsep::acting::{Actor, Behaviour, EpisodeEnd, PolicyNet, TransitionSink};
use airsep::dqn::Transition;
use airsep::ipc::{
    ActorEndpoint, EpisodeReport, IpcError, IpcLimits, RunName, TransitionBatch, TransitionRecord,
};
use airsep::nn::Mlp;
use airsep::run_config::RunConfig;
use airsep::run_dir::RunDir;

/// How an actor explores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum EpsilonMode {
    /// docs/model.md#learning's decaying schedule on the run's env steps (this actor's steps
    /// times --num-actors).
    Spec,
    /// Ape-X: a fixed epsilon per actor, 0.4^(1 + 7 i / (N - 1)).
    Apex,
}

/// Flies simulators for a training run and streams transitions to its learner.
#[derive(Parser, Debug)]
#[command(name = "airsep-actor", version, about)]
struct Args {
    /// Run name (as given to `airsep-learner train --run`).
    #[arg(long)]
    run: String,
    /// This actor's id, unique within the run (0, 1, ...).
    #[arg(long)]
    id: u32,
    /// Where runs live.
    #[arg(long, default_value = "runs", value_name = "DIR")]
    runs_dir: PathBuf,
    /// Simulators in this process (default: train.envs_per_actor of the run).
    #[arg(long)]
    envs: Option<usize>,
    /// Exploration schedule.
    #[arg(long, value_enum, default_value = "spec")]
    epsilon: EpsilonMode,
    /// Actors in the run (scales the spec schedule; spreads Ape-X epsilons).
    #[arg(long, default_value_t = 1)]
    num_actors: u32,
    /// Override a value of the run's configuration (KEY=VALUE, repeatable); a change the
    /// learner does not share (network shape, layout) gets this actor refused.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Seconds to wait for the run's config.toml and the learner's answer.
    #[arg(long, default_value_t = 120.0)]
    connect_timeout_s: f64,
}

/// The learner went away: a distinct exit code so a supervisor can tell.
const EXIT_LEARNER_GONE: u8 = 3;

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("actor {}: error: {e:#}", args.id);
            ExitCode::FAILURE
        }
    }
}

fn wait_for_config(
    path: &Path,
    sets: &[String],
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<RunConfig> {
    let start = Instant::now();
    loop {
        if path.exists() {
            return RunConfig::load(Some(path), sets)
                .with_context(|| format!("reading {}", path.display()));
        }
        if stop.load(Ordering::Relaxed) {
            bail!("stopped before {} appeared", path.display());
        }
        if start.elapsed() > timeout {
            bail!(
                "{} did not appear within {:?}: is the learner of this run started?",
                path.display(),
                timeout
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// What this actor's `--set` changed in the run's `[sim]`, `[dqn]` or seed, named field by
/// field (the handshake compares only a digest of them).
fn local_differences(path: &Path, cfg: &RunConfig) -> String {
    match RunConfig::load(Some(path), &[]) {
        Ok(run_cfg) => {
            let d = run_cfg.shared_differences(cfg);
            if d.is_empty() {
                "this actor's configuration equals the run's config.toml".into()
            } else {
                format!(
                    "this actor's --set differs from {} (run's value vs this actor's): {}",
                    path.display(),
                    airsep::run_config::describe_differences(&d)
                )
            }
        }
        Err(e) => format!("cannot compare with the run's configuration: {e}"),
    }
}

/// Counts this actor's starts, so a restarted actor flies new scenarios.
fn next_incarnation(dir: &RunDir, id: u32) -> Result<u64> {
    std::fs::create_dir_all(dir.actors_dir())?;
    let f = dir.actor_starts(id);
    let n = std::fs::read_to_string(&f)
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok())
        .unwrap_or(0);
    airsep::atomic_file::write_atomic(&f, format!("{}\n", n + 1).as_bytes())
        .with_context(|| format!("writing {}", f.display()))?;
    Ok(n)
}

/// The actor's output: records written straight into a loaned shared-memory slice (the
/// few of a step that overflow a full slice wait in `spill` for the next one), episode
/// reports sent as they come.
struct Outbox {
    endpoint: ActorEndpoint,
    batch: TransitionBatch,
    spill: Vec<TransitionRecord>,
    max_slice_len: usize,
    actor_id: u32,
    /// Weights version the records are tagged with.
    version: u64,
    /// Exploration rate of the step being flown, for the reports.
    epsilon: f64,
    episodes: u64,
    ipc_time: Duration,
}

impl TransitionSink for Outbox {
    type Error = anyhow::Error;

    fn transition(&mut self, transition: &Transition<'_>, priority: Option<f32>) -> Result<()> {
        // 0 tells the learner "not estimated", so an exact zero is sent as the smallest
        // positive float instead.
        let priority = priority.map_or(0.0, |p| p.max(f32::MIN_POSITIVE));
        let record = TransitionRecord::from_transition(transition, priority, self.version as u32);
        if !self.batch.push(record) {
            self.spill.push(record);
        }
        Ok(())
    }

    fn episode_end(&mut self, end: &EpisodeEnd<'_>) -> Result<()> {
        let started = Instant::now();
        let message = EpisodeReport {
            episode: self.episodes,
            env_steps: end.env_steps,
            policy_version: self.version,
            // Stamped by ActorEndpoint::send_episode.
            incarnation: 0,
            actor_id: self.actor_id,
            epsilon: self.epsilon as f32,
            metrics: *end.metrics,
        };
        self.endpoint.send_episode(&message)?;
        self.ipc_time += started.elapsed();
        self.episodes += 1;
        Ok(())
    }
}

impl Outbox {
    /// Sends every full slice; true when one was sent. More than one slice can be
    /// pending when a step has more flights than a slice has records.
    fn flush_full(&mut self) -> Result<bool> {
        let started = Instant::now();
        let mut sent = false;
        while self.batch.is_full() {
            let full = std::mem::replace(&mut self.batch, self.endpoint.begin_batch()?);
            self.endpoint.send_batch(self.version, full)?;
            let n = self.spill.len().min(self.max_slice_len);
            for record in self.spill.drain(..n) {
                self.batch.push(record);
            }
            sent = true;
        }
        self.ipc_time += started.elapsed();
        Ok(sent)
    }
}

fn run(args: &Args) -> Result<ExitCode> {
    let stop = Arc::new(AtomicBool::new(false));
    let stop_flag = stop.clone();
    ctrlc::set_handler(move || stop_flag.store(true, Ordering::SeqCst))
        .context("installing the signal handler")?;
    let run = RunName::new(&args.run).with_context(|| format!("--run `{}`", args.run))?;
    if !(args.connect_timeout_s.is_finite() && args.connect_timeout_s > 0.0) {
        bail!("--connect-timeout-s: expected a number of seconds > 0");
    }
    if args.num_actors == 0 {
        bail!("--num-actors: expected at least 1");
    }
    let timeout = Duration::from_secs_f64(args.connect_timeout_s);
    let dir = RunDir::at(&args.runs_dir, run.as_str());
    let cfg = wait_for_config(&dir.config(), &args.set, timeout, &stop)?;
    let envs = args.envs.unwrap_or(cfg.train.envs_per_actor);
    if envs == 0 || envs > 1024 {
        bail!("--envs: expected between 1 and 1024, got {envs}");
    }
    let limits = IpcLimits::for_run();
    airsep::ipc::quiet_iceoryx2_logs();
    let mut endpoint = ActorEndpoint::connect(&run, args.id, limits)
        .context("connecting to the run's services")?;
    let hello = cfg.hello(args.id)?;
    // Short tries so that a stop (Ctrl-C, SIGTERM) during start-up is honoured at once.
    let hello_sent = Instant::now();
    let answer = loop {
        match endpoint.handshake(&hello, Duration::from_millis(500)) {
            Ok(answer) => break answer,
            Err(IpcError::Timeout { .. }) if hello_sent.elapsed() < timeout => {
                if stop.load(Ordering::Relaxed) {
                    return Ok(ExitCode::SUCCESS);
                }
            }
            Err(e) => {
                return Err(e)
                    .context(local_differences(&dir.config(), &cfg))
                    .context("handshake with the learner");
            }
        }
    };
    eprintln!(
        "actor {}: accepted by the learner (weights v{})",
        args.id, answer.weights_version
    );

    // The learner publishes its first weights right after accepting; wait for them.
    let mut params = Vec::new();
    let waiting_since = Instant::now();
    let version = loop {
        if let Some(version) = endpoint.latest_weights(&mut params)? {
            break version;
        }
        if waiting_since.elapsed() > timeout || stop.load(Ordering::Relaxed) {
            bail!("no weights from the learner within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let net = Mlp::from_params(&cfg.layer_sizes(), params.clone())
        .context("the learner's weights do not fit the network")?;
    let mut net = PolicyNet::new(net, cfg.obs_layout().dim(), cfg.dqn.gamma as f32)?;

    let incarnation = next_incarnation(&dir, args.id)?;
    let mut actor = Actor::for_run(&cfg, args.id, envs, incarnation << 40)?;
    // The curriculum's clock: this actor's steps times the actor count, the same run
    // env-step estimate as the epsilon schedule's.
    actor.set_step_scale(u64::from(args.num_actors));
    let mut rng = ChaCha8Rng::seed_from_u64(
        cfg.seed ^ (u64::from(args.id) << 32) ^ incarnation.rotate_left(17),
    );
    let schedule = cfg.dqn.epsilon();
    let apex_epsilon = if args.num_actors > 1 {
        0.4f64.powf(1.0 + 7.0 * f64::from(args.id) / f64::from(args.num_actors - 1))
    } else {
        0.4
    };
    let mut outbox = Outbox {
        batch: endpoint.begin_batch()?,
        endpoint,
        spill: Vec::new(),
        max_slice_len: limits.max_slice_len,
        actor_id: args.id,
        version,
        epsilon: 0.0,
        episodes: 0,
        ipc_time: Duration::ZERO,
    };
    let mut last_check = Instant::now();
    let mut last_alive = Instant::now();
    let gone_after = Duration::from_secs_f64(cfg.train.learner_timeout_s);
    let started = Instant::now();
    loop {
        outbox.epsilon = match args.epsilon {
            EpsilonMode::Spec => schedule.value(actor.env_steps() * u64::from(args.num_actors)),
            EpsilonMode::Apex => apex_epsilon,
        };
        let behaviour = Behaviour::Explore {
            epsilon: outbox.epsilon,
        };
        actor.step(&mut net, behaviour, &mut rng, &mut outbox)?;
        if outbox.flush_full()? {
            let polled = Instant::now();
            if let Some(version) = outbox.endpoint.latest_weights(&mut params)? {
                net.set_params(&params)
                    .context("new weights do not fit the network")?;
                outbox.version = version;
            }
            outbox.ipc_time += polled.elapsed();
        }
        if last_check.elapsed() >= Duration::from_millis(100) {
            last_check = Instant::now();
            if stop.load(Ordering::Relaxed) || outbox.endpoint.stop_requested()? {
                let stats = outbox.endpoint.stats();
                eprintln!(
                    "actor {}: stopping: {} env steps, {} episodes, {} transitions sent, {} dropped, {:.1}% of time in IPC",
                    args.id,
                    actor.env_steps(),
                    outbox.episodes,
                    stats.sent_transitions,
                    stats.dropped_transitions,
                    100.0 * outbox.ipc_time.as_secs_f64() / started.elapsed().as_secs_f64()
                );
                return Ok(ExitCode::SUCCESS);
            }
            if outbox.endpoint.learner_alive()? {
                last_alive = Instant::now();
            } else if last_alive.elapsed() > gone_after {
                eprintln!(
                    "actor {}: the learner has been gone for {gone_after:?}; exiting",
                    args.id
                );
                return Ok(ExitCode::from(EXIT_LEARNER_GONE));
            }
        }
    }
}
