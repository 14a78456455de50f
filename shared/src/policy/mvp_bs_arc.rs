//! `mvp_bs_arc`: `mvp_bs` checked against the flights' predicted arcs, with a search where
//! its decision still loses separation (docs/model.md#mvp_bs_arc).
//!
//! `mvp_bs_veto` probes a command by flying it straight from where the flight is, against
//! intruders flying straight on. Under bank dynamics neither is where the flights go: a
//! 90 deg turn at 25 deg of bank swings a flight about 6 NM off that line, more than the
//! minimum separation, and every intruder in a turn is flying toward its own command. Here
//! each probe flies the simulator's own dynamics step by step: the ownship toward a
//! candidate command (after the response delay, the command in force until then), each
//! intruder toward the command it has in force, from where surveillance sees it. A pair
//! loses separation where a step's closest approach (the relative motion taken as straight
//! within the step) is under d_min. Then:
//! 1. the veto: a new `mvp_bs` command whose probe over [`VETO_HORIZON_S`] loses
//!    separation from some intruder, where the command in force loses it from none, is
//!    dropped;
//! 2. the search: a responding flight whose decision (the command given, or the one in
//!    force) still loses separation within [`SEARCH_HORIZON_S`] flies the first of
//!    [`OFFSETS_DEG`] off the decision's track, each at the decision's speed, the fastest
//!    and the slowest, that loses it from none; none found, the decision stands.
//!
//! The intruders' commands in force are read from the simulator: the probe assumes intent
//! is shared (as ADS-B's target-state reports share it), positions only as surveilled.

use super::mvp_bs::{MvpBsPolicy, needs_bank};
use super::mvp_bs_veto::drop_brushes;
use super::roa::Neighbours;
use super::{Command, Policy, PolicyError};
use crate::config::SimConfig;
use crate::geometry::{Vec2, cpa};
use crate::sim::Env;
use crate::sim::dynamics::Bank;
use crate::sim::flight::Flight;

/// How far ahead the veto probes a new command, s: the best of 30-75 s on 300 episodes
/// at realistic-50 (docs/results-dense.md, "Probes along the arcs").
pub const VETO_HORIZON_S: f64 = 45.0;

/// How far ahead a decision must be clean before the search leaves it, s: the best of
/// 45-90 s at realistic-25 and -50.
pub const SEARCH_HORIZON_S: f64 = 90.0;

/// The search's track offsets from the decision's track, deg, in the order tried.
pub const OFFSETS_DEG: [f64; 11] = [
    15.0, -15.0, 30.0, -30.0, 45.0, -45.0, 60.0, -60.0, 90.0, -90.0, 0.0,
];

/// What the policy did, since construction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ArcCounts {
    /// Commands `mvp_bs` gave.
    pub given: u64,
    /// Of those, dropped by the veto.
    pub vetoed: u64,
    /// Flight-steps whose decision still lost separation within the search horizon.
    pub searched: u64,
    /// Of those, given a command that does not.
    pub found: u64,
}

/// `mvp_bs` with the arc veto and the search.
#[derive(Debug, Clone)]
pub struct MvpBsArcPolicy {
    inner: MvpBsPolicy,
    commands: Vec<Option<Command>>,
    nb: Neighbours,
    veto_s: f64,
    search_s: f64,
    /// Every active flight's predicted positions under its command in force, `stride`
    /// a flight (step 0 = now).
    paths: Vec<Vec2>,
    stride: usize,
    own: Vec<Vec2>,
    counts: ArcCounts,
}

impl Default for MvpBsArcPolicy {
    fn default() -> Self {
        Self::with_horizons(VETO_HORIZON_S, SEARCH_HORIZON_S)
    }
}

/// Where `f` is at each step of `dt_s` for `k` steps: toward `in_force` for the first
/// `delay` steps, then toward `then` (track rad, speed m/s), under `bank`. Into `out`.
#[allow(clippy::too_many_arguments)]
fn predict(
    bank: &Bank,
    dt_s: f64,
    f: &Flight,
    in_force: (f64, f64),
    then: (f64, f64),
    delay: usize,
    k: usize,
    out: &mut Vec<Vec2>,
) {
    out.clear();
    let (mut pos, mut track, mut speed) = (f.pos, f.track_rad, f.speed_mps);
    out.push(pos);
    for s in 0..k {
        let (ct, cs) = if s < delay { in_force } else { then };
        let m = bank.fly(pos, track, speed, ct, cs, dt_s);
        (pos, track, speed) = (m.pos, m.track_rad, m.speed_mps);
        out.push(pos);
    }
}

impl MvpBsArcPolicy {
    /// The policy with the shipped horizons.
    pub fn new() -> Self {
        Self::default()
    }

    /// The policy vetoing over `veto_s` and searching over `search_s` (0 turns either off).
    pub fn with_horizons(veto_s: f64, search_s: f64) -> Self {
        Self {
            inner: MvpBsPolicy::new(),
            commands: Vec::new(),
            nb: Neighbours::default(),
            veto_s,
            search_s,
            paths: Vec::new(),
            stride: 0,
            own: Vec::new(),
            counts: ArcCounts::default(),
        }
    }

