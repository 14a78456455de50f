//! Ranking one flight's candidate intruders for the knn rows: each candidate's CPA and
//! distance, then its place in the order (closing before diverging, then time to CPA,
//! then distance, then id).
//!
//! At realistic-50 a flight has about 14 candidates. A sort of so few mispredicts a
//! branch for most of them, so the ranks are counted instead, on one integer key a
//! candidate ([`count_key`]), eight keys a compare on AVX-512 (four on AVX2); and the
//! CPAs, a division and two square roots a candidate, are taken eight (four) at a time
//! (`knn_rank_lanes.rs`). Every route does the same IEEE operations as `geometry::cpa`, so
//! every row keeps its bits.

use crate::geometry::{Cpa, cpa};
use crate::sim::Flight;

/// Candidates up to which the ranks are counted (n^2 comparisons of one integer each)
/// rather than sorted.
const RANK_BY_COUNT_MAX: usize = 32;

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

/// A key of one integer that never orders two candidates against [`rank_key`]'s order, so
/// that where all count keys differ their order is rank_key's: two bits of class, then 62
/// bits of the value that orders a class (a non-negative f64's bits without the last,
/// which sort as the number does), class 0 the closing candidates before the cap, by time
/// to CPA; 1 those at the cap, by distance; 2 the diverging ones (time +0), by distance.
/// Candidates at the same time (or at distances a last bit apart) tie, and rank_key or the
/// ids must decide. A time of -0 has no count key (false), since rank_key puts it apart.
#[inline]
fn count_key(t_cpa_s: f64, d_m: f64, t_cap_s: f64) -> (u64, bool) {
    let t = t_cpa_s.to_bits();
    // Branch-free (half the candidates diverge and many in a flow sit at the cap, so a
    // branch mispredicts).
    let (capped, diverging) = (u64::from(t == t_cap_s.to_bits()), u64::from(t == 0));
    let by_d = capped | diverging;
    let value = (t * (1 - by_d) + d_m.to_bits() * by_d) >> 1;
    let class = capped + 2 * diverging;
    ((class << 62) | value, t >> 63 == 0)
}

/// One candidate intruder as the ownship perceives it: its id, its CPA and its distance.
#[derive(Debug, Clone, Copy)]
pub(super) struct Candidate {
    pub id: u32,
    pub cpa: Cpa,
    pub d_m: f64,
}

/// One flight's candidates, field by field so that lanes store them and the rank count
/// reads the keys contiguously. Past the candidates taken, each field holds the spare
/// lanes of the last chunk of eight.
#[derive(Debug, Clone)]
pub(super) struct Ranking {
    ids: Vec<u32>,
    t_s: Vec<f64>,
    d_cpa_m: Vec<f64>,
    d_m: Vec<f64>,
    /// Each candidate's [`count_key`] (meaningful while `countable`).
    counts: Vec<u64>,
    /// Candidates taken: the fields above hold at least this many (rounded up to eight).
    n: usize,
    /// Whether every candidate has a [`count_key`].
    countable: bool,
    /// The lanes the CPAs and the count run on (every route gives the same bits).
    lanes: Lanes,
    /// Whether ranks are counted at all (off: always sorted; tests compare the two).
    count: bool,
    /// The candidates in the order, once [`Ranking::place`]d (the fallback sorts into it).
    order: Vec<u32>,
}

impl Default for Ranking {
    fn default() -> Self {
        Self {
            ids: Vec::new(),
            t_s: Vec::new(),
            d_cpa_m: Vec::new(),
            d_m: Vec::new(),
            counts: Vec::new(),
            n: 0,
            countable: true,
            lanes: Lanes::best(),
            count: true,
            order: Vec::new(),
        }
    }
}

/// The lanes a ranking's kernels run on: those of the simulator's passes (AVX-512 needs
/// F, DQ and VL there; these kernels use F alone, so they run wherever those do).
pub(super) use crate::sim::env::Simd as Lanes;

impl Ranking {
    /// A ranking on `lanes` (one the CPU runs) that counts ranks or always sorts: every
    /// route gives the same order.
    #[cfg(test)]
    pub fn with_routes(count: bool, lanes: Lanes) -> Self {
        assert!(Lanes::all().contains(&lanes), "{lanes:?} on this CPU");
        Self {
            count,
            lanes,
            ..Self::default()
        }
    }

