//! The "knn8" and "knn16" observations (docs/model.md#knn-layouts): the k intruders within
//! detection range that come closest soonest, one row each, then an ownship row.
//!
//! Unlike thesis35 every feature is in the ownship's frame (ahead along its track, to its
//! right), so rotating or translating the whole scene leaves the observation unchanged, and
//! rows are ordered by the encounter, not by flight id, so renumbering flights does not
//! change it either. Both are what a permutation-invariant encoder (nn::deepsets) relies on.

use super::knn_rank::{Candidate, Ranking};
use super::sincos::sin_cos_f32_all;
use super::{BOUNDARY_FEATURES, BoundaryEdges, ObsScales, write_boundary_distances};
use crate::geometry::{Vec2, bearing_rad};
use crate::sim::Flight;
use crate::sim::dynamics::UnitCache;
use crate::units::wrap_pi;

/// Features per intruder row.
pub const KNN_ROW_FEATURES: usize = 11;
/// Ownship features (after the intruder rows): 6 of its own, then the boundary40 row.
pub const KNN_OWN_FEATURES: usize = 6 + BOUNDARY_FEATURES;

/// Length of a knn observation with `k` intruder rows.
pub const fn knn_dim(k: usize) -> usize {
    k * KNN_ROW_FEATURES + KNN_OWN_FEATURES
}

/// The shape of a knn observation: `k` intruder rows of [`KNN_ROW_FEATURES`], then the
/// ownship row of [`KNN_OWN_FEATURES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KnnShape {
    /// Intruder rows.
    pub k: usize,
}

impl KnnShape {
    /// Floats per observation.
    pub fn dim(self) -> usize {
        knn_dim(self.k)
    }
    /// The knn shape of an observation `dim` floats long, if `dim` is one (k >= 1).
    pub fn from_dim(dim: usize) -> Option<Self> {
        let rows = dim.checked_sub(KNN_OWN_FEATURES)?;
        (rows > 0 && rows.is_multiple_of(KNN_ROW_FEATURES)).then_some(Self {
            k: rows / KNN_ROW_FEATURES,
        })
    }
}

/// The knn pass's buffers, reused across steps: each flight's candidate intruders (the
/// detection-range pairs, as adjacency lists) and the ranking scratch.
#[derive(Debug, Clone, Default)]
pub struct KnnPass {
    start: Vec<u32>,
    fill: Vec<u32>,
    cand: Vec<u32>,
    ranking: Ranking,
    /// The angles whose sin and cos a flight's observation holds (each row's, then the
    /// ownship's two), and those sines and cosines: taken together, on lanes.
    angles: Vec<f64>,
    trig: Vec<(f32, f32)>,
}

/// Where the knn pass reads the scene: the true flights (ownship), what each flight
/// perceives of the others (the true state itself without surveillance noise), the
/// sector's vertices and the observation scales.
#[derive(Debug, Clone, Copy)]
pub struct KnnScene<'a> {
    /// Every flight, true state.
    pub flights: &'a [Flight],
    /// Every flight as the others perceive it.
    pub seen: &'a [Flight],
    /// The sector's edges.
    pub edges: &'a BoundaryEdges,
    /// Each flight's cached unit vector of its straight leg, where there is one (bank
    /// dynamics; empty otherwise): the ownship's unit track vector without a `sin_cos`
    /// when its track is the one cached.
    pub unit_track: &'a [UnitCache],
    /// What the step already took of each flight's way to its target (empty: none).
    pub target: TargetKnown<'a>,
    /// Normalisation scales.
    pub scales: &'a ObsScales,
}

/// Each flight's distance to its target (`(target - pos).norm()`, as `Env` keeps it) and,
/// for the flights whose reward took it this step, its bearing to it (`bearing_rad(pos,
/// target)`): the same values, so the ownship rows need not take them again.
#[derive(Debug, Clone, Copy, Default)]
pub struct TargetKnown<'a> {
    /// By flight id.
    pub d_m: &'a [f64],
    /// By flight id, where `known`.
    pub bearing_rad: &'a [f64],
    /// Whether `bearing_rad` holds this step's bearing.
    pub known: &'a [bool],
}

