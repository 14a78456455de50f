//! `airsep-learner`: trains the shared DQN (inline or fed by actors) and hosts the
//! offline tools: `eval` (paired evaluation of policies) and `simulate` (one episode,
//! scenario and trace files).

mod eval_cmd;
mod policies;
mod progress;
mod reporter;
mod run_dir;
mod simulate_cmd;
mod train_cmd;
mod train_ipc;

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
    Train(train_cmd::TrainArgs),
    /// Fly policies on identical scenarios (seeds S, S+1, ...) and print the metrics table.
    Eval(eval_cmd::EvalArgs),
    /// Fly one episode; write its scenario and a per-step trace.
    Simulate(simulate_cmd::SimulateArgs),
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
}

impl ConfigArgs {
    /// The configuration these flags select, with extra overrides applied last.
    pub fn load(&self, extra: &[String]) -> anyhow::Result<airsep::run_config::RunConfig> {
        let mut sets = self.set.clone();
        sets.extend_from_slice(extra);
        Ok(airsep::run_config::RunConfig::load(self.config.as_deref(), &sets)?)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => train_cmd::run(a),
        Command::Eval(a) => eval_cmd::run(a),
        Command::Simulate(a) => simulate_cmd::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
