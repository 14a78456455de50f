//! Neighbour search: every pair of active flights closer than the detection radius.
//!
//! Density is fixed by the configuration, so a uniform grid with cells of the detection
//! radius keeps the work per flight constant as the flight count grows.

use super::spatial_lanes;
use crate::geometry::Vec2;

/// Two flights `i < j` at distance `d_m` within the search radius.
// repr(C): the AVX2 candidate test writes pairs as (ids, distance) 16-byte lanes.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Pair {
    /// The lower flight id.
    pub i: u32,
    /// The higher flight id.
    pub j: u32,
    /// Their distance, m.
    pub d_m: f64,
}

/// Below this many active flights, all pairs are cheaper than building a grid.
const BRUTE_FORCE_MAX: usize = 24;

/// Up to this many active flights (the thesis scenario's ten and fewer), all pairs go
/// straight into the output in one scalar pass: for so few pairs the lanes' set-up, the
/// candidate buffer and its copy cost more than the pairs themselves.
const SMALL_MAX: usize = 12;

/// Every pair among `ids` (ascending flight ids, at most `SMALL_MAX`) within `r2`
/// (squared radius) at the start of `buf`, in the brute-force order: (ids[k], ids[l]) for
/// k < l. Returns how many.
fn small_pairs(pos: &[Vec2], ids: &[u32], r2: f64, buf: &mut Vec<Pair>) -> usize {
    const MOST: usize = SMALL_MAX * (SMALL_MAX - 1) / 2;
    let n = ids.len();
    assert!(n <= SMALL_MAX);
    let mut p = [Vec2::default(); SMALL_MAX];
    for (q, &i) in p.iter_mut().zip(ids) {
        *q = pos[i as usize];
    }
    if buf.len() < MOST {
        buf.resize(MOST, BLANK);
    }
    let slots = &mut buf[..MOST];
    let mut len = 0;
    for k in 0..n {
        let (i, a) = (ids[k], p[k]);
        for (&j, &b) in ids[k + 1..n].iter().zip(&p[k + 1..n]) {
            // As `push_within` computes it: the other flight's coordinate less this one's.
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            let d2 = dx * dx + dy * dy;
            // Every candidate written, kept by advancing past it: no branch on a test
            // that goes either way.
            slots[len] = Pair { i, j, d_m: d2 };
            len += usize::from(d2 <= r2);
        }
    }
    // So few that the scalar roots beat the lanes' set-up.
    roots(&mut slots[..len], false);
    len
}

/// The squared distances of `pairs` made distances, in place: on AVX2 lanes if `simd`
/// (`vsqrtpd` rounds as `f64::sqrt` does: the same bits either way).
fn roots(pairs: &mut [Pair], simd: bool) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: `simd` only where `spatial_lanes::available` found AVX2.
        unsafe { spatial_lanes::sqrt_in_place(pairs) };
        return;
    }
    let _ = simd;
    for p in pairs {
        p.d_m = p.d_m.sqrt();
    }
}

/// An unused slot of the pair buffer.
const BLANK: Pair = Pair {
    i: 0,
    j: 0,
    d_m: 0.0,
};

/// Reusable buffers for the grid search.
#[derive(Debug, Default, Clone)]
pub struct NeighbourGrid {
    cell_of: Vec<u32>,
    cell_start: Vec<u32>,
    fill: Vec<u32>,
    /// Flight ids in cell order, and their coordinates beside them: the pair loop reads
    /// contiguous memory instead of gathering from the flight array.
    sorted: Vec<u32>,
    sorted_x: Vec<f64>,
    sorted_y: Vec<f64>,
    /// Candidate pairs, written before they are tested (`Found`); the first `pairs_len`
    /// are the last search's pairs, their distances made whole in place (no second
    /// buffer to copy them into; the same speed at realistic-50, one array fewer).
    found: Vec<Pair>,
    pairs_len: usize,
}

/// The pairs found so far: a buffer written past its end and advanced only over pairs
/// within the radius, so that the test is an addition rather than a branch (about half
/// the candidates pass in dense traffic: a branch on it mispredicts every other time).
/// `d_m` holds the squared distance until `finish`. The buffer keeps its length across
/// searches (its high-water mark), so that room is rarely made.
struct Found<'a> {
    buf: &'a mut Vec<Pair>,
    len: usize,
}

