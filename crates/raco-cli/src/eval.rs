//! `raco-cli eval` and `raco-cli features`: the RACO runtime on a split of a dataset.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;

use lguvi_core::lguvi::PreparedScenes;
use lguvi_core::metrics::{Association, METRICS, Profile};
use lguvi_core::model::{Dataset, EpisodeId, Split};
use lguvi_core::score::{ScoreFile, ScoreOptions, score_split};
use lguvi_core::source::{FileSource, write_atomic};
use lguvi_core::stats::{Bootstrap, paired};
use lguvi_core::trajectories::{MethodTrajectory, TrajectorySet, teacher};
use raco_runtime::backbone::{Backbone, Recorder, ReplayBackbone};
use raco_runtime::eval::{
    Diagnosis, PathChange, Perturbation, TriggerRates, diagnose, path_change, run_split,
    runtime_scenes, trajectories, trigger_rates,
};
use raco_runtime::runner::{
    EpisodeRun, LoadedModels, RunOptions, RuntimeScene, Variant, random_flight,
};
use raco_runtime::view::{RuntimeEpisode, SceneView, load_appearance, scene_views};
use raco_runtime::world::{CoarseMode, SimulatedBackbone, load_world_files};

use crate::{BuildArgs, DataArgs, data, table};

/// The environment variable naming the bundle to use when `--bundle` is not given.
pub const BUNDLE_ENV: &str = "RACO_BUNDLE";

/// The committed bundle of the repository this binary was built from.
pub const REPO_BUNDLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/embedded");

/// Where the bundle comes from when none is named, with the name results show for it:
/// `$RACO_BUNDLE`, then the committed bundle of the repository the binary was built from (shown
/// as `models/embedded`, so that result files do not depend on where the checkout lies); never
/// the current directory. `Ok(None)` when neither exists; an error when `$RACO_BUNDLE` names a
/// folder without a manifest.
pub fn default_bundle() -> anyhow::Result<Option<(PathBuf, String)>> {
    if let Some(v) = std::env::var_os(BUNDLE_ENV).filter(|v| !v.is_empty()) {
        let d = PathBuf::from(v);
        if !d.join("manifest.json").is_file() {
            bail!(
                "{BUNDLE_ENV}={} is not a model bundle (no manifest.json there)",
                d.display()
            );
        }
        let label = d.display().to_string();
        return Ok(Some((d, label)));
    }
    let repo = Path::new(REPO_BUNDLE);
    Ok(repo
        .join("manifest.json")
        .is_file()
        .then(|| (repo.to_path_buf(), "models/embedded".to_string())))
}

/// A partial bundle runs only the variants whose models it has: a variant is never flown with
/// one of its modules silently missing.
pub fn partial_bundle_check(
    variant: Variant,
    models: &LoadedModels,
    bundle_note: &str,
) -> anyhow::Result<()> {
    let missing = variant.missing_models(&models.present());
    if !missing.is_empty() {
        bail!(
            "variant {} acts on the models {} that the {bundle_note} lacks (a partial bundle): pass a complete bundle, or a variant whose models it has",
            variant.as_str(),
            missing.join(", ")
        );
    }
    Ok(())
}

/// The refusal for a variant that needs models when no bundle is loaded.
pub fn needs_bundle_error(variant: Variant, no_bundle: bool) -> anyhow::Error {
    let why = if no_bundle {
        "--no-bundle was given".to_string()
    } else {
        format!(
            "none was found (no --bundle, {BUNDLE_ENV} unset, no models/embedded in the repository this binary was built from)"
        )
    };
    anyhow::anyhow!(
        "variant {} needs a model bundle and {why}: pass --bundle DIR or set {BUNDLE_ENV}=DIR (train one with `python -m raco_training fit`); without a bundle only base, nearest-type and nearest-type+geometry-terminal run",
        variant.as_str()
    )
}

fn parse_split(s: &str) -> Result<Split, String> {
    Split::parse(s).ok_or_else(|| {
        format!("unknown split `{s}` (train_seen, val_seen, val_unseen, test_unseen)")
    })
}

fn parse_variant(s: &str) -> Result<Variant, String> {
    Variant::parse(s).ok_or_else(|| {
        let all: Vec<&str> = Variant::ALL.iter().map(|v| v.as_str()).collect();
        format!("unknown variant `{s}` ({})", all.join(", "))
    })
}

