//! The Modified Voltage Potential policy (docs/model.md#mvp): BlueSky's state-based resolution,
//! each conflict pushing the ownship's velocity away from the intruder along the CPA miss
//! vector, mapped to the nearest of the ten discrete actions.

use super::roa::{Neighbours, action_outcome, on_direct_track, predicts_conflict};
use super::{Action, NUM_ACTIONS, Policy};
use crate::geometry::{Vec2, bearing_rad, velocity};
use crate::sim::Env;
use crate::sim::env::Flight;

/// Tuning of `MvpPolicy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MvpConfig {
    /// Look-ahead of the conflict detection, s.
    pub look_ahead_s: f64,
    /// Resolution distance at CPA as a multiple of d_alert (BlueSky's `resofach`).
    pub resolution_factor: f64,
    /// Share of each pair's resolution the ownship flies (BlueSky: 1, each does it all).
    pub share: f64,
}

impl Default for MvpConfig {
    fn default() -> Self {
        Self {
            look_ahead_s: 300.0,
            resolution_factor: 1.05,
            share: 1.0,
        }
    }
}

/// Below this miss distance (m) the miss vector has no usable direction (BlueSky's 10 m).
const MIN_MISS_M: f64 = 10.0;

/// Modified Voltage Potential: the summed resolution velocity of every predicted conflict,
/// flown as the nearest action; back to target once the direct course is clear.
///
/// The simulator configuration may set BlueSky's settings (docs/model.md, Realistic
/// traffic): `mvp_lookahead_s`, a protected zone `mvp_rpz_nm` (conflicts are predicted
/// against it and resolved to `mvp_rpz_nm x mvp_margin`; without it, against d_alert and
/// to d_alert x the resolution factor, the thesis mapping) and `mvp_hold_until_cpa`.
#[derive(Debug, Default, Clone)]
pub struct MvpPolicy {
    core: MvpCore,
}

/// What MVP wants a flight to do this step, before it is mapped to an action or a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Wanted {
    /// Fly this velocity, m/s: the summed resolution of the predicted conflicts.
    Velocity(Vec2),
    /// Keep the commands in force.
    Keep,
    /// Back to the target: the direct course is clear.
    Direct,
}

/// MVP's detection and resolution, shared by the discrete `mvp` and the continuous `mvp_bs`.
#[derive(Debug, Default, Clone)]
pub(crate) struct MvpCore {
    pub(crate) cfg: MvpConfig,
    nb: Neighbours,
    /// Per flight: intruders it is resolving against and holds course for until past CPA.
    held: Vec<Vec<u32>>,
}

/// The settings one episode flies with: the policy's tuning overlaid with the config's.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Effective {
    look_ahead_s: f64,
    detect_m: f64,
    resolve_m: f64,
    hold: bool,
}

impl MvpPolicy {
    /// A policy with the default tuning.
    pub fn new() -> Self {
        Self::default()
    }

    /// A policy with the given tuning.
    pub fn with_config(cfg: MvpConfig) -> Self {
        Self {
            core: MvpCore::with_config(cfg),
        }
    }

    /// The tuning in force.
    pub fn config(&self) -> &MvpConfig {
        &self.core.cfg
    }
}

impl MvpCore {
    /// A core with the given tuning.
    pub(crate) fn with_config(cfg: MvpConfig) -> Self {
        Self {
            cfg,
            ..Self::default()
        }
    }

    /// Readies the step: neighbour lists, and the held resolutions cleared at an
    /// episode's start. Returns the settings in force.
    pub(crate) fn prepare(&mut self, env: &Env) -> Effective {
        self.prepare_with(env, None, None)
    }

    /// `prepare` with the look-ahead and the zone margin replaced where given.
    pub(crate) fn prepare_with(
        &mut self,
        env: &Env,
        look_ahead_s: Option<f64>,
        margin: Option<f64>,
    ) -> Effective {
        self.nb.build(env);
        let n = env.flights().len();
        if env.step_count() == 0 || self.held.len() != n {
            self.held.iter_mut().for_each(Vec::clear);
            self.held.resize_with(n, Vec::new);
        }
        let mut e = self.effective(env, margin);
        if let Some(t) = look_ahead_s {
            e.look_ahead_s = t;
        }
        e
    }

    fn effective(&self, env: &Env, margin: Option<f64>) -> Effective {
        let c = env.config();
        let margin = margin
            .or(c.mvp_margin)
            .unwrap_or(self.cfg.resolution_factor);
        let detect_m = match c.mvp_rpz_nm {
            Some(rpz) => crate::units::nm_to_m(rpz),
            None => env.si().d_alert_m,
        };
        let resolve_m = detect_m * margin;
        Effective {
            look_ahead_s: c.mvp_lookahead_s.unwrap_or(self.cfg.look_ahead_s),
            detect_m,
            resolve_m,
            hold: c.mvp_hold_until_cpa.unwrap_or(false),
        }
    }

