//! The "knn8" and "knn16" observations (docs/model.md#knn-layouts): the k intruders within
//! detection range that come closest soonest, one row each, then an ownship row.
//!
//! Unlike thesis35 every feature is in the ownship's frame (ahead along its track, to its
//! right), so rotating or translating the whole scene leaves the observation unchanged, and
//! rows are ordered by the encounter, not by flight id, so renumbering flights does not
//! change it either. Both are what a permutation-invariant encoder (nn::deepsets) relies on.

use super::sincos::sin_cos_f32_all;
use super::{BOUNDARY_FEATURES, BoundaryEdges, ObsScales, write_boundary_distances};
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

/// One candidate intruder as the ownship perceives it: its id, its CPA and its distance,
/// kept for its row.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    id: u32,
    cpa: Cpa,
    d_m: f64,
}

/// Candidates up to which the rows are placed by counting each one's rank (branch-free,
/// n^2 comparisons of one integer each) rather than by sorting: at realistic-50 a flight
/// has about 14, and a sort of so few mispredicts a branch for most of them.
const RANK_BY_COUNT_MAX: usize = 32;

/// `(diverging, t_cpa, d)` in their order as one integer, for a sort whose comparisons
/// are an integer's instead of three chained ones: the top bit is `diverging`, then
/// `t_cpa_s` in `f64::total_cmp`'s order (64 bits), then `d_m`'s bits (63: a distance is
/// never negative, and a non-negative f64's bits sort as the number does).
#[inline]
fn rank_key(diverging: bool, t_cpa_s: f64, d_m: f64) -> u128 {
    let t = t_cpa_s.to_bits();
    // total_cmp's order as an unsigned integer: negatives reversed below the positives
    // (!t for a negative t, t with its top bit set otherwise: an xor with a mask, since a
    // branch on the sign, half the candidates diverging, mispredicts).
    let t_ord = t ^ ((t as i64 >> 63) as u64 | 1 << 63);
    debug_assert!(d_m.to_bits() >> 63 == 0, "a distance is not negative");
    (u128::from(diverging) << 127) | (u128::from(t_ord) << 63) | u128::from(d_m.to_bits())
}

/// A key of one integer with [`rank_key`]'s order wherever two candidates' count keys
/// differ: a closing candidate's positive time to CPA (whose bits sort as the number, below
/// 2^63), or for a diverging one (time +0) 2^63 and its distance's bits (ordered as
/// distances; every diverging key has the same time). Two closing candidates at the same
/// time (as at the cap) or two diverging ones at the same distance tie, and rank_key's
/// distance or the ids must decide. A time of -0 has none (false), since rank_key puts it
/// apart.
#[inline]
fn count_key(t_cpa_s: f64, d_m: f64) -> (u64, bool) {
    let t = t_cpa_s.to_bits();
    // Branch-free, as in rank_key: t, or for t = +0 the diverging key.
    let key = t | (u64::from(t == 0) * (1 << 63 | d_m.to_bits()));
    (key, t >> 63 == 0)
}

/// The ranks of `counts` (at most [`RANK_BY_COUNT_MAX`]) as [`Ranking::counted`] gives them.
fn counted_scalar(counts: &[u64], ranks: &mut [u8; RANK_BY_COUNT_MAX]) -> Option<()> {
    let n = counts.len();
    let mut sum = 0usize;
    for (r, &ki) in ranks.iter_mut().zip(counts) {
        let below: usize = counts.iter().map(|&kj| usize::from(kj < ki)).sum();
        *r = below as u8;
        sum += below;
    }
    (sum == n * n.saturating_sub(1) / 2).then_some(())
}

#[cfg(target_arch = "x86_64")]
mod wide {
    use super::RANK_BY_COUNT_MAX;
    use std::arch::x86_64::*;