    /// What the policy did since construction.
    pub fn counts(&self) -> ArcCounts {
        self.counts
    }

    /// Whether the ownship path `own` comes closer than d_min to the predicted path of
    /// any of `near`.
    fn loses_any(&self, env: &Env, own: &[Vec2], near: &[u32]) -> bool {
        let (dt, d_min) = (env.si().dt_s, env.si().d_min_m);
        near.iter().any(|&j| {
            let at = j as usize * self.stride;
            let other = &self.paths[at..at + self.stride];
            own.windows(2).zip(other.windows(2)).any(|(o, g)| {
                let r0 = g[0] - o[0];
                let r1 = g[1] - o[1];
                cpa(r0, (r1 - r0) * (1.0 / dt), dt).d_m < d_min
            })
        })
    }

    /// Whether flight `i` flying toward `then` (after the delay) loses separation within
    /// `k` steps.
    fn probe_loses(&mut self, env: &Env, i: usize, then: (f64, f64), k: usize) -> bool {
        let f = &env.flights()[i];
        let bank = env.si().bank.expect("bank dynamics (check_config)");
        let delay = env.config().response_delay_steps();
        let mut own = std::mem::take(&mut self.own);
        let in_force = (f.cmd_track_rad, f.cmd_speed_mps);
        predict(&bank, env.si().dt_s, f, in_force, then, delay, k, &mut own);
        let loses = self.loses_any(env, &own, self.nb.of(i));
        self.own = own;
        loses
    }
}

