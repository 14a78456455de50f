//! `airsep-learner sweep`: a grid of inline trainings, as many at a time as there are
//! cores, each evaluated with its dqn policy on the same scenarios; the results as a
//! Markdown and CSV table (thesis Appendix C) and a parallel-coordinates PNG (Fig. 3.7).
//! This module runs the settings; `grid` expands the parameters, `table` writes the
//! results.

mod grid;
mod table;

use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{ArgGroup, Args};

use airsep::eval::{EvalReport, evaluate};
use airsep::metrics::MetricsSummary;
use airsep::run_config::RunConfig;
use airsep::run_dir::RunDir;

use crate::ConfigArgs;
use crate::policies;
use grid::{Param, describe, grid, parse_param};
use table::{Outcome, csv_table, markdown, write_parallel};

/// Flags of `sweep`.
#[derive(Args, Debug)]
#[command(group(ArgGroup::new("budget").required(true).multiple(true).args(["env_steps", "minutes"])))]
pub struct SweepArgs {
    /// A configuration value and the values to try, e.g. dqn.lr=0.001,0.0005 (repeat for a grid).
    #[arg(long = "param", value_name = "NAME=V1,V2,...", required = true)]
    pub param: Vec<String>,
    /// Budget of each training: environment steps.
    #[arg(long, value_name = "N")]
    pub env_steps: Option<u64>,
    /// Budget of each training: wall-clock minutes.
    #[arg(long, value_name = "M")]
    pub minutes: Option<f64>,
    /// Evaluation episodes per setting.
    #[arg(long, default_value_t = 100, value_name = "E")]
    pub eval_episodes: usize,
    /// First evaluation scenario seed (every setting flies seeds S, S+1, ...).
    #[arg(long, default_value_t = 1_000_000, value_name = "S")]
    pub eval_seed: u64,
    /// Training seed of every setting (default: the configuration's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Trainings at a time (default: the available cores).
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Output directory: runs/, logs/, sweep.md, sweep.csv, parallel_coordinates.png.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Runs `sweep`.
pub fn run(a: SweepArgs) -> Result<()> {
    let mut params: Vec<Param> = Vec::new();
    for s in &a.param {
        let p = parse_param(s)?;
        if params.iter().any(|q| q.name == p.name) {
            bail!(
                "--param {} given twice: list all its values in one --param",
                p.name
            );
        }
        params.push(p);
    }
    if a.eval_episodes == 0 {
        bail!("--eval-episodes: expected at least 1");
    }
    let env_steps = a.env_steps.unwrap_or(0);
    let minutes = a.minutes.unwrap_or(0.0);
    if env_steps == 0 && minutes <= 0.0 {
        bail!("no budget: --env-steps N or --minutes M must be above zero");
    }
    // Every value must be one `train` accepts, before hours of training start.
    for p in &params {
        for v in &p.values {
            a.cfg
                .load(&[format!("{}={v}", p.name)])
                .with_context(|| format!("--param {}={v}", p.name))?;
        }
    }
    let settings = grid(&params);
    let runs_dir = a.out.join("runs");
    let logs_dir = a.out.join("logs");
    if fs::read_dir(&runs_dir).is_ok_and(|mut d| d.next().is_some()) {
        bail!(
            "--out {}: it already holds a sweep (runs/); choose another directory",
            a.out.display()
        );
    }
    fs::create_dir_all(&runs_dir).with_context(|| format!("--out {}", a.out.display()))?;
    fs::create_dir_all(&logs_dir).with_context(|| format!("--out {}", a.out.display()))?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = a.jobs.unwrap_or(cores).clamp(1, settings.len());
    let exe = std::env::current_exe().context("finding this program to start the trainings")?;
    eprintln!(
        "sweep: {} settings, {} at a time, budget {}, evaluation {} episodes from seed {}",
        settings.len(),
        jobs,
        budget_words(env_steps, minutes),
        a.eval_episodes,
        a.eval_seed
    );

    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<Outcome>>>> =
        Mutex::new((0..settings.len()).map(|_| None).collect());
    let start = Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    if k >= settings.len() {
                        break;
                    }
                    let r = run_setting(&a, &exe, &runs_dir, &logs_dir, k, &settings[k], env_steps, minutes);
                    let n = done.fetch_add(1, Ordering::SeqCst) + 1;
                    let desc = describe(&settings[k]);
                    match &r {
                        Ok(o) => eprintln!(
                            "sweep: [{n}/{}] {} {desc}: success {:.1}%, reward {:.2} (trained {:.0} s)",
                            settings.len(),
                            o.run,
                            o.metric("success_rate_pct"),
                            o.metric("reward"),
                            o.train_s
                        ),
                        Err(e) => eprintln!("sweep: [{n}/{}] {desc}: failed: {e:#}", settings.len()),
                    }
                    results.lock().unwrap_or_else(|p| p.into_inner())[k] = Some(r);
                }
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    let mut ok = Vec::new();
    let mut failed = Vec::new();
    for (k, r) in results.into_iter().enumerate() {
        match r {
            Some(Ok(o)) => ok.push(o),
            Some(Err(e)) => failed.push(format!("{}: {e:#}", describe(&settings[k]))),
            None => failed.push(format!("{}: never ran", describe(&settings[k]))),
        }
    }
    let flights = ok.first().map_or(0, |o| o.report.flights);
    let names: Vec<&str> = params.iter().map(|p| p.name.as_str()).collect();
    let md = a.out.join("sweep.md");
    let csv = a.out.join("sweep.csv");
    let png = a.out.join("parallel_coordinates.png");
    let info = format!(
        "Budget {} per setting; evaluation: the dqn policy of each setting's final checkpoint, {} episodes on seeds \
         {}..{} ({} flights, the same scenarios for every setting); {} settings took {:.0} s with {} at a time.",
        budget_words(env_steps, minutes),
        a.eval_episodes,
        a.eval_seed,
        a.eval_seed + a.eval_episodes as u64 - 1,
        flights,
        settings.len(),
        start.elapsed().as_secs_f64(),
        jobs
    );
    fs::write(&md, markdown(&names, &ok, &info, &failed))
        .with_context(|| format!("writing {}", md.display()))?;
    fs::write(&csv, csv_table(&names, &ok)?)
        .with_context(|| format!("writing {}", csv.display()))?;
    if !ok.is_empty() {
        write_parallel(&png, &names, &ok)?;
    }
    println!("{}\n{}", md.display(), csv.display());
    if !ok.is_empty() {
        println!("{}", png.display());
    }
    if !failed.is_empty() {
        bail!(
            "{} of {} settings failed:\n  {}",
            failed.len(),
            settings.len(),
            failed.join("\n  ")
        );
    }
    Ok(())
}

