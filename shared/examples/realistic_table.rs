//! The realistic-traffic baseline table (docs/results-realistic.md): none / roa / mvp /
//! mvp_bs / mvp_bs_veto / mvp_bs_arc on the same seeds at each preset, with the
//! loss-of-separation figures the simulator accumulates (`Env::traffic_stats`) and DEP
//! against `none` on the same scenario.
//!
//! `cargo run --release -p airsep --example realistic_table -- EPISODES PRESET...`
//! (defaults: 100 episodes; realistic-10/25/50, each plain, +noise and +delay). Extra
//! `--set`-style overrides after `--set`, e.g. `--set sim.mvp_lookahead_s=120`. Two
//! threads, one per half of the presets; the rows do not depend on them.
//! `AIRSEP_TABLE_POLICIES=mvp_bs_veto` flies only those (and `none`, which DEP is
//! measured against), to add a policy's rows to the table without flying the others again.

mod common;

use airsep::policy::{Named, Policy, by_name};
use airsep::sim::{Env, LosEvent, los};

/// The columns of the table, by `policy::by_name`; `none` first (the DEP reference).
const POLICIES: [&str; 6] = ["none", "roa", "mvp", "mvp_bs", "mvp_bs_veto", "mvp_bs_arc"];

#[derive(Default)]
struct Totals {
    episodes: u32,
    free: u32,
    events: u64,
    new_vs_none: u64,
    none_events: u64,
    severity: f64,
    hours: f64,
    resp_hours: f64,
    flights: u64,
    arrived: u64,
    resp_arrived: u64,
    exited: u64,
    extra_nm: f64,
    turns: u64,
}

fn fly(env: &mut Env, p: &mut dyn Policy, seed: u64) -> Vec<LosEvent> {
    env.reset(seed).expect("scenario");
    airsep::eval::fly_episode(env, p, |_, _| {});
    env.traffic_stats().events.clone()
}

fn rule(name: &str) -> Box<dyn Policy + Send + Sync> {
    match by_name(name) {
        Some(Named::Rule(p)) => p,
        _ => panic!("{name} is no rule policy"),
    }
}

fn main() {
    let args = common::Args::from_env();
    let episodes = args.episodes(100);
    let mut presets: Vec<String> = args.rest(1).to_vec();
    if presets.is_empty() {
        for d in [10, 25, 50] {
            for m in ["", "+noise", "+delay"] {
                presets.push(format!("realistic-{d}{m}"));
            }
        }
    }
    println!(
        "| preset | policy | LoS / flight-h | conflict-free % | severity | DEP | arrived / flight | exited / flight | extra NM / arrived | turns / flight-h |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let rows: Vec<(usize, String)> = std::thread::scope(|s| {
        let halves: Vec<_> = (0..2)
            .map(|t| {
                let (presets, args) = (&presets, &args);
                s.spawn(move || {
                    presets
                        .iter()
                        .enumerate()
                        .skip(t)
                        .step_by(2)
                        .map(|(k, p)| {
                            let rows = preset_rows(p, args, episodes);
                            eprintln!("{p} done");
                            (k, rows)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        halves
            .into_iter()
            .flat_map(|h| h.join().expect("table thread"))
            .collect()
    });
    let mut rows = rows;
    rows.sort_by_key(|&(k, _)| k);
    for (_, r) in rows {
        print!("{r}");
    }
}

/// The table rows of one preset, one per policy.
fn preset_rows(preset: &str, args: &common::Args, episodes: u64) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    {
        let cfg = args.config(preset);
        let d_min_m = cfg.sim.min_separation_nm * 1852.0;
        let mut env = Env::new(cfg.sim.clone()).expect("config");
        let chosen = std::env::var("AIRSEP_TABLE_POLICIES").ok();
        let names: Vec<&str> = match &chosen {
            Some(list) => std::iter::once("none")
                .chain(list.split(',').filter(|n| *n != "none"))
                .collect(),
            None => POLICIES.to_vec(),
        };
        let mut policies: Vec<_> = names.iter().map(|n| rule(n)).collect();
        let mut totals: Vec<Totals> = names.iter().map(|_| Totals::default()).collect();
        for e in 0..episodes {
            let seed = 1 + e;
            // `none` flies first: its events are every other column's DEP reference.
            let mut none_events = Vec::new();
            for (k, (t, p)) in totals.iter_mut().zip(policies.iter_mut()).enumerate() {
                let events = fly(&mut env, p.as_mut(), seed);
                if k == 0 {
                    none_events.clone_from(&events);
                }
                let s = env.traffic_stats();
                t.episodes += 1;
                t.free += u32::from(events.is_empty());
                t.events += events.len() as u64;
                t.new_vs_none += los::new_events(&events, &none_events) as u64;
                t.none_events += none_events.len() as u64;
                t.severity += s.severity_sum(d_min_m);
                t.hours += s.flight_hours();
                t.resp_hours += s.responding_flight_s / 3600.0;
                t.flights += s.flights as u64;
                t.arrived += s.arrived_all as u64;
                t.resp_arrived += s.arrived as u64;
                t.exited += s.exited as u64;
                t.extra_nm += s.extra_nm;
                t.turns += s.turns;
            }
        }
        for (name, t) in names.iter().zip(&totals) {
            let _ = writeln!(
                out,
                "| {preset} | {name} | {:.3} | {:.1} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} |",
                t.events as f64 / t.hours,
                100.0 * t.free as f64 / t.episodes as f64,
                if t.events > 0 {
                    t.severity / t.events as f64
                } else {
                    0.0
                },
                if t.none_events > 0 {
                    t.new_vs_none as f64 / t.none_events as f64
                } else {
                    0.0
                },
                t.arrived as f64 / t.flights as f64,
                t.exited as f64 / t.flights as f64,
                // No flown path is shorter than its straight line; a negative mean is the
                // arcs' rounding (it printed as -0.00 for `none`).
                (t.extra_nm / (t.resp_arrived.max(1)) as f64).max(0.0),
                t.turns as f64 / t.resp_hours.max(1e-9),
            );
        }
    }
    out
}
