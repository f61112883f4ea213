//! One function per table of the paper (Tables 1, 2, 3, 5 and S2–S5), each a report section
//! made from the cached runs.

use std::collections::BTreeMap;

use lguvi_core::lguvi::{BuildConfig, build_split};
use lguvi_core::metrics::{ALL_METRICS, FVR, ISR, Metric, NE, OSR, SPL, SR, ZONE_SR};
use lguvi_core::model::{ObjectType, Split};
use lguvi_core::score::ScoreFile;
use lguvi_core::stats::{PairedDelta, paired};
use lguvi_core::summary::split_stats;
use raco_runtime::eval::path_change;
use raco_runtime::runner::Variant;

use super::args::{ABLATION_SPLITS, MAIN_SPLITS, PERTURBATIONS};
use super::cache::RunCache;
use super::cells::{delta, pct, val};
use super::report::Section;
use crate::table::Table;

/// Random and teacher flights of each main split, scored: (random, teacher).
pub type Reference = BTreeMap<Split, (ScoreFile, ScoreFile)>;

fn section(id: &str, title: &str, tables: Vec<Table>) -> Section {
    Section {
        id: id.into(),
        title: title.into(),
        tables,
        ..Section::default()
    }
}

/// Table 1: the LG-UVI statistics of every split.
pub fn table1(c: &RunCache<'_>, cfg: &BuildConfig) -> anyhow::Result<Section> {
    let s = &c.s;
    let mut t1 = Table::new(
        "table1",
        "Table 1: LG-UVI statistics",
        &lguvi_core::summary::TABLE1_COLUMNS,
        "From `raco-cli stats`: candidate pools and hard distractors of the LG-UVI builder.",
    );
    for (split, sd) in &s.ds.splits {
        let st = split_stats(*split, &build_split(&s.scenes, &sd.episodes, cfg, false)?);
        let mut row = vec![split.to_string(), st.episodes.to_string()];
        for t in ObjectType::ALL {
            row.push(st.by_type.get(t.as_str()).copied().unwrap_or(0).to_string());
        }
        row.push(format!("{:.2}", st.avg_candidates));
        row.push(format!("{:.2}", st.avg_hard_distractors));
        row.push(st.zone_policy.clone());
        t1.push(row);
    }
    Ok(section("table1", "LG-UVI statistics (Table 1)", vec![t1]))
}

/// Table 2: the main results, and their paired differences.
pub fn table2(c: &RunCache<'_>, reference: &Reference) -> anyhow::Result<Section> {
    let mut head = vec!["Model".to_string()];
    for sp in MAIN_SPLITS {
        for m in &ALL_METRICS[..4] {
            head.push(format!("{sp} {}", m.arrow()));
        }
    }
    let head_ref: Vec<&str> = head.iter().map(String::as_str).collect();
    let mut t2 = Table::new(
        "main",
        "Table 2: main results",
        &head_ref,
        "NE in metres, SR / OSR / SPL in %. Random, Human (teacher), RACO-Base and RACO run on the same episodes.",
    );
    let confirm = c.has(MAIN_SPLITS[0], Variant::FullConfirm);
    let mut models = vec![
        ("Random", 0),
        ("Human (teacher)", 1),
        ("RACO-Base", 2),
        ("RACO (full)", 3),
    ];
    if confirm {
        models.push(("RACO (full+confirm)", 4));
    }
    for (name, which) in models {
        let mut row = vec![name.to_string()];
        for sp in MAIN_SPLITS {
            let f = match which {
                0 => &reference[&sp].0,
                1 => &reference[&sp].1,
                2 => &c.get(sp, Variant::Base, "none")?.score,
                3 => &c.get(sp, Variant::Full, "none")?.score,
                _ => &c.get(sp, Variant::FullConfirm, "none")?.score,
            };
            for m in &ALL_METRICS[..4] {
                row.push(val(f, m));
            }
        }
        t2.push(row);
    }
    let mut dh = vec!["Split".to_string()];
    dh.extend(ALL_METRICS.iter().map(|m| format!("Δ{}", m.name)));
    let dh_ref: Vec<&str> = dh.iter().map(String::as_str).collect();
    let mut t2d = Table::new(
        "main_deltas",
        "Paired differences RACO (full) − RACO-Base [95% CI]",
        &dh_ref,
        "Paired bootstrap 95% intervals: [..] over episodes, {..} over maps (each map's episodes resampled together); NE in metres, the rest in points. OSA, ISR and FVR by RACO's claim (Table 3 gives them by the rule too).",
    );
    for sp in MAIN_SPLITS {
        let d = c.pair(sp, Variant::Full);
        let mut row = vec![sp.to_string()];
        row.extend(ALL_METRICS.iter().map(|m| delta(&d, m)));
        t2d.push(row);
    }
    let mut tables = vec![t2, t2d];
    if confirm {
        let mut ch = vec!["Split".to_string(), "ô".to_string()];
        ch.extend(ALL_METRICS.iter().map(|m| format!("Δ{}", m.name)));
        let ch_ref: Vec<&str> = ch.iter().map(String::as_str).collect();
        let mut tc = Table::new(
            "confirm_deltas",
            "Paired differences RACO (full+confirm) − RACO (full) [95% CI]",
            &ch_ref,
            "The confirmation stage (docs/raco.md) against full RACO on the same episodes; [claim]: each variant's predicted_object_id where it names one, [rule]: the post-hoc rule for both. Paired bootstrap 95% intervals: [..] over episodes, {..} over maps.",
        );
        for sp in MAIN_SPLITS {
            let claim = c.pair_between(sp, Variant::Full, Variant::FullConfirm, false);
            let rule = c.pair_between(sp, Variant::Full, Variant::FullConfirm, true);
            for (name, d) in [("claim", claim), ("rule", rule)] {
                let mut row = vec![sp.to_string(), name.to_string()];
                row.extend(ALL_METRICS.iter().map(|m| delta(&d, m)));
                tc.push(row);
            }
        }
        tables.push(tc);
    }
    Ok(section("main", "Main results (Table 2)", tables))
}

