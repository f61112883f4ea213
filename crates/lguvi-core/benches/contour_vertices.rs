//! Scene build time against the vertex count of one contour: `repair_contour` (simplicity test,
//! hull) and the 20 m zone buffer, the geometry `PreparedScenes` and the zone builder do per object.
//! A benchmark, not a test: it prints the time per size and the growth factor per doubling
//! (about 2 is linear, 4 quadratic). docs/bad-input.md ("Limits") quotes its figures.
//!
//! `cargo bench -p lguvi-core --bench contour_vertices`. `BENCH_MAX_VERTICES` (default 160000)
//! bounds the sizes; the loader refuses contours over `MAX_CONTOUR_VERTICES` (20 000), the bench
//! goes past it to show the growth.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::time::{Duration, Instant};

use lguvi_core::geometry::{MAX_CONTOUR_VERTICES, buffer_rings, repair_contour};

/// A simple ring: a circle of `n` vertices (radius 30 m).
fn circle(n: usize) -> Vec<[f64; 2]> {
    (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            [30.0 * t.cos(), 30.0 * t.sin()]
        })
        .collect()
}

/// A self-intersecting ring (a star polygon {n/3} for n not divisible by 3): repaired by hull.
fn star(n: usize) -> Vec<[f64; 2]> {
    let n = if n.is_multiple_of(3) { n + 1 } else { n };
    (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * ((i * 3) % n) as f64 / n as f64;
            [30.0 * t.cos(), 30.0 * t.sin()]
        })
        .collect()
}

fn time(f: impl Fn()) -> Duration {
    let mut best = Duration::MAX;
    for _ in 0..3 {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed());
    }
    best
}

fn main() {
    let max: usize = std::env::var("BENCH_MAX_VERTICES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(160_000);
    println!("contour build time (best of 3), cap MAX_CONTOUR_VERTICES = {MAX_CONTOUR_VERTICES}");
    println!(
        "{:>9} {:>14} {:>8} {:>14} {:>8}",
        "vertices", "repair+buffer", "growth", "star repair", "growth"
    );
    let (mut prev_c, mut prev_s) = (None::<f64>, None::<f64>);
    let mut n = 1250;
    while n <= max {
        let c = circle(n);
        let s = star(n);
        let tc = time(|| {
            let (ring, _) = repair_contour(&c, [0.0, 0.0], [60.0, 60.0, 10.0]);
            std::hint::black_box(buffer_rings(&ring, 20.0));
        })
        .as_secs_f64();
        let ts = time(|| {
            std::hint::black_box(repair_contour(&s, [0.0, 0.0], [60.0, 60.0, 10.0]));
        })
        .as_secs_f64();
        let g = |p: Option<f64>, t: f64| p.map_or("".to_string(), |p| format!("×{:.2}", t / p));
        println!(
            "{n:>9} {:>12.2}ms {:>8} {:>12.2}ms {:>8}",
            tc * 1e3,
            g(prev_c, tc),
            ts * 1e3,
            g(prev_s, ts)
        );
        prev_c = Some(tc);
        prev_s = Some(ts);
        n *= 2;
    }
}