/// What every runtime command shares: data, backbone, bundle, map perturbation.
#[derive(Args, Debug, Clone)]
pub struct RuntimeArgs {
    #[command(flatten)]
    pub data: DataArgs,
    #[command(flatten)]
    pub build: BuildArgs,
    /// Model bundle folder (manifest.json + ONNX files). Default: $RACO_BUNDLE, else the
    /// committed models/embedded of the repository this binary was built from.
    #[arg(long, value_name = "DIR")]
    pub bundle: Option<PathBuf>,
    /// Run without any bundle (only the model-free variants).
    #[arg(long, conflicts_with = "bundle")]
    pub no_bundle: bool,
    /// `simulated` (the embedded dataset's HETT-like backbone) or `replay:FILE` (recorded
    /// backbone outputs, JSONL).
    #[arg(long, default_value = "simulated", value_name = "B")]
    pub backbone: String,
    /// Seed of the simulated backbone's noise.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub sim_seed: u64,
    /// Perturb RACO's runtime map: `delete=0.1`, `position=5`, `category=0.2` (comma-separated).
    #[arg(long, default_value = "none", value_name = "SPEC")]
    pub perturb: String,
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub perturb_seed: u64,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub rt: RuntimeArgs,
    #[arg(long, default_value = "test_unseen", value_parser = parse_split)]
    pub split: Split,
    /// base, pre-only, boundary-only, pre+boundary, full, full-no-type-filter, terminal-none,
    /// action-len-21, fixed-5m, scale-adaptive, nearest-type, nearest-type+geometry-terminal.
    #[arg(long, default_value = "full", value_parser = parse_variant)]
    pub variant: Variant,
    /// Write everything (provenance, meta, scores, diagnostics) as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// table, json (what --json writes) or csv (the per-episode rows of every method), on stdout.
    #[arg(long, value_enum, default_value_t = crate::episodes::RowsFormat::Table)]
    pub format: crate::episodes::RowsFormat,
    #[command(flatten)]
    pub select: crate::episodes::SelectArgs,
    /// Write the variant's per-episode runs (trajectory, decisions) as JSONL; `raco-cli score
    /// --trajectories` reads it.
    #[arg(long, value_name = "FILE")]
    pub runs: Option<PathBuf>,
    /// Write base and the variant as one MCAP recording that Foxglove opens (scene, anchors,
    /// trajectories, decisions; docs/formats.md); `raco-cli score --trajectories` reads it.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Record the backbone's outputs for the variant's run (replay format).
    #[arg(long, value_name = "FILE")]
    pub record_backbone: Option<PathBuf>,
    #[arg(long, default_value_t = 1000, value_parser = crate::commands::parse_bootstrap)]
    pub bootstrap: usize,
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Journal finished chunks of episodes to FILE; rerun with the same inputs to resume after
    /// an interruption (same output bytes). Removed when eval finishes.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
}

/// The prepared runtime: dataset, world and runtime maps, backbone, models.
pub struct Setup {
    pub ds: Dataset,
    pub scenes: PreparedScenes,
    pub world: BTreeMap<String, SceneView>,
    pub maps: BTreeMap<String, RuntimeScene>,
    pub sim: Option<SimulatedBackbone>,
    pub replay: Option<ReplayBackbone>,
    pub models: Option<LoadedModels>,
    pub perturbation: Perturbation,
    pub backbone_label: String,
    pub bundle_note: String,
    /// `--no-bundle` was given (as opposed to no bundle found).
    pub no_bundle: bool,
}

impl Setup {
    pub fn backbone(&self) -> &dyn Backbone {
        match (&self.sim, &self.replay) {
            (_, Some(r)) => r,
            (Some(s), None) => s,
            (None, None) => unreachable_backbone(),
        }
    }
}

fn unreachable_backbone() -> &'static dyn Backbone {
    static EMPTY: std::sync::OnceLock<ReplayBackbone> = std::sync::OnceLock::new();
    EMPTY.get_or_init(ReplayBackbone::default)
}

/// The bundle note of a run with `--no-bundle`.
pub const NO_BUNDLE: &str = "no model bundle (--no-bundle)";

