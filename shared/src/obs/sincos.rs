//! sin and cos of an angle rounded to f32, as the observation stores them, without libm's
//! call where the answer can be vouched for: the knn rows take one pair a row and the
//! ownship row two, and libm's `sincos` was a quarter of a knn8 step.
//!
//! The answer must be the f32 of libm's own f64 result, bit for bit (the observation's
//! digests and every table made from them depend on it). [`sin_cos_f32`] computes sin and
//! cos in f64 to within [`OWN_ERR`] and takes libm's result to be within [`LIBM_ERR`] of
//! the true value (glibc documents under 1 ulp; [`LIBM_ERR`] allows 2, and |sin| <= 1 makes
//! an ulp at most 2^-53). Both then lie in `[s - D, s + D]` with `D` their sum, and since
//! rounding to f64 and then to f32 is monotone, when `s - D` and `s + D` round to the same
//! f32 libm's result rounds to it too. Otherwise (about one angle in ten million, and
//! angles within ~1e-7 rad of a nonzero multiple of pi/2, where the f32 grid is finer than
//! `D`) libm is asked. Near 0 itself, where the ownship's track errors sit (a flight flying
//! straight at its target has one of ~1e-16 rad) and where an intruder on the ownship's
//! own track puts its relative track, sin's band is relative instead ([`sin_band`]), so
//! those angles are answered too.

use std::f64::consts::FRAC_2_PI;

/// A bound on [`sin_cos_own`]'s absolute error, with room to spare: the reduction is
/// exact to ~1e-16 for |x| < 4.5 pi/2 (the subtraction of k pi/2's high part is exact by
/// Sterbenz's lemma, and k of three bits times 33 bits is exact), fdlibm's polynomials
/// are within 2^-58 of sin and cos on [-pi/4, pi/4], and their evaluation rounds a few
/// times at under 2^-53 each.
const OWN_ERR: f64 = 1.0 / (1u64 << 50) as f64;
/// What libm's sin and cos are allowed to be off by, absolute (2 ulp of a value <= 1).
const LIBM_ERR: f64 = 1.0 / (1u64 << 52) as f64;
/// The half-width of the interval around our value that must round to one f32.
const D: f64 = OWN_ERR + LIBM_ERR;
/// A bound on both errors relative to sin's value where x is not reduced (k = 0, |x| <=
/// pi/4, so r = x exactly): fdlibm's polynomial is within 2^-58 of sin r / r, its
/// evaluation rounds to under 2^-52 |s| in all (the cubic term is at most 0.103 |r| and
/// |s| >= 0.9 |r|), and libm's 2 ulp are at most 2^-51 |s| for a normal value; their sum is
/// under 2^-50, and this allows four times that.
const REL_ERR: f64 = 1.0 / (1u64 << 48) as f64;
/// Below this |sin| (but for 0) the relative band is not used (the ulps of subnormals are
/// not relative).
const REL_FLOOR: f64 = 1e-300;

/// pi/2's first 33 bits, its next part, as fdlibm's `__ieee754_rem_pio2` splits it.
const PIO2_1: f64 = 1.570_796_326_734_125_6;
const PIO2_1T: f64 = 6.077_100_506_506_192e-11;
/// Added and subtracted to round to an integer (ties to even) without SSE4.1's `roundsd`.
const ROUNDER: f64 = 6_755_399_441_055_744.0;

// fdlibm's __kernel_sin and __kernel_cos coefficients (the shortest decimals of its bits,
// which a test checks).
const S1: f64 = -0.166_666_666_666_666_32;
const S2: f64 = 0.008_333_333_333_322_49;
const S3: f64 = -0.000_198_412_698_298_579_5;
const S4: f64 = 2.755_731_370_707_006_8e-6;
const S5: f64 = -2.505_076_025_340_686_3e-8;
const S6: f64 = 1.589_690_995_211_55e-10;
const C1: f64 = 0.041_666_666_666_666_6;
const C2: f64 = -0.001_388_888_888_887_411;
const C3: f64 = 2.480_158_728_947_673e-5;
const C4: f64 = -2.755_731_435_139_066_3e-7;
const C5: f64 = 2.087_572_321_298_175e-9;
const C6: f64 = -1.135_964_755_778_819_5e-11;

