//! The observation (docs/model.md#observation): 6 intruder sectors of 5 features, 5 ownship.
//!
//! Layouts are versioned by name; actors and learner compare names before they talk. The
//! knn family (the k intruders that come closest soonest, in the ownship's frame) is in
//! [`knn`].

pub mod knn;
mod knn_rank;
pub mod sincos;

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::geometry::{Vec2, cpa};

/// Number of intruder sectors around the ownship.
pub const NUM_SECTORS: usize = 6;
/// Features per intruder sector row.
pub const SECTOR_FEATURES: usize = 5;
/// Ownship features.
pub const OWN_FEATURES: usize = 5;
/// Length of the "thesis35" observation.
pub const THESIS35_DIM: usize = NUM_SECTORS * SECTOR_FEATURES + OWN_FEATURES;
/// Features of the "boundary40" extra row (after the thesis35 floats).
pub const BOUNDARY_FEATURES: usize = 5;
/// Length of the "boundary40" observation.
pub const BOUNDARY40_DIM: usize = THESIS35_DIM + BOUNDARY_FEATURES;

/// A named, versioned observation layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ObsLayout {
    /// The thesis' 35 floats (docs/model.md#thesis35).
    #[default]
    Thesis35,
    /// thesis35, then 5 floats of where the ownship stands against the sector boundary
    /// and its target (not in the thesis; `write_boundary_row`): sin and cos of the
    /// signed track error, the along-track distance to the boundary on the current
    /// track, how much sooner (or later) than the target that exit comes, and the
    /// distance to the nearest boundary edge.
    Boundary40,
    /// The 8 intruders within detection range that come closest soonest, in the ownship's
    /// frame, then an ownship row (docs/model.md#knn-layouts; [`knn`]).
    Knn8,
    /// As `Knn8` with 16 intruder rows.
    Knn16,
}

impl ObsLayout {
    /// The layout's stable name.
    pub fn name(self) -> &'static str {
        match self {
            ObsLayout::Thesis35 => "thesis35",
            ObsLayout::Boundary40 => "boundary40",
            ObsLayout::Knn8 => "knn8",
            ObsLayout::Knn16 => "knn16",
        }
    }
    /// Floats per flight.
    pub fn dim(self) -> usize {
        match self {
            ObsLayout::Thesis35 => THESIS35_DIM,
            ObsLayout::Boundary40 => BOUNDARY40_DIM,
            ObsLayout::Knn8 | ObsLayout::Knn16 => knn::knn_dim(self.knn_rows()),
        }
    }
    /// The layout with this name, if any.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "thesis35" => Some(ObsLayout::Thesis35),
            "boundary40" => Some(ObsLayout::Boundary40),
            "knn8" => Some(ObsLayout::Knn8),
            "knn16" => Some(ObsLayout::Knn16),
            _ => None,
        }
    }
    /// Intruder rows of a knn layout; 0 for the sector layouts.
    pub fn knn_rows(self) -> usize {
        match self {
            ObsLayout::Thesis35 | ObsLayout::Boundary40 => 0,
            ObsLayout::Knn8 => 8,
            ObsLayout::Knn16 => 16,
        }
    }
    /// The knn shape of a knn layout (None for the sector layouts).
    pub fn knn_shape(self) -> Option<knn::KnnShape> {
        let k = self.knn_rows();
        (k > 0).then_some(knn::KnnShape { k })
    }
    /// Every layout, oldest first.
    pub const ALL: [ObsLayout; 4] = [
        ObsLayout::Thesis35,
        ObsLayout::Boundary40,
        ObsLayout::Knn8,
        ObsLayout::Knn16,
    ];
}

/// Sector boundaries in degrees: angles within this of a boundary count as on it, so that
/// an intruder placed exactly on a boundary is classified the same whatever atan2 rounds.
const BOUNDARY_SNAP_RAD: f64 = 1e-9;