pub fn setup(a: &RuntimeArgs) -> anyhow::Result<Setup> {
    setup_with(a, true)
}

pub fn setup_with(a: &RuntimeArgs, require_all_models: bool) -> anyhow::Result<Setup> {
    let (ds, src) = data::open_with_source(&a.data)?;
    let src: &dyn FileSource = src.as_ref();
    let appearance = load_appearance(src).map_err(anyhow::Error::msg)?;
    let world = scene_views(&ds, appearance.as_ref());
    let perturbation =
        Perturbation::parse(&a.perturb, a.perturb_seed).map_err(anyhow::Error::msg)?;
    let maps = runtime_scenes(&world, &perturbation);
    let image_dim = maps.values().map(|m| m.image_dim).max().unwrap_or(0);
    let (sim, replay, backbone_label) = if a.backbone == "simulated" {
        let files = load_world_files(src).map_err(anyhow::Error::msg)?;
        if files.is_none() {
            log::info!(
                "note: the dataset has no lguvi_synth appearance file; the simulated backbone perceives by geometry only"
            );
        }
        (
            Some(SimulatedBackbone::new(&ds, files, a.sim_seed)),
            None,
            format!("simulated-hett (seed {})", a.sim_seed),
        )
    } else if let Some(f) = a.backbone.strip_prefix("replay:") {
        let r = ReplayBackbone::from_jsonl(Path::new(f)).map_err(anyhow::Error::msg)?;
        (None, Some(r), format!("replay ({f})"))
    } else {
        bail!(
            "unknown backbone `{}` (simulated, or replay:FILE)",
            a.backbone
        );
    };
    let bundle_dir = match (&a.bundle, a.no_bundle) {
        (_, true) => None,
        (Some(d), _) => Some((d.clone(), d.display().to_string())),
        (None, false) => default_bundle()?,
    };
    let (models, bundle_note) = match bundle_dir {
        Some((d, label)) => {
            let m = LoadedModels::open(&d, image_dim, require_all_models)?;
            (Some(m), format!("bundle {label}"))
        }
        None if a.no_bundle => (None, NO_BUNDLE.to_string()),
        None => (None, "no model bundle found".to_string()),
    };
    let scenes = PreparedScenes::new(&ds);
    Ok(Setup {
        ds,
        scenes,
        world,
        maps,
        sim,
        replay,
        models,
        perturbation,
        backbone_label,
        bundle_note,
        no_bundle: a.no_bundle,
    })
}

/// Progress of `n` episodes labelled `what` (split and variant): `progress.rs`.
pub fn progress(n: usize, what: &str) -> crate::progress::Progress {
    crate::progress::Progress::new(n as u64, what)
}

/// Runs one variant of the runtime on a split.
pub fn run_variant(
    s: &Setup,
    split: Split,
    variant: Variant,
    log_features: bool,
    backbone: &dyn Backbone,
) -> anyhow::Result<Vec<(EpisodeId, EpisodeRun)>> {
    let models = s.models.as_ref().map(LoadedModels::models);
    if variant.needs_models() && models.is_none() {
        return Err(needs_bundle_error(variant, s.no_bundle));
    }
    // Training tables come from partial bundles by design (the stage being fitted has no
    // model yet); a result never does.
    if let Some(m) = s.models.as_ref().filter(|_| !log_features) {
        partial_bundle_check(variant, m, &s.bundle_note)?;
    }
    let n = s.ds.splits.get(&split).map_or(0, |e| e.episodes.len());
    let pb = progress(n, &format!("{split} {}", variant.as_str()));
    let tick = || pb.inc(1);
    // Base and the heuristics ignore the models; skip them for speed unless features are logged.
    let use_models = if variant.needs_models() || log_features {
        models.as_ref()
    } else {
        None
    };
    let runs = run_split(
        &s.ds,
        split,
        &s.world,
        &s.maps,
        backbone,
        use_models,
        &RunOptions {
            variant,
            log_features,
        },
        &tick,
    )?;
    pb.finish_and_clear();
    Ok(runs)
}

