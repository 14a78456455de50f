//! Simulator throughput: `env_steps_per_s` at 10 flights on one core (observation and
//! reward included), the cost per aircraft-step at 10, 50 and 200 flights at the same
//! density, and the same cost under the realistic-traffic presets with its ratio to the
//! thesis mode at 10 flights. Prints `name: value unit` lines; medians of repeated runs.
//! `realistic-50@thesis-density` flies realistic-50's mechanics at thesis-10's mean density
//! (its ratio to thesis-10 is what the mechanics cost; realistic-50's ratio over it, what
//! the density's pair work does).
//!
//! `AIRSEP_SIM_BENCH_ONLY=realistic-50` runs one case (`thesis-N` or a preset name) once,
//! for a profiler; `AIRSEP_SIM_BENCH_REPS` sets the repetitions (default 7). Both together
//! print that case's figure alone, a median (scripts/bench.sh measures thesis-10 so beside
//! a peer).
//! `AIRSEP_SIM_BENCH_HASH=1` prints instead a digest of every step's full output in each
//! mode (random actions and commands): equal digests before and after a speed change
//! show the simulator's results did not move by a single bit.

use std::time::Instant;

use airsep::config::SimConfig;
use airsep::obs::ObsLayout;
use airsep::sim::Env;
use airsep::sim::dynamics::Command;
use airsep::sim::scenario::Scenario;

/// Runs roughly `min_steps` steps; returns (steps, active aircraft-steps, seconds).
/// Episodes reset inside; flights that are done cost nothing, so the per-aircraft
/// figure counts only the flights that acted. `observe`: whether the steps write the
/// observations (off, as evaluation flies a rule-based policy).
fn run(n: usize, min_steps: u64, seed0: u64, observe: bool) -> (u64, u64, f64) {
    let mut env = Env::new(SimConfig::with_flights(n)).expect("valid config");
    env.set_observing(observe);
    let actions = vec![0u8; n];
    let mut seed = seed0;
    let mut steps = 0u64;
    let mut elapsed = 0.0;
    let mut flight_steps = 0u64;
    while steps < min_steps {
        env.reset(seed).expect("scenario");
        seed += 1;
        // Reset (scenario generation) is not a step: time the stepping only.
        let t = Instant::now();
        while !env.is_over() {
            env.step(&actions);
            steps += 1;
        }
        elapsed += t.elapsed().as_secs_f64();
        flight_steps += env.metrics().action_counts.iter().sum::<u64>();
        std::hint::black_box((env.rewards(), observe.then(|| env.obs_all())));
    }
    (steps, flight_steps, elapsed)
}

/// (steps per second, active aircraft-steps per second) of `run`.
fn rates(n: usize, min_steps: u64, seed0: u64, observe: bool) -> (f64, f64) {
    let (steps, flight_steps, elapsed) = run(n, min_steps, seed0, observe);
    (steps as f64 / elapsed, flight_steps as f64 / elapsed)
}

/// Thesis-10's mean density, flights per 10,000 NM^2: each seed's sector is a hull grown
/// until it covers the minimum area, so its area is measured over 200 seeds, once per run
/// (every repetition of the case reads the same value).
fn thesis_density() -> f64 {
    static DENSITY: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *DENSITY.get_or_init(|| {
        const SEEDS: u64 = 200;
        let cfg = SimConfig::with_flights(10);
        let nm2 = airsep::units::M_PER_NM * airsep::units::M_PER_NM;
        let area_nm2: f64 = (0..SEEDS)
            .map(|seed| {
                Scenario::generate(&cfg, seed)
                    .expect("a thesis scenario")
                    .airspace
                    .area_m2()
            })
            .sum::<f64>()
            / SEEDS as f64
            / nm2;
        cfg.flights as f64 * 10_000.0 / area_nm2
    })
}

/// Realistic traffic (`preset`, e.g. "realistic-50", optionally "realistic-50/knn8" or
/// "realistic-50@thesis-density"): (cost per active aircraft-step in ns, mean seconds per
/// 60-minute episode), flying `episodes` episodes with action 0. The observation layout is
/// thesis-10's (thesis35) unless the name gives one after a `/`: the presets' own knn8
/// (what their training reads) has a cost of its own, and a ratio to thesis-10 is to
/// measure the traffic, not a bigger observation; `/no-obs` writes no observation (as
/// evaluation flies a rule-based policy). After `@thesis-density` the preset flies at
/// thesis-10's density (`thesis_density`) instead of its own.
fn realistic(preset: &str, episodes: u64, seed0: u64) -> (f64, f64) {
    let (preset, density) = match preset.split_once('@') {
        Some((p, "thesis-density")) => (p, Some(thesis_density())),
        Some((_, d)) => panic!("unknown density {d:?}: only @thesis-density"),
        None => (preset, None),
    };
    let (preset, layout) = preset.split_once('/').unwrap_or((preset, "thesis35"));
    let observe = layout != NO_OBS;
    let layout = if observe { layout } else { "thesis35" };
    let mut cfg = airsep::preset::load(Some(preset), None, &[]).expect("a shipped preset");
    cfg.sim.obs_layout = ObsLayout::from_name(layout).expect("a layout name");
    if density.is_some() {
        cfg.sim.density = density;
    }
    let mut env = Env::new(cfg.sim.clone()).expect("valid config");
    env.set_observing(observe);
    let (mut elapsed, mut flight_steps) = (0.0, 0.0);
    for e in 0..episodes {
        env.reset(seed0 + e).expect("scenario");
        let actions = vec![0u8; env.flights().len()];
        let t = Instant::now();
        while !env.is_over() {
            env.step(&actions);
        }
        elapsed += t.elapsed().as_secs_f64();
        flight_steps += env.traffic_stats().flight_s / cfg.sim.dt_s;
        std::hint::black_box((env.rewards(), observe.then(|| env.obs_all())));
    }
    (1e9 * elapsed / flight_steps, elapsed / episodes as f64)
}