/// The sector (0..6) of an intruder at relative bearing `theta_rad` in (-pi, pi].
#[inline]
pub fn sector_of(theta_rad: f64) -> usize {
    let b15 = 15f64.to_radians();
    let b110 = 110f64.to_radians();
    let mut t = theta_rad;
    for b in [0.0, b15, -b15, b110, -b110, PI, -PI] {
        if (t - b).abs() < BOUNDARY_SNAP_RAD {
            t = b;
        }
    }
    if t >= 0.0 {
        if t <= b15 {
            0
        } else if t <= b110 {
            1
        } else {
            2
        }
    } else if t == -PI {
        // -180 and +180 are the same direction: dead astern is sector 2 ((110, 180]).
        2
    } else if t < -b110 {
        3
    } else if t < -b15 {
        4
    } else {
        5
    }
}

/// How close (as the sine of the angle) an offset may come to a sector boundary before
/// `sector_of_offset` declines to classify it: far above the ~1e-14 rad by which the
/// atan2 route can differ from the exact angle, plus `BOUNDARY_SNAP_RAD`.
pub(crate) const OFFSET_MARGIN: f64 = 1e-7;

/// (sin, cos) of the 15 and 110 degree sector boundaries, as `sector_of_offset` weighs
/// them: one definition, so that the SIMD classifier multiplies by the same bits.
#[inline]
pub(crate) fn boundary_sin_cos() -> [(f64, f64); 2] {
    [15f64.to_radians().sin_cos(), 110f64.to_radians().sin_cos()]
}

/// The sector of an intruder at offset `rel` from an ownship heading along `heading`
/// (any length; `scale` is `|rel| |heading|`), without atan2: the same answer as
/// `sector_of` on the atan2 angle, or `None` within `OFFSET_MARGIN` of a boundary (or
/// for a zero offset), where the caller must take the atan2 route to agree with it.
#[inline]
pub fn sector_of_offset(rel: Vec2, heading: Vec2, scale: f64) -> Option<usize> {
    // The relative bearing theta (clockwise from the heading) in components: ahead
    // |rel||h| cos(theta) and to the right |rel||h| sin(theta).
    let ahead = rel.dot(heading);
    let right = rel.cross(heading);
    let m = OFFSET_MARGIN * scale;
    let side = right.abs();
    // |r||h| sin(|theta| - 15 deg) and sin(|theta| - 110 deg): each changes sign only at
    // its boundary while |theta| is in (0, pi).
    let [(s15, c15), (s110, c110)] = boundary_sin_cos();
    let past15 = c15 * side - s15 * ahead;
    let past110 = c110 * side - s110 * ahead;
    // Comparisons that are false for NaN, so that NaN falls back as well; `&` rather
    // than `&&`, which would branch on each.
    let clear = (side > m) & (past15.abs() > m) & (past110.abs() > m);
    let k = usize::from(past15 > 0.0) + usize::from(past110 > 0.0);
    clear.then_some(if right > 0.0 { k } else { 5 - k })
}

/// The middle angle of sector `k`, radians: the theta of an empty sector's filler.
pub fn sector_middle_rad(k: usize) -> f64 {
    const MID_DEG: [f64; NUM_SECTORS] = [7.5, 62.5, 145.0, -145.0, -62.5, -7.5];
    MID_DEG[k].to_radians()
}

/// The SI scales the features are normalised by.
#[derive(Debug, Clone, Copy)]
pub struct ObsScales {
    /// Minimum separation, m.
    pub d_min_m: f64,
    /// Detection radius, m.
    pub d_det_m: f64,
    /// Slowest speed, m/s.
    pub v_min_mps: f64,
    /// Fastest speed, m/s.
    pub v_max_mps: f64,
    /// Cap on time to CPA, s.
    pub tcpa_cap_s: f64,
}

impl ObsScales {
    #[inline]
    fn v_r(&self, v_own: f64, v_intr: f64) -> f32 {
        ((self.v_max_mps - (v_own - v_intr)) / (self.v_max_mps - self.v_min_mps)) as f32
    }
}

/// Writes one intruder row: d_cpa/d_min, t_cpa in minutes, theta, d/d_min, v_r.
/// `r` and `w` are the intruder's position and velocity relative to the ownship.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn write_sector_row(
    out: &mut [f32],
    sc: &ObsScales,
    r: Vec2,
    w: Vec2,
    theta_rad: f64,
    d_m: f64,
    v_own_mps: f64,
    v_intr_mps: f64,
) {
    let c = cpa(r, w, sc.tcpa_cap_s);
    out[0] = (c.d_m / sc.d_min_m) as f32;
    out[1] = (c.t_s / 60.0) as f32;
    out[2] = theta_rad as f32;
    out[3] = (d_m / sc.d_min_m) as f32;
    out[4] = sc.v_r(v_own_mps, v_intr_mps);
}

