//! The per-flight step reward (docs/model.md#reward, thesis eq. 3.10), continuous in d.

use crate::config::RewardConfig;

/// Alert penalty shape: (d_alert - d) / d_alert inside the alert distance, else 0.
#[inline]
pub fn g_alert(d_closest: f64, d_alert: f64) -> f64 {
    if d_closest <= d_alert {
        (d_alert - d_closest) / d_alert
    } else {
        0.0
    }
}

/// Conflict penalty shape: (d_min - d) / d_min inside the minimum separation, else 0.
#[inline]
pub fn g_conflict(d_closest: f64, d_min: f64) -> f64 {
    if d_closest <= d_min {
        (d_min - d_closest) / d_min
    } else {
        0.0
    }
}

/// Reward of one flight for one step. `track_error_rad` is |track - bearing to target|
/// wrapped to [0, pi]; `left_traffic` drops the separation terms for a flight that
/// became done this step. Distances in any one unit.
#[inline]
pub fn step_reward(
    k: &RewardConfig,
    track_error_rad: f64,
    d_closest: f64,
    d_min: f64,
    d_alert: f64,
    left_traffic: bool,
) -> f64 {
    let on_track = track_error_rad < k.track_tolerance_deg.to_radians();
    step_reward_on_track(k, on_track, d_closest, d_min, d_alert, left_traffic)
}

/// `step_reward` given only whether the track error is within the tolerance, the one
/// thing it reads of the error (the simulator decides that without the exact bearing).
#[inline]
pub fn step_reward_on_track(
    k: &RewardConfig,
    on_track: bool,
    d_closest: f64,
    d_min: f64,
    d_alert: f64,
    left_traffic: bool,
) -> f64 {
    let bonus = if on_track { k.k_track } else { 0.0 };
    if left_traffic {
        return bonus;
    }
    bonus - k.k_alert * g_alert(d_closest, d_alert) - k.k_conflict * g_conflict(d_closest, d_min)
}

/// The shaping terms of a flight's step beyond eq. 3.10 (all 0 under the thesis
/// reward): progress towards the target, and the arrival bonus or exit penalty of the
/// step it became done in. `progress` is the distance-to-target reduction of the step
/// over `v_max x dt` (in [-1, 1]).
#[inline]
pub fn shaping_reward(k: &RewardConfig, progress: f64, arrived: bool, exited: bool) -> f64 {
    let mut r = k.k_progress * progress;
    if arrived {
        r += k.k_arrive;
    }
    if exited {
        r -= k.k_exit;
    }
    r
}

/// The workload penalty of a flight's step (docs/model.md#reward; 0 under the thesis reward):
/// `k_workload` when the step's action changed its track or speed.
#[inline]
pub fn workload_penalty(k: &RewardConfig, changed: bool) -> f64 {
    if changed { k.k_workload } else { 0.0 }
}