    /// Takes flight `f`'s candidates `ids` (indices into `seen`, each checked), with their
    /// CPAs capped at `t_cap_s` and distances; returns the least distance (or `d_max_m`).
    pub fn take(
        &mut self,
        f: &Flight,
        seen: &[Flight],
        ids: &[u32],
        t_cap_s: f64,
        d_max_m: f64,
    ) -> f64 {
        let n = ids.len();
        assert!(
            ids.iter().all(|&j| (j as usize) < seen.len()),
            "a candidate names a flight"
        );
        // Whole chunks of lanes: the spare lanes past n repeat the first candidate, are
        // written, then cut off.
        let padded = n.next_multiple_of(8);
        self.ids.clear();
        self.ids.extend_from_slice(ids);
        self.ids.resize(padded, ids.first().copied().unwrap_or(0));
        // Every value below `padded` is written before it is read, so the fields only grow.
        for v in [&mut self.t_s, &mut self.d_cpa_m, &mut self.d_m] {
            if v.len() < padded {
                v.resize(padded, 0.0);
            }
        }
        if self.counts.len() < padded {
            self.counts.resize(padded, 0);
        }
        self.n = n;
        self.countable = true;
        // Byte offsets of the flights' fields must fit the gathers' i32 lanes.
        let gatherable = seen.len() < (i32::MAX as usize) / (2 * size_of::<Flight>());
        // SAFETY (both): `lanes` is one the CPU runs (`best`, or checked in tests); the
        // ids are checked (the spare ones repeat a checked one) and their offsets fit an i32.
        match self.lanes {
            #[cfg(target_arch = "x86_64")]
            Lanes::Avx512 if gatherable => unsafe {
                lanes::avx512::take(self, n, f, seen, t_cap_s)
            },
            #[cfg(target_arch = "x86_64")]
            Lanes::Avx2 if gatherable => unsafe { lanes::avx2::take(self, n, f, seen, t_cap_s) },
            _ => {
                for c in 0..n {
                    self.take_one(c, f, &seen[ids[c] as usize], t_cap_s);
                }
            }
        }
        self.d_m[..n].iter().fold(d_max_m, |d, &x| d.min(x))
    }

    /// Candidate `c`'s CPA, distance and count key, by `geometry::cpa`.
    #[inline]
    fn take_one(&mut self, c: usize, f: &Flight, g: &Flight, t_cap_s: f64) {
        let (r, w) = (g.pos - f.pos, g.vel - f.vel);
        let p = cpa(r, w, t_cap_s);
        let d_m = r.norm();
        (self.t_s[c], self.d_cpa_m[c], self.d_m[c]) = (p.t_s, p.d_m, d_m);
        let (key, countable) = count_key(p.t_s, d_m, t_cap_s);
        self.counts[c] = key;
        self.countable &= countable;
    }

    /// Candidates taken.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Candidate `c`.
    #[inline]
    pub fn candidate(&self, c: usize) -> Candidate {
        Candidate {
            id: self.ids[c],
            cpa: Cpa {
                t_s: self.t_s[c],
                d_m: self.d_cpa_m[c],
            },
            d_m: self.d_m[c],
        }
    }

    /// Puts the candidates in the order (key, id): by their counted ranks where
    /// [`Ranking::counted`] can tell them (the ranks are then a permutation), else by
    /// [`Ranking::sorted`].
    pub fn place(&mut self) {
        let n = self.len();
        let mut ranks = ranks();
        if self.counted(&mut ranks).is_some() {
            self.order.clear();
            self.order.resize(n, 0);
            for (c, &r) in ranks[..n].iter().enumerate() {
                self.order[usize::from(r)] = c as u32;
            }
        } else {
            // Ids only break exact ties, which real encounters do not produce.
            self.sorted();
        }
    }

    /// The candidate placed `r`th, as [`Ranking::place`] found it: the rows are written
    /// in their order, so that none is looked at only to be skipped (the k-th and later
    /// were a branch a candidate that mispredicted often).
    #[inline]
    pub fn at_row(&self, r: usize) -> Candidate {
        self.candidate(self.order[r] as usize)
    }

    /// The rank of each candidate in the order (key, id), or None when that cannot be
    /// told from the count keys alone: the number of count keys below its own. The count
    /// keys are all distinct exactly when the ranks sum to n (n - 1) / 2, since a tie
    /// gives the tied keys the same, lowest, rank; then the count keys' order is the
    /// keys' ([`count_key`]). Otherwise (and for any -0) [`Ranking::sorted`] gives the
    /// order.
    fn counted(&self, ranks: &mut [u8; RANK_BY_COUNT_MAX]) -> Option<()> {
        let n = self.len();
        if !(self.count && self.countable) || n > RANK_BY_COUNT_MAX {
            return None;
        }
        let counts = &self.counts[..n];
        // SAFETY (both): `lanes` is one the CPU runs.
        match self.lanes {
            #[cfg(target_arch = "x86_64")]
            Lanes::Avx512 => unsafe { lanes::avx512::counted(counts, ranks) },
            #[cfg(target_arch = "x86_64")]
            Lanes::Avx2 => unsafe { lanes::avx2::counted(counts, ranks) },
            _ => counted_scalar(counts, ranks),
        }
    }

    /// Puts the candidates' indices in `order`, in the order (key, id).
    fn sorted(&mut self) {
        self.order.clear();
        self.order.extend(0..self.len() as u32);
        let key = |c: u32| {
            let c = c as usize;
            let t = self.t_s[c];
            (rank_key(t <= 0.0, t, self.d_m[c]), self.ids[c])
        };
        self.order.sort_unstable_by_key(|&c| key(c));
    }
}

/// Room for every rank [`Ranking::counted`] gives.
fn ranks() -> [u8; RANK_BY_COUNT_MAX] {
    [0; RANK_BY_COUNT_MAX]
}

/// The ranks of `counts` (at most [`RANK_BY_COUNT_MAX`]) as [`Ranking::counted`] gives them.
#[inline(always)]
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
#[path = "knn_rank_lanes.rs"]
mod lanes;

#[cfg(test)]
#[path = "knn_rank_tests.rs"]
mod tests;
