//! What the AVX2 passes over flights share (`rows`, `sightings`): reading one f64 field of
//! four flights at once by a gather over the flight slice.

use std::arch::x86_64::*;
use std::mem::size_of;

use crate::sim::flight::Flight;

/// A flight's stride in f64s (the gathers' index unit).
pub(super) const FLIGHT_F64S: usize = size_of::<Flight>() / 8;
const _: () = assert!(size_of::<Flight>().is_multiple_of(8));

/// Four lanes of one f64 field of `base[idx]` (indices in flight strides), read at byte
/// offset `off` into each flight.
///
/// # Safety
/// Every lane of `idx` is below the length of the slice `base` starts, and `off` is
/// the offset of an f64 field of `Flight`.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn field(base: *const Flight, off: usize, idx: __m128i) -> __m256d {
    // SAFETY: the caller's bounds; the gather reads base + 8 * idx + off.
    unsafe { _mm256_i32gather_pd::<8>((base as *const u8).add(off) as *const f64, idx) }
}