impl Policy for MvpBsArcPolicy {
    fn name(&self) -> &str {
        "mvp_bs_arc"
    }

    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        self.inner.act(env, actions);
        self.commands.clear();
        self.commands.extend_from_slice(self.inner.commands());
        let any = self.commands.iter().any(Option::is_some);
        if (self.veto_s <= 0.0 || !any) && self.search_s <= 0.0 {
            return;
        }
        let Some(bank) = env.si().bank else {
            return;
        };
        let dt = env.si().dt_s;
        let steps = |h: f64| (h.max(0.0) / dt).ceil() as usize;
        let (kv, ks) = (steps(self.veto_s), steps(self.search_s));
        self.nb.build(env);
        self.stride = kv.max(ks) + 1;
        let (flights, seen) = (env.flights(), env.seen_flights());
        self.paths
            .resize(flights.len() * self.stride, Vec2::default());
        let mut path = Vec::with_capacity(self.stride);
        for (i, f) in flights.iter().enumerate() {
            if f.is_active() {
                // From where surveillance sees it, toward the command it has in force.
                let in_force = (f.cmd_track_rad, f.cmd_speed_mps);
                let k = self.stride - 1;
                predict(&bank, dt, &seen[i], in_force, in_force, 0, k, &mut path);
                self.paths[i * self.stride..(i + 1) * self.stride].copy_from_slice(&path);
            }
        }
        if kv > 0 {
            let mut commands = std::mem::take(&mut self.commands);
            let (given, vetoed) =
                drop_brushes(env, &mut commands, |i, to| self.probe_loses(env, i, to, kv));
            self.commands = commands;
            self.counts.given += given;
            self.counts.vetoed += vetoed;
        }
        if ks == 0 {
            return;
        }
        let st = env.si().steps();
        for (i, f) in flights.iter().enumerate() {
            if !f.is_active() || !f.responding {
                continue;
            }
            let decided = match self.commands[i] {
                Some(c) => c.applied(&st),
                None => (f.cmd_track_rad, f.cmd_speed_mps),
            };
            if !self.probe_loses(env, i, decided, ks) {
                continue;
            }
            self.counts.searched += 1;
            let candidates = OFFSETS_DEG.iter().flat_map(|&deg| {
                [decided.1, st.v_max_mps, st.v_min_mps].map(|speed_mps| Command {
                    track_rad: decided.0 + deg.to_radians(),
                    speed_mps,
                })
            });
            for c in candidates {
                if !self.probe_loses(env, i, c.applied(&st), ks) {
                    self.commands[i] = Some(c);
                    self.counts.found += 1;
                    break;
                }
            }
        }
    }

    fn commands(&self) -> &[Option<Command>] {
        &self.commands
    }

    fn check_config(&self, cfg: &SimConfig) -> Result<(), PolicyError> {
        needs_bank(self.name(), cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::fly_episode;
    use crate::policy::mvp_bs_veto::MvpBsVetoPolicy;
    use crate::test_util::{bank_env_with, flight};

    /// The probe is the simulator: a flight given a 120 deg turn and a speed change is
    /// where `predict` said, step by step, as the simulator flies it.
    #[test]
    fn the_probe_flies_where_the_simulator_flies() {
        let mut env = bank_env_with(vec![flight(0.0, 0.0, 10.0, 420.0)]);
        let f = env.flights()[0];
        let st = env.si().steps();
        let cmd = Command {
            track_rad: 130f64.to_radians(),
            speed_mps: st.v_min_mps,
        };
        let mut want = Vec::new();
        let bank = env.si().bank.unwrap();
        let in_force = (f.cmd_track_rad, f.cmd_speed_mps);
        predict(
            &bank,
            env.si().dt_s,
            &f,
            in_force,
            cmd.applied(&st),
            0,
            30,
            &mut want,
        );
        let mut got = vec![f.pos];
        for _ in 0..30 {
            env.step_commands(&[0], &[Some(cmd)]);
            got.push(env.flights()[0].pos);
        }
        for (s, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(
                (*g - *w).norm() < 1e-6,
                "step {s}: flown {g:?}, predicted {w:?}"
            );
        }
        // It did turn (120 deg at the slowest speed takes about 90 s): the last leg heads
        // within a degree of 130.
        let leg = got[30] - got[29];
        assert!(
            (leg.x.atan2(leg.y).to_degrees() - 130.0).abs() < 1.0,
            "{leg:?}"
        );
    }

    /// A head-on pair far off, and a third flight where the ownship's resolution (a turn
    /// either way) would take it within a minute (the brush of `mvp_bs_veto`'s tests), on
    /// either side, and a four-flight crossing: flown whole, no pair loses separation
    /// under `mvp_bs_arc`.
    #[test]
    fn crowded_scenes_fly_without_a_loss_of_separation() {
        let scenes = [
            vec![
                flight(0.0, 0.0, 0.0, 450.0),
                flight(0.0, 24.0, 180.0, 450.0),
                flight(7.0, 4.0, 0.0, 300.0),
            ],
            vec![
                flight(0.0, 0.0, 0.0, 450.0),
                flight(0.0, 24.0, 180.0, 450.0),
                flight(-7.0, 4.0, 0.0, 300.0),
            ],
            vec![
                flight(0.0, -20.0, 0.0, 450.0),
                flight(0.0, 20.0, 180.0, 450.0),
                flight(-20.0, 0.0, 90.0, 450.0),
                flight(20.0, 0.0, 270.0, 450.0),
            ],
        ];
        for (k, scene) in scenes.into_iter().enumerate() {
            let mut env = bank_env_with(scene);
            let mut p = MvpBsArcPolicy::new();
            fly_episode(&mut env, &mut p, |_, _| {});
            assert_eq!(env.metrics().los_events, 0, "scene {k}: {:?}", p.counts());
            assert!(p.counts().given > 0, "scene {k}: mvp_bs resolved something");
        }
    }

    /// With nothing to resolve it flies `mvp_bs` exactly; with both horizons at 0 it is
    /// `mvp_bs` everywhere.
    #[test]
    fn without_conflicts_or_horizons_it_is_mvp_bs() {
        let lone = vec![flight(0.0, 0.0, 0.0, 450.0), flight(30.0, 0.0, 0.0, 450.0)];
        let brush = vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(0.0, 24.0, 180.0, 450.0),
            flight(7.0, 4.0, 0.0, 300.0),
        ];
        for (scene, p) in [
            (lone, MvpBsArcPolicy::new()),
            (brush, MvpBsArcPolicy::with_horizons(0.0, 0.0)),
        ] {
            let (mut a, mut b) = (bank_env_with(scene.clone()), bank_env_with(scene));
            let (mut p, mut q) = (p, MvpBsPolicy::new());
            let (mut sa, mut sb) = (Vec::new(), Vec::new());
            fly_episode(&mut a, &mut p, |e, _| sa.push(e.flights()[0].pos));
            fly_episode(&mut b, &mut q, |e, _| sb.push(e.flights()[0].pos));
            assert_eq!(sa, sb);
            assert_eq!(p.counts().found, 0);
        }
    }

    /// Where the straight probe lets a brush through, the arcs see it: on the brush scene
    /// `mvp_bs_veto` keeps mvp_bs's turn or not, and `mvp_bs_arc` never ends closer to the
    /// third flight than it.
    #[test]
    fn it_keeps_at_least_the_veto_s_separation_on_the_brush() {
        let scene = vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(0.0, 24.0, 180.0, 450.0),
            flight(7.0, 4.0, 0.0, 300.0),
        ];
        let closest = |p: &mut dyn Policy| {
            let mut env = bank_env_with(scene.clone());
            let mut d = f64::INFINITY;
            fly_episode(&mut env, p, |e, _| {
                for q in e.neighbour_pairs() {
                    d = d.min(q.d_m);
                }
            });
            d
        };
        let arc = closest(&mut MvpBsArcPolicy::new());
        let veto = closest(&mut MvpBsVetoPolicy::new());
        assert!(arc >= 9260.0, "arc: closest {arc} m");
        assert!(arc + 1.0 >= veto.min(9260.0), "arc {arc} m, veto {veto} m");
    }

    #[test]
    fn it_is_refused_under_instant_turns_with_the_field_named() {
        let e = MvpBsArcPolicy::new()
            .check_config(&SimConfig::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mvp_bs_arc") && e.contains("sim.dynamics"),
            "{e}"
        );
    }
}
