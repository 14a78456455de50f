//! A disk surely inside a sector: most flights are far from the boundary, and a point in
//! the disk is one `Airspace::contains` would say is inside, without its loop over the
//! edges (most of the exit test's cost at every flight and step).

use super::airspace::Airspace;
use crate::geometry::Vec2;

/// How far inside every edge's line the disk stays, m: far above the rounding of the
/// edge test's cross products (about 1e-15 of |edge| x |offset|, under a micrometre times
/// |edge| for sectors of thousands of kilometres).
const MARGIN_M: f64 = 1.0;

/// A disk whose points are at least `MARGIN_M` inside every edge's line of a sector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InnerDisk {
    centre: Vec2,
    /// Squared radius; negative when the sector has no such disk around its centre.
    r2: f64,
}

impl Default for InnerDisk {
    fn default() -> Self {
        Self {
            centre: Vec2::default(),
            r2: -1.0,
        }
    }
}

impl InnerDisk {
    /// The disk around the mean of `a`'s vertices reaching to `MARGIN_M` short of the
    /// nearest edge's line (the edges are counter-clockwise: inside is to the left).
    pub fn of(a: &Airspace) -> Self {
        let v = a.vertices();
        let n = v.len() as f64;
        let sum = v.iter().fold(Vec2::default(), |s, &p| s + p);
        let centre = Vec2::new(sum.x / n, sum.y / n);
        let mut r = f64::INFINITY;
        let mut prev = v[v.len() - 1];
        for &cur in v {
            let e = cur - prev;
            // An edge of zero length passes every point in `contains`: no bound from it.
            if e.norm2() > 0.0 {
                r = r.min(e.cross(centre - prev) / e.norm());
            }
            prev = cur;
        }
        let r = r - MARGIN_M;
        Self {
            centre,
            r2: if r > 0.0 && r.is_finite() {
                r * r
            } else {
                -1.0
            },
        }
    }

    /// Whether `p` lies in the disk, and so `contains(p)` of its sector is true: each of
    /// its edges' cross products is then at least |edge| x `MARGIN_M` / 2 in exact
    /// arithmetic, far past its rounding. False does not mean outside.
    #[inline]
    pub fn surely_inside(&self, p: Vec2) -> bool {
        (p - self.centre).norm2() < self.r2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every point the disk takes is one `contains` takes: generated sectors, points
    /// spread over the sector and its surroundings, many just inside the disk's rim.
    #[test]
    fn the_disk_is_inside_the_sector() {
        let nm2 = 1852.0 * 1852.0;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut taken, mut near_rim) = (0u32, 0u32);
        for _ in 0..300 {
            let a = Airspace::generate(&mut rng, 15_625.0 * nm2, 40_000.0 * nm2).unwrap();
            let d = InnerDisk::of(&a);
            assert!(d.r2 > 0.0, "a generated sector has an inner disk");
            let r = d.r2.sqrt();
            for k in 0..2_000 {
                let dist = if k % 2 == 0 {
                    r * (1.0 - 10f64.powf(rng.random_range(-15.0..0.0)))
                } else {
                    rng.random_range(0.0..3.0 * r)
                };
                let dir = Vec2::from_compass(rng.random_range(0.0..std::f64::consts::TAU));
                let p = d.centre + dir * dist;
                if d.surely_inside(p) {
                    assert!(a.contains(p), "{p:?} in the disk of {a:?}");
                    taken += 1;
                    near_rim += u32::from(k % 2 == 0);
                }
            }
        }
        assert!(taken > 100_000 && near_rim > 100_000, "{taken} {near_rim}");
    }
}
