//! TensorBoard event files: the TFRecord framing with masked CRC32C and a hand-encoded
//! `Event` protobuf, so the real TensorBoard reads the run's scalars without any
//! TensorFlow dependency; plus the hidden `tb-export` command that writes them from a
//! run's CSV files.

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::run_dir::{EPISODE_HEADER, EpisodeRow, LEARNER_HEADER, LearnerRow};

/// Tag prefix of the per-episode scalars.
pub const EPISODE_PREFIX: &str = "episode";
/// Tag prefix of the periodic learner scalars.
pub const LEARNER_PREFIX: &str = "learner";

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
    #[allow(dead_code)] // API for live logging; the training loop is wired separately.
    pub fn scalar(&mut self, tag: &str, step: u64, value: f64) -> Result<()> {
        self.scalars(step, &[(tag.to_string(), value)])
    }

    /// Writes several scalars at one `step` as a single event.
    pub fn scalars(&mut self, step: u64, values: &[(String, f64)]) -> Result<()> {
        let ev = encode_event(wall_time(), step as i64, EventBody::Scalars(values));
        self.record(&ev)
    }

    /// Writes the scalars of one `metrics.csv` row, at step = its episode number.
    pub fn episode(&mut self, r: &EpisodeRow<'_>) -> Result<()> {
        let (step, v) = episode_scalars(r);
        self.scalars(step, &v)
    }

    /// Writes the scalars of one `learner.csv` row, at step = its environment steps.
    pub fn learner(&mut self, r: &LearnerRow) -> Result<()> {
        let (step, v) = learner_scalars(r);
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

/// The scalars of an episode row: step = episode number, one tag `episode/<column>` for
/// every other column of `metrics.csv`.
pub fn episode_scalars(r: &EpisodeRow<'_>) -> (u64, Vec<(String, f64)>) {
    let m = r.m;
    let v = [
        ("actor", r.actor as f64),
        ("policy_version", r.policy_version as f64),
        ("env_steps", r.env_steps as f64),
        ("reward", m.reward),
        ("simultaneous_conflicts", m.simultaneous_conflicts as f64),
        ("aircraft_conflicts", m.aircraft_conflicts as f64),
        ("min_separation_nm", m.min_separation_nm),
        ("turns", m.turns as f64),
        ("distance_left_nm", m.distance_left_nm),
        ("extra_distance_nm", m.extra_distance_nm),
        ("arrived", m.arrived as f64),
        ("exited", m.exited as f64),
        ("unfinished", m.unfinished as f64),
        ("success", f64::from(u8::from(m.success()))),
        ("epsilon", r.epsilon),
    ];
    (
        r.episode,
        v.iter()
            .map(|(c, x)| (format!("{EPISODE_PREFIX}/{c}"), *x))
            .collect(),
    )
}

/// The scalars of a learner row: step = environment steps, one tag `learner/<column>` for
/// every other column of `learner.csv`.
pub fn learner_scalars(r: &LearnerRow) -> (u64, Vec<(String, f64)>) {
    let v = [
        ("time_s", r.time_s),
        ("episodes", r.episodes as f64),
        ("learn_steps", r.learn_steps as f64),
        ("transitions", r.transitions as f64),
        ("loss", r.loss),
        ("mean_q", r.mean_q),
        ("epsilon", r.epsilon),
        ("transitions_per_s", r.transitions_per_s),
        ("learn_steps_per_s", r.learn_steps_per_s),
        ("policy_lag", r.policy_lag),
        ("replay_size", r.replay_size as f64),
        ("dropped", r.dropped as f64),
    ];
    (
        r.env_steps,
        v.iter()
            .map(|(c, x)| (format!("{LEARNER_PREFIX}/{c}"), *x))
            .collect(),
    )
}

/// The scalars of one CSV line: step from column `step_col`, tag `<prefix>/<column>` for
/// every other column, the same tags the live writer uses.
pub fn csv_scalars(
    prefix: &str,
    step_col: &str,
    header: &str,
    line: &str,
) -> Result<(u64, Vec<(String, f64)>)> {
    let names: Vec<&str> = header.split(',').collect();
    let fields: Vec<&str> = line.split(',').collect();
    if fields.len() != names.len() {
        bail!("expected {} columns, found {}", names.len(), fields.len());
    }
    let mut step = None;
    let mut out = Vec::with_capacity(names.len());
    for (name, f) in names.iter().zip(&fields) {
        if *name == step_col {
            step = Some(
                f.parse::<u64>()
                    .with_context(|| format!("column {name}: `{f}`"))?,
            );
        } else {
            let x = f
                .parse::<f64>()
                .with_context(|| format!("column {name}: `{f}`"))?;
            out.push((format!("{prefix}/{name}"), x));
        }
    }
    let step = step.with_context(|| format!("no column {step_col}"))?;
    Ok((step, out))
}

/// Flags of the hidden `tb-export` command.
#[derive(Args, Debug)]
pub struct TbExportArgs {
    /// Run whose metrics.csv and learner.csv to convert.
    #[arg(long)]
    pub run: String,
    /// Where runs live.
    #[arg(long, default_value = "runs", value_name = "DIR")]
    pub runs_dir: PathBuf,
    /// Directory of the event file (default: the run directory).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Runs `tb-export`: one event file with every row of the run's CSV files.
pub fn run_export(a: TbExportArgs) -> Result<()> {
    let root = a.runs_dir.join(&a.run);
    let metrics = root.join("metrics.csv");
    if !metrics.exists() {
        bail!("--run {}: no {}", a.run, metrics.display());
    }
    let out = a.out.clone().unwrap_or_else(|| root.clone());
    // A second copy of the same scalars beside a live file would draw every curve twice.
    if let Some(existing) = event_files(&out).first() {
        bail!(
            "{} already holds the event file {}: pass --out DIR to export elsewhere",
            out.display(),
            existing.display()
        );
    }
    let mut w = EventWriter::create(&out)?;
    let mut n = export_csv(&mut w, &metrics, EPISODE_HEADER, EPISODE_PREFIX, "episode")?;
    let learner = root.join("learner.csv");
    if learner.exists() {
        n += export_csv(
            &mut w,
            &learner,
            LEARNER_HEADER,
            LEARNER_PREFIX,
            "env_steps",
        )?;
    }
    w.flush()?;
    eprintln!("wrote {} ({n} rows)", w.path().display());
    Ok(())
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

fn export_csv(
    w: &mut EventWriter,
    path: &Path,
    header: &str,
    prefix: &str,
    step_col: &str,
) -> Result<usize> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let found = lines.next().unwrap_or_default();
    // Older runs may lack newer columns; the file's own header names what it holds.
    if !found.split(',').any(|c| c == step_col) {
        bail!(
            "{}: header `{found}` has no column {step_col} (expected `{header}`)",
            path.display()
        );
    }
    let mut n = 0;
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let (step, v) = csv_scalars(prefix, step_col, found, line)
            .with_context(|| format!("{} line {}", path.display(), k + 2))?;
        w.scalars(step, &v)?;
        n += 1;
    }
    Ok(n)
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

enum EventBody<'a> {
    FileVersion(&'a str),
    Scalars(&'a [(String, f64)]),
}

/// `Event { wall_time = 1 (double), step = 2 (int64), file_version = 3 | summary = 5 }`,
/// `Summary { value = 1 (repeated) }`, `Summary.Value { tag = 1, simple_value = 2 (float) }`.
fn encode_event(wall_time: f64, step: i64, body: EventBody<'_>) -> Vec<u8> {
    let mut ev = Vec::with_capacity(64);
    key(&mut ev, 1, 1);
    ev.extend_from_slice(&wall_time.to_le_bytes());
    key(&mut ev, 2, 0);
    varint(&mut ev, step as u64);
    match body {
        EventBody::FileVersion(v) => bytes_field(&mut ev, 3, v.as_bytes()),
        EventBody::Scalars(values) => {
            let mut summary = Vec::new();
            for (tag, x) in values {
                let mut val = Vec::with_capacity(tag.len() + 8);
                bytes_field(&mut val, 1, tag.as_bytes());
                key(&mut val, 2, 5);
                val.extend_from_slice(&(*x as f32).to_le_bytes());
                bytes_field(&mut summary, 1, &val);
            }
            bytes_field(&mut ev, 5, &summary);
        }
    }
    ev
}

fn key(out: &mut Vec<u8>, field: u32, wire: u32) {
    varint(out, u64::from((field << 3) | wire));
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    key(out, field, 2);
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

/// TFRecord: `u64 length, u32 masked_crc(length), data, u32 masked_crc(data)`, little-endian.
fn tfrecord(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() + 16);
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

const CRC32C_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x82f6_3b78
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// CRC-32C (Castagnoli), the checksum TFRecord uses.
fn crc32c(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c = CRC32C_TABLE[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_dir::{episode_line, learner_line};
    use airsep::metrics::EpisodeMetrics;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn varints_and_records_are_framed() {
        let mut v = Vec::new();
        varint(&mut v, 300);
        assert_eq!(v, [0xac, 0x02]);
        let r = tfrecord(b"abc");
        assert_eq!(r.len(), 8 + 4 + 3 + 4);
        assert_eq!(&r[..8], &3u64.to_le_bytes());
        assert_eq!(&r[12..15], b"abc");
    }

    /// The live tags and values are exactly what the CSV export produces, so a run
    /// logged live and one exported afterwards look the same in TensorBoard.
    #[test]
    fn live_scalars_match_the_csv_columns() {
        let m = EpisodeMetrics {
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
            ..Default::default()
        };
        let row = EpisodeRow {
            episode: 42,
            actor: 2,
            policy_version: 9,
            env_steps: 1234,
            m: &m,
            epsilon: 0.5,
        };
        let live = episode_scalars(&row);
        let csv = csv_scalars(
            EPISODE_PREFIX,
            "episode",
            EPISODE_HEADER,
            &episode_line(&row),
        )
        .unwrap();
        assert_eq!(live, csv);

        let lr = LearnerRow {
            time_s: 2.5,
            env_steps: 99,
            episodes: 3,
            loss: 0.125,
            replay_size: 7,
            ..Default::default()
        };
        let live = learner_scalars(&lr);
        let csv = csv_scalars(
            LEARNER_PREFIX,
            "env_steps",
            LEARNER_HEADER,
            &learner_line(&lr),
        )
        .unwrap();
        assert_eq!(live, csv);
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
