//! Each acting flight's bearing to its target and the reward's `on_track`, eight flights
//! at a time: in the thesis scenario this was a fifth of a step, one scalar
//! `atan2_approx` a flight whose two divisions and polynomial chains waited on each other
//! flight after flight. `bearings` runs `observe::bearing_fast` on AVX-512 lanes, or
//! AVX2's (the widest the CPU has, `Simd`), the same IEEE operations in the same order,
//! and marks `UNSURE` every flight that `bearing_fast` declines, which the reward then
//! takes by libm's atan2 as before.

use super::observe::bearing_fast;
use super::sightings::Simd;
use crate::sim::flight::Flight;

/// `on_track` of a flight whose track is off its bearing to the target.
pub(super) const OFF: u8 = 0;
/// `on_track` of a flight whose track is on its bearing to the target.
pub(super) const ON: u8 = 1;
/// `on_track` of a flight `bearing_fast` declines: the caller takes `bearing_rad`.
pub(super) const UNSURE: u8 = 2;

/// For each flight of `ids`, its bearing to its target into `bearing_rad[id]` and
/// whether its track is within `tol_rad` of it into `on_track[id]` (`OFF`, `ON`, or
/// `UNSURE`, where `bearing_rad[id]` is not to be read), on the lanes of `simd`, a route
/// `Simd::best` or `Simd::all` gave (tests compare the routes). `tol_rad` must pass
/// `bearing_fast_tol_ok`.
pub(super) fn bearings(
    flights: &[Flight],
    ids: &[u32],
    tol_rad: f64,
    simd: Simd,
    bearing_rad: &mut [f64],
    on_track: &mut [u8],
) {
    #[cfg(target_arch = "x86_64")]
    if !ids.is_empty() {
        match simd {
            // SAFETY: `Simd::best` gives each route only where the CPU has its features
            // (tests take a route only on such a CPU); the kernels read and write by
            // bounds-checked indices.
            Simd::Avx512 => {
                return unsafe { avx512::bearings(flights, ids, tol_rad, bearing_rad, on_track) };
            }
            Simd::Avx2 => {
                return unsafe { avx2::bearings(flights, ids, tol_rad, bearing_rad, on_track) };
            }
            Simd::Scalar => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = simd;
    for &id in ids {
        let i = id as usize;
        (bearing_rad[i], on_track[i]) = match bearing_fast(&flights[i], tol_rad) {
            Some((b, on)) => (b, if on { ON } else { OFF }),
            None => (0.0, UNSURE),
        };
    }
}

/// Writes the lanes' answers for the live lanes of a chunk: `sure` lane by lane, the
/// bearing and `on`, else `UNSURE`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn scatter<const N: usize>(
    id: &[&u32; N],
    live_n: usize,
    (b, sure, on): ([f64; N], u32, u32),
    bearing_rad: &mut [f64],
    on_track: &mut [u8],
) {
    for l in 0..live_n {
        let i = *id[l] as usize;
        bearing_rad[i] = b[l];
        on_track[i] = match (sure & (1 << l) != 0, on & (1 << l) != 0) {
            (true, true) => ON,
            (true, false) => OFF,
            (false, _) => UNSURE,
        };
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::super::lanes::{atan2_approx4, chunk, flag4, kinematics, ptrs, targets};
    use super::scatter;
    use crate::sim::env::observe::THETA_TOL_RAD;
    use crate::sim::flight::Flight;
    use std::arch::x86_64::*;
    use std::f64::consts::{PI, TAU};

    /// `|wrap_pi(track - x)| < tol` per lane, `units::wrap_pi`'s operations for a
    /// difference inside (-2pi, 2pi) (the lanes the caller keeps), as an all-ones mask.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn on(track: __m256d, x: __m256d, tol: __m256d) -> __m256d {
        let k = _mm256_set1_pd;
        let d = _mm256_sub_pd(track, x);
        // wrap_2pi: +2pi below zero, and 0 where that rounds up to 2pi.
        let neg = _mm256_cmp_pd::<_CMP_LT_OQ>(d, _mm256_setzero_pd());
        let w = _mm256_blendv_pd(d, _mm256_add_pd(d, k(TAU)), neg);
        let w = _mm256_andnot_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(w, k(TAU)), w);
        // wrap_pi: -2pi above pi.
        let w = _mm256_blendv_pd(
            w,
            _mm256_sub_pd(w, k(TAU)),
            _mm256_cmp_pd::<_CMP_GT_OQ>(w, k(PI)),
        );
        _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_andnot_pd(k(-0.0), w), tol)
    }

    /// `super::bearings` four flights at a time; the spare lanes of the last chunk
    /// repeat its first flight and write nothing.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn bearings(
        flights: &[Flight],
        ids: &[u32],
        tol_rad: f64,
        bearing_rad: &mut [f64],
        on_track: &mut [u8],
    ) {
        let k = _mm256_set1_pd;
        let tol = k(tol_rad);
        for c in (0..ids.len()).step_by(4) {
            let live_n = (ids.len() - c).min(4);
            let id: [&u32; 4] = chunk(ids, c, live_n);
            let p = ptrs(flights, |l| *id[l]);
            // SAFETY: pointers to flights of the slice.
            let (f, (tx, ty)) = unsafe { (kinematics(p), targets(p)) };
            // bearing_fast's `f.target - f.pos`.
            let (rx, ry, tr) = (_mm256_sub_pd(tx, f[0]), _mm256_sub_pd(ty, f[1]), f[5]);
            let a = atan2_approx4(rx, ry);
            let b = _mm256_add_pd(
                a,
                _mm256_mul_pd(
                    k(TAU),
                    flag4(_mm256_cmp_pd::<_CMP_LT_OQ>(a, _mm256_setzero_pd())),
                ),
            );
            let (lo, hi) = (
                _mm256_sub_pd(b, k(THETA_TOL_RAD)),
                _mm256_add_pd(b, k(THETA_TOL_RAD)),
            );
            let (on_lo, on_hi) = (on(tr, lo, tol), on(tr, hi, tol));
            let inside = _mm256_and_pd(
                _mm256_and_pd(
                    _mm256_cmp_pd::<_CMP_GT_OQ>(lo, k(1e-9)),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(hi, k(TAU - 1e-9)),
                ),
                _mm256_and_pd(
                    _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_setzero_pd(), tr),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(tr, k(TAU)),
                ),
            );
            let same_f32 = _mm_movemask_ps(_mm_cmpeq_ps(_mm256_cvtpd_ps(lo), _mm256_cvtpd_ps(hi)));
            let agree = !(_mm256_movemask_pd(on_lo) ^ _mm256_movemask_pd(on_hi));
            let sure = (_mm256_movemask_pd(inside) & same_f32 & agree) as u32;
            let mut bs = [0f64; 4];
            // SAFETY: four f64s.
            unsafe { _mm256_storeu_pd(bs.as_mut_ptr(), b) };
            let on = _mm256_movemask_pd(on_lo) as u32;
            scatter(&id, live_n, (bs, sure, on), bearing_rad, on_track);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::super::lanes::{atan2_approx8, chunk, flag8, kinematics8, ptrs, targets8};
    use super::scatter;
    use crate::sim::env::observe::THETA_TOL_RAD;
    use crate::sim::flight::Flight;
    use std::arch::x86_64::*;
    use std::f64::consts::{PI, TAU};

    /// `avx2::on` on eight lanes, masks where it blends.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn on(track: __m512d, x: __m512d, tol: __m512d) -> __mmask8 {
        let k = _mm512_set1_pd;
        let d = _mm512_sub_pd(track, x);
        let neg = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d, _mm512_setzero_pd());
        let w = _mm512_mask_add_pd(d, neg, d, k(TAU));
        let w = _mm512_mask_mov_pd(
            w,
            _mm512_cmp_pd_mask::<_CMP_GE_OQ>(w, k(TAU)),
            _mm512_setzero_pd(),
        );
        let w = _mm512_mask_sub_pd(w, _mm512_cmp_pd_mask::<_CMP_GT_OQ>(w, k(PI)), w, k(TAU));
        _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(w), tol)
    }

    /// `avx2::bearings` eight flights at a time.
    ///
    /// # Safety
    /// The CPU has AVX-512 F, DQ and VL.
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    pub(super) unsafe fn bearings(
        flights: &[Flight],
        ids: &[u32],
        tol_rad: f64,
        bearing_rad: &mut [f64],
        on_track: &mut [u8],
    ) {
        let k = _mm512_set1_pd;
        let tol = k(tol_rad);
        for c in (0..ids.len()).step_by(8) {
            let live_n = (ids.len() - c).min(8);
            let id: [&u32; 8] = chunk(ids, c, live_n);
            let p = ptrs(flights, |l| *id[l]);
            // SAFETY: pointers to flights of the slice.
            let (f, (tx, ty)) = unsafe { (kinematics8(p), targets8(p)) };
            let (rx, ry, tr) = (_mm512_sub_pd(tx, f[0]), _mm512_sub_pd(ty, f[1]), f[5]);
            let a = atan2_approx8(rx, ry);
            let neg = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(a, _mm512_setzero_pd());
            let b = _mm512_add_pd(a, _mm512_mul_pd(k(TAU), flag8(neg)));
            let (lo, hi) = (
                _mm512_sub_pd(b, k(THETA_TOL_RAD)),
                _mm512_add_pd(b, k(THETA_TOL_RAD)),
            );
            let (on_lo, on_hi) = (on(tr, lo, tol), on(tr, hi, tol));
            let inside = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(lo, k(1e-9))
                & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(hi, k(TAU - 1e-9))
                & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_setzero_pd(), tr)
                & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(tr, k(TAU));
            let same_f32 =
                _mm256_cmp_ps_mask::<_CMP_EQ_OQ>(_mm512_cvtpd_ps(lo), _mm512_cvtpd_ps(hi));
            let sure = u32::from(inside & same_f32 & !(on_lo ^ on_hi));
            let mut bs = [0f64; 8];
            // SAFETY: eight f64s.
            unsafe { _mm512_storeu_pd(bs.as_mut_ptr(), b) };
            scatter(
                &id,
                live_n,
                (bs, sure, u32::from(on_lo)),
                bearing_rad,
                on_track,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Vec2, bearing_rad};
    use crate::units::{wrap_2pi, wrap_pi};
    use rand::{Rng, SeedableRng};
    use std::f64::consts::{PI, TAU};

    /// Every route gives the scalar route's answers bit for bit, and every sure answer is
    /// the exact bearing's f32 and `on_track`: random flights, flights flying direct, on
    /// the tolerance's edges, astern of their target, bearings by north (the wrap at 0 /
    /// 2pi), tracks at 0 and just under 2pi, a flight on its target, chunks with spare
    /// lanes and ids out of order.
    #[test]
    fn lanes_match_bearing_fast() {
        let routes = Simd::all();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(43);
        let (mut sure, mut unsure) = (0u32, 0u32);
        for round in 0..4000 {
            let tol = [1.0f64, 5.0, 0.01, 179.0][round % 4].to_radians();
            let n = rng.random_range(1..30usize);
            // Whether each flight is in general position: a random direction and track.
            let mut general = vec![false; n];
            let flights: Vec<Flight> = (0..n)
                .map(|k| {
                    let pos = Vec2::new(rng.random_range(-3e5..3e5), rng.random_range(-3e5..3e5));
                    let dir = match k % 5 {
                        0 => 0.0,
                        1 => PI,
                        _ => rng.random_range(0.0..TAU),
                    } + rng.random_range(-1e-9..1e-9) * f64::from(u8::from(k % 3 == 0));
                    let d = 10f64.powf(rng.random_range(0.0..5.5));
                    let target = if k % 23 == 7 {
                        pos
                    } else {
                        pos + Vec2::from_compass(dir) * d
                    };
                    let exact = bearing_rad(pos, target);
                    let pick = rng.random_range(0..7);
                    general[k] = k % 5 >= 2 && k % 3 != 0 && k % 23 != 7 && pick == 6;
                    let track = match pick {
                        0 => exact,
                        1 => wrap_2pi(exact + tol * (1.0 + rng.random_range(-1e-12..1e-12))),
                        2 => wrap_2pi(exact - tol + rng.random_range(-1e-13..1e-13)),
                        3 => wrap_2pi(exact + PI),
                        4 => 0.0,
                        5 => TAU.next_down(),
                        _ => rng.random_range(0.0..TAU),
                    };
                    let mut f = crate::test_util::active_flight(pos, track, 230.0);
                    f.target = target;
                    f
                })
                .collect();
            let mut ids: Vec<u32> = (0..n as u32).filter(|_| rng.random_bool(0.8)).collect();
            if round % 2 == 1 {
                ids.reverse();
            }
            let run = |simd: Simd| {
                let (mut b, mut on) = (vec![-1.0; n], vec![9u8; n]);
                bearings(&flights, &ids, tol, simd, &mut b, &mut on);
                (b, on)
            };
            let (want_b, want_on) = run(Simd::Scalar);
            for &route in &routes[1..] {
                let (b, on) = run(route);
                for &i in &ids {
                    let i = i as usize;
                    assert_eq!(on[i], want_on[i], "{route:?} flight {i}: {:?}", flights[i]);
                    if on[i] != UNSURE {
                        assert_eq!(b[i].to_bits(), want_b[i].to_bits(), "{route:?} flight {i}");
                    }
                }
            }
            for i in 0..n {
                let listed = ids.contains(&(i as u32));
                assert_eq!(
                    want_on[i] == 9,
                    !listed,
                    "only the listed flights are written"
                );
                if !listed {
                    continue;
                }
                let f = &flights[i];
                if want_on[i] == UNSURE {
                    unsure += u32::from(general[i]);
                    continue;
                }
                sure += u32::from(general[i]);
                let exact = bearing_rad(f.pos, f.target);
                assert_eq!(want_b[i] as f32, exact as f32, "{f:?}");
                let exact_on = wrap_pi(f.track_rad - exact).abs() < tol;
                assert_eq!(want_on[i] == ON, exact_on, "{f:?} tol {tol}");
            }
        }
        // In general position the exact route is the exception (near f32 midpoints); on
        // the edges it is the rule.
        assert!(unsure * 50 < sure, "{unsure} unsure, {sure} sure");
    }

    /// Every route refuses an id past the flights.
    #[test]
    fn every_route_refuses_a_flight_out_of_range() {
        let flights: Vec<Flight> = (0..3)
            .map(|k| crate::test_util::active_flight(Vec2::new(f64::from(k), 0.0), 1.0, 200.0))
            .collect();
        for route in Simd::all() {
            for bad in [3u32, 40, u32::MAX] {
                let ids = [0, 1, 2, 0, bad, 1, 2, 0, 1];
                let (mut b, mut on) = (vec![0.0; 3], vec![UNSURE; 3]);
                let refused = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    bearings(&flights, &ids, 0.1, route, &mut b, &mut on)
                }));
                assert!(refused.is_err(), "{route:?} let {bad} through");
            }
        }
    }
}
