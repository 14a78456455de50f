//! What the AVX2 passes over flights share (`rows`, `sightings`): reading the kinematics
//! of four flights at once, one field a vector.
//!
//! Two loads a flight and a transpose, not a gather a field: a flight's position,
//! velocity, speed and track lie in two runs of f64s, so four flights' six fields are
//! eight loads and ten shuffles where six gathers were 24 element loads plus the
//! gathers' own micro-ops. At realistic-50 the two passes gathered about 2,900 fields of
//! four flights a step; reading them so made that preset's step 13% faster on Zen 4.

use std::arch::x86_64::*;
use std::mem::offset_of;

use crate::geometry::Vec2;
use crate::sim::flight::Flight;

// The loads below read [pos.x, pos.y, vel.x, vel.y] as one run of four f64s and
// [speed, track] as another. Flight is not repr(C) (its field order is the Debug output
// the digests hash), so the layout the compiler chose is checked here: a build that
// fails on these needs `kinematics` to load the fields one by one.
const _: () = assert!(offset_of!(Vec2, x) == 0 && offset_of!(Vec2, y) == 8);
const _: () = assert!(offset_of!(Flight, vel) == offset_of!(Flight, pos) + 16);
const _: () = assert!(offset_of!(Flight, track_rad) == offset_of!(Flight, speed_mps) + 8);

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
    let pos = offset_of!(Flight, pos);
    // SAFETY: the caller's pointers; pos is two f64s inside each Flight.
    unsafe {
        let at = |l: usize| _mm_loadu_pd((p[l] as *const u8).add(pos) as *const f64);
        // [x0 y0 x2 y2] and [x1 y1 x3 y3].
        let a02 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(at(0)), at(2));
        let a13 = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(at(1)), at(3));
        (_mm256_unpacklo_pd(a02, a13), _mm256_unpackhi_pd(a02, a13))
    }
}
