//! The generator's shapes: oriented rectangles, L-shapes and star-shaped regions, as
//! counter-clockwise open rings.

use super::prim::{P2, ensure_ccw};
use crate::rng::Rng;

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_are_ccw_with_expected_area() {
        let r = rect([10.0, 5.0], 4.0, 2.0, 0.7);
        assert_eq!(r.len(), 4);
        assert!((super::super::prim::shoelace(&r) - 8.0).abs() < 1e-9);
        let l = l_shape([0.0, 0.0], 10.0, 8.0, 0.3, 4.0, 3.0, 2);
        assert_eq!(l.len(), 6);
        assert!((super::super::prim::shoelace(&l) - 68.0).abs() < 1e-9);
        let mut rng = Rng::new(3);
        let s = star_polygon([0.0, 0.0], 10.0, 6.0, 1.0, 8, &mut rng);
        assert_eq!(s.len(), 8);
        assert!(super::super::prim::shoelace(&s) > 0.0);
    }
}
