//! The scenario and reward configuration (docs/model.md), with the thesis' defaults.
//!
//! Values are kept in the users' units (NM, kt, deg, s) so that `config.toml` reads
//! like the thesis' tables; the simulator converts them once at construction.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A configuration value outside its allowed range.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("configuration field `{field}`: {expected} (got {got})")]
pub struct ConfigError {
    /// The field, dotted path as in config.toml.
    pub field: String,
    /// What was expected.
    pub expected: String,
    /// The value seen.
    pub got: String,
}

impl ConfigError {
    /// An error for `field` that expected `expected` but got `got`.
    pub fn new(field: &str, expected: &str, got: impl ToString) -> Self {
        Self {
            field: field.into(),
            expected: expected.into(),
            got: got.to_string(),
        }
    }
}

/// Reward constants (docs/model.md#reward, thesis eq. 3.10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Bonus per step while the track is within `track_tolerance_deg` of the bearing to target.
    pub k_track: f64,
    /// Weight of the alert penalty (d_closest inside the alert distance).
    pub k_alert: f64,
    /// Weight of the conflict penalty (d_closest inside the minimum separation).
    pub k_conflict: f64,
    /// Half-width of the track bonus window, degrees.
    pub track_tolerance_deg: f64,
    /// Progress shaping (not in the thesis; 0 = off): bonus per step of
    /// `k_progress x (reduction of the distance to target) / (v_max x dt)`, so flying
    /// straight at the target at full speed earns `k_progress` a step and flying away
    /// costs as much. It makes reaching the target worth more than loitering on track.
    pub k_progress: f64,
    /// Terminal bonus when a flight arrives at its target (not in the thesis; 0 = off).
    pub k_arrive: f64,
    /// Terminal penalty when a flight leaves the sector away from its target (not in
    /// the thesis; 0 = off): stops a policy from resolving conflicts by pushing flights out.
    pub k_exit: f64,
    /// Workload penalty (not in the thesis; 0 = off): charged on every step whose
    /// action changed the flight's track or speed, so that needless turns and speed
    /// changes cost something (the thesis' controller-workload concern).
    pub k_workload: f64,
}

/// The default is the thesis' eq. 3.10 plus an arrival bonus and an exit penalty of 10
/// each (`RewardConfig::shaped`): measured better (docs/results.md). Under the thesis
/// reward alone a flight earns 0.1 a step on track for as long as it flies, so arriving
/// ends a stream worth up to 0.1 / (1 - gamma) = 5 and exiting costs nothing more: the
/// trained DQN kept 100% conflict-free episodes but delayed arrivals and pushed about
/// 2 flights in 10 out of the sector. `RewardConfig::thesis()` stays available.
impl Default for RewardConfig {
    fn default() -> Self {
        Self::shaped()
    }
}

impl RewardConfig {
    /// The default: eq. 3.10 with `k_arrive = 10` and `k_exit = 10` (no progress term).
    pub fn shaped() -> Self {
        Self {
            k_arrive: 10.0,
            k_exit: 10.0,
            ..Self::thesis()
        }
    }

    /// The thesis' eq. 3.10 (docs/model.md#reward): no progress, arrival or exit terms.
    pub fn thesis() -> Self {
        Self {
            k_track: 0.1,
            k_alert: 1.0,
            k_conflict: 10.0,
            track_tolerance_deg: 1.0,
            k_progress: 0.0,
            k_arrive: 0.0,
            k_exit: 0.0,
            k_workload: 0.0,
        }
    }
}

