//! The paper's figures: Fig. 1 (failure symptoms and residual histograms) and Fig. 3 (a typical
//! win and a typical loss per correction stage, top-down), each a report section. The top-down
//! panel ([`episode_svg`]) is also what `raco-cli plot` draws.

use anyhow::Context;

use lguvi_core::geometry::box_corners;
use lguvi_core::lguvi::{BuildConfig, LguviRecord, Zone, build_record};
use lguvi_core::metrics::EpisodeMetrics;
use lguvi_core::model::{Episode, Split};
use raco_runtime::eval::{Diagnosis, HIST_BIN_M, diagnose};
use raco_runtime::runner::Variant;
use raco_runtime::view::SceneView;

use super::args::MAIN_SPLITS;
use super::cache::{CachedRun, Decision, RunCache};
use super::cells::pct;
use super::report::{Figure, Section};
use super::svg::{Panel, PanelObject, panel_svg, residual_histogram};
use crate::setup::Setup;
use crate::table::Table;

/// Fig. 1: the failure symptoms of RACO-Base and full RACO, and their residual histograms.
pub fn fig1(c: &RunCache<'_>) -> Section {
    let mut f1 = Table::new(
        "diagnosis",
        "Fig. 1: failure symptoms",
        &[
            "Split",
            "Model",
            "Episodes",
            "Failures",
            "Near-miss 20–35 m",
            "Hard-distractor association",
            "Farther than 80 m",
        ],
        "Shares of the failures in parentheses.",
    );
    let mut figs = Vec::new();
    for sp in MAIN_SPLITS {
        let db = diagnose(c.eps(sp, Variant::Base, "none"));
        let df = diagnose(c.eps(sp, Variant::Full, "none"));
        for (name, d) in [("RACO-Base", &db), ("RACO (full)", &df)] {
            f1.push(symptom_row(sp, name, d));
        }
        figs.push(Figure {
            file: format!("fig1_residuals_{sp}.svg"),
            caption: format!("Fig. 1 ({sp}): final-to-target residuals of RACO-Base and RACO (full), episodes per {HIST_BIN_M:.0} m bin; the 20–35 m near-miss band shaded; {}.", super::svg::OVERFLOW_RULE),
            episode: None,
            svg: residual_histogram(&[("RACO-Base", "#7f7f7f", &db.residual_hist), ("RACO (full)", "#d62728", &df.residual_hist)], HIST_BIN_M),
        });
    }
    Section {
        id: "fig1".into(),
        title: "Failure diagnosis (Fig. 1)".into(),
        tables: vec![f1],
        figures: figs,
        ..Section::default()
    }
}

fn symptom_row(sp: Split, name: &str, d: &Diagnosis) -> Vec<String> {
    let f = d.failures.max(1) as f64;
    let c = |n: usize| format!("{n} ({})", pct(n as f64 / f));
    vec![
        sp.to_string(),
        name.to_string(),
        d.episodes.to_string(),
        d.failures.to_string(),
        c(d.near_miss_20_35),
        c(d.distractor),
        c(d.far_off),
    ]
}

/// The correction stages Fig. 3 shows: (file suffix, name).
const STAGES: [(&str, &str); 3] = [
    ("pre", "pre-stage correction"),
    ("boundary", "boundary correction"),
    ("terminal", "terminal refinement"),
];

/// How Fig. 3 chooses its cases (the report and docs/formats.md state it).
pub const FIG3_RULE: &str = "Chosen deterministically on val_unseen, per correction stage, among the episodes where full RACO's stage acted: the typical win is the episode with the median ΔNE (RACO NE − base NE) among those where NE fell, the typical loss the median among those where NE rose (the lower median of an even count; ties in episode order). Ground truth (target, hard distractors, zone) is drawn for the reader only; RACO never sees it.";

/// Fig. 3: for each stage, a typical win and a typical loss ([`FIG3_RULE`]).
pub fn fig3(c: &RunCache<'_>, cfg: &BuildConfig) -> anyhow::Result<Section> {
    let sp = Split::ValUnseen;
    let full = c
        .runs
        .get(&(sp, "full", "none"))
        .context("full run on val_unseen missing")?;
    let base = c
        .runs
        .get(&(sp, "base", "none"))
        .context("base run on val_unseen missing")?;
    let eps = &c.s.ds.splits[&sp].episodes;
    let mut figs = Vec::new();
    let mut text = vec![FIG3_RULE.to_string()];
    for (stage, name) in STAGES {
        let picks = pick(stage, eps.len(), full, base);
        for (case, what, chosen) in [
            ("win", "NE fell", picks.win),
            ("loss", "NE rose", picks.loss),
        ] {
            let Some((i, of)) = chosen else {
                text.push(format!(
                    "Fig. 3 ({name}, typical {case}): no val_unseen episode where the stage acted and {what}."
                ));
                continue;
            };
            let ep = &eps[i];
            let (bm, fm) = (&base.score.episodes[i], &full.score.episodes[i]);
            figs.push(Figure {
                file: format!("fig3_{stage}_{case}.svg"),
                caption: format!(
                    "Fig. 3, {name}, typical {case}: {} (ΔNE {:+.1} m, the median of the {of} val_unseen episodes where the stage acted and {what}); instruction: “{}”",
                    ep.id,
                    fm.ne_m - bm.ne_m,
                    ep.instruction
                ),
                episode: Some(ep.id.to_string()),
                svg: episode_svg(
                    &c.s,
                    cfg,
                    &format!("{name}: typical {case}"),
                    ep,
                    (&base.decisions[i], bm),
                    (&full.decisions[i], fm),
                )?,
            });
        }
    }
    Ok(Section {
        id: "fig3".into(),
        title: "Qualitative cases (Fig. 3)".into(),
        text,
        figures: figs,
        ..Section::default()
    })
}