/// Table 3: the inspection diagnostics under both association protocols.
/// A Table 3 row: its name, the variant, whether under the rule, its deltas vs base.
type InspectionRow<'a> = (
    &'static str,
    Variant,
    bool,
    Option<&'a BTreeMap<String, PairedDelta>>,
);

pub fn table3(c: &RunCache<'_>) -> anyhow::Result<Section> {
    // The inspection metrics and the perception diagnostics (Visible, VISR), then their deltas.
    let mut header = vec!["Split".to_string(), "Model".to_string()];
    header.extend(ALL_METRICS[4..].iter().map(|m| m.arrow()));
    header.extend(
        ALL_METRICS[4..]
            .iter()
            .map(|m| format!("Δ{} vs base", m.name)),
    );
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut t3 = Table::new(
        "inspection",
        "Table 3: inspection diagnostics",
        &header,
        "In %; Δ paired against RACO-Base with its 95% intervals, [..] over episodes and {..} over maps. ô: [claim] RACO's predicted_object_id where it names one (the paper's protocol; elsewhere the rule), [rule] the post-hoc same-type rule for every episode. RACO-Base names no object, so its ô is the rule's under both.",
    );
    let confirm = c.has(MAIN_SPLITS[0], Variant::FullConfirm);
    for sp in MAIN_SPLITS {
        let d = c.pair(sp, Variant::Full);
        let d_rule = c.pair_rule(sp, Variant::Full);
        let (dc, dc_rule) = if confirm {
            (
                c.pair(sp, Variant::FullConfirm),
                c.pair_rule(sp, Variant::FullConfirm),
            )
        } else {
            (BTreeMap::new(), BTreeMap::new())
        };
        // (row name, variant, under the rule, deltas vs base).
        let mut rows: Vec<InspectionRow<'_>> = vec![
            ("RACO-Base", Variant::Base, false, None),
            ("RACO (full) [claim]", Variant::Full, false, Some(&d)),
            ("RACO (full) [rule]", Variant::Full, true, Some(&d_rule)),
        ];
        if confirm {
            rows.push((
                "RACO (full+confirm) [claim]",
                Variant::FullConfirm,
                false,
                Some(&dc),
            ));
            rows.push((
                "RACO (full+confirm) [rule]",
                Variant::FullConfirm,
                true,
                Some(&dc_rule),
            ));
        }
        for (name, v, rule, deltas) in rows {
            let r = c.get(sp, v, "none")?;
            let f = if rule { &r.score_rule } else { &r.score };
            let mut row = vec![sp.to_string(), name.to_string()];
            row.extend(ALL_METRICS[4..].iter().map(|m| val(f, m)));
            row.extend(
                ALL_METRICS[4..]
                    .iter()
                    .map(|m| deltas.map_or_else(String::new, |d| delta(d, m))),
            );
            t3.push(row);
        }
    }
    Ok(section(
        "inspection",
        "Inspection diagnostics (Table 3)",
        vec![t3],
    ))
}

/// The module ablation's variants, by their row name.
pub const ABLATION: [(&str, Variant); 6] = [
    ("RACO-Base", Variant::Base),
    ("Pre-stage only", Variant::PreOnly),
    ("Boundary only", Variant::BoundaryOnly),
    ("Pre-stage + boundary", Variant::PreBoundary),
    ("Full w/o type filtering", Variant::FullNoTypeFilter),
    ("Full RACO", Variant::Full),
];

