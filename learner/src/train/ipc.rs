//! The learner process fed by actors over iceoryx2: handshakes, transitions into replay
//! at the configured replay ratio, weights back every `train.publish_every` learn steps,
//! episode reports into metrics.csv, dead actors reaped, checkpoints, stop.
//!
//! The replay ratio is held by reading transitions only while no learn step is owed:
//! actors that run ahead find the learner's queue full, wait (up to the send timeout)
//! and, if it stays full, drop and count the slice, as Reverb's rate limiter blocks
//! inserts when samples per insert fall behind.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use airsep::ipc::{IpcLimits, LearnerEndpoint};

use super::reporter::{closing_counts, open_outputs};
use super::setup::{Setup, describe};

/// Transition slices read per pass between learn steps (at most two per actor).
const SLICES_PER_READ: usize = 16;

/// Trains from actors until the budget is spent or a stop is asked for.
pub fn run(setup: Setup, stop: &AtomicBool) -> Result<()> {
    let Setup {
        run,
        dir,
        mut learner,
        budget,
        mut log,
        lock: _lock,
    } = setup;
    let cfg = learner.config().clone();
    let obs_dim = cfg.obs_layout().dim();
    let own = cfg.hello(0)?;
    airsep::ipc::quiet_iceoryx2_logs();
    let mut ep = LearnerEndpoint::create(&run, IpcLimits::for_run())
        .context("opening the run's iceoryx2 services")?;
    let (ckpts, mut rep) = open_outputs(&dir, &run, &learner, budget)?;
    let resume_steps = learner.env_steps();
    let mut version = learner.weights_version() + 1;
    ep.publish_weights(version, learner.publish(version)?.params_slice())?;
    log.line(&format!(
        "training {} with actors: seed {}, {}, budget {}; waiting for actors (airsep-actor --run {} --id K)",
        run.as_str(),
        cfg.seed,
        cfg.sim.traffic_phrase(),
        describe(&budget),
        run.as_str()
    ));
    // Each actor process reports its own cumulative steps; they are credited per
    // (actor id, incarnation), as the increase over the total already credited, so no
    // sequence of reports (two processes of one id, a restart) counts a step twice.
    let mut credited: HashMap<(u32, u64), u64> = HashMap::new();
    // Incarnations this learner accepted: their every step is this learner's to count.
    let mut joined: HashSet<(u32, u64)> = HashSet::new();
    let mut steps_this_run = 0u64;
    let mut rejected = 0u64;
    // Transitions whose initial replay priority an actor computed (Ape-X).
    let mut actor_prioritized = 0u64;
    let (mut last_hello, mut last_beat, mut last_reap, mut last_ckpt) = (
        Instant::now() - Duration::from_secs(1),
        Instant::now(),
        Instant::now(),
        Instant::now(),
    );
    while !budget.spent(steps_this_run, rep.secs()) && !stop.load(Ordering::Relaxed) {
        if last_hello.elapsed() >= Duration::from_millis(50) {
            last_hello = Instant::now();
            for o in ep.answer_hellos(&own)? {
                if o.accepted {
                    joined.insert((o.hello.actor_id, o.hello.incarnation));
                    log.line(&format!(
                        "actor {} joined (pid {}, incarnation {:016x})",
                        o.hello.actor_id, o.hello.pid, o.hello.incarnation
                    ));
                } else {
                    log.line(&format!("refused actor {}: {}", o.hello.actor_id, o.reason));
                }
            }
        }
        let mut worked = false;
        if learner.learn_due() {
            let learned = learner.learn_once()?;
            rep.loss = learned.loss as f64;
            rep.mean_q = learned.mean_q as f64;
            worked = true;
            if learner.learn_steps() % cfg.train.publish_every == 0 {
                version += 1;
                ep.publish_weights(version, learner.publish(version)?.params_slice())?;
            }
        } else {
            let mut lag = (0.0f64, 0u64);
            let n = ep.recv_transitions(SLICES_PER_READ, |h, recs| {
                lag.0 += version.saturating_sub(h.policy_version) as f64 * recs.len() as f64;
                lag.1 += recs.len() as u64;
                for r in recs {
                    // A bad record (non-finite values) is refused by replay; count it
                    // rather than let one actor stop the run.
                    // A priority of 0 means the actor did not estimate one.
                    let td = (r.priority > 0.0).then_some(r.priority);
                    actor_prioritized += u64::from(td.is_some());
                    if learner.insert(&r.transition(obs_dim), td).is_err() {
                        rejected += 1;
                    }
                }
            })?;
            if lag.1 > 0 {
                rep.lag(lag.0 / lag.1 as f64, lag.1);
            }
            worked |= n > 0;
        }
        let eps = learner.epsilon();
        let mut reports = Vec::new();
        ep.recv_episodes(|r| reports.push(*r))?;
        for r in reports {
            // An incarnation this learner did not accept outlived a learner restart:
            // its steps before this learner are already in the checkpoint, so its first
            // report counts one episode's worth.
            let key = (r.actor_id, r.incarnation);
            let delta = match credited.get(&key) {
                Some(&prev) => r.env_steps.saturating_sub(prev),
                None if joined.contains(&key) || r.episode == 0 => r.env_steps,
                None => r.env_steps / (r.episode + 1),
            };
            let total = credited.entry(key).or_insert(0);
            *total = (*total).max(r.env_steps);
            steps_this_run += delta;
            learner.episode_finished(delta);
            rep.episode(
                learner.episodes() - 1,
                r.actor_id,
                r.policy_version,
                learner.env_steps(),
                &r.metrics,
                f64::from(r.epsilon),
            )?;
        }
        if last_beat.elapsed() >= Duration::from_millis(100) {
            last_beat = Instant::now();
            ep.heartbeat()?;
            let received = ep.stats();
            rep.dropped =
                received.missed_batches * IpcLimits::for_run().max_slice_len as u64 + rejected;
            rep.tick(learner.state(), eps, steps_this_run)?;
        }
        if last_reap.elapsed() >= Duration::from_secs(1) {
            last_reap = Instant::now();
            for id in ep.reap_dead_actors()? {
                log.line(&format!("actor {id} died; its shared memory was reclaimed"));
            }
        }
        if last_ckpt.elapsed().as_secs_f64() >= cfg.train.checkpoint_every_s {
            let seq = learner.env_steps();
            ckpts.save(seq, learner.checkpoint_state(rep.total_secs()))?;
            last_ckpt = Instant::now();
        }
        if !worked {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    ep.send_stop()?;
    rep.finish()?;
    let seq = learner.env_steps();
    let path = ckpts.save(seq, learner.checkpoint_state(rep.total_secs()))?;
    let received = ep.stats();
    log.line(&format!(
        "{}, {} transitions received ({} with actor priorities), {} slices missed, success(last 100) {:.1}%, checkpoint {}",
        closing_counts(stop, learner.state(), resume_steps),
        received.transitions,
        actor_prioritized,
        received.missed_batches,
        rep.recent.pct(),
        path.display()
    ));
    // Let the stop reach every actor before the services go away with this process.
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        ep.heartbeat()?;
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}
