//! What the SIMD passes over flights share (`rows`, `sightings`, `bearings`): reading the
//! kinematics of four flights (AVX2) or eight (AVX-512) at once, one field a vector, and
//! `geometry::atan2_approx` on those lanes (`rows`' theta, `bearings`' bearing).
//!
//! Two loads a flight and a transpose, not a gather a field: a flight's position,
//! velocity, speed and track lie in two runs of f64s, so four flights' six fields are
//! eight loads and ten shuffles where six gathers were 24 element loads plus the
//! gathers' own micro-ops. At realistic-50 the two passes gathered about 2,900 fields of
//! four flights a step; reading them so made that preset's step 13% faster on Zen 4.

use std::arch::x86_64::*;
use std::mem::offset_of;

use crate::geometry::{ATAN_P, ATAN_Q, Vec2};
use crate::sim::flight::Flight;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

// The loads below read [pos.x, pos.y, vel.x, vel.y] as one run of four f64s and
// [speed, track] as another. Flight is not repr(C) (its field order is the Debug output
// the digests hash), so the layout the compiler chose is checked here: a build that
// fails on these needs `kinematics` to load the fields one by one.
const _: () = assert!(offset_of!(Vec2, x) == 0 && offset_of!(Vec2, y) == 8);
const _: () = assert!(offset_of!(Flight, vel) == offset_of!(Flight, pos) + 16);
const _: () = assert!(offset_of!(Flight, track_rad) == offset_of!(Flight, speed_mps) + 8);

/// The `N` items of a lane chunk starting at `c`: `items[c..]`'s first `live_n` (at most
/// `N`), the spare lanes past them repeating item `c`, whose answers count for nothing.
#[inline]
pub(super) fn chunk<T, const N: usize>(items: &[T], c: usize, live_n: usize) -> [&T; N] {
    std::array::from_fn(|l| &items[c + l * usize::from(l < live_n)])
}

/// Pointers to the `N` flights of `flights` that `id(l)` names for lane l, for the
/// loaders below: indexed, so an id out of range panics before any read.
#[inline(always)]
pub(super) fn ptrs<const N: usize>(
    flights: &[Flight],
    id: impl Fn(usize) -> u32,
) -> [*const Flight; N] {
    std::array::from_fn(|l| &flights[id(l) as usize] as *const Flight)
}

/// Four flights' x, y, vx, vy (m, m/s), speed (m/s) and track (rad), in that order, one
/// vector a field, lane l holding flight `p[l]`'s.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn kinematics(p: [*const Flight; 4]) -> [__m256d; 6] {
    let pos = offset_of!(Flight, pos);
    let sp = offset_of!(Flight, speed_mps);
    // SAFETY: the caller's pointers; both runs lie inside each Flight (checked above).
    unsafe {
        let run = |l: usize| _mm256_loadu_pd((p[l] as *const u8).add(pos) as *const f64);
        let pair = |l: usize| _mm_loadu_pd((p[l] as *const u8).add(sp) as *const f64);
        let (a0, a1, a2, a3) = (run(0), run(1), run(2), run(3));
        // [x0 x1 vx0 vx1], [y0 y1 vy0 vy1], and the same of flights 2 and 3.
        let (t0, t1) = (_mm256_unpacklo_pd(a0, a1), _mm256_unpackhi_pd(a0, a1));
        let (t2, t3) = (_mm256_unpacklo_pd(a2, a3), _mm256_unpackhi_pd(a2, a3));
        // [s0 tr0 s2 tr2] and [s1 tr1 s3 tr3].
        let b02 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(pair(0)), pair(2));
        let b13 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(pair(1)), pair(3));
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
            _mm256_unpacklo_pd(b02, b13),
            _mm256_unpackhi_pd(b02, b13),
        ]
    }
}

/// Four flights' positions (x, y), m, lane l holding flight `p[l]`'s.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn positions(p: [*const Flight; 4]) -> (__m256d, __m256d) {
    // SAFETY: the caller's pointers; `pos` is a Vec2 field.
    unsafe { vec2s(p, offset_of!(Flight, pos)) }
}

