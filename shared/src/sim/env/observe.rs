//! The perception half of a step (docs/model.md#step, steps 4-5): separation, conflicts
//! and loss-of-separation events from the true state, then each flight's reward and
//! observation from what it perceives of the others.

use crate::geometry::{Vec2, atan2_approx, bearing_rad, velocity};
use crate::obs::knn::{KnnScene, KnnShape, TargetKnown};
use crate::obs::{NUM_SECTORS, ObsLayout, OwnView, SECTOR_FEATURES, write_own_rows};
use crate::reward::{shaping_reward, step_reward_on_track, workload_penalty};
use crate::units::{m_to_nm, wrap_pi};

use super::bearings::{ON, UNSURE, bearings};
use super::rows::{FilledRow, fill as fill_rows};
use super::sightings::Sightings;
use super::{Env, Flight, FlightStatus};
use crate::sim::spatial::Pair;

/// The relative bearing of a flight seen at `seen` from ownship `own`, rad in (-pi, pi].
#[inline]
pub(super) fn theta_rad(own: &Flight, seen: Vec2) -> f64 {
    wrap_pi(bearing_rad(own.pos, seen) - own.track_rad)
}

/// How far `theta_fast` may be from `theta_rad`: the two differ by libm's atan2 error
/// (under 1 ulp), `atan2_approx`'s (under 2e-15, tested) and a few roundings of angles
/// below 2pi (each under 5e-16), so under 1e-14 rad; this is 100 times that.
pub(super) const THETA_TOL_RAD: f64 = 1e-12;

/// `theta_rad(own, seen)` to the observation's precision, without libm's atan2 and its
/// branches: a value that rounds to the same f32 as `theta_rad`, or `None` where that is
/// not certain (within `THETA_TOL_RAD` of an f32 rounding boundary or of +-pi, where the
/// wrap could go either way), and the caller must take `theta_rad`.
#[inline]
pub(super) fn theta_fast(own: &Flight, seen: Vec2) -> Option<f64> {
    use std::f64::consts::{PI, TAU};
    let rel = seen - own.pos;
    let t = atan2_approx(rel.x, rel.y) - own.track_rad;
    // A product rather than a select, which would be a coin-toss branch.
    let t = t + TAU * f64::from(u8::from(t <= -PI));
    // Rounding is monotone: when both ends of the interval round to the same f32, so
    // does theta_rad, which lies inside it.
    let same = (t - THETA_TOL_RAD) as f32 == (t + THETA_TOL_RAD) as f32;
    let inside = (t.abs() < PI - 1e-9) & (0.0..TAU).contains(&own.track_rad);
    (same & inside).then_some(t)
}

/// The bearing from `f` to its target and whether its track is within `tol_rad` of it
/// (the reward's `on_track`), without libm's atan2: `atan2_approx`'s bearing, which rounds
/// to the same f32 as `bearing_rad` (all the thesis35 observation keeps of it), with the
/// same `on_track`, or `None` where either is not certain and the caller must take
/// `bearing_rad`. Sure when both ends of the `THETA_TOL_RAD` band around the approximate
/// bearing agree: the f32 rounding is monotone, and the track error is monotone in the
/// bearing between the points where `wrap_pi`'s branches or the sign change, which lie
/// where the error is about 0 or pi, so both ends say on track or both say off across
/// those (hence `tol_rad` must lie well inside (0, pi), as `bearing_fast_tol_ok` checks).
#[inline]
pub(super) fn bearing_fast(f: &Flight, tol_rad: f64) -> Option<(f64, bool)> {
    use std::f64::consts::TAU;
    let rel = f.target - f.pos;
    let a = atan2_approx(rel.x, rel.y);
    // A product rather than a select, which would be a coin-toss branch.
    let b = a + TAU * f64::from(u8::from(a < 0.0));
    let (lo, hi) = (b - THETA_TOL_RAD, b + THETA_TOL_RAD);
    let on = |x: f64| wrap_pi(f.track_rad - x).abs() < tol_rad;
    // Away from bearing_rad's wrap at 0 / 2pi, a track in [0, 2pi), and a NaN (a flight
    // on its target) fails every compare.
    let inside = (lo > 1e-9) & (hi < TAU - 1e-9) & (0.0..TAU).contains(&f.track_rad);
    let on_lo = on(lo);
    let same = ((lo as f32) == (hi as f32)) & (on_lo == on(hi));
    (inside & same).then_some((b, on_lo))
}

