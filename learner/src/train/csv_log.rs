//! Append-only CSV files of a run (metrics.csv, learner.csv), and what survives of an
//! existing file when a run resumes.

use std::fs::{self, File, OpenOptions};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::de::DeserializeOwned;

use crate::rows::{Row, fields};

/// Appends rows of `R`, writing the header to a new file; rows are flushed as written so
/// a crash loses nothing already reported (at most the line being written: a torn tail).
pub struct CsvLog<R> {
    out: csv::Writer<File>,
    path: PathBuf,
    _row: std::marker::PhantomData<R>,
}

/// What [`CsvLog::open`] kept of an existing file and what it dropped, and why.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Resumed {
    /// Rows kept.
    pub kept: usize,
    /// Rows after the resumed state (they will be produced again).
    pub superseded: usize,
    /// One line per row or file dropped for being damaged, naming it.
    pub dropped: Vec<String>,
}

impl<R: Row> CsvLog<R> {
    /// Opens `path` for appending. Of an existing file it keeps every valid row for
    /// which `keep` holds (a resumed run drops the rows after its checkpoint, which it
    /// is about to produce again); a torn last line, rows that are not rows of `R` and a
    /// file with another header are dropped, and [`Resumed::dropped`] says so.
    pub fn open<K: DeserializeOwned>(
        path: &Path,
        keep: impl Fn(&K) -> bool,
    ) -> Result<(Self, Resumed)> {
        let header = R::header();
        let mut resumed = Resumed::default();
        let mut out = csv::Writer::from_writer(Vec::new());
        out.write_record(&header)?;
        match fs::read(path) {
            Ok(bytes) => {
                for rec in surviving::<K>(path, &bytes, &header, &keep, &mut resumed)? {
                    out.write_byte_record(&rec)?;
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        }
        let text = out.into_inner().context("buffering the kept rows")?;
        airsep::atomic_file::write_atomic(path, &text)
            .with_context(|| format!("writing {}", path.display()))?;
        let f = OpenOptions::new()
            .append(true)
            .open(path)
            .with_context(|| path.display().to_string())?;
        Ok((
            Self {
                out: csv::Writer::from_writer(f),
                path: path.to_path_buf(),
                _row: std::marker::PhantomData,
            },
            resumed,
        ))
    }

    /// Appends one row.
    pub fn row(&mut self, row: &R) -> Result<()> {
        self.out
            .write_record(fields(row))
            .and_then(|()| self.out.flush().map_err(csv::Error::from))
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

/// The rows of an existing file worth keeping; moves a file of another header aside.
fn surviving<K: DeserializeOwned>(
    path: &Path,
    bytes: &[u8],
    header: &[&str],
    keep: &impl Fn(&K) -> bool,
    resumed: &mut Resumed,
) -> Result<Vec<csv::ByteRecord>> {
    // A line without its newline was being written when the writer died.
    let whole = match bytes.iter().rposition(|&b| b == b'\n') {
        Some(end) if end + 1 < bytes.len() => {
            let torn = &bytes[end + 1..];
            let line = bytes[..end].iter().filter(|&&b| b == b'\n').count() + 2;
            resumed.dropped.push(format!(
                "line {line}: torn last line `{}` (no newline)",
                preview(torn)
            ));
            &bytes[..=end]
        }
        Some(_) => bytes,
        None if bytes.is_empty() => return Ok(Vec::new()),
        None => {
            resumed.dropped.push(format!(
                "line 1: torn header `{}` (no newline)",
                preview(bytes)
            ));
            return Ok(Vec::new());
        }
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(whole);
    let mut records = reader.byte_records();
    let found = match records.next() {
        Some(Ok(h)) => h,
        _ => return Ok(Vec::new()),
    };
    let expected = csv::ByteRecord::from(header.to_vec());
    if found != expected {
        let aside = aside_name(path);
        fs::rename(path, &aside)
            .with_context(|| format!("moving {} aside to {}", path.display(), aside.display()))?;
        resumed.dropped.push(format!(
            "its header `{}` is not this build's `{}`: moved the file to {}",
            preview(found.as_slice()),
            header.join(","),
            aside.display()
        ));
        return Ok(Vec::new());
    }
    let names = csv::StringRecord::from(header.to_vec());
    let mut kept = Vec::new();
    for rec in records {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                resumed.dropped.push(format!("unreadable row: {e}"));
                continue;
            }
        };
        let line = rec.position().map_or(0, |p| p.line());
        match valid_row::<K>(&rec, &names) {
            Ok(key) if keep(&key) => {
                kept.push(rec);
                resumed.kept += 1;
            }
            Ok(_) => resumed.superseded += 1,
            Err(why) => resumed.dropped.push(format!("line {line}: {why}")),
        }
    }
    Ok(kept)
}

/// The row's key when every field is a number and the count matches the header.
fn valid_row<K: DeserializeOwned>(
    rec: &csv::ByteRecord,
    names: &csv::StringRecord,
) -> std::result::Result<K, String> {
    if rec.len() != names.len() {
        return Err(format!(
            "{} fields, the header has {} (`{}`)",
            rec.len(),
            names.len(),
            preview(rec.as_slice())
        ));
    }
    let text = csv::StringRecord::from_byte_record(rec.clone())
        .map_err(|_| format!("not UTF-8 (`{}`)", preview(rec.as_slice())))?;
    if let Some((name, f)) = names
        .iter()
        .zip(text.iter())
        .find(|(_, f)| f.trim().parse::<f64>().is_err())
    {
        return Err(format!("column {name}: `{f}` is not a number"));
    }
    text.deserialize(Some(names)).map_err(|e| e.to_string())
}

/// Up to 60 characters of `bytes`, invalid UTF-8 shown as U+FFFD.
fn preview(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).chars().take(60).collect()
}

/// `metrics.csv` -> `metrics.csv.old`, or `.old1`, `.old2`, ... if taken.
fn aside_name(path: &Path) -> PathBuf {
    let mut k = 0;
    loop {
        let suffix = if k == 0 {
            ".old".to_string()
        } else {
            format!(".old{k}")
        };
        let mut name = path.as_os_str().to_owned();
        name.push(suffix);
        let p = PathBuf::from(name);
        if !p.exists() {
            return p;
        }
        k += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rows::EpisodeRow;
    use serde::Deserialize;

    #[derive(Deserialize)]
    struct Key {
        episode: u64,
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("airsep-csvlog-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d.join("metrics.csv")
    }

    fn line(episode: u64) -> String {
        fields(&EpisodeRow {
            episode,
            ..Default::default()
        })
        .join(",")
    }

    /// Regression (issue 11.8): a file with a non-UTF-8 row was read as empty and every
    /// row dropped without a word; a torn last line was kept as a short row.
    #[test]
    fn resume_keeps_every_valid_row_and_says_what_it_dropped() {
        let path = scratch("damaged");
        let header = EpisodeRow::header().join(",");
        let mut bytes = format!("{header}\n{}\n{}\n", line(0), line(1)).into_bytes();
        bytes.extend_from_slice(b"2,0,\xff\xfe,garbage\n");
        bytes.extend_from_slice(format!("{}\n", line(3)).as_bytes());
        let torn = line(4);
        bytes.extend_from_slice(&torn.as_bytes()[..torn.len() / 2]);
        fs::write(&path, &bytes).unwrap();

        let (mut log, resumed) =
            CsvLog::<EpisodeRow>::open(&path, |k: &Key| k.episode < 4).unwrap();
        assert_eq!(resumed.kept, 3, "{resumed:?}");
        assert_eq!(resumed.dropped.len(), 2, "{resumed:?}");
        assert!(
            resumed.dropped[0].starts_with("line 6: torn last line"),
            "{resumed:?}"
        );
        assert!(resumed.dropped[1].starts_with("line 4: "), "{resumed:?}");
        log.row(&EpisodeRow {
            episode: 4,
            ..Default::default()
        })
        .unwrap();
        let text = fs::read_to_string(&path).unwrap();
        let want = format!(
            "{header}\n{}\n{}\n{}\n{}\n",
            line(0),
            line(1),
            line(3),
            line(4)
        );
        assert_eq!(text, want);
    }

    #[test]
    fn rows_after_the_checkpoint_are_superseded_and_other_headers_moved_aside() {
        let path = scratch("resume");
        let header = EpisodeRow::header().join(",");
        fs::write(&path, format!("{header}\n{}\n{}\n", line(0), line(1))).unwrap();
        let (_, r) = CsvLog::<EpisodeRow>::open(&path, |k: &Key| k.episode < 1).unwrap();
        assert_eq!((r.kept, r.superseded, r.dropped.len()), (1, 1, 0));

        fs::write(&path, "episode,reward\n0,1.5\n").unwrap();
        let (_, r) = CsvLog::<EpisodeRow>::open(&path, |_: &Key| true).unwrap();
        assert_eq!(r.kept, 0);
        assert!(r.dropped[0].contains("metrics.csv.old"), "{r:?}");
        let old = path.with_file_name("metrics.csv.old");
        assert_eq!(fs::read_to_string(old).unwrap(), "episode,reward\n0,1.5\n");
        assert_eq!(fs::read_to_string(&path).unwrap(), format!("{header}\n"));
    }
}
