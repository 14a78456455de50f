//! The neighbour search's candidate test on AVX2 lanes (and, for cells of five to eight
//! flights, AVX-512's eight where the CPU has them): four candidates' squared
//! distances at a time (the same subtractions, squares and sum as the scalar loop, so the
//! same bits), their pairs written in candidate order and kept by the same advance.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

#[cfg(target_arch = "x86_64")]
use super::spatial::Pair;

/// Per mask of kept lanes, the 32-bit lane indices that move the kept 64-bit lanes to the
/// front in order (the rest repeat lane 0, and are written past the pairs kept), and
/// that in the order (0, 2, 1, 3): one unpack of the ids and distances so moved then
/// gives the pairs (ids, distance) of slots 0 and 1, the other those of slots 2 and 3.
#[cfg(target_arch = "x86_64")]
static KEEP: [[u32; 8]; 16] = {
    let mut t = [[0u32; 8]; 16];
    let mut m = 0;
    while m < 16 {
        let (mut order, mut k, mut l) = ([0u32; 4], 0, 0);
        while l < 4 {
            if m & (1 << l) != 0 {
                order[k] = l as u32;
                k += 1;
            }
            l += 1;
        }
        let mut slot = 0;
        while slot < 4 {
            let q = order[[0, 2, 1, 3][slot]];
            t[m][2 * slot] = 2 * q;
            t[m][2 * slot + 1] = 2 * q + 1;
            slot += 1;
        }
        m += 1;
    }
    t
};

/// The 32-bit lane indices that spread four ids over the halves of four 64-bit lanes.
#[cfg(target_arch = "x86_64")]
static SPREAD: [u32; 8] = [0, 0, 1, 1, 2, 2, 3, 3];

/// Below this many candidates the scalar test is cheaper than the lanes' setup.
pub(super) const MIN_LANES: usize = 3;

/// Each candidate of `jid` spread over the two halves of its 64-bit lane (`SPREAD`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn spread(jid: __m128i) -> __m256i {
    // SAFETY: SPREAD is eight u32s.
    let idx = unsafe { _mm256_loadu_si256(SPREAD.as_ptr() as *const __m256i) };
    _mm256_permutevar8x32_epi32(_mm256_castsi128_si256(jid), idx)
}

/// Writes the pairs of `vi` (the flight's id in all eight 32-bit lanes) and the four
/// candidates `jid2` (`spread`) at squared distances `d2` at `out[2 * len..]` (f64 units),
/// moving the lanes of `bits` (those kept) to the front in order; returns the length
/// advanced past them.
///
/// # Safety
/// The CPU has AVX2 and POPCNT; `out` has room for four pairs at `len`; `bits` < 16.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
#[inline]
unsafe fn keep(
    out: *mut f64,
    len: usize,
    vi: __m256i,
    jid2: __m256i,
    d2: __m256d,
    bits: usize,
) -> usize {
    // Lower id in the low half (Pair::i), higher in the high one (Pair::j).
    let ids =
        _mm256_blend_epi32::<0b1010_1010>(_mm256_min_epu32(vi, jid2), _mm256_max_epu32(vi, jid2));
    // The kept candidates moved to the front, in order, then written as pairs (ids, d2)
    // all four at once; the length advances past the kept ones only.
    // SAFETY: `bits` < 16 indexes KEEP; the caller's room for the two stores.
    unsafe {
        let perm = _mm256_loadu_si256(KEEP.get_unchecked(bits).as_ptr() as *const __m256i);
        let ids = _mm256_castsi256_pd(_mm256_permutevar8x32_epi32(ids, perm));
        let d2 = _mm256_castsi256_pd(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(d2), perm));
        _mm256_storeu_pd(out.add(2 * len), _mm256_unpacklo_pd(ids, d2));
        _mm256_storeu_pd(out.add(2 * len + 4), _mm256_unpackhi_pd(ids, d2));
    }
    len + bits.count_ones() as usize
}

/// `(xj - x)^2 + (yj - y)^2` per lane: the scalar loop's subtractions, squares and sum.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn dist2(jx: __m256d, jy: __m256d, x: __m256d, y: __m256d) -> __m256d {
    let (dx, dy) = (_mm256_sub_pd(jx, x), _mm256_sub_pd(jy, y));
    _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy))
}