/// Four flights' targets (x, y), m, lane l holding flight `p[l]`'s.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn targets(p: [*const Flight; 4]) -> (__m256d, __m256d) {
    // SAFETY: the caller's pointers; `target` is a Vec2 field.
    unsafe { vec2s(p, offset_of!(Flight, target)) }
}

/// Four flights' `Vec2` field at byte offset `pos` (x, y), lane l holding flight `p[l]`'s.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`; `pos` is the offset of one of its `Vec2`s.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn vec2s(p: [*const Flight; 4], pos: usize) -> (__m256d, __m256d) {
    // SAFETY: the caller's pointers; the field is two f64s inside each Flight.
    unsafe {
        let at = |l: usize| _mm_loadu_pd((p[l] as *const u8).add(pos) as *const f64);
        // [x0 y0 x2 y2] and [x1 y1 x3 y3].
        let a02 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(at(0)), at(2));
        let a13 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(at(1)), at(3));
        (_mm256_unpacklo_pd(a02, a13), _mm256_unpackhi_pd(a02, a13))
    }
}

/// Eight flights' x, y, vx, vy, speed and track, one 512-bit vector a field, lane l
/// holding flight `p[l]`'s: `kinematics` on eight lanes, the same two loads a flight.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`; the CPU has AVX-512 F and DQ.
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
pub(super) unsafe fn kinematics8(p: [*const Flight; 8]) -> [__m512d; 6] {
    let pos = offset_of!(Flight, pos);
    let sp = offset_of!(Flight, speed_mps);
    // SAFETY: the caller's pointers; both runs lie inside each Flight (checked above).
    unsafe {
        let run = |l: usize| _mm256_loadu_pd((p[l] as *const u8).add(pos) as *const f64);
        let pair = |l: usize| _mm_loadu_pd((p[l] as *const u8).add(sp) as *const f64);
        // [x y vx vy] of flights 2m and 2m + 1.
        let two =
            |m: usize| _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(run(2 * m)), run(2 * m + 1));
        let (a01, a23, a45, a67) = (two(0), two(1), two(2), two(3));
        let idx = |[a, b, c, d, e, f, g, h]: [i64; 8]| _mm512_setr_epi64(a, b, c, d, e, f, g, h);
        // [x0 x1 x2 x3 y0 y1 y2 y3] and [vx0 .. vx3 vy0 .. vy3], then of flights 4-7.
        let (xy, vv) = (
            idx([0, 4, 8, 12, 1, 5, 9, 13]),
            idx([2, 6, 10, 14, 3, 7, 11, 15]),
        );
        let xy03 = _mm512_permutex2var_pd(a01, xy, a23);
        let v03 = _mm512_permutex2var_pd(a01, vv, a23);
        let xy47 = _mm512_permutex2var_pd(a45, xy, a67);
        let v47 = _mm512_permutex2var_pd(a45, vv, a67);
        let (lo, hi) = (
            idx([0, 1, 2, 3, 8, 9, 10, 11]),
            idx([4, 5, 6, 7, 12, 13, 14, 15]),
        );
        // [s t] of four flights a vector.
        let four = |m: usize| {
            let v = _mm512_castpd128_pd512(pair(4 * m));
            let v = _mm512_insertf64x2::<1>(v, pair(4 * m + 1));
            let v = _mm512_insertf64x2::<2>(v, pair(4 * m + 2));
            _mm512_insertf64x2::<3>(v, pair(4 * m + 3))
        };
        let (b03, b47) = (four(0), four(1));
        let (ev, od) = (
            idx([0, 2, 4, 6, 8, 10, 12, 14]),
            idx([1, 3, 5, 7, 9, 11, 13, 15]),
        );
        [
            _mm512_permutex2var_pd(xy03, lo, xy47),
            _mm512_permutex2var_pd(xy03, hi, xy47),
            _mm512_permutex2var_pd(v03, lo, v47),
            _mm512_permutex2var_pd(v03, hi, v47),
            _mm512_permutex2var_pd(b03, ev, b47),
            _mm512_permutex2var_pd(b03, od, b47),
        ]
    }
}

