//! The neighbour search's candidate test on AVX2 lanes: four candidates' squared
//! distances at a time (the same subtractions, squares and sum as the scalar loop, so the
//! same bits), their pairs written in candidate order and kept by the same advance.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::spatial::Pair;

/// Per mask of kept lanes, the 32-bit lane indices that move the kept 64-bit lanes to the
/// front in order (the rest repeat lane 0, and are written past the pairs kept).
#[cfg(target_arch = "x86_64")]
static KEEP: [[u32; 8]; 16] = {
    let mut t = [[0u32; 8]; 16];
    let mut m = 0;
    while m < 16 {
        let (mut k, mut l) = (0, 0);
        while l < 4 {
            if m & (1 << l) != 0 {
                t[m][2 * k] = 2 * l as u32;
                t[m][2 * k + 1] = 2 * l as u32 + 1;
                k += 1;
            }
            l += 1;
        }
        while k < 4 {
            t[m][2 * k + 1] = 1;
            k += 1;
        }
        m += 1;
    }
    t
};

/// Below this many candidates the scalar test is cheaper than the lanes' setup.
pub(super) const MIN_LANES: usize = 3;

/// `spatial::push_within` on four lanes: writes the pair of `i` (at `x`, `y`) and each
/// flight of `ids` (at `xs`, `ys`) at `buf[len..]`, advancing `len` past those within
/// `r2` only; returns the new length. Lanes past the end of `ids` are written as well
/// (masked from the advance), so `buf` needs room for `ids.len()` rounded up to four.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn push_within(
    buf: &mut [Pair],
    mut len: usize,
    (i, x, y): (u32, f64, f64),
    (ids, xs, ys): (&[u32], &[f64], &[f64]),
    r2: f64,
) -> usize {
    let n = ids.len();
    assert!(xs.len() == n && ys.len() == n && len + n.next_multiple_of(4) <= buf.len());
    let (vx, vy, vr2) = (_mm256_set1_pd(x), _mm256_set1_pd(y), _mm256_set1_pd(r2));
    let vi = _mm_set1_epi32(i as i32);
    let lanes = _mm_setr_epi32(0, 1, 2, 3);
    let out = buf.as_mut_ptr() as *mut f64;
    for c in (0..n).step_by(4) {
        // Masked loads whatever the count left: no branch on the list's length, which
        // is a handful and varies from cell to cell.
        let m32 = _mm_cmpgt_epi32(_mm_set1_epi32((n - c) as i32), lanes);
        let m64 = _mm256_cvtepi32_epi64(m32);
        // SAFETY: the masks cover only lanes below n - c, inside the three slices; the
        // two 32-byte stores land at buf[len..len + 4], inside `buf` because len has
        // advanced at most c from its start and the assert holds (repr(C) Pair: i, j as
        // the first eight bytes, d_m the next); `bits` is below 16.
        unsafe {
            let jid = _mm_maskload_epi32(ids.as_ptr().add(c) as *const i32, m32);
            let jx = _mm256_maskload_pd(xs.as_ptr().add(c), m64);
            let jy = _mm256_maskload_pd(ys.as_ptr().add(c), m64);
            let (dx, dy) = (_mm256_sub_pd(jx, vx), _mm256_sub_pd(jy, vy));
            let d2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
            let within = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LE_OQ>(d2, vr2),
                _mm256_castsi256_pd(m64),
            );
            let bits = _mm256_movemask_pd(within) as usize;
            let (lo, hi) = (_mm_min_epu32(vi, jid), _mm_max_epu32(vi, jid));
            let ids01 = _mm_unpacklo_epi32(lo, hi);
            let ids23 = _mm_unpackhi_epi32(lo, hi);
            let ids = _mm256_set_m128i(ids23, ids01);
            // The kept candidates moved to the front, in order, then written as pairs
            // (ids, d2) all four at once; the length advances past the kept ones only.
            let perm = _mm256_loadu_si256(KEEP[bits].as_ptr() as *const __m256i);
            let ids = _mm256_castsi256_pd(_mm256_permutevar8x32_epi32(ids, perm));
            let d2 =
                _mm256_castsi256_pd(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(d2), perm));
            let a = _mm256_unpacklo_pd(ids, d2);
            let b = _mm256_unpackhi_pd(ids, d2);
            _mm256_storeu_pd(out.add(2 * len), _mm256_permute2f128_pd::<0x20>(a, b));
            _mm256_storeu_pd(out.add(2 * len + 4), _mm256_permute2f128_pd::<0x31>(a, b));
            len += bits.count_ones() as usize;
        }
    }
    len
}

/// Whether this CPU runs the AVX2 candidate test.
pub(super) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