/// sin and cos of `x` to within [`OWN_ERR`] where |x| < 4.5 pi/2, with whether |x| is
/// that small (otherwise the values mean nothing) and whether it was not reduced (k = 0,
/// so that sin is also within [`REL_ERR`] of its value). Branch-free, for lanes.
#[inline(always)]
fn sin_cos_own(x: f64) -> (f64, f64, bool, bool) {
    // x 2/pi rounded to an integer k in the low bits of the sum's mantissa (k mod 4 in the
    // last two, negative k included).
    let shifted = x * FRAC_2_PI + ROUNDER;
    let kf = shifted - ROUNDER;
    let small = kf.abs() <= 4.0;
    let unreduced = kf == 0.0;
    let r = (x - kf * PIO2_1) - kf * PIO2_1T;
    let z = r * r;
    let s = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
    let c = (1.0 - 0.5 * z) + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
    // sin and cos of x = r + k pi/2 by the quadrant k mod 4: (s, c), (c, -s), (-s, -c),
    // (-c, s).
    let q = shifted.to_bits();
    let (a, b) = if q & 1 == 1 { (c, -s) } else { (s, c) };
    let (a, b) = if q & 2 == 2 { (-a, -b) } else { (a, b) };
    // sin(+-0) is +-0 exactly (as in libm); the polynomial would give -0 + (-0 * S1) = +0.
    let a = if x == 0.0 { x } else { a };
    (a, b, small, unreduced)
}

/// The half-width of the band around our sin `s`: [`D`], or where `x` was not reduced,
/// the narrower of it and [`REL_ERR`] |s|. That is what vouches for a track error of
/// 1e-16 rad, where f32s are ~1e-23 apart, far closer than `D`, and for an angle of
/// exactly +-0 (the only one whose unreduced sine is 0), whose sine is itself.
#[inline(always)]
fn sin_band(s: f64, unreduced: bool) -> f64 {
    let rel = s.abs() * REL_ERR;
    if unreduced && (s.abs() >= REL_FLOOR || s == 0.0) && rel < D {
        rel
    } else {
        D
    }
}

/// `v`'s f32 as libm's value would round, if every value within `band` of `v` rounds so.
#[inline(always)]
fn vouched(v: f64, band: f64) -> (f32, bool) {
    let (lo, hi) = ((v - band) as f32, (v + band) as f32);
    // A band of 0 (the sine of +-0) vouches for `v` itself, whose sign -0 + 0 would lose.
    let exact = band == 0.0;
    (
        if exact { v as f32 } else { lo },
        exact || lo.to_bits() == hi.to_bits(),
    )
}

/// Angles a call of the lanes' kernel takes.
const LANES: usize = 8;

/// [`sin_cos_f32`] of eight angles, each lane's with whether it was vouched for.
#[inline(always)]
fn lanes(x: &[f64; LANES]) -> ([f32; LANES], [f32; LANES], [bool; LANES]) {
    let (mut s, mut c, mut ok) = ([0f32; LANES], [0f32; LANES], [false; LANES]);
    for l in 0..LANES {
        let (s64, c64, small, unreduced) = sin_cos_own(x[l]);
        let (s32, s_ok) = vouched(s64, sin_band(s64, unreduced));
        let (c32, c_ok) = vouched(c64, D);
        (s[l], c[l], ok[l]) = (s32, c32, small & s_ok & c_ok);
    }
    (s, c, ok)
}

/// [`lanes`] compiled for AVX-512 (one chunk of eight).
///
/// # Safety
/// The CPU has AVX-512F, DQ and VL.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl")]
unsafe fn lanes_avx512(x: &[f64; LANES]) -> ([f32; LANES], [f32; LANES], [bool; LANES]) {
    lanes(x)
}

/// [`lanes`] compiled for AVX2 (two chunks of four).
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lanes_avx2(x: &[f64; LANES]) -> ([f32; LANES], [f32; LANES], [bool; LANES]) {
    lanes(x)
}

/// A compilation of [`lanes`].
type Route = fn(&[f64; LANES]) -> ([f32; LANES], [f32; LANES], [bool; LANES]);

/// The widest [`lanes`] this CPU runs (the simulator's `Simd` routes).
fn lanes_fn() -> Route {
    use crate::sim::env::Simd;
    match Simd::best() {
        // SAFETY (both): `best` is a route the CPU runs.
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => |x| unsafe { lanes_avx512(x) },
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => |x| unsafe { lanes_avx2(x) },
        _ => lanes,
    }
}

