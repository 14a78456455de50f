//! The 2D airspace simulator (docs/model.md): sector, spawn, step, observation, reward, metrics,
//! and the realistic-traffic mechanics (docs/model.md, Realistic traffic).

pub mod action;
pub mod airspace;
pub mod dynamics;
pub mod env;
pub mod flight;
pub mod inner_disk;
pub mod los;
pub mod noise;
pub mod scenario;
pub mod shield;
pub mod si_config;
pub mod spatial;
mod spatial_lanes;

pub use action::{Action, NUM_ACTIONS};
pub use airspace::{Airspace, AirspaceError};
pub use env::{Env, Flight, FlightStatus};
pub use los::{LosEvent, TrafficStats};
pub use scenario::{FlightInit, Scenario, ScenarioError};
