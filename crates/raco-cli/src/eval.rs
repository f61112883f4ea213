//! `raco-cli eval` and `raco-cli features`: the RACO runtime on a split of a dataset. The flags
//! are `args.rs`'s, the prepared runtime `setup.rs`'s; this module flies, scores and writes.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use rayon::prelude::*;
use serde::Serialize;

use lguvi_core::metrics::{Association, METRICS};
use lguvi_core::model::{EpisodeId, Split};
use lguvi_core::score::{ScoreError, ScoreFile, ScoreOptions, SplitScorer};
use lguvi_core::source::write_atomic;
use lguvi_core::stats::{Bootstrap, PairedDelta, paired};
use lguvi_core::trajectories::{TrajectorySet, teacher};
use raco_runtime::backbone::{Backbone, BackboneRecord, Recorder, ReplayBackbone};
use raco_runtime::eval::{
    ClaimCounts, Diagnosis, PathChange, Perturbation, TriggerRates, claim_counts, diagnose,
    path_change, trajectories, trigger_rates,
};
use raco_runtime::runner::{EpisodeRun, LoadedModels, Variant};

use crate::args::{EvalArgs, FeaturesArgs};
use crate::setup::{
    CoarseModes, Setup, coarse_modes, random_trajectories, run_variant, run_with_base,
    score_options, session_error, setup_for,
};
use crate::{data, table};

pub fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

pub fn diagnosis_text(name: &str, d: &Diagnosis) -> String {
    let mut out = String::new();
    let f = d.failures.max(1) as f64;
    let _ = writeln!(
        out,
        "failure diagnosis (Fig. 1), {name}: {} failures of {} episodes; near-miss 20-35 m {} ({}), hard-distractor association {} ({}), farther than 80 m {} ({})",
        d.failures,
        d.episodes,
        d.near_miss_20_35,
        pct(d.near_miss_20_35 as f64 / f),
        d.distractor,
        pct(d.distractor as f64 / f),
        d.far_off,
        pct(d.far_off as f64 / f)
    );
    let _ = write!(out, "  final-to-target residual histogram (5 m bins):");
    for (i, c) in d.residual_hist.iter().enumerate() {
        let lo = i as f64 * raco_runtime::eval::HIST_BIN_M;
        let band = if (20.0..35.0).contains(&lo) { "*" } else { "" };
        if i == d.residual_hist.len() - 1 {
            let _ = write!(out, " >={lo:.0}:{c}");
        } else {
            let _ = write!(out, " {lo:.0}{band}:{c}");
        }
    }
    out.push_str("  (* = 20-35 m band)\n");
    out
}

#[derive(Serialize)]
struct EvalMeta<'a> {
    tool: &'static str,
    version: &'static str,
    split: Split,
    variant: &'a str,
    backbone: &'a str,
    sim_seed: u64,
    data: &'a str,
    data_hash: &'a str,
    bundle: &'a str,
    bundle_provenance: Option<&'a serde_json::Value>,
    /// sha256 of the bundle's manifest (which holds every model file's sha256).
    bundle_manifest_sha256: Option<&'a str>,
    thresholds: Option<raco_runtime::runner::Thresholds>,
    perturbation: Perturbation,
    random_seed: u64,
    bootstrap: Bootstrap,
    /// `--episodes` / `--limit`, when the split was cut.
    #[serde(skip_serializing_if = "Option::is_none")]
    selection: Option<&'a crate::episodes::Selection>,
    /// The bundle was trained for another backbone (`--allow-backbone-mismatch`).
    #[serde(skip_serializing_if = "Option::is_none")]
    backbone_mismatch: Option<&'a raco_runtime::session::BackboneMismatch>,
}

#[derive(Serialize)]
struct EvalOut<'a> {
    meta: EvalMeta<'a>,
    coarse_modes: Option<CoarseModes>,
    claims: ClaimCounts,
    trigger_rates: TriggerRates,
    path_change_vs_base: PathChange,
    diagnosis_base: Diagnosis,
    diagnosis_variant: Diagnosis,
    /// `variant` is scored under the claim protocol (RACO's predicted_object_id where it names
    /// one), `variant_rule` under the post-hoc rule; each file's meta says which.
    scores: BTreeMap<&'a str, &'a ScoreFile>,
    /// variant (claim) − base.
    paired_vs_base: BTreeMap<String, PairedDelta>,
    /// variant (rule) − base.
    paired_vs_base_rule: BTreeMap<String, PairedDelta>,
}

