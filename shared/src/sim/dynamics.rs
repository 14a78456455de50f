//! How an action becomes motion: the thesis' instant turns (docs/model.md#actions) and the bank-angle
//! dynamics of realistic traffic (docs/model.md, Realistic traffic), where actions set
//! commanded track and speed that the flight reaches at a turn rate and an acceleration.

use crate::geometry::{Vec2, bearing_rad};
use crate::sim::action::Action;
use crate::units::{wrap_2pi, wrap_pi};

/// Standard gravity, m/s^2.
pub const G_MPS2: f64 = 9.806_65;

/// Below this remaining angle (rad) a turn is complete.
const TURN_DONE_RAD: f64 = 1e-12;

/// The steering increments an action applies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steps {
    /// Turn increment, rad.
    pub turn_rad: f64,
    /// Speed increment, m/s.
    pub speed_mps: f64,
    /// Slowest speed, m/s.
    pub v_min_mps: f64,
    /// Fastest speed, m/s.
    pub v_max_mps: f64,
}

/// Track and speed after action `a` from `(track, speed)`, both relative actions applied
/// to the given base values: the thesis' instant steering, and under bank dynamics the
/// new commands (turns relative to the flown track, speed steps to the commanded speed).
pub fn steer(
    track_rad: f64,
    speed_mps: f64,
    pos: Vec2,
    target: Vec2,
    a: Action,
    st: &Steps,
) -> (f64, f64) {
    match a {
        Action::Keep => (track_rad, speed_mps),
        Action::Direct => (bearing_rad(pos, target), speed_mps),
        Action::Right(k) => (wrap_2pi(track_rad + k as f64 * st.turn_rad), speed_mps),
        Action::Left(k) => (wrap_2pi(track_rad - k as f64 * st.turn_rad), speed_mps),
        Action::Faster => (track_rad, (speed_mps + st.speed_mps).min(st.v_max_mps)),
        Action::Slower => (track_rad, (speed_mps - st.speed_mps).max(st.v_min_mps)),
    }
}

/// A continuous command for one flight: the commanded track and speed set directly,
/// instead of through a discrete action (continuous-command policies such as `mvp_bs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Commanded compass track, rad (wrapped to [0, 2pi) when applied).
    pub track_rad: f64,
    /// Commanded speed, m/s (clamped to the flight's speed range when applied).
    pub speed_mps: f64,
}

impl Command {
    /// The command as the simulator flies it: track wrapped, speed inside `st`'s range.
    pub fn applied(self, st: &Steps) -> (f64, f64) {
        (
            wrap_2pi(self.track_rad),
            self.speed_mps.clamp(st.v_min_mps, st.v_max_mps),
        )
    }
}

/// Bank-angle dynamics constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bank {
    /// g tan(bank angle), m/s^2: the turn rate is this over the true airspeed.
    pub g_tan_bank_mps2: f64,
    /// Acceleration toward the commanded speed, m/s^2.
    pub accel_mps2: f64,
}

/// Where one step of bank dynamics leaves a flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// New position, m.
    pub pos: Vec2,
    /// New track, rad in [0, 2pi).
    pub track_rad: f64,
    /// New speed, m/s.
    pub speed_mps: f64,
    /// Distance flown in the step, m.
    pub flown_m: f64,
}

/// A compass unit vector remembered with its angle: `from_compass` is a sin_cos call,
/// and a flight on a straight leg asks for the same one every step.
#[derive(Debug, Clone, Copy)]
pub struct UnitCache {
    angle_rad: f64,
    unit: Vec2,
}

impl Default for UnitCache {
    fn default() -> Self {
        // NaN matches no angle a flight flies.
        Self {
            angle_rad: f64::NAN,
            unit: Vec2::default(),
        }
    }
}

impl UnitCache {
    /// `Vec2::from_compass(angle_rad)`, computed only when the angle changed.
    #[inline]
    pub fn of(&mut self, angle_rad: f64) -> Vec2 {
        if angle_rad.to_bits() != self.angle_rad.to_bits() {
            self.angle_rad = angle_rad;
            self.unit = Vec2::from_compass(angle_rad);
        }
        self.unit
    }