/// The terminal ablation's variants (Table S2), by their row name.
pub const TERMINAL: [(&str, Variant); 4] = [
    ("No terminal", Variant::PreBoundary),
    ("Action len. 21", Variant::ActionLen21),
    ("Fixed 5 m", Variant::Fixed5m),
    ("Scale-adaptive", Variant::Full),
];

/// The map-aware heuristics against RACO (Table S3), by their row name.
pub const HEURISTICS: [(&str, Variant); 4] = [
    ("RACO-Base", Variant::Base),
    ("nearest-type", Variant::NearestType),
    (
        "nearest-type+geometry-terminal",
        Variant::NearestTypeGeometryTerminal,
    ),
    ("RACO (full)", Variant::Full),
];

/// Table 5: the module ablation, and its paired differences to RACO-Base.
pub fn table5(c: &RunCache<'_>) -> anyhow::Result<Section> {
    let t5_metrics: [Metric; 6] = [SR, OSR, SPL, NE, ZONE_SR, FVR];
    let mut h5 = vec!["Variant".to_string()];
    for sp in ABLATION_SPLITS {
        for m in t5_metrics {
            h5.push(format!("{sp} {}", m.arrow()));
        }
    }
    let h5r: Vec<&str> = h5.iter().map(String::as_str).collect();
    let mut t5 = Table::new(
        "ablation",
        "Table 5: module ablation",
        &h5r,
        "NE in metres, the rest in %; FVR by RACO's claim (its predicted_object_id where it names one).",
    );
    let mut t5d = Table::new(
        "ablation_deltas",
        "Module ablation: paired differences to RACO-Base [95% CI]",
        &[
            "Split",
            "Variant",
            "ΔSR",
            "ΔOSR",
            "ΔSPL",
            "ΔNE",
            "ΔZone-SR",
            "ΔFVR",
        ],
        "",
    );
    let mut variants: Vec<(&str, Variant)> = ABLATION.to_vec();
    if c.has(ABLATION_SPLITS[0], Variant::FullConfirm) {
        variants.push(("Full + confirmation", Variant::FullConfirm));
    }
    for (name, v) in variants.iter().copied() {
        let mut row = vec![name.to_string()];
        for sp in ABLATION_SPLITS {
            let f = &c.get(sp, v, "none")?.score;
            row.extend(t5_metrics.iter().map(|m| val(f, m)));
        }
        t5.push(row);
    }
    for sp in ABLATION_SPLITS {
        for (name, v) in &variants[1..] {
            let d = c.pair(sp, *v);
            let mut row = vec![sp.to_string(), name.to_string()];
            row.extend(t5_metrics.iter().map(|m| delta(&d, m)));
            t5d.push(row);
        }
    }
    Ok(section(
        "ablation",
        "Module ablation (Table 5)",
        vec![t5, t5d],
    ))
}

/// Table S2: the terminal-refinement ablation.
pub fn table_s2(c: &RunCache<'_>) -> anyhow::Result<Section> {
    let s2_metrics: [Metric; 5] = [SR, SPL, NE, ZONE_SR, ISR];
    let mut s2 = Table::new(
        "terminal",
        "Table S2: terminal-refinement ablation",
        &[
            "Split",
            "Variant",
            "SR↑",
            "SPL↑",
            "NE↓",
            "Zone-SR↑",
            "ISR↑",
            "ΔSR vs base",
            "ΔISR vs base",
        ],
        "All variants use the pre-stage and boundary modules; No terminal = pre+boundary (= terminal-none), Scale-adaptive = full.",
    );
    for sp in ABLATION_SPLITS {
        for (name, v) in TERMINAL {
            let f = &c.get(sp, v, "none")?.score;
            let d = c.pair(sp, v);
            let mut row = vec![sp.to_string(), name.to_string()];
            row.extend(s2_metrics.iter().map(|m| val(f, m)));
            row.push(delta(&d, &SR));
            row.push(delta(&d, &ISR));
            s2.push(row);
        }
    }
    Ok(section("terminal", "Terminal ablation (S2)", vec![s2]))
}