fn score(
    s: &Setup,
    split: Split,
    trajs: &TrajectorySet,
    method: &str,
    a: &EvalArgs,
    association: Association,
) -> anyhow::Result<ScoreFile> {
    let opts = ScoreOptions {
        profile: Profile::Hett2d,
        build: crate::commands::build_config(&a.rt.build),
        bootstrap: Bootstrap {
            samples: a.bootstrap.max(1),
            seed: a.bootstrap_seed,
        },
        allow_missing: false,
        association,
    };
    Ok(score_split(&s.ds, &s.scenes, split, trajs, method, &opts)?)
}

pub fn random_trajectories(s: &Setup, split: Split, seed: u64) -> TrajectorySet {
    let eps =
        s.ds.splits
            .get(&split)
            .map(|e| e.episodes.as_slice())
            .unwrap_or(&[]);
    TrajectorySet {
        by_episode: eps
            .iter()
            .filter_map(|e| {
                let v = s.world.get(&e.id.map_name)?;
                let (points, action_ends) =
                    random_flight(&RuntimeEpisode::from_episode(e), v, seed);
                Some((
                    e.id.clone(),
                    MethodTrajectory {
                        action_ends,
                        ..MethodTrajectory::new(points, None)
                    },
                ))
            })
            .collect(),
        format: "random",
        source: format!("random (seed {seed})"),
    }
}

/// Shares of the simulated backbone's coarse-goal modes.
#[derive(Debug, Clone, Serialize, Default)]
pub struct CoarseModes {
    pub near_correct: usize,
    pub drift: usize,
    pub far_off: usize,
}

pub fn coarse_modes(s: &Setup, split: Split) -> Option<CoarseModes> {
    let sim = s.sim.as_ref()?;
    let eps = s.ds.splits.get(&split)?;
    let mut m = CoarseModes::default();
    for e in &eps.episodes {
        let v = s.world.get(&e.id.map_name)?;
        match sim.coarse(&RuntimeEpisode::from_episode(e), v).ok()?.0 {
            CoarseMode::NearCorrect => m.near_correct += 1,
            CoarseMode::Drift => m.drift += 1,
            CoarseMode::FarOff => m.far_off += 1,
        }
    }
    Some(m)
}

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
}

#[derive(Serialize)]
struct EvalOut<'a> {
    meta: EvalMeta<'a>,
    coarse_modes: Option<CoarseModes>,
    claims: raco_runtime::eval::ClaimCounts,
    trigger_rates: TriggerRates,
    path_change_vs_base: PathChange,
    diagnosis_base: Diagnosis,
    diagnosis_variant: Diagnosis,
    /// `variant` is scored under the claim protocol (RACO's predicted_object_id where it names
    /// one), `variant_rule` under the post-hoc rule; each file's meta says which.
    scores: BTreeMap<&'a str, &'a ScoreFile>,
    /// variant (claim) − base.
    paired_vs_base: BTreeMap<String, lguvi_core::stats::PairedDelta>,
    /// variant (rule) − base.
    paired_vs_base_rule: BTreeMap<String, lguvi_core::stats::PairedDelta>,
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

