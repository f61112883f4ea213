//! Small 2-D polygon helpers for the generator: oriented rectangles, L-shapes, star-shaped
//! regions, clearance between simple polygons and a uniform-grid index for placement.
//!
//! Polygons are open rings (no repeated closing point), counter-clockwise.

use crate::rng::Rng;

pub type P2 = [f64; 2];

/// `[x_min, y_min, x_max, y_max]`.
pub type Aabb = [f64; 4];

fn rot(p: P2, c: f64, s: f64) -> P2 {
    [p[0] * c - p[1] * s, p[0] * s + p[1] * c]
}

fn place(local: &[P2], centre: P2, angle: f64) -> Vec<P2> {
    let (s, c) = angle.sin_cos();
    let mut out: Vec<P2> = local
        .iter()
        .map(|&p| {
            let r = rot(p, c, s);
            [centre[0] + r[0], centre[1] + r[1]]
        })
        .collect();
    ensure_ccw(&mut out);
    out
}

/// Rectangle of `len` along `angle` and `wid` across it, centred on `centre`.
pub fn rect(centre: P2, len: f64, wid: f64, angle: f64) -> Vec<P2> {
    let (a, b) = (len / 2.0, wid / 2.0);
    place(&[[-a, -b], [a, -b], [a, b], [-a, b]], centre, angle)
}

/// An L-shape: the `len` × `wid` rectangle with a `notch_l` × `notch_w` corner removed.
/// `corner` (0..4) picks which corner; `centre` is the centre of the full rectangle.
pub fn l_shape(
    centre: P2,
    len: f64,
    wid: f64,
    angle: f64,
    notch_l: f64,
    notch_w: f64,
    corner: usize,
) -> Vec<P2> {
    let (a, b) = (len / 2.0, wid / 2.0);
    let local = [
        [-a, -b],
        [a, -b],
        [a, b - notch_w],
        [a - notch_l, b - notch_w],
        [a - notch_l, b],
        [-a, b],
    ];
    // Mirror to put the notch on the requested corner.
    let (sx, sy) = match corner % 4 {
        0 => (1.0, 1.0),
        1 => (-1.0, 1.0),
        2 => (-1.0, -1.0),
        _ => (1.0, -1.0),
    };
    let mirrored: Vec<P2> = local.iter().map(|p| [p[0] * sx, p[1] * sy]).collect();
    place(&mirrored, centre, angle)
}

/// An irregular, convex-ish star-shaped polygon of `k` vertices inscribed in the ellipse of
/// semi-axes `rx`, `ry` rotated by `angle`.
pub fn star_polygon(centre: P2, rx: f64, ry: f64, angle: f64, k: usize, rng: &mut Rng) -> Vec<P2> {
    let step = std::f64::consts::TAU / k as f64;
    let phase = rng.range(0.0, step);
    let local: Vec<P2> = (0..k)
        .map(|j| {
            let t = phase + step * j as f64 + rng.range(-0.28, 0.28) * step;
            let r = rng.range(0.86, 1.0);
            [rx * r * t.cos(), ry * r * t.sin()]
        })
        .collect();
    place(&local, centre, angle)
}

/// Signed area (positive when counter-clockwise).
pub fn signed_area(poly: &[P2]) -> f64 {
    let n = poly.len();
    let mut s = 0.0;
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        s += p[0] * q[1] - q[0] * p[1];
    }
    s / 2.0
}

pub fn ensure_ccw(poly: &mut [P2]) {
    if signed_area(poly) < 0.0 {
        poly.reverse();
    }
}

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

