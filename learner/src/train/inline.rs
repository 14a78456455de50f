//! `train --inline`: the simulator runs in this process, one environment step per learner
//! step.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::Result;

use airsep::training::InlineTrainer;

use super::reporter::Reporter;
use super::setup::{Setup, describe};

/// Trains inline until the budget is spent or `stop` is set, then checkpoints.
pub fn run(s: Setup, stop: &AtomicBool) -> Result<()> {
    let Setup {
        run,
        dir,
        learner,
        budget,
        mut log,
        lock: _lock,
    } = s;
    let cfg = learner.config().clone();
    let resume_steps = learner.env_steps();
    let ckpts = dir.checkpoints(cfg.train.keep_checkpoints);
    let mut rep = Reporter::open(
        &dir,
        learner.state(),
        budget,
        &format!("train {}", run.as_str()),
    )?;
    let mut t = InlineTrainer::new(learner)?;
    log.line(&format!(
        "training {} inline: seed {}, {} flights, budget {}",
        run.as_str(),
        cfg.seed,
        cfg.sim.flights,
        describe(&budget)
    ));
    let mut last_ckpt = Instant::now();
    let mut steps = 0u64;
    while !budget.spent(steps, rep.secs()) && !stop.load(Ordering::Relaxed) {
        let out = t.step()?;
        steps += 1;
        if let Some(l) = out.learn {
            rep.loss = l.loss as f64;
            rep.mean_q = l.mean_q as f64;
        }
        let eps = t.learner.epsilon();
        let st = t.state();
        if let Some(m) = &out.episode {
            rep.episode(
                st.episodes - 1,
                0,
                st.agent.learn_steps(),
                st.env_steps,
                m,
                eps,
            )?;
        }
        rep.tick(st, eps, steps)?;
        if last_ckpt.elapsed().as_secs_f64() >= cfg.train.checkpoint_every_s {
            let seq = t.state().env_steps;
            ckpts.save(seq, t.checkpoint_state(rep.total_secs()))?;
            last_ckpt = Instant::now();
        }
    }
    rep.finish()?;
    let seq = t.state().env_steps;
    let path = ckpts.save(seq, t.checkpoint_state(rep.total_secs()))?;
    let st = t.state();
    log.line(&format!(
        "{}: {} env steps ({} this run), {} episodes, {} learn steps, success(last 100) {:.1}%, checkpoint {}",
        if stop.load(Ordering::Relaxed) { "stopped" } else { "budget spent" },
        st.env_steps,
        st.env_steps - resume_steps,
        st.episodes,
        st.agent.learn_steps(),
        rep.recent.pct(),
        path.display()
    ));
    Ok(())
}