/// Everything that defines a scenario and its dynamics (docs/model.md#scenario, thesis Table 4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Number of flights N, all present at step 0.
    pub flights: usize,
    /// Time step, seconds.
    pub dt_s: f64,
    /// Smallest sector area for 10 flights, NM^2; scaled by flights / 10.
    pub min_area_nm2: f64,
    /// Largest sector area for 10 flights, NM^2; scaled by flights / 10.
    pub max_area_nm2: f64,
    /// Slowest cruise speed, kt.
    pub min_speed_kt: f64,
    /// Fastest cruise speed, kt.
    pub max_speed_kt: f64,
    /// Episode length limit, steps.
    pub max_steps: u32,
    /// Minimum separation d_min, NM: closer is a conflict (loss of separation).
    pub min_separation_nm: f64,
    /// Alert distance d_alert, NM: closer is penalised.
    pub alert_distance_nm: f64,
    /// Detection radius d_det, NM: intruders beyond it are not observed.
    pub detection_radius_nm: f64,
    /// Turn increment of the turn actions, degrees.
    pub turn_step_deg: f64,
    /// Speed increment of the speed actions, kt.
    pub speed_step_kt: f64,
    /// Smallest distance between two flights at spawn, NM.
    pub spawn_separation_nm: f64,
    /// Arrival tolerance as a multiple of max speed x dt.
    pub arrival_tolerance_factor: f64,
    /// Cap on the observed time to CPA, minutes.
    pub tcpa_cap_min: f64,
    /// Redraws allowed per flight before reset fails with an error.
    pub spawn_max_tries: u32,
    /// Reward constants.
    pub reward: RewardConfig,
    /// Observation layout written (`"thesis35"` or `"boundary40"`, docs/model.md#observation).
    pub obs_layout: crate::obs::ObsLayout,
    /// Shielded dynamics (not in the thesis): an action that would carry its flight out
    /// of the sector on this step is flown as "direct" instead (which never leaves a
    /// convex sector). Training with it on teaches the DQN what its actions do behind
    /// the shield; `eval --policy NAME+shield` is the evaluation-side equivalent. Default false.
    pub exit_shield: bool,
    /// Turn dynamics (docs/model.md, Realistic traffic): `"instant"` (the thesis, default)
    /// or `"bank"` (commands flown at a bank-angle turn rate and an acceleration).
    pub dynamics: Option<Dynamics>,
    /// Bank angle of "bank" turns, degrees (default 25): turn rate g tan(bank) / V.
    pub bank_deg: Option<f64>,
    /// Speed change rate toward the commanded speed under "bank", kt/s (default 1).
    pub accel_kt_s: Option<f64>,
    /// Delay between an action and its effect, s (default 0; a multiple of dt_s).
    pub response_delay_s: Option<f64>,
    /// Traffic: `"snapshot"` (all flights at step 0, the thesis, default) or
    /// `"continuous"` (Poisson entries on the boundary at a steady density).
    pub traffic: Option<Traffic>,
    /// Continuous traffic density, flights per 10,000 NM^2 (default 10).
    pub density: Option<f64>,
    /// Continuous traffic episode length, simulated minutes (default 60).
    pub duration_min: Option<f64>,
    /// An entering flight closer than this to an active one waits a step, NM (default 2 x d_min).
    pub entry_sep_nm: Option<f64>,
    /// Standard deviation of the observed position error of other flights, NM per axis (default 0).
    pub noise_pos_nm: Option<f64>,
    /// Standard deviation of the observed velocity error of other flights, kt per axis (default 0).
    pub noise_vel_kt: Option<f64>,
    /// Share of flights that fly direct and ignore every policy (default 0).
    pub non_responding: Option<f64>,
    /// MVP's conflict look-ahead, s (default: 300, the policy's own default).
    pub mvp_lookahead_s: Option<f64>,
    /// MVP's resolution zone radius, NM (default: d_alert, the thesis mapping).
    pub mvp_rpz_nm: Option<f64>,
    /// MVP's resolution margin on the zone (default 1.05).
    pub mvp_margin: Option<f64>,
    /// MVP holds a resolution until the pair is past CPA, then flies direct (default false).
    pub mvp_hold_until_cpa: Option<bool>,
    /// `mvp_bs`'s conflict look-ahead, s, where its best differs from mvp's (default:
    /// `mvp_lookahead_s`).
    pub mvp_bs_lookahead_s: Option<f64>,
    /// `mvp_bs`'s resolution margin on the zone, where its best differs from mvp's
    /// (default: `mvp_margin`).
    pub mvp_bs_margin: Option<f64>,
}

/// How commands become motion (docs/model.md, Realistic traffic).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Dynamics {
    /// Turns and speed changes take effect at once (the thesis).
    #[default]
    Instant,
    /// Actions set commanded track and speed, flown at a bank-angle turn rate and an acceleration.
    Bank,
}

