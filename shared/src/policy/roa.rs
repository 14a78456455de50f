//! The Rules of the Air policy (docs/model.md#roa, thesis 3.2.6, SERA.3210): right-of-way rules
//! decide who manoeuvres, a searched right turn decides by how much. The conflict
//! prediction and neighbour helpers here are shared with the MVP policy.

use super::{Action, Policy};
use crate::geometry::{Vec2, bearing_rad, cpa, velocity};
use crate::sim::Env;
use crate::sim::env::{Flight, SiConfig};
use crate::units::{wrap_2pi, wrap_pi};

/// Look-ahead of the RoA conflict prediction, s (docs/model.md#roa).
pub const ROA_LOOK_AHEAD_S: f64 = 120.0;
/// Half-width of the head-on cone around a flight's nose, deg.
pub const HEAD_ON_DEG: f64 = 15.0;
/// Relative bearing beyond which the other flight is behind (the overtaking sector), deg.
pub const REAR_SECTOR_DEG: f64 = 110.0;

/// Same tolerance as the simulator's turn counter: below it, "direct" would change nothing.
const ON_TRACK_EPS_RAD: f64 = 1e-6;

/// Whether a pair at relative position `r` (intruder minus ownship) and relative velocity
/// `w` is closing and comes nearer than `d_m` within `look_ahead_s`.
///
/// Diverging pairs are never conflicts, even inside `d_m`: they are already resolving.
#[inline]
pub fn predicts_conflict(r: Vec2, w: Vec2, d_m: f64, look_ahead_s: f64) -> bool {
    let c = cpa(r, w, look_ahead_s);
    c.t_s > 0.0 && c.d_m < d_m
}

/// The track and speed a flight would have after action `a`, exactly as `Env::step`
/// applies it.
///
/// Under bank dynamics this is the commanded track and speed the action leaves in
/// force (turns from the flown track, "keep" keeps a turn in progress); under instant
/// dynamics commands and flown values are the same.
pub fn action_outcome(f: &Flight, a: u8, si: &SiConfig) -> (f64, f64) {
    let (t, ct, cv) = (f.track_rad, f.cmd_track_rad, f.cmd_speed_mps);
    match Action::from_index(a) {
        Action::Keep => (ct, cv),
        Action::Direct => (bearing_rad(f.pos, f.target), cv),
        Action::Right(k) => (wrap_2pi(t + k as f64 * si.turn_step_rad), cv),
        Action::Left(k) => (wrap_2pi(t - k as f64 * si.turn_step_rad), cv),
        Action::Faster => (ct, (cv + si.speed_step_mps).min(si.v_max_mps)),
        Action::Slower => (ct, (cv - si.speed_step_mps).max(si.v_min_mps)),
    }
}

/// Whether the flight already flies its bearing to target.
#[inline]
pub fn on_direct_track(f: &Flight) -> bool {
    wrap_pi(f.track_rad - bearing_rad(f.pos, f.target)).abs() < ON_TRACK_EPS_RAD
}

/// Each active flight's intruders within the detection radius, rebuilt from
/// `Env::neighbour_pairs` without reallocating.
#[derive(Debug, Default, Clone)]
pub struct Neighbours {
    start: Vec<u32>,
    ids: Vec<u32>,
    fill: Vec<u32>,
}

impl Neighbours {
    /// Rebuilds the lists for the current state of `env`.
    pub fn build(&mut self, env: &Env) {
        let n = env.flights().len();
        let pairs = env.neighbour_pairs();
        self.start.clear();
        self.start.resize(n + 1, 0);
        for p in pairs {
            self.start[p.i as usize + 1] += 1;
            self.start[p.j as usize + 1] += 1;
        }
        for k in 0..n {
            self.start[k + 1] += self.start[k];
        }
        self.ids.clear();
        self.ids.resize(2 * pairs.len(), 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.start[..n]);
        for p in pairs {
            for (a, b) in [(p.i, p.j), (p.j, p.i)] {
                let at = &mut self.fill[a as usize];
                self.ids[*at as usize] = b;
                *at += 1;
            }
        }
    }

    /// The intruders of flight `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.ids[self.start[i] as usize..self.start[i + 1] as usize]
    }
}

