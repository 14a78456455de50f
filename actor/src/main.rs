//! `airsep-actor`: flies K simulators with the newest published policy (epsilon-greedy)
//! and streams every flight's transitions to the learner through iceoryx2.
//!
//! Life: read the run's config.toml, connect, handshake (a mismatched build is refused),
//! take the newest weights, then fly; new weights are picked up between steps without
//! waiting. Exits 0 on the learner's stop signal, and on its own (exit 3) when the learner
//! has been gone for `train.learner_timeout_s`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use airsep::dqn::{Batch, td_errors};
use airsep::ipc::{ActorEndpoint, EpisodeReport, IpcError, IpcLimits, RunName, TransitionRecord};
use airsep::nn::{Mlp, MlpWorkspace};
use airsep::policy::dqn::DqnPolicy;
use airsep::rollout::{Returns, Rollout};
use airsep::run_config::RunConfig;

/// How an actor explores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum EpsilonMode {
    /// SPEC 9's decaying schedule on the run's environment steps (this actor's steps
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

/// Counts this actor's starts, so a restarted actor flies new scenarios.
fn next_incarnation(dir: &Path, id: u32) -> Result<u64> {
    std::fs::create_dir_all(dir)?;
    let f = dir.join(format!("actor-{id}.starts"));
    let n = std::fs::read_to_string(&f)
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok())
        .unwrap_or(0);
    airsep::checkpoint::write_atomic(&f, format!("{}\n", n + 1).as_bytes())?;
    Ok(n)
}

