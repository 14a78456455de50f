//! Generalisation to sector shapes (docs/results-dense.md, "Other sector shapes and sizes"):
//! each scenario of the preset stretched by `a` east-west and `1/a` north-south, so its
//! area (and the density of its initial traffic) is kept and its aspect ratio grows by a^2.
//! Targets, entries and the sector move with the stretch; initial flights the stretch
//! brings within the spawn separation of another are dropped, and each flight starts on
//! the direct track to its stretched target. Every policy flies the same scenarios.
//!
//! `cargo run --release -p airsep --example sector_shapes -- EPISODES PRESET A1,A2,.. [MODEL]`
//! (defaults: 200 episodes, realistic-25, stretches 1,1.5,2; the model shipped for
//! realistic presets).

mod common;

use std::path::Path;

use airsep::checkpoint::load_policy_with_levers;
use airsep::geometry::{Vec2, bearing_rad};
use airsep::policy::dqn::DqnPolicy;
use airsep::policy::{Named, Policy, by_name};
use airsep::sim::airspace::Airspace;
use airsep::sim::{Env, Scenario};

/// `s` stretched by `a` along x and `1 / a` along y about its bounding box's centre.
fn stretched(s: &Scenario, a: f64, spawn_sep_m: f64) -> Scenario {
    let (lo, hi) = s.airspace.bounds();
    let c = (lo + hi) * 0.5;
    let map = |p: Vec2| Vec2 {
        x: c.x + (p.x - c.x) * a,
        y: c.y + (p.y - c.y) / a,
    };
    let airspace = Airspace::from_vertices(s.airspace.vertices().iter().map(|&v| map(v)).collect())
        .expect("a stretched convex polygon is convex");
    let mut flights: Vec<_> = Vec::with_capacity(s.flights.len());
    for f in &s.flights {
        let mut g = *f;
        g.position = map(f.position);
        g.target = map(f.target);
        g.track_rad = bearing_rad(g.position, g.target);
        let crowded = g.entry_step == 0
            && flights.iter().any(|h: &airsep::sim::FlightInit| {
                h.entry_step == 0 && (h.position - g.position).norm() < spawn_sep_m
            });
        if !crowded {
            flights.push(g);
        }
    }
    Scenario {
        airspace,
        flights,
        noise_seed: s.noise_seed,
    }
}

fn main() {
    let args = common::Args::from_env();
    let episodes = args.episodes(200);
    let preset = args.get(1, "realistic-25");
    let stretches: Vec<f64> = args
        .get(2, "1,1.5,2")
        .split(',')
        .map(|a| a.parse().expect("stretch factor"))
        .collect();
    let model = args.get(3, "models/airsep-dqn-realistic-25.bin");
    let cfg = args.config(&preset);
    let loaded = load_policy_with_levers(Path::new(&model)).expect("a model file");
    let mut sim = cfg.sim.clone();
    sim.obs_layout = loaded.layout;
    let spawn_m = sim.spawn_separation_nm * 1852.0;
    println!("{preset}, {episodes} episodes, model {model}");
    println!(
        "| stretch (aspect x) | policy | flights on average | LoS / flight-h | events | severity | arrived / flight | exited / flight | extra NM / arrival | turns / flight-h |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let policies = ["mvp", "mvp_bs", "mvp_bs_veto", "mvp_bs_arc", "dqn"];
    let cases: Vec<(f64, &str)> = stretches
        .iter()
        .flat_map(|&a| policies.iter().map(move |&p| (a, p)))
        .collect();
    let rows: Vec<String> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(a, name)| {
                let (sim, loaded) = (&sim, &loaded);
                s.spawn(move || {
                    let mut p: Box<dyn Policy> = match by_name(name).expect("a policy") {
                        Named::Rule(r) => r,
                        Named::Dqn { .. } => Box::new(
                            DqnPolicy::new(loaded.net.clone(), loaded.layout.dim())
                                .expect("the model fits")
                                .with_levers(loaded.levers),
                        ),
                    };
                    let mut env = Env::new(sim.clone()).expect("config");
                    let mut eps = Vec::new();
                    let mut flight_steps = 0.0;
                    for seed in 1..=episodes {
                        let base = Scenario::generate(sim, seed).expect("scenario");
                        env.reset_to(&stretched(&base, a, spawn_m));
                        airsep::eval::fly_episode(&mut env, p.as_mut(), |e, _| {
                            flight_steps += e.flights().iter().filter(|f| f.is_active()).count()
                                as f64;
                        });
                        eps.push(*env.metrics());
                    }
                    let t = common::Traffic::of(&eps);
                    let steps = episodes as f64 * f64::from(sim.episode_steps());
                    format!(
                        "| {a} ({:.2}) | {name} | {:.1} | {:.3} | {} | {:.3} | {:.3} | {:.3} | {:.2} | {:.1} |",
                        a * a,
                        flight_steps / steps,
                        t.get("los_per_flight_hour"),
                        t.events,
                        t.get("los_severity"),
                        t.get("arrived_per_flight"),
                        t.get("exited_per_flight"),
                        t.get("extra_nm_per_flight"),
                        t.get("turns_per_flight_hour"),
                    )
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("case thread"))
            .collect()
    });
    for r in rows {
        println!("{r}");
    }
}
