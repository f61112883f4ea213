//! `raco-cli reproduce`: every table and figure of the paper in one run, on the same episodes
//! and seeds, as `OUT/report.{md,json,html}` and `OUT/figures/*.svg`.
//!
//! Each finished (split, variant, map perturbation) run is cached in `OUT/cache/<key>.json`
//! (its scored episodes, trigger rates, and the decisions Fig. 3 draws); the key hashes
//! everything the run depends on, so a rerun reuses it and writes byte-identical reports. The
//! reports hold no measured time: the runs' compute time (from the cache when cached) and the
//! wall time of this invocation go to stderr and `OUT/timing.json`, so two fresh runs write
//! byte-identical reports.
//!
//! The modules: `args` (options and the plan of runs), `cache` (the run cache), `tables` (one
//! function per paper table), `figures` (Figs. 1 and 3), `cells` (how a number is written in a
//! cell), `svg` (the figures' drawing), `report` (the sections rendered and written); the table
//! model and its renderers are `crate::table`.

pub mod args;
pub(crate) mod cache;
mod cells;
pub(crate) mod figures;
mod report;
pub(crate) mod svg;
mod tables;

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{Context, bail};

use lguvi_core::metrics::Association;
use lguvi_core::model::Split;
use lguvi_core::source::write_atomic;
use lguvi_core::trajectories::teacher;
use raco_runtime::runner::Variant;

pub use args::ReproduceArgs;
use args::{ABLATION_SPLITS, MAIN_SPLITS, PERTURBATIONS};
use cache::{RunCache, bundle_sha};
use report::Section;
use tables::Reference;

use crate::setup::{random_trajectories, setup};

pub fn reproduce(a: &ReproduceArgs) -> anyhow::Result<()> {
    let a = &a.with_data_defaults();
    crate::paths::check_reproduce(&a.rt, &a.out)?;
    let t_start = Instant::now();
    if a.rt.perturb != "none" {
        bail!("reproduce runs its own map perturbations (S4); --perturb is not used here");
    }
    log::info!("[1/5] setup: dataset, world, backbone, bundle");
    let seeds_args = a.seeds.then(|| seeds_args(a)).transpose()?;
    crate::setup::start_onnx_runtime_early(&a.rt, true);
    let mut s = setup(&a.rt)?;
    // Up to eight variants fly each split with models and the same bundle, and ask many of the
    // same inputs (the pre-stage's, in every variant with the type filter): the memo answers
    // an input asked again.
    s.session.keep_model_outputs();
    if s.session.models.is_none() {
        bail!(
            "reproduce needs a model bundle (--bundle DIR, or models/embedded in the current directory)"
        );
    }
    // Every model opens now: a broken ONNX Runtime or model file fails before any flight, and the
    // full+confirm check below then asks only whether the bundle has the verifier.
    s.session
        .open_models()
        .map_err(|e| crate::setup::session_error(e, a.rt.no_bundle))?;
    for sp in MAIN_SPLITS {
        // reproduce needs val_seen, val_unseen and test_unseen, each with episodes.
        crate::data::split_episodes(&s.ds, sp, &a.rt.data)?;
    }
    let dir = a.out.join("cache");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::create_dir_all(a.out.join("figures"))
        .with_context(|| format!("cannot create {}", a.out.join("figures").display()))?;
    let mut c = RunCache::new(a, s, dir);
    run_all(&mut c)?;
    log::info!("[5/5] tables, figures, report");
    let mut reference = BTreeMap::new();
    for sp in MAIN_SPLITS {
        let eps = &c.s.ds.splits[&sp].episodes;
        let (random, teacher) = rayon::join(|| random_trajectories(&c.s, sp, 0), || teacher(eps));
        let [r, t]: [lguvi_core::score::ScoreFile; 2] = c
            .score_each(
                sp,
                &[
                    (&random, "random", Association::Claim),
                    (&teacher, "teacher", Association::Claim),
                ],
            )?
            .try_into()
            .map_err(|_| anyhow::anyhow!("two methods, two score files"))?;
        reference.insert(sp, (r, t));
    }
    let mut sections = sections(&c, &reference)?;
    if let Some(sa) = &seeds_args {
        log::info!("the seeds grid (--seeds; raco-cli seeds)");
        let o = crate::seeds::grid(sa, &a.out, &["seeds.json"])?;
        crate::seeds::write_json(&o, sa)?;
        let (summary, each) = crate::seeds::tables(&o);
        sections.push(Section {
            id: "seeds".to_string(),
            title: "Over seeds (world × simulator × training seeds)".to_string(),
            text: Vec::new(),
            tables: vec![summary, each],
            figures: Vec::new(),
        });
    }
    let header = header(&c);
    let n_figures = report::write(&a.out, &header, &sections, meta(&c), &c.s.ds.data_hash)?;

    let compute_s: f64 = c.runs.values().map(|r| r.seconds).sum();
    let wall = t_start.elapsed().as_secs_f64();
    let memo = c.s.session.output_memo_stats();
    let timing = serde_json::json!({"wall_seconds": wall, "compute_seconds": compute_s, "runs": c.runs.len(), "cached": c.hits, "computed": c.computed,
        "model_inputs_computed": memo.map(|m| m.misses), "model_inputs_from_memo": memo.map(|m| m.hits)});
    let tp = a.out.join("timing.json");
    write_atomic(&tp, timing.to_string().as_bytes())
        .with_context(|| format!("cannot write {}", tp.display()))?;
    outln!(
        "wrote {}, report.json, report.html and {n_figures} figures to {}",
        a.out.join("report.md").display(),
        a.out.display()
    )?;
    log::info!(
        "reproduce: {} runs ({} cached, {} computed), total time {wall:.2} s",
        c.runs.len(),
        c.hits,
        c.computed
    );
    if let Some(m) = memo {
        log::info!(
            "reproduce: the models answered {} inputs; {} more were asked again and read from the memo",
            m.misses,
            m.hits
        );
    }
    Ok(())
}