/// Whether `bearing_fast` may decide the reward's `on_track` for tolerance `tol_rad`:
/// far from 0 and pi, where the track error's branches change, by more than the band.
fn bearing_fast_tol_ok(tol_rad: f64) -> bool {
    (1e-6..std::f64::consts::PI - 1e-6).contains(&tol_rad)
}

/// Lowers `x` to `v` if `v` is smaller: `f64::min` without its NaN handling (a few
/// instructions a call in the pair loop), the same bits for the distances here, which
/// are never NaN nor -0. Always stored, so that it compiles to a `minsd` and not to a
/// branch that mispredicts about every other pair in dense traffic.
#[inline(always)]
fn lower(x: &mut f64, v: f64) {
    *x = if v < *x { v } else { *x };
}

/// A sector's closest intruder as one key: the distance's bits above the intruder's id.
/// Distances are never negative nor NaN, so their bits order as the distances do, and one
/// unsigned minimum (a compare, a subtract with borrow and two conditional moves) keeps
/// the nearer intruder and, between equal distances, the lower id, as the pair of
/// compares it replaced did.
pub(super) type Winner = u128;

/// The winner key of intruder `id` at distance `d`.
#[inline(always)]
const fn winner(d: f64, id: u32) -> Winner {
    ((d.to_bits() as u128) << 64) | id as u128
}

/// The (distance, intruder id) a winner key holds.
#[inline(always)]
const fn unpack(w: Winner) -> (f64, u32) {
    (f64::from_bits((w >> 64) as u64), w as u32)
}

/// A sector with no intruder: infinitely far, id `u32::MAX`.
pub(super) const NO_WINNER: Winner = winner(f64::INFINITY, u32::MAX);

/// A flight perceiving flight `other` at perceived distance `d_seen`, in the sector of
/// winner slot `slot` (every sighting's: `Sightings` settled the declined ones) of the
/// flights' winners `slots`, flat: per sector, its closest intruder.
#[inline(always)]
fn see(slots: &mut [Winner], (other, d_seen, slot): (usize, f64, u32)) {
    debug_assert!(d_seen >= 0.0 && d_seen.is_sign_positive(), "{d_seen}");
    // Ties broken by id so the grid's pair order cannot change the result; always
    // stored, a minimum rather than a branch that goes either way in dense traffic.
    let slot = &mut slots[slot as usize];
    *slot = (*slot).min(winner(d_seen, other as u32));
}

/// The buffers the pair loop writes, cut to the flight count: disjoint borrows, so that
/// the loop keeps their bases in registers and the compiler drops most bounds checks
/// (in dense traffic it runs ~7 times per flight and step).
struct PairScan<'a> {
    d_closest: &'a mut [f64],
    d_seen_min: &'a mut [f64],
    best: &'a mut [[Winner; NUM_SECTORS]],
    conflict_pairs: &'a mut Vec<(u32, u32)>,
    conflict_d: &'a mut Vec<((u32, u32), f64)>,
    ever_in_conflict: &'a mut [u64],
    /// The sector of each sighting (and perceived distances under noise), per pair.
    sightings: &'a Sightings,
}