fn run(a: &Args) -> Result<ExitCode> {
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    ctrlc::set_handler(move || s2.store(true, Ordering::SeqCst))
        .context("installing the signal handler")?;
    let run = RunName::new(&a.run).with_context(|| format!("--run `{}`", a.run))?;
    if !(a.connect_timeout_s.is_finite() && a.connect_timeout_s > 0.0) {
        bail!("--connect-timeout-s: expected a number of seconds > 0");
    }
    if a.num_actors == 0 {
        bail!("--num-actors: expected at least 1");
    }
    let timeout = Duration::from_secs_f64(a.connect_timeout_s);
    let root = a.runs_dir.join(run.as_str());
    let cfg = wait_for_config(&root.join("config.toml"), &a.set, timeout, &stop)?;
    let envs = a.envs.unwrap_or(cfg.train.envs_per_actor);
    if envs == 0 || envs > 1024 {
        bail!("--envs: expected between 1 and 1024, got {envs}");
    }
    // Must match the learner's (learner/src/train_ipc.rs): an actor may not exceed them.
    let limits = IpcLimits {
        send_timeout: Duration::from_millis(200),
        ..IpcLimits::default()
    };
    airsep::ipc::quiet_iceoryx2_logs();
    let mut ep =
        ActorEndpoint::connect(&run, a.id, limits).context("connecting to the run's services")?;
    let hello = cfg.hello(a.id)?;
    // Short tries so that a stop (Ctrl-C, SIGTERM) during start-up is honoured at once.
    let t_hello = Instant::now();
    let answer = loop {
        match ep.handshake(&hello, Duration::from_millis(500)) {
            Ok(a) => break a,
            Err(IpcError::Timeout { .. }) if t_hello.elapsed() < timeout => {
                if stop.load(Ordering::Relaxed) {
                    return Ok(ExitCode::SUCCESS);
                }
            }
            Err(e) => return Err(e).context("handshake with the learner"),
        }
    };
    eprintln!(
        "actor {}: accepted by the learner (weights v{})",
        a.id, answer.weights_version
    );

    // The learner publishes its first weights right after accepting; wait for them.
    let layers = cfg.layer_sizes();
    let mut params = Vec::new();
    let start = Instant::now();
    let mut version = loop {
        if let Some(v) = ep.latest_weights(&mut params)? {
            break v;
        }
        if start.elapsed() > timeout || stop.load(Ordering::Relaxed) {
            bail!("no weights from the learner within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let net = Mlp::from_params(&layers, params.clone())
        .context("the learner's weights do not fit the network")?;
    let mut policy = DqnPolicy::new(net, cfg.obs_layout().dim())?;
    if cfg.train.exit_shield {
        policy = policy.with_exit_shield();
    }

    let incarnation = next_incarnation(&root.join("actors"), a.id)?;
    let mut rollouts = (0..envs)
        .map(|k| {
            Rollout::new(
                cfg.sim.clone(),
                Returns::of(&cfg.dqn),
                cfg.seed,
                a.id * 1024 + k as u32,
                incarnation << 40,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut rng =
        ChaCha8Rng::seed_from_u64(cfg.seed ^ (u64::from(a.id) << 32) ^ incarnation.rotate_left(17));
    let schedule = cfg.dqn.epsilon();
    let apex_eps = if a.num_actors > 1 {
        0.4f64.powf(1.0 + 7.0 * f64::from(a.id) / f64::from(a.num_actors - 1))
    } else {
        0.4
    };
    // Records are written once, straight into a loaned shared-memory slice; the few of
    // a step that overflow a full slice wait in `spill` for the next one.
    let mut batch = ep.begin_batch()?;
    let mut spill: Vec<TransitionRecord> = Vec::new();
    // One step's transitions, and (prioritised replay) their initial priorities: the
    // |TD error| under this actor's copy of the policy, as in Ape-X.
    let (obs_dim, gamma, prioritized) = (
        cfg.obs_layout().dim(),
        cfg.dqn.gamma as f32,
        cfg.dqn.prioritized,
    );
    let mut step = Batch::default();
    let (mut td, mut td_buf, mut td_ws) = (Vec::new(), Vec::new(), MlpWorkspace::new());
    let mut env_steps = 0u64;
    let mut episodes = 0u64;
    let mut last_check = Instant::now();
    let mut last_alive = Instant::now();
    let gone_after = Duration::from_secs_f64(cfg.train.learner_timeout_s);
    let t0 = Instant::now();
    let mut ipc_time = Duration::ZERO;
    loop {
        let eps = match a.epsilon {
            EpsilonMode::Spec => schedule.value(env_steps * u64::from(a.num_actors)),
            EpsilonMode::Apex => apex_eps,
        };
        for r in rollouts.iter_mut() {
            step.clear(obs_dim);
            let mut bad = None;
            let ended = r.step(
                |env, acts| policy.act_explore(env, eps, &mut rng, acts),
                |t| {
                    if let Err(e) = step.push(&t.transition) {
                        bad = Some(e);
                    }
                },
            )?;
            if let Some(e) = bad {
                return Err(e.into());
            }
            if prioritized {
                td_errors(
                    policy.net(),
                    None,
                    gamma,
                    &step,
                    &mut td_ws,
                    &mut td_buf,
                    &mut td,
                )?;
            }
            for k in 0..step.len() {
                // 0 tells the learner "not estimated", so an exact zero is sent as the
                // smallest positive float instead.
                let p = match td.get(k) {
                    Some(&e) if prioritized => e.max(f32::MIN_POSITIVE),
                    _ => 0.0,
                };
                let t = step.get(k).expect("k < len");
                let rec = TransitionRecord::from_transition(&t, p, version as u32);
                if !batch.push(rec) {
                    spill.push(rec);
                }
            }
            env_steps += 1;
            if let Some(m) = ended {
                let t = Instant::now();
                ep.send_episode(&EpisodeReport {
                    episode: episodes,
                    env_steps,
                    policy_version: version,
                    actor_id: a.id,
                    epsilon: eps as f32,
                    metrics: m,
                })?;
                ipc_time += t.elapsed();
                episodes += 1;
            }
        }
        if batch.is_full() {
            let t = Instant::now();
            // More than one slice can be pending when a step has more flights than a
            // slice has records.
            while batch.is_full() {
                let full = std::mem::replace(&mut batch, ep.begin_batch()?);
                ep.send_batch(version, full)?;
                let n = spill.len().min(limits.max_slice_len);
                for rec in spill.drain(..n) {
                    batch.push(rec);
                }
            }
            if let Some(v) = ep.latest_weights(&mut params)? {
                policy
                    .set_params(&params)
                    .context("new weights do not fit the network")?;
                version = v;
            }
            ipc_time += t.elapsed();
        }
        if last_check.elapsed() >= Duration::from_millis(100) {
            last_check = Instant::now();
            if stop.load(Ordering::Relaxed) || ep.stop_requested()? {
                let s = ep.stats();
                eprintln!(
                    "actor {}: stopping: {env_steps} env steps, {episodes} episodes, {} transitions sent, {} dropped, {:.1}% of time in IPC",
                    a.id,
                    s.sent_transitions,
                    s.dropped_transitions,
                    100.0 * ipc_time.as_secs_f64() / t0.elapsed().as_secs_f64()
                );
                return Ok(ExitCode::SUCCESS);
            }
            if ep.learner_alive()? {
                last_alive = Instant::now();
            } else if last_alive.elapsed() > gone_after {
                eprintln!(
                    "actor {}: the learner has been gone for {gone_after:?}; exiting",
                    a.id
                );
                return Ok(ExitCode::from(EXIT_LEARNER_GONE));
            }
        }
    }
}
