//! The configuration in SI units, converted once per simulator.

use super::dynamics::{Bank, G_MPS2, Steps};
use crate::config::{Dynamics, SimConfig};
use crate::obs::ObsScales;
use crate::units::{kt_to_mps, nm_to_m};

/// The configuration in SI, converted once.
#[derive(Debug, Clone, Copy)]
pub struct SiConfig {
    /// Time step, s.
    pub dt_s: f64,
    /// Minimum separation, m.
    pub d_min_m: f64,
    /// Alert distance, m.
    pub d_alert_m: f64,
    /// Detection radius, m.
    pub d_det_m: f64,
    /// Slowest speed, m/s.
    pub v_min_mps: f64,
    /// Fastest speed, m/s.
    pub v_max_mps: f64,
    /// Turn increment, rad.
    pub turn_step_rad: f64,
    /// Speed increment, m/s.
    pub speed_step_mps: f64,
    /// Arrival tolerance, m.
    pub tol_m: f64,
    /// Observation scales.
    pub scales: ObsScales,
    /// Bank dynamics, when in force.
    pub bank: Option<Bank>,
    /// Entry separation of continuous traffic, m.
    pub entry_sep_m: f64,
}

impl SiConfig {
    /// The SI form of a configuration.
    pub fn from_config(c: &SimConfig) -> Self {
        let scales = ObsScales {
            d_min_m: nm_to_m(c.min_separation_nm),
            d_det_m: nm_to_m(c.detection_radius_nm),
            v_min_mps: kt_to_mps(c.min_speed_kt),
            v_max_mps: kt_to_mps(c.max_speed_kt),
            tcpa_cap_s: c.tcpa_cap_min * 60.0,
        };
        let bank = (c.dynamics() == Dynamics::Bank).then(|| Bank {
            g_tan_bank_mps2: G_MPS2 * c.bank_deg().to_radians().tan(),
            accel_mps2: kt_to_mps(c.accel_kt_s()),
        });
        Self {
            dt_s: c.dt_s,
            d_min_m: scales.d_min_m,
            d_alert_m: nm_to_m(c.alert_distance_nm),
            d_det_m: scales.d_det_m,
            v_min_mps: scales.v_min_mps,
            v_max_mps: scales.v_max_mps,
            turn_step_rad: c.turn_step_deg.to_radians(),
            speed_step_mps: kt_to_mps(c.speed_step_kt),
            tol_m: nm_to_m(c.arrival_tolerance_nm()),
            scales,
            bank,
            entry_sep_m: nm_to_m(c.entry_sep_nm()),
        }
    }

    /// The steering increments of the actions.
    pub fn steps(&self) -> Steps {
        Steps {
            turn_rad: self.turn_step_rad,
            speed_mps: self.speed_step_mps,
            v_min_mps: self.v_min_mps,
            v_max_mps: self.v_max_mps,
        }
    }
}
