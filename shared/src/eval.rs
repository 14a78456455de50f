//! Paired evaluation (docs/model.md, Metrics): policies flown on the same seeds, their
//! summaries, the thesis-style comparison table and the JSON report of `eval --json`,
//! both drawn from [`crate::metrics::COLUMNS`].

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use serde::ser::{Serialize, SerializeMap, SerializeStruct, Serializer};

use crate::config::SimConfig;
use crate::metrics::{COLUMNS, EpisodeMetrics, MetricsSummary, Report};
use crate::policy::Policy;
use crate::sim::{Env, ScenarioError};

/// Flies the current episode of `env` to its end with `policy`; `on_step` sees the state
/// after each step together with the actions that led to it.
pub fn fly_episode(env: &mut Env, policy: &mut dyn Policy, mut on_step: impl FnMut(&Env, &[u8])) {
    let mut actions = vec![0u8; env.flights().len()];
    while !env.is_over() {
        policy.act(env, &mut actions);
        env.step_commands(&actions, policy.commands());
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
        let m = fly_paired(&mut env, policy, seed.wrapping_add(e as u64))?;
        out.push(m);
        progress(e + 1, &m);
    }
    Ok(out)
}

/// [`evaluate`] spread over one worker thread per entry of `policies` (copies of one
/// policy): every episode starts from its own seed and a policy forgets its flights at an
/// episode's first step, so the metrics, in seed order, are the same for any number of
/// copies. `progress` is told, on the calling thread, as episodes finish.
pub fn evaluate_parallel(
    cfg: &SimConfig,
    policies: &mut [Box<dyn Policy + Send>],
    seed: u64,
    episodes: usize,
    mut progress: impl FnMut(usize, &EpisodeMetrics),
) -> Result<Vec<EpisodeMetrics>, ScenarioError> {
    if policies.len() <= 1 {
        return match policies.first_mut() {
            Some(p) => evaluate(cfg, p.as_mut(), seed, episodes, progress),
            None => Ok(Vec::new()),
        };
    }
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<(usize, Result<EpisodeMetrics, ScenarioError>)>();
    std::thread::scope(|scope| {
        for policy in policies.iter_mut() {
            let (tx, next, failed) = (tx.clone(), &next, &failed);
            scope.spawn(move || {
                let mut env = match Env::new(cfg.clone()) {
                    Ok(env) => env,
                    Err(e) => {
                        failed.store(true, Ordering::Relaxed);
                        let _ = tx.send((0, Err(ScenarioError::from(e))));
                        return;
                    }
                };
                loop {
                    let e = next.fetch_add(1, Ordering::Relaxed);
                    if e >= episodes || failed.load(Ordering::Relaxed) {
                        return;
                    }
                    let m = fly_paired(&mut env, policy.as_mut(), seed.wrapping_add(e as u64));
                    failed.fetch_or(m.is_err(), Ordering::Relaxed);
                    if tx.send((e, m)).is_err() {
                        return;
                    }
                }
            });
        }
        drop(tx);
        let mut out: Vec<Option<EpisodeMetrics>> = vec![None; episodes];
        let mut done = 0;
        for (e, m) in rx {
            let m = m?;
            done += 1;
            progress(done, &m);
            out[e] = Some(m);
        }
        Ok(out.into_iter().flatten().collect())
    })
}

/// One episode of `policy` on seed `s`, with the DEP reference of `none` on the same
/// scenario (docs/model.md, Realistic traffic); `none` is its own reference. Neither
/// episode writes observations nobody reads: a rule-based policy's metrics are the same
/// with them, and at realistic densities they are most of the simulator's cost.
fn fly_paired(
    env: &mut Env,
    policy: &mut dyn Policy,
    s: u64,
) -> Result<EpisodeMetrics, ScenarioError> {
    let none_events = if policy.name() != "none" {
        env.set_observing(false);
        env.reset(s)?;
        fly_episode(env, &mut crate::policy::none::NonePolicy, |_, _| {});
        Some(env.traffic_stats().events.clone())
    } else {
        None
    };
    env.set_observing(policy.reads_observations());
    env.reset(s)?;
    fly_episode(env, policy, |_, _| {});
    let mut m = *env.metrics();
    let own = &env.traffic_stats().events;
    let reference = none_events.as_deref().unwrap_or(own);
    m.dep_new_events = crate::sim::los::new_events(own, reference) as u32;
    m.dep_none_events = reference.len() as u32;
    Ok(m)
}

/// One policy's evaluation; serialises to the JSON report of `eval --json`:
/// `policy`, `episodes`, `seed`, `flights`, a `metrics` object with one key per
/// [`Report::Thesis`] or [`Report::Extra`] column, and `actions_pct`.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    /// Policy name.
    pub policy: String,
    /// First seed.
    pub seed: u64,
    /// Flights per episode.
    pub flights: usize,
    /// The summary of the episodes flown.
    pub summary: MetricsSummary,
}