/// `raco-cli seeds`' options for `reproduce --seeds`: its default grid at reproduce's scale,
/// bootstrap and builder settings; only for the embedded dataset and the simulated backbone.
fn seeds_args(a: &ReproduceArgs) -> anyhow::Result<crate::seeds::SeedsArgs> {
    if a.rt.data.data.is_some() || a.rt.backbone != "simulated" {
        bail!(
            "--seeds runs the grid of embedded worlds with the simulated backbone; it is not used with --data or --backbone {}",
            a.rt.backbone
        );
    }
    Ok(crate::seeds::SeedsArgs::grid_of(
        a.rt.data.embedded_scale,
        a.rt.build.clone(),
        a.rt.sim_params.clone(),
        a.bootstrap,
        a.bootstrap_seed,
        a.out.clone(),
    ))
}

/// Every run the report needs, in the order the log announces them.
fn run_all(c: &mut RunCache<'_>) -> anyhow::Result<()> {
    log::info!("[2/5] main results and inspection diagnostics (Tables 2, 3, S5)");
    for sp in MAIN_SPLITS {
        c.run(sp, Variant::Base, "none")?;
        c.run(sp, Variant::Full, "none")?;
    }
    // full+confirm (issue 16) when the bundle has the confirmation verifier.
    if c.s.session.check(Variant::FullConfirm, false).is_ok() {
        log::info!("      full+confirm: the bundle has the confirmation verifier");
        for sp in MAIN_SPLITS {
            c.run(sp, Variant::FullConfirm, "none")?;
        }
    }
    log::info!("[3/5] module and terminal ablations (Table 5, S2)");
    let ablation = [
        Variant::PreOnly,
        Variant::BoundaryOnly,
        Variant::PreBoundary,
        Variant::FullNoTypeFilter,
        Variant::ActionLen21,
        Variant::Fixed5m,
    ];
    for sp in ABLATION_SPLITS {
        for v in ablation {
            c.run(sp, v, "none")?;
        }
    }
    log::info!("[4/5] map-aware heuristics (S3) and map perturbations (S4)");
    for v in [Variant::NearestType, Variant::NearestTypeGeometryTerminal] {
        c.run(Split::TestUnseen, v, "none")?;
    }
    for (p, _) in PERTURBATIONS {
        c.run(Split::ValUnseen, Variant::Full, p)?;
    }
    Ok(())
}

/// The report's sections, in the paper's order.
fn sections(c: &RunCache<'_>, reference: &Reference) -> anyhow::Result<Vec<Section>> {
    let cfg = crate::args::build_config(&c.a.rt.build);
    Ok(vec![
        tables::table1(c, &cfg)?,
        tables::table2(c, reference)?,
        tables::table3(c)?,
        tables::table5(c)?,
        tables::table_s2(c)?,
        tables::table_s3(c)?,
        tables::table_s4(c)?,
        tables::table_s5(c)?,
        figures::fig1(c),
        figures::fig3(c, &cfg)?,
    ])
}

/// The lines under the report's title: what made it, the seeds, the runs.
fn header(c: &RunCache<'_>) -> Vec<String> {
    let (a, s) = (c.a, &c.s);
    let bundle_sha = bundle_sha(s);
    vec![
        format!(
            "Generated by `raco-cli reproduce` {} on {} (data hash {}), backbone {}, {} (manifest sha256 {}), profile hett_2d.",
            env!("CARGO_PKG_VERSION"),
            s.ds.source,
            &s.ds.data_hash,
            s.session.backbone_label,
            s.bundle_note,
            &bundle_sha[..16.min(bundle_sha.len())]
        ),
        format!(
            "Seeds: simulated backbone {}, map perturbations {}, random flights 0, candidate pool {}; paired bootstrap of {} resamples (seed {}); every Δ is paired on the same episodes, with its 95% intervals over episodes [..] and over maps {{..}}.",
            a.rt.sim_seed,
            a.rt.perturb_seed,
            a.rt.build.pool_seed,
            a.bootstrap.max(1),
            a.bootstrap_seed
        ),
        // No time here: a measured figure would make two fresh runs differ (timing.json has it).
        format!(
            "Runs: {} (split × variant × map perturbation); their compute time and this invocation's wall time are in timing.json and on stderr, not in the reports, which are byte-identical across runs.",
            c.runs.len()
        ),
    ]
}

/// report.json's `meta`.
fn meta(c: &RunCache<'_>) -> serde_json::Value {
    let (a, s) = (c.a, &c.s);
    let mut meta = serde_json::json!({
        "tool": "raco-cli",
        "version": env!("CARGO_PKG_VERSION"),
        "data": s.ds.source,
        "data_hash": s.ds.data_hash,
        "backbone": s.session.backbone_label,
        "sim_seed": a.rt.sim_seed,
        "perturb_seed": a.rt.perturb_seed,
        "bundle": s.bundle_note,
        "bundle_manifest_sha256": bundle_sha(s),
        "bundle_provenance": s.session.models.as_ref().map(|m| m.bundle.provenance().clone()),
        "thresholds": s.session.models.as_ref().map(|m| m.thresholds),
        "bootstrap": a.boot(),
        "profile": "hett_2d",
        "runs": c.runs.len(),
    });
    // Present only when a bundle flew a backbone it was not trained for (--allow-backbone-mismatch).
    if let (Some(m), Some(obj)) = (&s.session.backbone_mismatch, meta.as_object_mut()) {
        obj.insert("backbone_mismatch".into(), serde_json::json!(m));
    }
    meta
}
