//! Plain-text tables for stdout.

use std::fmt::Write as _;

use lguvi_core::metrics::METRICS;
use lguvi_core::score::ScoreFile;
use lguvi_core::stats::PairedDelta;

/// Rates print as percentages, NE in metres.
fn scale(metric: &str) -> f64 {
    if metric == "NE" { 1.0 } else { 100.0 }
}

fn label(metric: &str) -> String {
    if metric == "NE" {
        "NE (m)".into()
    } else {
        format!("{metric} (%)")
    }
}

pub fn score_table(f: &ScoreFile) -> String {
    let m = &f.meta;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "LG-UVI score: split {}, profile {}, method {}, association {}",
        m.split,
        m.profile.as_str(),
        m.method,
        m.association.as_str()
    );
    let _ = writeln!(
        out,
        "episodes evaluated {} (records read {}, marker-filtered {}, bad records skipped {}, without trajectory {})",
        m.episodes_evaluated,
        m.records_read,
        m.marker_filtered,
        m.bad_records_skipped,
        m.missing_trajectories
    );
    let _ = writeln!(out, "{:<12} {:>8}  {:<18}", "metric", "value", "95% CI");
    for metric in METRICS {
        if let Some(s) = f.aggregate.get(metric) {
            let k = scale(metric);
            let _ = writeln!(
                out,
                "{:<12} {:>8.2}  [{:.2}, {:.2}]",
                label(metric),
                s.mean * k,
                s.ci95[0] * k,
                s.ci95[1] * k
            );
        }
    }
    let cols: Vec<&str> = METRICS
        .iter()
        .copied()
        .filter(|c| f.aggregate.contains_key(*c))
        .collect();
    let _ = write!(out, "\n{:<10} {:>8}", "type", "episodes");
    for c in &cols {
        let _ = write!(out, " {:>8}", c);
    }
    out.push('\n');
    for (t, b) in &f.per_type {
        let _ = write!(out, "{:<10} {:>8}", t, b.episodes);
        for c in &cols {
            let v = b.means.get(*c).copied().unwrap_or(f64::NAN) * scale(c);
            let _ = write!(out, " {:>8.2}", v);
        }
        out.push('\n');
    }
    out
}

pub fn compare_table(
    a: &str,
    b: &str,
    n: usize,
    rows: &std::collections::BTreeMap<String, PairedDelta>,
) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "paired comparison on {n} episodes: B = {b} vs A = {a} (delta = B - A)"
    );
    let _ = writeln!(
        out,
        "{:<12} {:>8} {:>8} {:>8}  {:<20} {:>7} {:>7} {:>10}",
        "metric", "A", "B", "delta", "95% CI (paired)", "A only", "B only", "McNemar p"
    );
    for metric in METRICS {
        if let Some(r) = rows.get(metric) {
            let k = scale(metric);
            let ci = format!("[{:+.2}, {:+.2}]", r.ci95[0] * k, r.ci95[1] * k);
            let opt = |v: Option<usize>| v.map(|x| x.to_string()).unwrap_or_else(|| "-".into());
            let p = r
                .mcnemar_p
                .map(|p| format!("{p:.4}"))
                .unwrap_or_else(|| "-".into());
            let _ = writeln!(
                out,
                "{:<12} {:>8.2} {:>8.2} {:>+8.2}  {:<20} {:>7} {:>7} {:>10}",
                label(metric),
                r.a * k,
                r.b * k,
                r.delta * k,
                ci,
                opt(r.a_only),
                opt(r.b_only),
                p
            );
        }
    }
    out
}
