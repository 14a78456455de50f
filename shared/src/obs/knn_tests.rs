//! The knn layouts on hand-built scenes: order, absent rows, invariance to the frame and to
//! flight numbering, and that noise reaches the intruders' rows only.

use super::*;
use crate::config::SimConfig;
use crate::obs::ObsLayout;
use crate::sim::{Airspace, Env, FlightInit, Scenario};
use crate::test_util::{big_square, flight, nm};
use rand::Rng;

const ROW: usize = KNN_ROW_FEATURES;

fn env_knn(layout: ObsLayout, airspace: Airspace, flights: Vec<FlightInit>, cfg: SimConfig) -> Env {
    let mut cfg = SimConfig {
        obs_layout: layout,
        ..cfg
    };
    cfg.flights = flights.len();
    let mut env = Env::new(cfg).unwrap();
    env.reset_to(&Scenario::new(airspace, flights));
    env
}

/// Ownship at the origin flying north, and intruders of known encounter geometry.
fn scene() -> Vec<FlightInit> {
    vec![
        flight(0.0, 0.0, 0.0, 450.0),
        // Head-on 20 NM ahead: closes at 900 kt, CPA in 80 s.
        flight(0.0, 20.0, 180.0, 450.0),
        // Converging from the right on a 90-degree crossing, 21 NM out: CPA in 116 s.
        flight(15.0, 14.0, 270.0, 450.0),
        // 8 NM behind on the same track, slower: diverging.
        flight(0.0, -8.0, 0.0, 420.0),
        // 15 NM to the left flying away west: diverging, further.
        flight(-15.0, 0.0, 270.0, 450.0),
        // 40 NM away: outside detection (30 NM), never a candidate.
        flight(40.0, 0.0, 0.0, 450.0),
    ]
}

fn row(obs: &[f32], r: usize) -> &[f32] {
    &obs[r * ROW..(r + 1) * ROW]
}

#[test]
fn rows_sorted_by_time_to_cpa_then_diverging_by_distance_and_absent_rows_are_zero() {
    let env = env_knn(ObsLayout::Knn8, big_square(), scene(), SimConfig::default());
    let o = env.obs(0);
    assert_eq!(o.len(), ObsLayout::Knn8.dim());
    // Closing first, soonest first: head-on (80 s) before the crossing.
    let (a, b) = (row(o, 0), row(o, 1));
    assert_eq!((a[0], b[0]), (1.0, 1.0));
    assert!(a[6] > 0.0 && a[6] < b[6], "tcpa {} then {}", a[6], b[6]);
    let tcpa_cap_s = 600.0;
    assert!(
        (a[6] * tcpa_cap_s - 80.0).abs() < 0.1,
        "{}",
        a[6] * tcpa_cap_s
    );
    // Head-on: dead ahead (ahead 20/30, right 0), closing at 2x450 kt, heading at us.
    assert!(
        (a[1] - 20.0 / 30.0).abs() < 1e-5 && a[2].abs() < 1e-5,
        "{a:?}"
    );
    assert!(a[3] < 0.0 && a[4].abs() < 1e-5 && a[7] < 1e-5, "{a:?}");
    assert!(
        (a[8].abs() < 1e-5) && (a[9] + 1.0).abs() < 1e-5,
        "reciprocal track {a:?}"
    );
    // The crossing is to the right and ahead.
    assert!(b[1] > 0.0 && b[2] > 0.0, "{b:?}");
    // Then the diverging ones, nearer first: 8 NM behind, then 15 NM left.
    let (c, d) = (row(o, 2), row(o, 3));
    assert_eq!((c[0], c[6]), (1.0, 0.0));
    assert!((c[5] - 8.0 / 30.0).abs() < 1e-5 && (d[5] - 0.5).abs() < 1e-5);
    assert!((c[1] + 8.0 / 30.0).abs() < 1e-5, "behind: {c:?}");
    assert!((d[2] + 0.5).abs() < 1e-5, "left: {d:?}");
    // The 40 NM flight is out of range: rows 4..8 are absent.
    for r in 4..8 {
        assert!(
            row(o, r).iter().all(|&x| x == 0.0),
            "row {r}: {:?}",
            row(o, r)
        );
    }
    // Ownship row: closest perceived is 8 NM, on course to its target.
    let own = &o[8 * ROW..];
    assert!((own[1] - 8.0 / 30.0).abs() < 1e-5, "{own:?}");
    assert!(
        own[3].abs() < 1e-6 && (own[4] - 1.0).abs() < 1e-6,
        "{own:?}"
    );
    // The same scene in knn16 has the same first rows and more absent ones.
    let wide = env_knn(
        ObsLayout::Knn16,
        big_square(),
        scene(),
        SimConfig::default(),
    );
    let w = wide.obs(0);
    assert_eq!(&w[..8 * ROW], &o[..8 * ROW]);
    assert!(w[8 * ROW..16 * ROW].iter().all(|&x| x == 0.0));
    assert_eq!(&w[16 * ROW..], own);
}

