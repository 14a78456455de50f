//! The hidden `tb-export` command: one event file holding every row of a run's CSV
//! files, with the tags the live writer uses.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use airsep::run_dir::RunDir;

use super::{EventWriter, event_files};
use crate::rows::{EpisodeRow, LearnerRow, Row};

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
    let dir = RunDir::at(&a.runs_dir, &a.run);
    let metrics = dir.metrics();
    if !metrics.exists() {
        bail!("--run {}: no {}", a.run, metrics.display());
    }
    let out = a.out.clone().unwrap_or_else(|| dir.root.clone());
    // A second copy of the same scalars beside a live file would draw every curve twice.
    if let Some(existing) = event_files(&out).first() {
        bail!(
            "{} already holds the event file {}: pass --out DIR to export elsewhere",
            out.display(),
            existing.display()
        );
    }
    let mut w = EventWriter::create(&out)?;
    let mut n = export_csv::<EpisodeRow>(&mut w, &metrics)?;
    let learner = dir.learner_metrics();
    if learner.exists() {
        n += export_csv::<LearnerRow>(&mut w, &learner)?;
    }
    w.flush()?;
    eprintln!("wrote {} ({n} rows)", w.path().display());
    Ok(())
}

/// The scalars of one CSV record under `names`: step from column `R::STEP`, tag
/// `<prefix>/<column>` for every other column, the same tags the live writer uses.
pub fn csv_scalars<R: Row>(
    names: &csv::StringRecord,
    rec: &csv::StringRecord,
) -> Result<(u64, Vec<(String, f64)>)> {
    if rec.len() != names.len() {
        bail!("expected {} columns, found {}", names.len(), rec.len());
    }
    let mut step = None;
    let mut out = Vec::with_capacity(names.len());
    for (name, f) in names.iter().zip(rec.iter()) {
        if name == R::STEP {
            step = Some(
                f.parse::<u64>()
                    .with_context(|| format!("column {name}: `{f}`"))?,
            );
        } else {
            let x = f
                .parse::<f64>()
                .with_context(|| format!("column {name}: `{f}`"))?;
            out.push((format!("{}/{name}", R::PREFIX), x));
        }
    }
    let step = step.with_context(|| format!("no column {}", R::STEP))?;
    Ok((step, out))
}

fn export_csv<R: Row>(w: &mut EventWriter, path: &Path) -> Result<usize> {
    let mut reader = csv::ReaderBuilder::new()
        .flexible(true)
        .from_path(path)
        .with_context(|| format!("reading {}", path.display()))?;
    let names = reader
        .headers()
        .with_context(|| format!("reading {}", path.display()))?
        .clone();
    // Older runs may lack newer columns; the file's own header names what it holds.
    if !names.iter().any(|c| c == R::STEP) {
        bail!(
            "{}: header `{}` has no column {} (expected `{}`)",
            path.display(),
            names.iter().collect::<Vec<_>>().join(","),
            R::STEP,
            R::header().join(",")
        );
    }
    let mut n = 0;
    for rec in reader.records() {
        let rec = rec.with_context(|| format!("reading {}", path.display()))?;
        let line = rec.position().map_or(0, |p| p.line());
        let (step, v) = csv_scalars::<R>(&names, &rec)
            .with_context(|| format!("{} line {line}", path.display()))?;
        w.scalars(step, &v)?;
        n += 1;
    }
    Ok(n)
}
