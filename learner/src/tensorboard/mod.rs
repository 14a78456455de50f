//! TensorBoard event files of a run, so the real TensorBoard reads its scalars without
//! any TensorFlow dependency: the writer here, the bytes in `record`, the hidden
//! `tb-export` command (the same scalars from a run's CSV files) in `export`.

mod export;
mod record;

pub use export::{TbExportArgs, run_export};

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};

use crate::rows::{Row, scalars};
use record::{EventBody, encode_event, tfrecord};

/// Appends scalar events to one `events.out.tfevents.*` file.
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

impl EventWriter {
    /// A new event file in `dir` (created if missing), starting with the file-version event.
    pub fn create(dir: &Path) -> Result<Self> {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let secs = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let host = hostname();
        // A second writer in the same second (an export beside a live file) must not
        // truncate the first one's file.
        let mut k = 0u32;
        let (file, path) = loop {
            let name = if k == 0 {
                format!("events.out.tfevents.{secs}.{host}.airsep")
            } else {
                format!("events.out.tfevents.{secs}.{host}.{k}.airsep")
            };
            let path = dir.join(name);
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(f) => break (f, path),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && k < 1000 => k += 1,
                Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
            }
        };
        let mut w = Self {
            out: BufWriter::new(file),
            path,
        };
        let ev = encode_event(wall_time(), 0, EventBody::FileVersion("brain.Event:2"));
        w.record(&ev)?;
        w.flush()?;
        Ok(w)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one scalar `tag` at `step`.
    #[cfg(test)]
    pub fn scalar(&mut self, tag: &str, step: u64, value: f64) -> Result<()> {
        self.scalars(step, &[(tag.to_string(), value)])
    }

    /// Writes several scalars at one `step` as a single event.
    pub fn scalars(&mut self, step: u64, values: &[(String, f64)]) -> Result<()> {
        let ev = encode_event(wall_time(), step as i64, EventBody::Scalars(values));
        self.record(&ev)
    }

    /// Writes the scalars of one CSV row (metrics.csv, learner.csv), at step = its
    /// [`Row::STEP`] column.
    pub fn row<R: Row>(&mut self, row: &R) -> Result<()> {
        let (step, v) = scalars(row);
        self.scalars(step, &v)
    }

    /// Pushes buffered events to the file, so a running TensorBoard sees them.
    pub fn flush(&mut self) -> Result<()> {
        self.out
            .flush()
            .with_context(|| format!("writing {}", self.path.display()))
    }

    fn record(&mut self, data: &[u8]) -> Result<()> {
        let framed = tfrecord(data);
        self.out
            .write_all(&framed)
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

impl Drop for EventWriter {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// The `events.out.tfevents.*` files directly in `dir`, sorted.
pub fn event_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("events.out.tfevents."))
        })
        .collect();
    v.sort();
    v
}

fn hostname() -> String {
    let raw = fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| fs::read_to_string("/etc/hostname"))
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_default();
    let clean: String = raw
        .trim()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
        .collect();
    if clean.is_empty() {
        "localhost".to_string()
    } else {
        clean
    }
}

fn wall_time() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::record::masked_crc;
    use super::*;
    use crate::rows::{EpisodeRow, LearnerRow, fields};
    use airsep::metrics::EpisodeMetrics;

    fn exported<R: Row>(row: &R) -> (u64, Vec<(String, f64)>) {
        let names = csv::StringRecord::from(R::header());
        let rec = csv::StringRecord::from(fields(row));
        export::csv_scalars::<R>(&names, &rec).unwrap()
    }

    /// The live tags and values are exactly what the CSV export produces, so a run
    /// logged live and one exported afterwards look the same in TensorBoard.
    #[test]
    fn live_scalars_match_the_csv_columns() {
        let row = EpisodeRow {
            episode: 42,
            actor: 2,
            policy_version: 9,
            env_steps: 1234,
            metrics: EpisodeMetrics {
                reward: -12.5,
                simultaneous_conflicts: 3,
                aircraft_conflicts: 1,
                min_separation_nm: 4.25,
                turns: 7,
                distance_left_nm: 10.5,
                extra_distance_nm: 2.75,
                arrived: 8,
                exited: 1,
                unfinished: 1,
                steps: 140,
                action_counts: [5, 0, 1, 0, 0, 0, 0, 0, 2, 0],
                ..Default::default()
            },
            epsilon: 0.5,
        };
        assert_eq!(scalars(&row), exported(&row));
        assert_eq!(scalars(&row).0, 42);

        let lr = LearnerRow {
            time_s: 2.5,
            env_steps: 99,
            episodes: 3,
            loss: 0.125,
            replay_size: 7,
            ..Default::default()
        };
        assert_eq!(scalars(&lr), exported(&lr));
        assert_eq!(scalars(&lr).0, 99);
    }

    #[test]
    fn writer_starts_with_the_file_version() {
        let dir = std::env::temp_dir().join(format!("airsep-tb-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let path = {
            let mut w = EventWriter::create(&dir).unwrap();
            w.scalar("episode/reward", 3, 1.5).unwrap();
            w.path().to_path_buf()
        };
        let bytes = fs::read(&path).unwrap();
        let len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let first = &bytes[12..12 + len];
        assert!(first.windows(13).any(|w| w == b"brain.Event:2"));
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()),
            masked_crc(&bytes[..8])
        );
        assert_eq!(event_files(&dir), vec![path]);
        let _ = fs::remove_dir_all(&dir);
    }
}