#[derive(Serialize)]
struct RunLine<'a> {
    episode_id: String,
    trajectory: &'a [[f64; 3]],
    /// RACO's claimed object (null where no correction acted): `score` uses it by default.
    predicted_object_id: Option<i64>,
    stage_boundaries: &'a [usize],
    action_ends: &'a [usize],
    /// The decisions, carried in the native format's free `extra` field.
    extra: &'a EpisodeRun,
}

/// The runs as JSONL, after a provenance header line (the trajectory loader skips it).
pub fn write_runs(
    path: &Path,
    provenance: &crate::provenance::Provenance,
    runs: &[(EpisodeId, EpisodeRun)],
) -> anyhow::Result<()> {
    let mut bytes = crate::provenance::jsonl_header(provenance)?;
    for (id, r) in runs {
        serde_json::to_writer(
            &mut bytes,
            &RunLine {
                episode_id: id.to_string(),
                trajectory: &r.trajectory,
                predicted_object_id: r.predicted_object_id,
                stage_boundaries: &r.stage_boundaries,
                action_ends: &r.action_ends,
                extra: r,
            },
        )?;
        bytes.push(b'\n');
    }
    write_atomic(path, &bytes).with_context(|| format!("cannot write {}", path.display()))?;
    log::debug!("wrote {}", path.display());
    Ok(())
}

/// The runs of base and the variant, and the backbone's records when they are kept.
type Flown = (
    Vec<(EpisodeId, EpisodeRun)>,
    Vec<(EpisodeId, EpisodeRun)>,
    Vec<BackboneRecord>,
);

/// Flies base and the variant, through the checkpoint journal when one is named.
fn fly(s: &Setup, a: &EvalArgs, split: Split, variant: Variant) -> anyhow::Result<Flown> {
    if let Some(cp) = &a.checkpoint {
        let p = crate::checkpoint::run_resumable(s, a, split, variant, cp)?;
        return Ok((p.base, p.variant, p.backbone));
    }
    let backbone = s.backbone()?;
    let rec = Recorder::new(backbone);
    let recorded: &dyn Backbone = if a.record_backbone.is_some() {
        &rec
    } else {
        backbone
    };
    let (base, runs) = if variant == Variant::Base {
        // The variant is the base: one flight serves both.
        let base = run_variant(s, split, Variant::Base, false, recorded)?;
        (base.clone(), base)
    } else {
        // Both flights of an episode from one opening (parse, coarse goal, anchors); the
        // recorder, if any, sees the variant's calls only, as in a run of the variant alone.
        run_with_base(s, split, variant, backbone, recorded)?
    };
    Ok((base, runs, rec.into_records()))
}

/// Every score file of one eval and the paired deltas.
struct Scored {
    random: ScoreFile,
    teacher: ScoreFile,
    base: ScoreFile,
    variant: ScoreFile,
    variant_rule: ScoreFile,
    deltas: BTreeMap<String, PairedDelta>,
    deltas_rule: BTreeMap<String, PairedDelta>,
    boot: Bootstrap,
}

/// One of `score_all`'s jobs: the score files of one trajectory set, in order.
type ScoreJob<'j> = &'j (dyn Fn() -> Result<Vec<ScoreFile>, ScoreError> + Sync);

/// The seed of the Random baseline's flights.
const RANDOM_SEED: u64 = 0;