impl EvalReport {
    /// The report of `policy` from its summary.
    pub fn new(policy: &str, seed: u64, flights: usize, summary: MetricsSummary) -> Self {
        Self {
            policy: policy.to_string(),
            seed,
            flights,
            summary,
        }
    }

    /// Episodes flown.
    pub fn episodes(&self) -> usize {
        self.summary.episodes
    }

    /// Share of flight-steps per action, percent, in action order.
    pub fn actions_pct(&self) -> Vec<f64> {
        self.summary
            .of_kind(Report::ActionShare)
            .map(|(_, v)| v)
            .collect()
    }
}

/// The `metrics` object of the JSON report, keys in table order.
struct MetricsObject<'a>(&'a MetricsSummary);

impl Serialize for MetricsObject<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(None)?;
        for (c, v) in COLUMNS.iter().zip(self.0.values()) {
            if c.report.in_metrics_object() {
                map.serialize_entry(c.summary_name, v)?;
            }
        }
        map.end()
    }
}

impl Serialize for EvalReport {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("EvalReport", 6)?;
        st.serialize_field("policy", &self.policy)?;
        st.serialize_field("episodes", &self.episodes())?;
        st.serialize_field("seed", &self.seed)?;
        st.serialize_field("flights", &self.flights)?;
        st.serialize_field("metrics", &MetricsObject(&self.summary))?;
        st.serialize_field("actions_pct", &self.actions_pct())?;
        st.end()
    }
}

/// The comparison table (thesis Table 4.4): a column per policy, each after the first
/// with its difference to the first, a row per [`Report::Thesis`] column, then the action
/// distribution.
pub fn format_table(reports: &[EvalReport]) -> String {
    let traffic = reports
        .first()
        .map(|r| format!("{} flights", r.flights))
        .unwrap_or_default();
    format_table_with(reports, &traffic)
}

/// [`format_table`] with the header's description of the traffic given (`traffic`
/// replaces "N flights", which continuous traffic does not have).
pub fn format_table_with(reports: &[EvalReport], traffic: &str) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let Some(first) = reports.first() else {
        return s;
    };
    let _ = writeln!(
        s,
        "{} episodes, seeds {}..{}, {traffic}",
        first.episodes(),
        first.seed,
        first.seed + first.episodes() as u64 - 1,
    );
    let _ = write!(s, "{:<24}", "metric");
    for (k, r) in reports.iter().enumerate() {
        let _ = write!(s, "{:>12}", r.policy);
        if k > 0 {
            let _ = write!(s, "{:>12}", format!("d({})", first.policy));
        }
    }
    s.push('\n');
    let value = |r: &EvalReport, row: usize| r.summary.values()[row];
    for (row, c) in COLUMNS.iter().enumerate() {
        if c.report != Report::Thesis {
            continue;
        }
        let v0 = value(first, row);
        let _ = write!(s, "{:<24}{v0:>12.2}", c.label);
        for r in &reports[1..] {
            let v = value(r, row);
            let _ = write!(s, "{v:>12.2}{:>+12.2}", v - v0);
        }
        s.push('\n');
    }
    let _ = writeln!(s, "actions (% of flight-steps)");
    for (row, c) in COLUMNS.iter().enumerate() {
        if c.report != Report::ActionShare {
            continue;
        }
        let _ = write!(s, "  {:<22}", c.label);
        for (k, r) in reports.iter().enumerate() {
            let _ = write!(s, "{:>12.2}", value(r, row));
            if k > 0 {
                let _ = write!(s, "{:>12}", "");
            }
        }
        s.push('\n');
    }
    s
}

