//! Hand-computed cases for the step, observation, reward and metrics.

use super::*;
use crate::sim::FlightInit;
use crate::test_util::{big_square, env_with, flight, nm};
use crate::units::kt_to_mps;
use std::f64::consts::PI;

#[test]
fn straight_line_kinematics_after_k_steps() {
    let mut env = env_with(vec![flight(0.0, 0.0, 90.0, 450.0)]);
    for _ in 0..7 {
        env.step(&[0]);
    }
    let f = env.flights()[0];
    let want_x = kt_to_mps(450.0) * 5.0 * 7.0;
    assert!((f.pos.x - want_x).abs() < 1e-6, "{} vs {want_x}", f.pos.x);
    assert!(f.pos.y.abs() < 1e-6);
    assert!((f.flown_m - want_x).abs() < 1e-6);
    assert_eq!(env.step_count(), 7);
}

#[test]
fn actions_change_track_and_speed_with_clamp() {
    let cases: [(u8, f64, f64); 8] = [
        (0, 90.0, 450.0),
        (2, 105.0, 450.0),
        (3, 120.0, 450.0),
        (4, 135.0, 450.0),
        (5, 75.0, 450.0),
        (7, 45.0, 450.0),
        (8, 90.0, 455.0),
        (9, 90.0, 445.0),
    ];
    for (a, track, kt) in cases {
        let mut env = env_with(vec![flight(0.0, 0.0, 90.0, 450.0)]);
        env.step(&[a]);
        let f = env.flights()[0];
        assert!(
            (f.track_rad.to_degrees() - track).abs() < 1e-9,
            "action {a}: track {}",
            f.track_rad.to_degrees()
        );
        assert!(
            (crate::units::mps_to_kt(f.speed_mps) - kt).abs() < 1e-9,
            "action {a}"
        );
        let v = velocity(f.speed_mps, f.track_rad);
        assert!((f.vel - v).norm() < 1e-9);
    }
    // Action 1 points at the target from anywhere.
    let mut fi = flight(0.0, 0.0, 0.0, 450.0);
    fi.target = nm(100.0, 0.0);
    let mut env = env_with(vec![fi]);
    env.step(&[1]);
    assert!((env.flights()[0].track_rad - PI / 2.0).abs() < 1e-9);
    // Clamp at both ends of the speed range.
    let mut env = env_with(vec![flight(0.0, 0.0, 0.0, 498.0)]);
    env.step(&[8]);
    assert_eq!(env.flights()[0].speed_mps, kt_to_mps(500.0));
    let mut env = env_with(vec![flight(0.0, 0.0, 0.0, 402.0)]);
    env.step(&[9]);
    env.step(&[9]);
    assert_eq!(env.flights()[0].speed_mps, kt_to_mps(400.0));
    // Turning past north wraps.
    let mut env = env_with(vec![flight(0.0, 0.0, 350.0, 450.0)]);
    env.step(&[3]);
    assert!((env.flights()[0].track_rad.to_degrees() - 20.0).abs() < 1e-9);
    assert_eq!(env.metrics().turns, 1);
}

#[test]
fn arrival_and_exit_end_flights_with_terminal_transitions() {
    // Arrival: target 2 steps ahead.
    let step_nm = 450.0 * 5.0 / 3600.0;
    let mut a = flight(0.0, 0.0, 0.0, 450.0);
    a.target = nm(0.0, 3.0 * step_nm);
    // Exit: 1 step from the east edge, flying east, target far north-west.
    let mut b = flight(200.0 - step_nm * 0.5, 0.0, 90.0, 450.0);
    b.target = nm(-150.0, 150.0);
    b.track_rad = PI / 2.0;
    let mut env = env_with(vec![a, b]);
    env.step(&[0, 0]);
    assert_eq!(env.flights()[1].status, FlightStatus::Exited);
    assert!(env.terminal(1) && !env.terminal(0));
    assert!(
        env.obs(1).iter().all(|&x| x == 0.0),
        "done flights observe nothing"
    );
    env.step(&[0, 0]);
    assert_eq!(env.flights()[0].status, FlightStatus::Arrived);
    assert!(env.terminal(0) && !env.acted(1));
    assert!(env.is_over());
    let m = env.metrics();
    assert_eq!((m.arrived, m.exited, m.unfinished), (1, 1, 0));
    assert!(m.extra_distance_nm.abs() < 1e-9);
}

