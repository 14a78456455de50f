//! The ranking's kernels on lanes: AVX-512 (eight candidates a chunk) and AVX2 (four).
//! Each does `geometry::cpa`'s IEEE operations in its order, lane by lane, and counts ranks
//! exactly, so every route gives the scalar code's bits (tests compare them).

use super::Ranking;
use crate::sim::Flight;
use std::mem::{offset_of, size_of};

/// The gathers' byte offsets: a flight's stride, and its position's and velocity's first
/// fields (each field's second is 8 bytes on).
const STRIDE: i32 = size_of::<Flight>() as i32;
const POS: i32 = offset_of!(Flight, pos) as i32;
const VEL: i32 = offset_of!(Flight, vel) as i32;

/// Takes the candidates `cs` a kernel handed back (a quotient of exactly 0) by
/// `Ranking::take_one`.
fn redo(r: &mut Ranking, cs: &[usize], f: &Flight, seen: &[Flight], t_cap_s: f64) {
    for &c in cs {
        let g = &seen[r.ids[c] as usize];
        r.take_one(c, f, g, t_cap_s);
    }
}

/// AVX-512F: eight lanes, with masks.
pub(super) mod avx512 {
    use super::super::{RANK_BY_COUNT_MAX, Ranking};
    use super::{POS, STRIDE, VEL};
    use crate::sim::Flight;
    use std::arch::x86_64::*;

    /// [`super::super::counted_scalar`] on eight keys a compare: the keys padded with u64::MAX,
    /// which is below no key.
    ///
    /// # Safety
    /// The CPU has AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(in super::super) unsafe fn counted(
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
    pub(in super::super) unsafe fn take(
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
                let off = _mm256_mullo_epi32(ids, _mm256_set1_epi32(STRIDE));
                let at = |o: i32| _mm256_add_epi32(off, _mm256_set1_epi32(o));
                let gx = _mm512_i32gather_pd::<1>(at(POS), base);
                let gy = _mm512_i32gather_pd::<1>(at(POS + 8), base);
                let gvx = _mm512_i32gather_pd::<1>(at(VEL), base);
                let gvy = _mm512_i32gather_pd::<1>(at(VEL + 8), base);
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
        super::redo(r, &redo, f, seen, t_cap_s);
    }
}

/// AVX2: four lanes, with blends.
pub(super) mod avx2 {
    use super::super::{RANK_BY_COUNT_MAX, Ranking, counted_scalar};
    use super::{POS, STRIDE, VEL};
    use crate::sim::Flight;
    use std::arch::x86_64::*;

