//! `airsep-learner`: trains the shared DQN (inline or fed by actors) and hosts the
//! offline tools: `eval` (paired evaluation of policies) and `simulate` (one episode,
//! scenario and trace files).

mod curve_cmd;
mod episodes;
mod eval_cmd;
mod exit_code;
mod export_cmd;
mod plot_cmd;
mod plot_common;
mod plot_parallel;
mod plot_scene;
mod policies;
mod progress;
mod render_cmd;
mod render_scene;
mod rows;
mod run_dir;
mod simulate_cmd;
mod sweep_cmd;
mod tensorboard;
mod train;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

/// Trains and evaluates aircraft conflict-avoidance policies.
#[derive(Parser, Debug)]
#[command(name = "airsep-learner", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train the shared DQN until a budget (env steps or minutes) is spent.
    Train(train::TrainArgs),
    /// Fly policies on identical scenarios (seeds S, S+1, ...) and print the metrics table.
    Eval(eval_cmd::EvalArgs),
    /// Write a checkpoint's network as a small model file (the form shipped in models/).
    Export(export_cmd::ExportArgs),
    /// Fly one episode; write its scenario and a per-step trace.
    Simulate(simulate_cmd::SimulateArgs),
    /// Draw learning curves of one or more runs as PNG charts.
    Plot(plot_cmd::PlotArgs),
    /// Draw one episode: an SVG of one step or an animated GIF of all of them.
    Render(render_cmd::RenderArgs),
    /// Train and evaluate a grid of settings; write a results table and a parallel-coordinates plot.
    Sweep(sweep_cmd::SweepArgs),
    /// A run's learning curve: every checkpoint flown on a fixed validation set, beside the
    /// baselines, against training wall time.
    Curve(curve_cmd::CurveArgs),
    /// Write a TensorBoard event file from a run's metrics.csv and learner.csv.
    #[command(hide = true)]
    TbExport(tensorboard::TbExportArgs),
}

/// Configuration flags shared by the commands.
#[derive(Args, Debug, Clone, Default)]
pub struct ConfigArgs {
    /// TOML configuration file (sections [sim], [dqn], [train]; see config.toml of a run).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override any configuration value, e.g. --set sim.dt_s=2 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Named configuration (files under configs/): thesis, realistic-10, realistic-25,
    /// realistic-50, each optionally with +noise and/or +delay; --config and --set apply on top.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
}

impl ConfigArgs {
    /// Whether any of the flags was given (a command with a configuration of its own,
    /// such as a run's config.toml, uses that one otherwise).
    pub fn is_given(&self) -> bool {
        self.preset.is_some() || self.config.is_some() || !self.set.is_empty()
    }
    /// The configuration these flags select, with extra overrides applied last.
    pub fn load(&self, extra: &[String]) -> anyhow::Result<airsep::run_config::RunConfig> {
        let sets = [self.set.as_slice(), extra].concat();
        use airsep::preset::LoadError;
        // The inner errors themselves, which the exit codes are chosen by.
        airsep::preset::load(self.preset.as_deref(), self.config.as_deref(), &sets).map_err(|e| {
            match e {
                LoadError::Preset(p) => anyhow::Error::new(p),
                LoadError::Config(c) => anyhow::Error::new(c),
            }
        })
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval_cmd::run(a),
        Command::Export(a) => export_cmd::run(a),
        Command::Simulate(a) => simulate_cmd::run(a),
        Command::Plot(a) => plot_cmd::run(a),
        Command::Render(a) => render_cmd::run(a),
        Command::Sweep(a) => sweep_cmd::run(a),
        Command::Curve(a) => curve_cmd::run(a),
        Command::TbExport(a) => tensorboard::run_export(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(exit_code::of(&e))
        }
    }
}
