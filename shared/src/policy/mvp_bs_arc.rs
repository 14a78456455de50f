//! `mvp_bs_arc`: `mvp_bs` checked against the flights' predicted arcs, with a search where
//! its decision still loses separation (docs/model.md#mvp_bs_arc).
//!
//! `mvp_bs_veto` probes a command by flying it straight from where the flight is, against
//! intruders flying straight on. Under bank dynamics neither is where the flights go; here
//! each probe is the arc probe ([`super::arc_probe`]): every flight flown along the
//! simulator's own dynamics, the ownship toward a candidate command, each intruder toward
//! the command it has in force. Then:
//! 1. the veto: a new `mvp_bs` command whose probe over [`VETO_HORIZON_S`] loses
//!    separation from some intruder, where the command in force loses it from none, is
//!    dropped;
//! 2. the search: a responding flight whose decision (the command given, or the one in
//!    force) still loses separation within [`SEARCH_HORIZON_S`] flies the first of
//!    [`OFFSETS_DEG`] off the decision's track, each at the decision's speed, the fastest
//!    and the slowest, that loses it from none; none found, the decision stands;
//! 3. the pair search: a flight the search found nothing for, whose decision loses
//!    separation from exactly one responding intruder, and that intruder take the first
//!    pair of those candidates (one around each one's decision) clean of each other and
//!    of every other intruder. A head-on pair under a minute apart has no single command
//!    that clears it, but two turns do;
//! 4. optionally ([`MvpBsArcPolicy::with_exit_guard`]), the exit guard: a flight whose
//!    decision's arc leaves the sector turns back toward its target where that is clean.
//!
//! Intents are committed (since stop 24; [`MvpBsArcPolicy::with_commit`]): after the veto,
//! each command given this step, and then each the searches choose, replaces the flight's
//! command in force in the path the later probes fly it along. `mvp_bs` resolves a pair
//! with both flights turning; a search that assumed the other would hold its command
//! resolved the conflict twice. Committed, the base loses 15-16% less at realistic-50 and
//! flies 8% less extra distance at realistic-25 (docs/results-dense.md).

use super::arc_probe::ArcProbe;
use super::mvp_bs::{MvpBsPolicy, needs_bank};
use super::mvp_bs_veto::drop_brushes;
use super::{Command, Policy, PolicyError};
use crate::config::SimConfig;
use crate::geometry::{Vec2, bearing_rad};
use crate::sim::Env;
use crate::sim::airspace::Airspace;
use crate::sim::dynamics::Steps;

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

/// The exit guard's track offsets from direct-to-target, deg, in the order tried.
pub const EXIT_OFFSETS_DEG: [f64; 7] = [0.0, 15.0, -15.0, 30.0, -30.0, 45.0, -45.0];

/// The search's candidate commands around `decided` (track rad, speed m/s), in the order
/// tried: each of [`OFFSETS_DEG`] at the decision's speed, the fastest and the slowest.
fn candidates(decided: (f64, f64), st: &Steps) -> impl Iterator<Item = Command> + '_ {
    OFFSETS_DEG.iter().flat_map(move |&deg| {
        [decided.1, st.v_max_mps, st.v_min_mps].map(|speed_mps| Command {
            track_rad: decided.0 + deg.to_radians(),
            speed_mps,
        })
    })
}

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
    /// Flight-steps the search found nothing for, tried as a pair with the one
    /// intruder their decision loses separation from.
    pub paired: u64,
    /// Of those, given two commands clean of each other and of every other intruder.
    pub paired_found: u64,
    /// Flight-steps whose decision's arc left the sector within the exit horizon.
    pub exiting: u64,
    /// Of those, given a command around direct-to-target that stays inside and is clean.
    pub kept_in: u64,
}

/// `mvp_bs` with the arc veto, the search and the pair search.
#[derive(Debug, Clone)]
pub struct MvpBsArcPolicy {
    inner: MvpBsPolicy,
    commands: Vec<Option<Command>>,
    probe: ArcProbe,
    veto_s: f64,
    search_s: f64,
    pair_search: bool,
    exit_s: f64,
    commit: bool,
    counts: ArcCounts,
}