    /// [`super::counted_scalar`] on eight keys a compare: the keys padded with u64::MAX,
    /// which is below no key.
    ///
    /// # Safety
    /// The CPU has AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn counted(
        counts: &[u64],
        ranks: &mut [u8; RANK_BY_COUNT_MAX],
    ) -> Option<()> {
        let n = counts.len();
        debug_assert!(n <= RANK_BY_COUNT_MAX);
        let mut padded = [u64::MAX; RANK_BY_COUNT_MAX];
        padded[..n].copy_from_slice(counts);
        let chunks = n.div_ceil(8);
        // SAFETY: each chunk's eight keys lie inside `padded`.
        let lanes: [__m512i; RANK_BY_COUNT_MAX / 8] = std::array::from_fn(|c| unsafe {
            _mm512_loadu_si512(padded.as_ptr().add(c * 8) as *const _)
        });
        let mut sum = 0usize;
        for (r, &ki) in ranks.iter_mut().zip(counts) {
            let k = _mm512_set1_epi64(ki as i64);
            let below: u32 = lanes[..chunks]
                .iter()
                .map(|&l| u32::from(_mm512_cmplt_epu64_mask(l, k)).count_ones())
                .sum();
            *r = below as u8;
            sum += below as usize;
        }
        (sum == n * n.saturating_sub(1) / 2).then_some(())
    }
}

/// The knn pass's buffers, reused across steps: each flight's candidate intruders (the
/// detection-range pairs, as adjacency lists) and the ranking scratch.
#[derive(Debug, Clone)]
pub struct KnnPass {
    start: Vec<u32>,
    fill: Vec<u32>,
    cand: Vec<u32>,
    ranking: Ranking,
    edges: BoundaryEdges,
}

impl Default for KnnPass {
    fn default() -> Self {
        Self {
            start: Vec::new(),
            fill: Vec::new(),
            cand: Vec::new(),
            ranking: Ranking {
                wide: wide_available(),
                count: true,
                ..Ranking::default()
            },
            edges: BoundaryEdges::default(),
        }
    }
}

/// Whether this CPU counts ranks on AVX-512's eight u64 lanes.
fn wide_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One flight's candidates and their sort keys ([`rank_key`], [`count_key`]), side by side
/// so that the rank count reads the keys contiguously.
#[derive(Debug, Clone, Default)]
struct Ranking {
    keys: Vec<u128>,
    /// Each candidate's [`count_key`] (meaningful while `countable`).
    counts: Vec<u64>,
    /// Whether every candidate so far had a [`count_key`].
    countable: bool,
    /// Whether ranks are counted on AVX-512 (the same integers as the scalar count).
    wide: bool,
    /// Whether ranks are counted at all (off: always sorted; tests compare the two).
    count: bool,
    cands: Vec<Candidate>,
    /// Each row's candidate (the fallback's sorted order).
    order: Vec<u32>,
    /// The angles whose sin and cos the observation holds (each row's, then the
    /// ownship's two), and those sines and cosines: taken together, on lanes.
    angles: Vec<f64>,
    trig: Vec<(f32, f32)>,
}

impl Ranking {
    /// Clears the candidates for the next flight.
    fn clear(&mut self) {
        self.keys.clear();
        self.counts.clear();
        self.cands.clear();
        self.countable = true;
    }

    /// Adds a candidate and its keys.
    #[inline]
    fn push(&mut self, cand: Candidate) {
        let t_s = cand.cpa.t_s;
        self.keys.push(rank_key(t_s <= 0.0, t_s, cand.d_m));
        let (key, countable) = count_key(t_s, cand.d_m);
        self.counts.push(key);
        self.countable &= countable;
        self.cands.push(cand);
    }

    /// The rank of each candidate in the order (key, id), or None when that cannot be
    /// told from the count keys alone: the number of count keys below its own. The count
    /// keys are all distinct exactly when the ranks sum to n (n - 1) / 2, since a tie
    /// gives the tied keys the same, lowest, rank; then the count keys' order is the
    /// keys' ([`count_key`]). Otherwise (and for any -0) [`Ranking::sort`] gives the order.
    fn counted(&self, ranks: &mut [u8; RANK_BY_COUNT_MAX]) -> Option<()> {
        let n = self.keys.len();
        if !(self.count && self.countable) || n > RANK_BY_COUNT_MAX {
            return None;
        }
        #[cfg(target_arch = "x86_64")]
        if self.wide {
            // SAFETY: `wide` is set only where the CPU has AVX-512F.
            return unsafe { wide::counted(&self.counts, ranks) };
        }
        counted_scalar(&self.counts, ranks)
    }

