//! `airsep-learner eval`: paired evaluation of several policies on the same seeds.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use airsep::eval::{EvalReport, evaluate_parallel, format_extra_table, format_table_with};
use airsep::metrics::MetricsSummary;

use crate::ConfigArgs;
use crate::episodes::{self, EpisodeArgs};
use crate::policies;
use crate::progress::Progress;

/// Flags of `eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Policies to compare, in columns: none, roa, mvp, mvp_bs, mvp_bs_veto and mvp_bs_arc (bank dynamics only), dqn
    /// (repeat or comma-separate); a `+shield` suffix (e.g. dqn+shield) flies it behind the
    /// exit shield.
    #[arg(long, value_delimiter = ',', required = true)]
    pub policy: Vec<String>,
    /// Checkpoint or model file of the dqn policy (default: the model shipped for
    /// --preset: models/airsep-dqn.bin, or models/airsep-dqn-realistic-25.bin under
    /// any realistic preset without a model of its own).
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    #[command(flatten)]
    pub ep: EpisodeArgs,
    /// Flights per episode (the sector area scales with it).
    #[arg(long)]
    pub flights: Option<usize>,
    /// Also write the results as JSON (an object, or an array for several policies).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Runs `eval`.
pub fn run(a: EvalArgs) -> Result<()> {
    let threads = a.ep.workers()?;
    let extra: Vec<String> = a
        .flights
        .map(|n| format!("sim.flights={n}"))
        .into_iter()
        .collect();
    let mut cfg = a.cfg.load(&extra)?;
    // Build every policy first so a bad name or checkpoint fails before any flying.
    // One copy of each policy per worker thread.
    let mut pols = Vec::new();
    let mut layouts = Vec::new();
    for name in &a.policy {
        let (copies, l) = episodes::policy_copies(
            name,
            a.checkpoint.as_deref(),
            a.cfg.preset.as_deref(),
            threads,
            &cfg.sim,
        )?;
        layouts.push(l);
        pols.push(copies);
    }
    // The simulator writes the observation the model reads (the other policies do not
    // read it, so their flights are the same whatever the layout).
    cfg.sim.obs_layout = policies::layout_for(cfg.sim.obs_layout, layouts)?;
    let mut reports = Vec::new();
    for copies in pols.iter_mut() {
        let name = copies[0].name().to_string();
        let mut prog = Progress::new(&format!("eval {name}"), a.ep.episodes as u64);
        let mut ok = 0usize;
        let eps = evaluate_parallel(&cfg.sim, copies, a.ep.seed, a.ep.episodes, |done, m| {
            ok += m.success() as usize;
            prog.set(done as u64, || {
                format!("success {:.1}%", 100.0 * ok as f64 / done as f64)
            });
        })
        .with_context(|| format!("evaluating {name}"))?;
        prog.finish();
        let s = MetricsSummary::from_episodes(&eps);
        reports.push(EvalReport::new(&name, a.ep.seed, cfg.sim.flights, s));
    }
    print!("{}", format_table_with(&reports, &cfg.sim.traffic_phrase()));
    // The thesis table stays as it is; other modes add their own figures after it.
    if cfg.sim.is_realistic() {
        print!("{}", format_extra_table(&reports));
    }
    if let Some(path) = &a.json {
        let v = if reports.len() == 1 {
            serde_json::to_value(&reports[0])?
        } else {
            serde_json::to_value(&reports)?
        };
        std::fs::write(path, serde_json::to_string_pretty(&v)? + "\n")
            .with_context(|| format!("--json {}", path.display()))?;
    }
    Ok(())
}
