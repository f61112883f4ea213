//! The human (teacher) flight of an episode: a start pose 60–200 m from the target at
//! 80–150 m above ground, a curved, noisy approach that descends to 30–60 m and ends above the
//! marker the annotator dropped, with CityNav's error structure (most markers within 20 m).

use std::f64::consts::PI;

use crate::model::MapMeta;
use crate::rng::Rng;

/// How far the marker lands from the target (xy), by class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerClass {
    /// Within 20 m: a success of the human row.
    Close,
    /// 20–30 m: kept by CityNav's filter, a human failure.
    Band,
    /// Beyond 30 m: dropped by CityNav's filter.
    Filtered,
}

#[derive(Debug, Clone)]
pub struct Flight {
    /// `[x, y, z, yaw, pitch]` per pose; yaw = heading, pitch = flight-path angle.
    pub poses: Vec<[f64; 5]>,
    pub marker: [f64; 3],
    pub dist_marker_to_target: f64,
    pub dist_start_to_target: f64,
    pub total_score: f64,
}

fn round_to(x: f64, d: i32) -> f64 {
    let f = 10f64.powi(d);
    (x * f).round() / f
}

fn inside(p: [f64; 2], b: &[f64; 4], m: f64) -> bool {
    p[0] >= b[0] + m && p[0] <= b[2] - m && p[1] >= b[1] + m && p[1] <= b[3] - m
}

fn clamp_in(p: [f64; 2], b: &[f64; 4]) -> [f64; 2] {
    [
        p[0].clamp(b[0] + 0.5, b[2] - 0.5),
        p[1].clamp(b[1] + 0.5, b[3] - 0.5),
    ]
}

fn marker_error(class: MarkerClass, rng: &mut Rng) -> f64 {
    match class {
        MarkerClass::Close => loop {
            let r = (rng.normal() * 7.5).abs();
            if r <= 19.5 {
                break r;
            }
        },
        MarkerClass::Band => rng.range(20.5, 29.5),
        MarkerClass::Filtered => rng.range(31.0, 60.0),
    }
}

/// A marker `err` metres (xy) from the target, inside the map when at all possible.
fn place_marker(t: [f64; 2], err: f64, b: &[f64; 4], rng: &mut Rng) -> [f64; 2] {
    for _ in 0..32 {
        let phi = rng.range(0.0, 2.0 * PI);
        let p = [t[0] + err * phi.cos(), t[1] + err * phi.sin()];
        if inside(p, b, 0.5) {
            return p;
        }
    }
    // Toward the farthest corner (always ≥ 48 m away on the smallest map).
    let corners = [[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]];
    let far = corners
        .iter()
        .copied()
        .max_by(|p, q| {
            (p[0] - t[0])
                .hypot(p[1] - t[1])
                .total_cmp(&(q[0] - t[0]).hypot(q[1] - t[1]))
        })
        .unwrap_or(corners[0]);
    let d = (far[0] - t[0]).hypot(far[1] - t[1]).max(1e-9);
    let e = err.min(d - 1.0).max(0.0);
    [
        t[0] + (far[0] - t[0]) / d * e,
        t[1] + (far[1] - t[1]) / d * e,
    ]
}

/// A start point 60–200 m (xy) from the target; on maps too small for that, the farthest of
/// the candidates drawn.
fn start_point(t: [f64; 2], b: &[f64; 4], rng: &mut Rng) -> [f64; 2] {
    let mut best = [b[0] + 1.0, b[1] + 1.0];
    let mut best_d = -1.0;
    for _ in 0..64 {
        let p = [
            rng.range(b[0] + 1.0, b[2] - 1.0),
            rng.range(b[1] + 1.0, b[3] - 1.0),
        ];
        let d = (p[0] - t[0]).hypot(p[1] - t[1]);
        if (60.0..=200.0).contains(&d) {
            return p;
        }
        let score = if d > 200.0 { 400.0 - d } else { d };
        if score > best_d {
            best_d = score;
            best = p;
        }
    }
    best
}