    /// Puts the candidates' indices in `order`, in the order (key, id).
    fn sort(&mut self) {
        self.order.clear();
        self.order.extend(0..self.keys.len() as u32);
        let (keys, cands) = (&self.keys, &self.cands);
        self.order.sort_unstable_by(|&a, &b| {
            let (a, b) = (a as usize, b as usize);
            keys[a].cmp(&keys[b]).then(cands[a].id.cmp(&cands[b].id))
        });
    }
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
    /// A pass that counts ranks (on AVX-512 where `wide` and the CPU has it) or always
    /// sorts: every route gives the same rows.
    #[cfg(test)]
    fn with_routes(count: bool, wide: bool) -> Self {
        let mut p = Self::default();
        p.ranking.count = count;
        p.ranking.wide &= wide;
        p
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
        self.edges.set(scene.vertices);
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
                &mut self.ranking,
                &self.edges,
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
    ranking: &mut Ranking,
    edges: &BoundaryEdges,
) {
    let sc = scene.scales;
    let f = &scene.flights[own];
    ranking.clear();
    let mut d_closest_m = sc.d_det_m;
    for &j in cands {
        let g = &scene.seen[j as usize];
        let (r, w) = (g.pos - f.pos, g.vel - f.vel);
        let c = cpa(r, w, sc.tcpa_cap_s);
        let d_m = r.norm();
        d_closest_m = d_closest_m.min(d_m);
        ranking.push(Candidate { id: j, cpa: c, d_m });
    }
    let (intruders, own_row) = row.split_at_mut(shape.k * KNN_ROW_FEATURES);
    intruders.fill(0.0);
    // One sin_cos of the ownship's track for all its rows.
    let ahead = Vec2::from_compass(f.track_rad);
    let rows_n = cands.len().min(shape.k);
    ranking.angles.clear();
    ranking.angles.resize(rows_n, 0.0);
    let mut ranks = [0u8; RANK_BY_COUNT_MAX];
    if ranking.counted(&mut ranks).is_some() {
        // Each candidate straight into its row; those ranked k and below have none.
        for (c, &r) in ranking.cands.iter().zip(&ranks) {
            let r = usize::from(r);
            if r < shape.k {
                let out = &mut intruders[r * KNN_ROW_FEATURES..(r + 1) * KNN_ROW_FEATURES];
                let g = &scene.seen[c.id as usize];
                ranking.angles[r] = write_intruder(out, sc, f, ahead, g, *c);
            }
        }
    } else {
        // Ids only break exact ties, which real encounters do not produce.
        ranking.sort();
        let rows = intruders.chunks_exact_mut(KNN_ROW_FEATURES);
        for (r, (out, &c)) in rows.zip(&ranking.order).enumerate() {
            let c = ranking.cands[c as usize];
            let g = &scene.seen[c.id as usize];
            ranking.angles[r] = write_intruder(out, sc, f, ahead, g, c);
        }
    }
    let (cmd_err, track_err) = write_own(own_row, sc, f, ahead, d_closest_m, edges);
    ranking.angles.extend([cmd_err, track_err]);
    ranking.trig.resize(ranking.angles.len(), (0.0, 0.0));
    sin_cos_f32_all(&ranking.angles, &mut ranking.trig);
    let (rows_trig, own_trig) = ranking.trig.split_last_chunk::<2>().expect("own angles");
    for (out, &(s, c)) in intruders.chunks_exact_mut(KNN_ROW_FEATURES).zip(rows_trig) {
        (out[8], out[9]) = (s, c);
    }
    (own_row[3], own_row[4]) = own_trig[0];
    (own_row[6], own_row[7]) = own_trig[1];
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
/// `ahead` is the ownship's unit track vector. The two sines and cosines are the
/// caller's, of the commanded and the flown track's errors returned.
fn write_own(
    out: &mut [f32],
    sc: &ObsScales,
    f: &Flight,
    ahead: Vec2,
    d_closest_m: f64,
    edges: &BoundaryEdges,
) -> (f64, f64) {
    let d_target_m = (f.target - f.pos).norm();
    let bearing = bearing_rad(f.pos, f.target);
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