impl PairScan<'_> {
    /// Every pair's separation, conflict and, for a sector layout (`SECTORS`), sightings
    /// both ways; the smallest separation, m. `NOISY` is whether surveillance noise is on.
    /// The knn layouts read the pairs themselves: they never used the sector winners.
    /// Two passes over the pairs, separations then sightings: each keeps its few bases
    /// and running values in registers, where one loop doing both spilled and reloaded
    /// them every pair. What each writes depends only on its own pass's order.
    /// `CLOSEST`: whether the separations pass lowers the flights' closest distances
    /// (else the caller takes them from the sector winners, `closest_from_winners`).
    fn run<const NOISY: bool, const SECTORS: bool, const CLOSEST: bool>(
        &mut self,
        pairs: &[Pair],
        d_min_m: f64,
    ) -> f64 {
        let min_sep_m = self.separations::<CLOSEST>(pairs, d_min_m);
        if SECTORS {
            self.sightings::<NOISY>(pairs);
        }
        min_sep_m
    }

    /// Each pair's separation into the flights' closest distances (if `CLOSEST`), and its
    /// conflict (in pair order); the smallest separation, m.
    fn separations<const CLOSEST: bool>(&mut self, pairs: &[Pair], d_min_m: f64) -> f64 {
        let n = self.d_closest.len();
        let d_closest = &mut self.d_closest[..n];
        let mut min_sep_m = f64::INFINITY;
        for p in pairs {
            let (i, j, d) = (p.i as usize, p.j as usize, p.d_m);
            lower(&mut min_sep_m, d);
            if CLOSEST {
                lower(&mut d_closest[i], d);
                lower(&mut d_closest[j], d);
            }
            if d < d_min_m {
                self.conflict_pairs.push((p.i, p.j));
                self.conflict_d.push(((p.i.min(p.j), p.i.max(p.j)), d));
                let bit = i * n + j;
                self.ever_in_conflict[bit / 64] |= 1 << (bit % 64);
            }
        }
        min_sep_m
    }

    /// Each pair's sightings both ways into the flights' sector winners (and, under
    /// noise, `NOISY`, their closest perceived distances).
    fn sightings<const NOISY: bool>(&mut self, pairs: &[Pair]) {
        let m = pairs.len();
        let s = self.sightings;
        // Zipped with the pairs: no index to check against the sightings' lengths.
        let (sec_i, sec_j) = (&s.sec_i[..m], &s.sec_j[..m]);
        let n = self.best.len();
        let best = self.best.as_flattened_mut();
        if !NOISY {
            // Without noise the perceived distance is the true one.
            for ((p, &si), &sj) in pairs.iter().zip(sec_i).zip(sec_j) {
                let (i, j, d) = (p.i as usize, p.j as usize, p.d_m);
                see(best, (j, d, si));
                see(best, (i, d, sj));
            }
            return;
        }
        let d_seen_min = &mut self.d_seen_min[..n];
        let (ds_i, ds_j) = (&s.d_i[..m], &s.d_j[..m]);
        let seen = pairs.iter().zip(sec_i).zip(sec_j).zip(ds_i).zip(ds_j);
        for ((((p, &si), &sj), &di), &dj) in seen {
            let (i, j) = (p.i as usize, p.j as usize);
            lower(&mut d_seen_min[i], di);
            lower(&mut d_seen_min[j], dj);
            see(best, (j, di, si));
            see(best, (i, dj, sj));
        }
    }
}