impl Found<'_> {
    /// Room for `more` candidates past the pairs found, and the slots past them that
    /// the lanes' last chunk may write (seven, of eight AVX-512 lanes).
    #[inline]
    fn room(&mut self, more: usize) {
        let more = more + 8;
        if self.buf.len() < self.len + more {
            self.buf
                .resize((self.len + more).max(2 * self.buf.len()), BLANK);
        }
    }

    /// The pairs found, their squared distances made distances in place (on AVX2 lanes
    /// if `simd`); how many.
    fn finish(self, simd: bool) -> usize {
        roots(&mut self.buf[..self.len], simd);
        self.len
    }
}

/// Keeps the pair of `i` (at `x`, `y`) and each flight of `ids` (at `xs`, `ys`) within
/// `r2` (squared radius), lower id first; the caller made room for them all.
#[inline]
fn push_within(
    out: &mut Found,
    (i, x, y): (u32, f64, f64),
    ids: &[u32],
    xs: &[f64],
    ys: &[f64],
    r2: f64,
) {
    let (buf, mut len) = (&mut out.buf[..], out.len);
    for ((&j, &xj), &yj) in ids.iter().zip(xs).zip(ys) {
        let (dx, dy) = (xj - x, yj - y);
        // The same squares whichever flight is subtracted: the distance does not
        // depend on the order the pair is met in.
        let d2 = dx * dx + dy * dy;
        buf[len] = Pair {
            i: i.min(j),
            j: i.max(j),
            d_m: d2,
        };
        len += usize::from(d2 <= r2);
    }
    out.len = len;
}

/// `push_within`, on AVX2 lanes when `AVX2` (the same pairs, bits and order).
#[inline(always)]
fn push<const AVX2: bool>(
    out: &mut Found,
    me: (u32, f64, f64),
    ids: &[u32],
    xs: &[f64],
    ys: &[f64],
    r2: f64,
) {
    #[cfg(target_arch = "x86_64")]
    if AVX2 && ids.len() >= spatial_lanes::MIN_LANES {
        // SAFETY: `AVX2` is true only in the search `NeighbourGrid::search` runs where
        // `spatial_lanes::available` found the feature.
        out.len =
            unsafe { spatial_lanes::push_within(&mut out.buf[..], out.len, me, (ids, xs, ys), r2) };
        return;
    }
    push_within(out, me, ids, xs, ys, r2);
}

/// Cells of at most this many flights go through the lanes' block kernels, which load
/// the cell once for all the flights tested against it.
const BLOCK_MAX: usize = 8;

/// Keeps the pairs between the flights at `a..b` of the cell-sorted arrays `sorted`
/// (ids, x, y) and those of cell `n` (its range in `start`) within `r2`.
#[inline(always)]
fn cell_against_cell<const AVX2: bool>(
    out: &mut Found,
    (ids, xs, ys): (&[u32], &[f64], &[f64]),
    start: &[u32],
    (a, b): (usize, usize),
    n: usize,
    r2: f64,
) {
    let (na, nb) = (start[n] as usize, start[n + 1] as usize);
    if na == nb {
        return;
    }
    let (ni, nx, ny) = (&ids[na..nb], &xs[na..nb], &ys[na..nb]);
    #[cfg(target_arch = "x86_64")]
    if AVX2 && nb - na <= BLOCK_MAX {
        let mine = (&ids[a..b], &xs[a..b], &ys[a..b]);
        // SAFETY: `AVX2` is true only in the search `NeighbourGrid::search` runs where
        // `spatial_lanes::available` found the features.
        out.len = unsafe {
            spatial_lanes::cell_against_cell(&mut out.buf[..], out.len, mine, (ni, nx, ny), r2)
        };
        return;
    }
    for ((&i, &x), &y) in ids[a..b].iter().zip(&xs[a..b]).zip(&ys[a..b]) {
        push::<AVX2>(out, (i, x, y), ni, nx, ny, r2);
    }
}

/// Keeps the pairs among the flights at `a..b` of the cell-sorted arrays (one cell),
/// each with those after it, within `r2`.
#[inline(always)]
fn own_cell<const AVX2: bool>(
    out: &mut Found,
    (ids, xs, ys): (&[u32], &[f64], &[f64]),
    (a, b): (usize, usize),
    r2: f64,
) {
    #[cfg(target_arch = "x86_64")]
    if AVX2 && b - a <= BLOCK_MAX {
        let cell = (&ids[a..b], &xs[a..b], &ys[a..b]);
        // SAFETY: as in `cell_against_cell`.
        out.len = unsafe { spatial_lanes::own_cell(&mut out.buf[..], out.len, cell, r2) };
        return;
    }
    for k in a..b {
        let me = (ids[k], xs[k], ys[k]);
        push::<AVX2>(out, me, &ids[k + 1..b], &xs[k + 1..b], &ys[k + 1..b], r2);
    }
}

