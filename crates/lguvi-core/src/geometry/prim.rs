//! The 2-D primitives every part of the workspace shares: points, boxes, the signed area,
//! orientation, even-odd point in polygon, point–segment and polygon–polygon distances, line
//! clipping. Polygons are open rings (no repeated closing point).

pub type P2 = [f64; 2];

/// `[x_min, y_min, x_max, y_max]`.
pub type Aabb = [f64; 4];

/// Signed area (counter-clockwise positive).
pub fn shoelace(points: &[P2]) -> f64 {
    let n = points.len();
    let mut s = 0.0;
    for i in 0..n {
        let (a, b) = (points[i], points[(i + 1) % n]);
        s += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * s
}

/// Makes a ring counter-clockwise.
pub fn ensure_ccw(poly: &mut [P2]) {
    if shoelace(poly) < 0.0 {
        poly.reverse();
    }
}

/// Twice the signed area of the triangle `a`, `b`, `c` (positive when counter-clockwise).
pub fn orient(a: P2, b: P2, c: P2) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

/// Even-odd point in polygon (a boundary point may land either way).
pub fn point_in_polygon(p: P2, poly: &[P2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0];
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Squared distance from `p` to the segment `a`–`b`: the exact zone rule's (the square root
/// is taken once per ring); the generator uses [`segment_distance`].
pub fn segment_distance_sq(p: P2, a: P2, b: P2) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a[0] + t * dx - p[0], a[1] + t * dy - p[1]);
    cx * cx + cy * cy
}

/// Distance from `p` to the segment `a`–`b` (`hypot`): the generator's, whose layouts pin its
/// last bits; the zone rule uses [`segment_distance_sq`].
pub fn segment_distance(p: P2, a: P2, b: P2) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Whether the segments properly cross (touching does not count).
fn segments_cross(a: P2, b: P2, c: P2, d: P2) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    ((d1 > 0.0) != (d2 > 0.0)) && ((d3 > 0.0) != (d4 > 0.0))
}

/// Minimum distance between two segments (0 when they cross).
pub fn segments_distance(a: P2, b: P2, c: P2, d: P2) -> f64 {
    if segments_cross(a, b, c, d) {
        return 0.0;
    }
    segment_distance(a, c, d)
        .min(segment_distance(b, c, d))
        .min(segment_distance(c, a, b))
        .min(segment_distance(d, a, b))
}

/// Distance between two simple polygons (0 when they overlap or one contains the other).
pub fn polygon_clearance(a: &[P2], b: &[P2]) -> f64 {
    if a.iter().any(|&p| point_in_polygon(p, b)) || b.iter().any(|&p| point_in_polygon(p, a)) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    let (na, nb) = (a.len(), b.len());
    for i in 0..na {
        let (p, q) = (a[i], a[(i + 1) % na]);
        for j in 0..nb {
            best = best.min(segments_distance(p, q, b[j], b[(j + 1) % nb]));
            if best == 0.0 {
                return 0.0;
            }
        }
    }
    best
}

/// True when every vertex of `inner` lies inside `outer` at least `margin` from its boundary
/// (sufficient for a convex `outer`).
pub fn inside_with_margin(inner: &[P2], outer: &[P2], margin: f64) -> bool {
    let n = outer.len();
    inner.iter().all(|&p| {
        point_in_polygon(p, outer)
            && (0..n).all(|i| segment_distance(p, outer[i], outer[(i + 1) % n]) >= margin)
    })
}

/// The corners of the axis-aligned box of half sizes `half` around `center`, counter-clockwise
/// from the lower left.
pub fn box_corners(center: P2, half: P2) -> Vec<P2> {
    let (x, y, hx, hy) = (center[0], center[1], half[0], half[1]);
    vec![
        [x - hx, y - hy],
        [x + hx, y - hy],
        [x + hx, y + hy],
        [x - hx, y + hy],
    ]
}

/// The bounds of the points.
pub fn aabb(poly: &[P2]) -> Aabb {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in poly {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].min(p[1]);
        b[2] = b[2].max(p[0]);
        b[3] = b[3].max(p[1]);
    }
    b
}

/// Gap between two boxes (0 when they overlap).
pub fn aabb_gap(a: &Aabb, b: &Aabb) -> f64 {
    let dx = (a[0] - b[2]).max(b[0] - a[2]).max(0.0);
    let dy = (a[1] - b[3]).max(b[1] - a[3]).max(0.0);
    dx.hypot(dy)
}

/// Clips the infinite line `p + t·u` to a box; returns the segment inside, if any.
pub fn clip_line(p: P2, u: P2, b: &Aabb) -> Option<(P2, P2)> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..2 {
        let (lo, hi) = (b[k], b[k + 2]);
        if u[k].abs() < 1e-12 {
            if p[k] < lo || p[k] > hi {
                return None;
            }
        } else {
            let (a, c) = ((lo - p[k]) / u[k], (hi - p[k]) / u[k]);
            t0 = t0.max(a.min(c));
            t1 = t1.min(a.max(c));
        }
    }
    (t1 > t0).then(|| {
        (
            [p[0] + t0 * u[0], p[1] + t0 * u[1]],
            [p[0] + t1 * u[0], p[1] + t1 * u[1]],
        )
    })
}

/// True when every vertex lies inside the box at least `margin` from its sides.
pub fn within_bounds(poly: &[P2], b: &Aabb, margin: f64) -> bool {
    poly.iter().all(|p| {
        p[0] >= b[0] + margin
            && p[0] <= b[2] - margin
            && p[1] >= b[1] + margin
            && p[1] <= b[3] - margin
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rect;

    #[test]
    fn clearance_and_containment() {
        let a = rect([0.0, 0.0], 2.0, 2.0, 0.0);
        let b = rect([5.0, 0.0], 2.0, 2.0, 0.0);
        assert!((polygon_clearance(&a, &b) - 3.0).abs() < 1e-9);
        let c = rect([1.5, 0.0], 2.0, 2.0, 0.0);
        assert_eq!(polygon_clearance(&a, &c), 0.0);
        let big = rect([0.0, 0.0], 20.0, 20.0, 0.0);
        assert_eq!(polygon_clearance(&a, &big), 0.0);
        assert!(inside_with_margin(&a, &big, 8.9));
        assert!(!inside_with_margin(&a, &big, 9.1));
        let seg = clip_line([0.0, 5.0], [1.0, 0.0], &[0.0, 0.0, 10.0, 10.0]);
        assert_eq!(seg, Some(([0.0, 5.0], [10.0, 5.0])));
    }
}
