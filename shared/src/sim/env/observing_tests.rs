//! Steps that skip the observations (`Env::set_observing(false)`, as evaluation flies a
//! rule-based policy) fly the same episode: every other output keeps its bits.

use rand::Rng;

use super::*;
use crate::sim::action::NUM_ACTIONS;

/// Every observation route: the thesis scenario at 10 flights (the small pair search) and
/// 50 (the grid), each layout; realistic-25 with noise and delay; realistic-50 (its own
/// knn8 and thesis35), shortened to 20 minutes.
fn configs() -> Vec<(String, SimConfig)> {
    let mut out = Vec::new();
    for layout in [ObsLayout::Thesis35, ObsLayout::Boundary40, ObsLayout::Knn8] {
        for n in [10, 50] {
            let cfg = SimConfig {
                obs_layout: layout,
                exit_shield: n == 50,
                ..SimConfig::with_flights(n)
            };
            out.push((format!("thesis-{n} {}", layout.name()), cfg));
        }
    }
    for (preset, layout) in [
        ("realistic-25+noise+delay", None),
        ("realistic-50", None),
        ("realistic-50", Some(ObsLayout::Thesis35)),
    ] {
        let mut cfg = crate::preset::load(Some(preset), None, &[])
            .expect("a shipped preset")
            .sim;
        cfg.obs_layout = layout.unwrap_or(cfg.obs_layout);
        cfg.duration_min = Some(20.0);
        out.push((format!("{preset} {}", cfg.obs_layout.name()), cfg));
    }
    out
}

/// What a step leaves besides the observations, bit for bit (Debug output of f64
/// round-trips).
fn outputs(env: &Env) -> String {
    let n = env.flights().len();
    let per_flight: Vec<_> = (0..n)
        .map(|i| (env.acted(i), env.terminal(i), env.d_closest_m(i).to_bits()))
        .collect();
    let rewards: Vec<u32> = env.rewards().iter().map(|r| r.to_bits()).collect();
    format!(
        "{:?}",
        (
            env.flights(),
            env.seen_flights(),
            env.neighbour_pairs(),
            env.conflict_pairs(),
            rewards,
            env.flown_actions(),
            per_flight,
            env.metrics(),
            env.traffic_stats(),
        )
    )
}

#[test]
fn steps_without_observations_keep_every_other_bit() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for (name, cfg) in configs() {
        let bank = cfg.dynamics == Some(crate::config::Dynamics::Bank);
        let (mut a, mut b) = (Env::new(cfg.clone()).unwrap(), Env::new(cfg).unwrap());
        for seed in 0..2 {
            // b observes the first five steps, then none until a flight finishes: that
            // flight's last row is stale, and must read as zeros when b observes again.
            b.set_observing(true);
            a.reset(seed).unwrap();
            b.reset(seed).unwrap();
            let n = a.flights().len();
            let (mut actions, mut cmds) = (vec![0u8; n], vec![None; n]);
            // The step from which b observes again, for ten steps.
            let (mut step, mut back_on, mut finished_at_off) = (0, None, 0);
            while !a.is_over() {
                for (act, cmd) in actions.iter_mut().zip(&mut cmds) {
                    // Mostly keep, so that turns complete and flights cross.
                    *act = if rng.random_range(0..4) == 0 {
                        rng.random_range(0..NUM_ACTIONS as u8)
                    } else {
                        0
                    };
                    *cmd = (bank && rng.random_range(0..12) == 0).then(|| Command {
                        track_rad: rng.random_range(0.0..std::f64::consts::TAU),
                        speed_mps: rng.random_range(200.0..260.0),
                    });
                }
                let finished = a
                    .flights()
                    .iter()
                    .filter(|f| matches!(f.status, FlightStatus::Arrived | FlightStatus::Exited))
                    .count();
                if step == 5 {
                    b.set_observing(false);
                    finished_at_off = finished;
                }
                if step > 5 && back_on.is_none() && finished > finished_at_off {
                    b.set_observing(true);
                    back_on = Some(step);
                }
                a.step_commands(&actions, &cmds);
                b.step_commands(&actions, &cmds);
                assert_eq!(outputs(&a), outputs(&b), "{name}, seed {seed}, step {step}");
                if step < 5 {
                    assert_eq!(a.obs_all(), b.obs_all(), "{name}, seed {seed}, step {step}");
                }
                // Back on, b's observations are a's, zeros included for the flights
                // done while they were off.
                if let Some(s) = back_on.filter(|&s| step < s + 10) {
                    assert_eq!(a.obs_all(), b.obs_all(), "{name}, seed {seed}, step {step}");
                    if step + 1 == s + 10 {
                        b.set_observing(false);
                    }
                }
                step += 1;
            }
            assert!(b.is_over(), "{name}, seed {seed}");
            assert!(
                back_on.is_some(),
                "{name}, seed {seed}: no flight finished after step 5"
            );
        }
    }
}

#[test]
#[should_panic(expected = "observations were skipped")]
fn observations_skipped_are_not_read_as_current() {
    let mut env = Env::new(SimConfig::default()).unwrap();
    env.set_observing(false);
    env.reset(1).unwrap();
    env.step(&vec![0; env.flights().len()]);
    let _ = env.obs(0);
}