fn budget_words(env_steps: u64, minutes: f64) -> String {
    match (env_steps, minutes > 0.0) {
        (0, _) => format!("{minutes} min"),
        (n, false) => format!("{n} env steps"),
        (n, true) => format!("{n} env steps or {minutes} min"),
    }
}

/// Trains one setting in a child process, then evaluates its final checkpoint here.
#[allow(clippy::too_many_arguments)]
fn run_setting(
    a: &SweepArgs,
    exe: &Path,
    runs_dir: &Path,
    logs_dir: &Path,
    k: usize,
    setting: &[(String, String)],
    env_steps: u64,
    minutes: f64,
) -> Result<Outcome> {
    let run = format!("sweep-{k:03}");
    let log_path = logs_dir.join(format!("{run}.log"));
    let log =
        File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let mut cmd = Command::new(exe);
    cmd.arg("train")
        .arg("--inline")
        .arg("--run")
        .arg(&run)
        .arg("--runs-dir")
        .arg(runs_dir);
    cmd.arg("--env-steps")
        .arg(env_steps.to_string())
        .arg("--minutes")
        .arg(minutes.to_string());
    // A swept seed is the setting's own; otherwise every setting shares one.
    if let Some(s) = a.seed.filter(|_| !setting.iter().any(|(n, _)| n == "seed")) {
        cmd.arg("--seed").arg(s.to_string());
    }
    if let Some(c) = &a.cfg.config {
        cmd.arg("--config").arg(c);
    }
    for s in &a.cfg.set {
        cmd.arg("--set").arg(s);
    }
    for (n, v) in setting {
        cmd.arg("--set").arg(format!("{n}={v}"));
    }
    cmd.stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    let t0 = Instant::now();
    let status = cmd
        .status()
        .with_context(|| format!("starting {} train", exe.display()))?;
    let train_s = t0.elapsed().as_secs_f64();
    if !status.success() {
        let text = fs::read_to_string(&log_path).unwrap_or_default();
        let tail: Vec<&str> = text
            .lines()
            .rev()
            .take(5)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        bail!(
            "training {run} exited with {status}; {}:\n    {}",
            log_path.display(),
            tail.join("\n    ")
        );
    }
    let dir = RunDir::at(runs_dir, &run);
    let cfg_path = dir.config();
    let cfg = RunConfig::load(Some(&cfg_path), &[])
        .with_context(|| format!("reading {}", cfg_path.display()))?;
    let ckpt = dir.checkpoints(usize::MAX).list().pop().with_context(|| {
        format!(
            "training {run} left no checkpoint in {}",
            dir.checkpoints_dir().display()
        )
    })?;
    // The sweep may vary the layout itself: fly each model in its own.
    let (mut pol, layout) = policies::make_for_model("dqn", Some(&ckpt), None)?;
    let mut cfg = cfg;
    cfg.sim.obs_layout = policies::layout_for(cfg.sim.obs_layout, [layout])?;
    let eps = evaluate(
        &cfg.sim,
        pol.as_mut(),
        a.eval_seed,
        a.eval_episodes,
        |_, _| {},
    )
    .with_context(|| format!("evaluating {run}"))?;
    let report = EvalReport::new(
        "dqn",
        a.eval_seed,
        cfg.sim.flights,
        MetricsSummary::from_episodes(&eps),
    );
    let json = dir.eval_report();
    fs::write(&json, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    Ok(Outcome {
        run,
        setting: setting.to_vec(),
        report,
        train_s,
    })
}