fn score_all(
    s: &Setup,
    a: &EvalArgs,
    split: Split,
    vname: &str,
    base: &[(EpisodeId, EpisodeRun)],
    runs: &[(EpisodeId, EpisodeRun)],
) -> anyhow::Result<Scored> {
    let eps = &s.ds.splits[&split].episodes;
    let (claim, rule) = (
        score_options(a, Association::Claim),
        score_options(a, Association::Rule),
    );
    // The five methods score the same episodes: their records and perception scenes are made
    // once, and the methods are scored side by side (each result is what it is alone). Each
    // job makes its trajectories and frees them when scored, so no more of them are held at
    // once than jobs run.
    let scorer = SplitScorer::new(&s.ds, &s.scenes, split, &claim)?.with_records();
    let score = |t: &TrajectorySet, name: &str, o: &ScoreOptions| scorer.score(t, name, o);
    let jobs: [ScoreJob<'_>; 4] = [
        &|| {
            Ok(vec![score(
                &random_trajectories(s, split, RANDOM_SEED),
                "random",
                &claim,
            )?])
        },
        &|| Ok(vec![score(&teacher(eps), "teacher", &claim)?]),
        // The base names no object: its ô follows the rule under either protocol.
        &|| {
            Ok(vec![score(
                &trajectories(base, "base"),
                "raco-base",
                &claim,
            )?])
        },
        &|| {
            let t = trajectories(runs, vname);
            let (by_claim, by_rule) =
                rayon::join(|| score(&t, vname, &claim), || score(&t, vname, &rule));
            Ok(vec![by_claim?, by_rule?])
        },
    ];
    let files: Vec<Result<Vec<ScoreFile>, ScoreError>> = jobs.par_iter().map(|j| j()).collect();
    // The records are no longer needed: freed before the paired bootstraps.
    drop(scorer);
    // The first failure in the order above, as when they were scored one after the other.
    let files: Vec<ScoreFile> = files
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten()
        .collect();
    let [random, teacher, base, variant, variant_rule]: [ScoreFile; 5] = files
        .try_into()
        .map_err(|_| anyhow::anyhow!("five methods, five score files"))?;
    crate::commands::warn_profile_counts(&variant);
    let boot = Bootstrap {
        samples: a.bootstrap.max(1),
        seed: a.bootstrap_seed,
    };
    let (deltas, deltas_rule) = rayon::join(
        || paired(&base.episodes, &variant.episodes, boot),
        || paired(&base.episodes, &variant_rule.episodes, boot),
    );
    Ok(Scored {
        random,
        teacher,
        base,
        variant,
        variant_rule,
        deltas,
        deltas_rule,
        boot,
    })
}

pub fn eval(a: &EvalArgs) -> anyhow::Result<()> {
    crate::paths::check_eval(a)?;
    crate::setup::start_onnx_runtime_early(&a.rt, a.variant.needs_models());
    // Never dropped: the command ends the process, which frees the dataset, the scenes and the
    // models at once (freeing them piece by piece took about 25 ms, on one thread, at the end).
    // Only the split flown is parsed; the others are hashed into the data hash.
    let mut s = std::mem::ManuallyDrop::new(setup_for(&a.rt, true, Some(a.split))?);
    let split = a.split;
    data::split_episodes(&s.ds, split, &a.rt.data)?;
    let selection = crate::episodes::apply(&mut s.ds, split, &a.select)?;
    // A variant that cannot run is refused, never replaced by another.
    let variant = a.variant;
    s.session
        .check(variant, false)
        .map_err(|e| session_error(e, a.rt.no_bundle))?;
    let t0 = std::time::Instant::now();
    // The runs and the score files are not freed either, like the setup: the process ends
    // right after (their drops took 9.4-12.6 ms on one thread at the end of a full eval of
    // test_unseen at scale 1, timed in six runs).
    let flown = std::mem::ManuallyDrop::new(fly(&s, a, split, variant)?);
    let (base, runs, records) = (&flown.0, &flown.1, &flown.2);
    let elapsed = t0.elapsed().as_secs_f64();
    if let Some(p) = &a.record_backbone {
        let bytes = ReplayBackbone::to_jsonl(Some(&s.backbone()?.identity()), records)?;
        write_atomic(p, &bytes).with_context(|| format!("cannot write {}", p.display()))?;
        log::debug!("wrote {}", p.display());
    }
    let vname = format!("raco-{}", variant.as_str());
    let sc = std::mem::ManuallyDrop::new(score_all(&s, a, split, &vname, base, runs)?);
    let report = Report {
        rates: trigger_rates(runs),
        claims: claim_counts(runs),
        pc: path_change(&sc.base.episodes, &sc.variant.episodes),
        d_base: diagnose(&sc.base.episodes),
        d_var: diagnose(&sc.variant.episodes),
        modes: coarse_modes(&s, split),
    };
    let prov =
        crate::provenance::provenance(Some(&s.ds.data_hash), &[("random_seed", RANDOM_SEED)]);
    if let Some(p) = &a.runs {
        write_runs(p, &prov, runs)?;
    }
    if let Some(p) = &a.record {
        let t = std::time::Instant::now();
        let r = crate::record::Runs {
            split,
            variant,
            base,
            f_base: &sc.base,
            runs,
            f_var: &sc.variant,
        };
        crate::record::write_recording(p, &s, a, &prov, &r)?;
        log::debug!(
            "wrote the recording {} in {:.2} s",
            p.display(),
            t.elapsed().as_secs_f64()
        );
    }
    let out = eval_out(&s, a, selection.as_ref(), &sc, &report);
    let stamped = crate::provenance::stamp(prov, &out);
    if let Some(p) = &a.json {
        crate::commands::write_json(p, &stamped)?;
    }
    // Every result file is written: the journal has done its work.
    if let Some(cp) = &a.checkpoint {
        crate::checkpoint::finish(cp)?;
    }
    match a.format {
        crate::episodes::RowsFormat::Json => return crate::commands::print_json(&stamped),
        crate::episodes::RowsFormat::Csv => {
            let files = [
                ("random", &sc.random),
                ("teacher", &sc.teacher),
                ("raco-base", &sc.base),
                (vname.as_str(), &sc.variant),
            ];
            out!("{}", crate::episodes::csv(&files)?)?;
            return Ok(());
        }
        crate::episodes::RowsFormat::Table => {}
    }
    print_tables(&s, a, &sc, &report)?;
    log::debug!("ran base and {} in {elapsed:.2} s", variant.as_str());
    Ok(())
}