#[test]
fn observation_sectors_closest_and_fillers() {
    // Ownship at the origin heading north; intruders: dead ahead 20 NM, right 10 NM,
    // right 25 NM (farther, same sector), behind 12 NM, left 8 NM, outside d_det 40 NM.
    let own = flight(0.0, 0.0, 0.0, 450.0);
    let mut fl = vec![own];
    for (x, y) in [
        (0.0, 20.0),
        (10.0, 0.0),
        (25.0, 0.0),
        (0.0, -12.0),
        (-8.0, 0.0),
        (40.0, 0.0),
    ] {
        fl.push(flight(x, y, 180.0, 450.0));
    }
    let env = env_with(fl);
    let o = env.obs(0);
    let row = |k: usize| &o[k * 5..k * 5 + 5];
    // Sector 0 (dead ahead): d = 4 d_min, theta = 0.
    assert!((row(0)[3] - 4.0).abs() < 1e-5 && row(0)[2].abs() < 1e-6);
    // Head-on closing at 900 kt from 20 NM: t_cpa = 20/900 h = 1.333 min, d_cpa = 0.
    assert!(
        (row(0)[1] - 20.0 / 900.0 * 60.0).abs() < 1e-4,
        "{}",
        row(0)[1]
    );
    assert!(row(0)[0].abs() < 1e-4);
    // Equal speeds: v_r = v_max / (v_max - v_min) = 5.
    assert!((row(0)[4] - 5.0).abs() < 1e-5);
    // Sector 1 keeps the closer of the two on the right.
    assert!((row(1)[3] - 2.0).abs() < 1e-5 && (row(1)[2] - PI as f32 / 2.0).abs() < 1e-6);
    // Sector 2: behind at 12 NM, theta = pi.
    assert!((row(2)[3] - 2.4).abs() < 1e-5 && (row(2)[2] - PI as f32).abs() < 1e-6);
    // Sector 3 is empty: filler.
    assert_eq!(
        row(3),
        &[6.0, 10.0, (-145f64).to_radians() as f32, 6.0, 5.0]
    );
    // Sector 4: left at 8 NM.
    assert!((row(4)[3] - 1.6).abs() < 1e-5 && (row(4)[2] + PI as f32 / 2.0).abs() < 1e-6);
    // Sector 5 empty.
    assert_eq!(row(5)[0], 6.0);
    // Ownship row: d_target 150 NM / 5, d_closest 8/5, track 0, bearing 0, (500-450)/100.
    let own = &o[30..35];
    assert!((own[0] - 30.0).abs() < 1e-4);
    assert!((own[1] - 1.6).abs() < 1e-5);
    assert!(own[2].abs() < 1e-6 && own[3].abs() < 1e-6);
    assert!((own[4] - 0.5).abs() < 1e-6);
}

#[test]
fn observation_sector_boundaries_through_positions() {
    // Intruders placed exactly on each boundary, one at a time.
    for (deg, want) in [
        (15.0, 0),
        (110.0, 1),
        (180.0, 2),
        (-110.0, 4),
        (-15.0, 5),
        (0.0, 0),
    ] {
        let d: f64 = deg;
        let p = Vec2::from_compass(d.to_radians()) * 10.0;
        let env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(p.x, p.y, 0.0, 450.0),
        ]);
        let o = env.obs(0);
        let filled: Vec<usize> = (0..6).filter(|&k| o[k * 5 + 3] < 5.9).collect();
        assert_eq!(filled, vec![want], "intruder at {deg} deg");
    }
    // Sectors rotate with the ownship's track: own heading east, intruder to the south
    // is on its right.
    let env = env_with(vec![
        flight(0.0, 0.0, 90.0, 450.0),
        flight(0.0, -10.0, 90.0, 450.0),
    ]);
    assert!(env.obs(0)[5 + 3] < 5.9, "sector 1 holds the intruder");
}

#[test]
fn observations_are_finite_and_bounded_on_random_episodes() {
    let mut env = Env::new(SimConfig::default()).unwrap();
    let mut actions = vec![0u8; 10];
    let mut k = 0u8;
    for seed in 0..30 {
        env.reset(seed).unwrap();
        while !env.is_over() {
            for a in actions.iter_mut() {
                k = k.wrapping_mul(31).wrapping_add(7);
                *a = k % 10;
            }
            env.step(&actions);
            for &x in env.obs_all() {
                assert!(x.is_finite() && x.abs() < 100.0, "seed {seed}: {x}");
            }
            for &r in env.rewards() {
                // Separation penalties down to -11 (-11 - k_exit on an exit), bonus
                // 0.1 (+ k_arrive on an arrival) under the default reward.
                assert!(r.is_finite() && (-22.0..=10.1).contains(&r), "{r}");
            }
        }
    }
}