    /// What active flight `i` should fly this step.
    pub(crate) fn wanted(&mut self, env: &Env, i: usize, e: &Effective) -> Wanted {
        // The ownship knows its own state; intruders are as surveillance shows them.
        let flights = env.seen_flights();
        let f = &env.flights()[i];
        let intruders = self.nb.of(i);
        let mut dv = Vec2::default();
        let mut in_conflict = false;
        for &j in intruders {
            let g = &flights[j as usize];
            let (r, w) = (g.pos - f.pos, g.vel - f.vel);
            if !predicts_conflict(r, w, e.detect_m, e.look_ahead_s) {
                continue;
            }
            in_conflict = true;
            dv = dv + resolution(r, w, e.resolve_m) * self.cfg.share;
            if e.hold && !self.held[i].contains(&j) {
                self.held[i].push(j);
            }
        }
        if in_conflict {
            return Wanted::Velocity(f.vel + dv);
        }
        if e.hold {
            // BlueSky keeps the resolution until the pair is past CPA, then goes direct.
            let env_flights = env.flights();
            self.held[i].retain(|&j| {
                let g = &env_flights[j as usize];
                g.is_active() && (g.pos - f.pos).dot(g.vel - f.vel) < 0.0
            });
            if !self.held[i].is_empty() {
                return Wanted::Keep;
            }
        }
        if on_direct_track(f) {
            return Wanted::Keep;
        }
        let clear = |vel: Vec2| {
            intruders.iter().all(|&j| {
                let g = &flights[j as usize];
                !predicts_conflict(g.pos - f.pos, g.vel - vel, e.detect_m, e.look_ahead_s)
            })
        };
        // Turning back while the direct course is still in conflict would undo the
        // resolution next step and make the flight oscillate.
        if clear(velocity(f.speed_mps, bearing_rad(f.pos, f.target))) {
            Wanted::Direct
        } else {
            Wanted::Keep
        }
    }
}

/// BlueSky's MVP push for one conflict: the ownship's velocity change, away from the
/// intruder's position at CPA, that would put the intruder `r_res_m` away at CPA. `r` and
/// `w` are the intruder's position and velocity relative to the ownship; the pair must be
/// closing.
pub fn resolution(r: Vec2, w: Vec2, r_res_m: f64) -> Vec2 {
    let t = -r.dot(w) / w.norm2();
    let dist = r.norm();
    let mut miss = r + w * t;
    let mut d_miss = miss.norm();
    if d_miss <= MIN_MISS_M {
        // Dead-on collision course: pretend the intruder passes on the left, so that the
        // ownship is pushed right as the Rules of the Air have it (both do, symmetrically).
        d_miss = MIN_MISS_M;
        miss = Vec2::new(-r.y, r.x) * (d_miss / dist);
    }
    let gain = if r_res_m < dist && d_miss < dist {
        // Aiming at the tangent of the resolution circle instead of the CPA point avoids
        // grazing it: the CPA of the new course lies off the old miss line.
        let erratum = ((r_res_m / dist).asin() - (d_miss / dist).asin()).cos();
        r_res_m / erratum - d_miss
    } else {
        r_res_m - d_miss
    };
    miss * (-gain / (t * d_miss))
}

/// The action whose resulting velocity is nearest `want`.
fn nearest_action(f: &Flight, want: Vec2, env: &Env) -> u8 {
    let si = env.si();
    (0..NUM_ACTIONS as u8)
        .map(|a| {
            let (t, v) = action_outcome(f, a, si);
            (a, (velocity(v, t) - want).norm2())
        })
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .map_or(0, |(a, _)| a)
}

impl Policy for MvpPolicy {
    fn name(&self) -> &str {
        "mvp"
    }
    fn reads_observations(&self) -> bool {
        false
    }
    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        let e = self.core.prepare(env);
        for (i, f) in env.flights().iter().enumerate() {
            actions[i] = if f.is_active() {
                match self.core.wanted(env, i, &e) {
                    Wanted::Velocity(v) => nearest_action(f, v, env),
                    Wanted::Keep => Action::Keep.index(),
                    Wanted::Direct => Action::Direct.index(),
                }
            } else {
                0
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::none::NonePolicy;
    use super::super::roa::RoaPolicy;
    use super::*;
    use crate::geometry::cpa;
    use crate::test_util::*;

    #[test]
    fn head_on_both_deviate_to_the_right() {
        let env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(0.0, 25.0, 180.0, 450.0),
        ]);
        let a = actions_of(&mut MvpPolicy::new(), &env);
        assert!(a.iter().all(|a| (2..=4).contains(a)), "{a:?}");
    }