/// `spatial::push_within` on four lanes: writes the pair of `i` (at `x`, `y`) and each
/// flight of `ids` (at `xs`, `ys`) at `buf[len..]`, advancing `len` past those within
/// `r2` only; returns the new length. Lanes past the end of `ids` are written as well
/// (masked from the advance), so `buf` needs room for `ids.len()` rounded up to four.
///
/// # Safety
/// The CPU has AVX2 and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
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
    let vi = _mm256_set1_epi32(i as i32);
    let lanes = _mm_setr_epi32(0, 1, 2, 3);
    let out = buf.as_mut_ptr() as *mut f64;
    for c in (0..n).step_by(4) {
        // Masked loads whatever the count left: no branch on the list's length, which
        // is a handful and varies from cell to cell.
        let m32 = _mm_cmpgt_epi32(_mm_set1_epi32((n - c) as i32), lanes);
        let m64 = _mm256_cvtepi32_epi64(m32);
        // SAFETY: the masks cover only lanes below n - c, inside the three slices; the
        // stores land at buf[len..len + 4], inside `buf` because len has advanced at
        // most c from its start and the assert holds (repr(C) Pair: i, j as the first
        // eight bytes, d_m the next); `bits` is below 16.
        unsafe {
            let jid = _mm_maskload_epi32(ids.as_ptr().add(c) as *const i32, m32);
            let jx = _mm256_maskload_pd(xs.as_ptr().add(c), m64);
            let jy = _mm256_maskload_pd(ys.as_ptr().add(c), m64);
            let d2 = dist2(jx, jy, vx, vy);
            let within = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LE_OQ>(d2, vr2),
                _mm256_castsi256_pd(m64),
            );
            let bits = _mm256_movemask_pd(within) as usize;
            len = keep(out, len, vi, spread(jid), d2, bits);
        }
    }
    len
}

/// Up to `4 * N` flights of one cell in lanes, loaded once for all the flights they are
/// tested against; lanes past the cell's end hold NaN coordinates, which no compare keeps.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Lanes<const N: usize> {
    /// The ids, `spread`.
    ids: [__m256i; N],
    x: [__m256d; N],
    y: [__m256d; N],
}

#[cfg(target_arch = "x86_64")]
impl<const N: usize> Lanes<N> {
    /// The flights `ids` (at `xs`, `ys`), at most `4 * N` of them.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn load((ids, xs, ys): (&[u32], &[f64], &[f64])) -> Self {
        let n = ids.len();
        assert!(n <= 4 * N && xs.len() == n && ys.len() == n);
        let lanes = _mm_setr_epi32(0, 1, 2, 3);
        let nan = _mm256_set1_pd(f64::NAN);
        let mut l = Lanes {
            ids: [_mm256_setzero_si256(); N],
            x: [nan; N],
            y: [nan; N],
        };
        for c in 0..N {
            let left = n.saturating_sub(4 * c) as i32;
            let m32 = _mm_cmpgt_epi32(_mm_set1_epi32(left), lanes);
            let m64 = _mm256_cvtepi32_epi64(m32);
            let off = (4 * c).min(n);
            // SAFETY: the masks cover only lanes below n - 4c, inside the slices.
            unsafe {
                l.ids[c] = spread(_mm_maskload_epi32(ids.as_ptr().add(off) as *const i32, m32));
                let (mx, my) = (
                    _mm256_maskload_pd(xs.as_ptr().add(off), m64),
                    _mm256_maskload_pd(ys.as_ptr().add(off), m64),
                );
                l.x[c] = _mm256_blendv_pd(nan, mx, _mm256_castsi256_pd(m64));
                l.y[c] = _mm256_blendv_pd(nan, my, _mm256_castsi256_pd(m64));
            }
        }
        l
    }
}

/// The pairs of every flight of `mine` with every flight of the cell `theirs` (at most
/// eight), within `r2`, in the order of `spatial::cell_against_cell` (each of `mine`, its
/// candidates in cell order), written at `buf[len..]`; returns the new length. `buf`
/// needs room for the candidates plus four.
///
/// # Safety
/// The CPU has AVX2 and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
#[inline]
pub(super) unsafe fn cell_against_cell(
    buf: &mut [Pair],
    len: usize,
    mine: (&[u32], &[f64], &[f64]),
    theirs: (&[u32], &[f64], &[f64]),
    r2: f64,
) -> usize {
    let n = theirs.0.len();
    assert!(n <= 8 && mine.1.len() == mine.0.len() && mine.2.len() == mine.0.len());
    assert!(len + mine.0.len() * n + 4 <= buf.len());
    // SAFETY: the CPU has AVX2 and POPCNT (the caller's), and AVX-512 where `wide`
    // says so; room asserted above, and for the eight lanes' stores here.
    unsafe {
        if n <= 4 {
            against::<1>(buf, len, mine, Lanes::load(theirs), r2)
        } else if wide() && len + mine.0.len() * n + 8 <= buf.len() {
            wide::against(buf, len, mine, wide::Lanes8::load(theirs), r2)
        } else {
            against::<2>(buf, len, mine, Lanes::load(theirs), r2)
        }
    }
}

