//! The sector of every sighting of the pair loop, computed before the loop's minima: in
//! dense traffic the products of `obs::sector_of_offset` are most of a pair's cost, and
//! they depend on nothing the loop writes, so eight pairs at a time go through AVX-512
//! lanes, or four through AVX2's (the widest the CPU has, `Simd`), doing the same IEEE
//! operations in the same order as the scalar code. The few sightings it declines (near a boundary) are then settled by the atan2
//! route, so that the pair loop, which keeps the minima and winners in pair order, only
//! reads a sector per sighting and calls nothing.

use super::observe::theta_rad;
use crate::obs::{NUM_SECTORS, sector_of, sector_of_offset};
use crate::sim::flight::Flight;
use crate::sim::spatial::Pair;

/// A sighting `sector_of_offset` declined (near a boundary): the atan2 route decides it.
pub(super) const DECLINED: u32 = 6;

/// Per pair of the loop: the sector each flight sees the other in (or `DECLINED`), as its
/// winner slot `flight * NUM_SECTORS + sector` (the pair loop's index into the flights'
/// winners, flat), and, under surveillance noise, the perceived distance (`d_i[k]`:
/// flight `i` seeing `j`).
#[derive(Debug, Default, Clone)]
pub(super) struct Sightings {
    /// Slot of the sector in which `pairs[k].i` sees `pairs[k].j`.
    pub sec_i: Vec<u32>,
    /// Slot of the sector in which `pairs[k].j` sees `pairs[k].i`.
    pub sec_j: Vec<u32>,
    /// Perceived distance from `i` to `j` (noisy only; empty otherwise).
    pub d_i: Vec<f64>,
    /// Perceived distance from `j` to `i` (noisy only; empty otherwise).
    pub d_j: Vec<f64>,
    /// Whether some sighting of the last `classify_with` is `DECLINED`.
    declined: bool,
    /// The AVX2 lanes' constants. Boxed: inline, their 32-byte alignment would make `Env`
    /// 32-aligned, and Python's allocator (pyo3 places a `Simulator`, `Env` inline, in
    /// memory it allocates) guarantees only 16, so the aligned loads faulted there.
    consts: Box<LaneConsts>,
    /// The lanes this CPU runs, detected once.
    pub simd: Simd,
}

/// The AVX2 classifier's constants, four lanes each, in memory the kernel reads them
/// from as operands: known to the compiler as constants, each use cost an instruction
/// to broadcast it from its pool, and built per call, a copy per call.
#[derive(Debug, Clone)]
#[repr(C, align(32))]
pub(super) struct LaneConsts {
    margin: [f64; 4],
    sign: [f64; 4],
    s15: [f64; 4],
    c15: [f64; 4],
    s110: [f64; 4],
    c110: [f64; 4],
    one: [f64; 4],
    five: [f64; 4],
    declined: [f64; 4],
}

impl Default for LaneConsts {
    fn default() -> Self {
        use crate::obs::{OFFSET_MARGIN, boundary_sin_cos};
        let [(s15, c15), (s110, c110)] = boundary_sin_cos();
        Self {
            margin: [OFFSET_MARGIN; 4],
            sign: [-0.0; 4],
            s15: [s15; 4],
            c15: [c15; 4],
            s110: [s110; 4],
            c110: [c110; 4],
            one: [1.0; 4],
            five: [5.0; 4],
            declined: [f64::from(DECLINED); 4],
        }
    }
}

/// The sector `fo` sees `seen` in at perceived distance `d_seen`, or `DECLINED`.
#[inline(always)]
fn classify(fo: &Flight, seen: &Flight, d_seen: f64) -> u32 {
    let rel = seen.pos - fo.pos;
    sector_of_offset(rel, fo.vel, d_seen * fo.speed_mps).map_or(DECLINED, |s| s as u32)
}

impl Sightings {
    /// Classifies every sighting of `pairs` (flights as perceived in `seen`; `noisy`:
    /// perceived distances differ from the true ones), on the widest lanes the CPU has,
    /// the declined ones by the atan2 route: every slot then holds a sector below
    /// `NUM_SECTORS`.
    pub fn classify(&mut self, flights: &[Flight], seen: &[Flight], pairs: &[Pair], noisy: bool) {
        self.classify_with(flights, seen, pairs, noisy, self.simd);
        if self.declined {
            self.resolve(flights, seen, pairs);
        }
    }