fn rotate(p: Vec2, a: f64, shift: Vec2) -> Vec2 {
    let (s, c) = a.sin_cos();
    // A compass rotation by `a` (clockwise), then a translation.
    Vec2::new(p.x * c + p.y * s, -p.x * s + p.y * c) + shift
}

#[test]
fn rotating_and_moving_the_whole_scene_leaves_every_observation_unchanged() {
    // (No two intruders of a flight tie in time to CPA here: rounding would break a tie
    // either way, and the order is the feature.)
    let flights = scene();
    let base = env_knn(
        ObsLayout::Knn8,
        big_square(),
        flights.clone(),
        SimConfig::default(),
    );
    for (a_deg, shift) in [(37.0f64, nm(3.0, -7.0)), (-121.0, nm(-20.0, 11.0))] {
        let a = a_deg.to_radians();
        let square = big_square();
        let turned = square.vertices().iter().map(|&v| rotate(v, a, shift));
        let airspace = Airspace::from_vertices(turned.collect()).unwrap();
        let moved: Vec<FlightInit> = flights
            .iter()
            .map(|f| FlightInit {
                position: rotate(f.position, a, shift),
                target: rotate(f.target, a, shift),
                track_rad: crate::units::wrap_2pi(f.track_rad + a),
                ..*f
            })
            .collect();
        let mut env = env_knn(ObsLayout::Knn8, airspace, moved, SimConfig::default());
        let mut base = base.clone();
        // After some steps too, so commanded tracks and speeds differ from the flown ones.
        for step in 0..4 {
            for i in 0..flights.len() {
                let (x, y) = (base.obs(i), env.obs(i));
                for (k, (p, q)) in x.iter().zip(y).enumerate() {
                    assert!(
                        (p - q).abs() < 1e-5,
                        "{a_deg} step {step} flight {i} [{k}]: {p} vs {q}"
                    );
                }
            }
            let acts = [3u8, 0, 8, 5, 1, 0];
            base.step(&acts);
            env.step(&acts);
        }
    }
}

#[test]
fn renumbering_the_flights_leaves_each_flights_observation_unchanged() {
    let flights = scene();
    let n = flights.len();
    let perm = [4usize, 2, 5, 0, 1, 3]; // new id of old flight i
    let mut permuted = flights.clone();
    for (i, f) in flights.iter().enumerate() {
        permuted[perm[i]] = *f;
    }
    let mut a = env_knn(ObsLayout::Knn8, big_square(), flights, SimConfig::default());
    let mut b = env_knn(
        ObsLayout::Knn8,
        big_square(),
        permuted,
        SimConfig::default(),
    );
    for _ in 0..3 {
        for (i, &p) in perm.iter().enumerate() {
            assert_eq!(a.obs(i), b.obs(p), "flight {i}");
        }
        let acts: Vec<u8> = (0..n as u8).map(|i| (i * 3) % 10).collect();
        let mut acts_b = vec![0u8; n];
        for (&p, &x) in perm.iter().zip(&acts) {
            acts_b[p] = x;
        }
        a.step(&acts);
        b.step(&acts_b);
    }
}

#[test]
fn noise_moves_the_intruders_rows_and_leaves_the_ownships_own_features() {
    let noisy = SimConfig {
        noise_pos_nm: Some(0.5),
        noise_vel_kt: Some(10.0),
        ..SimConfig::default()
    };
    let clean = env_knn(ObsLayout::Knn8, big_square(), scene(), SimConfig::default());
    let env = env_knn(ObsLayout::Knn8, big_square(), scene(), noisy);
    let (c, o) = (clean.obs(0), env.obs(0));
    let own = 8 * ROW;
    // Own distance to target, speed, commanded track and speed, boundary: not perceived.
    for k in [0, 2, 3, 4, 5, 6, 7, 8, 9, 10] {
        assert_eq!(c[own + k], o[own + k], "own feature {k}");
    }
    // The head-on intruder's row is what the ownship perceives of it.
    let seen = env.seen_flights()[1];
    let me = env.flights()[0];
    let (ahead, right) = own_frame(seen.pos - me.pos, Vec2::from_compass(me.track_rad));
    let d_det_m = 30.0 * crate::units::M_PER_NM;
    assert!((o[1] as f64 - ahead / d_det_m).abs() < 1e-6);
    assert!((o[2] as f64 - right / d_det_m).abs() < 1e-6);
    assert!(seen.pos != env.flights()[1].pos, "noise is on");
    assert_ne!(&o[..ROW], &c[..ROW]);
    // The flag and the row count do not depend on noise.
    for r in 0..8 {
        assert_eq!(row(o, r)[0], row(c, r)[0], "row {r}");
    }
}