/// Eight flights' positions (x, y), m, lane l holding flight `p[l]`'s.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`; the CPU has AVX-512 F and DQ.
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
pub(super) unsafe fn positions8(p: [*const Flight; 8]) -> (__m512d, __m512d) {
    // SAFETY: the caller's pointers; `pos` is a Vec2 field.
    unsafe { vec2s8(p, offset_of!(Flight, pos)) }
}

/// Eight flights' targets (x, y), m, lane l holding flight `p[l]`'s.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`; the CPU has AVX-512 F and DQ.
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
pub(super) unsafe fn targets8(p: [*const Flight; 8]) -> (__m512d, __m512d) {
    // SAFETY: the caller's pointers; `target` is a Vec2 field.
    unsafe { vec2s8(p, offset_of!(Flight, target)) }
}

/// Eight flights' `Vec2` field at byte offset `pos` (x, y), lane l holding flight
/// `p[l]`'s.
///
/// # Safety
/// Each `p[l]` points to a live `Flight`; `pos` is the offset of one of its `Vec2`s; the
/// CPU has AVX-512 F and DQ.
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
unsafe fn vec2s8(p: [*const Flight; 8], pos: usize) -> (__m512d, __m512d) {
    // SAFETY: the caller's pointers; the field is two f64s inside each Flight.
    unsafe {
        let at = |l: usize| _mm_loadu_pd((p[l] as *const u8).add(pos) as *const f64);
        // [x y] of four flights a vector.
        let four = |m: usize| {
            let v = _mm512_castpd128_pd512(at(4 * m));
            let v = _mm512_insertf64x2::<1>(v, at(4 * m + 1));
            let v = _mm512_insertf64x2::<2>(v, at(4 * m + 2));
            _mm512_insertf64x2::<3>(v, at(4 * m + 3))
        };
        let (a, b) = (four(0), four(1));
        let idx = |[a, b, c, d, e, f, g, h]: [i64; 8]| _mm512_setr_epi64(a, b, c, d, e, f, g, h);
        (
            _mm512_permutex2var_pd(a, idx([0, 2, 4, 6, 8, 10, 12, 14]), b),
            _mm512_permutex2var_pd(a, idx([1, 3, 5, 7, 9, 11, 13, 15]), b),
        )
    }
}

/// 1.0 where `mask` is set, 0.0 elsewhere: `atan2_approx`'s flags.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn flag4(mask: __m256d) -> __m256d {
    _mm256_and_pd(mask, _mm256_set1_pd(1.0))
}

