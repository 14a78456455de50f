//! The observation rows of filled sectors, eight or four at a time: at realistic-50 a flight has
//! about 4.4 of them a step, each an approximate atan2, a closest approach and five f32
//! conversions, and none depends on another. `observe` lists them as it walks the
//! sectors; `fill` then writes them through AVX-512 lanes, or AVX2's (the widest the CPU
//! has, `Simd`), doing the same IEEE operations in the same order as `fill_one`, and hands `fill_one` every lane
//! whose bits the lanes cannot vouch for (theta near an f32 rounding boundary or +-pi,
//! as `theta_fast` declines, or a time to closest approach of zero or NaN, where
//! `f64::max`'s choice between signed zeros is not the lanes' to copy).

use super::observe::{theta_fast, theta_rad};
use super::sightings::Simd;
use crate::obs::{ObsScales, SECTOR_FEATURES, write_sector_row};
use crate::sim::flight::Flight;

/// One filled sector's row to write: the ownship, its closest intruder in the sector,
/// the perceived distance and where the row starts in the observation buffer.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub(super) struct FilledRow {
    /// Perceived distance, m.
    pub d_m: f64,
    /// The ownship's index.
    pub own: u32,
    /// The intruder's index.
    pub intr: u32,
    /// Offset of the row's first feature in the observation buffer.
    pub off: u32,
}

/// Writes the row of `r`, `own` in `flights` seeing `r.intr` in `seen`: theta as the
/// expression a boundary case classifies with gives it, to the f32 the observation holds.
#[inline]
fn fill_one(flights: &[Flight], seen: &[Flight], sc: &ObsScales, r: &FilledRow, obs: &mut [f32]) {
    let (f, g) = (&flights[r.own as usize], &seen[r.intr as usize]);
    let theta = theta_fast(f, g.pos).unwrap_or_else(|| theta_rad(f, g.pos));
    let off = r.off as usize;
    write_sector_row(
        &mut obs[off..off + SECTOR_FEATURES],
        sc,
        g.pos - f.pos,
        g.vel - f.vel,
        theta,
        r.d_m,
        f.speed_mps,
        g.speed_mps,
    );
}