#[test]
fn pair_steps_versus_distinct_pairs() {
    // Two pairs on parallel tracks 3 NM apart, in conflict every step; a far single.
    let fl = vec![
        flight(0.0, 0.0, 0.0, 450.0),
        flight(3.0, 0.0, 0.0, 450.0),
        flight(100.0, 0.0, 0.0, 450.0),
        flight(104.0, 0.0, 0.0, 450.0),
        flight(-100.0, 0.0, 0.0, 450.0),
    ];
    let mut env = env_with(fl);
    assert_eq!(env.conflict_pairs(), &[(0, 1), (2, 3)]);
    for _ in 0..4 {
        env.step(&[0; 5]);
    }
    // Reset state and 4 steps, 2 pairs each.
    assert_eq!(env.metrics().simultaneous_conflicts, 10);
    assert_eq!(
        env.metrics().aircraft_conflicts,
        0,
        "final on episode end only"
    );
    // Conflict reward: d_closest 3 NM: 0.1 - 12/15 - 10 * 2/5.
    let want = 0.1 - 12.0 / 15.0 - 4.0;
    assert!(
        (env.rewards()[0] as f64 - want).abs() < 1e-6,
        "{}",
        env.rewards()[0]
    );
    while !env.is_over() {
        env.step(&[0; 5]);
    }
    assert!(env.is_over());
    assert_eq!(env.metrics().aircraft_conflicts, 2);
    assert!((env.metrics().min_separation_nm - 3.0).abs() < 1e-9);
    assert!(!env.metrics().success());
}

#[test]
fn same_seed_same_trajectory() {
    let run = |seed| {
        let mut env = Env::new(SimConfig::default()).unwrap();
        env.reset(seed).unwrap();
        let mut trail = Vec::new();
        let mut t = 0u8;
        while !env.is_over() {
            t = t.wrapping_add(3);
            let acts: Vec<u8> = (0..10).map(|i| t.wrapping_add(i) % 10).collect();
            env.step(&acts);
            trail.extend(env.obs_all().iter().map(|x| x.to_bits()));
        }
        (trail, *env.metrics())
    };
    assert_eq!(run(42), run(42));
    assert_ne!(run(42).0, run(43).0);
}

#[test]
fn large_traffic_uses_the_grid_and_agrees_with_small() {
    // 200 flights at the default density run without panics and see neighbours.
    let mut env = Env::new(SimConfig::with_flights(200)).unwrap();
    env.reset(1).unwrap();
    assert!(!env.neighbour_pairs().is_empty());
    for _ in 0..20 {
        env.step(&[0; 200]);
    }
    let m = env.metrics();
    assert!(m.min_separation_nm <= 30.0);
}

#[test]
fn shaped_reward_pays_progress_arrival_and_charges_exit() {
    let shaped = |flights: Vec<FlightInit>| {
        let mut cfg = SimConfig::with_flights(flights.len());
        cfg.reward.k_progress = 0.5;
        cfg.reward.k_arrive = 2.0;
        cfg.reward.k_exit = 4.0;
        let mut env = Env::new(cfg).unwrap();
        env.reset_to(&Scenario::new(big_square(), flights));
        env
    };
    // Straight at the target at 500 kt: full progress, plus the on-track bonus.
    let mut env = shaped(vec![flight(0.0, 0.0, 90.0, 500.0)]);
    env.step(&[0]);
    assert!(
        (env.rewards()[0] as f64 - (0.1 + 0.5)).abs() < 1e-5,
        "{}",
        env.rewards()[0]
    );
    // Turned 180 deg away at 500 kt: the progress term is -k_progress.
    let mut env = shaped(vec![flight(0.0, 0.0, 90.0, 500.0)]);
    env.step(&[4]);
    env.step(&[4]);
    env.step(&[4]);
    env.step(&[4]);
    let r = env.rewards()[0] as f64;
    assert!(r < -0.45 && r > -0.5, "{r}");
    // Arrival: the step that reaches the target earns the bonus.
    let mut fi = flight(0.0, 0.0, 90.0, 500.0);
    fi.target = fi.position + Vec2::from_compass(PI / 2.0) * (kt_to_mps(500.0) * 5.0);
    let mut env = shaped(vec![fi]);
    env.step(&[0]);
    assert_eq!(env.flights()[0].status, FlightStatus::Arrived);
    // (On the target the bearing is undefined, so the track bonus may be missing.)
    let r = env.rewards()[0] as f64;
    assert!((r - 2.5).abs() < 1e-5 || (r - 2.6).abs() < 1e-5, "{r}");
    // Exit: leaving the square away from the target costs k_exit.
    let mut fi = flight(199.5, 0.0, 0.0, 500.0);
    fi.target = nm(-150.0, 0.0);
    fi.track_rad = PI / 2.0;
    let mut env = shaped(vec![fi]);
    env.step(&[0]);
    assert_eq!(env.flights()[0].status, FlightStatus::Exited);
    assert!(
        (env.rewards()[0] as f64 - (-0.5 - 4.0)).abs() < 1e-4,
        "{}",
        env.rewards()[0]
    );
    // The thesis reward ignores all three.
    let mut cfg = SimConfig::with_flights(1);
    cfg.reward = crate::config::RewardConfig::thesis();
    let mut env = Env::new(cfg).unwrap();
    env.reset_to(&Scenario::new(
        big_square(),
        vec![flight(0.0, 0.0, 90.0, 500.0)],
    ));
    env.step(&[0]);
    assert!((env.rewards()[0] as f64 - 0.1).abs() < 1e-6);
}