/// Writes the "far away" filler of an empty sector `k`.
#[inline]
pub fn write_empty_row(out: &mut [f32], sc: &ObsScales, k: usize) {
    let far = (sc.d_det_m / sc.d_min_m) as f32;
    out[0] = far;
    out[1] = (sc.tcpa_cap_s / 60.0) as f32;
    out[2] = sector_middle_rad(k) as f32;
    out[3] = far;
    out[4] = sc.v_r(0.0, 0.0);
}

/// Writes the ownship row: d_target/d_min, d_closest/d_min, track, bearing, airspeed.
#[inline]
pub fn write_own_row(
    out: &mut [f32],
    sc: &ObsScales,
    d_target_m: f64,
    d_closest_m: f64,
    track_rad: f64,
    bearing_rad: f64,
    v_mps: f64,
) {
    out[0] = (d_target_m / sc.d_min_m) as f32;
    out[1] = (d_closest_m.min(sc.d_det_m) / sc.d_min_m) as f32;
    out[2] = track_rad as f32;
    out[3] = bearing_rad as f32;
    out[4] = ((sc.v_max_mps - v_mps) / (sc.v_max_mps - sc.v_min_mps)) as f32;
}

/// What an ownship perceives of the closest intruder in one sector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Intruder position relative to the ownship, m.
    pub rel_pos: Vec2,
    /// Intruder velocity relative to the ownship, m/s.
    pub rel_vel: Vec2,
    /// Relative bearing, rad in (-pi, pi].
    pub theta_rad: f64,
    /// Distance, m.
    pub d_m: f64,
    /// The intruder's speed, m/s.
    pub speed_mps: f64,
}

/// The ownship's own state, as its observation row needs it.
#[derive(Debug, Clone, Copy)]
pub struct OwnView<'a> {
    /// Position, m.
    pub pos: Vec2,
    /// Distance to target, m.
    pub d_target_m: f64,
    /// Bearing to target, rad.
    pub bearing_rad: f64,
    /// Flown track, rad.
    pub track_rad: f64,
    /// Flown speed, m/s.
    pub speed_mps: f64,
    /// Distance to the closest intruder as perceived, m.
    pub d_closest_m: f64,
    /// The sector's edges (for "boundary40").
    pub edges: &'a BoundaryEdges,
}

/// Writes one flight's whole observation in a sector `layout`: the sector rows (a contact
/// or the empty filler), the ownship row, and the layout's extra rows. Knn layouts are
/// written by [`knn::KnnPass`] instead, so this leaves their rows untouched.
pub fn write_observation(
    row: &mut [f32],
    layout: ObsLayout,
    sc: &ObsScales,
    own: &OwnView,
    contacts: &[Option<Contact>; NUM_SECTORS],
) {
    if layout.knn_shape().is_some() {
        return;
    }
    for (s, c) in contacts.iter().enumerate() {
        let out = &mut row[s * SECTOR_FEATURES..(s + 1) * SECTOR_FEATURES];
        match c {
            None => write_empty_row(out, sc, s),
            Some(c) => write_sector_row(
                out,
                sc,
                c.rel_pos,
                c.rel_vel,
                c.theta_rad,
                c.d_m,
                own.speed_mps,
                c.speed_mps,
            ),
        }
    }
    write_own_rows(row, layout, sc, own);
}

/// Writes what follows the sector rows of a sector `layout`'s observation: the ownship
/// row and the layout's extra rows.
// Always inlined, the boundary row apart: called, the caller's `OwnView` went through the
// stack in 8-byte stores that the row's 16-byte loads waited on (a failed store
// forward), 13% of a thesis-10 step.
#[inline(always)]
pub fn write_own_rows(row: &mut [f32], layout: ObsLayout, sc: &ObsScales, own: &OwnView) {
    write_own_row(
        &mut row[NUM_SECTORS * SECTOR_FEATURES..THESIS35_DIM],
        sc,
        own.d_target_m,
        own.d_closest_m,
        own.track_rad,
        own.bearing_rad,
        own.speed_mps,
    );
    if layout == ObsLayout::Boundary40 {
        write_boundary_rows(row, sc, own);
    }
}

