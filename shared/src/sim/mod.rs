//! The 2D airspace simulator (SPEC 2-7): sector, spawn, step, observation, reward, metrics.

pub mod action;
pub mod airspace;
pub mod env;
pub mod scenario;
pub mod shield;
pub mod spatial;

pub use action::{Action, NUM_ACTIONS};
pub use airspace::{Airspace, AirspaceError};
pub use env::{Env, Flight, FlightStatus};
pub use scenario::{FlightInit, Scenario, ScenarioError};
