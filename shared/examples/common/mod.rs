//! What the examples' command lines share: `POSITIONAL... [--set K=V ...]`, and the
//! configuration of a preset with those `--set`s on top.

// Compiled into each example on its own, and no example uses every method.
#![allow(dead_code)]

use airsep::run_config::RunConfig;

/// An example's arguments: the positional ones, then everything after `--set`.
pub struct Args {
    positional: Vec<String>,
    sets: Vec<String>,
}

impl Args {
    /// The process's arguments.
    pub fn from_env() -> Self {
        let mut positional: Vec<String> = std::env::args().skip(1).collect();
        let mut sets = Vec::new();
        if let Some(k) = positional.iter().position(|a| a == "--set") {
            sets = positional.split_off(k)[1..].to_vec();
        }
        Self { positional, sets }
    }

    /// Positional argument `k`, or `default`.
    pub fn get(&self, k: usize, default: &str) -> String {
        self.positional
            .get(k)
            .cloned()
            .unwrap_or_else(|| default.into())
    }

    /// The positional arguments from `k` on.
    pub fn rest(&self, k: usize) -> &[String] {
        self.positional.get(k..).unwrap_or(&[])
    }

    /// The first positional argument as an episode count, or `default`.
    pub fn episodes(&self, default: u64) -> u64 {
        self.positional
            .first()
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
    }

    /// The `--set`s given.
    pub fn sets(&self) -> &[String] {
        &self.sets
    }

    /// The configuration of `preset` with the `--set`s on top.
    pub fn config(&self, preset: &str) -> RunConfig {
        let mut all = airsep::preset::overrides(preset).expect("a preset name");
        all.extend(self.sets.iter().cloned());
        RunConfig::load(None, &all).expect("a valid configuration")
    }
}
