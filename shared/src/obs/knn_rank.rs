//! Ranking one flight's candidate intruders for the knn rows: each candidate's CPA and
//! distance, then its place in the order (closing before diverging, then time to CPA,
//! then distance, then id).
//!
//! At realistic-50 a flight has about 14 candidates. A sort of so few mispredicts a
//! branch for most of them, so the ranks are counted instead, on one integer key a
//! candidate ([`count_key`]), eight keys a compare on AVX-512; and the CPAs, a division
//! and two square roots a candidate, are taken eight at a time. Both routes do the same
//! IEEE operations as `geometry::cpa`, so every row keeps its bits.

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
    /// Whether the CPAs and the count run on AVX-512 (the same bits as the scalar code).
    wide: bool,
    /// Whether the count runs on AVX2 (where not on AVX-512).
    avx2: bool,
    /// Whether ranks are counted at all (off: always sorted; tests compare the two).
    count: bool,
    /// The fallback's sorted order.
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
            wide: wide_available(),
            avx2: avx2_available(),
            count: true,
            order: Vec::new(),
        }
    }
}

/// Whether this CPU runs AVX2.
fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this CPU runs the AVX-512 route.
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

impl Ranking {
    /// A ranking that counts ranks (on AVX-512 where `wide` and the CPU has it) or always
    /// sorts: every route gives the same order.
    #[cfg(test)]
    pub fn with_routes(count: bool, wide: bool) -> Self {
        let d = Self::default();
        Self {
            count,
            wide: d.wide && wide,
            avx2: d.avx2 && wide,
            ..d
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
        #[cfg(target_arch = "x86_64")]
        let wide = self.wide && gatherable;
        #[cfg(not(target_arch = "x86_64"))]
        let wide = false;
        if wide {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `wide` is set only where the CPU has AVX-512F; the ids are checked
            // (the spare ones repeat a checked one) and their offsets fit an i32.
            unsafe {
                wide::take(self, n, f, seen, t_cap_s)
            }
        } else {
            for c in 0..n {
                self.take_one(c, f, &seen[ids[c] as usize], t_cap_s);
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

    /// The rank of each candidate in the order (key, id), or None when that cannot be
    /// told from the count keys alone: the number of count keys below its own. The count
    /// keys are all distinct exactly when the ranks sum to n (n - 1) / 2, since a tie
    /// gives the tied keys the same, lowest, rank; then the count keys' order is the
    /// keys' ([`count_key`]). Otherwise (and for any -0) [`Ranking::sorted`] gives the
    /// order.
    pub fn counted(&self, ranks: &mut [u8; RANK_BY_COUNT_MAX]) -> Option<()> {
        let n = self.len();
        if !(self.count && self.countable) || n > RANK_BY_COUNT_MAX {
            return None;
        }
        #[cfg(target_arch = "x86_64")]
        if self.wide {
            // SAFETY: `wide` is set only where the CPU has AVX-512F.
            return unsafe { wide::counted(&self.counts[..n], ranks) };
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU has AVX2.
            return unsafe { counted_avx2(&self.counts[..n], ranks) };
        }
        counted_scalar(&self.counts[..n], ranks)
    }

    /// The candidates' indices in the order (key, id).
    pub fn sorted(&mut self) -> &[u32] {
        self.order.clear();
        self.order.extend(0..self.len() as u32);
        let key = |c: u32| {
            let c = c as usize;
            let t = self.t_s[c];
            (rank_key(t <= 0.0, t, self.d_m[c]), self.ids[c])
        };
        self.order.sort_unstable_by_key(|&c| key(c));
        &self.order
    }
}

/// Room for every rank [`Ranking::counted`] gives.
pub(super) fn ranks() -> [u8; RANK_BY_COUNT_MAX] {
    [0; RANK_BY_COUNT_MAX]
}

/// [`counted_scalar`] compiled for AVX2 (which compares four keys at once).
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn counted_avx2(counts: &[u64], ranks: &mut [u8; RANK_BY_COUNT_MAX]) -> Option<()> {
    counted_scalar(counts, ranks)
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
mod wide {
    use super::{RANK_BY_COUNT_MAX, Ranking};
    use crate::sim::Flight;
    use std::arch::x86_64::*;
    use std::mem::{offset_of, size_of};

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

    /// [`Ranking::take_one`] of the `n` candidates, in chunks of eight (`r`'s vectors are
    /// a whole number of chunks long). The operations are `geometry::cpa`'s in its order, with one exception
    /// handed back to `take_one`: a quotient of exactly 0 (r . w = 0), whose
    /// `max(q, 0.0)` may keep the sign of a -0 on one compiler and not another.
    ///
    /// # Safety
    /// The CPU has AVX-512F, every id in `r.ids` indexes `seen`, and the byte offset of
    /// the end of `seen` fits an i32.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn take(
        r: &mut Ranking,
        n: usize,
        f: &Flight,
        seen: &[Flight],
        t_cap_s: f64,
    ) {
        debug_assert!(r.ids.len().is_multiple_of(8) && r.ids.len() >= n);
        debug_assert!(
            r.t_s
                .len()
                .min(r.d_cpa_m.len())
                .min(r.d_m.len())
                .min(r.counts.len())
                >= r.ids.len()
        );
        let stride = size_of::<Flight>() as i32;
        let (pos, vel) = (
            offset_of!(Flight, pos) as i32,
            offset_of!(Flight, vel) as i32,
        );
        let base = seen.as_ptr() as *const f64;
        let (px, py) = (_mm512_set1_pd(f.pos.x), _mm512_set1_pd(f.pos.y));
        let (vx, vy) = (_mm512_set1_pd(f.vel.x), _mm512_set1_pd(f.vel.y));
        let (zero, cap, formation) = (
            _mm512_setzero_pd(),
            _mm512_set1_pd(t_cap_s),
            _mm512_set1_pd(1e-6),
        );
        // The sign bit, to negate; the count keys' classes 1 and 2.
        let top = _mm512_set1_epi64(i64::MIN);
        let (class1, class2) = (_mm512_set1_epi64(1 << 62), _mm512_set1_epi64(i64::MIN));
        let mut redo = Vec::new();
        for c in (0..n).step_by(8) {
            // SAFETY: c + 8 <= the ids' padded length; each id indexes `seen` (the caller's), so each
            // gather reads inside a Flight; the stores are to chunks inside the vectors
            // (resized to a multiple of eight).
            unsafe {
                let ids = _mm256_loadu_si256(r.ids.as_ptr().add(c) as *const __m256i);
                let off = _mm256_mullo_epi32(ids, _mm256_set1_epi32(stride));
                let at = |o: i32| _mm256_add_epi32(off, _mm256_set1_epi32(o));
                let gx = _mm512_i32gather_pd::<1>(at(pos), base);
                let gy = _mm512_i32gather_pd::<1>(at(pos + 8), base);
                let gvx = _mm512_i32gather_pd::<1>(at(vel), base);
                let gvy = _mm512_i32gather_pd::<1>(at(vel + 8), base);
                let (rx, ry) = (_mm512_sub_pd(gx, px), _mm512_sub_pd(gy, py));
                let (wx, wy) = (_mm512_sub_pd(gvx, vx), _mm512_sub_pd(gvy, vy));
                let w2 = _mm512_add_pd(_mm512_mul_pd(wx, wx), _mm512_mul_pd(wy, wy));
                let rw = _mm512_add_pd(_mm512_mul_pd(rx, wx), _mm512_mul_pd(ry, wy));
                let neg_rw = _mm512_castsi512_pd(_mm512_xor_si512(_mm512_castpd_si512(rw), top));
                let q = _mm512_div_pd(neg_rw, w2);
                let moving = _mm512_cmp_pd_mask::<_CMP_NLT_UQ>(w2, formation);
                let zero_q = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(q, zero);
                // max(q, 0) for q != 0; 0 in formation; then capped.
                let t = _mm512_maskz_max_pd(moving, q, zero);
                let t = _mm512_min_pd(t, cap);
                let (cx, cy) = (
                    _mm512_add_pd(rx, _mm512_mul_pd(wx, t)),
                    _mm512_add_pd(ry, _mm512_mul_pd(wy, t)),
                );
                let d_cpa =
                    _mm512_sqrt_pd(_mm512_add_pd(_mm512_mul_pd(cx, cx), _mm512_mul_pd(cy, cy)));
                let d = _mm512_sqrt_pd(_mm512_add_pd(_mm512_mul_pd(rx, rx), _mm512_mul_pd(ry, ry)));
                // count_key: the class in the top two bits, then t's or d's bits halved.
                let tb = _mm512_castpd_si512(t);
                let diverging = _mm512_cmpeq_epi64_mask(tb, _mm512_setzero_si512());
                let capped = _mm512_cmpeq_epi64_mask(tb, _mm512_castpd_si512(cap));
                let value = _mm512_mask_mov_epi64(tb, diverging | capped, _mm512_castpd_si512(d));
                let value = _mm512_srli_epi64::<1>(value);
                let key = _mm512_mask_or_epi64(value, capped, value, class1);
                let key = _mm512_mask_or_epi64(key, diverging, key, class2);
                _mm512_storeu_pd(r.t_s.as_mut_ptr().add(c), t);
                _mm512_storeu_pd(r.d_cpa_m.as_mut_ptr().add(c), d_cpa);
                _mm512_storeu_pd(r.d_m.as_mut_ptr().add(c), d);
                _mm512_storeu_si512(r.counts.as_mut_ptr().add(c) as *mut _, key);
                let live = if n - c >= 8 {
                    0xff
                } else {
                    (1u8 << (n - c)) - 1
                };
                let mut odd = zero_q & moving & live;
                while odd != 0 {
                    redo.push(c + odd.trailing_zeros() as usize);
                    odd &= odd - 1;
                }
            }
        }
        for c in redo {
            let g = &seen[r.ids[c] as usize];
            r.take_one(c, f, g, t_cap_s);
        }
    }
}

#[cfg(test)]
#[path = "knn_rank_tests.rs"]
mod tests;
