//! The observation (SPEC 4): 6 intruder sectors of 5 features, then 5 ownship features.
//!
//! Layouts are versioned by name; actors and learner compare names before they talk.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::geometry::{Vec2, cpa};

/// Number of intruder sectors around the ownship.
pub const NUM_SECTORS: usize = 6;
/// Features per intruder sector row.
pub const SECTOR_FEATURES: usize = 5;
/// Ownship features.
pub const OWN_FEATURES: usize = 5;
/// Length of the "thesis35" observation.
pub const THESIS35_DIM: usize = NUM_SECTORS * SECTOR_FEATURES + OWN_FEATURES;

/// A named, versioned observation layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ObsLayout {
    /// The thesis' 35 floats (SPEC 4).
    #[default]
    Thesis35,
}

impl ObsLayout {
    /// The layout's stable name.
    pub fn name(self) -> &'static str {
        match self {
            ObsLayout::Thesis35 => "thesis35",
        }
    }
    /// Floats per flight.
    pub fn dim(self) -> usize {
        match self {
            ObsLayout::Thesis35 => THESIS35_DIM,
        }
    }
    /// The layout with this name, if any.
    pub fn from_name(s: &str) -> Option<Self> {
        (s == "thesis35").then_some(ObsLayout::Thesis35)
    }
}

/// Sector boundaries in degrees: angles within this of a boundary count as on it, so that
/// an intruder placed exactly on a boundary is classified the same whatever atan2 rounds.
const BOUNDARY_SNAP_RAD: f64 = 1e-9;

/// The sector (0..6) of an intruder at relative bearing `theta_rad` in (-pi, pi].
#[inline]
pub fn sector_of(theta_rad: f64) -> usize {
    let b15 = 15f64.to_radians();
    let b110 = 110f64.to_radians();
    let mut t = theta_rad;
    for b in [0.0, b15, -b15, b110, -b110, PI, -PI] {
        if (t - b).abs() < BOUNDARY_SNAP_RAD {
            t = b;
        }
    }
    if t >= 0.0 {
        if t <= b15 {
            0
        } else if t <= b110 {
            1
        } else {
            2
        }
    } else if t == -PI {
        // -180 and +180 are the same direction: dead astern is sector 2 ((110, 180]).
        2
    } else if t < -b110 {
        3
    } else if t < -b15 {
        4
    } else {
        5
    }
}

/// The middle angle of sector `k`, radians: the theta of an empty sector's filler.
pub fn sector_middle_rad(k: usize) -> f64 {
    const MID_DEG: [f64; NUM_SECTORS] = [7.5, 62.5, 145.0, -145.0, -62.5, -7.5];
    MID_DEG[k].to_radians()
}

/// The SI scales the features are normalised by.
#[derive(Debug, Clone, Copy)]
pub struct ObsScales {
    /// Minimum separation, m.
    pub d_min_m: f64,
    /// Detection radius, m.
    pub d_det_m: f64,
    /// Slowest speed, m/s.
    pub v_min_mps: f64,
    /// Fastest speed, m/s.
    pub v_max_mps: f64,
    /// Cap on time to CPA, s.
    pub tcpa_cap_s: f64,
}

impl ObsScales {
    #[inline]
    fn v_r(&self, v_own: f64, v_intr: f64) -> f32 {
        ((self.v_max_mps - (v_own - v_intr)) / (self.v_max_mps - self.v_min_mps)) as f32
    }
}

/// Writes one intruder row: d_cpa/d_min, t_cpa in minutes, theta, d/d_min, v_r.
/// `r` and `w` are the intruder's position and velocity relative to the ownship.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn write_sector_row(
    out: &mut [f32],
    sc: &ObsScales,
    r: Vec2,
    w: Vec2,
    theta_rad: f64,
    d_m: f64,
    v_own_mps: f64,
    v_intr_mps: f64,
) {
    let c = cpa(r, w, sc.tcpa_cap_s);
    out[0] = (c.d_m / sc.d_min_m) as f32;
    out[1] = (c.t_s / 60.0) as f32;
    out[2] = theta_rad as f32;
    out[3] = (d_m / sc.d_min_m) as f32;
    out[4] = sc.v_r(v_own_mps, v_intr_mps);
}