/// `cell_against_cell` with the other cell's flights in lanes.
///
/// # Safety
/// The CPU has AVX2 and POPCNT; `buf` has room for every candidate plus four at `len`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
#[inline]
unsafe fn against<const N: usize>(
    buf: &mut [Pair],
    mut len: usize,
    (ids, xs, ys): (&[u32], &[f64], &[f64]),
    theirs: Lanes<N>,
    r2: f64,
) -> usize {
    let vr2 = _mm256_set1_pd(r2);
    let out = buf.as_mut_ptr() as *mut f64;
    for ((&i, &x), &y) in ids.iter().zip(xs).zip(ys) {
        let (vx, vy, vi) = (
            _mm256_set1_pd(x),
            _mm256_set1_pd(y),
            _mm256_set1_epi32(i as i32),
        );
        for c in 0..N {
            let d2 = dist2(theirs.x[c], theirs.y[c], vx, vy);
            let bits = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(d2, vr2)) as usize;
            // SAFETY: len has advanced at most over the candidates before this chunk,
            // of which at least one more is real: the four slots are in the room.
            len = unsafe { keep(out, len, vi, theirs.ids[c], d2, bits) };
        }
    }
    len
}

/// The pairs among the flights of one cell (at most eight), each with those after it,
/// within `r2`, in the order of the scalar loop, written at `buf[len..]`; returns the new
/// length. `buf` needs room for the candidates plus four.
///
/// # Safety
/// The CPU has AVX2 and POPCNT.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
#[inline]
pub(super) unsafe fn own_cell(
    buf: &mut [Pair],
    len: usize,
    cell: (&[u32], &[f64], &[f64]),
    r2: f64,
) -> usize {
    let n = cell.0.len();
    assert!(n <= 8 && len + n * n / 2 + 4 <= buf.len());
    // SAFETY: as in `cell_against_cell`.
    unsafe {
        if n <= 4 {
            among::<1>(buf, len, cell, Lanes::load(cell), r2)
        } else if wide() && len + n * n / 2 + 8 <= buf.len() {
            wide::among(buf, len, cell, wide::Lanes8::load(cell), r2)
        } else {
            among::<2>(buf, len, cell, Lanes::load(cell), r2)
        }
    }
}

/// Set by a test to take the AVX2 block kernels where the CPU has AVX-512 (every route
/// gives the same pairs, so a test running beside it is not disturbed).
#[cfg(test)]
pub(super) static NARROW_ONLY: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// Whether cells of five to eight flights go through one AVX-512 chunk (where the CPU
/// has AVX-512 F, DQ and VL) instead of two of AVX2.
#[cfg(target_arch = "x86_64")]
#[inline]
fn wide() -> bool {
    #[cfg(test)]
    if NARROW_ONLY.load(std::sync::atomic::Ordering::Relaxed) {
        return false;
    }
    avx512_available()
}

/// The block kernels on eight AVX-512 lanes: a cell of up to eight flights in one
/// vector, the kept pairs moved to the front by a compress (no table), written as
/// pairs (ids, squared distance) eight at a time. The same subtractions, squares, sum
/// and compare as the AVX2 lanes, so the same pairs, bits and order.
#[cfg(target_arch = "x86_64")]
mod wide {
    use super::Pair;
    use std::arch::x86_64::*;

    /// Up to eight flights of one cell: ids in both halves of their 64-bit lane (as
    /// `spread`), coordinates NaN past the cell's end, which no compare keeps.
    #[derive(Clone, Copy)]
    pub(super) struct Lanes8 {
        ids: __m512i,
        x: __m512d,
        y: __m512d,
    }

