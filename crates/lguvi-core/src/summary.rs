//! The paper's Table 1: per split, episodes by target type, average candidate-pool size,
//! average number of hard distractors, and the zone policy.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use crate::lguvi::{LguviRecord, Zone};
use crate::model::{ObjectType, Split};

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitStats {
    pub split: Split,
    pub episodes: usize,
    pub by_type: BTreeMap<String, usize>,
    pub avg_candidates: f64,
    pub avg_hard_distractors: f64,
    /// "center / contour" when both zone kinds occur, as in the paper.
    pub zone_policy: String,
}

pub fn split_stats(split: Split, records: &[LguviRecord]) -> SplitStats {
    let n = records.len();
    let mut by_type: BTreeMap<String, usize> =
        ObjectType::ALL.iter().map(|t| (t.to_string(), 0)).collect();
    let (mut cand, mut hard) = (0usize, 0usize);
    let (mut center, mut contour) = (false, false);
    for r in records {
        *by_type.entry(r.object_type.to_string()).or_default() += 1;
        cand += r.candidate_pool.len();
        hard += r.hard_distractors.len();
        match r.zone {
            Zone::CenterRadius { .. } => center = true,
            Zone::ContourBuffer { .. } => contour = true,
        }
    }
    let avg = |s: usize| if n == 0 { 0.0 } else { s as f64 / n as f64 };
    let zone_policy = match (center, contour) {
        (true, true) => "center / contour",
        (true, false) => "center",
        (false, true) => "contour",
        (false, false) => "-",
    };
    SplitStats {
        split,
        episodes: n,
        by_type,
        avg_candidates: avg(cand),
        avg_hard_distractors: avg(hard),
        zone_policy: zone_policy.into(),
    }
}

fn split_title(s: Split) -> &'static str {
    match s {
        Split::TrainSeen => "Train Seen",
        Split::ValSeen => "Val Seen",
        Split::ValUnseen => "Val Unseen",
        Split::TestUnseen => "Test Unseen",
    }
}

/// The column names of Table 1, for every rendering of it (text here, Markdown in reports).
pub const TABLE1_COLUMNS: [&str; 9] = [
    "Split",
    "Episodes",
    "Building",
    "Car",
    "Ground",
    "Parking",
    "Avg. Cand.",
    "Avg. Hard Distr.",
    "Zone Policy",
];

/// Plain-text Table 1, one row per split.
pub fn table1(rows: &[SplitStats]) -> String {
    let mut out = String::new();
    let c = TABLE1_COLUMNS;
    let _ = writeln!(
        out,
        "{:<12} {:>9} {:>9} {:>7} {:>7} {:>8} {:>11} {:>16}  {}",
        c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8],
    );
    for r in rows {
        let t = |k: &str| r.by_type.get(k).copied().unwrap_or(0);
        let _ = writeln!(
            out,
            "{:<12} {:>9} {:>9} {:>7} {:>7} {:>8} {:>11.2} {:>16.2}  {}",
            split_title(r.split),
            r.episodes,
            t("Building"),
            t("Car"),
            t("Ground"),
            t("Parking"),
            r.avg_candidates,
            r.avg_hard_distractors,
            r.zone_policy
        );
    }
    out
}