/// The diagnostics of one eval beside its scores.
struct Report {
    rates: TriggerRates,
    claims: ClaimCounts,
    pc: PathChange,
    d_base: Diagnosis,
    d_var: Diagnosis,
    modes: Option<CoarseModes>,
}

fn eval_out<'a>(
    s: &'a Setup,
    a: &'a EvalArgs,
    selection: Option<&'a crate::episodes::Selection>,
    sc: &'a Scored,
    r: &Report,
) -> EvalOut<'a> {
    let models = s.session.models.as_ref();
    let mut scores = BTreeMap::new();
    scores.insert("random", &sc.random);
    scores.insert("teacher", &sc.teacher);
    scores.insert("base", &sc.base);
    scores.insert("variant", &sc.variant);
    scores.insert("variant_rule", &sc.variant_rule);
    EvalOut {
        meta: EvalMeta {
            tool: "raco-cli",
            version: env!("CARGO_PKG_VERSION"),
            split: a.split,
            variant: a.variant.as_str(),
            backbone: &s.session.backbone_label,
            sim_seed: a.rt.sim_seed,
            data: &s.ds.source,
            data_hash: &s.ds.data_hash,
            bundle: &s.bundle_note,
            bundle_provenance: models.map(|m| m.bundle.provenance()),
            bundle_manifest_sha256: models.map(|m| m.bundle.manifest_sha256()),
            thresholds: models.map(|m| m.thresholds),
            perturbation: s.session.perturbation,
            random_seed: RANDOM_SEED,
            bootstrap: sc.boot,
            selection,
            backbone_mismatch: s.session.backbone_mismatch.as_ref(),
        },
        coarse_modes: r.modes.clone(),
        claims: r.claims,
        trigger_rates: r.rates,
        path_change_vs_base: r.pc,
        diagnosis_base: r.d_base.clone(),
        diagnosis_variant: r.d_var.clone(),
        scores,
        paired_vs_base: sc.deltas.clone(),
        paired_vs_base_rule: sc.deltas_rule.clone(),
    }
}