impl TargetKnown<'_> {
    /// Flight `i`'s (distance, bearing) to its target.
    #[inline]
    fn of(&self, i: usize, f: &Flight) -> (f64, f64) {
        let d_m = self.d_m.get(i).copied();
        let bearing = self
            .known
            .get(i)
            .filter(|&&k| k)
            .and(self.bearing_rad.get(i))
            .copied();
        (
            d_m.unwrap_or_else(|| (f.target - f.pos).norm()),
            bearing.unwrap_or_else(|| bearing_rad(f.pos, f.target)),
        )
    }
}

impl KnnPass {
    /// A pass on `lanes` (one the CPU runs) that counts ranks or always sorts: every route
    /// gives the same rows.
    #[cfg(test)]
    fn with_routes(count: bool, lanes: super::knn_rank::Lanes) -> Self {
        Self {
            ranking: Ranking::with_routes(count, lanes),
            ..Self::default()
        }
    }

    /// Writes the knn observation of every flight in `active` into `obs` (`dim` floats per
    /// flight, by id); the candidates of flight i are the other ends of `pairs` that name i.
    pub fn fill(
        &mut self,
        obs: &mut [f32],
        shape: KnnShape,
        scene: &KnnScene<'_>,
        active: &[u32],
        pairs: impl Iterator<Item = (u32, u32)> + Clone,
    ) {
        let n = scene.flights.len();
        // Adjacency lists in one flat buffer (counting sort by flight).
        self.start.clear();
        self.start.resize(n + 1, 0);
        for (i, j) in pairs.clone() {
            self.start[i as usize + 1] += 1;
            self.start[j as usize + 1] += 1;
        }
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        self.fill.clear();
        self.fill.extend_from_slice(&self.start[..n]);
        self.cand.clear();
        self.cand.resize(self.start[n] as usize, 0);
        for (i, j) in pairs {
            for (a, b) in [(i, j), (j, i)] {
                let slot = &mut self.fill[a as usize];
                self.cand[*slot as usize] = b;
                *slot += 1;
            }
        }
        let dim = shape.dim();
        for &id in active {
            let i = id as usize;
            let (s, e) = (self.start[i] as usize, self.start[i + 1] as usize);
            let row = &mut obs[i * dim..(i + 1) * dim];
            self.write_row(row, shape, scene, i, (s, e));
        }
    }

    /// Writes flight `own`'s observation, its candidates `self.cand[cands.0..cands.1]`.
    fn write_row(
        &mut self,
        row: &mut [f32],
        shape: KnnShape,
        scene: &KnnScene<'_>,
        own: usize,
        cands: (usize, usize),
    ) {
        let sc = scene.scales;
        let f = &scene.flights[own];
        let cands = &self.cand[cands.0..cands.1];
        let ranking = &mut self.ranking;
        let d_closest_m = ranking.take(f, scene.seen, cands, sc.tcpa_cap_s, sc.d_det_m);
        let (intruders, own_row) = row.split_at_mut(shape.k * KNN_ROW_FEATURES);
        intruders.fill(0.0);
        // One sin_cos of the ownship's track for all its rows (none on a straight leg).
        let ahead = (scene
            .unit_track
            .get(own)
            .and_then(|u| u.cached(f.track_rad)))
        .unwrap_or_else(|| Vec2::from_compass(f.track_rad));
        ranking.place();
        let angles = &mut self.angles;
        angles.clear();
        // The first k candidates in the order, each in its row; the rest have none.
        for (r, out) in intruders
            .chunks_exact_mut(KNN_ROW_FEATURES)
            .take(ranking.len())
            .enumerate()
        {
            let c = ranking.at_row(r);
            let g = &scene.seen[c.id as usize];
            angles.push(write_intruder(out, sc, f, ahead, g, c));
        }
        let (cmd_err, track_err) = write_own(
            own_row,
            sc,
            f,
            ahead,
            d_closest_m,
            scene.edges,
            scene.target.of(own, f),
        );
        angles.extend([cmd_err, track_err]);
        self.trig.resize(angles.len(), (0.0, 0.0));
        sin_cos_f32_all(angles, &mut self.trig);
        let (rows_trig, own_trig) = self.trig.split_last_chunk::<2>().expect("own angles");
        for (out, &(s, c)) in intruders.chunks_exact_mut(KNN_ROW_FEATURES).zip(rows_trig) {
            (out[8], out[9]) = (s, c);
        }
        (own_row[3], own_row[4]) = own_trig[0];
        (own_row[6], own_row[7]) = own_trig[1];
    }
}