#[test]
fn workload_penalty_charges_track_and_speed_changes_only() {
    let mut cfg = SimConfig::with_flights(1);
    cfg.reward = crate::config::RewardConfig::thesis();
    cfg.reward.k_workload = 0.3;
    let run = |kt: f64, actions: &[u8]| {
        let mut env = Env::new(cfg.clone()).unwrap();
        env.reset_to(&Scenario::new(
            big_square(),
            vec![flight(0.0, 0.0, 90.0, kt)],
        ));
        for &a in actions {
            env.step(&[a]);
        }
        env.rewards()[0] as f64
    };
    assert!((run(450.0, &[0]) - 0.1).abs() < 1e-6, "keep: no charge");
    assert!(
        (run(450.0, &[1]) - 0.1).abs() < 1e-6,
        "direct on track: no change"
    );
    assert!((run(450.0, &[8]) - (0.1 - 0.3)).abs() < 1e-6, "faster");
    assert!((run(450.0, &[9]) - (0.1 - 0.3)).abs() < 1e-6, "slower");
    assert!(
        (run(450.0, &[2]) - (-0.3)).abs() < 1e-6,
        "a turn, off track"
    );
    assert!(
        (run(500.0, &[8]) - 0.1).abs() < 1e-6,
        "faster at v_max changes nothing"
    );
    // The thesis reward (k_workload = 0) charges nothing.
    let mut env = env_with(vec![flight(0.0, 0.0, 90.0, 450.0)]);
    env.step(&[8]);
    assert!((env.rewards()[0] as f64 - 0.1).abs() < 1e-6);
}

#[test]
fn boundary40_extends_thesis35_with_boundary_features() {
    let fl = || {
        let mut a = flight(190.0, 0.0, 90.0, 450.0);
        a.target = nm(200.0, 0.0);
        vec![a, flight(-100.0, 50.0, 0.0, 450.0)]
    };
    let thesis = env_with(fl());
    let mut cfg = SimConfig::with_flights(2);
    cfg.obs_layout = ObsLayout::Boundary40;
    let mut env = Env::new(cfg).unwrap();
    env.reset_to(&Scenario::new(big_square(), fl()));
    assert_eq!(env.obs_dim(), 40);
    assert_eq!(env.layout(), ObsLayout::Boundary40);
    assert_eq!(env.obs_all().len(), 80);
    let o = env.obs(0);
    assert_eq!(&o[..35], thesis.obs(0), "the first 35 floats are thesis35");
    // On track: sin 0, cos 1; the boundary 10 NM ahead (= 2 d_min), which is where the
    // target is; the nearest edge 10 NM away.
    assert!(
        o[35].abs() < 1e-6 && (o[36] - 1.0).abs() < 1e-6,
        "{:?}",
        &o[35..]
    );
    assert!((o[37] - 2.0).abs() < 1e-4, "{:?}", &o[35..]);
    assert!(o[38].abs() < 1e-4, "{:?}", &o[35..]);
    assert!((o[39] - 2.0).abs() < 1e-4, "{:?}", &o[35..]);
    // Flight 1, 150 NM from the north edge flying north: exit distance capped at 6.
    let o1 = env.obs(1);
    assert_eq!(o1[37], 6.0);
    // A right turn of 15 deg: positive signed error, a longer way to the boundary.
    env.step(&[2, 0]);
    let o = env.obs(0);
    // (The bearing to the target moved by about 1 deg during the step.)
    assert!(o[35] > 0.25 && o[35] < 0.3, "{:?}", &o[35..]);
    assert!(o[37] > 2.0 - 0.5 && o[38] > 0.0, "{:?}", &o[35..]);
    assert!(o.iter().all(|x| x.is_finite()));
}
