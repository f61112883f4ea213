//! How the report writes a number in a table cell: a metric's mean, a paired difference with
//! its interval, a rate, a header with the metric's better direction.

use std::collections::BTreeMap;

use lguvi_core::score::ScoreFile;
use lguvi_core::stats::PairedDelta;

fn k(metric: &str) -> f64 {
    if metric == "NE" { 1.0 } else { 100.0 }
}

/// The mean of `m` in `f`, NE in metres, the rest in %.
pub fn val(f: &ScoreFile, m: &str) -> String {
    format!(
        "{:.2}",
        f.aggregate.get(m).map_or(f64::NAN, |s| s.mean) * k(m)
    )
}

/// The paired difference of `m` with its 95% interval, `–` when there is none.
pub fn delta(d: &BTreeMap<String, PairedDelta>, m: &str) -> String {
    match d.get(m) {
        Some(x) => {
            let s = k(m);
            format!(
                "{:+.2} [{:+.2}, {:+.2}]",
                x.delta * s,
                x.ci95[0] * s,
                x.ci95[1] * s
            )
        }
        None => "–".into(),
    }
}

pub fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

/// The metric's name with the arrow of its better direction.
pub fn arrow(m: &str) -> String {
    let down = matches!(m, "NE" | "FVR");
    format!("{m}{}", if down { "↓" } else { "↑" })
}
