//! The sector, a random convex polygon (docs/model.md#scenario), and the tests flights make of it.

use rand::Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::geometry::{Vec2, convex_hull, signed_area};
use crate::units::M_PER_NM;

/// Why a polygon cannot be a sector.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AirspaceError {
    /// Fewer than three vertices or (near) zero area.
    #[error("the polygon is degenerate: it needs at least 3 vertices enclosing a positive area")]
    Degenerate,
    /// A vertex is not finite.
    #[error("vertex {0} is not a finite point")]
    NotFinite(usize),
    /// The vertices do not make a convex polygon in order.
    #[error("the polygon is not convex (vertex {0} turns the other way)")]
    NotConvex(usize),
    /// The vertices wind around more than once (a star such as a pentagram).
    #[error("the polygon crosses itself (its edges wind around more than once)")]
    SelfIntersecting,
    /// The hull never reached the minimum area.
    #[error("no hull reached the minimum area after {0} points")]
    AreaNotReached(usize),
}

/// A convex polygon, vertices counter-clockwise, metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Airspace {
    vertices: Vec<Vec2>,
    /// Cumulative edge lengths, for sampling the boundary by arc length.
    cum_len: Vec<f64>,
    area_m2: f64,
}

impl Airspace {
    /// A sector from vertices in order (either orientation); refuses non-convex or
    /// degenerate polygons.
    pub fn from_vertices(mut v: Vec<Vec2>) -> Result<Self, AirspaceError> {
        if let Some(i) = v.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(AirspaceError::NotFinite(i));
        }
        if v.len() < 3 {
            return Err(AirspaceError::Degenerate);
        }
        let area = signed_area(&v);
        // A sector below 1 NM^2 cannot hold traffic: treat as degenerate.
        if area.abs() < M_PER_NM * M_PER_NM {
            return Err(AirspaceError::Degenerate);
        }
        if area < 0.0 {
            v.reverse();
        }
        let n = v.len();
        // Left turns everywhere are not enough: a pentagram turns left at every vertex
        // but twice around. A simple convex polygon turns exactly once.
        let mut turning_rad = 0.0;
        for i in 0..n {
            let a = v[i];
            let b = v[(i + 1) % n];
            let c = v[(i + 2) % n];
            let (e1, e2) = (b - a, c - b);
            if e1.cross(e2) < 0.0 {
                return Err(AirspaceError::NotConvex((i + 1) % n));
            }
            turning_rad += e1.cross(e2).atan2(e1.dot(e2));
        }
        if (turning_rad - std::f64::consts::TAU).abs() > 1e-6 {
            return Err(AirspaceError::SelfIntersecting);
        }
        let mut cum_len = Vec::with_capacity(n + 1);
        let mut acc = 0.0;
        cum_len.push(0.0);
        for i in 0..n {
            acc += (v[(i + 1) % n] - v[i]).norm();
            cum_len.push(acc);
        }
        Ok(Self {
            vertices: v,
            cum_len,
            area_m2: area.abs(),
        })
    }

    /// docs/model.md#scenario: the hull of uniform points in a disk of `max_area`, grown one point
    /// at a time until it covers `min_area` (square metres).
    pub fn generate(
        rng: &mut impl Rng,
        min_area_m2: f64,
        max_area_m2: f64,
    ) -> Result<Self, AirspaceError> {
        let radius = (max_area_m2 / std::f64::consts::PI).sqrt();
        let mut pts: Vec<Vec2> = Vec::with_capacity(16);
        let draw = |rng: &mut dyn rand::RngCore| {
            let r = radius * rng.random::<f64>().sqrt();
            let a = std::f64::consts::TAU * rng.random::<f64>();
            Vec2::from_compass(a) * r
        };
        for _ in 0..3 {
            pts.push(draw(rng));
        }
        // The hull's expected area tends to the disk's, so a few hundred points always
        // suffice; the bound only guards against a configuration that cannot be met.
        const MAX_POINTS: usize = 10_000;
        loop {
            let hull = convex_hull(&pts);
            if hull.len() >= 3 && signed_area(&hull) >= min_area_m2 {
                return Self::from_vertices(hull);
            }
            if pts.len() >= MAX_POINTS {
                return Err(AirspaceError::AreaNotReached(pts.len()));
            }
            pts.push(draw(rng));
        }
    }

    /// Vertices, counter-clockwise, metres.
    pub fn vertices(&self) -> &[Vec2] {
        &self.vertices
    }

    /// Area, square metres.
    pub fn area_m2(&self) -> f64 {
        self.area_m2
    }

    /// Perimeter, metres.
    pub fn perimeter_m(&self) -> f64 {
        *self.cum_len.last().unwrap_or(&0.0)
    }

    /// Axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Vec2, Vec2) {
        let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in &self.vertices {
            lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        (lo, hi)
    }

    /// Whether `p` is inside or on the boundary.
    #[inline]
    pub fn contains(&self, p: Vec2) -> bool {
        let v = &self.vertices;
        let n = v.len();
        let mut prev = v[n - 1];
        for &cur in v {
            if (cur - prev).cross(p - prev) < 0.0 {
                return false;
            }
            prev = cur;
        }
        true
    }

    /// How far `p` lies outside the sector, m (0 inside): the largest outward distance
    /// to an edge's line, exact enough to tell "on the boundary" from "outside".
    pub fn distance_outside_m(&self, p: Vec2) -> f64 {
        let n = self.vertices.len();
        let mut worst: f64 = 0.0;
        for i in 0..n {
            let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
            let e = b - a;
            // Counter-clockwise: the inside is to the left, so outward is a negative cross.
            worst = worst.max(-e.cross(p - a) / e.norm());
        }
        worst
    }

    /// The edge (from vertex i to i+1) holding arc length `s` from vertex 0 (wrapping).
    pub fn edge_at_arc(&self, s: f64) -> usize {
        let s = s.rem_euclid(self.perimeter_m());
        match self.cum_len.binary_search_by(|c| c.total_cmp(&s)) {
            Ok(i) => i.min(self.vertices.len() - 1),
            Err(i) => i - 1,
        }
    }

    /// The boundary point at arc length `s` from vertex 0 (wrapping).
    pub fn point_at_arc(&self, s: f64) -> Vec2 {
        let per = self.perimeter_m();
        let s = s.rem_euclid(per);
        let i = self.edge_at_arc(s);
        let a = self.vertices[i];
        let b = self.vertices[(i + 1) % self.vertices.len()];
        let len = self.cum_len[i + 1] - self.cum_len[i];
        let t = if len > 0.0 {
            (s - self.cum_len[i]) / len
        } else {
            0.0
        };
        a + (b - a) * t
    }

    /// A point uniform inside the polygon, by rejection from its bounding box.
    pub fn sample_inside(&self, rng: &mut impl Rng) -> Vec2 {
        let (lo, hi) = self.bounds();
        loop {
            let p = Vec2::new(
                lo.x + (hi.x - lo.x) * rng.random::<f64>(),
                lo.y + (hi.y - lo.y) * rng.random::<f64>(),
            );
            if self.contains(p) {
                return p;
            }
        }
    }

    /// A point uniform by arc length on the boundary.
    pub fn sample_boundary(&self, rng: &mut impl Rng) -> Vec2 {
        self.point_at_arc(rng.random::<f64>() * self.perimeter_m())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn square() -> Airspace {
        Airspace::from_vertices(vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(0.0, 10_000.0),
            Vec2::new(10_000.0, 10_000.0),
            Vec2::new(10_000.0, 0.0),
        ])
        .unwrap()
    }

    #[test]
    fn generated_sectors_are_convex_and_big_enough() {
        let nm2 = M_PER_NM * M_PER_NM;
        for seed in 0..200 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let a = Airspace::generate(&mut rng, 15_625.0 * nm2, 40_000.0 * nm2).unwrap();
            assert!(a.area_m2() >= 15_625.0 * nm2, "seed {seed}");
            assert!(a.area_m2() <= 40_000.0 * nm2);
            // from_vertices re-checks convexity: rebuilding must succeed.
            Airspace::from_vertices(a.vertices().to_vec()).unwrap();
            assert!(a.vertices().len() >= 3);
        }
    }

    #[test]
    fn refuses_bad_polygons() {
        let bow = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(10_000.0, 10_000.0),
            Vec2::new(10_000.0, 0.0),
            Vec2::new(0.0, 10_000.0),
        ];
        assert!(Airspace::from_vertices(bow).is_err());
        let dent = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(10_000.0, 0.0),
            Vec2::new(5_000.0, 2_000.0),
            Vec2::new(10_000.0, 10_000.0),
            Vec2::new(0.0, 10_000.0),
        ];
        assert!(matches!(
            Airspace::from_vertices(dent),
            Err(AirspaceError::NotConvex(_))
        ));
        let line = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(2.0, 2.0),
        ];
        assert_eq!(
            Airspace::from_vertices(line),
            Err(AirspaceError::Degenerate)
        );
        assert_eq!(
            Airspace::from_vertices(vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 1.0)]),
            Err(AirspaceError::Degenerate)
        );
    }

    #[test]
    fn contains_and_arc_sampling() {
        // Clockwise input is accepted and reoriented.
        let a = square();
        assert!(a.contains(Vec2::new(5_000.0, 5_000.0)));
        assert!(a.contains(Vec2::new(0.0, 5_000.0)));
        assert!(!a.contains(Vec2::new(-1.0, 5_000.0)));
        assert!((a.perimeter_m() - 40_000.0).abs() < 1e-9);
        let p = a.point_at_arc(15_000.0);
        assert!(a.contains(p));
        let on_edge = [p.x, p.y]
            .iter()
            .any(|c| c.abs() < 1e-9 || (c - 10_000.0).abs() < 1e-9);
        assert!(on_edge);
    }
}