/// The table output of `eval` on stdout.
fn print_tables(s: &Setup, a: &EvalArgs, sc: &Scored, r: &Report) -> anyhow::Result<()> {
    let split = a.split;
    let variant = a.variant;
    let vname = format!("raco-{}", variant.as_str());
    let n = s.ds.splits[&split].episodes.len();
    outln!(
        "RACO eval: split {split}, {n} episodes; backbone {}; {}; variant {}{}",
        s.session.backbone_label,
        s.bundle_note,
        variant.as_str(),
        if s.session.perturbation.is_none() {
            String::new()
        } else {
            format!("; runtime map perturbed ({})", a.rt.perturb)
        }
    )?;
    let rows = [
        ("Random".to_string(), &sc.random),
        ("Human (teacher)".to_string(), &sc.teacher),
        ("RACO-Base".to_string(), &sc.base),
        (format!("RACO ({})", variant.as_str()), &sc.variant),
        (
            format!("RACO ({}) [rule]", variant.as_str()),
            &sc.variant_rule,
        ),
    ];
    outln!()?;
    out!(
        "{}",
        table::main_table(
            "Main results (paper Table 2, hett_2d)",
            &rows[..4],
            &METRICS[..4]
        )
    )?;
    outln!()?;
    out!(
        "{}",
        table::main_table(
            "Inspection diagnostics (paper Table 3; ô by RACO's claim, [rule]: by the post-hoc rule)",
            &rows[2..],
            &METRICS[4..]
        )
    )?;
    let claims = r.claims;
    if a.variant.plan().confirm {
        // The confirmation stage replaces the other claims: it names its confirmed object or none.
        outln!(
            "RACO names an object in {} of {} episodes (the confirmation stage, re-approaching in {}; it abstains in {}, where ô follows the rule)",
            claims.named,
            claims.episodes,
            claims.confirm_reapproached,
            claims.confirm_abstained
        )?;
    } else {
        outln!(
            "RACO names an object in {} of {} episodes (terminal {}, boundary {}, pre-stage {}); elsewhere ô follows the rule",
            claims.named,
            claims.episodes,
            claims.terminal,
            claims.boundary,
            claims.pre
        )?;
    }
    outln!()?;
    out!(
        "{}",
        table::compare_table("raco-base", &vname, sc.variant.episodes.len(), &sc.deltas)
    )?;
    outln!()?;
    out!(
        "{}",
        table::compare_table(
            "raco-base",
            &format!("{vname} [rule]"),
            sc.variant_rule.episodes.len(),
            &sc.deltas_rule
        )
    )?;
    outln!()?;
    let rates = r.rates;
    outln!(
        "trigger rates (S5): pre-stage {}, boundary {}, terminal {} (boundary gate fired {}, terminal band eligible {})",
        pct(rates.pre),
        pct(rates.boundary),
        pct(rates.terminal),
        pct(rates.boundary_gate_fired),
        pct(rates.terminal_eligible)
    )?;
    outln!(
        "path length vs base: mean {:+.2} m, median {:+.2} m, unchanged {}/{}",
        r.pc.mean_m,
        r.pc.median_m,
        r.pc.unchanged,
        r.pc.episodes
    )?;
    if let Some(m) = &r.modes {
        let t = n.max(1) as f64;
        outln!(
            "simulated backbone coarse goals: near-correct {}, drift to a look-alike {}, far-off {}",
            pct(m.near_correct as f64 / t),
            pct(m.drift as f64 / t),
            pct(m.far_off as f64 / t)
        )?;
    }
    out!("{}", diagnosis_text("RACO-Base", &r.d_base))?;
    out!("{}", diagnosis_text(&vname, &r.d_var))?;
    Ok(())
}

/// Frozen-backbone runs (variant base by default) with the runtime's feature rows, joined with
/// offline labels.
/// Models in the bundle (it may be partial) run in shadow mode, so later-stage features see
/// the earlier stages' outputs as a full run would.
pub fn features(a: &FeaturesArgs) -> anyhow::Result<()> {
    crate::paths::check_features(a)?;
    // Only the split whose tables are written is parsed; the others are hashed.
    let s = setup_for(&a.rt, false, Some(a.split))?;
    let split = a.split;
    let eps = data::split_episodes(&s.ds, split, &a.rt.data)?;
    let runs = run_variant(&s, split, a.variant, true, s.backbone()?)?;
    let truth: BTreeMap<EpisodeId, &lguvi_core::model::Episode> =
        eps.episodes.iter().map(|e| (e.id.clone(), e)).collect();
    let image_dim = s.session.image_dim;
    let sel = raco_runtime::features::selector_features(image_dim);
    let tables = raco_runtime::offline::build_tables(&runs, &truth, sel.len())
        .map_err(anyhow::Error::msg)?;
    let meta = serde_json::json!({
        "provenance": crate::provenance::provenance(Some(&s.ds.data_hash), &[]),
        "tool": "raco-cli",
        "version": env!("CARGO_PKG_VERSION"),
        "split": split,
        "variant": a.variant.as_str(),
        "backbone": s.session.backbone_label,
        "sim_seed": a.rt.sim_seed,
        "data": s.ds.source,
        "data_hash": s.ds.data_hash,
        "bundle": s.bundle_note,
        "shadow_models": s.session.models.as_ref().map(LoadedModels::present).unwrap_or_default(),
        "backbone_identity": s.session.backbone_identity,
        "backbone_mismatch": s.session.backbone_mismatch,
        "image_dim": image_dim,
    });
    raco_runtime::offline::write_tables(&a.out, &tables, &sel, meta).map_err(anyhow::Error::msg)?;
    log::debug!(
        "wrote the feature tables and tables.json to {}",
        a.out.display()
    );
    outln!(
        "wrote feature tables of {} episodes of {split} ({} ranker rows, {} terminal rows) to {}",
        tables.episode_ids.len(),
        tables.pre_ranker.rows,
        tables.terminal.rows,
        a.out.display()
    )?;
    Ok(())
}