    impl Lanes8 {
        /// The flights `ids` (at `xs`, `ys`), at most eight of them.
        ///
        /// # Safety
        /// The CPU has AVX-512 F and VL.
        #[target_feature(enable = "avx512f,avx512vl")]
        #[inline]
        pub(super) unsafe fn load((ids, xs, ys): (&[u32], &[f64], &[f64])) -> Self {
            let n = ids.len();
            assert!(n <= 8 && xs.len() == n && ys.len() == n);
            let m = ((1u32 << n) - 1) as __mmask8;
            let nan = _mm512_set1_pd(f64::NAN);
            // SAFETY: the masks cover only the first n lanes, inside the slices.
            unsafe {
                let id =
                    _mm512_cvtepu32_epi64(_mm256_maskz_loadu_epi32(m, ids.as_ptr() as *const i32));
                Lanes8 {
                    ids: _mm512_or_si512(id, _mm512_slli_epi64::<32>(id)),
                    x: _mm512_mask_loadu_pd(nan, m, xs.as_ptr()),
                    y: _mm512_mask_loadu_pd(nan, m, ys.as_ptr()),
                }
            }
        }
    }

    /// Writes the pairs of `vi` (the flight's id in all sixteen 32-bit lanes) and the
    /// eight candidates `jid2` at squared distances `d2` at `out[2 * len..]` (f64 units),
    /// the lanes of `bits` (those kept) moved to the front in order; returns the length
    /// advanced past them.
    ///
    /// # Safety
    /// The CPU has AVX-512 F; `out` has room for eight pairs at `len`.
    #[target_feature(enable = "avx512f,popcnt")]
    #[inline]
    unsafe fn keep(
        out: *mut f64,
        len: usize,
        vi: __m512i,
        jid2: __m512i,
        d2: __m512d,
        bits: __mmask8,
    ) -> usize {
        // Lower id in the low half (Pair::i), higher in the high one (Pair::j).
        let ids = _mm512_mask_blend_epi32(
            0xAAAA,
            _mm512_min_epu32(vi, jid2),
            _mm512_max_epu32(vi, jid2),
        );
        let ids = _mm512_castsi512_pd(_mm512_maskz_compress_epi64(bits, ids));
        let d2 = _mm512_maskz_compress_pd(bits, d2);
        let idx = |[a, b, c, d, e, f, g, h]: [i64; 8]| _mm512_setr_epi64(a, b, c, d, e, f, g, h);
        // SAFETY: the caller's room for eight pairs (sixteen f64s) at `len`.
        unsafe {
            let lo = _mm512_permutex2var_pd(ids, idx([0, 8, 1, 9, 2, 10, 3, 11]), d2);
            let hi = _mm512_permutex2var_pd(ids, idx([4, 12, 5, 13, 6, 14, 7, 15]), d2);
            _mm512_storeu_pd(out.add(2 * len), lo);
            _mm512_storeu_pd(out.add(2 * len + 8), hi);
        }
        len + bits.count_ones() as usize
    }

    /// `(xj - x)^2 + (yj - y)^2` per lane, as `super::dist2`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn dist2(jx: __m512d, jy: __m512d, x: __m512d, y: __m512d) -> __m512d {
        let (dx, dy) = (_mm512_sub_pd(jx, x), _mm512_sub_pd(jy, y));
        _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy))
    }

    /// `super::against` with the other cell in one vector.
    ///
    /// # Safety
    /// The CPU has AVX-512 F and POPCNT; `buf` has room for every candidate plus eight
    /// at `len`.
    #[target_feature(enable = "avx512f,popcnt")]
    pub(super) unsafe fn against(
        buf: &mut [Pair],
        mut len: usize,
        (ids, xs, ys): (&[u32], &[f64], &[f64]),
        theirs: Lanes8,
        r2: f64,
    ) -> usize {
        let vr2 = _mm512_set1_pd(r2);
        let out = buf.as_mut_ptr() as *mut f64;
        for ((&i, &x), &y) in ids.iter().zip(xs).zip(ys) {
            let d2 = dist2(theirs.x, theirs.y, _mm512_set1_pd(x), _mm512_set1_pd(y));
            let bits = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(d2, vr2);
            // SAFETY: len has advanced at most over the candidates before this flight's:
            // the eight slots are in the room.
            len = unsafe { keep(out, len, _mm512_set1_epi32(i as i32), theirs.ids, d2, bits) };
        }
        len
    }

    /// `super::among` with the cell in one vector: flight k keeps lanes above k only.
    ///
    /// # Safety
    /// As `against`.
    #[target_feature(enable = "avx512f,popcnt")]
    pub(super) unsafe fn among(
        buf: &mut [Pair],
        mut len: usize,
        (ids, xs, ys): (&[u32], &[f64], &[f64]),
        cell: Lanes8,
        r2: f64,
    ) -> usize {
        let vr2 = _mm512_set1_pd(r2);
        let out = buf.as_mut_ptr() as *mut f64;
        let n = ids.len();
        for k in 0..n.saturating_sub(1) {
            let d2 = dist2(cell.x, cell.y, _mm512_set1_pd(xs[k]), _mm512_set1_pd(ys[k]));
            let after = (0xFFu32 << (k + 1)) as __mmask8;
            let bits = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(after, d2, vr2);
            let vi = _mm512_set1_epi32(ids[k] as i32);
            // SAFETY: as in `against`.
            len = unsafe { keep(out, len, vi, cell.ids, d2, bits) };
        }
        len
    }
}

