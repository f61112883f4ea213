//! `raco-cli eval` and `raco-cli features`: the RACO runtime on a split of a dataset.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use lguvi_core::lguvi::PreparedScenes;
use lguvi_core::metrics::{METRICS, Profile};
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

/// The bundle `eval` uses when none is named: the committed one, from the repository root.
pub const DEFAULT_BUNDLE: &str = "models/embedded";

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
    /// Model bundle folder (manifest.json + ONNX files). Default: models/embedded when it
    /// exists in the current directory.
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
    /// table or json (stdout; json is what --json writes).
    #[arg(long, value_enum, default_value_t = crate::Format::Table)]
    pub format: crate::Format,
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
        (Some(d), _) => Some(d.clone()),
        (None, false) => {
            let d = PathBuf::from(DEFAULT_BUNDLE);
            d.join("manifest.json").is_file().then_some(d)
        }
    };
    let (models, bundle_note) = match bundle_dir {
        Some(d) => {
            let m = LoadedModels::open(&d, image_dim, require_all_models)?;
            let note = format!("bundle {}", d.display());
            (Some(m), note)
        }
        None => (None, "no model bundle".to_string()),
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
    })
}

pub fn progress(n: usize, what: &str) -> ProgressBar {
    let pb = crate::logging::bar(n as u64);
    if let Ok(s) = ProgressStyle::with_template("{msg:>24} [{bar:30}] {pos}/{len} {elapsed}") {
        pb.set_style(s.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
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
        bail!(
            "variant {} needs a model bundle (--bundle DIR; train one with `python -m raco_training fit`); without one only base, nearest-type and nearest-type+geometry-terminal run",
            variant.as_str()
        );
    }
    let n = s.ds.splits.get(&split).map_or(0, |e| e.episodes.len());
    let pb = progress(n, variant.as_str());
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
) -> anyhow::Result<ScoreFile> {
    let opts = ScoreOptions {
        profile: Profile::Hett2d,
        build: crate::commands::build_config(&a.rt.build),
        bootstrap: Bootstrap {
            samples: a.bootstrap.max(1),
            seed: a.bootstrap_seed,
        },
        allow_missing: false,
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
                Some((
                    e.id.clone(),
                    MethodTrajectory {
                        points: random_flight(&RuntimeEpisode::from_episode(e), v, seed),
                        predicted_object_id: None,
                        stage_boundaries: Vec::new(),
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

pub fn main_table(title: &str, rows: &[(String, &ScoreFile)], cols: &[&str]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "{title}");
    let _ = write!(out, "{:<34}", "method");
    for c in cols {
        let h = if *c == "NE" {
            "NE (m)".to_string()
        } else {
            format!("{c} (%)")
        };
        let _ = write!(out, " {h:>11}");
    }
    out.push('\n');
    for (name, f) in rows {
        let _ = write!(out, "{name:<34}");
        for c in cols {
            let v = f.aggregate.get(*c).map_or(f64::NAN, |s| s.mean);
            let k = if *c == "NE" { 1.0 } else { 100.0 };
            let _ = write!(out, " {:>11.2}", v * k);
        }
        out.push('\n');
    }
    out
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
}

#[derive(Serialize)]
struct EvalOut<'a> {
    meta: EvalMeta<'a>,
    coarse_modes: Option<CoarseModes>,
    trigger_rates: TriggerRates,
    path_change_vs_base: PathChange,
    diagnosis_base: Diagnosis,
    diagnosis_variant: Diagnosis,
    scores: BTreeMap<&'a str, &'a ScoreFile>,
    paired_vs_base: BTreeMap<String, lguvi_core::stats::PairedDelta>,
}

#[derive(Serialize)]
struct RunLine<'a> {
    episode_id: String,
    trajectory: &'a [[f64; 3]],
    stage_boundaries: &'a [usize],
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
                stage_boundaries: &r.stage_boundaries,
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
    let s = setup(&a.rt)?;
    let split = a.split;
    data::split_episodes(&s.ds, split, &a.rt.data)?;
    let mut variant = a.variant;
    if s.models.is_none() && variant.needs_models() {
        if variant == Variant::Full && a.rt.bundle.is_none() {
            log::warn!(
                "no model bundle ({DEFAULT_BUNDLE} not found, no --bundle): running the model-free variants only (base, nearest-type+geometry-terminal)"
            );
            variant = Variant::NearestTypeGeometryTerminal;
        } else {
            bail!(
                "variant {} needs a model bundle (--bundle DIR); without one only base, nearest-type and nearest-type+geometry-terminal run",
                variant.as_str()
            );
        }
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
    let f_random = score(
        &s,
        split,
        &random_trajectories(&s, split, random_seed),
        "random",
        a,
    )?;
    let f_teacher = score(&s, split, &teacher(eps), "teacher", a)?;
    let f_base = score(&s, split, &trajectories(&base, "base"), "raco-base", a)?;
    let vname = format!("raco-{}", variant.as_str());
    let f_var = score(&s, split, &trajectories(&runs, &vname), &vname, a)?;
    let boot = Bootstrap {
        samples: a.bootstrap.max(1),
        seed: a.bootstrap_seed,
    };
    let deltas = paired(&f_base.episodes, &f_var.episodes, boot);
    let rates = trigger_rates(&runs);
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
        },
        coarse_modes: modes.clone(),
        trigger_rates: rates,
        path_change_vs_base: pc,
        diagnosis_base: d_base.clone(),
        diagnosis_variant: d_var.clone(),
        scores,
        paired_vs_base: deltas.clone(),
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
    if a.format == crate::Format::Json {
        return crate::commands::print_json(&stamped);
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
    let rows = vec![
        ("Random".to_string(), &f_random),
        ("Human (teacher)".to_string(), &f_teacher),
        ("RACO-Base".to_string(), &f_base),
        (format!("RACO ({})", variant.as_str()), &f_var),
    ];
    outln!()?;
    out!(
        "{}",
        main_table(
            "Main results (paper Table 2, hett_2d)",
            &rows,
            &METRICS[..4]
        )
    )?;
    outln!()?;
    out!(
        "{}",
        main_table(
            "Inspection diagnostics (paper Table 3)",
            &rows[2..],
            &METRICS[4..]
        )
    )?;
    outln!()?;
    out!(
        "{}",
        table::compare_table("raco-base", &vname, f_var.episodes.len(), &deltas)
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