impl NeighbourGrid {
    /// Finds every pair among `ids` (ascending flight ids) whose distance is at most
    /// `radius_m` (read them with `pairs`): up to `SMALL_MAX` flights in the brute-force
    /// order, more in the order of the cells (row-major), each cell's own pairs first,
    /// then those with its four forward neighbours.
    pub fn pairs_within(&mut self, pos: &[Vec2], ids: &[u32], radius_m: f64) {
        if ids.len() <= SMALL_MAX {
            self.pairs_len = small_pairs(pos, ids, radius_m * radius_m, &mut self.found);
            return;
        }
        self.search_pairs(pos, ids, radius_m, spatial_lanes::available());
    }

    /// The pairs the last `pairs_within` found.
    pub fn pairs(&self) -> &[Pair] {
        &self.found[..self.pairs_len]
    }

    /// `pairs_within` past the small case (brute force up to `BRUTE_FORCE_MAX`, then the
    /// grid), on AVX2 lanes only if `simd` (tests compare the two, and the small case).
    fn search_pairs(&mut self, pos: &[Vec2], ids: &[u32], radius_m: f64, simd: bool) {
        let mut buf = std::mem::take(&mut self.found);
        let mut found = Found {
            buf: &mut buf,
            len: 0,
        };
        #[cfg(target_arch = "x86_64")]
        if simd {
            // SAFETY: `simd` only where `spatial_lanes::available` found AVX2 and POPCNT.
            unsafe { self.search_avx2(pos, ids, radius_m, &mut found) };
        } else {
            self.search::<false>(pos, ids, radius_m, &mut found);
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = simd;
            self.search::<false>(pos, ids, radius_m, &mut found);
        }
        self.pairs_len = found.finish(simd);
        self.found = buf;
    }

    /// `search` with its candidate test on AVX2 lanes.
    ///
    /// # Safety
    /// The CPU has AVX2 and POPCNT.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,popcnt")]
    unsafe fn search_avx2(&mut self, pos: &[Vec2], ids: &[u32], radius_m: f64, out: &mut Found) {
        self.search::<true>(pos, ids, radius_m, out);
    }

