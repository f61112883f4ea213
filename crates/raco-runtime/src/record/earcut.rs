//! Ear clipping of a simple polygon: the roofs of the recording's extruded footprints.
//!
//! O(n²) per polygon (footprints have tens of points). Self-contained: it reads nothing of the
//! recorder.

/// Twice the signed area of `ring` (positive when counter-clockwise).
pub fn area2(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Whether `p` lies inside or on the counter-clockwise triangle `abc`.
fn in_triangle(p: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> bool {
    cross(a, b, p) >= 0.0 && cross(b, c, p) >= 0.0 && cross(c, a, p) >= 0.0
}

/// Whether the corner `b` of the counter-clockwise polygon `idx` (between `a` and `c`) is an
/// ear: convex, with no other vertex of the polygon inside or on the triangle.
fn is_ear(ring: &[[f64; 2]], idx: &[usize], a: usize, b: usize, c: usize) -> bool {
    let (pa, pb, pc) = (ring[a], ring[b], ring[c]);
    cross(pa, pb, pc) > 0.0
        && idx
            .iter()
            .filter(|&&j| j != a && j != b && j != c)
            .all(|&j| ring[j] == pa || ring[j] == pc || !in_triangle(ring[j], pa, pb, pc))
}

/// Counter-clockwise triangles (indices into `ring`, an open ring) tiling a simple polygon;
/// `None` when it has fewer than 3 points, no area, or no ear is left to clip (not simple).
/// Collinear corners are dropped without a triangle.
pub fn triangulate(ring: &[[f64; 2]]) -> Option<Vec<[u32; 3]>> {
    let n = ring.len();
    let a2 = area2(ring);
    if n < 3 || !a2.is_finite() || a2 == 0.0 || u32::try_from(n).is_err() {
        return None;
    }
    let mut idx: Vec<usize> = if a2 > 0.0 {
        (0..n).collect()
    } else {
        (0..n).rev().collect()
    };
    let mut out = Vec::with_capacity(n - 2);
    let (mut i, mut misses) = (0usize, 0usize);
    while idx.len() > 3 {
        let m = idx.len();
        if misses > m {
            return None;
        }
        let (a, b, c) = (idx[(i + m - 1) % m], idx[i % m], idx[(i + 1) % m]);
        let collinear = cross(ring[a], ring[b], ring[c]) == 0.0;
        if collinear || is_ear(ring, &idx, a, b, c) {
            if !collinear {
                out.push([a as u32, b as u32, c as u32]);
            }
            idx.remove(i % m);
            i %= idx.len();
            misses = 0;
        } else {
            i = (i + 1) % m;
            misses += 1;
        }
    }
    let (a, b, c) = (idx[0], idx[1], idx[2]);
    if cross(ring[a], ring[b], ring[c]) > 0.0 {
        out.push([a as u32, b as u32, c as u32]);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn covered(ring: &[[f64; 2]], tris: &[[u32; 3]]) -> f64 {
        tris.iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| ring[i as usize]);
                let c2 = cross(a, b, c);
                assert!(c2 > 0.0, "a triangle is not counter-clockwise: {t:?}");
                c2
            })
            .sum()
    }

    #[test]
    fn tiles_convex_concave_and_clockwise_rings_exactly() {
        let square = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]];
        let ell = [
            [0.0, 0.0],
            [6.0, 0.0],
            [6.0, 2.0],
            [2.0, 2.0],
            [2.0, 6.0],
            [0.0, 6.0],
        ];
        let mut cw = ell;
        cw.reverse();
        // A comb: deep notches that a fan from any one vertex would cross.
        let comb = [
            [0.0, 0.0],
            [9.0, 0.0],
            [9.0, 5.0],
            [8.0, 5.0],
            [8.0, 1.0],
            [6.0, 1.0],
            [6.0, 5.0],
            [5.0, 5.0],
            [5.0, 1.0],
            [3.0, 1.0],
            [3.0, 5.0],
            [0.0, 5.0],
        ];
        for ring in [&square[..], &ell, &cw, &comb] {
            let tris = triangulate(ring).unwrap();
            // n − 2 triangles, fewer where clipping leaves collinear corners (the comb's
            // notch floors), which are dropped without one; the area says the tiling is exact.
            assert!(tris.len() <= ring.len() - 2, "{ring:?}");
            assert!(tris.len() + 2 >= ring.len() / 2, "{ring:?}");
            assert!(
                (covered(ring, &tris) - area2(ring).abs()).abs() < 1e-9,
                "{ring:?}"
            );
        }
    }

    #[test]
    fn collinear_corners_are_dropped_and_degenerate_rings_refused() {
        let ring = [[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]];
        let tris = triangulate(&ring).unwrap();
        assert!((covered(&ring, &tris) - 24.0).abs() < 1e-9);
        assert!(triangulate(&[[0.0, 0.0], [1.0, 1.0]]).is_none());
        assert!(triangulate(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]).is_none());
    }
}
