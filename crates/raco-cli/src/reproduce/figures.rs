//! The paper's figures: Fig. 1 (failure symptoms and residual histograms) and Fig. 3 (one
//! top-down case per correction stage), each a report section.

use anyhow::Context;

use lguvi_core::geometry::box_corners;
use lguvi_core::lguvi::{BuildConfig, LguviRecord, Zone, build_record};
use lguvi_core::model::{Episode, Split};
use raco_runtime::eval::{Diagnosis, HIST_BIN_M, diagnose};
use raco_runtime::runner::Variant;
use raco_runtime::view::SceneView;

use super::args::MAIN_SPLITS;
use super::cache::{CachedRun, Decision, RunCache};
use super::cells::pct;
use super::report::{Figure, Section};
use super::svg::{Panel, PanelObject, panel_svg, residual_histogram};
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
            caption: format!("Fig. 1 ({sp}): final-to-target residuals of RACO-Base and RACO (full); the 20–35 m near-miss band shaded."),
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

/// Fig. 3: the first val_unseen episode (in episode order) where each stage acted and RACO
/// succeeded while base failed (relaxed to "acted and RACO succeeded", then "acted").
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
    let mut text = Vec::new();
    for (stage, name) in STAGES {
        let Some(i) = pick(stage, eps.len(), full, base) else {
            text.push(format!(
                "Fig. 3 ({name}): no val_unseen episode where it acted."
            ));
            continue;
        };
        let ep = &eps[i];
        figs.push(Figure {
            file: format!("fig3_{stage}.svg"),
            caption: format!(
                "Fig. 3, {name}: {}; instruction: “{}”",
                ep.id, ep.instruction
            ),
            svg: case_svg(c, cfg, name, ep, i, full, base)?,
        });
    }
    text.push(format!("Chosen deterministically on {sp}: the first episode where the stage acted, RACO succeeded and base failed. Ground truth (target, hard distractors, zone) is drawn for the reader only; RACO never sees it."));
    Ok(Section {
        id: "fig3".into(),
        title: "Qualitative cases (Fig. 3)".into(),
        text,
        figures: figs,
        ..Section::default()
    })
}

/// The episode Fig. 3 shows for `stage`, among the first `n`.
fn pick(stage: &str, n: usize, full: &CachedRun, base: &CachedRun) -> Option<usize> {
    let acted = |d: &Decision| match stage {
        "pre" => d.pre,
        "boundary" => d.boundary,
        _ => d.terminal,
    };
    let n = n.min(full.decisions.len()).min(base.score.episodes.len());
    let ok = |i: usize| full.score.episodes[i].sr;
    let bfail = |i: usize| !base.score.episodes[i].sr;
    (0..n)
        .find(|&i| acted(&full.decisions[i]) && ok(i) && bfail(i))
        .or_else(|| (0..n).find(|&i| acted(&full.decisions[i]) && ok(i)))
        .or_else(|| (0..n).find(|&i| acted(&full.decisions[i])))
}

/// The top-down panel of episode `i` (`ep`): the scene, the ground truth, both flights.
fn case_svg(
    c: &RunCache<'_>,
    cfg: &BuildConfig,
    name: &str,
    ep: &Episode,
    i: usize,
    full: &CachedRun,
    base: &CachedRun,
) -> anyhow::Result<String> {
    let s = &c.s;
    let d = &full.decisions[i];
    let scene = s
        .scenes
        .scenes
        .get(&ep.id.map_name)
        .context("scene missing")?;
    let rec = build_record(scene, ep, cfg, true)?;
    let view = s
        .session
        .world
        .get(&ep.id.map_name)
        .context("map missing")?;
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
    let bm = &base.score.episodes[i];
    let fm = &full.score.episodes[i];
    let mark = |ok: bool| if ok { "success" } else { "failure" };
    Ok(panel_svg(&Panel {
        title: format!("{name}: {}", ep.id),
        subtitle: format!(
            "base NE {:.1} m ({}), RACO NE {:.1} m ({})",
            bm.ne_m,
            mark(bm.sr),
            fm.ne_m,
            mark(fm.sr)
        ),
        objects: panel_objects(view, &rec, [d.pre_anchor_id, d.boundary_anchor_id]),
        target_xy: [rec.target_xyz[0], rec.target_xyz[1]],
        zone_circle,
        zone_rings,
        base: &base.decisions[i].trajectory,
        raco: &d.trajectory,
        g0: [d.g0[0], d.g0[1]],
        stage1_goal: d.stage1_goal,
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
