//! The "knn8" and "knn16" observations (docs/model.md#knn-layouts): the k intruders within
//! detection range that come closest soonest, one row each, then an ownship row.
//!
//! Unlike thesis35 every feature is in the ownship's frame (ahead along its track, to its
//! right), so rotating or translating the whole scene leaves the observation unchanged, and
//! rows are ordered by the encounter, not by flight id, so renumbering flights does not
//! change it either. Both are what a permutation-invariant encoder (nn::deepsets) relies on.

use super::{BOUNDARY_FEATURES, ObsScales, boundary_distances, write_boundary_row};
use crate::geometry::{Cpa, Vec2, bearing_rad, cpa};
use crate::sim::Flight;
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

/// One candidate intruder with its sort key, as the ownship perceives it.
#[derive(Debug, Clone, Copy)]
struct Ranked {
    /// The order (closing before diverging, then time to CPA, then distance) as one
    /// integer: see [`rank_key`].
    key: u128,
    id: u32,
    /// Its CPA, kept for its row.
    cpa: Cpa,
}

/// `(diverging, t_cpa, d)` in their order as one integer, for a sort whose comparisons
/// are an integer's instead of three chained ones: the top bit is `diverging`, then
/// `t_cpa_s` in `f64::total_cmp`'s order (64 bits), then `d_m`'s bits (63: a distance is
/// never negative, and a non-negative f64's bits sort as the number does).
#[inline]
fn rank_key(diverging: bool, t_cpa_s: f64, d_m: f64) -> u128 {
    let t = t_cpa_s.to_bits();
    // total_cmp's order as an unsigned integer: negatives reversed below the positives.
    let t_ord = if t >> 63 == 1 { !t } else { t | 1 << 63 };
    debug_assert!(d_m.to_bits() >> 63 == 0, "a distance is not negative");
    (u128::from(diverging) << 127) | (u128::from(t_ord) << 63) | u128::from(d_m.to_bits())
}

/// The knn pass's buffers, reused across steps: each flight's candidate intruders (the
/// detection-range pairs, as adjacency lists) and the ranking scratch.
#[derive(Debug, Clone, Default)]
pub struct KnnPass {
    start: Vec<u32>,
    fill: Vec<u32>,
    cand: Vec<u32>,
    ranked: Vec<Ranked>,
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
    /// The sector.
    pub vertices: &'a [Vec2],
    /// Normalisation scales.
    pub scales: &'a ObsScales,
}

impl KnnPass {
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
            write_knn_row(
                &mut obs[i * dim..(i + 1) * dim],
                shape,
                scene,
                i,
                &self.cand[s..e],
                &mut self.ranked,
            );
        }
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

/// Writes flight `own`'s observation given the ids of its candidate intruders.
fn write_knn_row(
    row: &mut [f32],
    shape: KnnShape,
    scene: &KnnScene<'_>,
    own: usize,
    cands: &[u32],
    ranked: &mut Vec<Ranked>,
) {
    let sc = scene.scales;
    let f = &scene.flights[own];
    ranked.clear();
    let mut d_closest_m = sc.d_det_m;
    for &j in cands {
        let g = &scene.seen[j as usize];
        let (r, w) = (g.pos - f.pos, g.vel - f.vel);
        let c = cpa(r, w, sc.tcpa_cap_s);
        let d_m = r.norm();
        d_closest_m = d_closest_m.min(d_m);
        ranked.push(Ranked {
            key: rank_key(c.t_s <= 0.0, c.t_s, d_m),
            id: j,
            cpa: c,
        });
    }
    // Ids only break exact ties, which real encounters do not produce.
    ranked.sort_unstable_by(|a, b| a.key.cmp(&b.key).then(a.id.cmp(&b.id)));
    let (intruders, own_row) = row.split_at_mut(shape.k * KNN_ROW_FEATURES);
    intruders.fill(0.0);
    // One sin_cos of the ownship's track for all its rows.
    let ahead = Vec2::from_compass(f.track_rad);
    for (out, c) in intruders
        .chunks_exact_mut(KNN_ROW_FEATURES)
        .zip(ranked.iter())
    {
        write_intruder(out, sc, f, ahead, &scene.seen[c.id as usize], c.cpa);
    }
    write_own(own_row, sc, f, ahead, d_closest_m, scene.vertices);
}

/// Scaled speed in [0, 1] over the configured speed range.
#[inline]
fn speed_unit(sc: &ObsScales, v_mps: f64) -> f32 {
    ((v_mps - sc.v_min_mps) / (sc.v_max_mps - sc.v_min_mps)) as f32
}

/// One intruder row: present flag 1, position (ahead, right) / d_det, velocity relative to
/// the ownship (ahead, right) / v_max, distance / d_det, time to CPA / cap, distance at CPA /
/// d_det, sin and cos of its commanded track relative to the ownship's track, its commanded
/// speed over the speed range. `ahead` is the ownship's unit track vector and `c` the
/// pair's CPA, as ranked.
fn write_intruder(out: &mut [f32], sc: &ObsScales, f: &Flight, ahead: Vec2, g: &Flight, c: Cpa) {
    let (r, w) = (g.pos - f.pos, g.vel - f.vel);
    let (ra, rr) = own_frame(r, ahead);
    let (wa, wr) = own_frame(w, ahead);
    let rel_cmd = g.cmd_track_rad - f.track_rad;
    out[0] = 1.0;
    out[1] = (ra / sc.d_det_m) as f32;
    out[2] = (rr / sc.d_det_m) as f32;
    out[3] = (wa / sc.v_max_mps) as f32;
    out[4] = (wr / sc.v_max_mps) as f32;
    out[5] = (r.norm() / sc.d_det_m) as f32;
    out[6] = (c.t_s / sc.tcpa_cap_s) as f32;
    out[7] = (c.d_m / sc.d_det_m).min(1.0) as f32;
    out[8] = rel_cmd.sin() as f32;
    out[9] = rel_cmd.cos() as f32;
    out[10] = speed_unit(sc, g.cmd_speed_mps);
}

/// The ownship row: distance to target / d_det, closest perceived intruder / d_det (1 when
/// none), flown speed over the speed range, sin and cos of the commanded track's error
/// against the bearing to target, commanded speed over the speed range; then the boundary40
/// row (whose sin and cos are of the flown track's error).
/// `ahead` is the ownship's unit track vector.
fn write_own(
    out: &mut [f32],
    sc: &ObsScales,
    f: &Flight,
    ahead: Vec2,
    d_closest_m: f64,
    vertices: &[Vec2],
) {
    let d_target_m = (f.target - f.pos).norm();
    let bearing = bearing_rad(f.pos, f.target);
    let cmd_err = wrap_pi(f.cmd_track_rad - bearing);
    out[0] = (d_target_m / sc.d_det_m) as f32;
    out[1] = (d_closest_m.min(sc.d_det_m) / sc.d_det_m) as f32;
    out[2] = speed_unit(sc, f.speed_mps);
    out[3] = cmd_err.sin() as f32;
    out[4] = cmd_err.cos() as f32;
    out[5] = speed_unit(sc, f.cmd_speed_mps);
    let (d_exit, d_edge) = boundary_distances(vertices, f.pos, ahead);
    write_boundary_row(
        &mut out[6..],
        sc,
        wrap_pi(f.track_rad - bearing),
        d_exit,
        d_target_m,
        d_edge,
    );
}

#[cfg(test)]
#[path = "knn_tests.rs"]
mod tests;