    /// `pairs_within` into `out`, squared distances; `AVX2` only inside `search_avx2`.
    #[inline(always)]
    fn search<const AVX2: bool>(
        &mut self,
        pos: &[Vec2],
        ids: &[u32],
        radius_m: f64,
        out: &mut Found,
    ) {
        let r2 = radius_m * radius_m;
        if ids.len() <= BRUTE_FORCE_MAX {
            self.sorted_x.clear();
            self.sorted_x.extend(ids.iter().map(|&i| pos[i as usize].x));
            self.sorted_y.clear();
            self.sorted_y.extend(ids.iter().map(|&i| pos[i as usize].y));
            let (xs, ys) = (&self.sorted_x, &self.sorted_y);
            out.room(ids.len() * ids.len() / 2);
            for (k, &i) in ids.iter().enumerate() {
                let me = (i, xs[k], ys[k]);
                push::<AVX2>(out, me, &ids[k + 1..], &xs[k + 1..], &ys[k + 1..], r2);
            }
            return;
        }
        let n = ids.len();
        let (mut lo_x, mut lo_y, mut hi_x, mut hi_y) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for &i in ids {
            let p = pos[i as usize];
            // `f64::min` and `max` without their NaN handling (the bounds start finite,
            // and a NaN coordinate fails the compare as `min` ignores it), as `minsd`
            // and `maxsd` compute them: the same bounds, in fewer instructions a flight.
            lo_x = if p.x < lo_x { p.x } else { lo_x };
            lo_y = if p.y < lo_y { p.y } else { lo_y };
            hi_x = if p.x > hi_x { p.x } else { hi_x };
            hi_y = if p.y > hi_y { p.y } else { hi_y };
        }
        let gx = (((hi_x - lo_x) / radius_m) as usize + 1).max(1);
        let gy = (((hi_y - lo_y) / radius_m) as usize + 1).max(1);
        let cells = gx * gy;
        // The quotients are at least 0 (or NaN): through i64 they truncate to the same
        // cell as straight to usize (both saturate and clamp to the last cell, NaN goes
        // to 0), with a shorter conversion.
        let cell = |p: Vec2| {
            let cx = ((((p.x - lo_x) / radius_m) as i64) as usize).min(gx - 1);
            let cy = ((((p.y - lo_y) / radius_m) as i64) as usize).min(gy - 1);
            cy * gx + cx
        };
        // Counting sort of the flights by cell (stable: ascending ids within a cell),
        // through slices cut to length once: no reloads of the vectors, few bounds checks.
        self.cell_start.clear();
        self.cell_start.resize(cells + 1, 0);
        self.cell_of.clear();
        self.cell_of.resize(n, 0);
        let counts = &mut self.cell_start[..cells + 1];
        for (c_of, &i) in self.cell_of.iter_mut().zip(ids) {
            let c = cell(pos[i as usize]);
            *c_of = c as u32;
            counts[c + 1] += 1;
        }
        let mut total = 0;
        for s in counts.iter_mut() {
            total += *s;
            *s = total;
        }
        self.sorted.clear();
        self.sorted.resize(n, 0);
        self.sorted_x.clear();
        self.sorted_x.resize(n, 0.0);
        self.sorted_y.clear();
        self.sorted_y.resize(n, 0.0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.cell_start);
        let fill = &mut self.fill[..cells + 1];
        let (sorted, sorted_x, sorted_y) = (
            &mut self.sorted[..n],
            &mut self.sorted_x[..n],
            &mut self.sorted_y[..n],
        );
        for (&c, &i) in self.cell_of.iter().zip(ids) {
            let p = pos[i as usize];
            let slot = fill[c as usize] as usize;
            sorted[slot] = i;
            sorted_x[slot] = p.x;
            sorted_y[slot] = p.y;
            fill[c as usize] += 1;
        }
        // Each pair once: same cell (k < l), then the four forward neighbours in the
        // order (1, 0), (-1, 1), (0, 1), (1, 1). Empty cells are skipped before any
        // neighbour is looked at: with many flights most cells are empty, and their
        // neighbour bookkeeping was most of the search's cost.
        let (ids_s, xs, ys) = (&self.sorted[..], &self.sorted_x[..], &self.sorted_y[..]);
        let start = &self.cell_start[..];
        let sorted = (ids_s, xs, ys);
        for cy in 0..gy {
            for cx in 0..gx {
                let c = cy * gx + cx;
                let (a, b) = (start[c] as usize, start[c + 1] as usize);
                if a == b {
                    continue;
                }
                let right = cx + 1 < gx;
                // Room for every candidate of this cell at once: its own flights and those
                // of the forward neighbours (the row above's three cells are contiguous).
                let east = if right {
                    start[c + 2] - start[c + 1]
                } else {
                    0
                };
                let north = if cy + 1 < gy {
                    let up = c + gx;
                    start[up + 1 + usize::from(right)] - start[up - usize::from(cx > 0)]
                } else {
                    0
                };
                out.room((b - a) * (b - a + (east + north) as usize));
                own_cell::<AVX2>(out, sorted, (a, b), r2);
                if right {
                    cell_against_cell::<AVX2>(out, sorted, start, (a, b), c + 1, r2);
                }
                if cy + 1 < gy {
                    let up = c + gx;
                    if cx > 0 {
                        cell_against_cell::<AVX2>(out, sorted, start, (a, b), up - 1, r2);
                    }
                    cell_against_cell::<AVX2>(out, sorted, start, (a, b), up, r2);
                    if right {
                        cell_against_cell::<AVX2>(out, sorted, start, (a, b), up + 1, r2);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn grid_finds_the_same_pairs_as_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let pos: Vec<Vec2> = (0..300)
            .map(|_| {
                Vec2::new(
                    rng.random_range(0.0..500_000.0),
                    rng.random_range(0.0..400_000.0),
                )
            })
            .collect();
        let ids: Vec<u32> = (0..300).filter(|i| i % 7 != 3).collect();
        let radius = 55_560.0;
        let mut grid = NeighbourGrid::default();
        grid.pairs_within(&pos, &ids, radius);
        let got = grid.pairs();
        let mut want = Vec::new();
        for (k, &i) in ids.iter().enumerate() {
            for &j in &ids[k + 1..] {
                let d = (pos[i as usize] - pos[j as usize]).norm();
                if d <= radius {
                    want.push((i, j));
                }
            }
        }
        let mut got: Vec<(u32, u32)> = got.iter().map(|p| (p.i, p.j)).collect();
        got.sort();
        assert!(!want.is_empty());
        assert_eq!(got, want);
    }

    /// The AVX2 candidate test finds the same pairs, in the same order, with the same
    /// distance bits as the scalar one: grid and brute force, radii that put flights
    /// exactly on the circle, coincident flights, and dense cells (the block kernels
    /// and their fallback past eight flights a cell).
    #[test]
    fn lanes_give_the_scalar_pairs_bit_for_bit() {
        if !spatial_lanes::available() {
            eprintln!("no AVX2 on this CPU: the scalar test is the only one");
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (mut a, mut b) = (NeighbourGrid::default(), NeighbourGrid::default());
        for round in 0..600 {
            let n = rng.random_range(1..120usize);
            let side = rng.random_range(1e4..4e5);
            let mut pos: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(0.0..side), rng.random_range(0.0..side)))
                .collect();
            // On a grid of 10 km some flights sit exactly one radius apart; some coincide.
            if round % 3 == 0 {
                for p in &mut pos {
                    *p = Vec2::new((p.x / 1e4).round() * 1e4, (p.y / 1e4).round() * 1e4);
                }
            }
            let ids: Vec<u32> = (0..n as u32)
                .filter(|_| rng.random_range(0..5) != 0)
                .collect();
            let radius = if round % 3 == 0 {
                1e4
            } else {
                rng.random_range(1e3..6e4)
            };
            // Dense rounds: a few radii across, so that cells hold from one flight to
            // well past the block kernels' eight (their fallback), some coincident.
            if round % 3 == 1 {
                let span = radius * rng.random_range(1.0..4.0);
                for p in &mut pos {
                    *p = Vec2::new(p.x / side * span, p.y / side * span);
                }
                for k in 1..n {
                    if rng.random_range(0..8) == 0 {
                        pos[k] = pos[k - 1];
                    }
                }
            }
            b.search_pairs(&pos, &ids, radius, false);
            // Both block kernels for cells of five to eight: AVX-512's where the CPU has
            // it, and AVX2's two chunks.
            for narrow in [false, true] {
                spatial_lanes::NARROW_ONLY.store(narrow, std::sync::atomic::Ordering::Relaxed);
                a.search_pairs(&pos, &ids, radius, true);
                assert_eq!(
                    key(a.pairs()),
                    key(b.pairs()),
                    "round {round}, narrow {narrow}"
                );
            }
            spatial_lanes::NARROW_ONLY.store(false, std::sync::atomic::Ordering::Relaxed);
        }
    }

    /// Pairs as their ids and distance bits.
    fn key(v: &[Pair]) -> Vec<(u32, u32, u64)> {
        v.iter().map(|p| (p.i, p.j, p.d_m.to_bits())).collect()
    }

    /// Up to `SMALL_MAX` flights, the one scalar pass gives the brute-force search's pairs
    /// in its order with its distance bits, lanes or not; a search between two small
    /// ones leaves no pair of its own behind.
    #[test]
    fn small_case_gives_the_brute_force_pairs_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (mut a, mut b, mut c) = Default::default();
        let (a, b, c): (&mut NeighbourGrid, &mut NeighbourGrid, &mut NeighbourGrid) =
            (&mut a, &mut b, &mut c);
        for round in 0..2000 {
            let n = rng.random_range(0..30usize);
            let pos: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(0.0..1e5), rng.random_range(0.0..1e5)))
                .collect();
            let ids: Vec<u32> = (0..n as u32)
                .filter(|_| rng.random_range(0..4) != 0)
                .take(SMALL_MAX)
                .collect();
            let radius = rng.random_range(1e3..1.2e5);
            a.pairs_within(&pos, &ids, radius);
            b.search_pairs(&pos, &ids, radius, false);
            c.search_pairs(&pos, &ids, radius, spatial_lanes::available());
            assert_eq!(key(a.pairs()), key(b.pairs()), "round {round}");
            assert_eq!(key(a.pairs()), key(c.pairs()), "round {round}");
            // A large search in between, then a small one: only the small one's pairs.
            let all: Vec<u32> = (0..n as u32).collect();
            a.pairs_within(&pos, &all, radius);
            a.pairs_within(&pos, &ids, radius);
            assert_eq!(key(a.pairs()), key(b.pairs()), "round {round}, reused");
        }
    }
}
