//! Plane geometry: vectors, compass bearings, closest point of approach, convex hulls.

use std::ops::{Add, Mul, Sub};

use serde::{Deserialize, Serialize};

/// A point or vector on the plane, metres (x east, y north).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec2 {
    /// East component.
    pub x: f64,
    /// North component.
    pub y: f64,
}

impl Vec2 {
    /// A vector from its east and north components.
    #[inline]
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    /// Dot product.
    #[inline]
    pub fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z of the 3D cross product: positive when `o` is counter-clockwise of `self`.
    #[inline]
    pub fn cross(self, o: Self) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// Squared length.
    #[inline]
    pub fn norm2(self) -> f64 {
        self.dot(self)
    }
    /// Length.
    #[inline]
    pub fn norm(self) -> f64 {
        self.norm2().sqrt()
    }
    /// Unit vector along a compass angle (0 = north, clockwise).
    #[inline]
    pub fn from_compass(angle_rad: f64) -> Self {
        let (s, c) = angle_rad.sin_cos();
        Self::new(s, c)
    }
}

impl Add for Vec2 {
    type Output = Vec2;
    #[inline]
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}

impl Sub for Vec2 {
    type Output = Vec2;
    #[inline]
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}

impl Mul<f64> for Vec2 {
    type Output = Vec2;
    #[inline]
    fn mul(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
}

/// Compass bearing from `p` to `q`, in [0, 2pi).
#[inline]
pub fn bearing_rad(p: Vec2, q: Vec2) -> f64 {
    let a = (q.x - p.x).atan2(q.y - p.y);
    // `wrap_2pi(a)` for atan2's range [-pi, pi], to the bit (`bearing_wraps_as_wrap_2pi`),
    // by masks rather than its branch on the sign, which is a coin toss for bearings:
    // a + 2pi below zero (0 where that rounds up to 2pi), `a` itself otherwise (-0 kept).
    let neg = u64::from(a < 0.0).wrapping_neg();
    let w = f64::from_bits((a.to_bits() & !neg) | ((a + std::f64::consts::TAU).to_bits() & neg));
    let full = u64::from(w >= std::f64::consts::TAU).wrapping_neg();
    f64::from_bits(w.to_bits() & !full)
}

/// Numerator of Cephes' rational atan on [0, 0.66] (`atan2_approx`; the lanes share it).
pub(crate) const ATAN_P: [f64; 5] = [
    -0.875_060_860_003_190_4,
    -16.157_537_187_333_652,
    -75.008_557_923_147_05,
    -122.886_668_449_013_61,
    -64.850_219_049_420_25,
];
/// Denominator of Cephes' rational atan on [0, 0.66], its leading 1 implied.
pub(crate) const ATAN_Q: [f64; 5] = [
    24.858_464_901_423_062,
    165.027_009_831_698_85,
    432.881_060_491_290_27,
    485.390_399_635_913_7,
    194.550_657_148_261_4,
];

/// `atan2(y, x)` from products and two divisions, without branches: Cephes' rational
/// atan (Moshier) on `min(|x|, |y|) / max(|x|, |y|)`, folded back to the quadrant. Within
/// 2e-15 rad of libm's for finite arguments not both zero (`atan2_approx_is_close`), NaN
/// for (0, 0); the sign of a zero `y` is the result's. Its last bits differ from libm's:
/// callers that need libm's bits must check its result against a tolerance (the
/// observation's theta does) and fall back to `atan2`.
#[inline]
pub fn atan2_approx(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    // Each fold is a product with 0 or 1 (or +-1) rather than a select: the compiler
    // keeps selects of floats as branches, and which way they go is a coin toss here.
    let flag = |b: bool| f64::from(u8::from(b));
    let (ax, ay) = (x.abs(), y.abs());
    // Compares rather than `f64::min`/`max`, whose NaN handling costs a dozen
    // instructions and a branch: a NaN gives a NaN result either way.
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    // Cephes' approximation holds on [0, 0.66]; above it, atan(a) = pi/4 + atan((a-1)/(a+1)),
    // taken as one quotient of the two magnitudes.
    let mid = flag(lo > 0.66 * hi);
    let t = (lo - mid * hi) / (hi + mid * lo);
    let z = t * t;
    let p = (((ATAN_P[0] * z + ATAN_P[1]) * z + ATAN_P[2]) * z + ATAN_P[3]) * z + ATAN_P[4];
    let q = ((((z + ATAN_Q[0]) * z + ATAN_Q[1]) * z + ATAN_Q[2]) * z + ATAN_Q[3]) * z + ATAN_Q[4];
    let a = mid * FRAC_PI_4 + (t + t * z * (p / q));
    let swap = flag(ay > ax);
    let a = swap * FRAC_PI_2 + (1.0 - 2.0 * swap) * a;
    let neg_x = flag(x < 0.0);
    let a = neg_x * PI + (1.0 - 2.0 * neg_x) * a;
    a.copysign(y)
}

/// Velocity of a flight with speed `v_mps` on compass track `track_rad`.
#[inline]
pub fn velocity(v_mps: f64, track_rad: f64) -> Vec2 {
    Vec2::from_compass(track_rad) * v_mps
}

/// Closest point of approach of two straight tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cpa {
    /// Time to CPA, seconds, at least 0 and at most the cap given.
    pub t_s: f64,
    /// Distance at that time, metres.
    pub d_m: f64,
}

