//! The exit shield: a one-step look-ahead that keeps a flight from leaving the sector
//! (not in the thesis; see docs/model.md, Exit shield). The one implementation: the
//! simulator's `sim.exit_shield` option, the `+shield` policies and exploring actors
//! all decide with [`keep_inside`].

use super::Env;

/// `preferred` if it keeps flight `i` inside the sector for the next step, else the
/// first of `ranked` that does; None when every candidate leaves (the flight is past
/// saving, and the caller says what it flies then).
pub fn keep_inside(
    env: &Env,
    i: usize,
    preferred: u8,
    ranked: impl IntoIterator<Item = u8>,
) -> Option<u8> {
    if !env.would_exit(i, preferred) {
        return Some(preferred);
    }
    ranked.into_iter().find(|&a| !env.would_exit(i, a))
}
