//! Paired evaluation (SPEC 7-8): policies flown on the same seeds, metric means, the
//! thesis-style comparison table and the JSON report of INTERFACES.

use serde::Serialize;

use crate::config::SimConfig;
use crate::metrics::{EpisodeMetrics, MetricsSummary};
use crate::policy::Policy;
use crate::sim::{Env, ScenarioError};

/// Flies the current episode of `env` to its end with `policy`; `on_step` sees the state
/// after each step together with the actions that led to it.
pub fn fly_episode(env: &mut Env, policy: &mut dyn Policy, mut on_step: impl FnMut(&Env, &[u8])) {
    let mut actions = vec![0u8; env.flights().len()];
    while !env.is_over() {
        policy.act(env, &mut actions);
        env.step(&actions);
        on_step(env, &actions);
    }
}

/// Flies `episodes` episodes on seeds `seed, seed+1, ...`; `progress` is told after each.
pub fn evaluate(
    cfg: &SimConfig,
    policy: &mut dyn Policy,
    seed: u64,
    episodes: usize,
    mut progress: impl FnMut(usize, &EpisodeMetrics),
) -> Result<Vec<EpisodeMetrics>, ScenarioError> {
    let mut env = Env::new(cfg.clone())?;
    let mut out = Vec::with_capacity(episodes);
    for e in 0..episodes {
        env.reset(seed.wrapping_add(e as u64))?;
        fly_episode(&mut env, policy, |_, _| {});
        out.push(env.metrics().clone());
        progress(e + 1, env.metrics());
    }
    Ok(out)
}

/// One policy's evaluation, in the JSON shape of INTERFACES.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Policy name.
    pub policy: String,
    /// Episodes flown.
    pub episodes: usize,
    /// First seed.
    pub seed: u64,
    /// Flights per episode.
    pub flights: usize,
    /// Metric means.
    pub metrics: ReportMetrics,
    /// Share of flight-steps per action, percent.
    pub actions_pct: Vec<f64>,
}

/// The metrics block of the JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct ReportMetrics {
    /// Conflict-free episodes, percent.
    pub success_rate_pct: f64,
    /// Mean episode reward.
    pub reward: f64,
    /// Mean pair-steps in conflict.
    pub simultaneous_conflicts: f64,
    /// Mean distinct pairs in conflict.
    pub aircraft_conflicts: f64,
    /// Mean minimum separation, NM.
    pub min_separation_nm: f64,
    /// Mean turns.
    pub turns: f64,
    /// Mean distance left, NM.
    pub distance_left_nm: f64,
    /// Mean extra distance, NM.
    pub extra_distance_nm: f64,
    /// Mean arrived flights.
    pub arrived: f64,
    /// Mean exited flights.
    pub exited: f64,
    /// Mean unfinished flights.
    pub unfinished: f64,
}

impl EvalReport {
    /// The report of `policy` from its summary.
    pub fn new(policy: &str, seed: u64, flights: usize, s: &MetricsSummary) -> Self {
        Self {
            policy: policy.to_string(),
            episodes: s.episodes,
            seed,
            flights,
            metrics: ReportMetrics {
                success_rate_pct: s.success_rate_pct,
                reward: s.reward,
                simultaneous_conflicts: s.simultaneous_conflicts,
                aircraft_conflicts: s.aircraft_conflicts,
                min_separation_nm: s.min_separation_nm,
                turns: s.turns,
                distance_left_nm: s.distance_left_nm,
                extra_distance_nm: s.extra_distance_nm,
                arrived: s.arrived,
                exited: s.exited,
                unfinished: s.unfinished,
            },
            actions_pct: s.actions_pct.to_vec(),
        }
    }

    fn rows(&self) -> [(&'static str, f64); 11] {
        let m = &self.metrics;
        [
            ("success rate (%)", m.success_rate_pct),
            ("reward", m.reward),
            ("simultaneous conflicts", m.simultaneous_conflicts),
            ("aircraft conflicts", m.aircraft_conflicts),
            ("min separation (NM)", m.min_separation_nm),
            ("turns", m.turns),
            ("distance left (NM)", m.distance_left_nm),
            ("extra distance (NM)", m.extra_distance_nm),
            ("arrived", m.arrived),
            ("exited", m.exited),
            ("unfinished", m.unfinished),
        ]
    }
}

/// The comparison table (thesis Table 4.4): a column per policy, each after the first
/// with its difference to the first, then the action distribution.
pub fn format_table(reports: &[EvalReport]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let Some(first) = reports.first() else {
        return s;
    };
    let _ = writeln!(
        s,
        "{} episodes, seeds {}..{}, {} flights",
        first.episodes,
        first.seed,
        first.seed + first.episodes as u64 - 1,
        first.flights
    );
    let _ = write!(s, "{:<24}", "metric");
    for (k, r) in reports.iter().enumerate() {
        let _ = write!(s, "{:>12}", r.policy);
        if k > 0 {
            let _ = write!(s, "{:>12}", format!("d({})", first.policy));
        }
    }
    s.push('\n');
    let base = first.rows();
    for (row, (name, v0)) in base.iter().enumerate() {
        let _ = write!(s, "{name:<24}{v0:>12.2}");
        for r in &reports[1..] {
            let v = r.rows()[row].1;
            let _ = write!(s, "{v:>12.2}{:>+12.2}", v - v0);
        }
        s.push('\n');
    }
    let _ = writeln!(s, "actions (% of flight-steps)");
    const NAMES: [&str; 10] = [
        "keep", "direct", "right 15", "right 30", "right 45", "left 15", "left 30", "left 45",
        "faster", "slower",
    ];
    for (a, name) in NAMES.iter().enumerate() {
        let _ = write!(s, "  {:<22}", format!("{a} {name}"));
        for (k, r) in reports.iter().enumerate() {
            let _ = write!(s, "{:>12.2}", r.actions_pct[a]);
            if k > 0 {
                let _ = write!(s, "{:>12}", "");
            }
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::none::NonePolicy;

    #[test]
    fn evaluation_is_paired_and_repeatable() {
        let cfg = SimConfig::default();
        let a = evaluate(&cfg, &mut NonePolicy, 5, 4, |_, _| {}).unwrap();
        let b = evaluate(&cfg, &mut NonePolicy, 5, 4, |_, _| {}).unwrap();
        assert_eq!(a, b);
        let s = MetricsSummary::from_episodes(&a);
        // Every flight is accounted for at the end of each episode.
        assert_eq!(s.arrived + s.exited + s.unfinished, 10.0);
        assert_eq!(s.actions_pct[0], 100.0);
        let r = EvalReport::new("none", 5, 10, &s);
        let t = format_table(&[r.clone(), r]);
        assert!(t.contains("success rate"));
        assert!(t.contains("d(none)"));
    }
}