/// The boundary40 layout's extra row of `write_own_rows`.
fn write_boundary_rows(row: &mut [f32], sc: &ObsScales, own: &OwnView) {
    let (d_exit, d_edge) = own
        .edges
        .distances(own.pos, Vec2::from_compass(own.track_rad));
    write_boundary_row(
        &mut row[THESIS35_DIM..],
        sc,
        crate::units::wrap_pi(own.track_rad - own.bearing_rad),
        d_exit,
        own.d_target_m,
        d_edge,
    );
}

/// A convex sector's edges, each a vertex and the edge's outward unit normal, taken once
/// (when the sector is set) for [`BoundaryEdges::distances`], which every flight of every
/// step of the boundary40 and knn layouts asks: a square root and a division an edge
/// fewer a flight than taking them there.
#[derive(Debug, Clone, Default)]
pub struct BoundaryEdges {
    /// The edges of non-zero length, in order.
    edges: Vec<(Vec2, Vec2)>,
    /// Fewer than three vertices: no polygon, and every distance 0.
    degenerate: bool,
}

impl BoundaryEdges {
    /// The edges of the polygon `vertices` (convex, either orientation).
    pub fn of(vertices: &[Vec2]) -> Self {
        let n = vertices.len();
        let area2: f64 = (0..n)
            .map(|i| vertices[i].cross(vertices[(i + 1) % n]))
            .sum();
        let orient = if area2 >= 0.0 { 1.0 } else { -1.0 };
        let edges = (0..n)
            .filter_map(|i| {
                let a = vertices[i];
                let e = vertices[(i + 1) % n] - a;
                let len = e.norm();
                // Outward unit normal (counter-clockwise: (dy, -dx)).
                (len > 0.0).then(|| (a, Vec2::new(e.y, -e.x) * (orient / len)))
            })
            .collect();
        Self {
            edges,
            degenerate: n < 3,
        }
    }

    /// Where a ray from `p` (inside the polygon) along the unit vector `u` leaves it, and
    /// how far `p` is from the nearest edge, both m: `(along-ray distance to the boundary,
    /// perpendicular distance to the nearest edge)`. A point outside or on the boundary
    /// gives 0 for both.
    #[inline]
    pub fn distances(&self, p: Vec2, u: Vec2) -> (f64, f64) {
        if self.degenerate {
            return (0.0, 0.0);
        }
        let mut t_exit = f64::INFINITY;
        let mut d_edge = f64::INFINITY;
        for &(a, nrm) in &self.edges {
            let inside = -nrm.dot(p - a); // > 0 inside this edge's half-plane
            if inside <= 0.0 {
                return (0.0, 0.0);
            }
            d_edge = d_edge.min(inside);
            let closing = nrm.dot(u);
            if closing > 0.0 {
                t_exit = t_exit.min(inside / closing);
            }
        }
        (t_exit.min(f64::MAX), d_edge)
    }
}

/// Writes the "boundary40" extra row: sin and cos of the signed track error
/// `wrap(track - bearing)`, the along-track distance to the boundary on the current track
/// over d_min (capped at d_det / d_min), that exit distance minus the distance to target
/// over d_min (clamped to +-d_det / d_min; about 0 when flying at the target, negative
/// when the current track leaves the sector before the target's distance), and the
/// distance to the nearest boundary edge over d_min (capped at d_det / d_min).
#[inline]
pub fn write_boundary_row(
    out: &mut [f32],
    sc: &ObsScales,
    track_error_rad: f64,
    d_exit_m: f64,
    d_target_m: f64,
    d_edge_m: f64,
) {
    (out[0], out[1]) = sincos::sin_cos_f32(track_error_rad);
    write_boundary_distances(&mut out[2..], sc, d_exit_m, d_target_m, d_edge_m);
}