pub fn eval(a: &EvalArgs) -> anyhow::Result<()> {
    crate::paths::check_eval(a)?;
    let mut s = setup(&a.rt)?;
    let split = a.split;
    data::split_episodes(&s.ds, split, &a.rt.data)?;
    let selection = crate::episodes::apply(&mut s.ds, split, &a.select)?;
    // A variant that cannot run is refused, never replaced by another.
    let variant = a.variant;
    if s.models.is_none() && variant.needs_models() {
        return Err(needs_bundle_error(variant, a.rt.no_bundle));
    }
    let t0 = std::time::Instant::now();
    let backbone = s.backbone();
    let (base, runs, records) = match &a.checkpoint {
        Some(cp) => {
            let p = crate::checkpoint::run_resumable(&s, a, split, variant, cp)?;
            (p.base, p.variant, p.backbone)
        }
        None => {
            let base = run_variant(&s, split, Variant::Base, false, backbone)?;
            let rec = Recorder::new(backbone);
            let runs = if a.record_backbone.is_some() {
                run_variant(&s, split, variant, false, &rec)?
            } else if variant == Variant::Base {
                // The variant is the base: its flights are the ones just flown.
                base.clone()
            } else {
                run_variant(&s, split, variant, false, backbone)?
            };
            (base, runs, rec.into_records())
        }
    };
    let elapsed = t0.elapsed().as_secs_f64();
    if let Some(p) = &a.record_backbone {
        let bytes = ReplayBackbone::to_jsonl(&records)?;
        write_atomic(p, &bytes).with_context(|| format!("cannot write {}", p.display()))?;
        log::debug!("wrote {}", p.display());
    }
    let random_seed = 0;
    let eps = &s.ds.splits[&split].episodes;
    let claim = Association::Claim;
    let f_random = score(
        &s,
        split,
        &random_trajectories(&s, split, random_seed),
        "random",
        a,
        claim,
    )?;
    let f_teacher = score(&s, split, &teacher(eps), "teacher", a, claim)?;
    // The base names no object: its ô follows the rule under either protocol.
    let f_base = score(
        &s,
        split,
        &trajectories(&base, "base"),
        "raco-base",
        a,
        claim,
    )?;
    let vname = format!("raco-{}", variant.as_str());
    let var_trajs = trajectories(&runs, &vname);
    let f_var = score(&s, split, &var_trajs, &vname, a, claim)?;
    let f_var_rule = score(&s, split, &var_trajs, &vname, a, Association::Rule)?;
    crate::commands::warn_profile_counts(&f_var);
    let boot = Bootstrap {
        samples: a.bootstrap.max(1),
        seed: a.bootstrap_seed,
    };
    let deltas = paired(&f_base.episodes, &f_var.episodes, boot);
    let deltas_rule = paired(&f_base.episodes, &f_var_rule.episodes, boot);
    let rates = trigger_rates(&runs);
    let claims = raco_runtime::eval::claim_counts(&runs);
    let pc = path_change(&f_base.episodes, &f_var.episodes);
    let d_base = diagnose(&f_base.episodes);
    let d_var = diagnose(&f_var.episodes);
    let modes = coarse_modes(&s, split);

    let prov =
        crate::provenance::provenance(Some(&s.ds.data_hash), &[("random_seed", random_seed)]);
    if let Some(p) = &a.runs {
        write_runs(p, &prov, &runs)?;
    }
    let mut scores = BTreeMap::new();
    scores.insert("random", &f_random);
    scores.insert("teacher", &f_teacher);
    scores.insert("base", &f_base);
    scores.insert("variant", &f_var);
    scores.insert("variant_rule", &f_var_rule);
    let out = EvalOut {
        meta: EvalMeta {
            tool: "raco-cli",
            version: env!("CARGO_PKG_VERSION"),
            split,
            variant: variant.as_str(),
            backbone: &s.backbone_label,
            sim_seed: a.rt.sim_seed,
            data: &s.ds.source,
            data_hash: &s.ds.data_hash,
            bundle: &s.bundle_note,
            bundle_provenance: s.models.as_ref().map(|m| m.bundle.provenance()),
            bundle_manifest_sha256: s.models.as_ref().map(|m| m.bundle.manifest_sha256()),
            thresholds: s.models.as_ref().map(|m| m.thresholds),
            perturbation: s.perturbation,
            random_seed,
            bootstrap: boot,
            selection: selection.as_ref(),
        },
        coarse_modes: modes.clone(),
        claims,
        trigger_rates: rates,
        path_change_vs_base: pc,
        diagnosis_base: d_base.clone(),
        diagnosis_variant: d_var.clone(),
        scores,
        paired_vs_base: deltas.clone(),
        paired_vs_base_rule: deltas_rule.clone(),
    };
    if let Some(p) = &a.record {
        let t = std::time::Instant::now();
        let r = crate::record::Runs {
            split,
            variant,
            base: &base,
            f_base: &f_base,
            runs: &runs,
            f_var: &f_var,
        };
        crate::record::write_recording(p, &s, a, &prov, &r)?;
        log::debug!(
            "wrote the recording {} in {:.2} s",
            p.display(),
            t.elapsed().as_secs_f64()
        );
    }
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
                ("random", &f_random),
                ("teacher", &f_teacher),
                ("raco-base", &f_base),
                (vname.as_str(), &f_var),
            ];
            out!("{}", crate::episodes::csv(&files)?)?;
            return Ok(());
        }
        crate::episodes::RowsFormat::Table => {}
    }
    let n = eps.len();
    outln!(
        "RACO eval: split {split}, {n} episodes; backbone {}; {}; variant {}{}",
        s.backbone_label,
        s.bundle_note,
        variant.as_str(),
        if s.perturbation.is_none() {
            String::new()
        } else {
            format!("; runtime map perturbed ({})", a.rt.perturb)
        }
    )?;
    let rows = [
        ("Random".to_string(), &f_random),
        ("Human (teacher)".to_string(), &f_teacher),
        ("RACO-Base".to_string(), &f_base),
        (format!("RACO ({})", variant.as_str()), &f_var),
        (format!("RACO ({}) [rule]", variant.as_str()), &f_var_rule),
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
    outln!(
        "RACO names an object in {} of {} episodes (terminal {}, boundary {}, pre-stage {}); elsewhere ô follows the rule",
        claims.named,
        claims.episodes,
        claims.terminal,
        claims.boundary,
        claims.pre
    )?;
    outln!()?;
    out!(
        "{}",
        table::compare_table("raco-base", &vname, f_var.episodes.len(), &deltas)
    )?;
    outln!()?;
    out!(
        "{}",
        table::compare_table(
            "raco-base",
            &format!("{vname} [rule]"),
            f_var_rule.episodes.len(),
            &deltas_rule
        )
    )?;
    outln!()?;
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
        pc.mean_m,
        pc.median_m,
        pc.unchanged,
        pc.episodes
    )?;
    if let Some(m) = &modes {
        let t = n.max(1) as f64;
        outln!(
            "simulated backbone coarse goals: near-correct {}, drift to a look-alike {}, far-off {}",
            pct(m.near_correct as f64 / t),
            pct(m.drift as f64 / t),
            pct(m.far_off as f64 / t)
        )?;
    }
    out!("{}", diagnosis_text("RACO-Base", &d_base))?;
    out!("{}", diagnosis_text(&vname, &d_var))?;
    log::debug!("ran base and {} in {elapsed:.2} s", variant.as_str());
    Ok(())
}