/// An encounter as the ownship sees it, by SERA.3210.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encounter {
    /// Each flight within the head-on cone of the other: both turn right.
    HeadOn,
    /// Converging with the other on the ownship's right: the ownship gives way.
    ConvergingRight,
    /// Converging with the other on the ownship's left while the other has the ownship
    /// on its right: the ownship has right of way.
    ConvergingLeft,
    /// Each has the other on its left, outside the head-on cone: approximately head-on,
    /// so both give way to the right (the rule would otherwise let both stand on).
    PassingLeft,
    /// The ownship approaches the other from its rear sector: the ownship gives way.
    Overtaking,
    /// The other approaches from the ownship's rear sector: the ownship has right of way.
    Overtaken,
}

impl Encounter {
    /// How `own` meets `other`.
    pub fn classify(own: &Flight, other: &Flight) -> Self {
        let th_own = wrap_pi(bearing_rad(own.pos, other.pos) - own.track_rad);
        let th_other = wrap_pi(bearing_rad(other.pos, own.pos) - other.track_rad);
        let head_on = HEAD_ON_DEG.to_radians();
        let rear = REAR_SECTOR_DEG.to_radians();
        if th_own.abs() <= head_on && th_other.abs() <= head_on {
            Encounter::HeadOn
        } else if th_own.abs() > rear {
            Encounter::Overtaken
        } else if th_other.abs() > rear {
            Encounter::Overtaking
        } else if th_own >= 0.0 {
            Encounter::ConvergingRight
        } else if th_other >= 0.0 {
            Encounter::ConvergingLeft
        } else {
            Encounter::PassingLeft
        }
    }

    /// Whether the ownship must manoeuvre.
    pub fn gives_way(self) -> bool {
        !matches!(self, Encounter::ConvergingLeft | Encounter::Overtaken)
    }
}

/// Rules of the Air: the give-way flight turns right by the smallest action that clears
/// every intruder, the stand-on flight holds, and flights clear of conflict on the
/// direct course return to it.
#[derive(Debug, Default, Clone)]
pub struct RoaPolicy {
    nb: Neighbours,
}

impl RoaPolicy {
    /// A policy with the settings of docs/model.md#roa.
    pub fn new() -> Self {
        Self::default()
    }

    fn decide(&self, env: &Env, i: usize) -> u8 {
        // The ownship knows its own state; intruders are as surveillance shows them.
        let flights = env.seen_flights();
        let si = env.si();
        let f = &env.flights()[i];
        let intruders = self.nb.of(i);
        let clear = |vel: Vec2| {
            intruders.iter().all(|&j| {
                let g = &flights[j as usize];
                !predicts_conflict(g.pos - f.pos, g.vel - vel, si.d_alert_m, ROA_LOOK_AHEAD_S)
            })
        };
        let mut in_conflict = false;
        let mut give_way = false;
        for &j in intruders {
            let g = &flights[j as usize];
            if predicts_conflict(g.pos - f.pos, g.vel - f.vel, si.d_alert_m, ROA_LOOK_AHEAD_S) {
                in_conflict = true;
                give_way |= Encounter::classify(f, g).gives_way();
            }
        }
        if give_way {
            // Under bank dynamics a give-way turn already commanded is still being
            // flown: commanding it again from the flown track would keep turning.
            let turning = wrap_pi(f.cmd_track_rad - f.track_rad).abs() > 1e-9;
            if si.bank.is_some() && turning && clear(velocity(f.cmd_speed_mps, f.cmd_track_rad)) {
                return Action::Keep.index();
            }
            return give_way_turn(f, si, clear);
        }
        if in_conflict || on_direct_track(f) {
            return Action::Keep.index();
        }
        // Holding the give-way track until the direct course is clear keeps a flight from
        // turning back into the conflict it just left.
        if clear(velocity(f.speed_mps, bearing_rad(f.pos, f.target))) {
            Action::Direct.index()
        } else {
            Action::Keep.index()
        }
    }
}