pub fn point_in_poly(p: P2, poly: &[P2]) -> bool {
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

fn point_seg_dist(p: P2, a: P2, b: P2) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

fn cross(o: P2, a: P2, b: P2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

fn segs_cross(a: P2, b: P2, c: P2, d: P2) -> bool {
    let d1 = cross(c, d, a);
    let d2 = cross(c, d, b);
    let d3 = cross(a, b, c);
    let d4 = cross(a, b, d);
    ((d1 > 0.0) != (d2 > 0.0)) && ((d3 > 0.0) != (d4 > 0.0))
}

/// Minimum distance between two segments (0 when they cross).
pub fn seg_dist(a: P2, b: P2, c: P2, d: P2) -> f64 {
    if segs_cross(a, b, c, d) {
        return 0.0;
    }
    point_seg_dist(a, c, d)
        .min(point_seg_dist(b, c, d))
        .min(point_seg_dist(c, a, b))
        .min(point_seg_dist(d, a, b))
}

/// Distance between two simple polygons (0 when they overlap or one contains the other).
pub fn poly_clearance(a: &[P2], b: &[P2]) -> f64 {
    if a.iter().any(|&p| point_in_poly(p, b)) || b.iter().any(|&p| point_in_poly(p, a)) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    let (na, nb) = (a.len(), b.len());
    for i in 0..na {
        let (p, q) = (a[i], a[(i + 1) % na]);
        for j in 0..nb {
            best = best.min(seg_dist(p, q, b[j], b[(j + 1) % nb]));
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
        point_in_poly(p, outer)
            && (0..n).all(|i| point_seg_dist(p, outer[i], outer[(i + 1) % n]) >= margin)
    })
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

pub fn within_bounds(poly: &[P2], b: &Aabb, margin: f64) -> bool {
    poly.iter().all(|p| {
        p[0] >= b[0] + margin
            && p[0] <= b[2] - margin
            && p[1] >= b[1] + margin
            && p[1] <= b[3] - margin
    })
}

/// A uniform grid over a map's bounds holding item indices by bounding box.
#[derive(Debug, Clone)]
pub struct Grid {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<u32>>,
}

impl Grid {
    pub fn new(bounds: &Aabb, cell: f64) -> Grid {
        let nx = (((bounds[2] - bounds[0]) / cell).ceil() as usize).max(1);
        let ny = (((bounds[3] - bounds[1]) / cell).ceil() as usize).max(1);
        Grid {
            x0: bounds[0],
            y0: bounds[1],
            cell,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
        }
    }

    fn range(&self, b: &Aabb) -> (usize, usize, usize, usize) {
        let ix = |x: f64| (((x - self.x0) / self.cell).floor().max(0.0) as usize).min(self.nx - 1);
        let iy = |y: f64| (((y - self.y0) / self.cell).floor().max(0.0) as usize).min(self.ny - 1);
        (ix(b[0]), iy(b[1]), ix(b[2]), iy(b[3]))
    }

    pub fn insert(&mut self, id: u32, b: &Aabb) {
        let (x0, y0, x1, y1) = self.range(b);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.cells[y * self.nx + x].push(id);
            }
        }
    }

    /// Items whose box may lie within `b`, sorted and without duplicates.
    pub fn query(&self, b: &Aabb, out: &mut Vec<u32>) {
        out.clear();
        let (x0, y0, x1, y1) = self.range(b);
        for y in y0..=y1 {
            for x in x0..=x1 {
                out.extend_from_slice(&self.cells[y * self.nx + x]);
            }
        }
        out.sort_unstable();
        out.dedup();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_are_ccw_with_expected_area() {
        let r = rect([10.0, 5.0], 4.0, 2.0, 0.7);
        assert_eq!(r.len(), 4);
        assert!((signed_area(&r) - 8.0).abs() < 1e-9);
        let l = l_shape([0.0, 0.0], 10.0, 8.0, 0.3, 4.0, 3.0, 2);
        assert_eq!(l.len(), 6);
        assert!((signed_area(&l) - 68.0).abs() < 1e-9);
        let mut rng = Rng::new(3);
        let s = star_polygon([0.0, 0.0], 10.0, 6.0, 1.0, 8, &mut rng);
        assert_eq!(s.len(), 8);
        assert!(signed_area(&s) > 0.0);
    }

    #[test]
    fn clearance_and_containment() {
        let a = rect([0.0, 0.0], 2.0, 2.0, 0.0);
        let b = rect([5.0, 0.0], 2.0, 2.0, 0.0);
        assert!((poly_clearance(&a, &b) - 3.0).abs() < 1e-9);
        let c = rect([1.5, 0.0], 2.0, 2.0, 0.0);
        assert_eq!(poly_clearance(&a, &c), 0.0);
        let big = rect([0.0, 0.0], 20.0, 20.0, 0.0);
        assert_eq!(poly_clearance(&a, &big), 0.0);
        assert!(inside_with_margin(&a, &big, 8.9));
        assert!(!inside_with_margin(&a, &big, 9.1));
        let seg = clip_line([0.0, 5.0], [1.0, 0.0], &[0.0, 0.0, 10.0, 10.0]);
        assert_eq!(seg, Some(([0.0, 5.0], [10.0, 5.0])));
    }
}