#[test]
fn layout_and_encoder_are_config_values_that_peers_and_validation_compare() {
    use crate::run_config::RunConfig;
    let load = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        RunConfig::load(None, &sets)
    };
    let knn = load(&["sim.obs_layout=\"knn8\"", "dqn.encoder=\"deepsets\""]).unwrap();
    assert_eq!(knn.obs_layout(), ObsLayout::Knn8);
    assert_eq!(knn.layer_sizes(), [99, 9 * 64, 64, 64, 64, 10]);
    // A thesis35 peer differs in the digest and is told which fields differ.
    let thesis = RunConfig::default();
    assert_ne!(knn.digest(), thesis.digest());
    let fields: Vec<String> = thesis
        .shared_differences(&knn)
        .into_iter()
        .map(|d| d.field)
        .collect();
    assert_eq!(fields, ["dqn.encoder", "sim.obs_layout"], "{fields:?}");
    // Deepsets on a sector layout is refused naming the field.
    let e = load(&["dqn.encoder=\"deepsets\""]).unwrap_err().to_string();
    assert!(e.contains("dqn.encoder") && e.contains("knn8"), "{e}");
    let e = load(&["dqn.encoder=\"transformer\""])
        .unwrap_err()
        .to_string();
    assert!(e.contains("dqn.encoder"), "{e}");
    let e = load(&["sim.obs_layout=\"knn9\""]).unwrap_err().to_string();
    assert!(e.contains("sim.obs_layout"), "{e}");
    // Every layout fits the IPC record, so a knn run trains with actors too.
    for l in ObsLayout::ALL {
        assert!(l.dim() <= crate::ipc::MAX_OBS_DIM, "{}", l.name());
    }
    assert_eq!(knn.hello(1).unwrap().obs_dim, 99);
}

#[test]
fn ranks_counted_on_every_route_give_the_sorted_rows() {
    // Realistic-50 traffic (about 14 candidates a flight) and a hand-built scene with
    // exact ties, which the count hands to the sort, flown under each route.
    let mut cfg = crate::preset::load(Some("realistic-50+noise"), None, &[])
        .expect("a shipped preset")
        .sim;
    cfg.duration_min = Some(10.0);
    let mut dense = Env::new(cfg).unwrap();
    dense.reset(3).expect("a preset scenario");
    let mut tied = env_knn(
        ObsLayout::Knn16,
        big_square(),
        tie_scene(),
        SimConfig::default(),
    );
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(5);
    use crate::obs::knn_rank::Lanes;
    let mut routes: Vec<KnnPass> = Lanes::all()
        .into_iter()
        .map(|lanes| KnnPass::with_routes(true, lanes))
        .chain([KnnPass::with_routes(false, Lanes::Scalar)])
        .collect();
    for step in 0..40 {
        for env in [&dense, &tied] {
            let layout = env.layout();
            let shape = layout.knn_shape().expect("a knn layout");
            let active: Vec<u32> = (0..env.flights().len() as u32)
                .filter(|&i| env.flights()[i as usize].is_active())
                .collect();
            let scene = KnnScene {
                flights: env.flights(),
                seen: env.seen_flights(),
                edges: &crate::obs::BoundaryEdges::of(env.airspace().vertices()),
                unit_track: &[],
                target: Default::default(),
                scales: &env.si().scales,
            };
            let pairs = env.neighbour_pairs().iter().map(|p| (p.i, p.j));
            for pass in &mut routes {
                let mut obs = vec![0f32; env.obs_all().len()];
                pass.fill(&mut obs, shape, &scene, &active, pairs.clone());
                for &i in &active {
                    let want = env.obs(i as usize);
                    let got = &obs[i as usize * shape.dim()..][..shape.dim()];
                    assert_eq!(
                        got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                        want.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                        "step {step}, flight {i}"
                    );
                }
            }
        }
        let n = dense.flights().len();
        let acts: Vec<u8> = (0..n)
            .map(|_| rng.random_range(0..crate::sim::action::NUM_ACTIONS as u8))
            .collect();
        dense.step(&acts);
        tied.step(&vec![0; tied.flights().len()]);
    }
}

/// An ownship with intruders that tie: two diverging at the same distance (mirrored left
/// and right, flying away), and two closing at the same time to CPA (mirrored again).
fn tie_scene() -> Vec<FlightInit> {
    vec![
        flight(0.0, 0.0, 0.0, 450.0),
        flight(-10.0, 0.0, 270.0, 450.0),
        flight(10.0, 0.0, 90.0, 450.0),
        flight(-12.0, 16.0, 90.0, 450.0),
        flight(12.0, 16.0, 270.0, 450.0),
    ]
}