/// The smallest right turn (1 deg resolution) whose velocity `clear` accepts, rounded up
/// to a turn action that `clear` also accepts; the largest turn when none does.
fn give_way_turn(f: &Flight, si: &SiConfig, clear: impl Fn(Vec2) -> bool) -> u8 {
    let max_k = 3u8;
    let max_deg = (max_k as f64 * si.turn_step_rad).to_degrees().round() as u32;
    let at = |turn_rad: f64| velocity(f.speed_mps, f.track_rad + turn_rad);
    let Some(deg) = (1..=max_deg).find(|&d| clear(at((d as f64).to_radians()))) else {
        return Action::Right(max_k).index();
    };
    let first_k = ((deg as f64).to_radians() / si.turn_step_rad - 1e-9)
        .ceil()
        .max(1.0) as u8;
    // A larger turn need not clear when several intruders surround the flight.
    (first_k..=max_k)
        .find(|&k| clear(at(k as f64 * si.turn_step_rad)))
        .map_or(Action::Right(max_k), Action::Right)
        .index()
}

impl Policy for RoaPolicy {
    fn name(&self) -> &str {
        "roa"
    }
    fn reads_observations(&self) -> bool {
        false
    }
    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        self.nb.build(env);
        super::act_each_active(env, actions, |i| self.decide(env, i));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::*;

    fn is_right_turn(a: u8) -> bool {
        (2..=4).contains(&a)
    }