/// The case suffix for steps that write no observation: "realistic-50/no-obs", "thesis-10/no-obs".
const NO_OBS: &str = "no-obs";

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The figure's name for a preset: "realistic-50+noise" -> "realistic_50_noise",
/// "realistic-50/knn8" -> "realistic_50_knn8", "realistic-50@thesis-density" ->
/// "realistic_50_at_thesis_density".
fn tag(preset: &str) -> String {
    preset.replace('@', "_at_").replace(['-', '+', '/'], "_")
}

/// A seeded stream of draws for the digest's actions (splitmix64).
struct Draws(u64);

impl Draws {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// The digest of `episodes` episodes of `cfg` flown with random actions (and, when
/// `commands`, random continuous commands for a third of the flights): every step's
/// observations, rewards, flown actions, flight states, pairs and conflicts, then the
/// episode's metrics and traffic figures. Debug output of f64 round-trips, so any bit
/// that moves changes the digest.
fn digest(cfg: airsep::config::SimConfig, episodes: u64, commands: bool) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let mut env = Env::new(cfg).expect("valid config");
    let mut draws = Draws(7);
    for e in 0..episodes {
        env.reset(e).expect("scenario");
        let n = env.flights().len();
        let (mut actions, mut cmds) = (vec![0u8; n], vec![None; n]);
        while !env.is_over() {
            for (i, a) in actions.iter_mut().enumerate() {
                // Mostly keep, so that turns complete and flights cross.
                let r = draws.next();
                *a = if r.is_multiple_of(4) {
                    (r >> 8) as u8 % 9
                } else {
                    0
                };
                if commands {
                    cmds[i] = (r % 3 == 1 && (r >> 20).is_multiple_of(8)).then_some(Command {
                        track_rad: ((r >> 24) % 6283) as f64 * 1e-3,
                        speed_mps: 200.0 + ((r >> 40) % 60) as f64,
                    });
                }
            }
            if commands {
                env.step_commands(&actions, &cmds);
            } else {
                env.step(&actions);
            }
            for x in env.obs_all() {
                x.to_bits().hash(&mut h);
            }
            for x in env.rewards() {
                x.to_bits().hash(&mut h);
            }
            env.flown_actions().hash(&mut h);
            format!("{:?}", env.flights()).hash(&mut h);
            format!("{:?}", env.seen_flights()).hash(&mut h);
            format!("{:?}", env.neighbour_pairs()).hash(&mut h);
            env.conflict_pairs().hash(&mut h);
            for i in 0..n {
                (env.acted(i), env.terminal(i), env.d_closest_m(i).to_bits()).hash(&mut h);
            }
        }
        format!("{:?}", env.metrics()).hash(&mut h);
        format!("{:?}", env.traffic_stats()).hash(&mut h);
    }
    h.finish()
}

/// Prints the digest of every mode the simulator has (`AIRSEP_SIM_BENCH_HASH`).
fn digests() {
    let layouts = [ObsLayout::Thesis35, ObsLayout::Boundary40, ObsLayout::Knn8];
    for n in [10usize, 50, 200] {
        for layout in layouts {
            let mut cfg = airsep::config::SimConfig::with_flights(n);
            cfg.obs_layout = layout;
            cfg.exit_shield = n == 50;
            let eps = if n == 200 { 2 } else { 5 };
            println!(
                "digest_thesis_{n}_{}: {:016x}",
                layout.name(),
                digest(cfg, eps, false)
            );
        }
    }
    for preset in [
        "realistic-10",
        "realistic-25+noise+delay",
        "realistic-50",
        "realistic-50+noise",
        "realistic-50+delay",
    ] {
        for layout in layouts {
            for commands in [false, true] {
                let rc = airsep::preset::load(Some(preset), None, &[]).expect("a shipped preset");
                let mut cfg = rc.sim.clone();
                cfg.obs_layout = layout;
                cfg.exit_shield = commands;
                println!(
                    "digest_{}_{}_{}: {:016x}",
                    tag(preset),
                    layout.name(),
                    if commands { "cmd" } else { "act" },
                    digest(cfg, 2, commands)
                );
            }
        }
    }
}