/// The episodes Fig. 3 shows for one stage: (index, how many it is the median of).
#[derive(Debug, Default, PartialEq)]
struct Picks {
    win: Option<(usize, usize)>,
    loss: Option<(usize, usize)>,
}

/// The typical win and loss of `stage` among the first `n` episodes ([`FIG3_RULE`]).
fn pick(stage: &str, n: usize, full: &CachedRun, base: &CachedRun) -> Picks {
    let n = n
        .min(full.decisions.len())
        .min(full.score.episodes.len())
        .min(base.score.episodes.len());
    let acted: Vec<bool> = (0..n).map(|i| acted(stage, &full.decisions[i])).collect();
    let dne: Vec<f64> = (0..n)
        .map(|i| full.score.episodes[i].ne_m - base.score.episodes[i].ne_m)
        .collect();
    median_cases(&acted, &dne)
}

fn acted(stage: &str, d: &Decision) -> bool {
    match stage {
        "pre" => d.pre,
        "boundary" => d.boundary,
        _ => d.terminal,
    }
}

/// The lower-median episode by ΔNE among those that `acted` with ΔNE < 0 (win) and > 0 (loss).
fn median_cases(acted: &[bool], dne: &[f64]) -> Picks {
    let median = |keep: &dyn Fn(f64) -> bool| {
        let mut v: Vec<(f64, usize)> = (0..acted.len())
            .filter(|&i| acted[i] && dne[i].is_finite() && keep(dne[i]))
            .map(|i| (dne[i], i))
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let of = v.len();
        v.get(of.saturating_sub(1) / 2).map(|&(_, i)| (i, of))
    };
    Picks {
        win: median(&|d| d < 0.0),
        loss: median(&|d| d > 0.0),
    }
}

/// One episode's top-down panel (Fig. 3 and `raco-cli plot`): the scene, the ground truth,
/// both flights, g0, the corrected goal, the handoff, both stops and the anchors; `title` heads
/// it, then the episode id, both NEs and which stages acted.
pub fn episode_svg(
    s: &Setup,
    cfg: &BuildConfig,
    title: &str,
    ep: &Episode,
    (bd, bm): (&Decision, &EpisodeMetrics),
    (d, fm): (&Decision, &EpisodeMetrics),
) -> anyhow::Result<String> {
    let scene = s
        .scenes
        .scenes
        .get(&ep.id.map_name)
        .with_context(|| format!("episode {}: scene {} missing", ep.id, ep.id.map_name))?;
    let rec = build_record(scene, ep, cfg, true)?;
    let view = s
        .session
        .world
        .get(&ep.id.map_name)
        .with_context(|| format!("episode {}: map {} missing", ep.id, ep.id.map_name))?;
    let (zone_circle, zone_rings) = match &rec.zone {
        Zone::CenterRadius {
            radius_m,
            center_xy,
        } => (Some((*center_xy, *radius_m)), Vec::new()),
        Zone::ContourBuffer {
            contour, buffer, ..
        } => {
            let mut rings = vec![contour.clone()];
            rings.extend(buffer.clone().unwrap_or_default());
            (None, rings)
        }
    };
    let mark = |ok: bool| if ok { "success" } else { "failure" };
    let stages: Vec<&str> = [
        ("pre", d.pre),
        ("boundary", d.boundary),
        ("terminal", d.terminal),
    ]
    .iter()
    .filter(|(_, a)| *a)
    .map(|(n, _)| *n)
    .collect();
    let stages = if stages.is_empty() {
        "none".to_string()
    } else {
        stages.join(", ")
    };
    Ok(panel_svg(&Panel {
        title: title.to_string(),
        lines: vec![
            format!("episode {}", ep.id),
            format!(
                "NE base {:.1} m ({}), RACO {:.1} m ({})",
                bm.ne_m,
                mark(bm.sr),
                fm.ne_m,
                mark(fm.sr)
            ),
            format!("stages that acted: {stages}"),
        ],
        objects: panel_objects(view, &rec, [d.pre_anchor_id, d.boundary_anchor_id]),
        target_xy: [rec.target_xyz[0], rec.target_xyz[1]],
        zone_circle,
        zone_rings,
        base: &bd.trajectory,
        raco: &d.trajectory,
        g0: [d.g0[0], d.g0[1]],
        corrected_goal: d.stage1_goal,
        handoff: d.handoff,
    }))
}

/// Every object of the scene as the panel draws it: its footprint (the ring, else the box of
/// its dimensions) and what it is to the episode.
fn panel_objects(
    view: &SceneView,
    rec: &LguviRecord,
    anchors: [Option<i64>; 2],
) -> Vec<PanelObject> {
    view.objects
        .iter()
        .map(|o| {
            let ring = match &o.ring {
                Some(r) => r.points.clone(),
                None => box_corners(
                    [o.position[0], o.position[1]],
                    [o.dimension[0] / 2.0, o.dimension[1] / 2.0],
                ),
            };
            (
                ring,
                o.id == rec.object_id,
                rec.hard_distractors.contains(&o.id),
                anchors.contains(&Some(o.id)),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typical_cases_are_the_lower_medians_of_wins_and_losses() {
        let acted = [true, true, false, true, true, true, true];
        let dne = [-5.0, -1.0, -100.0, -3.0, 2.0, 9.0, 0.0];
        // Wins among the acted: -5 (0), -3 (3), -1 (1): median -3; losses 2 (4), 9 (5): lower 2.
        let p = median_cases(&acted, &dne);
        assert_eq!(p.win, Some((3, 3)));
        assert_eq!(p.loss, Some((4, 2)));
        assert_eq!(median_cases(&[false], &[-1.0]), Picks::default());
    }
}