/// How flights come into the sector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Traffic {
    /// Every flight exists at step 0 (the thesis).
    #[default]
    Snapshot,
    /// A steady density held by Poisson entries on the boundary, for a fixed duration.
    Continuous,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            flights: 10,
            dt_s: 5.0,
            min_area_nm2: 15_625.0,
            max_area_nm2: 40_000.0,
            min_speed_kt: 400.0,
            max_speed_kt: 500.0,
            max_steps: 350,
            min_separation_nm: 5.0,
            alert_distance_nm: 15.0,
            detection_radius_nm: 30.0,
            turn_step_deg: 15.0,
            speed_step_kt: 5.0,
            spawn_separation_nm: 25.0,
            arrival_tolerance_factor: 1.05,
            tcpa_cap_min: 10.0,
            spawn_max_tries: 10_000,
            reward: RewardConfig::default(),
            obs_layout: crate::obs::ObsLayout::default(),
            exit_shield: false,
            dynamics: None,
            bank_deg: None,
            accel_kt_s: None,
            response_delay_s: None,
            traffic: None,
            density: None,
            duration_min: None,
            entry_sep_nm: None,
            noise_pos_nm: None,
            noise_vel_kt: None,
            non_responding: None,
            mvp_lookahead_s: None,
            mvp_rpz_nm: None,
            mvp_margin: None,
            mvp_hold_until_cpa: None,
            mvp_bs_lookahead_s: None,
            mvp_bs_margin: None,
        }
    }
}

impl SimConfig {
    /// The default configuration with `n` flights (areas scale with it).
    pub fn with_flights(n: usize) -> Self {
        Self {
            flights: n,
            ..Self::default()
        }
    }

    /// The turn dynamics in force.
    pub fn dynamics(&self) -> Dynamics {
        self.dynamics.unwrap_or_default()
    }
    /// Bank angle, degrees.
    pub fn bank_deg(&self) -> f64 {
        self.bank_deg.unwrap_or(25.0)
    }
    /// Acceleration toward the commanded speed, kt/s.
    pub fn accel_kt_s(&self) -> f64 {
        self.accel_kt_s.unwrap_or(1.0)
    }
    /// Response delay, s.
    pub fn response_delay_s(&self) -> f64 {
        self.response_delay_s.unwrap_or(0.0)
    }
    /// Response delay in whole steps.
    pub fn response_delay_steps(&self) -> usize {
        (self.response_delay_s() / self.dt_s).round() as usize
    }
    /// The traffic mode in force.
    pub fn traffic(&self) -> Traffic {
        self.traffic.unwrap_or_default()
    }
    /// Continuous traffic density, flights per 10,000 NM^2.
    pub fn density(&self) -> f64 {
        self.density.unwrap_or(10.0)
    }
    /// The traffic in words, as headers print it: the flight count of a snapshot
    /// scenario, the density and duration of continuous traffic (whose count varies).
    pub fn traffic_phrase(&self) -> String {
        match self.traffic() {
            Traffic::Snapshot => format!("{} flights", self.flights),
            Traffic::Continuous => format!(
                "continuous traffic at {} flights per 10,000 NM^2 for {} min",
                self.density(),
                self.duration_min()
            ),
        }
    }
    /// Continuous episode length, minutes.
    pub fn duration_min(&self) -> f64 {
        self.duration_min.unwrap_or(60.0)
    }
    /// Entry separation, NM.
    pub fn entry_sep_nm(&self) -> f64 {
        self.entry_sep_nm.unwrap_or(2.0 * self.min_separation_nm)
    }
    /// Observed position error, NM per axis.
    pub fn noise_pos_nm(&self) -> f64 {
        self.noise_pos_nm.unwrap_or(0.0)
    }
    /// Observed velocity error, kt per axis.
    pub fn noise_vel_kt(&self) -> f64 {
        self.noise_vel_kt.unwrap_or(0.0)
    }
    /// Share of non-responding flights.
    pub fn non_responding(&self) -> f64 {
        self.non_responding.unwrap_or(0.0)
    }
    /// Whether any realistic-traffic mechanic is on (docs/model.md, Realistic traffic).
    pub fn is_realistic(&self) -> bool {
        self.dynamics() != Dynamics::Instant
            || self.traffic() != Traffic::Snapshot
            || self.noise_pos_nm() > 0.0
            || self.noise_vel_kt() > 0.0
            || self.response_delay_s() > 0.0
            || self.non_responding() > 0.0
    }
    /// The episode's step limit: `max_steps`, or the duration under continuous traffic.
    pub fn episode_steps(&self) -> u32 {
        match self.traffic() {
            Traffic::Snapshot => self.max_steps,
            Traffic::Continuous => (self.duration_min() * 60.0 / self.dt_s).ceil() as u32,
        }
    }

    /// The sector area range for this flight count, NM^2 (density held constant). Under
    /// continuous traffic the density sets the count, so the range is not scaled.
    pub fn area_range_nm2(&self) -> (f64, f64) {
        if self.traffic() == Traffic::Continuous {
            return (self.min_area_nm2, self.max_area_nm2);
        }
        let k = self.flights as f64 / 10.0;
        (self.min_area_nm2 * k, self.max_area_nm2 * k)
    }