/// The reward with its per-step terms expressed per flight-hour (`train.reward_per_hour`,
/// docs/model.md, Levers for dense traffic): the track bonus, the alert and conflict
/// penalties and the progress term accrue every step a flight flies, so each is scaled
/// by `dt_s / 3600` and then sums over a flight to its weight times the hours it spent
/// in that state (hours inside d_min for `k_conflict`, at full closing speed for
/// `k_progress`), whatever the step length. The arrival bonus, exit penalty and workload
/// penalty are per event and stay as they are.
pub fn per_flight_hour(k: &RewardConfig, dt_s: f64) -> RewardConfig {
    let hours_per_step = dt_s / 3600.0;
    RewardConfig {
        k_track: k.k_track * hours_per_step,
        k_alert: k.k_alert * hours_per_step,
        k_conflict: k.k_conflict * hours_per_step,
        k_progress: k.k_progress * hours_per_step,
        ..k.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_hour_terms_sum_to_weight_times_hours_whatever_the_step() {
        let k = RewardConfig {
            k_progress: 0.5,
            k_workload: 0.2,
            ..RewardConfig::default()
        };
        // Half an hour inside d_min at 1 NM (of 5), on track: flown with 5 s and 1 s steps.
        for dt_s in [5.0, 1.0] {
            let h = per_flight_hour(&k, dt_s);
            let steps = (1800.0 / dt_s) as usize;
            let ret: f64 = (0..steps)
                .map(|_| step_reward(&h, 0.0, 1.0, 5.0, 15.0, false))
                .sum();
            let want = 0.5 * (k.k_track - k.k_alert * (14.0 / 15.0) - k.k_conflict * 0.8);
            assert!((ret - want).abs() < 1e-9, "dt {dt_s}: {ret} vs {want}");
            // Events are not rates.
            assert_eq!(shaping_reward(&h, 0.0, true, false), k.k_arrive);
            assert_eq!(shaping_reward(&h, 0.0, false, true), -k.k_exit);
            assert_eq!(workload_penalty(&h, true), k.k_workload);
            assert!((shaping_reward(&h, 1.0, false, false) - 0.5 * dt_s / 3600.0).abs() < 1e-15);
        }
    }

    fn r(d: f64) -> f64 {
        step_reward(&RewardConfig::thesis(), 0.0, d, 5.0, 15.0, false)
    }

    #[test]
    fn values_by_hand() {
        assert!((r(30.0) - 0.1).abs() < 1e-12);
        assert!((r(10.0) - (0.1 - 1.0 / 3.0)).abs() < 1e-12);
        // Inside d_min both penalties apply: at 2.5 NM, alert 12.5/15 and conflict 0.5.
        assert!((r(2.5) - (0.1 - 12.5 / 15.0 - 5.0)).abs() < 1e-12);
        // Off track by 1 degree or more: no bonus; the window is open, not closed.
        let k = RewardConfig::thesis();
        assert_eq!(
            step_reward(&k, 1.0f64.to_radians(), 30.0, 5.0, 15.0, false),
            0.0
        );
        assert_eq!(
            step_reward(&k, 0.99f64.to_radians(), 30.0, 5.0, 15.0, false),
            0.1
        );
        // A flight that left the traffic keeps only its bonus.
        assert_eq!(step_reward(&k, 0.0, 1.0, 5.0, 15.0, true), 0.1);
    }

    #[test]
    fn shaping_terms_are_off_in_the_thesis_reward_and_add_up_when_on() {
        let t = RewardConfig::thesis();
        assert_eq!(t.k_progress + t.k_arrive + t.k_exit, 0.0);
        let d = RewardConfig::default();
        assert_eq!(d, RewardConfig::shaped());
        assert_eq!((d.k_arrive, d.k_exit, d.k_progress), (10.0, 10.0, 0.0));
        assert_eq!(
            (d.k_track, d.k_alert, d.k_conflict),
            (t.k_track, t.k_alert, t.k_conflict)
        );
        assert_eq!(shaping_reward(&t, 1.0, true, false), 0.0);
        assert_eq!(shaping_reward(&t, -1.0, false, true), 0.0);
        let k = RewardConfig {
            k_progress: 0.2,
            k_arrive: 3.0,
            k_exit: 5.0,
            ..t
        };
        assert!((shaping_reward(&k, 1.0, false, false) - 0.2).abs() < 1e-12);
        assert!((shaping_reward(&k, -0.5, false, false) + 0.1).abs() < 1e-12);
        assert!((shaping_reward(&k, 0.5, true, false) - 3.1).abs() < 1e-12);
        assert!((shaping_reward(&k, 0.0, false, true) + 5.0).abs() < 1e-12);
    }

    #[test]
    fn continuous_and_monotone_at_thresholds() {
        for &t in &[5.0, 15.0] {
            let eps = 1e-9;
            assert!((r(t - eps) - r(t + eps)).abs() < 1e-6, "jump at {t}");
        }
        let mut prev = r(0.0);
        for i in 1..=4000 {
            let cur = r(i as f64 * 0.01);
            assert!(cur >= prev - 1e-12, "not monotone at {}", i as f64 * 0.01);
            prev = cur;
        }
    }
}