/// Table S3: the map-aware heuristics on test_unseen.
pub fn table_s3(c: &RunCache<'_>) -> anyhow::Result<Section> {
    let mut s3 = Table::new(
        "heuristics",
        "Table S3: map-aware heuristics (test_unseen)",
        &["Method", "SR↑", "OSR↑", "SPL↑", "ΔSR vs base"],
        "The heuristics use the same runtime object map as RACO.",
    );
    for (name, v) in HEURISTICS {
        let f = &c.get(Split::TestUnseen, v, "none")?.score;
        let d = if v == Variant::Base {
            String::new()
        } else {
            delta(&c.pair(Split::TestUnseen, v), &SR)
        };
        s3.push(vec![
            name.to_string(),
            val(f, &SR),
            val(f, &OSR),
            val(f, &SPL),
            d,
        ]);
    }
    Ok(section("heuristics", "Map-aware heuristics (S3)", vec![s3]))
}

/// Table S4: full RACO on val_unseen under each map perturbation.
pub fn table_s4(c: &RunCache<'_>) -> anyhow::Result<Section> {
    let b = c.a.boot();
    let clean = c.eps(Split::ValUnseen, Variant::Full, "none");
    let mut s4 = Table::new(
        "perturbations",
        "Table S4: map perturbations (val_unseen, full RACO)",
        &["Condition", "SR↑", "ΔSR vs clean map", "ΔSR vs base"],
        "Only RACO's runtime map is perturbed; the backbone sees the clean world. ΔSR paired against the clean-map full run.",
    );
    let f_clean = &c.get(Split::ValUnseen, Variant::Full, "none")?.score;
    s4.push(vec![
        "Clean map".into(),
        val(f_clean, &SR),
        String::new(),
        delta(&c.pair(Split::ValUnseen, Variant::Full), &SR),
    ]);
    for (p, name) in PERTURBATIONS {
        let r = c.get(Split::ValUnseen, Variant::Full, p)?;
        let dc = paired(clean, &r.score.episodes, b);
        let db = paired(
            c.eps(Split::ValUnseen, Variant::Base, "none"),
            &r.score.episodes,
            b,
        );
        s4.push(vec![
            name.to_string(),
            val(&r.score, &SR),
            delta(&dc, &SR),
            delta(&db, &SR),
        ]);
    }
    Ok(section("perturbations", "Map perturbations (S4)", vec![s4]))
}

/// Table S5: full RACO's trigger rates and its path-length change against RACO-Base.
pub fn table_s5(c: &RunCache<'_>) -> anyhow::Result<Section> {
    let mut s5 = Table::new(
        "triggers",
        "Table S5: trigger rates and path-length change (full RACO)",
        &[
            "Split",
            "Pre-stage",
            "Boundary",
            "Terminal",
            "Boundary gate fired",
            "Terminal band eligible",
            "Path Δ mean (m)",
            "Path Δ median (m)",
            "Unchanged",
        ],
        "A module counts when it acted at least once in an episode; path Δ paired against RACO-Base.",
    );
    for sp in MAIN_SPLITS {
        let r = c.get(sp, Variant::Full, "none")?;
        let t = r.triggers;
        let pc = path_change(c.eps(sp, Variant::Base, "none"), &r.score.episodes);
        s5.push(vec![
            sp.to_string(),
            pct(t.pre),
            pct(t.boundary),
            pct(t.terminal),
            pct(t.boundary_gate_fired),
            pct(t.terminal_eligible),
            format!("{:+.2}", pc.mean_m),
            format!("{:+.2}", pc.median_m),
            format!("{}/{}", pc.unchanged, pc.episodes),
        ]);
    }
    let mut tables = vec![s5];
    if c.has(MAIN_SPLITS[0], Variant::FullConfirm) {
        let mut s5c = Table::new(
            "triggers_confirm",
            "Table S5 (continued): the confirmation stage (full+confirm)",
            &[
                "Split",
                "Confirmed",
                "Re-approached",
                "Abstained",
                "Pre-stage",
                "Boundary",
                "Terminal",
                "Path Δ mean (m)",
                "Unchanged",
            ],
            "Shares of episodes: the confirmation stage named an object (Confirmed; Re-approached: and flew toward its inspection zone) or abstained (no object named); path Δ paired against RACO-Base.",
        );
        for sp in MAIN_SPLITS {
            let r = c.get(sp, Variant::FullConfirm, "none")?;
            let t = r.triggers;
            let pc = path_change(c.eps(sp, Variant::Base, "none"), &r.score.episodes);
            s5c.push(vec![
                sp.to_string(),
                pct(t.confirm),
                pct(t.confirm_reapproached),
                pct(t.confirm_abstained),
                pct(t.pre),
                pct(t.boundary),
                pct(t.terminal),
                format!("{:+.2}", pc.mean_m),
                format!("{}/{}", pc.unchanged, pc.episodes),
            ]);
        }
        tables.push(s5c);
    }
    Ok(section(
        "triggers",
        "Trigger rates and path length (S5)",
        tables,
    ))
}
