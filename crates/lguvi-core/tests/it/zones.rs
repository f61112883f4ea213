//! Zone membership vs polygon distance.
//!
//! Membership is decided by the exact distance (≤ 20 m, 0 inside). This test states how far the
//! geo buffer polygon kept as zone geometry may disagree with it: only for points within
//! `BUFFER_TOLERANCE_M` (0.02 m) inside the 20 m boundary, or `OUTSIDE_SLACK_M` (1 µm: geo's
//! overlay snaps vertices to ~5e-8 m) outside it; and checks the exact distance against geo's
//! own `Euclidean` distance.

use geo::{Coord, Distance, Euclidean, LineString, Point, Polygon};
use lguvi_core::geometry::{BUFFER_TOLERANCE_M, Ring, buffer_rings, in_buffer, repair_contour};
use lguvi_core::rng::Rng;

const OUTSIDE_SLACK_M: f64 = 1e-6;

fn random_footprint(rng: &mut Rng) -> Vec<[f64; 2]> {
    let (cx, cy) = (rng.range(-50.0, 50.0), rng.range(-50.0, 50.0));
    let (w, h) = (rng.range(2.0, 40.0), rng.range(2.0, 30.0));
    let a = rng.range(0.0, std::f64::consts::PI);
    let local: Vec<[f64; 2]> = if rng.bernoulli(0.4) {
        // L-shape
        let (cw, ch) = (w * rng.range(0.3, 0.7), h * rng.range(0.3, 0.7));
        vec![[0.0, 0.0], [w, 0.0], [w, ch], [cw, ch], [cw, h], [0.0, h]]
    } else if rng.bernoulli(0.5) {
        vec![[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]
    } else {
        // irregular convex polygon
        let n = 6 + rng.below(5);
        (0..n)
            .map(|i| {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                let r = rng.range(0.7, 1.0);
                [w * r * t.cos(), h * r * t.sin()]
            })
            .collect()
    };
    local
        .iter()
        .map(|p| {
            [
                cx + p[0] * a.cos() - p[1] * a.sin(),
                cy + p[0] * a.sin() + p[1] * a.cos(),
            ]
        })
        .collect()
}

fn geo_polygon(r: &Ring) -> Polygon<f64> {
    Polygon::new(
        LineString::new(
            r.points
                .iter()
                .map(|p| Coord { x: p[0], y: p[1] })
                .collect(),
        ),
        vec![],
    )
}

#[test]
fn buffer_membership_agrees_with_distance_within_tolerance() {
    let mut rng = Rng::new(2024);
    let (mut checked, mut in_band, mut near_boundary) = (0usize, 0usize, 0usize);
    for _ in 0..150 {
        let contour = random_footprint(&mut rng);
        let (ring, _) = repair_contour(&contour, [0.0, 0.0], [1.0, 1.0, 1.0]);
        let rings = buffer_rings(&ring, 20.0);
        let poly = geo_polygon(&ring);
        let b = ring.bounds;
        for _ in 0..400 {
            let p = [
                rng.range(b[0] - 30.0, b[2] + 30.0),
                rng.range(b[1] - 30.0, b[3] + 30.0),
            ];
            let d = ring.distance_m(p);
            let d_geo = Euclidean.distance(&Point::new(p[0], p[1]), &poly);
            assert!(
                (d - d_geo).abs() < 1e-9,
                "distance {d} vs geo {d_geo} at {p:?}"
            );
            let member = in_buffer(&rings, p);
            if (d - 20.0).abs() < 0.5 {
                near_boundary += 1;
            }
            if d <= 20.0 - BUFFER_TOLERANCE_M {
                assert!(member, "point {p:?} at {d} m is outside the buffer polygon");
            } else if d > 20.0 + OUTSIDE_SLACK_M {
                assert!(!member, "point {p:?} at {d} m is inside the buffer polygon");
            } else {
                in_band += 1;
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 60_000);
    assert!(
        near_boundary > 500,
        "the sample must probe the boundary ({near_boundary})"
    );
    assert!(
        in_band < checked / 100,
        "{in_band} points in the tolerance band"
    );
}

#[test]
fn corner_arcs_lie_inside_the_true_offset_by_less_than_the_tolerance() {
    let square = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
    let (ring, _) = repair_contour(&square, [5.0, 5.0], [10.0, 10.0, 1.0]);
    let rings = buffer_rings(&ring, 20.0);
    let mut worst: f64 = 0.0;
    for v in &rings[0] {
        let d = ring.distance_m(*v);
        assert!(
            d <= 20.0 + OUTSIDE_SLACK_M,
            "buffer vertex {v:?} is {d} m away"
        );
        worst = worst.max((20.0 - d).abs());
    }
    // Vertices of the arcs sit on the true circle; what lies inside it are the chords between them.
    let mut chord_gap: f64 = 0.0;
    for w in rings[0].windows(2) {
        let mid = [(w[0][0] + w[1][0]) / 2.0, (w[0][1] + w[1][1]) / 2.0];
        chord_gap = chord_gap.max(20.0 - ring.distance_m(mid));
    }
    assert!(worst < 1e-6, "{worst}");
    assert!(
        chord_gap < BUFFER_TOLERANCE_M,
        "chords lie {chord_gap} m inside"
    );
}