/// CPA for relative position `r` = p_j - p_i and relative velocity `w` = vel_j - vel_i,
/// with the time capped at `t_cap_s`; the distance is taken at the capped time so that
/// it describes the approach within the look-ahead.
#[inline]
pub fn cpa(r: Vec2, w: Vec2, t_cap_s: f64) -> Cpa {
    let w2 = w.norm2();
    // Below 1e-6 m^2/s^2 (1 mm/s) the pair is effectively in formation.
    let t = if w2 < 1e-6 {
        0.0
    } else {
        (-(r.dot(w)) / w2).max(0.0)
    };
    let t = t.min(t_cap_s);
    Cpa {
        t_s: t,
        d_m: (r + w * t).norm(),
    }
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, no collinear points.
pub fn convex_hull(points: &[Vec2]) -> Vec<Vec2> {
    let mut pts: Vec<Vec2> = points.to_vec();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<Vec2> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vec2>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2 {
                let a = hull[hull.len() - 2];
                let b = hull[hull.len() - 1];
                if (b - a).cross(p - a) <= 0.0 {
                    hull.pop();
                } else {
                    break;
                }
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Signed area of a polygon (positive when counter-clockwise), square metres.
pub fn signed_area(poly: &[Vec2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| poly[i].cross(poly[(i + 1) % n]))
        .sum::<f64>()
        / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::wrap_2pi;
    use std::f64::consts::PI;

    #[test]
    fn bearings_follow_compass_convention() {
        let o = Vec2::new(0.0, 0.0);
        assert!((bearing_rad(o, Vec2::new(0.0, 1.0)) - 0.0).abs() < 1e-12);
        assert!((bearing_rad(o, Vec2::new(1.0, 0.0)) - PI / 2.0).abs() < 1e-12);
        assert!((bearing_rad(o, Vec2::new(0.0, -1.0)) - PI).abs() < 1e-12);
        assert!((bearing_rad(o, Vec2::new(-1.0, 0.0)) - 1.5 * PI).abs() < 1e-12);
        let v = velocity(10.0, PI / 2.0);
        assert!((v.x - 10.0).abs() < 1e-12 && v.y.abs() < 1e-9);
    }

    #[test]
    fn bearing_wraps_as_wrap_2pi() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
        let o = Vec2::new(0.0, 0.0);
        let mut cases = vec![
            Vec2::new(0.0, 1.0),
            Vec2::new(-0.0, 1.0),
            Vec2::new(0.0, -1.0),
            Vec2::new(-0.0, -1.0),
            Vec2::new(-1e-300, 1.0),
            Vec2::new(-1e-17, 1.0),
            Vec2::new(1e-300, -1.0),
            Vec2::new(-1.0, 0.0),
            Vec2::new(0.0, 0.0),
            Vec2::new(-0.0, -0.0),
        ];
        for _ in 0..200_000 {
            let scale = 10f64.powf(rng.random_range(-20.0..6.0));
            cases.push(Vec2::new(
                rng.random_range(-1.0..1.0) * scale,
                rng.random_range(-1.0..1.0),
            ));
        }
        for q in cases {
            let want = wrap_2pi(q.x.atan2(q.y));
            assert_eq!(bearing_rad(o, q).to_bits(), want.to_bits(), "{q:?}");
        }
    }

    #[test]
    fn atan2_approx_is_close() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        let mut worst = 0f64;
        for k in 0..2_000_000 {
            let scale = 10f64.powf(rng.random_range(-6.0..7.0));
            let (mut y, mut x) = (
                rng.random_range(-1.0..1.0) * scale,
                rng.random_range(-1.0..1.0) * scale,
            );
            // Axes, diagonals and the 0.66 switch, where the folds meet.
            match k % 8 {
                0 => y = 0.0,
                1 => x = 0.0,
                2 => y = x,
                3 => y = -x * 0.66,
                _ => {}
            }
            if x == 0.0 && y == 0.0 {
                continue;
            }
            let (got, want) = (atan2_approx(y, x), y.atan2(x));
            // Dead astern both +pi and -pi are right; libm picks by the sign of zero.
            let err = (got - want)
                .abs()
                .min((got.abs() - PI).abs() + (want.abs() - PI).abs());
            worst = worst.max(err);
        }
        assert!(worst < 2e-15, "worst error {worst:e} rad");
        assert!(atan2_approx(0.0, 0.0).is_nan());
    }

    #[test]
    fn cpa_head_on_crossing_parallel_diverging() {
        // Head-on: 20 km apart closing at 400 m/s meet after 50 s.
        let c = cpa(Vec2::new(0.0, 20_000.0), Vec2::new(0.0, -400.0), 600.0);
        assert!((c.t_s - 50.0).abs() < 1e-9 && c.d_m.abs() < 1e-6);
        // Crossing with offset: intruder 10 km east, 10 km north, moving west at 200 m/s
        // relative; CPA after 50 s at 10 km north.
        let c = cpa(Vec2::new(10_000.0, 10_000.0), Vec2::new(-200.0, 0.0), 600.0);
        assert!((c.t_s - 50.0).abs() < 1e-9 && (c.d_m - 10_000.0).abs() < 1e-6);
        // Parallel at equal speed: no relative motion, CPA now.
        let c = cpa(Vec2::new(3_000.0, 4_000.0), Vec2::new(0.0, 0.0), 600.0);
        assert_eq!(c.t_s, 0.0);
        assert!((c.d_m - 5_000.0).abs() < 1e-9);
        // Diverging: CPA in the past, so now.
        let c = cpa(Vec2::new(0.0, 5_000.0), Vec2::new(0.0, 100.0), 600.0);
        assert_eq!(c.t_s, 0.0);
        assert!((c.d_m - 5_000.0).abs() < 1e-9);
        // Capped: slow closure, the distance is taken at the cap.
        let c = cpa(Vec2::new(0.0, 100_000.0), Vec2::new(0.0, -10.0), 600.0);
        assert_eq!(c.t_s, 600.0);
        assert!((c.d_m - 94_000.0).abs() < 1e-6);
    }

    #[test]
    fn hull_drops_interior_points() {
        let pts = [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(2.0, 2.0),
            Vec2::new(0.0, 2.0),
            Vec2::new(1.0, 0.0),
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        assert!((signed_area(&h) - 4.0).abs() < 1e-12);
    }
}