impl Default for MvpBsArcPolicy {
    fn default() -> Self {
        Self::with_horizons(VETO_HORIZON_S, SEARCH_HORIZON_S)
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
            probe: ArcProbe::default(),
            veto_s,
            search_s,
            pair_search: true,
            exit_s: 0.0,
            commit: true,
            counts: ArcCounts::default(),
        }
    }

    /// The same policy without the pair search (for its ablation).
    pub fn without_pair_search(mut self) -> Self {
        self.pair_search = false;
        self
    }

    /// The same policy with the exit guard over `exit_s` (step 4; 0 turns it off).
    pub fn with_exit_guard(mut self, exit_s: f64) -> Self {
        self.exit_s = exit_s;
        self
    }

    /// The same policy with intents committed or not (the default: committed): each
    /// command given this step (`mvp_bs`'s after the veto, then each the searches choose,
    /// in flight order) replaces the flight's command in force in the paths the later
    /// probes fly it along.
    pub fn with_commit(mut self, commit: bool) -> Self {
        self.commit = commit;
        self
    }

    /// Gives flight `i` command `c` and, with intents committed, flies it along `c` in
    /// the later probes.
    fn give(&mut self, env: &Env, st: &Steps, i: usize, c: Command) {
        self.commands[i] = Some(c);
        if self.commit {
            self.probe.commit(env, i, c.applied(st));
        }
    }

    /// What the policy did since construction.
    pub fn counts(&self) -> ArcCounts {
        self.counts
    }

    /// The decision of flight `i` (track rad, speed m/s): its command given, or in force.
    fn decision(&self, env: &Env, i: usize) -> (f64, f64) {
        let f = &env.flights()[i];
        match self.commands[i] {
            Some(c) => c.applied(&env.si().steps()),
            None => (f.cmd_track_rad, f.cmd_speed_mps),
        }
    }

    /// The candidates around flight `i`'s decision, each with its path over `k` steps,
    /// that lose separation from no intruder but `except`.
    fn clean_but(&self, env: &Env, i: usize, except: u32, k: usize) -> Vec<(Command, Vec<Vec2>)> {
        let st = env.si().steps();
        candidates(self.decision(env, i), &st)
            .filter_map(|c| {
                let mut path = Vec::new();
                ArcProbe::own_path(env, i, c.applied(&st), k, &mut path);
                let clean = self
                    .probe
                    .lost_with(env, i, &path, Some(except))
                    .next()
                    .is_none();
                clean.then_some((c, path))
            })
            .collect()
    }

    /// The pair search (step 3 of the module's) for the flights of `failed`, over `k`
    /// steps.
    fn search_pairs(&mut self, env: &Env, failed: &[usize], k: usize) {
        let mut done = vec![false; env.flights().len()];
        let mut own = Vec::new();
        for &i in failed {
            if done[i] {
                continue;
            }
            ArcProbe::own_path(env, i, self.decision(env, i), k, &mut own);
            let mut lost = self.probe.lost_with(env, i, &own, None);
            let (Some(j), None) = (lost.next(), lost.next()) else {
                continue;
            };
            drop(lost);
            let (j, g) = (j as usize, &env.flights()[j as usize]);
            if !g.is_active() || !g.responding || done[j] {
                continue;
            }
            self.counts.paired += 1;
            let mine = self.clean_but(env, i, j as u32, k);
            if mine.is_empty() {
                continue;
            }
            let theirs = self.clean_but(env, j, i as u32, k);
            let found = mine.iter().find_map(|(ci, pi)| {
                theirs
                    .iter()
                    .find(|(_, pj)| !ArcProbe::paths_lose(env, pi, pj))
                    .map(|(cj, _)| (*ci, *cj))
            });
            if let Some((ci, cj)) = found {
                let st = env.si().steps();
                self.give(env, &st, i, ci);
                self.give(env, &st, j, cj);
                (done[i], done[j]) = (true, true);
                self.counts.paired_found += 1;
            }
        }
    }
}

/// Whether `path` (from now, step 0) leaves `airspace` before it comes within `tol_m` of
/// `target`.
fn leaves(path: &[Vec2], target: Vec2, tol_m: f64, airspace: &Airspace) -> bool {
    for p in &path[1..] {
        if (target - *p).norm2() <= tol_m * tol_m {
            return false;
        }
        if !airspace.contains(*p) {
            return true;
        }
    }
    false
}