/// The realistic-traffic figures (`Report::Extra` columns) as a block printed after the
/// thesis table, one column per policy; `eval` prints it outside the thesis mode.
pub fn format_extra_table(reports: &[EvalReport]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    if reports.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "realistic-traffic metrics (ratios of totals over all episodes)"
    );
    for (row, c) in COLUMNS.iter().enumerate() {
        if c.report != Report::Extra {
            continue;
        }
        let _ = write!(s, "  {:<22}", c.label);
        for r in reports {
            let _ = write!(s, "{:>12.3}", r.summary.values()[row]);
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Column;
    use crate::policy::none::NonePolicy;

    #[test]
    fn evaluation_is_paired_and_repeatable() {
        let cfg = SimConfig::default();
        let a = evaluate(&cfg, &mut NonePolicy, 5, 4, |_, _| {}).unwrap();
        let b = evaluate(&cfg, &mut NonePolicy, 5, 4, |_, _| {}).unwrap();
        assert_eq!(a, b);
        let s = MetricsSummary::from_episodes(&a);
        // Every flight is accounted for at the end of each episode.
        let v = |n| s.value(n).unwrap();
        assert_eq!(v("arrived") + v("exited") + v("unfinished"), 10.0);
        let r = EvalReport::new("none", 5, 10, s);
        assert_eq!(r.actions_pct()[0], 100.0);
        let t = format_table(&[r.clone(), r]);
        assert!(t.contains("success rate"));
        assert!(t.contains("d(none)"));
    }

    /// A policy flown as if it read the observations: evaluation then writes them.
    struct Observing(Box<dyn Policy + Send + Sync>);

    impl Policy for Observing {
        fn name(&self) -> &str {
            self.0.name()
        }
        fn act(&mut self, env: &Env, actions: &mut [u8]) {
            // Read, as a learned policy would: a skipped observation would panic here.
            std::hint::black_box(env.obs_all());
            self.0.act(env, actions);
        }
        fn commands(&self) -> &[Option<crate::policy::Command>] {
            self.0.commands()
        }
    }

    /// Every rule-based policy says it reads no observation, and its evaluation (the
    /// `none` reference episodes included) is the same as with them written: thesis and
    /// realistic traffic with noise and delay, so every rule-based policy flies.
    #[test]
    fn rule_policies_evaluate_the_same_without_observations() {
        use crate::policy::{Named, POLICY_NAMES, by_name};
        let mut cfg = crate::preset::load(Some("realistic-25+noise+delay"), None, &[])
            .unwrap()
            .sim;
        cfg.duration_min = Some(15.0);
        for (cfg, bank) in [(SimConfig::default(), false), (cfg, true)] {
            for name in POLICY_NAMES {
                let rule = |n: &str| match by_name(n) {
                    Some(Named::Rule(p)) => Some(p),
                    _ => None,
                };
                let Some(p) = rule(name) else { continue };
                if p.check_config(&cfg).is_err() {
                    assert!(!bank, "{name} refuses a realistic preset");
                    continue;
                }
                assert!(!p.reads_observations(), "{name}");
                let without =
                    evaluate(&cfg, rule(name).unwrap().as_mut(), 3, 2, |_, _| {}).unwrap();
                let mut with = Observing(rule(name).unwrap());
                assert!(with.reads_observations());
                let with = evaluate(&cfg, &mut with, 3, 2, |_, _| {}).unwrap();
                assert_eq!(without, with, "{name}, bank dynamics {bank}");
            }
        }
    }

    /// Worker threads change how fast, not what: MVP (which holds resolutions across steps)
    /// in continuous traffic gives the same episodes, in seed order, over 1 or 3 copies.
    #[test]
    fn parallel_evaluation_gives_the_sequential_metrics_in_seed_order() {
        let sets = crate::preset::overrides("realistic-10").unwrap();
        let mut cfg = crate::run_config::RunConfig::load(None, &sets).unwrap().sim;
        cfg.duration_min = Some(10.0);
        let mut one = crate::policy::mvp::MvpPolicy::new();
        let seq = evaluate(&cfg, &mut one, 3, 5, |_, _| {}).unwrap();
        let mut copies: Vec<Box<dyn Policy + Send>> = (0..3)
            .map(|_| Box::new(crate::policy::mvp::MvpPolicy::new()) as Box<dyn Policy + Send>)
            .collect();
        let mut seen = 0;
        let par = evaluate_parallel(&cfg, &mut copies, 3, 5, |done, _| seen = done).unwrap();
        assert_eq!(seen, 5);
        assert_eq!(par, seq);
        assert!(
            seq.windows(2).any(|w| w[0] != w[1]),
            "episodes differ by seed"
        );
    }

    /// The JSON report and the table show what the column table says, by construction:
    /// each metrics-object column is a key, each thesis column a row, each action column
    /// an entry of `actions_pct` and a row; nothing else.
    #[test]
    fn report_and_table_follow_the_column_table() {
        let eps = evaluate(&SimConfig::default(), &mut NonePolicy, 1, 2, |_, _| {}).unwrap();
        let r = EvalReport::new("none", 1, 10, MetricsSummary::from_episodes(&eps));
        let json = serde_json::to_value(&r).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(
            keys,
            [
                "actions_pct",
                "episodes",
                "flights",
                "metrics",
                "policy",
                "seed"
            ]
        );
        let metrics = json["metrics"].as_object().unwrap();
        let want: Vec<&str> = COLUMNS
            .iter()
            .filter(|c| c.report.in_metrics_object())
            .map(|c| c.summary_name)
            .collect();
        assert_eq!(metrics.len(), want.len());
        for c in COLUMNS.iter().filter(|c| c.report.in_metrics_object()) {
            assert_eq!(
                metrics[c.summary_name].as_f64(),
                r.summary.value(c.summary_name),
                "{}",
                c.summary_name
            );
        }
        let shares = COLUMNS
            .iter()
            .filter(|c| c.report == Report::ActionShare)
            .count();
        assert_eq!(json["actions_pct"].as_array().unwrap().len(), shares);
        let table = format_table(std::slice::from_ref(&r));
        let rows: Vec<&str> = table.lines().skip(2).collect();
        let thesis: Vec<&Column> = COLUMNS
            .iter()
            .filter(|c| c.report == Report::Thesis)
            .collect();
        assert_eq!(rows.len(), thesis.len() + 1 + shares);
        for (line, c) in rows.iter().zip(&thesis) {
            assert!(line.starts_with(c.label), "{line} / {}", c.label);
        }
    }
}