    /// Each `DECLINED` sighting's sector by the atan2 route (`sector_of(theta_rad)`), as
    /// the pair loop took it: the ownship as it is, the other flight as perceived.
    fn resolve(&mut self, flights: &[Flight], seen: &[Flight], pairs: &[Pair]) {
        let (sec_i, sec_j) = (
            &mut self.sec_i[..pairs.len()],
            &mut self.sec_j[..pairs.len()],
        );
        for ((p, si), sj) in pairs.iter().zip(sec_i).zip(sec_j) {
            let (i, j) = (p.i as usize, p.j as usize);
            // A declined sighting's slot is past the flight's last sector.
            if *si == slot(p.i, DECLINED) {
                *si = slot(p.i, sector_of(theta_rad(&flights[i], seen[j].pos)) as u32);
            }
            if *sj == slot(p.j, DECLINED) {
                *sj = slot(p.j, sector_of(theta_rad(&flights[j], seen[i].pos)) as u32);
            }
        }
        self.declined = false;
    }

    /// `classify` on the lanes of `simd`, a route `Simd::best` or `Simd::all` gave (tests
    /// compare the routes), the declined
    /// sightings left `DECLINED`.
    pub fn classify_with(
        &mut self,
        flights: &[Flight],
        seen: &[Flight],
        pairs: &[Pair],
        noisy: bool,
        simd: Simd,
    ) {
        assert_eq!(flights.len(), seen.len(), "one perceived state per flight");
        // Slots are u32: the flights' winners, flat, must be indexable by one.
        assert!(flights.len() < (u32::MAX as usize) / NUM_SECTORS - 1);
        let len = pairs.len();
        // The lanes write whole chunks: room for the last one's spare lanes.
        let room = match simd {
            Simd::Scalar => len,
            Simd::Avx2 => len.next_multiple_of(4),
            Simd::Avx512 => len.next_multiple_of(8),
        };
        self.sec_i.resize(room, 0);
        self.sec_j.resize(room, 0);
        let droom = if noisy { room } else { 0 };
        self.d_i.resize(droom, 0.0);
        self.d_j.resize(droom, 0.0);
        #[cfg(target_arch = "x86_64")]
        if simd != Simd::Scalar {
            // SAFETY: `Simd::best` gives each route only where the CPU has its features
            // (tests take a route only on such a CPU); the kernels check every id they
            // read flights by, and the buffers hold `room` lanes.
            self.declined = unsafe {
                if simd == Simd::Avx512 {
                    avx512::classify(flights, seen, pairs, noisy, self)
                } else {
                    avx2::classify(flights, seen, pairs, noisy, self)
                }
            };
            self.sec_i.truncate(len);
            self.sec_j.truncate(len);
            self.d_i.truncate(if noisy { len } else { 0 });
            self.d_j.truncate(if noisy { len } else { 0 });
            return;
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = simd;
        let mut declined = false;
        for (k, p) in pairs.iter().enumerate() {
            let (fi, fj) = (&flights[p.i as usize], &flights[p.j as usize]);
            let (gi, gj) = (&seen[p.i as usize], &seen[p.j as usize]);
            let (di, dj) = if noisy {
                let (di, dj) = ((gj.pos - fi.pos).norm(), (gi.pos - fj.pos).norm());
                (self.d_i[k], self.d_j[k]) = (di, dj);
                (di, dj)
            } else {
                (p.d_m, p.d_m)
            };
            let (si, sj) = (classify(fi, gj, di), classify(fj, gi, dj));
            (self.sec_i[k], self.sec_j[k]) = (slot(p.i, si), slot(p.j, sj));
            declined |= (si == DECLINED) | (sj == DECLINED);
        }
        self.declined = declined;
    }
}

/// Flight `i`'s winner slot for `sector` (`DECLINED` is one past its last).
#[inline(always)]
fn slot(i: u32, sector: u32) -> u32 {
    i * NUM_SECTORS as u32 + sector
}

/// The ids of pairs `c..c + live_n` (at most `N`, one chunk of lanes), the spare lanes
/// pair c's: read from the pairs, since lanes stored and read back one by one wait on
/// the store, and loads from the pairs do not.
#[cfg(target_arch = "x86_64")]
#[inline]
fn ids_of<const N: usize>(pairs: &[Pair], c: usize, live_n: usize) -> ([u32; N], [u32; N]) {
    let p: [&Pair; N] = super::lanes::chunk(pairs, c, live_n);
    (p.map(|p| p.i), p.map(|p| p.j))
}

/// The lanes a pass over flights runs on: each route does the same IEEE operations in the
/// same order, so all give the same bits (tests compare them). The knn ranking
/// (`obs::knn_rank`) runs on them too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Simd {
    /// No lanes: the scalar code.
    Scalar,
    /// Four f64 lanes.
    Avx2,
    /// Eight f64 lanes, with masks.
    Avx512,
}

