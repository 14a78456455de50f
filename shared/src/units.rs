//! Units and angles (docs/model.md#units-and-conventions): SI inside, NM/kt/deg at the edges.

use std::f64::consts::{PI, TAU};

/// Metres in one nautical mile.
pub const M_PER_NM: f64 = 1852.0;
/// Metres per second in one knot.
pub const MPS_PER_KT: f64 = 1852.0 / 3600.0;

/// Nautical miles to metres.
#[inline]
pub fn nm_to_m(nm: f64) -> f64 {
    nm * M_PER_NM
}

/// Metres to nautical miles.
#[inline]
pub fn m_to_nm(m: f64) -> f64 {
    m / M_PER_NM
}

/// Knots to metres per second.
#[inline]
pub fn kt_to_mps(kt: f64) -> f64 {
    kt * MPS_PER_KT
}

/// Metres per second to knots.
#[inline]
pub fn mps_to_kt(mps: f64) -> f64 {
    mps / MPS_PER_KT
}

/// Wraps an angle to [0, 2pi): the range of stored tracks and bearings.
#[inline]
pub fn wrap_2pi(a_rad: f64) -> f64 {
    // Within one turn, rem_euclid's fmod returns its input unchanged: skip the call
    // (the result is the same to the bit; `wrap_matches_rem_euclid` checks it).
    if (0.0..TAU).contains(&a_rad) {
        return a_rad;
    }
    let w = if a_rad < 0.0 && a_rad > -TAU {
        a_rad + TAU
    } else {
        a_rad.rem_euclid(TAU)
    };
    // rem_euclid can round up to exactly TAU for tiny negative inputs.
    if w >= TAU { 0.0 } else { w }
}

/// Wraps an angle to (-pi, pi]: the range of relative angles.
#[inline]
pub fn wrap_pi(a_rad: f64) -> f64 {
    let w = wrap_2pi(a_rad);
    if w > PI { w - TAU } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_to_documented_ranges() {
        assert_eq!(wrap_2pi(-0.0), 0.0);
        assert!((wrap_2pi(-PI / 2.0) - 1.5 * PI).abs() < 1e-12);
        assert!((wrap_2pi(5.0 * TAU + 1.0) - 1.0).abs() < 1e-9);
        assert!(wrap_2pi(-1e-300) < TAU);
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(-PI), PI);
        assert!((wrap_pi(1.5 * PI) + 0.5 * PI).abs() < 1e-12);
    }

    #[test]
    fn wrap_matches_rem_euclid() {
        let reference = |a: f64| {
            let w = a.rem_euclid(TAU);
            if w >= TAU { 0.0 } else { w }
        };
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut cases = vec![0.0, -0.0, TAU, -TAU, PI, -PI, -1e-300, 1e-300, 3.0 * TAU];
        cases.extend([TAU.next_down(), (-TAU).next_up(), f64::NAN, f64::INFINITY]);
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            cases.push(((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 6.0 * TAU);
        }
        for a in cases {
            assert_eq!(wrap_2pi(a).to_bits(), reference(a).to_bits(), "{a:e}");
        }
    }

    #[test]
    fn unit_round_trips() {
        assert_eq!(nm_to_m(1.0), 1852.0);
        assert!((mps_to_kt(kt_to_mps(450.0)) - 450.0).abs() < 1e-12);
        assert!((m_to_nm(nm_to_m(3.5)) - 3.5).abs() < 1e-12);
    }
}