/// `(x.sin() as f32, x.cos() as f32)`, bit for bit, mostly without calling libm.
#[inline]
pub fn sin_cos_f32(x: f64) -> (f32, f32) {
    let (s, c, small, unreduced) = sin_cos_own(x);
    let (s, c) = (vouched(s, sin_band(s, unreduced)), vouched(c, D));
    if let ((s, true), (c, true), true) = (s, c, small) {
        return (s, c);
    }
    libm_f32(x)
}

/// libm's sin and cos of `x`, to f32: out of line, since LLVM takes sin and cos for free
/// of effects and, inlined, computed them for every lane before choosing.
#[cold]
#[inline(never)]
fn libm_f32(x: f64) -> (f32, f32) {
    let (s, c) = x.sin_cos();
    (s as f32, c as f32)
}

/// [`sin_cos_f32`] of every angle in `xs`, into `out` (as long), eight at a time.
pub fn sin_cos_f32_all(xs: &[f64], out: &mut [(f32, f32)]) {
    assert_eq!(xs.len(), out.len(), "an answer for each angle");
    let lanes = lanes_fn();
    for (xs, out) in xs.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let mut x = [0f64; LANES];
        x[..xs.len()].copy_from_slice(xs);
        let (s, c, ok) = lanes(&x);
        for (l, o) in out.iter_mut().enumerate() {
            *o = if ok[l] { (s[l], c[l]) } else { libm_f32(xs[l]) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Asserts that `sin_cos_f32(x)` is libm's f32s, bit for bit; returns whether it was
    /// answered without libm.
    fn answers_as_libm(x: f64) -> bool {
        let want = (x.sin() as f32, x.cos() as f32);
        let got = sin_cos_f32(x);
        assert_eq!(
            (got.0.to_bits(), got.1.to_bits()),
            (want.0.to_bits(), want.1.to_bits()),
            "x = {x:e}"
        );
        let (s, c, small, unreduced) = sin_cos_own(x);
        small && vouched(s, sin_band(s, unreduced)).1 && vouched(c, D).1
    }

    #[test]
    fn is_libm_rounded_to_f32_bit_for_bit() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let tau = std::f64::consts::TAU;
        let mut own = 0usize;
        let n = 1_000_000;
        for i in 0..n {
            // Differences of two tracks in [0, 2 pi), as the rows take them, and beyond.
            let x = match i % 4 {
                0 => rng.random_range(0.0..tau) - rng.random_range(0.0..tau),
                1 => rng.random_range(-1e-3..1e-3),
                2 => rng.random_range(-8.0..8.0),
                _ => {
                    (rng.random_range(-4i32..=4) as f64) * std::f64::consts::FRAC_PI_2
                        + rng.random_range(-1e-6..1e-6)
                }
            };
            own += usize::from(answers_as_libm(x));
        }
        // The point of it: nearly every angle of the first kind is answered without libm.
        assert!(own > n / 2, "{own} of {n} vouched");
        for x in [
            0.0,
            -0.0,
            1e-300,
            std::f64::consts::PI,
            -std::f64::consts::PI,
            tau,
            f64::NAN,
        ] {
            let (s, c) = sin_cos_f32(x);
            assert_eq!(s.to_bits(), (x.sin() as f32).to_bits(), "{x}");
            assert_eq!(c.to_bits(), (x.cos() as f32).to_bits(), "{x}");
        }
    }

    #[test]
    fn lanes_answer_as_one_angle_at_a_time() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        let tau = std::f64::consts::TAU;
        for len in 0..40 {
            let xs: Vec<f64> = (0..len)
                .map(|i| match i % 5 {
                    0 => [0.0, -0.0][i / 5 % 2],
                    1 => rng.random_range(-1e-9..1e-9),
                    2 => 100.0,
                    _ => rng.random_range(0.0..tau) - rng.random_range(0.0..tau),
                })
                .collect();
            let mut out = vec![(0f32, 0f32); len];
            sin_cos_f32_all(&xs, &mut out);
            for (x, o) in xs.iter().zip(&out) {
                let want = sin_cos_f32(*x);
                assert_eq!(
                    (o.0.to_bits(), o.1.to_bits()),
                    (want.0.to_bits(), want.1.to_bits()),
                    "{x:e}"
                );
            }
            // Every route the CPU runs, not only the widest.
            let mut routes: Vec<Route> = vec![lanes];
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2.
                routes.push(|x| unsafe { lanes_avx2(x) });
            }
            routes.push(lanes_fn());
            for route in routes {
                for chunk in xs.chunks(LANES) {
                    let mut x = [0f64; LANES];
                    x[..chunk.len()].copy_from_slice(chunk);
                    let (s, c, ok) = route(&x);
                    for l in 0..chunk.len() {
                        let want = sin_cos_f32(x[l]);
                        if ok[l] {
                            assert_eq!(
                                (s[l].to_bits(), c[l].to_bits()),
                                (want.0.to_bits(), want.1.to_bits())
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn constants_are_fdlibms_bits() {
        let bits = [
            (PIO2_1, 0x3FF9_21FB_5440_0000u64),
            (PIO2_1T, 0x3DD0_B461_1A62_6331),
            (S1, 0xBFC5_5555_5555_5549),
            (S2, 0x3F81_1111_1110_F8A6),
            (S3, 0xBF2A_01A0_19C1_61D5),
            (S4, 0x3EC7_1DE3_57B1_FE7D),
            (S5, 0xBE5A_E5E6_8A2B_9CEB),
            (S6, 0x3DE5_D93A_5ACF_D57C),
            (C1, 0x3FA5_5555_5555_554C),
            (C2, 0xBF56_C16C_16C1_5177),
            (C3, 0x3EFA_01A0_19CB_1590),
            (C4, 0xBE92_7E4F_809C_52AD),
            (C5, 0x3E21_EE9E_BDB4_B1C4),
            (C6, 0xBDA8_FAE9_BE88_38D4),
        ];
        for (v, b) in bits {
            assert_eq!(v.to_bits(), b, "{v:e}");
        }
    }

    #[test]
    fn own_values_are_within_their_bound() {
        // Against libm in f64 (itself within 1 ulp): the error stays well inside OWN_ERR.
        let mut worst = 0f64;
        for i in 0..200_000 {
            let x = -7.0 + 14.0 * i as f64 / 200_000.0;
            let (s, c, small, _) = sin_cos_own(x);
            assert!(small, "{x}");
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
        }
        assert!(worst < OWN_ERR / 2.0, "{worst:e}");
    }

    #[test]
    fn unreduced_sines_are_within_their_relative_bound() {
        // Against libm (itself within 1 ulp, 2^-52 |s|), over |x| <= pi/4 and down to tiny
        // angles: well inside REL_ERR, as the band's proof says.
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let mut worst = 0f64;
        for i in 0..400_000 {
            let x = match i % 2 {
                0 => rng.random_range(-0.8..0.8),
                _ => rng.random_range(-1.0..1.0) * 10f64.powi(-rng.random_range(1..300)),
            };
            let (s, _, _, unreduced) = sin_cos_own(x);
            if !unreduced {
                assert!(x.abs() > 0.78, "{x:e} reduced");
                continue;
            }
            worst = worst.max(((s - x.sin()) / x.sin()).abs());
        }
        assert!(worst < REL_ERR / 8.0, "{worst:e}");
    }

    #[test]
    fn track_errors_near_zero_are_answered_without_libm() {
        // A flight flying straight at its target has a track error of a few 1e-16 rad, and
        // an intruder on the ownship's own track a relative track of exactly 0: libm's
        // bits, and nearly all of them vouched for.
        let mut rng = rand::rngs::StdRng::seed_from_u64(10);
        let n = 200_000;
        let mut own = 0usize;
        for i in 0..n {
            let x: f64 = match i % 4 {
                0 => rng.random_range(-1e-15..1e-15),
                1 => rng.random_range(-1e-9..1e-9),
                2 => rng.random_range(-1e-6..1e-6),
                _ => [0.0, -0.0, 1e-300, -1e-310, 5e-324][i / 4 % 5],
            };
            own += usize::from(answers_as_libm(x));
        }
        // Exact zeros, signs included, are answered without libm.
        assert!(answers_as_libm(0.0), "0");
        assert!(answers_as_libm(-0.0), "-0");
        assert!(own > n * 85 / 100, "{own} of {n} vouched");
    }
}
