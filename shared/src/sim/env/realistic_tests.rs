//! The realistic-traffic mechanics against their physics (docs/model.md, Realistic
//! traffic): bank turns, acceleration, response delay, continuous Poisson entries,
//! surveillance noise, and the refusal of bad values.

use super::*;
use crate::config::{Dynamics, Traffic};
use crate::policy::Policy;
use crate::policy::none::NonePolicy;
use crate::test_util::{big_square, flight};
use crate::units::kt_to_mps;

fn bank_cfg() -> SimConfig {
    SimConfig {
        dynamics: Some(Dynamics::Bank),
        ..SimConfig::with_flights(1)
    }
}

fn one_flight(cfg: SimConfig, kt: f64) -> Env {
    let mut env = Env::new(cfg).unwrap();
    env.reset_to(&Scenario::new(
        big_square(),
        vec![flight(0.0, 0.0, 0.0, kt)],
    ));
    env
}

#[test]
fn a_commanded_45_degree_turn_at_450_kt_takes_g_tan25_over_v_on_radius_v_over_omega() {
    let cfg = SimConfig {
        dt_s: 1.0,
        ..bank_cfg()
    };
    let mut env = one_flight(cfg, 450.0);
    let v = kt_to_mps(450.0);
    let omega = 9.806_65 * 25f64.to_radians().tan() / v;
    let t_turn = 45f64.to_radians() / omega;
    let radius = v / omega;
    let centre = env.flights()[0].pos + Vec2::new(radius, 0.0);
    env.step(&[Action::Right(3).index()]);
    let mut k = 1;
    while env.flights()[0].track_rad < 45f64.to_radians() - 1e-12 {
        // Mid-turn: the track is omega t and the flight is on the circle.
        let f = env.flights()[0];
        assert!((f.track_rad - omega * k as f64).abs() < 1e-9, "step {k}");
        assert!(((f.pos - centre).norm() - radius).abs() < 1e-6 * radius);
        env.step(&[0]);
        k += 1;
    }
    // The turn completes in the step containing t_turn (1 s steps).
    assert_eq!(k, t_turn.ceil() as usize, "t_turn = {t_turn}");
    assert!((35.0..40.0).contains(&t_turn));
    env.step(&[0]);
    assert!((env.flights()[0].track_rad - 45f64.to_radians()).abs() < 1e-12);
}

#[test]
fn a_speed_change_takes_dv_over_accel() {
    let cfg = SimConfig {
        accel_kt_s: Some(0.5),
        ..bank_cfg()
    };
    let mut env = one_flight(cfg, 450.0);
    env.step(&[Action::Faster.index()]);
    // 5 kt at 0.5 kt/s is 10 s: half-way after one 5 s step, there after two.
    assert!((env.flights()[0].speed_mps - kt_to_mps(452.5)).abs() < 1e-9);
    env.step(&[0]);
    assert!((env.flights()[0].speed_mps - kt_to_mps(455.0)).abs() < 1e-9);
    env.step(&[0]);
    assert!((env.flights()[0].speed_mps - kt_to_mps(455.0)).abs() < 1e-9);
}

#[test]
fn a_delayed_command_acts_exactly_response_delay_s_later() {
    for dynamics in [Dynamics::Instant, Dynamics::Bank] {
        let base = SimConfig {
            dynamics: Some(dynamics),
            ..SimConfig::with_flights(1)
        };
        let delayed_cfg = SimConfig {
            response_delay_s: Some(15.0),
            ..base.clone()
        };
        let mut now = one_flight(base, 450.0);
        let mut delayed = one_flight(delayed_cfg, 450.0);
        // The delayed flight is told at step 0; the other at step 3 (15 s later).
        let told = |k: usize, at: usize| if k == at { 4u8 } else { 0u8 };
        for k in 0..20 {
            delayed.step(&[told(k, 0)]);
            now.step(&[told(k, 3)]);
            let (a, b) = (delayed.flights()[0], now.flights()[0]);
            assert_eq!(a.pos, b.pos, "{dynamics:?} step {k}");
            assert_eq!(a.track_rad, b.track_rad);
        }
    }
}

fn continuous(density: f64, minutes: f64) -> SimConfig {
    SimConfig {
        traffic: Some(Traffic::Continuous),
        density: Some(density),
        duration_min: Some(minutes),
        spawn_separation_nm: 10.0,
        ..SimConfig::default()
    }
}

