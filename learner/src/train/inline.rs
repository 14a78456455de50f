//! `train --inline`: the simulator runs in this process, one environment step per learner
//! step.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::Result;

use airsep::training::InlineTrainer;

use super::reporter::{closing_counts, open_outputs};
use super::setup::{Setup, describe};

/// Trains inline until the budget is spent or `stop` is set, then checkpoints.
pub fn run(setup: Setup, stop: &AtomicBool) -> Result<()> {
    let Setup {
        run,
        dir,
        learner,
        budget,
        mut log,
        lock: _lock,
    } = setup;
    let cfg = learner.config().clone();
    let resume_steps = learner.env_steps();
    let (ckpts, mut rep) = open_outputs(&dir, &run, &learner, budget)?;
    let mut trainer = InlineTrainer::new(learner)?;
    log.line(&format!(
        "training {} inline: seed {}, {}, budget {}",
        run.as_str(),
        cfg.seed,
        cfg.sim.traffic_phrase(),
        describe(&budget)
    ));
    let mut last_ckpt = Instant::now();
    let mut steps = 0u64;
    while !budget.spent(steps, rep.secs()) && !stop.load(Ordering::Relaxed) {
        let out = trainer.step()?;
        steps += 1;
        if let Some(l) = out.learn {
            rep.loss = l.loss as f64;
            rep.mean_q = l.mean_q as f64;
        }
        let eps = trainer.epsilon();
        if let Some(m) = &out.episode {
            rep.episode(
                trainer.episodes() - 1,
                0,
                trainer.learn_steps(),
                trainer.env_steps(),
                m,
                eps,
            )?;
        }
        rep.tick(trainer.state(), eps, steps)?;
        if last_ckpt.elapsed().as_secs_f64() >= cfg.train.checkpoint_every_s {
            let seq = trainer.env_steps();
            ckpts.save(seq, trainer.checkpoint_state(rep.total_secs()))?;
            last_ckpt = Instant::now();
        }
    }
    rep.finish()?;
    let seq = trainer.env_steps();
    let path = ckpts.save(seq, trainer.checkpoint_state(rep.total_secs()))?;
    log.line(&format!(
        "{}, success(last 100) {:.1}%, checkpoint {}",
        closing_counts(stop, trainer.state(), resume_steps),
        rep.recent.pct(),
        path.display()
    ));
    Ok(())
}
