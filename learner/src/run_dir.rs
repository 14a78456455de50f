//! What the learner writes into its run directory: the metrics files and the log. The
//! directory's layout itself is [`airsep::run_dir::RunDir`].

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};

use airsep::metrics::EpisodeMetrics;
pub use airsep::run_dir::RunDir;

/// The columns of `metrics.csv`.
pub const EPISODE_HEADER: &str = "episode,actor,policy_version,env_steps,reward,simultaneous_conflicts,\
aircraft_conflicts,min_separation_nm,turns,distance_left_nm,extra_distance_nm,arrived,exited,\
unfinished,success,epsilon";

/// The columns of `learner.csv`.
pub const LEARNER_HEADER: &str = "time_s,env_steps,episodes,learn_steps,transitions,loss,mean_q,\
epsilon,transitions_per_s,learn_steps_per_s,policy_lag,replay_size,dropped";

/// One episode row.
#[derive(Debug, Clone)]
pub struct EpisodeRow<'a> {
    /// Episode number (run-wide, in finishing order).
    pub episode: u64,
    /// Actor id (0 inline).
    pub actor: u32,
    /// Weights version that flew it.
    pub policy_version: u64,
    /// Learner environment-step counter when it was recorded.
    pub env_steps: u64,
    /// Its metrics.
    pub m: &'a EpisodeMetrics,
    /// Exploration rate at its end.
    pub epsilon: f64,
}

/// One learner row.
#[derive(Debug, Clone, Default)]
pub struct LearnerRow {
    /// Training seconds so far.
    pub time_s: f64,
    /// Environment steps.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Learn steps.
    pub learn_steps: u64,
    /// Transitions inserted.
    pub transitions: u64,
    /// Last TD loss.
    pub loss: f64,
    /// Last mean Q of the taken actions.
    pub mean_q: f64,
    /// Exploration rate.
    pub epsilon: f64,
    /// Transitions inserted per second since the last row.
    pub transitions_per_s: f64,
    /// Learn steps per second since the last row.
    pub learn_steps_per_s: f64,
    /// Mean policy lag of the transitions since the last row (versions).
    pub policy_lag: f64,
    /// Replay buffer size.
    pub replay_size: usize,
    /// Transitions dropped on the way (IPC).
    pub dropped: u64,
}

/// Appends CSV rows, writing the header to a new file; rows are flushed as written so
/// a crash loses nothing already reported.
pub struct CsvLog {
    out: BufWriter<File>,
}

impl CsvLog {
    /// Opens `path` for appending; `keep` decides which existing rows survive (a resumed
    /// run drops the rows after its checkpoint, which it is about to produce again).
    pub fn open(path: &Path, header: &str, keep: impl Fn(&str) -> bool) -> Result<Self> {
        let existing = fs::read_to_string(path).unwrap_or_default();
        let mut lines = existing.lines();
        let kept: Vec<&str> = match lines.next() {
            Some(h) if h == header => lines.filter(|l| keep(l)).collect(),
            _ => Vec::new(),
        };
        let mut text = String::with_capacity(existing.len() + header.len() + 1);
        text.push_str(header);
        text.push('\n');
        for l in kept {
            text.push_str(l);
            text.push('\n');
        }
        airsep::checkpoint::write_atomic(path, text.as_bytes())?;
        let f = OpenOptions::new()
            .append(true)
            .open(path)
            .with_context(|| path.display().to_string())?;
        Ok(Self {
            out: BufWriter::new(f),
        })
    }

    /// Appends one row.
    pub fn row(&mut self, line: &str) -> Result<()> {
        self.out.write_all(line.as_bytes())?;
        self.out.write_all(b"\n")?;
        self.out.flush()?;
        Ok(())
    }
}

/// The CSV line of an episode.
pub fn episode_line(r: &EpisodeRow<'_>) -> String {
    let m = r.m;
    format!(
        "{},{},{},{},{:.4},{},{},{:.3},{},{:.3},{:.3},{},{},{},{},{:.4}",
        r.episode,
        r.actor,
        r.policy_version,
        r.env_steps,
        m.reward,
        m.simultaneous_conflicts,
        m.aircraft_conflicts,
        m.min_separation_nm,
        m.turns,
        m.distance_left_nm,
        m.extra_distance_nm,
        m.arrived,
        m.exited,
        m.unfinished,
        u8::from(m.success()),
        r.epsilon
    )
}

/// The CSV line of a learner row.
pub fn learner_line(r: &LearnerRow) -> String {
    format!(
        "{:.2},{},{},{},{},{:.6},{:.4},{:.4},{:.1},{:.1},{:.2},{},{}",
        r.time_s,
        r.env_steps,
        r.episodes,
        r.learn_steps,
        r.transitions,
        r.loss,
        r.mean_q,
        r.epsilon,
        r.transitions_per_s,
        r.learn_steps_per_s,
        r.policy_lag,
        r.replay_size,
        r.dropped
    )
}

/// Log lines to stderr and to the run's log file.
pub struct Log {
    file: Option<File>,
}

impl Log {
    /// Logs into `path` (appending) as well as stderr.
    pub fn open(path: &Path) -> Self {
        Self {
            file: OpenOptions::new().create(true).append(true).open(path).ok(),
        }
    }
    /// Writes a line.
    pub fn line(&mut self, msg: &str) {
        eprintln!("{msg}");
        self.file_only(msg);
    }
    /// Writes a line to the log file only (what stderr shows anyway, such as the
    /// final error).
    pub fn file_only(&mut self, msg: &str) {
        if let Some(f) = &mut self.file {
            let _ = writeln!(f, "{msg}");
        }
    }
}