    /// [`counted_scalar`] compiled for AVX2, which compares four keys at once.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub(in super::super) unsafe fn counted(
        counts: &[u64],
        ranks: &mut [u8; RANK_BY_COUNT_MAX],
    ) -> Option<()> {
        counted_scalar(counts, ranks)
    }

    /// [`super::avx512::take`] on four lanes: the same operations, the masks as blends.
    ///
    /// # Safety
    /// The CPU has AVX2, every id in `r.ids` indexes `seen`, and the byte offset of the
    /// end of `seen` fits an i32.
    #[target_feature(enable = "avx2")]
    pub(in super::super) unsafe fn take(
        r: &mut Ranking,
        n: usize,
        f: &Flight,
        seen: &[Flight],
        t_cap_s: f64,
    ) {
        debug_assert!(r.ids.len().is_multiple_of(8) && r.ids.len() >= n);
        let base = seen.as_ptr() as *const f64;
        let (px, py) = (_mm256_set1_pd(f.pos.x), _mm256_set1_pd(f.pos.y));
        let (vx, vy) = (_mm256_set1_pd(f.vel.x), _mm256_set1_pd(f.vel.y));
        let (zero, cap, formation) = (
            _mm256_setzero_pd(),
            _mm256_set1_pd(t_cap_s),
            _mm256_set1_pd(1e-6),
        );
        let top = _mm256_set1_epi64x(i64::MIN);
        let (class1, class2) = (_mm256_set1_epi64x(1 << 62), _mm256_set1_epi64x(i64::MIN));
        let mut redo = Vec::new();
        for c in (0..n).step_by(4) {
            // SAFETY: c + 4 <= the ids' padded length (a multiple of eight); each id
            // indexes `seen` (the caller's), so each gather reads inside a Flight; the
            // stores are to chunks inside the vectors.
            unsafe {
                let ids = _mm_loadu_si128(r.ids.as_ptr().add(c) as *const __m128i);
                let off = _mm_mullo_epi32(ids, _mm_set1_epi32(STRIDE));
                let at = |o: i32| _mm_add_epi32(off, _mm_set1_epi32(o));
                let gx = _mm256_i32gather_pd::<1>(base, at(POS));
                let gy = _mm256_i32gather_pd::<1>(base, at(POS + 8));
                let gvx = _mm256_i32gather_pd::<1>(base, at(VEL));
                let gvy = _mm256_i32gather_pd::<1>(base, at(VEL + 8));
                let (rx, ry) = (_mm256_sub_pd(gx, px), _mm256_sub_pd(gy, py));
                let (wx, wy) = (_mm256_sub_pd(gvx, vx), _mm256_sub_pd(gvy, vy));
                let w2 = _mm256_add_pd(_mm256_mul_pd(wx, wx), _mm256_mul_pd(wy, wy));
                let rw = _mm256_add_pd(_mm256_mul_pd(rx, wx), _mm256_mul_pd(ry, wy));
                let neg_rw = _mm256_castsi256_pd(_mm256_xor_si256(_mm256_castpd_si256(rw), top));
                let q = _mm256_div_pd(neg_rw, w2);
                let moving = _mm256_cmp_pd::<_CMP_NLT_UQ>(w2, formation);
                let zero_q = _mm256_cmp_pd::<_CMP_EQ_OQ>(q, zero);
                // max(q, 0) for q != 0; 0 in formation; then capped.
                let t = _mm256_and_pd(_mm256_max_pd(q, zero), moving);
                let t = _mm256_min_pd(t, cap);
                let (cx, cy) = (
                    _mm256_add_pd(rx, _mm256_mul_pd(wx, t)),
                    _mm256_add_pd(ry, _mm256_mul_pd(wy, t)),
                );
                let d_cpa =
                    _mm256_sqrt_pd(_mm256_add_pd(_mm256_mul_pd(cx, cx), _mm256_mul_pd(cy, cy)));
                let d = _mm256_sqrt_pd(_mm256_add_pd(_mm256_mul_pd(rx, rx), _mm256_mul_pd(ry, ry)));
                // count_key: the class in the top two bits, then t's or d's bits halved.
                let tb = _mm256_castpd_si256(t);
                let diverging = _mm256_cmpeq_epi64(tb, _mm256_setzero_si256());
                let capped = _mm256_cmpeq_epi64(tb, _mm256_castpd_si256(cap));
                let by_d = _mm256_or_si256(diverging, capped);
                let value = _mm256_blendv_epi8(tb, _mm256_castpd_si256(d), by_d);
                let value = _mm256_srli_epi64::<1>(value);
                let key = _mm256_or_si256(value, _mm256_and_si256(capped, class1));
                let key = _mm256_or_si256(key, _mm256_and_si256(diverging, class2));
                _mm256_storeu_pd(r.t_s.as_mut_ptr().add(c), t);
                _mm256_storeu_pd(r.d_cpa_m.as_mut_ptr().add(c), d_cpa);
                _mm256_storeu_pd(r.d_m.as_mut_ptr().add(c), d);
                _mm256_storeu_si256(r.counts.as_mut_ptr().add(c) as *mut __m256i, key);
                let live = if n - c >= 4 { 0xf } else { (1 << (n - c)) - 1 };
                let mut odd = _mm256_movemask_pd(_mm256_and_pd(zero_q, moving)) & live;
                while odd != 0 {
                    redo.push(c + odd.trailing_zeros() as usize);
                    odd &= odd - 1;
                }
            }
        }
        super::redo(r, &redo, f, seen, t_cap_s);
    }
}