/// Components of `v` in the frame of a flight whose unit track vector is `ahead`
/// (`Vec2::from_compass` of its track): (ahead, right).
#[inline]
fn own_frame(v: Vec2, ahead: Vec2) -> (f64, f64) {
    let (s, c) = (ahead.x, ahead.y);
    // Ahead is (sin t, cos t) in (east, north); right is ahead turned 90 degrees clockwise.
    (v.x * s + v.y * c, v.x * c - v.y * s)
}

/// Scaled speed in [0, 1] over the configured speed range.
#[inline]
fn speed_unit(sc: &ObsScales, v_mps: f64) -> f32 {
    ((v_mps - sc.v_min_mps) / (sc.v_max_mps - sc.v_min_mps)) as f32
}

/// One intruder row: present flag 1, position (ahead, right) / d_det, velocity relative to
/// the ownship (ahead, right) / v_max, distance / d_det, time to CPA / cap, distance at CPA /
/// d_det, sin and cos of its commanded track relative to the ownship's track, its commanded
/// speed over the speed range. `ahead` is the ownship's unit track vector and `cand` the
/// intruder as ranked, its CPA and distance. The sin and cos are the caller's, of the
/// angle returned.
fn write_intruder(
    out: &mut [f32],
    sc: &ObsScales,
    f: &Flight,
    ahead: Vec2,
    g: &Flight,
    cand: Candidate,
) -> f64 {
    let c = cand.cpa;
    let (r, w) = (g.pos - f.pos, g.vel - f.vel);
    let (ra, rr) = own_frame(r, ahead);
    let (wa, wr) = own_frame(w, ahead);
    let rel_cmd = g.cmd_track_rad - f.track_rad;
    out[0] = 1.0;
    out[1] = (ra / sc.d_det_m) as f32;
    out[2] = (rr / sc.d_det_m) as f32;
    out[3] = (wa / sc.v_max_mps) as f32;
    out[4] = (wr / sc.v_max_mps) as f32;
    out[5] = (cand.d_m / sc.d_det_m) as f32;
    out[6] = (c.t_s / sc.tcpa_cap_s) as f32;
    out[7] = (c.d_m / sc.d_det_m).min(1.0) as f32;
    out[10] = speed_unit(sc, g.cmd_speed_mps);
    rel_cmd
}

/// The ownship row: distance to target / d_det, closest perceived intruder / d_det (1 when
/// none), flown speed over the speed range, sin and cos of the commanded track's error
/// against the bearing to target, commanded speed over the speed range; then the boundary40
/// row (whose sin and cos are of the flown track's error).
/// `ahead` is the ownship's unit track vector, and the last its distance and bearing to its
/// target. The two sines and cosines are the caller's, of the commanded and the flown
/// track's errors returned.
fn write_own(
    out: &mut [f32],
    sc: &ObsScales,
    f: &Flight,
    ahead: Vec2,
    d_closest_m: f64,
    edges: &BoundaryEdges,
    (d_target_m, bearing): (f64, f64),
) -> (f64, f64) {
    let cmd_err = wrap_pi(f.cmd_track_rad - bearing);
    out[0] = (d_target_m / sc.d_det_m) as f32;
    out[1] = (d_closest_m.min(sc.d_det_m) / sc.d_det_m) as f32;
    out[2] = speed_unit(sc, f.speed_mps);
    out[5] = speed_unit(sc, f.cmd_speed_mps);
    let (d_exit, d_edge) = edges.distances(f.pos, ahead);
    write_boundary_distances(&mut out[8..], sc, d_exit, d_target_m, d_edge);
    (cmd_err, wrap_pi(f.track_rad - bearing))
}

#[cfg(test)]
#[path = "knn_tests.rs"]
mod tests;
