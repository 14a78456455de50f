//! Progress display: a bar on a terminal, plain periodic log lines otherwise.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Reports progress through a known amount of work.
pub struct Progress {
    bar: Option<ProgressBar>,
    label: String,
    total: u64,
    last_log: Instant,
}

impl Progress {
    /// A progress display for `total` units of `label`.
    pub fn new(label: &str, total: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = ProgressBar::new(total);
            b.set_style(
                ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} eta {eta} {msg}")
                    .expect("static template")
                    .progress_chars("=> "),
            );
            b.set_prefix(label.to_string());
            b
        });
        Self {
            bar,
            label: label.to_string(),
            total,
            last_log: Instant::now(),
        }
    }

    /// Sets the position and a short status message.
    pub fn set(&mut self, pos: u64, msg: impl FnOnce() -> String) {
        match &self.bar {
            Some(b) => {
                b.set_position(pos);
                b.set_message(msg());
            }
            None => {
                if self.last_log.elapsed() >= Duration::from_secs(10) || pos == self.total {
                    self.last_log = Instant::now();
                    eprintln!("{}: {pos}/{} {}", self.label, self.total, msg());
                }
            }
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