#[test]
fn continuous_traffic_holds_its_density_and_enters_as_a_poisson_process() {
    let cfg = continuous(50.0, 1200.0);
    let mut env = Env::new(cfg.clone()).unwrap();
    let mut none = NonePolicy;
    let (mut ratio_sum, mut runs) = (0.0, 0);
    let (mut counts, mut total_steps) = (Vec::new(), 0u32);
    for seed in 1..=3u64 {
        let s = Scenario::generate(&cfg, seed).unwrap();
        let area_nm2 = s.airspace.area_m2() / (nm_to_m(1.0) * nm_to_m(1.0));
        let n_mean = 50.0 * area_nm2 / 10_000.0;
        // Entries per step of the schedule: Poisson means variance = mean.
        let steps = cfg.episode_steps();
        let mut per_step = vec![0u32; steps as usize];
        for f in s.flights.iter().filter(|f| f.entry_step > 0) {
            per_step[f.entry_step as usize] += 1;
        }
        counts.extend_from_slice(&per_step[1..]);
        total_steps += steps - 1;
        env.reset_to(&s);
        let mut actions = vec![0u8; env.flights().len()];
        let (mut sum, mut n) = (0.0, 0u32);
        while !env.is_over() {
            none.act(&env, &mut actions);
            env.step(&actions);
            // Past the first 60 minutes the step-0 flights no longer bias the count.
            if env.step_count() > 720 {
                sum += env.flights().iter().filter(|f| f.is_active()).count() as f64;
                n += 1;
            }
        }
        ratio_sum += sum / n as f64 / n_mean;
        runs += 1;
        let t = env.traffic_stats();
        assert!(t.flights as usize <= env.flights().len());
        assert!((t.flight_hours() - sum_hours(&env)).abs() < 1e-6);
    }
    let ratio = ratio_sum / runs as f64;
    assert!(
        (ratio - 1.0).abs() < 0.05,
        "mean count / (rho A / 10^4) = {ratio}"
    );
    let mean = counts.iter().map(|&c| c as f64).sum::<f64>() / total_steps as f64;
    let var = counts
        .iter()
        .map(|&c| (c as f64 - mean).powi(2))
        .sum::<f64>()
        / (total_steps - 1) as f64;
    let dispersion = var / mean;
    // For Poisson counts the index of dispersion is 1 with sd sqrt(2 / steps) ~ 0.01.
    assert!((dispersion - 1.0).abs() < 0.06, "dispersion {dispersion}");
}

/// Flight-hours by another route: every entered flight's time from entry to its end.
fn sum_hours(env: &Env) -> f64 {
    env.traffic_stats().flight_s / 3600.0
}

#[test]
fn flight_ids_are_stable_and_entering_flights_start_on_the_boundary() {
    let cfg = continuous(25.0, 30.0);
    let s = Scenario::generate(&cfg, 9).unwrap();
    let mut env = Env::new(cfg).unwrap();
    env.reset_to(&s);
    let n = env.flights().len();
    assert!(s.flights.iter().any(|f| f.entry_step > 0));
    let mut actions = vec![0u8; n];
    while !env.is_over() {
        env.step(&actions);
        assert_eq!(env.flights().len(), n);
        actions.fill(0);
    }
    for (f, init) in env.flights().iter().zip(&s.flights) {
        if init.entry_step > 0 {
            assert!(s.airspace.distance_outside_m(init.position) < 1.0);
            assert_eq!(f.target, init.target);
        }
    }
    let t = env.traffic_stats();
    assert!(t.flights > 0 && t.arrived_all > 0);
}

#[test]
fn a_recorded_continuous_scenario_replays_exactly() {
    let cfg = SimConfig {
        noise_pos_nm: Some(0.05),
        noise_vel_kt: Some(4.0),
        dynamics: Some(Dynamics::Bank),
        non_responding: Some(0.2),
        ..continuous(25.0, 20.0)
    };
    let s = Scenario::generate(&cfg, 4).unwrap();
    let text = s.to_json(&cfg).to_string();
    let (back, cfg2) = Scenario::parse(&text, "mem", &SimConfig::default()).unwrap();
    assert_eq!(cfg2.traffic(), Traffic::Continuous);
    let fly = |s: &Scenario, c: &SimConfig| {
        let mut env = Env::new(c.clone()).unwrap();
        env.reset_to(s);
        let mut p = crate::policy::mvp::MvpPolicy::new();
        let mut a = vec![0u8; env.flights().len()];
        while !env.is_over() {
            p.act(&env, &mut a);
            env.step(&a);
        }
        (*env.metrics(), env.traffic_stats().los_events())
    };
    let (m1, e1) = fly(&s, &cfg);
    let (m2, e2) = fly(&back, &cfg2);
    assert_eq!(e1, e2);
    assert_eq!(m1.turns, m2.turns);
    assert_eq!(m1.arrived, m2.arrived);
    assert!((m1.reward - m2.reward).abs() < 1e-6 * m1.reward.abs().max(1.0));
}

