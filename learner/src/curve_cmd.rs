//! `airsep-learner curve`: a run's learning curve on a fixed validation set. Every valid
//! checkpoint of the run is flown on the same scenarios (seeds S.. that training never
//! flies: its scenario seeds have the top bit set, `rollout::scenario_seed`), beside the
//! baselines, against the training wall time the checkpoint records.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use airsep::checkpoint::{self, Kind};
use airsep::eval::evaluate_parallel;
use airsep::metrics::MetricsSummary;
use airsep::run_config::RunConfig;
use airsep::run_dir::RunDir;
use airsep::training::TrainState;

use crate::ConfigArgs;
use crate::episodes::{self, EpisodeArgs};
use crate::policies::{self, NamedPolicy};
use crate::progress::Progress;

/// The figures of a curve row, by summary name (the column table's names).
const FIGURES: [&str; 5] = [
    "los_per_flight_hour",
    "arrived_per_flight",
    "exited_per_flight",
    "extra_nm_per_flight",
    "turns_per_flight_hour",
];

/// Flags of `curve`.
#[derive(Args, Debug)]
pub struct CurveArgs {
    /// The run directory (e.g. runs/exp1): its checkpoints/ are flown in order.
    #[arg(long, value_name = "DIR")]
    pub run: PathBuf,
    /// The validation set: episodes per checkpoint, first seed, workers.
    #[command(flatten)]
    pub ep: EpisodeArgs,
    /// Baselines flown once on the same seeds, printed first (comma-separated; empty for none).
    #[arg(long, value_delimiter = ',', default_value = "mvp")]
    pub baseline: Vec<String>,
    /// CSV file to write (default: curve.csv in the run directory).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The simulator to validate in (default: the run's own config.toml); --preset,
    /// --config and --set replace it.
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Runs `curve`.
pub fn run(a: CurveArgs) -> Result<()> {
    let threads = a.ep.workers()?;
    let dir = RunDir::from_root(&a.run);
    let ckpts = dir.checkpoints(usize::MAX).list();
    if ckpts.is_empty() {
        bail!(
            "--run {}: no checkpoints in {}",
            a.run.display(),
            dir.checkpoints_dir().display()
        );
    }
    let cfg = if a.cfg.is_given() {
        a.cfg.load(&[])?
    } else {
        RunConfig::load(Some(&dir.config()), &[])
            .with_context(|| format!("--run {}: reading its config", a.run.display()))?
    };
    let out = a.out.clone().unwrap_or_else(|| a.run.join("curve.csv"));
    let mut csv = String::from("policy,checkpoint,elapsed_s,env_steps,learn_steps");
    for f in FIGURES {
        csv.push(',');
        csv.push_str(f);
    }
    csv.push('\n');
    println!(
        "{:<28} {:>9} {:>11} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "policy", "wall (s)", "env steps", "LoS/fh", "arr/fl", "exit/fl", "xNM/arr", "turn/fh"
    );
    let mut fly = |named: &NamedPolicy,
                   label: &str,
                   ckpt: Option<&std::path::Path>,
                   state: Option<&TrainState>|
     -> Result<()> {
        let name = if ckpt.is_some() { "dqn" } else { label };
        let (mut copies, layout) = episodes::copies_of(named, threads, &cfg.sim)?;
        let mut sim = cfg.sim.clone();
        sim.obs_layout = policies::layout_for(sim.obs_layout, [layout])?;
        let mut prog = Progress::new(&format!("curve {label}"), a.ep.episodes as u64);
        let eps = evaluate_parallel(&sim, &mut copies, a.ep.seed, a.ep.episodes, |done, _| {
            prog.set(done as u64, String::new)
        })
        .with_context(|| format!("flying {label}"))?;
        prog.finish();
        let s = MetricsSummary::from_episodes(&eps);
        let v: Vec<f64> = FIGURES
            .iter()
            .map(|f| s.value(f).unwrap_or(f64::NAN))
            .collect();
        // Baselines have no training time: their cells stay empty.
        let (el, env, learn) = state.map_or_else(Default::default, |s| {
            (
                format!("{:.1}", s.elapsed_s),
                s.env_steps.to_string(),
                s.agent.learn_steps().to_string(),
            )
        });
        println!(
            "{label:<28} {el:>9} {env:>11} {:>9.3} {:>9.3} {:>9.3} {:>9.2} {:>9.1}",
            v[0], v[1], v[2], v[3], v[4]
        );
        csv.push_str(&format!(
            "{name},{},{el},{env},{learn}",
            ckpt.map_or(String::new(), |p| p.display().to_string())
        ));
        for x in v {
            csv.push_str(&format!(",{x:.6}"));
        }
        csv.push('\n');
        Ok(())
    };
    for b in a.baseline.iter().filter(|b| !b.is_empty()) {
        if b.starts_with("dqn") {
            bail!(
                "--baseline `{b}`: a rule-based policy was expected (the run's checkpoints are the dqn)"
            );
        }
        fly(&NamedPolicy::load(b, None, None)?, b, None, None)?;
    }
    for path in &ckpts {
        let state: TrainState = match checkpoint::read(path, Kind::Train) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("warning: skipping {}: {e}", path.display());
                continue;
            }
        };
        let label = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        // The state read here is the policy too: the file is not read again.
        let named = NamedPolicy::of_checkpoint(&state, path)?;
        fly(&named, &label, Some(path), Some(&state))?;
    }
    let mut f = std::fs::File::create(&out).with_context(|| format!("--out {}", out.display()))?;
    f.write_all(csv.as_bytes())
        .with_context(|| format!("--out {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    Ok(())
}