fn main() {
    if std::env::var_os("AIRSEP_SIM_BENCH_HASH").is_some() {
        digests();
        return;
    }
    let given_reps: Option<u64> = std::env::var("AIRSEP_SIM_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok());
    let reps = given_reps.unwrap_or(7);
    if let Ok(only) = std::env::var("AIRSEP_SIM_BENCH_ONLY") {
        // Without AIRSEP_SIM_BENCH_REPS, one short repetition for callgrind / perf, with
        // the aircraft-steps it flew (what a profile's counts divide by); with it, the
        // case's median over that many full-length repetitions.
        let profile = given_reps.is_none();
        let (thesis, observe) = match only.strip_suffix(NO_OBS) {
            Some(t) if only.starts_with("thesis-") => (t.trim_end_matches('/'), false),
            _ => (only.as_str(), true),
        };
        let thesis_n: Option<usize> = thesis
            .strip_prefix("thesis-")
            .map(|n| n.parse().expect("AIRSEP_SIM_BENCH_ONLY=thesis-N[/no-obs]"));
        // (ns per aircraft-step, aircraft-steps) of repetition k.
        let rep = |k: u64| match thesis_n {
            Some(n) => {
                let budget = if profile { 400_000 } else { 4_000_000 } / n as u64;
                let (_, flight_steps, elapsed) = run(n, budget, k * 1000, observe);
                let steps = flight_steps as f64;
                (1e9 * elapsed / steps, steps)
            }
            None => {
                let (ns, ep_s) = realistic(&only, if profile { 1 } else { 4 }, k * 100);
                (ns, 1e9 * ep_s / ns)
            }
        };
        let runs: Vec<(f64, f64)> = (0..given_reps.unwrap_or(1)).map(rep).collect();
        let name = thesis_n.map_or_else(|| tag(&only), |n| format!("n{n}"));
        let name = if observe {
            name
        } else {
            format!("{name}_no_obs")
        };
        let ns = median(runs.iter().map(|r| r.0).collect());
        println!("aircraft_step_cost_{name}: {ns:.1} ns");
        if profile {
            println!("aircraft_steps: {:.0}", runs[0].1);
        }
        return;
    }
    // Every ratio pairs a repetition of its case with a thesis-10 repetition run just
    // before it, and is the median of those per-pair ratios: these machines' speed drifts
    // by 2x within a minute, which a ratio of two medians measured seconds apart (the
    // cases one after another) takes in full, and a pair a fraction of a second apart
    // mostly does not.
    let presets = [
        "realistic-10",
        "realistic-25",
        "realistic-50",
        "realistic-50+noise",
        "realistic-50/knn8",
        "realistic-50@thesis-density",
        "realistic-50/no-obs",
    ];
    let (mut steps_10, mut thesis) = (Vec::new(), vec![Vec::new(); 3]);
    let mut thesis_no_obs = Vec::new();
    let mut ratio_200 = Vec::new();
    let mut real = vec![Vec::new(); presets.len()];
    let ns_10 = |k: u64, observe: bool| {
        let (steps, flights) = rates(10, 400_000, k * 1000, observe);
        (steps, 1e9 / flights)
    };
    for k in 0..reps {
        let (steps, ns10) = ns_10(k, true);
        steps_10.push(steps);
        thesis[0].push(ns10);
        for (m, n) in [(1, 50usize), (2, 200)] {
            thesis[m].push(1e9 / rates(n, 4_000_000 / n as u64, k * 1000, true).1);
        }
        ratio_200.push(thesis[2][k as usize] / ns10);
        // Realistic traffic: bank turns, continuous entries, 60 simulated minutes.
        for (p, preset) in presets.iter().enumerate() {
            // A case without observations is paired with thesis-10 without them.
            let observe = !preset.ends_with(NO_OBS);
            let (_, ns10) = ns_10(k, observe);
            if !observe {
                thesis_no_obs.push(ns10);
            }
            let (ns, ep_s) = realistic(preset, 4, k * 100);
            real[p].push((ns, ep_s, ns / ns10));
        }
    }
    println!("env_steps_per_s: {:.0} steps/s", median(steps_10));
    for (n, ns) in [10, 50, 200].iter().zip(thesis) {
        println!("aircraft_step_cost_n{n}: {:.1} ns", median(ns));
    }
    println!(
        "aircraft_step_cost_ratio_200_vs_10: {:.2} x",
        median(ratio_200)
    );
    println!(
        "aircraft_step_cost_n10_no_obs: {:.1} ns",
        median(thesis_no_obs)
    );
    for (preset, runs) in presets.iter().zip(real) {
        let tag = tag(preset);
        let pick = |f: fn(&(f64, f64, f64)) -> f64| median(runs.iter().map(f).collect());
        println!("aircraft_step_cost_{tag}: {:.1} ns", pick(|r| r.0));
        println!("episode_60min_s_{tag}: {:.4} s", pick(|r| r.1));
        // A case without observations is paired with thesis-10 without them.
        let vs = if preset.ends_with(NO_OBS) {
            "thesis_n10_no_obs"
        } else {
            "thesis_n10"
        };
        println!(
            "aircraft_step_cost_ratio_{tag}_vs_{vs}: {:.2} x",
            pick(|r| r.2)
        );
    }
}
