//! `airsep-learner export`: the trained network of a checkpoint as a small `ModelFile`
//! (network, layout and provenance only), the form a model is shipped in (`models/`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use airsep::checkpoint::{self, Kind, ModelFile};
use airsep::training::TrainState;

/// Flags of `export`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// Checkpoint of `airsep-learner train` to export.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: PathBuf,
    /// Model file to write (e.g. models/airsep-dqn.bin).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Free-text provenance stored in the file (default: what the checkpoint says of itself).
    #[arg(long)]
    pub provenance: Option<String>,
}

/// Runs `export`.
pub fn run(a: ExportArgs) -> Result<()> {
    let s: TrainState = checkpoint::read(&a.checkpoint, Kind::Train)
        .with_context(|| format!("reading {}", a.checkpoint.display()))?;
    let provenance = a.provenance.unwrap_or_else(|| {
        format!(
            "exported from {} after {} env steps, {} learn steps, {} episodes, {:.0} s of training; config:\n{}",
            a.checkpoint.display(),
            s.env_steps,
            s.agent.learn_steps(),
            s.episodes,
            s.elapsed_s,
            s.config.to_toml()
        )
    });
    let m = ModelFile {
        layout: s.layout.clone(),
        net: s.agent.policy_net()?.into_owned(),
        provenance,
        levers: s.config.train.levers(),
    };
    let bytes = checkpoint::encode(Kind::Model, &m);
    checkpoint::write_atomic(&a.out, &bytes)
        .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "wrote {} ({} bytes): network {:?}, layout {}",
        a.out.display(),
        bytes.len(),
        m.net.sizes(),
        m.layout
    );
    Ok(())
}
