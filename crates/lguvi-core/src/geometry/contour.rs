//! Footprint polygons: repair of invalid contours, exact point-to-polygon distance, and the
//! 20 m contour-buffer zone geometry (geo's `buffer`, and geo's sweep for simplicity).
//!
//! Zone *membership* is decided by the exact distance (`distance_to_polygon_m(p) <= 20`), the
//! mathematical definition of a 20 m buffer. The buffer polygon from geo's `buffer` is kept as
//! the zone's *geometry* (for plots, recordings and users' own tools); its round joins
//! approximate arcs from inside, so it agrees with the exact rule everywhere except within
//! [`BUFFER_TOLERANCE_M`] inside the boundary and 1 µm outside it (geo's overlay snaps vertices
//! by ~5e-8 m), as `tests/it/zones.rs` checks.

use geo::algorithm::buffer::{BufferStyle, LineJoin};
use geo::algorithm::sweep::Cross;
use geo::{Buffer, Coord, Intersections, Line, LineString, MultiPolygon, Polygon};
use serde::Serialize;

use super::prim::{P2, aabb, orient, point_in_polygon, segment_distance_sq, shoelace};

/// How far inside the true 20 m offset the buffer polygon's arcs may lie. The round-join
/// resolution we ask geo for is 0.01 m; the bound leaves room for its arc approximation.
pub const BUFFER_TOLERANCE_M: f64 = 0.02;

/// Below this shoelace area (m²) a ring is degenerate.
pub const MIN_AREA_M2: f64 = 1e-6;

/// What the builder had to do to a contour before using it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContourStatus {
    /// Used as read (consecutive duplicate points removed).
    Valid,
    /// Not simple (self-intersecting or folding back): replaced by its convex hull.
    Repaired,
    /// Fewer than 3 distinct points, or zero area (also after taking the hull): replaced by
    /// the footprint box.
    FallbackBox,
}

impl ContourStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            ContourStatus::Valid => "valid",
            ContourStatus::Repaired => "repaired",
            ContourStatus::FallbackBox => "fallback_box",
        }
    }
}

/// A simple polygon ring (open, at least 3 points, non-zero area).
#[derive(Debug, Clone, PartialEq)]
pub struct Ring {
    pub points: Vec<[f64; 2]>,
    /// Axis-aligned bounds [x_min, y_min, x_max, y_max], for quick rejection.
    pub bounds: [f64; 4],
}

impl Ring {
    fn new(points: Vec<[f64; 2]>) -> Ring {
        let bounds = aabb(&points);
        Ring { points, bounds }
    }

    /// Even-odd point in polygon (boundary points may land either way; the distance rule
    /// below makes that irrelevant because the boundary distance is 0).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        if p[0] < self.bounds[0]
            || p[0] > self.bounds[2]
            || p[1] < self.bounds[1]
            || p[1] > self.bounds[3]
        {
            return false;
        }
        point_in_polygon(p, &self.points)
    }

    /// Exact Euclidean distance from `p` to the polygon, 0 inside.
    pub fn distance_m(&self, p: [f64; 2]) -> f64 {
        if self.contains(p) {
            return 0.0;
        }
        let pts = &self.points;
        let mut best = f64::INFINITY;
        let mut j = pts.len() - 1;
        for i in 0..pts.len() {
            best = best.min(segment_distance_sq(p, pts[j], pts[i]));
            j = i;
        }
        best.sqrt()
    }

    pub fn area_m2(&self) -> f64 {
        shoelace(&self.points).abs()
    }

    pub fn to_geo(&self) -> Polygon<f64> {
        let coords: Vec<Coord<f64>> = self
            .points
            .iter()
            .map(|p| Coord { x: p[0], y: p[1] })
            .collect();
        Polygon::new(LineString::new(coords), vec![])
    }
}