    /// `Vec2::from_compass(angle_rad)` if it is the angle held, without computing it.
    #[inline]
    pub fn cached(&self, angle_rad: f64) -> Option<Vec2> {
        (angle_rad.to_bits() == self.angle_rad.to_bits()).then_some(self.unit)
    }
}

impl Bank {
    /// The turn rate at `speed_mps`, rad/s.
    pub fn turn_rate_rad_s(&self, speed_mps: f64) -> f64 {
        self.g_tan_bank_mps2 / speed_mps
    }

    /// Flies `dt_s` toward the commands: the speed ramps linearly to its command, and
    /// the track turns the short way at g tan(bank) / V along the exact circular arc,
    /// then holds. With a speed change in the same step the arc is flown at the step's
    /// mean speed (exact when the speed is constant, which is when radii are measured).
    pub fn fly(
        &self,
        pos: Vec2,
        track_rad: f64,
        speed_mps: f64,
        cmd_track_rad: f64,
        cmd_speed_mps: f64,
        dt_s: f64,
    ) -> Motion {
        let mut unit = UnitCache::default();
        self.fly_cached(
            pos,
            track_rad,
            speed_mps,
            cmd_track_rad,
            cmd_speed_mps,
            dt_s,
            &mut unit,
        )
    }

    /// `fly`, with the unit vector of the straight leg's track taken from `unit` (the
    /// flight's own cache: the same bits as computing it, without the sin_cos).
    #[allow(clippy::too_many_arguments)]
    pub fn fly_cached(
        &self,
        pos: Vec2,
        track_rad: f64,
        speed_mps: f64,
        cmd_track_rad: f64,
        cmd_speed_mps: f64,
        dt_s: f64,
        unit: &mut UnitCache,
    ) -> Motion {
        let dv = cmd_speed_mps - speed_mps;
        let t_speed = dv.abs() / self.accel_mps2;
        let (speed_end, dist) = if t_speed >= dt_s {
            let v1 = speed_mps + dv.signum() * self.accel_mps2 * dt_s;
            (v1, 0.5 * (speed_mps + v1) * dt_s)
        } else {
            (
                cmd_speed_mps,
                0.5 * (speed_mps + cmd_speed_mps) * t_speed + cmd_speed_mps * (dt_s - t_speed),
            )
        };
        let v_mean = dist / dt_s;
        let delta = wrap_pi(cmd_track_rad - track_rad);
        if delta.abs() <= TURN_DONE_RAD {
            return Motion {
                pos: pos + unit.of(cmd_track_rad) * dist,
                track_rad: cmd_track_rad,
                speed_mps: speed_end,
                flown_m: dist,
            };
        }
        let omega = self.turn_rate_rad_s(v_mean);
        let t_turn = delta.abs() / omega;
        let tau = t_turn.min(dt_s);
        let side = delta.signum();
        let chi_end = if t_turn <= dt_s {
            cmd_track_rad
        } else {
            wrap_2pi(track_rad + side * omega * tau)
        };
        // Velocity (V sin chi, V cos chi) with chi = chi0 + side omega t, integrated.
        let radius = v_mean / omega;
        let chi0 = track_rad;
        let chi1 = track_rad + side * omega * tau;
        let arc = Vec2::new(
            side * radius * (chi0.cos() - chi1.cos()),
            side * radius * (chi1.sin() - chi0.sin()),
        );
        let straight = unit.of(chi_end) * (v_mean * (dt_s - tau));
        Motion {
            pos: pos + arc + straight,
            track_rad: chi_end,
            speed_mps: speed_end,
            flown_m: dist,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::kt_to_mps;

    fn bank25() -> Bank {
        Bank {
            g_tan_bank_mps2: G_MPS2 * 25f64.to_radians().tan(),
            accel_mps2: kt_to_mps(1.0),
        }
    }

    #[test]
    fn a_45_degree_turn_takes_the_predicted_time_on_a_circle_of_radius_v_over_omega() {
        let b = bank25();
        let v = kt_to_mps(450.0);
        let omega = G_MPS2 * 25f64.to_radians().tan() / v;
        let t_pred = 45f64.to_radians() / omega;
        // Integrate in small steps so the completion time is resolved to 0.01 s.
        let dt = 0.01;
        let (mut pos, mut track) = (Vec2::default(), 0.0);
        let cmd = 45f64.to_radians();
        let mut t = 0.0;
        let mut done_at = None;
        let mut path = vec![pos];
        while t < t_pred + 10.0 {
            let m = b.fly(pos, track, v, cmd, v, dt);
            (pos, track) = (m.pos, m.track_rad);
            t += dt;
            if done_at.is_none() && track == cmd {
                done_at = Some(t);
            }
            if done_at.is_none() {
                path.push(pos);
            }
        }
        let done = done_at.expect("turn completes");
        assert!((done - t_pred).abs() <= dt + 1e-9, "{done} vs {t_pred}");
        assert!((30.0..45.0).contains(&t_pred), "{t_pred}");
        // A right turn from north: the centre lies east of the start at V / omega.
        let radius = v / omega;
        let centre = Vec2::new(radius, 0.0);
        for p in &path {
            assert!(((*p - centre).norm() - radius).abs() < 1e-6 * radius);
        }
        // One big step flies the same arc as many small ones.
        let one = b.fly(Vec2::default(), 0.0, v, cmd, v, t);
        assert!((one.pos - pos).norm() < 1e-6, "{:?} vs {:?}", one.pos, pos);
    }

    #[test]
    fn a_cached_straight_leg_flies_the_same_bits_as_a_fresh_one() {
        let b = bank25();
        let mut unit = UnitCache::default();
        let (mut pos, mut track, mut v) = (Vec2::new(1.0e4, -3.0e3), 0.3, kt_to_mps(440.0));
        // Straight, a turn to a new command, straight on it, a speed change, another turn:
        // the cache is reused across legs and must never hand out a stale direction.
        let legs = [
            (0.3, 440.0),
            (1.2, 440.0),
            (1.2, 460.0),
            (5.9, 450.0),
            (5.9, 450.0),
        ];
        let mut cached_hits = 0;
        for (cmd_track, cmd_kt) in legs {
            for _ in 0..40 {
                let fresh = b.fly(pos, track, v, cmd_track, kt_to_mps(cmd_kt), 5.0);
                let before = unit.angle_rad.to_bits();
                let cached =
                    b.fly_cached(pos, track, v, cmd_track, kt_to_mps(cmd_kt), 5.0, &mut unit);
                cached_hits += usize::from(before == unit.angle_rad.to_bits());
                assert_eq!(fresh.pos.x.to_bits(), cached.pos.x.to_bits());
                assert_eq!(fresh.pos.y.to_bits(), cached.pos.y.to_bits());
                assert_eq!(fresh, cached);
                (pos, track, v) = (fresh.pos, fresh.track_rad, fresh.speed_mps);
            }
        }
        // Most steps fly straight on a direction already cached.
        assert!(cached_hits > 100, "{cached_hits}");
    }

    #[test]
    fn a_speed_change_takes_dv_over_accel() {
        let b = bank25();
        let (v0, v1) = (kt_to_mps(450.0), kt_to_mps(460.0));
        let dt = 1.0;
        let mut v = v0;
        let mut reached = None;
        for k in 1..=20 {
            let m = b.fly(Vec2::default(), 0.0, v, 0.0, v1, dt);
            v = m.speed_mps;
            if reached.is_none() && v == v1 {
                reached = Some(k);
            }
            if reached.is_none() {
                assert!((v - (v0 + kt_to_mps(1.0) * k as f64)).abs() < 1e-9);
            }
        }
        // (460 - 450) kt at 1 kt/s: 10 s.
        assert_eq!(reached, Some(10));
        // Distance over a ramp is the mean speed times the time.
        let m = b.fly(Vec2::default(), 0.0, v0, 0.0, v1, 10.0);
        assert!((m.flown_m - 0.5 * (v0 + v1) * 10.0).abs() < 1e-9);
    }
}