impl Env {
    /// docs/model.md#step, steps 4-5: separation, conflicts and reward from the true state; the
    /// observation from what each flight perceives of the others.
    pub(super) fn observe(&mut self) {
        let si = self.si;
        let n = self.flights.len();
        self.grid
            .pairs_within(&self.positions, &self.active_ids, si.d_det_m);
        self.conflict_pairs.clear();
        self.conflict_d.clear();
        for &i in &self.active_ids {
            self.d_closest_m[i as usize] = si.d_det_m;
            self.d_closest_seen_m[i as usize] = si.d_det_m;
            self.best[i as usize] = [NO_WINNER; NUM_SECTORS];
        }
        let noisy = self.surveillance.is_on();
        let flights = &self.flights[..n];
        let seen = if noisy {
            &self.surveillance.seen_all()[..n]
        } else {
            flights
        };
        // Without observations the sightings are not needed: the flights' closest
        // distances come from the separations pass, the same minima of the same distances.
        let sectors = self.observing && self.layout.knn_shape().is_none();
        if sectors {
            self.sightings
                .classify(flights, seen, self.grid.pairs(), noisy);
        }
        let mut scan = PairScan {
            d_closest: &mut self.d_closest_m[..n],
            d_seen_min: &mut self.d_closest_seen_m[..n],
            best: &mut self.best[..n],
            conflict_pairs: &mut self.conflict_pairs,
            conflict_d: &mut self.conflict_d,
            ever_in_conflict: &mut self.ever_in_conflict,
            sightings: &self.sightings,
        };
        // Without noise, every pair is a sighting both ways at its true distance, so a
        // flight's closest distance is its nearest sector winner's (or d_det): in dense
        // traffic (two pairs a flight and more) six minima a flight are cheaper than two
        // a pair, and give the same bits (the minimum of the same distances).
        let pairs = self.grid.pairs();
        let from_winners = sectors && !noisy && pairs.len() >= 2 * self.active_ids.len();
        let min_sep_m = match (noisy, sectors, from_winners) {
            (true, true, _) => scan.run::<true, true, true>(pairs, si.d_min_m),
            (false, true, false) => scan.run::<false, true, true>(pairs, si.d_min_m),
            (false, true, true) => scan.run::<false, true, false>(pairs, si.d_min_m),
            (_, false, _) => scan.run::<false, false, true>(pairs, si.d_min_m),
        };
        if from_winners {
            self.closest_from_winners();
        }
        self.metrics.simultaneous_conflicts += self.conflict_pairs.len() as u32;
        self.metrics.min_separation_nm = self.metrics.min_separation_nm.min(m_to_nm(min_sep_m));
        self.traffic.update_los(&self.conflict_d, self.step);
        // Two instances: the observing one is the loop as it was before the skip existed.
        if !self.observing {
            self.rewards_and_observations::<false>();
            self.obs_stale = true;
            return;
        }
        if self.obs_stale {
            // Flights done while the observations were off still hold their last rows.
            self.obs.fill(0.0);
            self.obs_stale = false;
        }
        self.rewards_and_observations::<true>();
        if let Some(shape) = self.layout.knn_shape() {
            self.knn_observations(shape);
        }
    }

    /// Each active flight's closest distance as its nearest sector winner's, at most
    /// d_det (the pair loop's start): noiseless sector layouts only, where the winners'
    /// distances are the true ones of every pair.
    fn closest_from_winners(&mut self) {
        let d_det_m = self.si.d_det_m;
        for &i in &self.active_ids {
            let i = i as usize;
            let mut d = d_det_m;
            for &w in &self.best[i] {
                lower(&mut d, unpack(w).0);
            }
            self.d_closest_m[i] = d;
        }
    }

    /// The knn layouts' rows (docs/model.md#knn-layouts): candidates are the detection-range
    /// pairs, intruders are read as perceived (with surveillance noise when it is on).
    pub(super) fn knn_observations(&mut self, shape: KnnShape) {
        let seen = if self.surveillance.is_on() {
            self.surveillance.seen_all()
        } else {
            &self.flights
        };
        let scene = KnnScene {
            flights: &self.flights,
            seen,
            edges: &self.edges,
            unit_track: &self.unit_track,
            target: TargetKnown {
                d_m: &self.d_target_m,
                bearing_rad: &self.bearing_tgt_rad,
                known: &self.acted,
            },
            scales: &self.si.scales,
        };
        self.knn.fill(
            &mut self.obs,
            shape,
            &scene,
            &self.active_ids,
            self.grid.pairs().iter().map(|p| (p.i, p.j)),
        );
    }