    #[test]
    fn lone_flight_goes_direct_then_keeps() {
        let mut env = env_with(vec![flight_off_course(0.0, 0.0, 90.0, 0.0, 450.0)]);
        let mut p = MvpPolicy::new();
        assert_eq!(actions_of(&mut p, &env), vec![1]);
        env.step(&[1]);
        assert_eq!(actions_of(&mut p, &env), vec![0]);
    }

    #[test]
    fn resolution_pushes_away_along_the_miss_vector() {
        // The intruder passes 5 km east of the ownship in 20 s; inside the 10 km circle the
        // push is the plain intrusion over the time left: 5 km / 20 s, westwards.
        let (r, w) = (Vec2::new(5_000.0, 8_000.0), Vec2::new(0.0, -400.0));
        let dv_own = resolution(r, w, 10_000.0);
        assert!(
            (dv_own.x + 250.0).abs() < 1e-9 && dv_own.y.abs() < 1e-9,
            "{dv_own:?}"
        );
        // Dead-on: the ownship goes right (east when heading north).
        let dv_own = resolution(Vec2::new(0.0, 30_000.0), Vec2::new(0.0, -400.0), 10_000.0);
        assert!(dv_own.x > 0.0 && dv_own.y.abs() < 1e-9, "{dv_own:?}");
    }

    #[test]
    fn resolution_from_outside_reaches_the_resolution_distance() {
        // Flown exactly, the change clears the circle: the erratum aims at its tangent.
        let (r, w) = (Vec2::new(8_000.0, 40_000.0), Vec2::new(-60.0, -400.0));
        let r_res = 20_000.0;
        let before = cpa(r, w, f64::INFINITY);
        assert!(before.d_m < r_res);
        // The ownship's change enters the relative velocity with the opposite sign.
        let after = cpa(r, w - resolution(r, w, r_res), f64::INFINITY);
        assert!(
            after.d_m >= r_res * 0.999,
            "{} -> {}",
            before.d_m,
            after.d_m
        );
    }

    #[test]
    fn crafted_conflicts_are_flown_without_conflict() {
        let encounters = [
            vec![
                flight(0.0, 0.0, 0.0, 450.0),
                flight(0.0, 29.0, 180.0, 450.0),
            ],
            vec![
                flight(0.0, 0.0, 0.0, 450.0),
                flight(20.0, 20.0, 270.0, 450.0),
            ],
            vec![flight(0.0, 10.0, 0.0, 400.0), flight(0.0, 0.0, 0.0, 500.0)],
            vec![
                flight(0.0, -40.0, 0.0, 450.0),
                flight(40.0, 0.0, 270.0, 440.0),
                flight(0.0, 40.0, 180.0, 460.0),
                flight(-40.0, 0.0, 90.0, 450.0),
            ],
        ];
        for (k, flights) in encounters.into_iter().enumerate() {
            let mut env = env_with(flights.clone());
            assert!(
                !fly(&mut env, &mut NonePolicy).success(),
                "encounter {k} is no conflict"
            );
            let mut env = env_with(flights);
            let m = fly(&mut env, &mut MvpPolicy::new());
            assert!(m.success(), "encounter {k}: {m:?}");
            assert_eq!(
                m.arrived as usize,
                env.flights().len(),
                "encounter {k}: {m:?}"
            );
        }
    }

    #[test]
    fn far_better_than_no_manoeuvres_on_default_scenarios() {
        let (none, _) = success_on_seeds(&mut NonePolicy, 1..=30);
        let (mvp, conflicts) = success_on_seeds(&mut MvpPolicy::new(), 1..=30);
        assert!(
            mvp >= 80.0 && mvp >= none + 40.0,
            "mvp {mvp}% vs none {none}%"
        );
        assert!(
            conflicts < 0.5,
            "{conflicts} conflict pair-steps per episode"
        );
    }

    #[test]
    #[ignore = "measurement: cargo test --release -p airsep --lib policy::mvp -- --ignored --nocapture"]
    fn report_success_rates_on_100_seeds() {
        let policies: [Box<dyn Policy>; 3] = [
            Box::new(NonePolicy),
            Box::new(RoaPolicy::new()),
            Box::new(MvpPolicy::new()),
        ];
        for mut p in policies {
            let (s, c) = success_on_seeds(p.as_mut(), 1..=100);
            println!("{}: success {s:.0}%, conflict pair-steps {c:.2}", p.name());
        }
    }
}