    /// The arrival tolerance, NM (about 0.73 NM by default).
    pub fn arrival_tolerance_nm(&self) -> f64 {
        self.arrival_tolerance_factor * self.max_speed_kt * self.dt_s / 3600.0
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn pos(field: &str, v: f64) -> Result<(), ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::new(field, "a finite number > 0", v))
            }
        }
        fn nonneg(field: &str, v: f64) -> Result<(), ConfigError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError::new(field, "a finite number >= 0", v))
            }
        }
        if self.flights == 0 || self.flights > 10_000 {
            return Err(ConfigError::new(
                "flights",
                "between 1 and 10000",
                self.flights,
            ));
        }
        pos("dt_s", self.dt_s)?;
        pos("min_area_nm2", self.min_area_nm2)?;
        pos("max_area_nm2", self.max_area_nm2)?;
        if self.min_area_nm2 >= self.max_area_nm2 * 0.95 {
            return Err(ConfigError::new(
                "min_area_nm2",
                "below 0.95 x max_area_nm2 (a hull in the disk cannot fill it)",
                self.min_area_nm2,
            ));
        }
        pos("min_speed_kt", self.min_speed_kt)?;
        pos("max_speed_kt", self.max_speed_kt)?;
        if self.min_speed_kt >= self.max_speed_kt {
            return Err(ConfigError::new(
                "min_speed_kt",
                "below max_speed_kt",
                self.min_speed_kt,
            ));
        }
        if self.max_steps == 0 {
            return Err(ConfigError::new("max_steps", "at least 1", self.max_steps));
        }
        pos("min_separation_nm", self.min_separation_nm)?;
        pos("alert_distance_nm", self.alert_distance_nm)?;
        pos("detection_radius_nm", self.detection_radius_nm)?;
        if self.alert_distance_nm < self.min_separation_nm {
            return Err(ConfigError::new(
                "alert_distance_nm",
                "at least min_separation_nm",
                self.alert_distance_nm,
            ));
        }
        if self.detection_radius_nm < self.alert_distance_nm {
            return Err(ConfigError::new(
                "detection_radius_nm",
                "at least alert_distance_nm",
                self.detection_radius_nm,
            ));
        }
        if !(self.turn_step_deg > 0.0 && self.turn_step_deg <= 60.0) {
            return Err(ConfigError::new(
                "turn_step_deg",
                "in (0, 60]",
                self.turn_step_deg,
            ));
        }
        pos("speed_step_kt", self.speed_step_kt)?;
        nonneg("spawn_separation_nm", self.spawn_separation_nm)?;
        pos("arrival_tolerance_factor", self.arrival_tolerance_factor)?;
        pos("tcpa_cap_min", self.tcpa_cap_min)?;
        if self.spawn_max_tries == 0 {
            return Err(ConfigError::new("spawn_max_tries", "at least 1", 0));
        }
        nonneg("reward.k_track", self.reward.k_track)?;
        nonneg("reward.k_alert", self.reward.k_alert)?;
        nonneg("reward.k_conflict", self.reward.k_conflict)?;
        pos(
            "reward.track_tolerance_deg",
            self.reward.track_tolerance_deg,
        )?;
        nonneg("reward.k_progress", self.reward.k_progress)?;
        nonneg("reward.k_arrive", self.reward.k_arrive)?;
        nonneg("reward.k_exit", self.reward.k_exit)?;
        nonneg("reward.k_workload", self.reward.k_workload)?;
        self.validate_realistic()
    }

    /// The realistic-traffic fields (docs/model.md, Realistic traffic).
    fn validate_realistic(&self) -> Result<(), ConfigError> {
        // Coordinates and steps far beyond any airspace overflow the geometry into NaN
        // rewards that would still read as "conflict-free": bound them here.
        if self.dt_s > 600.0 {
            return Err(ConfigError::new("dt_s", "at most 600 s", self.dt_s));
        }
        if self.max_area_nm2 > 1e8 {
            return Err(ConfigError::new(
                "max_area_nm2",
                "at most 1e8 NM^2",
                self.max_area_nm2,
            ));
        }
        if self.max_speed_kt > 5000.0 {
            return Err(ConfigError::new(
                "max_speed_kt",
                "at most 5000 kt",
                self.max_speed_kt,
            ));
        }
        let opt = |field: &str, v: Option<f64>, ok: fn(f64) -> bool, expected: &str| match v {
            Some(x) if !(x.is_finite() && ok(x)) => Err(ConfigError::new(field, expected, x)),
            _ => Ok(()),
        };
        opt(
            "bank_deg",
            self.bank_deg,
            |x| x > 0.0 && x < 60.0,
            "in (0, 60) degrees",
        )?;
        opt(
            "accel_kt_s",
            self.accel_kt_s,
            |x| x > 0.0,
            "a finite number > 0",
        )?;
        opt(
            "response_delay_s",
            self.response_delay_s,
            |x| (0.0..=3600.0).contains(&x),
            "in [0, 3600] s",
        )?;
        let steps = self.response_delay_s() / self.dt_s;
        if (steps - steps.round()).abs() > 1e-9 {
            return Err(ConfigError::new(
                "response_delay_s",
                &format!("a multiple of dt_s = {}", self.dt_s),
                self.response_delay_s(),
            ));
        }
        opt(
            "density",
            self.density,
            |x| x > 0.0 && x <= 1000.0,
            "flights per 10,000 NM^2 in (0, 1000]",
        )?;
        opt(
            "duration_min",
            self.duration_min,
            |x| x > 0.0 && x <= 10_000.0,
            "minutes in (0, 10000]",
        )?;
        if self.traffic() == Traffic::Continuous && self.duration_min() * 60.0 < self.dt_s {
            return Err(ConfigError::new(
                "duration_min",
                "at least one step (dt_s)",
                self.duration_min(),
            ));
        }
        opt(
            "entry_sep_nm",
            self.entry_sep_nm,
            |x| x >= 0.0,
            "a finite number >= 0",
        )?;
        opt(
            "noise_pos_nm",
            self.noise_pos_nm,
            |x| x >= 0.0,
            "a finite number >= 0",
        )?;
        opt(
            "noise_vel_kt",
            self.noise_vel_kt,
            |x| x >= 0.0,
            "a finite number >= 0",
        )?;
        opt(
            "non_responding",
            self.non_responding,
            |x| (0.0..=1.0).contains(&x),
            "a fraction in [0, 1]",
        )?;
        opt(
            "mvp_lookahead_s",
            self.mvp_lookahead_s,
            |x| x > 0.0,
            "a finite number > 0",
        )?;
        opt(
            "mvp_bs_lookahead_s",
            self.mvp_bs_lookahead_s,
            |x| x > 0.0,
            "a finite number > 0",
        )?;
        opt(
            "mvp_bs_margin",
            self.mvp_bs_margin,
            |x| (1.0..=10.0).contains(&x),
            "in [1, 10]",
        )?;
        opt(
            "mvp_rpz_nm",
            self.mvp_rpz_nm,
            |x| x > 0.0,
            "a finite number > 0",
        )?;
        opt(
            "mvp_margin",
            self.mvp_margin,
            |x| (1.0..=10.0).contains(&x),
            "in [1, 10]",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_thesis_table() {
        let c = SimConfig::default();
        c.validate().unwrap();
        assert_eq!(c.area_range_nm2(), (15_625.0, 40_000.0));
        assert!((c.arrival_tolerance_nm() - 0.729_166).abs() < 1e-5);
        assert_eq!(
            SimConfig::with_flights(20).area_range_nm2(),
            (31_250.0, 80_000.0)
        );
    }

    #[test]
    fn obs_layout_and_workload_from_toml() {
        let c: SimConfig =
            toml::from_str("obs_layout = \"boundary40\"\n[reward]\nk_workload = 0.05\n").unwrap();
        assert_eq!(c.obs_layout, crate::obs::ObsLayout::Boundary40);
        assert_eq!(c.reward.k_workload, 0.05);
        let d: SimConfig = toml::from_str("").unwrap();
        assert_eq!(d.obs_layout, crate::obs::ObsLayout::Thesis35);
        assert_eq!(d.reward.k_workload, 0.0);
        assert!(toml::from_str::<SimConfig>("obs_layout = \"wide99\"").is_err());
        let bad = SimConfig {
            reward: RewardConfig {
                k_workload: -1.0,
                ..RewardConfig::default()
            },
            ..SimConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "reward.k_workload");
    }

    #[test]
    fn bad_values_name_their_field() {
        let c = SimConfig {
            min_speed_kt: 600.0,
            ..SimConfig::default()
        };
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "min_speed_kt");
        let c = SimConfig {
            dt_s: f64::NAN,
            ..SimConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "dt_s");
        let c = SimConfig {
            flights: 0,
            ..SimConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("flights"));
    }
}