    /// Each acting flight's reward and, when observing, each active flight's observation
    /// row (and zeros for the flights done).
    pub(super) fn rewards_and_observations<const OBSERVING: bool>(&mut self) {
        let si = self.si;
        let dim = self.layout.dim();
        let k = &self.cfg.reward;
        let noisy = self.surveillance.is_on();
        let tol_rad = k.track_tolerance_deg.to_radians();
        // Only thesis35 keeps nothing of the bearing but its f32 (boundary40's row takes
        // the track error in f64; the knn layouts take their own bearing).
        let fast = self.layout == ObsLayout::Thesis35 && bearing_fast_tol_ok(tol_rad);
        if fast {
            let simd = self.sightings.simd;
            let (b, on) = (&mut self.bearing_tgt_rad, &mut self.on_track);
            bearings(&self.flights, &self.acted_ids, tol_rad, simd, b, on);
        }
        for &id in &self.acted_ids {
            let i = id as usize;
            let f = &self.flights[i];
            let (bearing, on_track) = if fast && self.on_track[i] != UNSURE {
                (self.bearing_tgt_rad[i], self.on_track[i] == ON)
            } else {
                let b = bearing_rad(f.pos, f.target);
                (b, wrap_pi(f.track_rad - b).abs() < tol_rad)
            };
            self.bearing_tgt_rad[i] = bearing;
            let r = step_reward_on_track(
                k,
                on_track,
                self.d_closest_m[i],
                si.d_min_m,
                si.d_alert_m,
                self.terminal[i],
            ) + shaping_reward(
                k,
                self.progress_m[i] / (si.v_max_mps * si.dt_s),
                f.status == FlightStatus::Arrived,
                f.status == FlightStatus::Exited,
            ) - workload_penalty(k, self.changed[i]);
            self.rewards[i] = r as f32;
            if OBSERVING && !f.is_active() {
                self.obs[i * dim..(i + 1) * dim].fill(0.0);
            }
        }
        if !OBSERVING || self.layout.knn_shape().is_some() {
            // No rows at all, or the knn pass writes them.
            return;
        }
        let sc = &si.scales;
        self.filled.clear();
        for &id in &self.active_ids {
            let i = id as usize;
            let f = &self.flights[i];
            debug_assert_eq!(self.d_target_m[i], (f.target - f.pos).norm());
            debug_assert!(
                (f.vel - velocity(f.speed_mps, f.track_rad)).norm() <= 1e-9 * f.speed_mps,
                "velocity out of step with track and speed: sectors would be misread"
            );
            // A flight that acted has not moved since its reward took the bearing.
            let bearing = if self.acted[i] {
                self.bearing_tgt_rad[i]
            } else {
                bearing_rad(f.pos, f.target)
            };
            // Each filled sector's row is listed, to be written four at a time after
            // the loop; an empty one copies its filler. One test of whether the sector
            // has an intruder (it goes either way in dense traffic).
            // Cut once: the sectors' chunks then need no bounds checks of their own.
            let row = &mut self.obs[i * dim..(i + 1) * dim];
            let sectors = row[..NUM_SECTORS * SECTOR_FEATURES].chunks_exact_mut(SECTOR_FEATURES);
            for (s, ((&w, out), empty)) in self.best[i]
                .iter()
                .zip(sectors)
                .zip(&self.empty_rows)
                .enumerate()
            {
                let (d, j) = unpack(w);
                if j == u32::MAX {
                    out.copy_from_slice(empty);
                    continue;
                }
                self.filled.push(FilledRow {
                    d_m: d,
                    own: id,
                    intr: j,
                    off: (i * dim + s * SECTOR_FEATURES) as u32,
                });
            }
            let own = OwnView {
                pos: f.pos,
                d_target_m: self.d_target_m[i],
                bearing_rad: bearing,
                track_rad: f.track_rad,
                speed_mps: f.speed_mps,
                d_closest_m: if noisy {
                    self.d_closest_seen_m[i]
                } else {
                    self.d_closest_m[i]
                },
                edges: &self.edges,
            };
            write_own_rows(row, self.layout, sc, &own);
        }
        let n = self.flights.len();
        let seen = if noisy {
            &self.surveillance.seen_all()[..n]
        } else {
            &self.flights
        };
        let simd = self.sightings.simd;
        fill_rows(&self.flights, seen, sc, &self.filled, &mut self.obs, simd);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A flight at `pos` on `track_rad`, the rest irrelevant to theta.
    fn at(pos: Vec2, track_rad: f64) -> Flight {
        crate::test_util::active_flight(pos, track_rad, 230.0)
    }

    /// Whenever `bearing_fast` answers, it gives `bearing_rad`'s f32 and the reward's
    /// `on_track` of the exact bearing: random flights, tracks on the bearing (the
    /// common case of a flight flying direct), within a hair of the tolerance, bearings
    /// by 0 / 2pi and north / south of the target, and a flight on its target.
    #[test]
    fn bearing_fast_agrees_with_bearing_rad() {
        use std::f64::consts::TAU;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
        let (mut fast, mut fallback) = (0u32, 0u32);
        for tol_deg in [1.0, 5.0, 0.01, 179.0] {
            let tol = f64::to_radians(tol_deg);
            assert!(bearing_fast_tol_ok(tol));
            for k in 0..250_000 {
                let pos = Vec2::new(rng.random_range(-3e5..3e5), rng.random_range(-3e5..3e5));
                let d = 10f64.powf(rng.random_range(0.0..5.5));
                let dir = match k % 6 {
                    0 => 0.0,
                    1 => std::f64::consts::PI,
                    _ => rng.random_range(0.0..TAU),
                } + rng.random_range(-1e-9..1e-9) * f64::from(u8::from(k % 4 == 0));
                let target = if k % 997 == 0 {
                    pos
                } else {
                    pos + Vec2::from_compass(dir) * d
                };
                let exact = bearing_rad(pos, target);
                let track = match k % 5 {
                    0 => exact,
                    1 => crate::units::wrap_2pi(
                        exact + tol * (1.0 + rng.random_range(-1e-12..1e-12)),
                    ),
                    2 => crate::units::wrap_2pi(exact - tol + rng.random_range(-1e-13..1e-13)),
                    3 => crate::units::wrap_2pi(
                        exact + std::f64::consts::PI + rng.random_range(-1e-12..1e-12),
                    ),
                    _ => rng.random_range(0.0..TAU),
                };
                let mut f = at(pos, track);
                f.target = target;
                let want_on = wrap_pi(track - exact).abs() < tol;
                // Away from the wrap at north and the tolerance's edges.
                let general = k % 6 >= 2 && matches!(k % 5, 0 | 3 | 4) && k % 997 != 0;
                match bearing_fast(&f, tol) {
                    Some((b, on)) => {
                        assert_eq!(b as f32, exact as f32, "{f:?}: {b} vs {exact}");
                        assert_eq!(on, want_on, "{f:?} tol {tol}");
                        fast += u32::from(general);
                    }
                    None => fallback += u32::from(general),
                }
            }
        }
        // In general position the exact route is the exception (near f32 midpoints);
        // on the edges it is the rule.
        assert!(fallback * 50 < fast, "{fallback} fallbacks, {fast} fast");
    }

    #[test]
    fn theta_fast_rounds_to_the_same_f32_as_theta_rad() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(31);
        let (mut fast, mut fallback) = (0u32, 0u32);
        for k in 0..1_000_000 {
            let track = match k % 5 {
                0 => 0.0,
                1 => std::f64::consts::TAU.next_down(),
                _ => rng.random_range(0.0..std::f64::consts::TAU),
            };
            let own = at(
                Vec2::new(rng.random_range(-3e5..3e5), rng.random_range(-3e5..3e5)),
                track,
            );
            // Offsets at any distance, some dead ahead or astern, some along an axis.
            let d = 10f64.powf(rng.random_range(0.0..5.5));
            let dir = match k % 7 {
                0 => track,
                1 => track + std::f64::consts::PI,
                2 => 0.0,
                3 => std::f64::consts::FRAC_PI_2 * f64::from(rng.random_range(0..4u8)),
                _ => rng.random_range(0.0..std::f64::consts::TAU),
            } + rng.random_range(-1e-6..1e-6) * f64::from(u8::from(k % 3 == 0));
            let seen = own.pos + Vec2::from_compass(dir) * d;
            let random = k % 7 >= 4 && k % 5 >= 2;
            match theta_fast(&own, seen) {
                Some(t) => {
                    let want = theta_rad(&own, seen);
                    assert_eq!(t as f32, want as f32, "{own:?} {seen:?}: {t} vs {want}");
                    fast += u32::from(random);
                }
                None => fallback += u32::from(random),
            }
        }
        // In general position the atan2 route is the exception (near f32 midpoints); dead
        // ahead, astern and along the axes it is the rule.
        assert!(fallback * 1000 < fast, "{fallback} fallbacks, {fast} fast");
    }
}