impl Default for Simd {
    /// The widest route this CPU runs.
    fn default() -> Self {
        Self::best()
    }
}

impl Simd {
    /// The widest route this CPU runs.
    pub fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::sim::spatial_lanes::avx512_available() {
                return Self::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Self::Avx2;
            }
        }
        Self::Scalar
    }

    /// Every route this CPU runs, the scalar one first.
    #[cfg(test)]
    pub fn all() -> Vec<Self> {
        let best = Self::best();
        [Self::Scalar, Self::Avx2, Self::Avx512]
            .into_iter()
            .filter(|&r| r as u8 <= best as u8)
            .collect()
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;
    use std::mem::{offset_of, size_of};

    use super::super::lanes::{kinematics, positions};
    use super::{DECLINED, LaneConsts, Sightings};
    use crate::obs::NUM_SECTORS;
    use crate::sim::flight::Flight;
    use crate::sim::spatial::Pair;

    /// A pair's stride in u32s and f64s (gather indices).
    const PAIR_U32S: i32 = (size_of::<Pair>() / 4) as i32;
    const PAIR_F64S: i32 = (size_of::<Pair>() / 8) as i32;
    const _: () = assert!(size_of::<Pair>().is_multiple_of(8));
    // The full chunks load pairs whole: ids at 0 and 4, the distance at 8, 16 bytes.
    const _: () = assert!(
        offset_of!(Pair, i) == 0
            && offset_of!(Pair, j) == 4
            && offset_of!(Pair, d_m) == 8
            && size_of::<Pair>() == 16
    );

    /// Lanes where `a > b` (false for NaN, as the scalar comparison).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn gt(a: __m256d, b: __m256d) -> __m256d {
        _mm256_cmp_pd::<_CMP_GT_OQ>(a, b)
    }

    /// `(q - p).norm()` per lane: the squares summed x first, then the square root.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn dist(p: (__m256d, __m256d), q: (__m256d, __m256d)) -> __m256d {
        let (rx, ry) = (_mm256_sub_pd(q.0, p.0), _mm256_sub_pd(q.1, p.1));
        _mm256_sqrt_pd(_mm256_add_pd(_mm256_mul_pd(rx, rx), _mm256_mul_pd(ry, ry)))
    }

    /// The sector lanes of flights at `p` with velocity `v` and speed `sp` seeing flights
    /// at `q` at perceived distance `d`: `sector_of_offset` on each lane, the same
    /// operations in the same order, `DECLINED` where it declines.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn sectors(
        p: (__m256d, __m256d),
        v: (__m256d, __m256d),
        sp: __m256d,
        q: (__m256d, __m256d),
        d: __m256d,
        k: &LaneConsts,
    ) -> __m128i {
        // Aligned loads (the struct is 32-aligned, its fields 32 bytes), which the
        // compiler folds into the operations as memory operands.
        // SAFETY: an aligned read of four f64s.
        let ld = |a: &[f64; 4]| unsafe { _mm256_load_pd(a.as_ptr()) };
        let (rx, ry) = (_mm256_sub_pd(q.0, p.0), _mm256_sub_pd(q.1, p.1));
        let ahead = _mm256_add_pd(_mm256_mul_pd(rx, v.0), _mm256_mul_pd(ry, v.1));
        let right = _mm256_sub_pd(_mm256_mul_pd(rx, v.1), _mm256_mul_pd(ry, v.0));
        let m = _mm256_mul_pd(ld(&k.margin), _mm256_mul_pd(d, sp));
        let side = _mm256_andnot_pd(ld(&k.sign), right);
        let p15 = _mm256_sub_pd(
            _mm256_mul_pd(ld(&k.c15), side),
            _mm256_mul_pd(ld(&k.s15), ahead),
        );
        let p110 = _mm256_sub_pd(
            _mm256_mul_pd(ld(&k.c110), side),
            _mm256_mul_pd(ld(&k.s110), ahead),
        );
        let clear = _mm256_and_pd(
            gt(side, m),
            _mm256_and_pd(
                gt(_mm256_andnot_pd(ld(&k.sign), p15), m),
                gt(_mm256_andnot_pd(ld(&k.sign), p110), m),
            ),
        );
        let zero = _mm256_setzero_pd();
        let kk = _mm256_add_pd(
            _mm256_and_pd(gt(p15, zero), ld(&k.one)),
            _mm256_and_pd(gt(p110, zero), ld(&k.one)),
        );
        // right > 0 ? k : 5 - k, then DECLINED where not clear.
        let s = _mm256_blendv_pd(_mm256_sub_pd(ld(&k.five), kk), kk, gt(right, zero));
        _mm256_cvttpd_epi32(_mm256_blendv_pd(ld(&k.declined), s, clear))
    }

    /// Classifies the pairs of `pairs` four at a time into `out`, whose buffers the caller
    /// sized to `pairs.len()` rounded up to four (`d_i`, `d_j` only if `noisy`): the last
    /// chunk's spare lanes repeat its first pair, and their answers are past the end.
    /// Returns whether some sighting is `DECLINED`.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn classify(
        flights: &[Flight],
        seen: &[Flight],
        pairs: &[Pair],
        noisy: bool,
        out: &mut Sightings,
    ) -> bool {
        // One loop per noise setting: no test of it per chunk.
        // SAFETY: the caller's AVX2.
        unsafe {
            if noisy {
                classify_as::<true>(flights, seen, pairs, out)
            } else {
                classify_as::<false>(flights, seen, pairs, out)
            }
        }
    }

    /// `classify` with the noise setting `NOISY` fixed.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    unsafe fn classify_as<const NOISY: bool>(
        flights: &[Flight],
        seen: &[Flight],
        pairs: &[Pair],
        out: &mut Sightings,
    ) -> bool {
        let n = flights.len();
        let len = pairs.len();
        if len == 0 {
            return false;
        }
        let room = len.next_multiple_of(4);
        assert!(out.sec_i.len() >= room && out.sec_j.len() >= room);
        assert!(!NOISY || (out.d_i.len() >= room && out.d_j.len() >= room));
        // Ids are checked as i32 lanes against n - 1: n > 0, or that would wrap and let
        // any id through; `seen` is read by the same ids.
        assert!(n > 0 && n < i32::MAX as usize && seen.len() == n);
        // Opaque, so that the compiler reads the constants from where they are rather
        // than copying them per call.
        let k: &LaneConsts = std::hint::black_box(&out.consts);
        let outs = Outs {
            sec_i: out.sec_i.as_mut_ptr(),
            sec_j: out.sec_j.as_mut_ptr(),
            d_i: out.d_i.as_mut_ptr(),
            d_j: out.d_j.as_mut_ptr(),
        };
        let lim = _mm_set1_epi32(n as i32 - 1);
        let (fb, gb) = (flights.as_ptr(), seen.as_ptr());
        // The largest sector answered (spare lanes repeat a real pair): DECLINED is the
        // largest value, so it says whether any sighting was declined.
        let mut top_sector = _mm_setzero_si128();
        let full = len - len % 4;
        // The ids of four pairs, i lanes then j lanes, out of their pairs loaded as two
        // pairs a 128-bit half: [i0 j0 i2 j2 | i1 j1 i3 j3] once unpacked.
        let ids = _mm256_setr_epi32(0, 4, 2, 6, 1, 5, 3, 7);
        for c in (0..full).step_by(4) {
            // SAFETY: pairs[c..c + 4] are in bounds (c + 4 <= full <= len); the chunk's
            // bounds and stores as `chunk` asks.
            unsafe {
                let pb = pairs.as_ptr().add(c) as *const f64;
                let (a, b) = (_mm256_loadu_pd(pb), _mm256_loadu_pd(pb.add(4)));
                let d = _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_unpackhi_pd(a, b));
                let ij =
                    _mm256_permutevar8x32_epi32(_mm256_castpd_si256(_mm256_unpacklo_pd(a, b)), ids);
                let (vi, vj) = (
                    _mm256_castsi256_si128(ij),
                    _mm256_extracti128_si256::<1>(ij),
                );
                let top = chunk::<NOISY>(
                    fb,
                    gb,
                    (vi, vj),
                    super::ids_of(pairs, c, 4),
                    d,
                    lim,
                    k,
                    &outs,
                    c,
                );
                top_sector = _mm_max_epu32(top_sector, top);
            }
        }
        if full < len {
            let c = full;
            // Lanes past the end read pair c again (offset 0): in bounds, answers unread.
            let lanes = _mm_setr_epi32(0, 1, 2, 3);
            let live = _mm_cmpgt_epi32(_mm_set1_epi32((len - c) as i32), lanes);
            let step_u32 = _mm_setr_epi32(0, PAIR_U32S, 2 * PAIR_U32S, 3 * PAIR_U32S);
            let step_f64 = _mm_setr_epi32(0, PAIR_F64S, 2 * PAIR_F64S, 3 * PAIR_F64S);
            let (step_u32, step_f64) =
                (_mm_and_si128(step_u32, live), _mm_and_si128(step_f64, live));
            // SAFETY: the live lanes gather pairs[c..len], the others pairs[c]; the
            // chunk's bounds and stores as `chunk` asks.
            unsafe {
                let pb = pairs.as_ptr().add(c) as *const u8;
                let vi =
                    _mm_i32gather_epi32::<4>(pb.add(offset_of!(Pair, i)) as *const i32, step_u32);
                let vj =
                    _mm_i32gather_epi32::<4>(pb.add(offset_of!(Pair, j)) as *const i32, step_u32);
                let d =
                    _mm256_i32gather_pd::<8>(pb.add(offset_of!(Pair, d_m)) as *const f64, step_f64);
                let ids = super::ids_of(pairs, c, len - c);
                let top = chunk::<NOISY>(fb, gb, (vi, vj), ids, d, lim, k, &outs, c);
                top_sector = _mm_max_epu32(top_sector, top);
            }
        }
        let declined = _mm_cmpeq_epi32(top_sector, _mm_set1_epi32(DECLINED as i32));
        _mm_movemask_epi8(declined) != 0
    }

    /// Where `chunk` writes: `out`'s buffers (`d_i`, `d_j` only if noisy).
    struct Outs {
        sec_i: *mut u32,
        sec_j: *mut u32,
        d_i: *mut f64,
        d_j: *mut f64,
    }

    /// One chunk of four pairs (ids `vi`, `vj` in lanes and `ids_i`, `ids_j` in memory,
    /// the same; distances `d`) classified into `out` at `c`; the largest sector of its
    /// lanes.
    ///
    /// # Safety
    /// `fb`, `gb` start slices of `lim + 1` flights, and `out`'s buffers (`d_i`, `d_j`
    /// if `NOISY`) hold at least `c + 4` lanes; `(ids_i, ids_j)` are the lanes of
    /// `(vi, vj)`. Ids past `lim` panic before any read.
    #[target_feature(enable = "avx2")]
    #[inline]
    #[allow(clippy::too_many_arguments)]
    unsafe fn chunk<const NOISY: bool>(
        fb: *const Flight,
        gb: *const Flight,
        (vi, vj): (__m128i, __m128i),
        (ids_i, ids_j): ([u32; 4], [u32; 4]),
        d: __m256d,
        lim: __m128i,
        k: &LaneConsts,
        out: &Outs,
        c: usize,
    ) -> __m128i {
        let sectors_n = _mm_set1_epi32(NUM_SECTORS as i32);
        // Unsigned max against n - 1: every id below n, or a panic before a read.
        let top = _mm_max_epu32(_mm_max_epu32(vi, vj), lim);
        assert!(
            _mm_movemask_epi8(_mm_cmpeq_epi32(top, lim)) == 0xFFFF,
            "pair of a flight out of range"
        );
        debug_assert!({
            let mut lanes = [[0u32; 4]; 2];
            // SAFETY: two stores of four u32s.
            unsafe {
                _mm_storeu_si128(lanes[0].as_mut_ptr() as *mut __m128i, vi);
                _mm_storeu_si128(lanes[1].as_mut_ptr() as *mut __m128i, vj);
            }
            lanes == [ids_i, ids_j]
        });
        // SAFETY: every id is at most `lim` (just checked, and the ids in memory are the
        // lanes'); the stores land in `out`'s buffers of at least `c + 4` lanes (the
        // caller's).
        unsafe {
            let at = |base: *const Flight, ids: &[u32; 4]| ids.map(|i| base.add(i as usize));
            let (fi, fj) = (at(fb, &ids_i), at(fb, &ids_j));
            let [xi, yi, vxi, vyi, spi, _] = kinematics(fi);
            let [xj, yj, vxj, vyj, spj, _] = kinematics(fj);
            let (pi, pj) = ((xi, yi), (xj, yj));
            let (vel_i, vel_j) = ((vxi, vyi), (vxj, vyj));
            let (si, sj, di, dj) = if NOISY {
                let (gi, gj) = (positions(at(gb, &ids_i)), positions(at(gb, &ids_j)));
                let (di, dj) = (dist(pi, gj), dist(pj, gi));
                _mm256_storeu_pd(out.d_i.add(c), di);
                _mm256_storeu_pd(out.d_j.add(c), dj);
                (gi, gj, di, dj)
            } else {
                (pi, pj, d, d)
            };
            let ci = sectors(pi, vel_i, spi, sj, di, k);
            let cj = sectors(pj, vel_j, spj, si, dj, k);
            // The slots, `slot` on each lane.
            let (slot_i, slot_j) = (
                _mm_add_epi32(_mm_mullo_epi32(vi, sectors_n), ci),
                _mm_add_epi32(_mm_mullo_epi32(vj, sectors_n), cj),
            );
            _mm_storeu_si128(out.sec_i.add(c) as *mut __m128i, slot_i);
            _mm_storeu_si128(out.sec_j.add(c) as *mut __m128i, slot_j);
            _mm_max_epu32(ci, cj)
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::super::lanes::{kinematics8, positions8};
    use super::{DECLINED, Sightings};
    use crate::obs::{NUM_SECTORS, OFFSET_MARGIN, boundary_sin_cos};
    use crate::sim::flight::Flight;
    use crate::sim::spatial::Pair;

    /// Lanes where `a > b` (false for NaN, as the scalar comparison).
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn gt(a: __m512d, b: __m512d) -> __mmask8 {
        _mm512_cmp_pd_mask::<_CMP_GT_OQ>(a, b)
    }

    /// `(q - p).norm()` per lane: the squares summed x first, then the square root.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn dist(p: (__m512d, __m512d), q: (__m512d, __m512d)) -> __m512d {
        let (rx, ry) = (_mm512_sub_pd(q.0, p.0), _mm512_sub_pd(q.1, p.1));
        _mm512_sqrt_pd(_mm512_add_pd(_mm512_mul_pd(rx, rx), _mm512_mul_pd(ry, ry)))
    }

    /// `avx2::sectors` on eight lanes: `sector_of_offset` on each, the same operations
    /// in the same order, `DECLINED` where it declines.
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn sectors(
        p: (__m512d, __m512d),
        v: (__m512d, __m512d),
        sp: __m512d,
        q: (__m512d, __m512d),
        d: __m512d,
    ) -> __m256i {
        let k = _mm512_set1_pd;
        let [(s15, c15), (s110, c110)] = boundary_sin_cos();
        let sign = k(-0.0);
        let (rx, ry) = (_mm512_sub_pd(q.0, p.0), _mm512_sub_pd(q.1, p.1));
        let ahead = _mm512_add_pd(_mm512_mul_pd(rx, v.0), _mm512_mul_pd(ry, v.1));
        let right = _mm512_sub_pd(_mm512_mul_pd(rx, v.1), _mm512_mul_pd(ry, v.0));
        let m = _mm512_mul_pd(k(OFFSET_MARGIN), _mm512_mul_pd(d, sp));
        let side = _mm512_andnot_pd(sign, right);
        let p15 = _mm512_sub_pd(_mm512_mul_pd(k(c15), side), _mm512_mul_pd(k(s15), ahead));
        let p110 = _mm512_sub_pd(_mm512_mul_pd(k(c110), side), _mm512_mul_pd(k(s110), ahead));
        let clear =
            gt(side, m) & gt(_mm512_andnot_pd(sign, p15), m) & gt(_mm512_andnot_pd(sign, p110), m);
        let zero = _mm512_setzero_pd();
        let one = k(1.0);
        let kk = _mm512_add_pd(
            _mm512_maskz_mov_pd(gt(p15, zero), one),
            _mm512_maskz_mov_pd(gt(p110, zero), one),
        );
        // right > 0 ? k : 5 - k, then DECLINED where not clear.
        let s = _mm512_mask_blend_pd(gt(right, zero), _mm512_sub_pd(k(5.0), kk), kk);
        _mm512_cvttpd_epi32(_mm512_mask_blend_pd(clear, k(f64::from(DECLINED)), s))
    }

    /// `avx2::classify` eight pairs at a time: the spare lanes of the last chunk read
    /// flight 0 and are written past the end, and their answers count for nothing.
    ///
    /// # Safety
    /// The CPU has AVX-512 F, DQ and VL; `out`'s buffers hold `pairs.len()` rounded up
    /// to eight (`d_i`, `d_j` only if `noisy`).
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    pub(super) unsafe fn classify(
        flights: &[Flight],
        seen: &[Flight],
        pairs: &[Pair],
        noisy: bool,
        out: &mut Sightings,
    ) -> bool {
        // One loop per noise setting: no test of it per chunk.
        // SAFETY: the caller's features and buffers.
        unsafe {
            if noisy {
                classify_as::<true>(flights, seen, pairs, out)
            } else {
                classify_as::<false>(flights, seen, pairs, out)
            }
        }
    }

    /// `classify` with the noise setting `NOISY` fixed.
    ///
    /// # Safety
    /// As `classify`.
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    unsafe fn classify_as<const NOISY: bool>(
        flights: &[Flight],
        seen: &[Flight],
        pairs: &[Pair],
        out: &mut Sightings,
    ) -> bool {
        let n = flights.len();
        let len = pairs.len();
        if len == 0 {
            return false;
        }
        let room = len.next_multiple_of(8);
        assert!(out.sec_i.len() >= room && out.sec_j.len() >= room);
        assert!(!NOISY || (out.d_i.len() >= room && out.d_j.len() >= room));
        // Ids are checked as i32 lanes against n - 1: n > 0, or that would wrap and let
        // any id through; `seen` is read by the same ids.
        assert!(n > 0 && n < i32::MAX as usize && seen.len() == n);
        let lim = _mm256_set1_epi32(n as i32 - 1);
        let sectors_n = _mm256_set1_epi32(NUM_SECTORS as i32);
        let (fb, gb) = (flights.as_ptr(), seen.as_ptr());
        let idx = |[a, b, c, d, e, f, g, h]: [i64; 8]| _mm512_setr_epi64(a, b, c, d, e, f, g, h);
        let (even, odd) = (
            idx([0, 2, 4, 6, 8, 10, 12, 14]),
            idx([1, 3, 5, 7, 9, 11, 13, 15]),
        );
        // The largest sector answered by a live lane: DECLINED is the largest value, so
        // it says whether any sighting was declined.
        let mut top_sector = _mm256_setzero_si256();
        let pb = pairs.as_ptr() as *const f64;
        for c in (0..len).step_by(8) {
            let live_n = (len - c).min(8);
            // Two f64 words a pair (ids, distance); the spare lanes load zeros: flight 0.
            let words = |h: usize| {
                let left = (2 * live_n).saturating_sub(8 * h).min(8);
                let mask = ((1u32 << left) - 1) as __mmask8;
                // SAFETY: the mask covers words of pairs c..len only.
                unsafe { _mm512_maskz_loadu_pd(mask, pb.add(2 * c + 8 * h)) }
            };
            let (a, b) = (words(0), words(1));
            let d = _mm512_permutex2var_pd(a, odd, b);
            let ij = _mm512_castpd_si512(_mm512_permutex2var_pd(a, even, b));
            let vi = _mm512_cvtepi64_epi32(ij);
            let vj = _mm512_cvtepi64_epi32(_mm512_srli_epi64::<32>(ij));
            // Unsigned max against n - 1: every id below n, or a panic before a read.
            let top = _mm256_max_epu32(_mm256_max_epu32(vi, vj), lim);
            assert!(
                _mm256_movemask_epi8(_mm256_cmpeq_epi32(top, lim)) == -1,
                "pair of a flight out of range"
            );
            // The ids again, read from the pairs.
            let (ids_i, ids_j) = super::ids_of::<8>(pairs, c, live_n);
            // SAFETY: every id is at most `lim` (just checked: the live lanes' are these,
            // the spare lanes' pair c's); the stores land in `out`'s buffers of `room`
            // >= c + 8 lanes (asserted above).
            unsafe {
                let at = |base: *const Flight, ids: &[u32; 8]| ids.map(|i| base.add(i as usize));
                let [xi, yi, vxi, vyi, spi, _] = kinematics8(at(fb, &ids_i));
                let [xj, yj, vxj, vyj, spj, _] = kinematics8(at(fb, &ids_j));
                let (pi, pj) = ((xi, yi), (xj, yj));
                let (si, sj, di, dj) = if NOISY {
                    let (gi, gj) = (positions8(at(gb, &ids_i)), positions8(at(gb, &ids_j)));
                    let (di, dj) = (dist(pi, gj), dist(pj, gi));
                    _mm512_storeu_pd(out.d_i.as_mut_ptr().add(c), di);
                    _mm512_storeu_pd(out.d_j.as_mut_ptr().add(c), dj);
                    (gi, gj, di, dj)
                } else {
                    (pi, pj, d, d)
                };
                let ci = sectors(pi, (vxi, vyi), spi, sj, di);
                let cj = sectors(pj, (vxj, vyj), spj, si, dj);
                // The slots, `slot` on each lane.
                let slot_i = _mm256_add_epi32(_mm256_mullo_epi32(vi, sectors_n), ci);
                let slot_j = _mm256_add_epi32(_mm256_mullo_epi32(vj, sectors_n), cj);
                _mm256_storeu_si256(out.sec_i.as_mut_ptr().add(c) as *mut __m256i, slot_i);
                _mm256_storeu_si256(out.sec_j.as_mut_ptr().add(c) as *mut __m256i, slot_j);
                let live = ((1u32 << live_n) - 1) as __mmask8;
                let top = _mm256_maskz_mov_epi32(live, _mm256_max_epu32(ci, cj));
                top_sector = _mm256_max_epu32(top_sector, top);
            }
        }
        let declined = _mm256_cmpeq_epi32(top_sector, _mm256_set1_epi32(DECLINED as i32));
        _mm256_movemask_epi8(declined) != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec2;
    use rand::{Rng, SeedableRng};

    use crate::test_util::active_flight as flight;

    /// The AVX2 lanes give the scalar route's sectors and perceived distances bit for bit,
    /// on random traffic with offsets placed on and near the sector boundaries, with and
    /// without noise and for pair counts that leave a scalar remainder.
    #[test]
    fn simd_sightings_match_scalar() {
        let routes = Simd::all();
        if routes.len() == 1 {
            eprintln!("no AVX2 on this CPU: the scalar route is the only one");
            return;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut declined = 0;
        for round in 0..400 {
            let n = rng.random_range(2..60usize);
            let mut flights: Vec<Flight> = (0..n)
                .map(|_| {
                    let p = Vec2::new(rng.random_range(-1e5..1e5), rng.random_range(-1e5..1e5));
                    let track = rng.random_range(0.0..std::f64::consts::TAU);
                    flight(p, track, rng.random_range(100.0..260.0))
                })
                .collect();
            // Some flights placed exactly on a boundary, dead ahead or on top of another.
            for k in 1..n {
                if rng.random_range(0..4) == 0 {
                    let o = flights[k - 1];
                    let b = [0.0, 15.0, 110.0, 180.0, -15.0, -110.0][rng.random_range(0..6)];
                    let dir = o.track_rad + f64::to_radians(b) + rng.random_range(-1e-7..1e-7);
                    let dist = if rng.random_range(0..10) == 0 {
                        0.0
                    } else {
                        3e4
                    };
                    flights[k].pos = o.pos + Vec2::from_compass(dir) * dist;
                }
            }
            let seen: Vec<Flight> = flights
                .iter()
                .map(|f| Flight {
                    pos: f.pos + Vec2::new(rng.random_range(-500.0..500.0), 0.0),
                    ..*f
                })
                .collect();
            let mut pairs = Vec::new();
            for i in 0..n as u32 {
                for j in i + 1..n as u32 {
                    if rng.random_range(0..3) == 0 {
                        let d = (flights[i as usize].pos - flights[j as usize].pos).norm();
                        pairs.push(Pair { i, j, d_m: d });
                    }
                }
            }
            let noisy = round % 2 == 1;
            let seen = if noisy { &seen[..] } else { &flights[..] };
            let mut b = Sightings::default();
            b.classify_with(&flights, seen, &pairs, noisy, Simd::Scalar);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let mut a = Sightings::default();
            for &route in &routes[1..] {
                a.classify_with(&flights, seen, &pairs, noisy, route);
                assert_eq!(a.sec_i, b.sec_i, "{route:?}");
                assert_eq!(a.sec_j, b.sec_j, "{route:?}");
                assert_eq!(a.declined, b.declined, "{route:?}");
                assert_eq!(bits(&a.d_i), bits(&b.d_i), "{route:?}");
                assert_eq!(bits(&a.d_j), bits(&b.d_j), "{route:?}");
            }
            let declined_at = |k: usize| a.sec_i[k] == slot(pairs[k].i, DECLINED);
            declined += (0..pairs.len()).filter(|&k| declined_at(k)).count();
        }
        assert!(declined > 0, "the boundary cases were exercised");
    }
}