/// Only the pairwise reference test uses it now.
#[cfg(test)]
fn on_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> bool {
    p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// Closed-segment intersection test (touching counts).
/// Only the pairwise reference test uses it now.
#[cfg(test)]
fn segments_intersect(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
    {
        return true;
    }
    (o1 == 0.0 && on_segment(a, b, c))
        || (o2 == 0.0 && on_segment(a, b, d))
        || (o3 == 0.0 && on_segment(c, d, a))
        || (o4 == 0.0 && on_segment(c, d, b))
}

/// The most vertices a contour may have, as read: a contour over it is
/// refused as a bad record, not slowly repaired (docs/bad-input.md). Real footprints have tens to
/// hundreds; the builder is n log n in the vertex count, so the cap bounds memory and the
/// sweep's worst case (edges overlapping in x without crossing), not typical time.
pub const MAX_CONTOUR_VERTICES: usize = 20_000;

/// One edge of a ring, with its index, for geo's sweep.
#[derive(Clone, Copy, Debug)]
struct Edge {
    index: usize,
    line: Line<f64>,
}

impl Cross for Edge {
    type Scalar = f64;

    fn line(&self) -> Line<f64> {
        self.line
    }
}

/// True when no two edges of the closed ring meet except adjacent edges at their shared vertex.
///
/// The pairs of edges that meet come from geo's sweep-line [`Intersections`] (a simplified
/// Bentley–Ottmann, O((n + m) log n) with m the pairs overlapping in x), not from comparing every
/// pair: that was O(n²), 68 s for one 100 000-vertex contour.
pub fn is_simple(points: &[[f64; 2]]) -> bool {
    let n = points.len();
    let edge = |i: usize| (points[i], points[(i + 1) % n]);
    for i in 0..n {
        let (a, b) = edge(i);
        // Adjacent edge folding back onto this one (a spike) also breaks simplicity.
        let (_, c) = edge((i + 1) % n);
        if orient(a, b, c) == 0.0
            && ((c[0] - b[0]) * (a[0] - b[0]) + (c[1] - b[1]) * (a[1] - b[1])) > 0.0
        {
            return false;
        }
    }
    let edges: Vec<Edge> = (0..n)
        .map(|i| {
            let (a, b) = edge(i);
            Edge {
                index: i,
                line: Line::new(Coord { x: a[0], y: a[1] }, Coord { x: b[0], y: b[1] }),
            }
        })
        .collect();
    for (e1, e2, _) in Intersections::from_iter(edges) {
        let (i, j) = (e1.index.min(e2.index), e1.index.max(e2.index));
        let adjacent = j == i + 1 || (i == 0 && j == n - 1);
        // Adjacent edges always meet at their shared vertex; their folding back is the spike
        // test above.
        if !adjacent {
            return false;
        }
    }
    true
}

/// Andrew's monotone chain, counter-clockwise, no collinear points.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && orient(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The footprint box: centred on the object's position, half sizes at least 0.5 m.
pub fn footprint_box(center: P2, dimension: [f64; 3]) -> Vec<P2> {
    let hx = (dimension[0] / 2.0).max(0.5);
    let hy = (dimension[1] / 2.0).max(0.5);
    super::prim::box_corners(center, [hx, hy])
}

/// Turns a contour as read into a usable ring, saying what it had to do.
pub fn repair_contour(
    contour: &[[f64; 2]],
    center: [f64; 2],
    dimension: [f64; 3],
) -> (Ring, ContourStatus) {
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(contour.len());
    for &p in contour {
        if pts.last() != Some(&p) {
            pts.push(p);
        }
    }
    if pts.len() > 1 && pts.first() == pts.last() {
        pts.pop();
    }
    let fallback = || {
        (
            Ring::new(footprint_box(center, dimension)),
            ContourStatus::FallbackBox,
        )
    };
    if pts.len() < 3 {
        return fallback();
    }
    // Simplicity first: a bow-tie's signed area is zero, yet its hull is the footprint meant.
    if !is_simple(&pts) {
        let hull = convex_hull(&pts);
        if hull.len() < 3 || shoelace(&hull).abs() < MIN_AREA_M2 {
            return fallback();
        }
        return (Ring::new(hull), ContourStatus::Repaired);
    }
    if shoelace(&pts).abs() < MIN_AREA_M2 {
        return fallback();
    }
    (Ring::new(pts), ContourStatus::Valid)
}

/// The 20 m (or `radius_m`) contour buffer as geo computes it, exterior rings only.
pub fn buffer_rings(ring: &Ring, radius_m: f64) -> Vec<Vec<[f64; 2]>> {
    let style = BufferStyle::new(radius_m).line_join(LineJoin::Round(0.01));
    let mp: MultiPolygon<f64> = ring.to_geo().buffer_with_style(style);
    mp.0.iter()
        .map(|poly| {
            let mut pts: Vec<[f64; 2]> = poly.exterior().coords().map(|c| [c.x, c.y]).collect();
            if pts.len() > 1 && pts.first() == pts.last() {
                pts.pop();
            }
            pts
        })
        .collect()
}

/// Point-in-buffer-polygon membership (the approximate rule the tolerance test compares).
pub fn in_buffer(rings: &[Vec<[f64; 2]>], p: [f64; 2]) -> bool {
    rings
        .iter()
        .any(|r| r.len() >= 3 && Ring::new(r.clone()).contains(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    const SQUARE: [[f64; 2]; 4] = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];

    #[test]
    fn distance_is_zero_inside_and_exact_outside() {
        let (ring, st) = repair_contour(&SQUARE, [5.0, 5.0], [10.0, 10.0, 5.0]);
        assert_eq!(st, ContourStatus::Valid);
        assert_eq!(ring.distance_m([5.0, 5.0]), 0.0);
        assert!((ring.distance_m([20.0, 5.0]) - 10.0).abs() < 1e-12);
        assert!((ring.distance_m([13.0, 14.0]) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn repair_rules() {
        let bowtie = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]];
        let (ring, st) = repair_contour(&bowtie, [5.0, 5.0], [10.0, 10.0, 1.0]);
        assert_eq!(st, ContourStatus::Repaired);
        assert!((ring.area_m2() - 100.0).abs() < 1e-9);
        let (ring, st) = repair_contour(&[[0.0, 0.0], [1.0, 1.0]], [3.0, 4.0], [4.0, 2.0, 1.0]);
        assert_eq!(st, ContourStatus::FallbackBox);
        assert!((ring.area_m2() - 8.0).abs() < 1e-9);
        let line = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        assert_eq!(
            repair_contour(&line, [0.0, 0.0], [0.0, 0.0, 0.0]).1,
            ContourStatus::FallbackBox
        );
        let closed = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [0.0, 10.0],
            [0.0, 0.0],
        ];
        let (ring, st) = repair_contour(&closed, [5.0, 5.0], [10.0, 10.0, 5.0]);
        assert_eq!((st, ring.points.len()), (ContourStatus::Valid, 4));
    }

    /// The pairwise test `is_simple` replaced, as the reference it must agree with.
    fn is_simple_pairwise(points: &[[f64; 2]]) -> bool {
        let n = points.len();
        let edge = |i: usize| (points[i], points[(i + 1) % n]);
        for i in 0..n {
            let (a, b) = edge(i);
            let (_, c) = edge((i + 1) % n);
            if orient(a, b, c) == 0.0
                && ((c[0] - b[0]) * (a[0] - b[0]) + (c[1] - b[1]) * (a[1] - b[1])) > 0.0
            {
                return false;
            }
            for j in (i + 2)..n {
                if i == 0 && j == n - 1 {
                    continue;
                }
                let (c, d) = edge(j);
                if segments_intersect(a, b, c, d) {
                    return false;
                }
            }
        }
        true
    }

    #[test]
    fn the_sweep_agrees_with_the_pairwise_test() {
        // Random rings on a small integer grid: many touchings, collinear overlaps, spikes.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut simple, mut not) = (0, 0);
        for _ in 0..20_000 {
            let n = 3 + (next() % 7) as usize;
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|_| [(next() % 6) as f64, (next() % 6) as f64])
                .collect();
            let want = is_simple_pairwise(&pts);
            assert_eq!(is_simple(&pts), want, "{pts:?}");
            if want {
                simple += 1;
            } else {
                not += 1;
            }
        }
        assert!(simple > 500 && not > 500, "{simple} simple, {not} not");
    }

    #[test]
    fn simplicity() {
        assert!(is_simple(&SQUARE));
        assert!(!is_simple(&[
            [0.0, 0.0],
            [10.0, 10.0],
            [10.0, 0.0],
            [0.0, 10.0]
        ]));
        let l_shape = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 4.0],
            [4.0, 4.0],
            [4.0, 10.0],
            [0.0, 10.0],
        ];
        assert!(is_simple(&l_shape));
        // A spike folding back along its own edge.
        assert!(!is_simple(&[
            [0.0, 0.0],
            [10.0, 0.0],
            [5.0, 0.0],
            [5.0, 5.0]
        ]));
    }

    #[test]
    fn buffer_matches_offset() {
        let (ring, _) = repair_contour(&SQUARE, [5.0, 5.0], [10.0, 10.0, 5.0]);
        let rings = buffer_rings(&ring, 20.0);
        assert_eq!(rings.len(), 1);
        assert!(in_buffer(&rings, [29.9, 5.0]));
        assert!(!in_buffer(&rings, [30.1, 5.0]));
        let diag = 10.0 + 19.9 / 2f64.sqrt();
        assert!(in_buffer(&rings, [diag, diag]));
    }
}
