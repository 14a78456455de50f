//! The "no manoeuvres" baseline: every flight keeps its track and speed.

use super::Policy;
use crate::sim::Env;

/// Action 0 for every flight (the thesis' "baseline").
#[derive(Debug, Default, Clone)]
pub struct NonePolicy;

impl Policy for NonePolicy {
    fn name(&self) -> &str {
        "none"
    }
    fn reads_observations(&self) -> bool {
        false
    }
    fn act(&mut self, _env: &Env, actions: &mut [u8]) {
        actions.fill(0);
    }
}