    #[test]
    fn head_on_both_turn_right() {
        let env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(0.0, 25.0, 180.0, 450.0),
        ]);
        assert_eq!(
            Encounter::classify(&env.flights()[0], &env.flights()[1]),
            Encounter::HeadOn
        );
        let a = actions_of(&mut RoaPolicy::new(), &env);
        assert!(is_right_turn(a[0]) && is_right_turn(a[1]), "{a:?}");
    }

    #[test]
    fn converging_flight_with_traffic_on_its_right_gives_way() {
        // Flight 1 comes from the east towards flight 0's track: they would meet at (0, 20).
        let env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(20.0, 20.0, 270.0, 450.0),
        ]);
        let f = env.flights();
        assert_eq!(
            Encounter::classify(&f[0], &f[1]),
            Encounter::ConvergingRight
        );
        assert_eq!(Encounter::classify(&f[1], &f[0]), Encounter::ConvergingLeft);
        let a = actions_of(&mut RoaPolicy::new(), &env);
        assert!(is_right_turn(a[0]), "{a:?}");
        assert_eq!(a[1], 0, "the flight with the other on its left holds");
    }

    #[test]
    fn overtaking_flight_gives_way_and_the_slower_one_holds() {
        let env = env_with(vec![
            flight(0.0, 10.0, 0.0, 400.0),
            flight(0.0, 0.0, 0.0, 500.0),
        ]);
        let f = env.flights();
        assert_eq!(Encounter::classify(&f[1], &f[0]), Encounter::Overtaking);
        assert_eq!(Encounter::classify(&f[0], &f[1]), Encounter::Overtaken);
        let a = actions_of(&mut RoaPolicy::new(), &env);
        assert_eq!(a[0], 0, "the flight ahead holds");
        assert!(is_right_turn(a[1]), "{a:?}");
    }

    #[test]
    fn left_to_left_pass_outside_the_head_on_cone_makes_both_give_way() {
        // Each sees the other about 20 deg to its left: the plain converging rule would
        // let both stand on.
        let env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(-7.0, 20.0, 180.0, 450.0),
        ]);
        let f = env.flights();
        assert_eq!(Encounter::classify(&f[0], &f[1]), Encounter::PassingLeft);
        assert_eq!(Encounter::classify(&f[1], &f[0]), Encounter::PassingLeft);
        let a = actions_of(&mut RoaPolicy::new(), &env);
        assert!(is_right_turn(a[0]) && is_right_turn(a[1]), "{a:?}");
    }

    #[test]
    fn give_way_turn_is_the_smallest_action_that_clears() {
        // Overtaking 100 kt faster from 16 NM behind: 22 deg is the smallest clearing turn,
        // so the action is the 30 deg one, and 15 deg would not have done.
        let env = env_with(vec![
            flight(0.0, 16.0, 0.0, 400.0),
            flight(0.0, 0.0, 0.0, 500.0),
        ]);
        let a = actions_of(&mut RoaPolicy::new(), &env)[1];
        assert_eq!(a, Action::Right(2).index());
        let (f, g, si) = (&env.flights()[1], &env.flights()[0], env.si());
        let conflict_after = |turn_deg: f64| {
            let v = velocity(f.speed_mps, f.track_rad + turn_deg.to_radians());
            predicts_conflict(g.pos - f.pos, g.vel - v, si.d_alert_m, ROA_LOOK_AHEAD_S)
        };
        assert!(conflict_after(21.0) && !conflict_after(22.0) && conflict_after(15.0));
    }

    #[test]
    fn action_outcome_matches_the_simulator() {
        for a in 0..crate::policy::NUM_ACTIONS as u8 {
            let mut env = env_with(vec![flight_off_course(0.0, 0.0, 10.0, 70.0, 450.0)]);
            let want = action_outcome(&env.flights()[0], a, env.si());
            env.step(&[a]);
            let f = env.flights()[0];
            assert!(
                (f.track_rad - want.0).abs() < 1e-12 && f.speed_mps == want.1,
                "action {a}"
            );
        }
    }

    #[test]
    fn no_conflict_keeps_or_goes_direct() {
        let env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight_off_course(100.0, 0.0, 0.0, 60.0, 450.0),
            // Parallel, same speed, 20 NM abeam: never closer.
            flight(20.0, 0.0, 0.0, 450.0),
        ]);
        let a = actions_of(&mut RoaPolicy::new(), &env);
        assert_eq!(a, vec![0, 1, 0]);
    }

    #[test]
    fn stand_on_flight_off_track_holds_while_in_conflict() {
        // Flight 0 is off its course but has right of way: it must not turn back into the
        // give-way flight's path.
        let env = env_with(vec![
            flight_off_course(0.0, 0.0, 0.0, 30.0, 450.0),
            flight(-20.0, 20.0, 90.0, 450.0),
        ]);
        let a = actions_of(&mut RoaPolicy::new(), &env);
        assert_eq!(a[0], 0);
        assert!(is_right_turn(a[1]), "{a:?}");
    }

    #[test]
    fn gives_way_then_holds_then_returns_once_without_oscillating() {
        let mut env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(20.0, 20.0, 270.0, 450.0),
        ]);
        let mut p = RoaPolicy::new();
        let mut seq = Vec::new();
        let mut actions = vec![0u8; 2];
        while !env.is_over() {
            p.act(&env, &mut actions);
            seq.push(actions[0]);
            env.step(&actions);
        }
        assert!(env.metrics().success(), "{:?}", env.metrics());
        assert_eq!(env.flights()[0].status, crate::sim::FlightStatus::Arrived);
        // Phases: right turns, holding, one turn back to target, then on course.
        let turns = seq.iter().take_while(|&&a| is_right_turn(a)).count();
        assert!(turns >= 1, "{seq:?}");
        let rest = &seq[turns..];
        let back = rest
            .iter()
            .position(|&a| a == 1)
            .expect("returns to target");
        assert!(rest[..back].iter().all(|&a| a == 0), "{seq:?}");
        assert!(rest[back + 1..].iter().all(|&a| a == 0), "{seq:?}");
    }

    #[test]
    fn four_way_crossing_is_flown_without_conflict() {
        let mut env = env_with(vec![
            flight(0.0, -40.0, 0.0, 450.0),
            flight(40.0, 0.0, 270.0, 440.0),
            flight(0.0, 40.0, 180.0, 460.0),
            flight(-40.0, 0.0, 90.0, 450.0),
        ]);
        let m = fly(&mut env, &mut RoaPolicy::new());
        assert!(m.success(), "{m:?}");
    }

    #[test]
    fn clearly_better_than_no_manoeuvres_on_default_scenarios() {
        let (none, _) = success_on_seeds(&mut super::super::none::NonePolicy, 1..=30);
        let (roa, _) = success_on_seeds(&mut RoaPolicy::new(), 1..=30);
        assert!(roa >= none + 30.0, "roa {roa}% vs none {none}%");
    }

    #[test]
    fn neighbour_lists_are_symmetric_and_complete() {
        let env = env_with(vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(10.0, 0.0, 0.0, 450.0),
            flight(100.0, 0.0, 0.0, 450.0),
            flight(0.0, 20.0, 0.0, 450.0),
        ]);
        let mut nb = Neighbours::default();
        nb.build(&env);
        let sorted = |i: usize| {
            let mut v = nb.of(i).to_vec();
            v.sort();
            v
        };
        assert_eq!(sorted(0), vec![1, 3]);
        assert_eq!(sorted(1), vec![0, 3]);
        assert_eq!(sorted(2), Vec::<u32>::new());
        assert_eq!(sorted(3), vec![0, 1]);
    }
}