/// The boundary40 row past its sin and cos ([`write_boundary_row`]'s last three).
#[inline]
pub fn write_boundary_distances(
    out: &mut [f32],
    sc: &ObsScales,
    d_exit_m: f64,
    d_target_m: f64,
    d_edge_m: f64,
) {
    let cap = sc.d_det_m / sc.d_min_m;
    out[0] = (d_exit_m / sc.d_min_m).min(cap) as f32;
    out[1] = ((d_exit_m - d_target_m) / sc.d_min_m).clamp(-cap, cap) as f32;
    out[2] = (d_edge_m / sc.d_min_m).min(cap) as f32;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sectors_by_direction() {
        let d = |x: f64| x.to_radians();
        assert_eq!(sector_of(0.0), 0, "dead ahead is head-on right");
        assert_eq!(sector_of(d(90.0)), 1, "right");
        assert_eq!(sector_of(PI), 2, "behind");
        assert_eq!(sector_of(d(-90.0)), 4, "left");
        assert_eq!(sector_of(d(-5.0)), 5);
        assert_eq!(sector_of(d(-150.0)), 3);
    }

    #[test]
    fn sector_boundaries_are_exact() {
        let d = |x: f64| x.to_radians();
        assert_eq!(sector_of(d(15.0)), 0);
        assert_eq!(sector_of(d(15.0) + 1e-6), 1);
        assert_eq!(sector_of(d(110.0)), 1);
        assert_eq!(sector_of(d(110.0) + 1e-6), 2);
        assert_eq!(sector_of(d(180.0)), 2);
        assert_eq!(sector_of(-PI), 2);
        assert_eq!(sector_of(d(-180.0) + 1e-6), 3);
        assert_eq!(sector_of(d(-110.0)), 4);
        assert_eq!(sector_of(d(-110.0) - 1e-6), 3);
        assert_eq!(sector_of(d(-15.0)), 5);
        assert_eq!(sector_of(d(-15.0) - 1e-6), 4);
        assert_eq!(sector_of(-1e-6), 5);
        // atan2 noise around a boundary does not move the sector.
        assert_eq!(sector_of(d(15.0) + 1e-12), 0);
        assert_eq!(sector_of(-1e-13), 0);
    }

    /// The sector the simulator took before `sector_of_offset`: atan2, then `sector_of`.
    fn by_atan2(rel: Vec2, track_rad: f64) -> usize {
        let theta =
            crate::units::wrap_pi(crate::geometry::bearing_rad(Vec2::default(), rel) - track_rad);
        sector_of(theta)
    }

    #[test]
    fn offset_classification_agrees_with_atan2_on_random_offsets() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let (mut checked, mut declined) = (0u32, 0u32);
        for _ in 0..2_000_000 {
            let track = rng.random_range(0.0..std::f64::consts::TAU);
            let scale = 10f64.powf(rng.random_range(-3.0..6.0));
            let rel = Vec2::new(
                rng.random_range(-1.0..1.0) * scale,
                rng.random_range(-1.0..1.0) * scale,
            );
            let h = Vec2::from_compass(track) * rng.random_range(100.0..300.0);
            match sector_of_offset(rel, h, rel.norm() * h.norm()) {
                Some(k) => {
                    assert_eq!(k, by_atan2(rel, track), "{rel:?} track {track}");
                    checked += 1;
                }
                None => declined += 1,
            }
        }
        // Only offsets within 1e-7 rad of one of 7 boundaries are left to atan2.
        assert!(declined < 100, "{declined} of {checked}");
    }

    #[test]
    fn offset_classification_agrees_with_atan2_at_the_boundaries() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let bounds: [f64; 7] = [0.0, 15.0, -15.0, 110.0, -110.0, 180.0, -180.0];
        let nudges = [
            0.0, 1e-15, 1e-12, 1e-9, 2e-9, 1e-8, 1e-7, 1.1e-7, 2e-7, 1e-6, 1e-4,
        ];
        let (mut checked, mut declined) = (0u32, 0u32);
        for _ in 0..20_000 {
            let track = rng.random_range(0.0..std::f64::consts::TAU);
            let dist = rng.random_range(1.0..100_000.0);
            for b in bounds {
                for nudge in nudges {
                    for sign in [-1.0, 1.0] {
                        let dir = track + b.to_radians() + sign * nudge;
                        let rel = Vec2::from_compass(dir) * dist;
                        let h = Vec2::from_compass(track) * 230.0;
                        match sector_of_offset(rel, h, rel.norm() * h.norm()) {
                            Some(k) => {
                                let want = by_atan2(rel, track);
                                assert_eq!(k, want, "bound {b} nudge {sign}{nudge:e}");
                                checked += 1;
                            }
                            None => {
                                // The band left to atan2 is narrow: 1e-7 rad.
                                assert!(nudge < 2e-7, "bound {b} nudge {sign}{nudge:e}");
                                declined += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(
            checked > 0 && declined > 0,
            "{checked} checked, {declined} declined"
        );
        // A zero offset has no bearing: always the atan2 route.
        let h = Vec2::from_compass(1.0);
        assert_eq!(sector_of_offset(Vec2::default(), h, 0.0), None);
    }

    #[test]
    fn layouts_by_name() {
        for l in ObsLayout::ALL {
            assert_eq!(ObsLayout::from_name(l.name()), Some(l));
        }
        for l in [ObsLayout::Thesis35, ObsLayout::Boundary40] {
            assert!(l.dim() <= 40, "fits the IPC record");
        }
        assert_eq!(ObsLayout::Boundary40.dim(), 40);
        assert_eq!(ObsLayout::Knn8.dim(), 8 * 11 + 11);
        assert_eq!(ObsLayout::Knn16.dim(), 16 * 11 + 11);
        for l in [ObsLayout::Knn8, ObsLayout::Knn16] {
            let shape = l.knn_shape().expect("knn");
            assert_eq!(knn::KnnShape::from_dim(l.dim()), Some(shape));
        }
        assert_eq!(knn::KnnShape::from_dim(35), None);
        assert_eq!(knn::KnnShape::from_dim(40), None);
        assert_eq!(ObsLayout::default(), ObsLayout::Thesis35);
        assert_eq!(ObsLayout::from_name("wide40"), None);
    }

    #[test]
    fn boundary_distances_of_a_square() {
        // 10 x 10 square, clockwise on purpose.
        let sq = [
            Vec2::new(0.0, 0.0),
            Vec2::new(0.0, 10.0),
            Vec2::new(10.0, 10.0),
            Vec2::new(10.0, 0.0),
        ];
        let p = Vec2::new(2.0, 3.0);
        let east = Vec2::from_compass(std::f64::consts::FRAC_PI_2);
        let (t, d) = BoundaryEdges::of(&sq).distances(p, east);
        assert!((t - 8.0).abs() < 1e-9, "{t}");
        assert!((d - 2.0).abs() < 1e-9, "{d}");
        let north = Vec2::from_compass(0.0);
        let (t, _) = BoundaryEdges::of(&sq).distances(p, north);
        assert!((t - 7.0).abs() < 1e-9, "{t}");
        let mut rev = sq;
        rev.reverse();
        assert_eq!(
            BoundaryEdges::of(&rev).distances(p, east),
            BoundaryEdges::of(&sq).distances(p, east)
        );
        // Outside: zeros.
        assert_eq!(
            BoundaryEdges::of(&sq).distances(Vec2::new(-1.0, 3.0), east),
            (0.0, 0.0)
        );
        let sc = ObsScales {
            d_min_m: 1.0,
            d_det_m: 6.0,
            v_min_mps: 400.0,
            v_max_mps: 500.0,
            tcpa_cap_s: 600.0,
        };
        let mut row = [0f32; BOUNDARY_FEATURES];
        write_boundary_row(&mut row, &sc, -FRAC_PI_2_F, 8.0, 3.0, 2.0);
        assert_eq!(row, [-1.0, (-FRAC_PI_2_F).cos() as f32, 6.0, 5.0, 2.0]);
    }
    const FRAC_PI_2_F: f64 = std::f64::consts::FRAC_PI_2;

    #[test]
    fn filler_values() {
        let sc = ObsScales {
            d_min_m: 5.0,
            d_det_m: 30.0,
            v_min_mps: 400.0,
            v_max_mps: 500.0,
            tcpa_cap_s: 600.0,
        };
        let mut row = [0f32; 5];
        write_empty_row(&mut row, &sc, 1);
        assert_eq!(row, [6.0, 10.0, 62.5f64.to_radians() as f32, 6.0, 5.0]);
        write_empty_row(&mut row, &sc, 3);
        assert_eq!(row[2], (-145f64).to_radians() as f32);
        // Middles lie inside their own sector.
        for k in 0..NUM_SECTORS {
            assert_eq!(sector_of(sector_middle_rad(k)), k);
        }
    }
}
