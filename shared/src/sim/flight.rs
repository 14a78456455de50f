//! A flight's state and life cycle.

use crate::geometry::Vec2;

/// Where a flight is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FlightStatus {
    /// Flying in the sector.
    Active,
    /// Reached its target within the tolerance.
    Arrived,
    /// Left the sector elsewhere.
    Exited,
    /// Not yet entered (continuous traffic): takes no part until its entry step.
    Pending,
}

/// A flight's state, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flight {
    /// Position, m.
    pub pos: Vec2,
    /// Velocity, m/s (kept in step with speed and track).
    pub vel: Vec2,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Compass track, rad in [0, 2pi).
    pub track_rad: f64,
    /// Exit point, m.
    pub target: Vec2,
    /// Life state.
    pub status: FlightStatus,
    /// Distance flown so far, m.
    pub flown_m: f64,
    /// Straight-line distance from start to target, m.
    pub planned_m: f64,
    /// Commanded track under bank dynamics, rad (the flown track under instant ones).
    pub cmd_track_rad: f64,
    /// Commanded speed under bank dynamics, m/s.
    pub cmd_speed_mps: f64,
    /// The step the flight is due to enter (0: present at reset).
    pub entry_step: u32,
    /// False for a non-responding flight (flies direct, ignores every policy).
    pub responding: bool,
}

impl Flight {
    /// Whether the flight still takes part.
    #[inline]
    pub fn is_active(&self) -> bool {
        self.status == FlightStatus::Active
    }
}
