//! What training reports while it runs: episode and learner rows in the run's CSV files,
//! the progress display, and the rolling success rate. Shared by inline and actor mode.

use std::collections::VecDeque;
use std::time::Instant;

use anyhow::Result;
use serde::Deserialize;

use airsep::checkpoint::CheckpointDir;
use airsep::ipc::RunName;
use airsep::metrics::EpisodeMetrics;
use airsep::training::{Learner, TrainState};

use super::csv_log::{CsvLog, Resumed};
use super::setup::Budget;
use crate::progress::Progress;
use crate::rows::{EpisodeRow, LearnerRow};
use crate::run_dir::RunDir;
use crate::tensorboard::EventWriter;

/// Seconds between learner rows and progress updates.
const ROW_EVERY_S: f64 = 2.0;

/// Rolling success rate over the last 100 episodes.
#[derive(Default)]
pub struct Recent {
    window: VecDeque<bool>,
}

impl Recent {
    /// Records an episode's success.
    pub fn push(&mut self, ok: bool) {
        if self.window.len() == 100 {
            self.window.pop_front();
        }
        self.window.push_back(ok);
    }
    /// Percent successful of the window.
    pub fn pct(&self) -> f64 {
        if self.window.is_empty() {
            return 0.0;
        }
        100.0 * self.window.iter().filter(|&&b| b).count() as f64 / self.window.len() as f64
    }
}

/// The columns of a metrics.csv row that decide whether it survives a resume.
#[derive(Deserialize)]
struct EpisodeKey {
    episode: u64,
    env_steps: u64,
}

/// The column of a learner.csv row that decides whether it survives a resume.
#[derive(Deserialize)]
struct LearnerKey {
    env_steps: u64,
}

/// Tells on stderr what a resume dropped of a run's CSV file: nothing goes silently.
fn say(path: &std::path::Path, r: &Resumed) {
    for d in &r.dropped {
        eprintln!("warning: {}: dropped {d}", path.display());
    }
    if !r.dropped.is_empty() || r.superseded > 0 {
        eprintln!(
            "{}: kept {} rows, dropped {} damaged, {} after the resumed checkpoint (produced again)",
            path.display(),
            r.kept,
            r.dropped.len(),
            r.superseded
        );
    }
}

/// The checkpoint directory and the reporter of one training invocation, opened at the
/// learner's state: what the inline and the actor-fed loops both start with.
pub fn open_outputs(
    dir: &RunDir,
    run: &RunName,
    learner: &Learner,
    budget: Budget,
) -> Result<(CheckpointDir, Reporter)> {
    let ckpts = dir.checkpoints(learner.config().train.keep_checkpoints);
    let label = format!("train {}", run.as_str());
    let reporter = Reporter::open(dir, learner.state(), budget, &label)?;
    Ok((ckpts, reporter))
}

/// The head of an invocation's last log line: how it ended (`stop` set or the budget
/// spent) and the run's counters, `N env steps (M this run), ...`.
pub fn closing_counts(
    stop: &std::sync::atomic::AtomicBool,
    state: &TrainState,
    resume_steps: u64,
) -> String {
    let ending = if stop.load(std::sync::atomic::Ordering::Relaxed) {
        "stopped"
    } else {
        "budget spent"
    };
    format!(
        "{ending}: {} env steps ({} this run), {} episodes, {} learn steps",
        state.env_steps,
        state.env_steps - resume_steps,
        state.episodes,
        state.learn_steps()
    )
}

/// Training's reporting state.
pub struct Reporter {
    episodes_csv: CsvLog<EpisodeRow>,
    learner_csv: CsvLog<LearnerRow>,
    tb: EventWriter,
    prog: Progress,
    /// Rolling success rate.
    pub recent: Recent,
    budget: Budget,
    start: Instant,
    elapsed0: f64,
    last_row: Instant,
    row_base: (u64, u64),
    /// Last learn step's loss.
    pub loss: f64,
    /// Last learn step's mean Q.
    pub mean_q: f64,
    lag_sum: f64,
    lag_n: u64,
    /// Transitions dropped on the way so far (IPC).
    pub dropped: u64,
}

