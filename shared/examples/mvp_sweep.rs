//! The look-ahead / margin sweep of `mvp` and `mvp_bs` (docs/results-realistic.md): at
//! each realistic density, LoS events per flight-hour and exits per flight for every
//! (`mvp_lookahead_s`, `mvp_margin`) pair, on the same seeds, and the best cell (fewest
//! LoS events per flight-hour, ties to fewer exits) per policy and density.
//!
//! `cargo run --release -p airsep --example mvp_sweep -- EPISODES [DENSITY...]`
//! (defaults: 30 episodes; densities 10, 25, 50), optionally `--lookaheads 120,600` and
//! `--margins 1.2,1.4` in place of the default grid (to look past its edge). Two threads,
//! one per half of the cells; every cell is its own simulator, so the output does not
//! depend on them.

use airsep::policy::{Named, Policy, by_name};
use airsep::run_config::RunConfig;
use airsep::sim::Env;

const LOOKAHEADS_S: [f64; 6] = [60.0, 120.0, 180.0, 300.0, 450.0, 600.0];
const MARGINS: [f64; 4] = [1.0, 1.05, 1.1, 1.2];
const POLICIES: [&str; 2] = ["mvp", "mvp_bs"];

/// One cell's totals over its episodes.
#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    events: u64,
    hours: f64,
    flights: u64,
    exited: u64,
    free: u32,
}

impl Cell {
    fn los_per_h(&self) -> f64 {
        self.events as f64 / self.hours
    }
    fn exits_per_flight(&self) -> f64 {
        self.exited as f64 / self.flights as f64
    }
}

fn rule(name: &str) -> Box<dyn Policy + Send + Sync> {
    match by_name(name) {
        Some(Named::Rule(p)) => p,
        _ => panic!("{name} is no rule policy"),
    }
}

fn run_cell(density: u32, policy: &str, look_s: f64, margin: f64, episodes: u64) -> Cell {
    let mut sets = airsep::preset::overrides(&format!("realistic-{density}")).expect("preset");
    // Both policies' settings, so the preset's choice for either does not shadow the cell's.
    sets.push(format!("sim.mvp_lookahead_s={look_s:.1}"));
    sets.push(format!("sim.mvp_bs_lookahead_s={look_s:.1}"));
    sets.push(format!("sim.mvp_margin={margin}"));
    sets.push(format!("sim.mvp_bs_margin={margin}"));
    let cfg = RunConfig::load(None, &sets).expect("config");
    let mut env = Env::new(cfg.sim).expect("config");
    let mut p = rule(policy);
    let mut c = Cell::default();
    for seed in 1..=episodes {
        env.reset(seed).expect("scenario");
        airsep::eval::fly_episode(&mut env, p.as_mut(), |_, _| {});
        let s = env.traffic_stats();
        c.events += s.events.len() as u64;
        c.free += u32::from(s.events.is_empty());
        c.hours += s.flight_hours();
        c.flights += s.flights as u64;
        c.exited += s.exited as u64;
    }
    c
}

/// The values of `--flag V1,V2,...` taken out of `args`, or `default`.
fn list_flag(args: &mut Vec<String>, flag: &str, default: &[f64]) -> Vec<f64> {
    let Some(k) = args.iter().position(|a| a == flag) else {
        return default.to_vec();
    };
    let value = args.get(k + 1).cloned().unwrap_or_default();
    args.drain(k..(k + 2).min(args.len()));
    let list: Result<Vec<f64>, _> = value.split(',').map(str::parse).collect();
    match list {
        Ok(l) if !l.is_empty() && l.iter().all(|v| v.is_finite() && *v > 0.0) => l,
        _ => {
            eprintln!(
                "mvp_sweep: {flag} needs positive numbers separated by commas, got `{value}`"
            );
            std::process::exit(2);
        }
    }
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let lookaheads_s = list_flag(&mut args, "--lookaheads", &LOOKAHEADS_S);
    let margins = list_flag(&mut args, "--margins", &MARGINS);
    let episodes: u64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(30);
    let mut densities: Vec<u32> = args.iter().skip(1).filter_map(|s| s.parse().ok()).collect();
    if densities.is_empty() {
        densities = vec![10, 25, 50];
    }
    let mut cells = Vec::new();
    for &d in &densities {
        for p in POLICIES {
            for &l in &lookaheads_s {
                for &m in &margins {
                    cells.push((d, p, l, m));
                }
            }
        }
    }
    let results: Vec<Cell> = std::thread::scope(|s| {
        let halves: Vec<_> = (0..2)
            .map(|t| {
                let cells = &cells;
                s.spawn(move || {
                    let mut out = Vec::new();
                    for (k, &(d, p, l, m)) in cells.iter().enumerate().skip(t).step_by(2) {
                        let c = run_cell(d, p, l, m, episodes);
                        eprintln!(
                            "[{}/{}] realistic-{d} {p} {l} s x{m}: {:.3} LoS/h",
                            k + 1,
                            cells.len(),
                            c.los_per_h()
                        );
                        out.push((k, c));
                    }
                    out
                })
            })
            .collect();
        let mut all: Vec<(usize, Cell)> = halves
            .into_iter()
            .flat_map(|h| h.join().expect("sweep thread"))
            .collect();
        all.sort_by_key(|&(k, _)| k);
        all.into_iter().map(|(_, c)| c).collect()
    });
    println!("{episodes} episodes per cell, seeds 1..{episodes}");
    println!(
        "| density | policy | look-ahead s | margin | LoS / flight-h | conflict-free % | exited / flight |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (&(d, p, l, m), c) in cells.iter().zip(&results) {
        println!(
            "| {d} | {p} | {l:.0} | {m:.2} | {:.3} | {:.1} | {:.3} |",
            c.los_per_h(),
            100.0 * c.free as f64 / episodes as f64,
            c.exits_per_flight()
        );
    }
    println!("\nbest per density and policy (fewest LoS / flight-h, ties: fewer exits)");
    for &d in &densities {
        for p in POLICIES {
            let best = cells
                .iter()
                .zip(&results)
                .filter(|((cd, cp, ..), _)| *cd == d && *cp == p)
                .min_by(|(_, a), (_, b)| {
                    a.los_per_h()
                        .total_cmp(&b.los_per_h())
                        .then(a.exits_per_flight().total_cmp(&b.exits_per_flight()))
                })
                .expect("cells");
            let ((_, _, l, m), c) = best;
            println!(
                "realistic-{d} {p}: look-ahead {l:.0} s, margin {m:.2}: {:.3} LoS/h, {:.3} exits/flight",
                c.los_per_h(),
                c.exits_per_flight()
            );
        }
    }
}