#[derive(Args, Debug)]
pub struct FeaturesArgs {
    #[command(flatten)]
    pub rt: RuntimeArgs,
    #[arg(long, default_value = "train_seen", value_parser = parse_split)]
    pub split: Split,
    /// Output folder for the tables (.npy) and tables.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The variant whose runs give the rows (default base: the frozen backbone alone). Training
    /// later stages on runs where the earlier stages act (e.g. pre-only) matches what they see
    /// online.
    #[arg(long, default_value = "base", value_parser = parse_variant)]
    pub variant: Variant,
}

/// Frozen-backbone runs (variant base by default) with the runtime's feature rows, joined with
/// offline labels.
/// Models in the bundle (it may be partial) run in shadow mode, so later-stage features see
/// the earlier stages' outputs as a full run would.
pub fn features(a: &FeaturesArgs) -> anyhow::Result<()> {
    crate::paths::check_features(a)?;
    let s = setup_with(&a.rt, false)?;
    let split = a.split;
    let eps = data::split_episodes(&s.ds, split, &a.rt.data)?;
    let runs = run_variant(&s, split, a.variant, true, s.backbone())?;
    let truth: BTreeMap<EpisodeId, &lguvi_core::model::Episode> =
        eps.episodes.iter().map(|e| (e.id.clone(), e)).collect();
    let image_dim = s.maps.values().map(|m| m.image_dim).max().unwrap_or(0);
    let sel = raco_runtime::features::selector_features(image_dim);
    let tables = raco_runtime::offline::build_tables(&runs, &truth, sel.len())
        .map_err(anyhow::Error::msg)?;
    let meta = serde_json::json!({
        "provenance": crate::provenance::provenance(Some(&s.ds.data_hash), &[]),
        "tool": "raco-cli",
        "version": env!("CARGO_PKG_VERSION"),
        "split": split,
        "variant": a.variant.as_str(),
        "backbone": s.backbone_label,
        "sim_seed": a.rt.sim_seed,
        "data": s.ds.source,
        "data_hash": s.ds.data_hash,
        "bundle": s.bundle_note,
        "shadow_models": s.models.as_ref().map(LoadedModels::present).unwrap_or_default(),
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
