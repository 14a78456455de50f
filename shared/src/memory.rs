//! The memory a run's configuration needs, computed before anything is allocated, so an
//! impossible configuration (a replay of billions of records, a network of billions of
//! parameters) is refused with the figure instead of aborting in the allocator.

use thiserror::Error;

use crate::run_config::RunConfig;

/// Share of the machine's physical memory a run may plan to use by default.
pub const DEFAULT_MEMORY_FRACTION: f64 = 0.8;

/// Bytes of one replay slot beyond its two observations: action, reward, done, horizon.
const REPLAY_SLOT_FIXED_BYTES: u128 = 1 + 4 + 1 + 1;
/// Bytes per slot of the prioritised sum and max trees (two f64 trees of about two
/// nodes per leaf, leaves rounded up to a power of two).
const PRIORITY_BYTES_PER_LEAF: u128 = 2 * 2 * 8;
/// f32 copies of the parameters the learner holds: online, target, Adam's two moments,
/// gradients, and the copy published to the actors.
const PARAM_COPIES: u128 = 6;

/// What a configuration needs, in bytes, part by part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryNeed {
    /// Replay buffer records (and priority trees when prioritised).
    pub replay_bytes: u128,
    /// Bytes of one replay record.
    pub record_bytes: u128,
    /// Network parameters of the trained network.
    pub params: u128,
    /// Parameter copies and the learn step's activations.
    pub network_bytes: u128,
    /// A checkpoint's encoded bytes, held while it is written or read.
    pub checkpoint_bytes: u128,
    /// Everything: what the learner holds at its peak.
    pub total_bytes: u128,
}

/// A configuration that needs more memory than the limit.
#[derive(Debug, Error, PartialEq, Eq)]
#[error(
    "the configuration needs about {} (replay: {} records x {} B = {}; network: {} parameters x {} copies = {}; checkpoint buffer {}), more than the limit of {} ({})",
    bytes(need.total_bytes),
    capacity,
    need.record_bytes,
    bytes(need.replay_bytes),
    need.params,
    PARAM_COPIES,
    bytes(need.network_bytes),
    bytes(need.checkpoint_bytes),
    bytes(u128::from(*limit)),
    limit_origin
)]
pub struct MemoryError {
    /// The need.
    pub need: Box<MemoryNeed>,
    /// `dqn.replay_capacity`.
    pub capacity: usize,
    /// The limit, bytes.
    pub limit: u64,
    /// Where the limit comes from, in words.
    pub limit_origin: String,
}

/// A byte count in words (`1.2 GB`).
pub fn bytes(n: u128) -> String {
    let units = ["B", "KB", "MB", "GB", "TB", "PB", "EB"];
    let mut v = n as f64;
    let mut k = 0;
    while v >= 1024.0 && k + 1 < units.len() {
        v /= 1024.0;
        k += 1;
    }
    if k == 0 {
        format!("{n} B")
    } else {
        format!("{v:.1} {}", units[k])
    }
}

impl MemoryNeed {
    /// The learner's memory for `cfg`, from its replay capacity, observation size,
    /// network shape and batch size (exact for replay and parameters, an upper bound
    /// for the rest). Computed in u128 so no configuration overflows it.
    pub fn of(cfg: &RunConfig) -> Self {
        let d = &cfg.dqn;
        let obs = cfg.obs_layout().dim() as u128;
        let mut record_bytes = 2 * 4 * obs + REPLAY_SLOT_FIXED_BYTES;
        if d.prioritized {
            record_bytes += PRIORITY_BYTES_PER_LEAF;
        }
        let replay_bytes = record_bytes * d.replay_capacity as u128;
        let sizes = d.train_layer_sizes(cfg.obs_layout().dim(), crate::policy::NUM_ACTIONS);
        let params: u128 = sizes
            .windows(2)
            .map(|w| w[0] as u128 * w[1] as u128 + w[1] as u128)
            .sum();
        // Forward and backward activations of one minibatch, online and target nets.
        let activations: u128 =
            4 * 4 * d.batch_size as u128 * sizes.iter().map(|&s| s as u128).sum::<u128>();
        let network_bytes = PARAM_COPIES * 4 * params + activations;
        // A checkpoint holds the replay and the networks once more while it is encoded.
        let checkpoint_bytes = replay_bytes + 4 * 4 * params;
        Self {
            replay_bytes,
            record_bytes,
            params,
            network_bytes,
            checkpoint_bytes,
            total_bytes: replay_bytes + network_bytes + checkpoint_bytes,
        }
    }

    /// Refuses when the need exceeds `limit` bytes (`limit_origin` says where the limit
    /// comes from, for the message).
    pub fn check(
        self,
        cfg: &RunConfig,
        limit: u64,
        limit_origin: &str,
    ) -> Result<Self, MemoryError> {
        if self.total_bytes > u128::from(limit) {
            return Err(MemoryError {
                need: Box::new(self),
                capacity: cfg.dqn.replay_capacity,
                limit,
                limit_origin: limit_origin.to_string(),
            });
        }
        Ok(self)
    }
}

/// The machine's physical memory (`MemTotal` of `/proc/meminfo`), if readable.
pub fn machine_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kb.checked_mul(1024)
}

/// The default limit: [`DEFAULT_MEMORY_FRACTION`] of the machine's memory, with where it
/// comes from in words; `None` when the machine's memory is unknown.
pub fn default_limit() -> Option<(u64, String)> {
    let total = machine_memory_bytes()?;
    let limit = (total as f64 * DEFAULT_MEMORY_FRACTION) as u64;
    Some((
        limit,
        format!(
            "{:.0}% of this machine's {} MemTotal",
            DEFAULT_MEMORY_FRACTION * 100.0,
            bytes(u128::from(total))
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_configuration_is_small_and_impossible_ones_are_refused_with_the_figure() {
        let cfg = RunConfig::default();
        let need = MemoryNeed::of(&cfg);
        // 10,000 records of two 35-float observations and 7 bytes.
        assert_eq!(need.record_bytes, 2 * 4 * 35 + 7);
        assert_eq!(need.replay_bytes, 10_000 * 287);
        assert!(need.total_bytes < 64 << 20, "{}", bytes(need.total_bytes));
        need.check(&cfg, 1 << 30, "1 GB").unwrap();

        let mut huge = cfg.clone();
        huge.dqn.replay_capacity = 4_000_000_000;
        let e = MemoryNeed::of(&huge)
            .check(&huge, 16 << 30, "a test limit")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("4000000000 records x 287 B") && e.contains("16.0 GB"),
            "{e}"
        );

        let mut wide = cfg;
        wide.dqn.hidden_sizes = vec![100_000, 100_000];
        let need = MemoryNeed::of(&wide);
        assert!(need.params > 10_000_000_000, "{}", need.params);
        let e = need
            .check(&wide, 16 << 30, "a test limit")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("parameters") && e.contains("a test limit"),
            "{e}"
        );
    }

    #[test]
    fn byte_counts_read_as_words() {
        assert_eq!(bytes(512), "512 B");
        assert_eq!(bytes(3 << 20), "3.0 MB");
        assert_eq!(bytes(u128::MAX).split(' ').nth(1), Some("EB"));
    }
}
