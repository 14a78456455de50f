//! Crafted encounters shared by the simulator and policy tests: a big empty sector and
//! flights placed in NM, degrees and knots.

use crate::config::SimConfig;
use crate::geometry::{Vec2, velocity};
use crate::metrics::EpisodeMetrics;
use crate::policy::Policy;
use crate::sim::flight::{Flight, FlightStatus};
use crate::sim::{Airspace, Env, FlightInit, Scenario};
use crate::units::{M_PER_NM, kt_to_mps};

/// An active flight at `pos` (m) flying `track_rad` at `speed` m/s, commanded to keep it:
/// the state the observation and sighting kernels' tests feed in.
pub fn active_flight(pos: Vec2, track_rad: f64, speed: f64) -> Flight {
    Flight {
        pos,
        vel: velocity(speed, track_rad),
        speed_mps: speed,
        track_rad,
        target: Vec2::default(),
        status: FlightStatus::Active,
        flown_m: 0.0,
        planned_m: 0.0,
        cmd_track_rad: track_rad,
        cmd_speed_mps: speed,
        entry_step: 0,
        responding: true,
    }
}

/// A point in NM.
pub fn nm(x: f64, y: f64) -> Vec2 {
    Vec2::new(x * M_PER_NM, y * M_PER_NM)
}

/// A 400 NM square centred on the origin: no flight leaves it during a short encounter.
pub fn big_square() -> Airspace {
    Airspace::from_vertices(vec![
        nm(-200.0, -200.0),
        nm(200.0, -200.0),
        nm(200.0, 200.0),
        nm(-200.0, 200.0),
    ])
    .unwrap()
}

/// A flight at (x, y) NM on `track_deg` at `kt`, its target 150 NM ahead (on course).
pub fn flight(x: f64, y: f64, track_deg: f64, kt: f64) -> FlightInit {
    let t = track_deg.to_radians();
    let pos = nm(x, y);
    FlightInit {
        position: pos,
        target: pos + Vec2::from_compass(t) * (150.0 * M_PER_NM),
        speed_mps: kt_to_mps(kt),
        track_rad: t,
        entry_step: 0,
        responding: true,
    }
}

/// A flight like `flight` but currently on `track_deg` while its target lies on
/// `target_deg`, 150 NM away.
pub fn flight_off_course(x: f64, y: f64, track_deg: f64, target_deg: f64, kt: f64) -> FlightInit {
    let pos = nm(x, y);
    FlightInit {
        target: pos + Vec2::from_compass(target_deg.to_radians()) * (150.0 * M_PER_NM),
        ..flight(x, y, track_deg, kt)
    }
}

/// A simulator (default configuration) reset to these flights in the big square.
pub fn env_with(flights: Vec<FlightInit>) -> Env {
    let mut env = Env::new(SimConfig::with_flights(flights.len())).unwrap();
    env.reset_to(&Scenario::new(big_square(), flights));
    env
}

/// A simulator under bank dynamics (MVP looking 300 s ahead, 5 NM x 1.2, held until CPA)
/// reset to these flights in the big square: the continuous-command policies' scenes.
pub fn bank_env_with(flights: Vec<FlightInit>) -> Env {
    let cfg = SimConfig {
        dynamics: Some(crate::config::Dynamics::Bank),
        mvp_lookahead_s: Some(300.0),
        mvp_rpz_nm: Some(5.0),
        mvp_margin: Some(1.2),
        mvp_hold_until_cpa: Some(true),
        ..SimConfig::with_flights(flights.len())
    };
    let mut env = Env::new(cfg).unwrap();
    env.reset_to(&Scenario::new(big_square(), flights));
    env
}

/// The actions `policy` chooses in the current state.
pub fn actions_of(policy: &mut dyn Policy, env: &Env) -> Vec<u8> {
    let mut a = vec![u8::MAX; env.flights().len()];
    policy.act(env, &mut a);
    a
}

/// Flies the episode to its end and returns its metrics.
pub fn fly(env: &mut Env, policy: &mut dyn Policy) -> EpisodeMetrics {
    crate::eval::fly_episode(env, policy, |_, _| {});
    *env.metrics()
}

/// Success rate (percent) and mean conflict pair-steps of `policy` on the default
/// scenarios of `seeds`.
pub fn success_on_seeds(
    policy: &mut dyn Policy,
    seeds: impl IntoIterator<Item = u64>,
) -> (f64, f64) {
    let mut env = Env::new(SimConfig::default()).unwrap();
    let (mut n, mut ok, mut conflicts) = (0usize, 0usize, 0u64);
    for s in seeds {
        env.reset(s).unwrap();
        let m = fly(&mut env, policy);
        n += 1;
        ok += m.success() as usize;
        conflicts += m.simultaneous_conflicts as u64;
    }
    (100.0 * ok as f64 / n as f64, conflicts as f64 / n as f64)
}