/// `geometry::atan2_approx(y, x)` per lane, bit for bit: its operations in its order but
/// for its flags' products, taken as selects.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) fn atan2_approx4(y: __m256d, x: __m256d) -> __m256d {
    let sign = _mm256_set1_pd(-0.0);
    let (ax, ay) = (_mm256_andnot_pd(sign, x), _mm256_andnot_pd(sign, y));
    let ax_lt_ay = _mm256_cmp_pd::<_CMP_LT_OQ>(ax, ay);
    let lo = _mm256_blendv_pd(ay, ax, ax_lt_ay);
    let hi = _mm256_blendv_pd(ax, ay, ax_lt_ay);
    // The flags' products as blends: a product with 1 or +0 and the sum after it
    // round as the blended operation does (lo, hi and the partial angles are never -0),
    // in fewer cycles of the chain.
    let k = _mm256_set1_pd;
    let mid = _mm256_cmp_pd::<_CMP_GT_OQ>(lo, _mm256_mul_pd(k(0.66), hi));
    let t = _mm256_div_pd(
        _mm256_blendv_pd(lo, _mm256_sub_pd(lo, hi), mid),
        _mm256_blendv_pd(hi, _mm256_add_pd(hi, lo), mid),
    );
    let z = _mm256_mul_pd(t, t);
    let mut p = _mm256_add_pd(_mm256_mul_pd(k(ATAN_P[0]), z), k(ATAN_P[1]));
    for &c in &ATAN_P[2..] {
        p = _mm256_add_pd(_mm256_mul_pd(p, z), k(c));
    }
    let mut q = _mm256_add_pd(z, k(ATAN_Q[0]));
    for &c in &ATAN_Q[1..] {
        q = _mm256_add_pd(_mm256_mul_pd(q, z), k(c));
    }
    let a = _mm256_add_pd(t, _mm256_mul_pd(_mm256_mul_pd(t, z), _mm256_div_pd(p, q)));
    let a = _mm256_blendv_pd(a, _mm256_add_pd(a, k(FRAC_PI_4)), mid);
    // The folds: angle - a where the flag is set.
    let fold =
        |a: __m256d, f: __m256d, angle: f64| _mm256_blendv_pd(a, _mm256_sub_pd(k(angle), a), f);
    let a = fold(a, _mm256_cmp_pd::<_CMP_GT_OQ>(ay, ax), FRAC_PI_2);
    let a = fold(a, _mm256_cmp_pd::<_CMP_LT_OQ>(x, _mm256_setzero_pd()), PI);
    // copysign(a, y)
    _mm256_or_pd(_mm256_andnot_pd(sign, a), _mm256_and_pd(sign, y))
}

/// 1.0 where `mask` is set, +0.0 elsewhere: `atan2_approx`'s flags.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn flag8(mask: __mmask8) -> __m512d {
    _mm512_maskz_mov_pd(mask, _mm512_set1_pd(1.0))
}

/// `geometry::atan2_approx(y, x)` per lane, bit for bit: its operations in its order but
/// for its flags' products, taken as selects.
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
pub(super) fn atan2_approx8(y: __m512d, x: __m512d) -> __m512d {
    let k = _mm512_set1_pd;
    let sign = k(-0.0);
    let (ax, ay) = (_mm512_andnot_pd(sign, x), _mm512_andnot_pd(sign, y));
    let ax_lt_ay = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(ax, ay);
    let lo = _mm512_mask_blend_pd(ax_lt_ay, ay, ax);
    let hi = _mm512_mask_blend_pd(ax_lt_ay, ax, ay);
    // The flags' products as masked operations: a product with 1 or +0 and the sum
    // after it round as the masked operation does (lo, hi and the partial angles are
    // never -0), in fewer cycles of the chain.
    let mid = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(lo, _mm512_mul_pd(k(0.66), hi));
    let t = _mm512_div_pd(
        _mm512_mask_sub_pd(lo, mid, lo, hi),
        _mm512_mask_add_pd(hi, mid, hi, lo),
    );
    let z = _mm512_mul_pd(t, t);
    let mut p = _mm512_add_pd(_mm512_mul_pd(k(ATAN_P[0]), z), k(ATAN_P[1]));
    for &c in &ATAN_P[2..] {
        p = _mm512_add_pd(_mm512_mul_pd(p, z), k(c));
    }
    let mut q = _mm512_add_pd(z, k(ATAN_Q[0]));
    for &c in &ATAN_Q[1..] {
        q = _mm512_add_pd(_mm512_mul_pd(q, z), k(c));
    }
    let a = _mm512_add_pd(t, _mm512_mul_pd(_mm512_mul_pd(t, z), _mm512_div_pd(p, q)));
    let a = _mm512_mask_add_pd(a, mid, a, k(FRAC_PI_4));
    // The folds: angle - a where the flag is set.
    let swap = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(ay, ax);
    let a = _mm512_mask_sub_pd(a, swap, k(FRAC_PI_2), a);
    let neg_x = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, _mm512_setzero_pd());
    let a = _mm512_mask_sub_pd(a, neg_x, k(PI), a);
    // copysign(a, y)
    _mm512_or_pd(_mm512_andnot_pd(sign, a), _mm512_and_pd(sign, y))
}