/// `own_cell` with the cell's flights in lanes: flight k keeps lanes above k only.
///
/// # Safety
/// The CPU has AVX2 and POPCNT; `buf` has room for every candidate plus four at `len`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
#[inline]
unsafe fn among<const N: usize>(
    buf: &mut [Pair],
    mut len: usize,
    (ids, xs, ys): (&[u32], &[f64], &[f64]),
    cell: Lanes<N>,
    r2: f64,
) -> usize {
    let vr2 = _mm256_set1_pd(r2);
    let out = buf.as_mut_ptr() as *mut f64;
    let n = ids.len();
    for k in 0..n.saturating_sub(1) {
        let (vx, vy) = (_mm256_set1_pd(xs[k]), _mm256_set1_pd(ys[k]));
        let vi = _mm256_set1_epi32(ids[k] as i32);
        // Chunks whose lanes are all at or below k have no candidate of k's.
        for c in (k + 1) / 4..N {
            let d2 = dist2(cell.x[c], cell.y[c], vx, vy);
            let bits = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(d2, vr2)) as usize;
            // Lane l of chunk c is flight 4c + l: keep those after k.
            let after = (0xFusize << (k + 1).saturating_sub(4 * c).min(4)) & 0xF;
            // SAFETY: every chunk read holds a candidate of k's, so len has advanced at
            // most over the candidates before it: the four slots are in the room.
            len = unsafe { keep(out, len, vi, cell.ids[c], d2, bits & after) };
        }
    }
    len
}

/// The pairs of `pairs` with their squared distances made distances, in place, four pairs
/// at a time: `vsqrtpd` rounds correctly as `f64::sqrt` does, so the same bits.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn sqrt_in_place(pairs: &mut [Pair]) {
    let n = pairs.len();
    let p = pairs.as_mut_ptr() as *mut f64;
    let mut c = 0;
    while c + 4 <= n {
        // SAFETY: pairs c..c + 4 are 64 bytes inside the slice (repr(C) Pair: ids in the
        // first eight bytes, the distance in the next).
        unsafe {
            let (a, b) = (
                _mm256_loadu_pd(p.add(2 * c)),
                _mm256_loadu_pd(p.add(2 * c + 4)),
            );
            // Ids of pairs (0, 2, 1, 3) and their distances; unpacked back into pairs.
            let ids = _mm256_unpacklo_pd(a, b);
            let dist = _mm256_sqrt_pd(_mm256_unpackhi_pd(a, b));
            _mm256_storeu_pd(p.add(2 * c), _mm256_unpacklo_pd(ids, dist));
            _mm256_storeu_pd(p.add(2 * c + 4), _mm256_unpackhi_pd(ids, dist));
        }
        c += 4;
    }
    for q in &mut pairs[c..] {
        q.d_m = q.d_m.sqrt();
    }
}

/// Whether this CPU runs the simulator's AVX-512 passes, here and in `env`'s rows and
/// sightings (F for the arithmetic and masks, DQ for the f64 logic and 128-bit inserts,
/// VL for the masked 256-bit f32 and i32 results).
#[cfg(target_arch = "x86_64")]
pub(super) fn avx512_available() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512dq")
        && std::arch::is_x86_feature_detected!("avx512vl")
}

/// Whether this CPU runs the AVX2 candidate test.
pub(super) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
