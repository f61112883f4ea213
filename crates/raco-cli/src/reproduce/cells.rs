//! How the report writes a number in a table cell: a metric's mean, a paired difference with
//! its interval, a rate. Metrics are shown as `lguvi_core::metrics::Metric` says (NE in
//! metres, the rest in %).

use std::collections::BTreeMap;

use lguvi_core::metrics::Metric;
use lguvi_core::score::ScoreFile;
use lguvi_core::stats::PairedDelta;

/// The mean of `m` in `f`, as shown.
pub fn val(f: &ScoreFile, m: &Metric) -> String {
    let mean = f.aggregate.get(m.name).map_or(f64::NAN, |s| s.mean);
    format!("{:.2}", m.shown(mean))
}

/// The paired difference of `m` with its 95% intervals, over episodes `[..]` and over maps
/// `{..}`; `–` when there is none.
pub fn delta(d: &BTreeMap<String, PairedDelta>, m: &Metric) -> String {
    match d.get(m.name) {
        Some(x) => format!(
            "{:+.2} [{:+.2}, {:+.2}] {{{:+.2}, {:+.2}}}",
            m.shown(x.delta),
            m.shown(x.ci95[0]),
            m.shown(x.ci95[1]),
            m.shown(x.ci95_maps[0]),
            m.shown(x.ci95_maps[1])
        ),
        None => "–".into(),
    }
}

pub fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}