impl MvpBsArcPolicy {
    /// The exit guard (step 4): a responding flight whose decision's arc leaves the sector
    /// within `ke` steps flies the first of [`EXIT_OFFSETS_DEG`] off direct-to-target, at
    /// the decision's speed, whose arc stays inside over `ke` steps and loses separation
    /// from no intruder over `ks`; none found, the decision stands.
    fn guard_exits(&mut self, env: &Env, ke: usize, ks: usize) {
        let st = env.si().steps();
        let (airspace, tol_m) = (env.airspace(), env.si().tol_m);
        let mut path = Vec::new();
        for (i, f) in env.flights().iter().enumerate() {
            if !f.is_active() || !f.responding {
                continue;
            }
            let decided = self.decision(env, i);
            ArcProbe::own_path(env, i, decided, ke, &mut path);
            if !leaves(&path, f.target, tol_m, airspace) {
                continue;
            }
            self.counts.exiting += 1;
            let direct = bearing_rad(f.pos, f.target);
            let probe = &mut self.probe;
            let found = EXIT_OFFSETS_DEG
                .iter()
                .map(|deg| Command {
                    track_rad: direct + deg.to_radians(),
                    speed_mps: decided.1,
                })
                .find(|c| {
                    ArcProbe::own_path(env, i, c.applied(&st), ke, &mut path);
                    !leaves(&path, f.target, tol_m, airspace)
                        && !probe.loses(env, i, c.applied(&st), ks)
                });
            if let Some(c) = found {
                self.commands[i] = Some(c);
                self.counts.kept_in += 1;
            }
        }
    }
}

impl Policy for MvpBsArcPolicy {
    fn name(&self) -> &str {
        "mvp_bs_arc"
    }
    fn reads_observations(&self) -> bool {
        false
    }

