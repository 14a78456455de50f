//! Simulator throughput: `env_steps_per_s` at 10 flights on one core (observation and
//! reward included), and the cost per aircraft-step at 10, 50 and 200 flights at the
//! same density. Prints `name: value unit` lines; medians of repeated runs.

use std::time::Instant;

use airsep::config::SimConfig;
use airsep::sim::Env;

/// Runs roughly `min_steps` steps; returns (steps per second, active aircraft-steps per
/// second). Episodes reset inside; flights that are done cost nothing, so the
/// per-aircraft figure counts only the flights that acted.
fn rates(n: usize, min_steps: u64, seed0: u64) -> (f64, f64) {
    let mut env = Env::new(SimConfig::with_flights(n)).expect("valid config");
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
        std::hint::black_box(env.obs_all());
    }
    (steps as f64 / elapsed, flight_steps as f64 / elapsed)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let reps = 7;
    let r10 = median((0..reps).map(|k| rates(10, 400_000, k * 1000).0).collect());
    println!("env_steps_per_s: {r10:.0} steps/s");
    let mut per_flight = Vec::new();
    for n in [10usize, 50, 200] {
        let budget = 4_000_000 / n as u64;
        let r = median((0..reps).map(|k| rates(n, budget, k * 1000).1).collect());
        let ns = 1e9 / r;
        per_flight.push(ns);
        println!("aircraft_step_cost_n{n}: {ns:.1} ns");
    }
    println!(
        "aircraft_step_cost_ratio_200_vs_10: {:.2} x",
        per_flight[2] / per_flight[0]
    );
}