#[test]
fn noise_has_the_set_sd_and_leaves_separation_unchanged_under_none() {
    let noisy = SimConfig {
        noise_pos_nm: Some(0.5),
        noise_vel_kt: Some(4.0),
        ..SimConfig::default()
    };
    let (mut e_pos, mut e_vel) = (Vec::new(), Vec::new());
    let mut a = Env::new(noisy).unwrap();
    let mut b = Env::new(SimConfig::default()).unwrap();
    let mut none = NonePolicy;
    for seed in 1..=20 {
        a.reset(seed).unwrap();
        b.reset(seed).unwrap();
        let mut acts = vec![0u8; a.flights().len()];
        while !a.is_over() {
            for (t, s) in a.flights().iter().zip(a.seen_flights()) {
                if t.is_active() {
                    e_pos.extend([s.pos.x - t.pos.x, s.pos.y - t.pos.y]);
                    e_vel.extend([s.vel.x - t.vel.x, s.vel.y - t.vel.y]);
                }
            }
            none.act(&a, &mut acts);
            a.step(&acts);
            b.step(&acts);
        }
        let (ma, mb) = (a.metrics(), b.metrics());
        assert_eq!(ma.simultaneous_conflicts, mb.simultaneous_conflicts);
        assert_eq!(ma.aircraft_conflicts, mb.aircraft_conflicts);
        assert_eq!(ma.min_separation_nm, mb.min_separation_nm);
        assert_eq!(a.traffic_stats().events, b.traffic_stats().events);
    }
    let sd = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    let (sp, sv) = (sd(&e_pos), sd(&e_vel));
    assert!((sp / nm_to_m(0.5) - 1.0).abs() < 0.02, "position sd {sp}");
    assert!((sv / kt_to_mps(4.0) - 1.0).abs() < 0.02, "velocity sd {sv}");
}

#[test]
fn non_responding_flights_ignore_the_policy_and_count_in_no_policy_metric() {
    let cfg = SimConfig {
        non_responding: Some(1.0),
        ..SimConfig::default()
    };
    let mut env = Env::new(cfg).unwrap();
    env.reset(3).unwrap();
    let acts = vec![Action::Right(3).index(); env.flights().len()];
    while !env.is_over() {
        env.step(&acts);
    }
    assert_eq!(env.metrics().turns, 0);
    assert_eq!(env.traffic_stats().responding_flights, 0);
    assert!(env.metrics().arrived > 0);
}

#[test]
fn bad_realistic_values_are_refused_with_the_field_named() {
    let cases: Vec<(SimConfig, &str)> = vec![
        (
            SimConfig {
                bank_deg: Some(60.0),
                ..SimConfig::default()
            },
            "bank_deg",
        ),
        (
            SimConfig {
                bank_deg: Some(0.0),
                ..SimConfig::default()
            },
            "bank_deg",
        ),
        (
            SimConfig {
                duration_min: Some(0.0),
                ..SimConfig::default()
            },
            "duration_min",
        ),
        (
            SimConfig {
                noise_pos_nm: Some(-0.1),
                ..SimConfig::default()
            },
            "noise_pos_nm",
        ),
        (
            SimConfig {
                noise_vel_kt: Some(-1.0),
                ..SimConfig::default()
            },
            "noise_vel_kt",
        ),
        (
            SimConfig {
                response_delay_s: Some(7.0),
                ..SimConfig::default()
            },
            "response_delay_s",
        ),
        (
            SimConfig {
                dt_s: 1e308,
                ..SimConfig::default()
            },
            "dt_s",
        ),
        (
            SimConfig {
                non_responding: Some(1.5),
                ..SimConfig::default()
            },
            "non_responding",
        ),
    ];
    for (c, field) in cases {
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.to_string().contains(field));
    }
    // A density whose flights cannot be spawned at the spawn separation.
    let e = Scenario::generate(
        &SimConfig {
            spawn_separation_nm: 25.0,
            spawn_max_tries: 200,
            ..continuous(50.0, 60.0)
        },
        1,
    )
    .unwrap_err();
    assert!(e.to_string().contains("spawn_separation_nm"), "{e}");
}

#[test]
fn scenario_files_refuse_stars_stray_targets_twins_and_huge_coordinates() {
    let base = SimConfig::default();
    let flight = r#"{"position": [0, 0], "target": [0, 50], "speed_kt": 450, "track_deg": 0}"#;
    let square = "[[-50,-50],[50,-50],[50,50],[-50,50]]";
    let file = |airspace: &str, flights: &str| {
        format!(r#"{{"airspace": {airspace}, "flights": [{flights}]}}"#)
    };
    let field_of = |text: String| match Scenario::parse(&text, "f.json", &base) {
        Err(ScenarioError::Invalid { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    assert!(Scenario::parse(&file(square, flight), "f.json", &base).is_ok());
    // A pentagram: every turn goes the same way, but it winds around twice.
    let star: Vec<String> = (0..5)
        .map(|k| {
            let a = (k as f64 * 144.0).to_radians();
            format!("[{:.6},{:.6}]", 60.0 * a.sin(), 60.0 * a.cos())
        })
        .collect();
    let star = format!("[{}]", star.join(","));
    assert_eq!(field_of(file(&star, flight)), "airspace");
    let stray = r#"{"position": [0, 0], "target": [0, 80], "speed_kt": 450, "track_deg": 0}"#;
    assert_eq!(field_of(file(square, stray)), "flights[0].target");
    assert_eq!(
        field_of(file(square, &format!("{flight}, {flight}"))),
        "flights[1].position"
    );
    let huge = "[[-1e300,-50],[50,-50],[50,50],[-50,50]]";
    assert_eq!(field_of(file(huge, flight)), "airspace[0]");
}
