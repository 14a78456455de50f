//! What the commands that fly policies over many episodes share (`eval`, `curve`): the
//! episode, seed and thread flags, and one copy of a policy per worker thread.

use std::path::Path;

use anyhow::{Context, Result, bail};
use clap::Args;

use airsep::config::SimConfig;
use airsep::obs::ObsLayout;
use airsep::policy::Policy;

use crate::policies::NamedPolicy;

/// The episodes to fly and the workers that fly them.
#[derive(Args, Debug, Clone)]
pub struct EpisodeArgs {
    /// Episodes per policy.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// First scenario seed; episode k flies seed S+k.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads flying episodes (default: every core); the results are the same
    /// for any number.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
}

impl EpisodeArgs {
    /// The worker count (never more than the episodes), after checking the flags.
    pub fn workers(&self) -> Result<usize> {
        if self.episodes == 0 {
            bail!("--episodes: expected at least 1");
        }
        let t = match self.threads {
            Some(0) => bail!("--threads: expected at least 1"),
            Some(t) => t,
            None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        };
        Ok(t.min(self.episodes))
    }
}

/// Copies of one policy, one per worker thread.
pub type PolicyCopies = Vec<Box<dyn Policy + Send>>;

/// `workers` copies of the policy called `name` (a model from `checkpoint` for `dqn`,
/// read once, else the one shipped for `preset`), each checked against the simulator
/// `sim`, and the layout its model reads.
pub fn policy_copies(
    name: &str,
    checkpoint: Option<&Path>,
    preset: Option<&str>,
    workers: usize,
    sim: &SimConfig,
) -> Result<(PolicyCopies, Option<ObsLayout>)> {
    copies_of(&NamedPolicy::load(name, checkpoint, preset)?, workers, sim)
}

/// `workers` copies of `named`, each checked against the simulator `sim`, and the layout
/// its model reads.
pub fn copies_of(
    named: &NamedPolicy,
    workers: usize,
    sim: &SimConfig,
) -> Result<(PolicyCopies, Option<ObsLayout>)> {
    let mut copies = Vec::with_capacity(workers);
    for _ in 0..workers {
        let p = named.build()?;
        p.check_config(sim).context("--policy")?;
        copies.push(p);
    }
    Ok((copies, named.layout()))
}