/// Flies the teacher toward `target` (the object's position) and stops above the marker.
pub fn fly(meta: &MapMeta, target: [f64; 3], class: MarkerClass, rng: &mut Rng) -> Flight {
    let b = meta.bounds;
    let g = meta.ground_level_m;
    let t = [target[0], target[1]];
    let err = marker_error(class, rng);
    let m = place_marker(t, err, &b, rng);
    let marker = [round_to(m[0], 3), round_to(m[1], 3), target[2]];
    let s = start_point(t, &b, rng);
    let z0 = g + rng.range(80.0, 150.0);
    let z1 = g + rng.range(30.0, 60.0);
    let end = [marker[0], marker[1]];
    let d = (end[0] - s[0]).hypot(end[1] - s[1]);
    // Quadratic Bézier through a sideways control point: a gently curved route.
    let mid = [(s[0] + end[0]) / 2.0, (s[1] + end[1]) / 2.0];
    let (nx, ny) = if d > 1e-9 {
        (-(end[1] - s[1]) / d, (end[0] - s[0]) / d)
    } else {
        (0.0, 0.0)
    };
    let bend = rng.range(-0.3, 0.3) * d;
    let ctrl = [mid[0] + nx * bend, mid[1] + ny * bend];
    let step = rng.range(5.0, 10.0);
    let approx_len = d * (1.0 + 0.6 * (bend / d.max(1e-9)).powi(2));
    let hover = if rng.bernoulli(0.3) {
        1 + rng.below(4)
    } else {
        0
    };
    let n_fly = ((approx_len / step).round() as usize).clamp(15, 80 - hover);
    let mut wobble = 0.0;
    let mut pts: Vec<[f64; 3]> = Vec::with_capacity(n_fly + hover);
    for i in 0..n_fly {
        let u = i as f64 / (n_fly - 1) as f64;
        // Humans slow down toward the end.
        let tt = 1.0 - (1.0 - u).powf(1.25);
        let q = 1.0 - tt;
        let mut p = [
            q * q * s[0] + 2.0 * q * tt * ctrl[0] + tt * tt * end[0],
            q * q * s[1] + 2.0 * q * tt * ctrl[1] + tt * tt * end[1],
        ];
        wobble = 0.8 * wobble + rng.normal() * 1.2;
        let w = wobble * (PI * u).sin();
        p = [p[0] + nx * w, p[1] + ny * w];
        if i + 1 == n_fly {
            p = end;
        }
        let p = clamp_in(p, &b);
        let descent = tt.powf(0.8);
        let z =
            z0 + (z1 - z0) * (3.0 * descent * descent - 2.0 * descent.powi(3)) + rng.normal() * 0.3;
        let z = if i + 1 == n_fly { z1 } else { z };
        pts.push([round_to(p[0], 2), round_to(p[1], 2), round_to(z, 2)]);
    }
    let mut poses: Vec<[f64; 5]> = Vec::with_capacity(pts.len() + hover);
    let mut last_yaw = 0.0;
    let mut last_pitch = 0.0;
    for i in 0..pts.len() {
        let (a, c) = if i + 1 < pts.len() {
            (pts[i], pts[i + 1])
        } else {
            (pts[i.saturating_sub(1)], pts[i])
        };
        let (dx, dy, dz) = (c[0] - a[0], c[1] - a[1], c[2] - a[2]);
        let h = dx.hypot(dy);
        if h > 1e-6 {
            last_yaw = dy.atan2(dx);
            last_pitch = dz.atan2(h);
        }
        let p = pts[i];
        poses.push([
            p[0],
            p[1],
            p[2],
            round_to(last_yaw, 4),
            round_to(last_pitch, 4),
        ]);
    }
    // Looking around above the marker before dropping it.
    if let Some(&last) = poses.last() {
        let mut yaw = last[3];
        let turn = if rng.bernoulli(0.5) {
            PI / 6.0
        } else {
            -PI / 6.0
        };
        for _ in 0..hover {
            yaw = (yaw + turn + PI).rem_euclid(2.0 * PI) - PI;
            poses.push([last[0], last[1], last[2], round_to(yaw, 4), 0.0]);
        }
    }
    let start = poses.first().map_or([s[0], s[1]], |p| [p[0], p[1]]);
    let dm = ((marker[0] - target[0]).powi(2)
        + (marker[1] - target[1]).powi(2)
        + (marker[2] - target[2]).powi(2))
    .sqrt();
    let dist_marker_to_target = round_to(dm, 4);
    let dist_start_to_target = round_to((start[0] - t[0]).hypot(start[1] - t[1]), 4);
    let total_score = round_to(
        (5.0 * (1.0 - dm / 70.0) * rng.range(0.8, 1.0)).clamp(0.0, 5.0),
        2,
    );
    Flight {
        poses,
        marker,
        dist_marker_to_target,
        dist_start_to_target,
        total_score,
    }
}

/// `[x, y, z, dx, dy, dz]` form of a pose (unit direction from yaw and pitch).
pub fn six_tuple(p: &[f64; 5]) -> [f64; 6] {
    let (yaw, pitch) = (p[3], p[4]);
    [
        p[0],
        p[1],
        p[2],
        round_to(yaw.cos() * pitch.cos(), 4),
        round_to(yaw.sin() * pitch.cos(), 4),
        round_to(pitch.sin(), 4),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flight_shape() {
        let meta = MapMeta {
            ground_level_m: 10.0,
            bounds: [0.0, 0.0, 400.0, 400.0],
        };
        let mut rng = Rng::new(4);
        for k in 0..200 {
            let class = [MarkerClass::Close, MarkerClass::Band, MarkerClass::Filtered][k % 3];
            let target = [200.0, 150.0, 15.0];
            let f = fly(&meta, target, class, &mut rng);
            assert!((15..=80).contains(&f.poses.len()), "{}", f.poses.len());
            let s = f.poses[0];
            assert!((90.0..=160.0).contains(&s[2]), "{}", s[2]);
            assert!(
                (60.0..=200.0).contains(&f.dist_start_to_target),
                "{}",
                f.dist_start_to_target
            );
            let e = f.poses[f.poses.len() - 1];
            assert!((e[0] - f.marker[0]).abs() < 0.01 && (e[1] - f.marker[1]).abs() < 0.01);
            assert!((40.0..=70.0).contains(&e[2]));
            let d = f.dist_marker_to_target;
            match class {
                MarkerClass::Close => assert!(d <= 19.6),
                MarkerClass::Band => assert!((20.4..=29.6).contains(&d)),
                MarkerClass::Filtered => assert!(d > 30.9),
            }
            let six = six_tuple(&s);
            assert!((six[4].atan2(six[3]) - s[3]).abs() < 1e-3 || s[4].abs() > 1.5);
        }
    }
}