/// Writes every row of `rows` into `obs` (ownships in `flights`, intruders as perceived
/// in `seen`) on the lanes of `simd`, a route `Simd::best` or `Simd::all` gave (tests
/// compare the routes).
pub(super) fn fill(
    flights: &[Flight],
    seen: &[Flight],
    sc: &ObsScales,
    rows: &[FilledRow],
    obs: &mut [f32],
    simd: Simd,
) {
    // The lanes' time to closest approach takes min(t, cap) as a compare, which is
    // `f64::min` only for a positive cap (the configuration's is 300 s or so).
    #[cfg(target_arch = "x86_64")]
    if sc.tcpa_cap_s > 0.0 && !rows.is_empty() {
        match simd {
            // SAFETY: `Simd::best` gives each route only where the CPU has its features
            // (tests take a route only on such a CPU); the kernels index the flights
            // through their slices and write through bounds-checked slices.
            Simd::Avx512 => return unsafe { avx512::fill(flights, seen, sc, rows, obs) },
            Simd::Avx2 => return unsafe { avx2::fill(flights, seen, sc, rows, obs) },
            Simd::Scalar => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = simd;
    for r in rows {
        fill_one(flights, seen, sc, r, obs);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::super::lanes::{
        atan2_approx4 as atan2_approx, chunk, flag4 as flag, kinematics, ptrs,
    };
    use super::{FilledRow, fill_one};
    use crate::obs::{ObsScales, SECTOR_FEATURES};
    use crate::sim::env::observe::THETA_TOL_RAD;
    use crate::sim::flight::Flight;
    use std::arch::x86_64::*;
    use std::f64::consts::{PI, TAU};

    const _: () = assert!(
        SECTOR_FEATURES == 5,
        "fill writes rows as four features and one"
    );

    /// Writes `rows` four at a time; lanes the lanes cannot vouch for go to `fill_one`.
    /// The last chunk's spare lanes repeat its first row and write nothing.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn fill(
        flights: &[Flight],
        seen: &[Flight],
        sc: &ObsScales,
        rows: &[FilledRow],
        obs: &mut [f32],
    ) {
        let k = _mm256_set1_pd;
        let zero = _mm256_setzero_pd();
        let v_span = sc.v_max_mps - sc.v_min_mps;
        for c in (0..rows.len()).step_by(4) {
            let live_n = (rows.len() - c).min(4);
            let r: [&FilledRow; 4] = chunk(rows, c, live_n);
            let d = _mm256_setr_pd(r[0].d_m, r[1].d_m, r[2].d_m, r[3].d_m);
            // Indexed, so a row of a flight out of range panics before any read.
            let (own, intr) = (ptrs(flights, |l| r[l].own), ptrs(seen, |l| r[l].intr));
            // SAFETY: pointers to flights of the two slices.
            let (f, g) = unsafe { (kinematics(own), kinematics(intr)) };
            let (rx, ry) = (_mm256_sub_pd(g[0], f[0]), _mm256_sub_pd(g[1], f[1]));
            // theta_fast: the approximate bearing less the track, wrapped by a product.
            let t = _mm256_sub_pd(atan2_approx(rx, ry), f[5]);
            let wrap = flag(_mm256_cmp_pd::<_CMP_LE_OQ>(t, k(-PI)));
            let t = _mm256_add_pd(t, _mm256_mul_pd(k(TAU), wrap));
            let same = _mm_cmpeq_ps(
                _mm256_cvtpd_ps(_mm256_sub_pd(t, k(THETA_TOL_RAD))),
                _mm256_cvtpd_ps(_mm256_add_pd(t, k(THETA_TOL_RAD))),
            );
            let abs_t = _mm256_andnot_pd(k(-0.0), t);
            let inside = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(abs_t, k(PI - 1e-9)),
                _mm256_and_pd(
                    _mm256_cmp_pd::<_CMP_LE_OQ>(zero, f[5]),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(f[5], k(TAU)),
                ),
            );
            // geometry::cpa on the relative velocity.
            let (wx, wy) = (_mm256_sub_pd(g[2], f[2]), _mm256_sub_pd(g[3], f[3]));
            let w2 = _mm256_add_pd(_mm256_mul_pd(wx, wx), _mm256_mul_pd(wy, wy));
            let dot = _mm256_add_pd(_mm256_mul_pd(rx, wx), _mm256_mul_pd(ry, wy));
            let x = _mm256_div_pd(_mm256_xor_pd(dot, k(-0.0)), w2);
            let tiny = _mm256_cmp_pd::<_CMP_LT_OQ>(w2, k(1e-6));
            let pos_x = _mm256_cmp_pd::<_CMP_GT_OQ>(x, zero);
            let neg_x = _mm256_cmp_pd::<_CMP_LT_OQ>(x, zero);
            // max(x, 0) for a nonzero x; +0 in formation.
            let tc = _mm256_andnot_pd(tiny, _mm256_and_pd(pos_x, x));
            let cap = k(sc.tcpa_cap_s);
            let tc = _mm256_blendv_pd(cap, tc, _mm256_cmp_pd::<_CMP_LT_OQ>(tc, cap));
            let ex = _mm256_add_pd(rx, _mm256_mul_pd(wx, tc));
            let ey = _mm256_add_pd(ry, _mm256_mul_pd(wy, tc));
            let d_cpa = _mm256_sqrt_pd(_mm256_add_pd(_mm256_mul_pd(ex, ex), _mm256_mul_pd(ey, ey)));
            let ok_t = _mm256_or_pd(tiny, _mm256_or_pd(pos_x, neg_x));
            let ok = _mm256_movemask_pd(_mm256_and_pd(inside, ok_t)) & _mm_movemask_ps(same);
            let v_r = _mm256_div_pd(
                _mm256_sub_pd(k(sc.v_max_mps), _mm256_sub_pd(f[4], g[4])),
                k(v_span),
            );
            let feats = [
                _mm256_cvtpd_ps(_mm256_div_pd(d_cpa, k(sc.d_min_m))),
                _mm256_cvtpd_ps(_mm256_div_pd(tc, k(60.0))),
                _mm256_cvtpd_ps(t),
                _mm256_cvtpd_ps(_mm256_div_pd(d, k(sc.d_min_m))),
                _mm256_cvtpd_ps(v_r),
            ];
            // Transposed to a row a lane: its first four features in one store, the fifth
            // beside them.
            let (t0, t1) = (
                _mm_unpacklo_ps(feats[0], feats[1]),
                _mm_unpacklo_ps(feats[2], feats[3]),
            );
            let (t2, t3) = (
                _mm_unpackhi_ps(feats[0], feats[1]),
                _mm_unpackhi_ps(feats[2], feats[3]),
            );
            let by_lane = [
                _mm_movelh_ps(t0, t1),
                _mm_movehl_ps(t1, t0),
                _mm_movelh_ps(t2, t3),
                _mm_movehl_ps(t3, t2),
            ];
            let mut fifth = [0f32; 4];
            // SAFETY: `fifth` holds four f32s.
            unsafe { _mm_storeu_ps(fifth.as_mut_ptr(), feats[4]) };
            for (l, r) in rows[c..c + live_n].iter().enumerate() {
                if ok & (1 << l) == 0 {
                    fill_one(flights, seen, sc, r, obs);
                    continue;
                }
                let off = r.off as usize;
                let out = &mut obs[off..off + SECTOR_FEATURES];
                // SAFETY: `out` holds five f32s; the store writes the first four.
                unsafe { _mm_storeu_ps(out.as_mut_ptr(), by_lane[l]) };
                out[4] = fifth[l];
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::super::lanes::{
        atan2_approx8 as atan2_approx, chunk, flag8 as flag, kinematics8, ptrs,
    };
    use super::{FilledRow, fill_one};
    use crate::obs::{ObsScales, SECTOR_FEATURES};
    use crate::sim::env::observe::THETA_TOL_RAD;
    use crate::sim::flight::Flight;
    use std::arch::x86_64::*;
    use std::f64::consts::{PI, TAU};

    /// `avx2::fill` eight rows at a time, masks where it blends.
    ///
    /// # Safety
    /// The CPU has AVX-512 F, DQ and VL.
    #[target_feature(enable = "avx512f,avx512dq,avx512vl")]
    pub(super) unsafe fn fill(
        flights: &[Flight],
        seen: &[Flight],
        sc: &ObsScales,
        rows: &[FilledRow],
        obs: &mut [f32],
    ) {
        let k = _mm512_set1_pd;
        let zero = _mm512_setzero_pd();
        let v_span = sc.v_max_mps - sc.v_min_mps;
        for c in (0..rows.len()).step_by(8) {
            let live_n = (rows.len() - c).min(8);
            let r: [&FilledRow; 8] = chunk(rows, c, live_n);
            let d = _mm512_setr_pd(
                r[0].d_m, r[1].d_m, r[2].d_m, r[3].d_m, r[4].d_m, r[5].d_m, r[6].d_m, r[7].d_m,
            );
            // Indexed, so a row of a flight out of range panics before any read.
            let (own, intr) = (ptrs(flights, |l| r[l].own), ptrs(seen, |l| r[l].intr));
            // SAFETY: pointers to flights of the two slices.
            let (f, g) = unsafe { (kinematics8(own), kinematics8(intr)) };
            let (rx, ry) = (_mm512_sub_pd(g[0], f[0]), _mm512_sub_pd(g[1], f[1]));
            // theta_fast: the approximate bearing less the track, wrapped by a product.
            let t = _mm512_sub_pd(atan2_approx(rx, ry), f[5]);
            let wrap = flag(_mm512_cmp_pd_mask::<_CMP_LE_OQ>(t, k(-PI)));
            let t = _mm512_add_pd(t, _mm512_mul_pd(k(TAU), wrap));
            let same = _mm256_cmp_ps_mask::<_CMP_EQ_OQ>(
                _mm512_cvtpd_ps(_mm512_sub_pd(t, k(THETA_TOL_RAD))),
                _mm512_cvtpd_ps(_mm512_add_pd(t, k(THETA_TOL_RAD))),
            );
            let abs_t = _mm512_andnot_pd(k(-0.0), t);
            let inside = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(abs_t, k(PI - 1e-9))
                & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(zero, f[5])
                & _mm512_cmp_pd_mask::<_CMP_LT_OQ>(f[5], k(TAU));
            // geometry::cpa on the relative velocity.
            let (wx, wy) = (_mm512_sub_pd(g[2], f[2]), _mm512_sub_pd(g[3], f[3]));
            let w2 = _mm512_add_pd(_mm512_mul_pd(wx, wx), _mm512_mul_pd(wy, wy));
            let dot = _mm512_add_pd(_mm512_mul_pd(rx, wx), _mm512_mul_pd(ry, wy));
            let x = _mm512_div_pd(_mm512_xor_pd(dot, k(-0.0)), w2);
            let tiny = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(w2, k(1e-6));
            let pos_x = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(x, zero);
            let neg_x = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, zero);
            // max(x, 0) for a nonzero x; +0 in formation.
            let tc = _mm512_maskz_mov_pd(!tiny & pos_x, x);
            let cap = k(sc.tcpa_cap_s);
            let tc = _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(tc, cap), cap, tc);
            let ex = _mm512_add_pd(rx, _mm512_mul_pd(wx, tc));
            let ey = _mm512_add_pd(ry, _mm512_mul_pd(wy, tc));
            let d_cpa = _mm512_sqrt_pd(_mm512_add_pd(_mm512_mul_pd(ex, ex), _mm512_mul_pd(ey, ey)));
            let ok = inside & (tiny | pos_x | neg_x) & same;
            let v_r = _mm512_div_pd(
                _mm512_sub_pd(k(sc.v_max_mps), _mm512_sub_pd(f[4], g[4])),
                k(v_span),
            );
            let feats = [
                _mm512_cvtpd_ps(_mm512_div_pd(d_cpa, k(sc.d_min_m))),
                _mm512_cvtpd_ps(_mm512_div_pd(tc, k(60.0))),
                _mm512_cvtpd_ps(t),
                _mm512_cvtpd_ps(_mm512_div_pd(d, k(sc.d_min_m))),
                _mm512_cvtpd_ps(v_r),
            ];
            // Transposed to a row a 128-bit half (rows l and l + 4 in one vector): its
            // first four features in one store, the fifth beside them.
            let (t0, t1) = (
                _mm256_unpacklo_ps(feats[0], feats[1]),
                _mm256_unpacklo_ps(feats[2], feats[3]),
            );
            let (t2, t3) = (
                _mm256_unpackhi_ps(feats[0], feats[1]),
                _mm256_unpackhi_ps(feats[2], feats[3]),
            );
            let by_lane = [
                _mm256_shuffle_ps::<0x44>(t0, t1),
                _mm256_shuffle_ps::<0xEE>(t0, t1),
                _mm256_shuffle_ps::<0x44>(t2, t3),
                _mm256_shuffle_ps::<0xEE>(t2, t3),
            ];
            let mut fifth = [0f32; 8];
            // SAFETY: `fifth` holds eight f32s.
            unsafe { _mm256_storeu_ps(fifth.as_mut_ptr(), feats[4]) };
            for (l, r) in rows[c..c + live_n].iter().enumerate() {
                if ok & (1 << l) == 0 {
                    fill_one(flights, seen, sc, r, obs);
                    continue;
                }
                let off = r.off as usize;
                let out = &mut obs[off..off + SECTOR_FEATURES];
                let v = by_lane[l % 4];
                let row = if l < 4 {
                    _mm256_castps256_ps128(v)
                } else {
                    _mm256_extractf128_ps::<1>(v)
                };
                // SAFETY: `out` holds five f32s; the store writes the first four.
                unsafe { _mm_storeu_ps(out.as_mut_ptr(), row) };
                out[4] = fifth[l];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec2;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::{FRAC_PI_2, PI, TAU};

    use crate::test_util::active_flight as flight;

    /// Scales of a plausible configuration: 5 NM separation, 40 NM detection range.
    fn scales() -> ObsScales {
        ObsScales {
            d_min_m: 9260.0,
            d_det_m: 74080.0,
            v_min_mps: 100.0,
            v_max_mps: 260.0,
            tcpa_cap_s: 300.0,
        }
    }

    /// Every route's lanes write `fill_one`'s rows bit for bit: random traffic, and intruders
    /// dead ahead or astern (theta by 0 and +-pi), along the axes, on top of the ownship
    /// (atan2 of zero), in formation (no relative velocity), crossing square to the offset
    /// (a time to closest approach of -0) and closing fast (past the cap), tracks at 0 and
    /// just under 2pi, with and without noise and for row counts that leave spare lanes.
    #[test]
    fn simd_rows_match_scalar() {
        let routes = Simd::all();
        if routes.len() == 1 {
            eprintln!("no AVX2 on this CPU: the scalar route is the only one");
            return;
        }
        let sc = scales();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        for round in 0..3000 {
            let n = rng.random_range(1..40usize);
            let mut flights: Vec<Flight> = (0..n)
                .map(|_| {
                    let p = Vec2::new(rng.random_range(-1e5..1e5), rng.random_range(-1e5..1e5));
                    let track = match rng.random_range(0..6) {
                        0 => 0.0,
                        1 => TAU.next_down(),
                        _ => rng.random_range(0.0..TAU),
                    };
                    flight(p, track, rng.random_range(100.0..260.0))
                })
                .collect();
            for k in 1..n {
                let o = flights[k - 1];
                let d = 10f64.powf(rng.random_range(0.0..5.0));
                match rng.random_range(0..9) {
                    0 => flights[k].pos = o.pos + Vec2::from_compass(o.track_rad) * d,
                    1 => flights[k].pos = o.pos + Vec2::from_compass(o.track_rad + PI) * d,
                    2 => {
                        let axis = FRAC_PI_2 * f64::from(rng.random_range(0..4u8));
                        flights[k].pos = o.pos + Vec2::from_compass(axis) * d;
                    }
                    3 => flights[k].pos = o.pos,
                    4 => flights[k].vel = o.vel,
                    5 => {
                        // Offset along x, relative velocity along y: a dot product of 0.
                        flights[k].pos = o.pos + Vec2::new(d, 0.0);
                        flights[k].vel = o.vel + Vec2::new(0.0, rng.random_range(-50.0..50.0));
                    }
                    6 => flights[k].vel = o.vel * -1.0,
                    _ => {}
                }
            }
            let noisy = round % 2 == 1;
            let seen: Vec<Flight> = flights
                .iter()
                .map(|f| {
                    let e = Vec2::new(rng.random_range(-500.0..500.0), 0.0);
                    Flight {
                        pos: f.pos + e * f64::from(u8::from(noisy)),
                        ..*f
                    }
                })
                .collect();
            let m = rng.random_range(0..30usize);
            let rows: Vec<FilledRow> = (0..m)
                .map(|k| {
                    let (own, intr) = (rng.random_range(0..n), rng.random_range(0..n));
                    FilledRow {
                        d_m: (seen[intr].pos - flights[own].pos).norm(),
                        own: own as u32,
                        intr: intr as u32,
                        off: (k * SECTOR_FEATURES) as u32,
                    }
                })
                .collect();
            let mut want = vec![f32::NAN; m * SECTOR_FEATURES];
            fill(&flights, &seen, &sc, &rows, &mut want, Simd::Scalar);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            for &route in &routes[1..] {
                let mut got = vec![f32::NAN; m * SECTOR_FEATURES];
                fill(&flights, &seen, &sc, &rows, &mut got, route);
                assert_eq!(bits(&got), bits(&want), "round {round}, {route:?}");
            }
        }
    }

    /// Every route refuses a row naming a flight out of range, the ownship's or the
    /// intruder's.
    #[test]
    fn every_route_refuses_a_flight_out_of_range() {
        let sc = scales();
        let flights: Vec<Flight> = (0..3)
            .map(|k| flight(Vec2::new(1e4 * f64::from(k), 0.0), 1.0, 200.0))
            .collect();
        for route in Simd::all() {
            for (own, intr) in [(0, 3), (7, 1), (u32::MAX, 0)] {
                let row = |own, intr| FilledRow {
                    d_m: 1e4,
                    own,
                    intr,
                    off: 0,
                };
                let mut rows = vec![row(0, 1); 9];
                rows[4] = row(own, intr);
                let mut obs = vec![0.0; SECTOR_FEATURES];
                let refused = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    fill(&flights, &flights, &sc, &rows, &mut obs, route)
                }));
                assert!(refused.is_err(), "{route:?} let ({own}, {intr}) through");
            }
        }
    }
}