/// Writes the "far away" filler of an empty sector `k`.
#[inline]
pub fn write_empty_row(out: &mut [f32], sc: &ObsScales, k: usize) {
    let far = (sc.d_det_m / sc.d_min_m) as f32;
    out[0] = far;
    out[1] = (sc.tcpa_cap_s / 60.0) as f32;
    out[2] = sector_middle_rad(k) as f32;
    out[3] = far;
    out[4] = sc.v_r(0.0, 0.0);
}

/// Writes the ownship row: d_target/d_min, d_closest/d_min, track, bearing, airspeed.
#[inline]
pub fn write_own_row(
    out: &mut [f32],
    sc: &ObsScales,
    d_target_m: f64,
    d_closest_m: f64,
    track_rad: f64,
    bearing_rad: f64,
    v_mps: f64,
) {
    out[0] = (d_target_m / sc.d_min_m) as f32;
    out[1] = (d_closest_m.min(sc.d_det_m) / sc.d_min_m) as f32;
    out[2] = track_rad as f32;
    out[3] = bearing_rad as f32;
    out[4] = ((sc.v_max_mps - v_mps) / (sc.v_max_mps - sc.v_min_mps)) as f32;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sectors_by_direction() {
        let d = |x: f64| x.to_radians();
        assert_eq!(sector_of(0.0), 0, "dead ahead is head-on right");
        assert_eq!(sector_of(d(90.0)), 1, "right");
        assert_eq!(sector_of(PI), 2, "behind");
        assert_eq!(sector_of(d(-90.0)), 4, "left");
        assert_eq!(sector_of(d(-5.0)), 5);
        assert_eq!(sector_of(d(-150.0)), 3);
    }

    #[test]
    fn sector_boundaries_are_exact() {
        let d = |x: f64| x.to_radians();
        assert_eq!(sector_of(d(15.0)), 0);
        assert_eq!(sector_of(d(15.0) + 1e-6), 1);
        assert_eq!(sector_of(d(110.0)), 1);
        assert_eq!(sector_of(d(110.0) + 1e-6), 2);
        assert_eq!(sector_of(d(180.0)), 2);
        assert_eq!(sector_of(-PI), 2);
        assert_eq!(sector_of(d(-180.0) + 1e-6), 3);
        assert_eq!(sector_of(d(-110.0)), 4);
        assert_eq!(sector_of(d(-110.0) - 1e-6), 3);
        assert_eq!(sector_of(d(-15.0)), 5);
        assert_eq!(sector_of(d(-15.0) - 1e-6), 4);
        assert_eq!(sector_of(-1e-6), 5);
        // atan2 noise around a boundary does not move the sector.
        assert_eq!(sector_of(d(15.0) + 1e-12), 0);
        assert_eq!(sector_of(-1e-13), 0);
    }

    #[test]
    fn filler_values() {
        let sc = ObsScales {
            d_min_m: 5.0,
            d_det_m: 30.0,
            v_min_mps: 400.0,
            v_max_mps: 500.0,
            tcpa_cap_s: 600.0,
        };
        let mut row = [0f32; 5];
        write_empty_row(&mut row, &sc, 1);
        assert_eq!(row, [6.0, 10.0, 62.5f64.to_radians() as f32, 6.0, 5.0]);
        write_empty_row(&mut row, &sc, 3);
        assert_eq!(row[2], (-145f64).to_radians() as f32);
        // Middles lie inside their own sector.
        for k in 0..NUM_SECTORS {
            assert_eq!(sector_of(sector_middle_rad(k)), k);
        }
    }
}