    fn act(&mut self, env: &Env, actions: &mut [u8]) {
        self.inner.act(env, actions);
        self.commands.clear();
        self.commands.extend_from_slice(self.inner.commands());
        let any = self.commands.iter().any(Option::is_some);
        if (self.veto_s <= 0.0 || !any) && self.search_s <= 0.0 {
            return;
        }
        if env.si().bank.is_none() {
            return;
        }
        let dt = env.si().dt_s;
        let steps = |h: f64| (h.max(0.0) / dt).ceil() as usize;
        let (kv, ks) = (steps(self.veto_s), steps(self.search_s));
        self.probe.prepare(env, kv.max(ks));
        if kv > 0 {
            let mut commands = std::mem::take(&mut self.commands);
            let (given, vetoed) =
                drop_brushes(env, &mut commands, |i, to| self.probe.loses(env, i, to, kv));
            self.commands = commands;
            self.counts.given += given;
            self.counts.vetoed += vetoed;
        }
        if ks == 0 {
            return;
        }
        let st = env.si().steps();
        for i in 0..self.commands.len() {
            if let Some(c) = self.commands[i] {
                self.give(env, &st, i, c);
            }
        }
        let mut failed = Vec::new();
        for (i, f) in env.flights().iter().enumerate() {
            if !f.is_active() || !f.responding {
                continue;
            }
            let decided = self.decision(env, i);
            if !self.probe.loses(env, i, decided, ks) {
                continue;
            }
            self.counts.searched += 1;
            let clean =
                candidates(decided, &st).find(|c| !self.probe.loses(env, i, c.applied(&st), ks));
            match clean {
                Some(c) => {
                    self.give(env, &st, i, c);
                    self.counts.found += 1;
                }
                None => failed.push(i),
            }
        }
        if self.pair_search {
            self.search_pairs(env, &failed, ks);
        }
        if self.exit_s > 0.0 {
            self.guard_exits(env, steps(self.exit_s), ks);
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
    use crate::policy::arc_probe::predict;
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

    /// Head-on at 450 kt, 12.25 NM apart (under a minute to go): no command of one flight
    /// alone clears the other holding its own, so the single search finds none; the pair
    /// search gives both a command, and the pair keeps separation it loses without it.
    /// (Intents held, as before stop 24. Committed, the other's `mvp_bs` turn is in the
    /// probe, and the shipped policy keeps separation too, as the last lines check.)
    #[test]
    fn the_pair_search_clears_a_head_on_pair_no_single_command_clears() {
        let scene = vec![
            flight(0.0, 0.0, 0.0, 450.0),
            flight(0.0, 12.25, 180.0, 450.0),
        ];
        let fly = |p: &mut MvpBsArcPolicy| {
            let mut env = bank_env_with(scene.clone());
            fly_episode(&mut env, p, |_, _| {});
            env.metrics().los_events
        };
        let (mut pair, mut single) = (
            MvpBsArcPolicy::new().with_commit(false),
            MvpBsArcPolicy::new()
                .without_pair_search()
                .with_commit(false),
        );
        assert_eq!(fly(&mut single), 1);
        let c = single.counts();
        assert!(c.searched > 0 && c.found == 0 && c.paired == 0, "{c:?}");
        assert_eq!(fly(&mut pair), 0);
        let c = pair.counts();
        assert!(c.found == 0 && c.paired_found > 0, "{c:?}");
        let mut committed = MvpBsArcPolicy::new();
        assert_eq!(fly(&mut committed), 0, "{:?}", committed.counts());
    }

    /// 10 NM inside the east edge, heading north-east with its target due north: the
    /// command in force leaves the sector within two minutes, so the guard over 120 s
    /// gives direct-to-target (the first candidate, whose arc stays inside); the same
    /// flight heading north, or the guard off, is left alone.
    #[test]
    fn the_exit_guard_turns_a_flight_heading_out_back_to_its_target() {
        use crate::test_util::flight_off_course;
        let guarded = |scene: Vec<crate::sim::FlightInit>, exit_s: f64| {
            let env = bank_env_with(scene);
            let mut p = MvpBsArcPolicy::new().with_exit_guard(exit_s);
            p.commands = vec![None];
            p.probe.prepare(&env, 18);
            p.guard_exits(&env, (exit_s / env.si().dt_s) as usize, 18);
            (p.commands[0], p.counts)
        };
        let (c, n) = guarded(vec![flight_off_course(190.0, 0.0, 45.0, 0.0, 450.0)], 120.0);
        assert_eq!((n.exiting, n.kept_in), (1, 1));
        let c = c.expect("a command");
        assert!(c.track_rad.abs() < 1e-9, "{c:?}");
        // Heading out, but the boundary is more than a minute away.
        let (c, n) = guarded(vec![flight_off_course(190.0, 0.0, 45.0, 0.0, 450.0)], 60.0);
        assert_eq!((c, n.exiting), (None, 0));
        let (c, n) = guarded(vec![flight_off_course(190.0, 0.0, 0.0, 0.0, 450.0)], 120.0);
        assert_eq!((c, n.exiting), (None, 0));
    }

    /// Flown over realistic-25 (20-minute episodes), the guard lands flights that
    /// `mvp_bs_arc`'s resolutions would take out of the sector: fewer exits, more arrivals.
    #[test]
    fn the_exit_guard_keeps_flights_in_the_sector() {
        let mut cfg = crate::preset::load(Some("realistic-25"), None, &[])
            .unwrap()
            .sim;
        cfg.duration_min = Some(20.0);
        let fly = |p: &mut MvpBsArcPolicy| {
            let mut env = Env::new(cfg.clone()).unwrap();
            let (mut exited, mut arrived) = (0, 0);
            for seed in 1..=6 {
                env.reset(seed).unwrap();
                fly_episode(&mut env, p, |_, _| {});
                exited += env.metrics().exited;
                arrived += env.metrics().arrived;
            }
            (exited, arrived)
        };
        let plain = fly(&mut MvpBsArcPolicy::new());
        let mut g = MvpBsArcPolicy::new().with_exit_guard(120.0);
        let guarded = fly(&mut g);
        assert!(
            2 * guarded.0 < plain.0,
            "exits {guarded:?} against {plain:?}"
        );
        assert!(
            guarded.1 > plain.1,
            "arrivals {guarded:?} against {plain:?}"
        );
        assert!(g.counts().kept_in > 0);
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