impl Reporter {
    /// Opens the run's files; rows after the resumed state are dropped (they will be
    /// produced again).
    pub fn open(dir: &RunDir, st: &TrainState, budget: Budget, label: &str) -> Result<Self> {
        let (steps, episodes) = (st.env_steps, st.episodes);
        let (episodes_csv, resumed) = CsvLog::open(&dir.metrics(), |k: &EpisodeKey| {
            k.env_steps <= steps && k.episode < episodes
        })?;
        say(&dir.metrics(), &resumed);
        let (learner_csv, resumed) = CsvLog::open(&dir.learner_metrics(), |k: &LearnerKey| {
            k.env_steps <= steps
        })?;
        say(&dir.learner_metrics(), &resumed);
        Ok(Self {
            episodes_csv,
            learner_csv,
            tb: EventWriter::create(&dir.root)?,
            // The bar counts env steps under a step budget, seconds under a time budget.
            prog: Progress::new(
                &format!(
                    "{label} ({})",
                    if budget.env_steps > 0 {
                        "env steps"
                    } else {
                        "s"
                    }
                ),
                budget.total(),
            ),
            recent: Recent::default(),
            budget,
            start: Instant::now(),
            elapsed0: st.elapsed_s,
            last_row: Instant::now(),
            row_base: (st.learn_steps(), st.transitions),
            loss: 0.0,
            mean_q: 0.0,
            lag_sum: 0.0,
            lag_n: 0,
            dropped: 0,
        })
    }

    /// Seconds of training in this invocation.
    pub fn secs(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Training seconds of the run, earlier invocations included.
    pub fn total_secs(&self) -> f64 {
        self.elapsed0 + self.secs()
    }

    /// Records the policy lag of `n` transitions.
    pub fn lag(&mut self, lag_versions: f64, n: u64) {
        self.lag_sum += lag_versions * n as f64;
        self.lag_n += n;
    }

    /// Writes an episode row.
    pub fn episode(
        &mut self,
        episode: u64,
        actor: u32,
        version: u64,
        env_steps: u64,
        m: &EpisodeMetrics,
        eps: f64,
    ) -> Result<()> {
        self.recent.push(m.success());
        let row = EpisodeRow {
            episode,
            actor,
            policy_version: version,
            env_steps,
            metrics: *m,
            epsilon: eps,
        };
        self.episodes_csv.row(&row)?;
        self.tb.row(&row)
    }

    /// Every couple of seconds: a learner row and a progress update.
    pub fn tick(&mut self, st: &TrainState, eps: f64, steps_this_run: u64) -> Result<()> {
        let dt = self.last_row.elapsed().as_secs_f64();
        if dt < ROW_EVERY_S {
            return Ok(());
        }
        let ls = st.learn_steps();
        let row = LearnerRow {
            time_s: self.total_secs(),
            env_steps: st.env_steps,
            episodes: st.episodes,
            learn_steps: ls,
            transitions: st.transitions,
            loss: self.loss,
            mean_q: self.mean_q,
            epsilon: eps,
            transitions_per_s: (st.transitions - self.row_base.1) as f64 / dt,
            learn_steps_per_s: (ls - self.row_base.0) as f64 / dt,
            policy_lag: if self.lag_n > 0 {
                self.lag_sum / self.lag_n as f64
            } else {
                0.0
            },
            replay_size: st.replay.len(),
            dropped: self.dropped,
        };
        self.learner_csv.row(&row)?;
        self.tb.row(&row)?;
        self.tb.flush()?;
        let lps = (ls - self.row_base.0) as f64 / dt;
        self.row_base = (ls, st.transitions);
        self.lag_sum = 0.0;
        self.lag_n = 0;
        self.last_row = Instant::now();
        let pos = if self.budget.env_steps > 0 {
            steps_this_run
        } else {
            self.secs() as u64
        };
        let (ep, loss, pct) = (st.episodes, self.loss, self.recent.pct());
        self.prog.set(pos, || {
            format!(
                "ep {ep} learn {ls} ({lps:.0}/s) eps {eps:.3} success(100) {pct:.0}% loss {loss:.4}"
            )
        });
        Ok(())
    }

    /// Removes the progress bar and flushes the event file.
    pub fn finish(&mut self) -> Result<()> {
        self.prog.finish();
        self.tb.flush()
    }
}
