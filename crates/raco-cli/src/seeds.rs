//! `raco-cli seeds`: the multi-seed headline. RACO-Base and a RACO variant (default `full`) on
//! val_seen, val_unseen and test_unseen over a grid of world seeds (the embedded dataset's
//! `--embedded-seed`) × simulator seeds (`--sim-seed`) × bundles (one or more per world seed,
//! trained on that world's Train Seen with different training seeds), each cell with its
//! episode-paired and map-cluster bootstrap intervals, and per split the mean ± sample standard
//! deviation over the cells. It evaluates; it does not train (`make train-all` makes the
//! bundles; `models/seeds/README.md`).
//!
//! Which world seed and training seed a bundle belongs to is read from its manifest
//! (`provenance.data` = `embedded(seed=W, scale=S)`, `provenance.seed`); a world seed of the
//! grid without a bundle trained on it is refused, and so is a bundle trained on a dataset
//! that is not the embedded one. The base flights depend on the world and simulator seed only,
//! so each is flown once and paired with every bundle of its world. The bundles of a world and
//! simulator seed fly in the base flights' session, one after the other
//! (`Setup::set_bundle`): the dataset is made and read once for them, and the backbone
//! instance, with what it kept from the base flights (the simulator's Stage-2 plans, the learned
//! backbone's outputs), serves every bundle, each trained for it; the check before anything
//! flies opens one session per world and backbone for its bundles in the same way. What is
//! flown is the same either way.
//!
//! `--also V,...` adds more variants over the same grid (the ablations, `full+confirm`, the
//! map-aware heuristics): each is paired with the same base flights, and a variant without
//! models (a heuristic, the same for every bundle) is flown once per world and simulator seed.
//! For each such heuristic the `--variant`'s margin over it is paired per cell too. Every
//! variant's OSA, ISR and FVR are reported under both protocols: ô by RACO's claim and by the
//! post-hoc rule (`[rule]`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;

use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::Split;
use lguvi_core::score::{ScoreFile, ScoreOptions, SplitScorer};
use lguvi_core::source::write_atomic;
use lguvi_core::stats::{Bootstrap, paired};
use raco_runtime::eval::trajectories;
use raco_runtime::runner::Variant;

use crate::args::{BuildArgs, DataArgs, RuntimeArgs, parse_variant};
use crate::setup::{run_variant, setup};
use crate::table::{self, Table};

/// The splits of the headline.
const SPLITS: [Split; 3] = [Split::ValSeen, Split::ValUnseen, Split::TestUnseen];
/// The metrics reported per cell and aggregated (the paired deltas carry every metric).
const REPORTED: [&str; 6] = ["SR", "Zone-SR", "OSA", "ISR", "FVR", "NE"];
/// The metrics that depend on which object ô is, reported again with ô by the post-hoc rule
/// under the key `M[rule]` (the base names no object: its ô is the rule's under both).
const RULE_REPORTED: [&str; 3] = ["OSA", "ISR", "FVR"];

/// The key of a metric scored with ô by the post-hoc rule.
fn rule_key(m: &str) -> String {
    format!("{m}[rule]")
}

/// Every metric key of a variant's cell: [`REPORTED`] by the claim, then [`RULE_REPORTED`] by
/// the rule.
fn variant_keys() -> Vec<String> {
    REPORTED
        .iter()
        .map(|m| m.to_string())
        .chain(RULE_REPORTED.iter().map(|m| rule_key(m)))
        .collect()
}

/// The metric keys of a margin's cell (both sides by the claim).
fn margin_keys() -> Vec<String> {
    REPORTED.iter().map(|m| m.to_string()).collect()
}

/// A comma-separated list of seeds (`0,1,2`), one value on the command line and in a config
/// file; a repeated seed is refused (it would count a cell twice).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedList(pub Vec<u64>);

fn parse_seed_list(s: &str) -> Result<SeedList, String> {
    let mut out = Vec::new();
    for part in s.split(',') {
        let n: u64 = part.trim().parse().map_err(|_| {
            format!(
                "`{}` is not a whole number (a list like 0,1,2)",
                part.trim()
            )
        })?;
        if out.contains(&n) {
            return Err(format!("seed {n} is listed twice"));
        }
        out.push(n);
    }
    Ok(SeedList(out))
}

/// A comma-separated list of bundle folders.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DirList(pub Vec<PathBuf>);

fn parse_dir_list(s: &str) -> Result<DirList, String> {
    let dirs: Vec<PathBuf> = s
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .map(PathBuf::from)
        .collect();
    if dirs.is_empty() {
        return Err("no bundle folder named".to_string());
    }
    Ok(DirList(dirs))
}

/// A comma-separated list of variants (`pre-only,boundary-only`); a repeated one is refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VariantList(pub Vec<Variant>);

fn parse_variant_list(s: &str) -> Result<VariantList, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim) {
        let v = parse_variant(part)?;
        if v == Variant::Base {
            return Err("base is what every variant is compared with; list the others".to_string());
        }
        if out.contains(&v) {
            return Err(format!("variant {part} is listed twice"));
        }
        out.push(v);
    }
    Ok(VariantList(out))
}

/// Which backbone the grid flies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GridBackbone {
    /// The simulated backbone; bundles from `--bundles` (or the committed ones).
    Simulated,
    /// One learned backbone per world (`--learned`, or the one of `learned:DIR`), each with
    /// the bundles trained for it (`DIR/raco` and every `DIR/raco-*`); `--sim-seeds` seed its
    /// observation noise.
    Learned(Option<PathBuf>),
}

impl SeedsArgs {
    /// `--backbone`: a plain string, as eval's (a configuration file's top-level `backbone`
    /// serves both), read here: `simulated`, `learned`, or `learned:DIR` (= `--learned DIR`).
    pub fn grid_backbone(&self) -> anyhow::Result<GridBackbone> {
        match self.backbone.as_str() {
            "simulated" => Ok(GridBackbone::Simulated),
            "learned" => Ok(GridBackbone::Learned(None)),
            b => match b.strip_prefix("learned:") {
                Some(dir) if !dir.is_empty() => {
                    if self.learned.is_some() {
                        bail!(
                            "--backbone {b} and --learned both name learned backbones: use --backbone learned with --learned DIR,..."
                        );
                    }
                    Ok(GridBackbone::Learned(Some(PathBuf::from(dir))))
                }
                _ => bail!(
                    "--backbone `{b}`: seeds flies `simulated`, `learned` (the backbones of --learned) or `learned:DIR`"
                ),
            },
        }
    }
}

#[derive(Args, Debug)]
pub struct SeedsArgs {
    /// World seeds: the embedded dataset's --embedded-seed values (comma-separated).
    #[arg(long, default_value = "0,1,2", value_parser = parse_seed_list, value_name = "N,...")]
    pub world_seeds: SeedList,
    /// Simulator seeds: the simulated backbone's --sim-seed values (comma-separated); with
    /// --backbone learned, the learned backbone's observation-noise seeds.
    #[arg(long, default_value = "0,1,2", value_parser = parse_seed_list, value_name = "N,...")]
    pub sim_seeds: SeedList,
    /// Bundle folders (comma-separated); each manifest names the world seed and training seed it
    /// was trained for. Default: models/embedded and every folder under models/seeds of the
    /// repository this binary was built from.
    #[arg(long, value_parser = parse_dir_list, value_name = "DIR,...")]
    pub bundles: Option<DirList>,
    /// Scale of the embedded dataset (1: the paper's episode counts).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub embedded_scale: f64,
    /// The RACO variant compared with RACO-Base (one that uses the bundle's models).
    #[arg(long, default_value = "full", value_parser = parse_variant)]
    pub variant: Variant,
    /// More variants compared with RACO-Base over the same grid (comma-separated), in a table
    /// of their own; one without models (a map-aware heuristic) is flown once per world and
    /// simulator seed, and the --variant's margin over it is paired per cell.
    #[arg(long, value_parser = parse_variant_list, value_name = "V,...")]
    pub also: Option<VariantList>,
    /// The simulated backbone's parameter file (default: the compiled-in one).
    #[arg(long, value_name = "FILE")]
    pub sim_params: Option<PathBuf>,
    /// Fly the bundles with a simulator other than the one they were trained for (with
    /// --sim-params); every result then records the mismatch.
    #[arg(long)]
    pub allow_backbone_mismatch: bool,
    /// `simulated` (default), `learned` (each world's learned backbone of --learned, with the
    /// RACO bundles trained for it: DIR/raco and every DIR/raco-* folder, e.g. raco-t18 for
    /// another training seed; --sim-seeds then seed its observation noise) or `learned:DIR`
    /// (that one backbone).
    #[arg(long, default_value = "simulated", value_name = "KIND")]
    pub backbone: String,
    /// With --backbone learned: the learned backbone folders (comma-separated), one per world
    /// seed, each with backbone.json (naming the world it was trained on), raco/ and any
    /// raco-*/ bundles. Default:
    /// models/learned-hett and every folder of models/learned-seeds of the repository this
    /// binary was built from.
    #[arg(long, value_parser = parse_dir_list, value_name = "DIR,...")]
    pub learned: Option<DirList>,
    #[command(flatten)]
    pub build: BuildArgs,
    #[arg(long, default_value_t = 1000, value_parser = crate::commands::parse_bootstrap)]
    pub bootstrap: usize,
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Output folder: seeds.md and seeds.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

impl SeedsArgs {
    /// The default grid (world and simulator seeds 0-2, the default bundles, `full`).
    pub fn grid_of(
        embedded_scale: f64,
        build: BuildArgs,
        sim_params: Option<PathBuf>,
        bootstrap: usize,
        bootstrap_seed: u64,
        out: PathBuf,
    ) -> SeedsArgs {
        SeedsArgs {
            world_seeds: SeedList(vec![0, 1, 2]),
            sim_seeds: SeedList(vec![0, 1, 2]),
            bundles: None,
            embedded_scale,
            variant: Variant::Full,
            also: None,
            sim_params,
            allow_backbone_mismatch: false,
            backbone: "simulated".to_string(),
            learned: None,
            build,
            bootstrap,
            bootstrap_seed,
            out,
        }
    }
}

/// A bundle of the grid and what its manifest says it was trained on.
#[derive(Debug, Clone, Serialize)]
struct GridBundle {
    /// How results name it: relative to the repository for the default bundles, else as given.
    label: String,
    #[serde(skip)]
    dir: PathBuf,
    world_seed: u64,
    training_seed: u64,
    trained_scale: String,
    /// The simulator seed its Train Seen was flown with.
    trained_sim_seed: Option<u64>,
    manifest_sha256: String,
    /// With --backbone learned: the learned backbone it was trained for (its folder, as
    /// labelled, and the sha256 of its backbone.json).
    #[serde(skip_serializing_if = "Option::is_none")]
    backbone: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    backbone_json_sha256: Option<String>,
    #[serde(skip)]
    backbone_dir: Option<PathBuf>,
}

impl GridBundle {
    /// The `--backbone` value its flights use.
    fn backbone_arg(&self) -> String {
        match &self.backbone_dir {
            Some(d) => format!("learned:{}", d.display()),
            None => "simulated".to_string(),
        }
    }
}

/// One metric of one cell: base, variant, the paired delta and its two intervals (fractions
/// for the indicator metrics, metres for NE).
#[derive(Debug, Clone, Serialize)]
struct CellMetric {
    base: f64,
    variant: f64,
    delta: f64,
    ci95: [f64; 2],
    ci95_maps: [f64; 2],
}

#[derive(Debug, Clone, Serialize)]
struct Cell {
    world_seed: u64,
    sim_seed: u64,
    /// None (null) for a variant without models: it is flown once per world and simulator seed.
    training_seed: Option<u64>,
    bundle: Option<String>,
    split: Split,
    episodes: usize,
    metrics: BTreeMap<String, CellMetric>,
}

/// Mean, sample standard deviation, min and max over the cells.
#[derive(Debug, Clone, Serialize)]
struct Spread {
    mean: f64,
    sd: f64,
    min: f64,
    max: f64,
}

fn spread(xs: &[f64]) -> Spread {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n.max(1.0);
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    Spread {
        mean,
        sd: var.sqrt(),
        min: xs.iter().cloned().fold(f64::INFINITY, f64::min),
        max: xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    }
}

#[derive(Debug, Clone, Serialize)]
struct MetricSummary {
    /// Over the (world, simulator seed) pairs (each pair's base flights once).
    base: Spread,
    /// Over the cells.
    variant: Spread,
    delta: Spread,
    /// Cells whose episode interval lies above zero / below zero.
    cells_episode_ci_above_0: usize,
    cells_episode_ci_below_0: usize,
    /// Cells whose map-cluster interval lies above zero / below zero.
    cells_map_ci_above_0: usize,
    cells_map_ci_below_0: usize,
}

#[derive(Debug, Clone, Serialize)]
struct SplitSummary {
    split: Split,
    cells: usize,
    metrics: BTreeMap<String, MetricSummary>,
}

/// The dataset of one world seed, by its hash.
#[derive(Debug, Clone, Serialize)]
struct World {
    world_seed: u64,
    data: String,
    data_hash: String,
    /// The backbone this world's cells were flown with: the simulator (the sha256 of its
    /// parameter file) or the world's learned backbone (of its backbone.json).
    backbone_identity: raco_runtime::backbone::BackboneIdentity,
}

/// The grid's result: what seeds.json holds (under its provenance).
#[derive(Serialize)]
pub struct SeedsOut {
    embedded_scale: f64,
    variant: String,
    /// `learned` with --backbone learned (absent for the simulated backbone).
    #[serde(skip_serializing_if = "Option::is_none")]
    backbone: Option<&'static str>,
    world_seeds: Vec<u64>,
    sim_seeds: Vec<u64>,
    worlds: Vec<World>,
    bundles: Vec<GridBundle>,
    profile: &'static str,
    association: &'static str,
    bootstrap: Bootstrap,
    summary: Vec<SplitSummary>,
    cells: Vec<Cell>,
    /// The variants of `--also` (absent without it).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    also: Vec<AlsoOut>,
    /// The `--variant` minus each model-free variant of `--also`, paired per cell.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    margins: Vec<MarginOut>,
}

/// One variant of `--also`: its cells against RACO-Base and their summary per split.
#[derive(Serialize)]
struct AlsoOut {
    variant: String,
    /// Flown once per world and simulator seed (no models, so the same for every bundle).
    model_free: bool,
    summary: Vec<SplitSummary>,
    cells: Vec<Cell>,
}

/// The `--variant` against one model-free variant: in each cell `base` is the heuristic and
/// `variant` the `--variant` (both with ô by the claim).
#[derive(Serialize)]
struct MarginOut {
    against: String,
    summary: Vec<SplitSummary>,
    cells: Vec<Cell>,
}

/// The default bundles, labelled relative to the repository: models/embedded and every folder
/// of models/seeds (sorted).
fn default_bundles() -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut out = vec![(root.join("models/embedded"), "models/embedded".to_string())];
    if let Ok(rd) = std::fs::read_dir(root.join("models/seeds")) {
        let mut dirs: Vec<(PathBuf, String)> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("manifest.json").is_file())
            .map(|e| {
                let label = format!("models/seeds/{}", e.file_name().to_string_lossy());
                (e.path(), label)
            })
            .collect();
        dirs.sort();
        out.extend(dirs);
    }
    out
}

/// Reads a bundle's world seed, scale and training seed from its manifest.
fn grid_bundle(dir: &Path, label: &str) -> anyhow::Result<GridBundle> {
    let path = dir.join("manifest.json");
    let bytes = std::fs::read(&path)
        .with_context(|| format!("bundle {label}: cannot read {}", path.display()))?;
    let m: serde_json::Value = serde_json::from_slice(&bytes)
        .with_context(|| format!("{label}/manifest.json: not JSON"))?;
    let prov = &m["provenance"];
    let data = prov["data"].as_str().with_context(|| {
        format!("{label}/manifest.json, field `provenance.data`: missing or not a string")
    })?;
    let (seed, scale) = parse_embedded(data).with_context(|| {
        format!(
            "{label}/manifest.json, field `provenance.data`: `{data}` is not the embedded dataset (embedded(seed=N, scale=S)); seeds evaluates bundles trained on an embedded world"
        )
    })?;
    let training_seed = prov["seed"].as_u64().with_context(|| {
        format!("{label}/manifest.json, field `provenance.seed`: missing or not a whole number")
    })?;
    Ok(GridBundle {
        label: label.to_string(),
        dir: dir.to_path_buf(),
        world_seed: seed,
        training_seed,
        trained_scale: scale,
        trained_sim_seed: prov["sim_seed"].as_u64(),
        manifest_sha256: lguvi_core::hash::sha256_hex(&bytes),
        backbone: None,
        backbone_json_sha256: None,
        backbone_dir: None,
    })
}

/// The default learned backbones, labelled relative to the repository: models/learned-hett
/// and every folder of models/learned-seeds (sorted).
fn default_learned() -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut out = vec![(
        root.join("models/learned-hett"),
        "models/learned-hett".to_string(),
    )];
    if let Ok(rd) = std::fs::read_dir(root.join("models/learned-seeds")) {
        let mut dirs: Vec<(PathBuf, String)> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("backbone.json").is_file())
            .map(|e| {
                let label = format!("models/learned-seeds/{}", e.file_name().to_string_lossy());
                (e.path(), label)
            })
            .collect();
        dirs.sort();
        out.extend(dirs);
    }
    out
}

/// The world seed a learned backbone was trained on (`backbone.json`'s `training.data`), with
/// the file's bytes.
fn learned_world(dir: &Path, label: &str) -> anyhow::Result<(u64, String, Vec<u8>)> {
    let path = dir.join("backbone.json");
    let bytes = std::fs::read(&path)
        .with_context(|| format!("learned backbone {label}: cannot read {}", path.display()))?;
    let j: serde_json::Value = serde_json::from_slice(&bytes)
        .with_context(|| format!("{label}/backbone.json: not JSON"))?;
    let data = j["training"]["data"].as_str().with_context(|| {
        format!("{label}/backbone.json, field `training.data`: missing or not a string")
    })?;
    let (world, _) = parse_embedded(data).with_context(|| {
        format!(
            "{label}/backbone.json, field `training.data`: `{data}` is not the embedded dataset (embedded(seed=N, scale=S)); seeds flies backbones trained on an embedded world"
        )
    })?;
    Ok((world, data.to_string(), bytes))
}

/// The bundles of a learned backbone: `DIR/raco` (required), then every `DIR/raco-*` folder
/// with a manifest (sorted; e.g. `raco-t18`, another training seed; not a `fit`'s unfinished
/// `raco-*.partial`). Each must name the
/// backbone's world, and no two the same training seed.
fn learned_bundles_of(
    dir: &Path,
    label: &str,
    world: u64,
    data: &str,
    bytes: &[u8],
) -> anyhow::Result<Vec<GridBundle>> {
    if !dir.join("raco/manifest.json").is_file() {
        bail!(
            "learned backbone {label}: no bundle trained for it ({label}/raco/manifest.json is missing; fit one with `python -m raco_training fit --backbone learned:{label} --embedded-seed {world} --out {label}/raco`)"
        );
    }
    let mut names = vec!["raco".to_string()];
    let rd = std::fs::read_dir(dir)
        .with_context(|| format!("learned backbone {label}: cannot list {}", dir.display()))?;
    let mut more: Vec<String> = Vec::new();
    for e in rd {
        let e =
            e.with_context(|| format!("learned backbone {label}: cannot list {}", dir.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        // `NAME.partial` is a `fit` still writing (it renames the folder when done).
        if name.starts_with("raco-")
            && !name.ends_with(".partial")
            && e.path().join("manifest.json").is_file()
        {
            more.push(name);
        }
    }
    more.sort();
    names.extend(more);
    let hash = lguvi_core::hash::sha256_hex(bytes);
    let mut out: Vec<GridBundle> = Vec::new();
    for name in names {
        let mut b = grid_bundle(&dir.join(&name), &format!("{label}/{name}"))?;
        if b.world_seed != world {
            bail!(
                "{label}/{name}/manifest.json, field `provenance.data`: the bundle is trained on world seed {}, its backbone ({label}/backbone.json, `training.data` = `{data}`) on world seed {world}",
                b.world_seed
            );
        }
        if let Some(o) = out.iter().find(|o| o.training_seed == b.training_seed) {
            bail!(
                "bundles {} and {} of learned backbone {label} are both trained with training seed {}: a cell would count twice; remove one",
                o.label,
                b.label,
                b.training_seed
            );
        }
        b.backbone = Some(label.to_string());
        b.backbone_json_sha256 = Some(hash.clone());
        b.backbone_dir = Some(dir.to_path_buf());
        out.push(b);
    }
    Ok(out)
}

/// `embedded(seed=N, scale=S)` → (N, S).
fn parse_embedded(s: &str) -> Option<(u64, String)> {
    let inner = s.strip_prefix("embedded(")?.strip_suffix(')')?;
    let mut seed = None;
    let mut scale = None;
    for part in inner.split(',') {
        let (k, v) = part.trim().split_once('=')?;
        match k.trim() {
            "seed" => seed = v.trim().parse().ok(),
            "scale" => scale = Some(v.trim().to_string()),
            _ => return None,
        }
    }
    Some((seed?, scale?))
}

fn runtime_args(
    a: &SeedsArgs,
    world: u64,
    sim: u64,
    bundle: Option<&Path>,
    backbone: String,
) -> RuntimeArgs {
    RuntimeArgs {
        data: DataArgs {
            data: None,
            embedded_seed: world,
            embedded_scale: a.embedded_scale,
            skip_bad_records: false,
            no_marker_filter: false,
            legacy_instruction: false,
        },
        build: a.build.clone(),
        bundle: bundle.map(Path::to_path_buf),
        no_bundle: bundle.is_none(),
        backbone,
        sim_seed: sim,
        sim_params: a.sim_params.clone(),
        perturb: "none".to_string(),
        perturb_seed: 0,
        allow_backbone_mismatch: a.allow_backbone_mismatch,
    }
}

/// The grid's bundles: every named (or default) bundle trained on a world of the grid, each
/// (world, training seed) once; every world with at least one.
fn grid_bundles(a: &SeedsArgs) -> anyhow::Result<Vec<GridBundle>> {
    if let GridBackbone::Learned(one) = a.grid_backbone()? {
        return learned_bundles(a, one);
    }
    if a.learned.is_some() {
        bail!("--learned names learned backbones: add --backbone learned to fly them");
    }
    let named: Vec<(PathBuf, String)> = match &a.bundles {
        Some(DirList(dirs)) => dirs
            .iter()
            .map(|d| (d.clone(), d.display().to_string()))
            .collect(),
        None => default_bundles(),
    };
    let worlds = &a.world_seeds.0;
    let mut bundles: Vec<GridBundle> = Vec::new();
    for (dir, label) in &named {
        let b = grid_bundle(dir, label)?;
        if !worlds.contains(&b.world_seed) {
            log::info!(
                "{label}: trained for world seed {}, not in --world-seeds; not used",
                b.world_seed
            );
            continue;
        }
        if let Some(o) = bundles
            .iter()
            .find(|o| (o.world_seed, o.training_seed) == (b.world_seed, b.training_seed))
        {
            bail!(
                "bundles {} and {label} are both trained on world seed {} with training seed {}: a cell would count twice; name one",
                o.label,
                b.world_seed,
                b.training_seed
            );
        }
        bundles.push(b);
    }
    every_world_has_one(worlds, &bundles, &named, |w, among| {
        format!(
            "world seed {w}: no bundle trained on embedded(seed={w}, …) among {among} (train one with `make train-all`, or pass --bundles DIR,...)"
        )
    })?;
    Ok(bundles)
}

/// Refuses a world of the grid that none of `bundles` belongs to; `missing(world, the named
/// folders)` says so.
fn every_world_has_one(
    worlds: &[u64],
    bundles: &[GridBundle],
    named: &[(PathBuf, String)],
    missing: impl Fn(u64, &str) -> String,
) -> anyhow::Result<()> {
    let among = named
        .iter()
        .map(|(_, l)| l.as_str())
        .collect::<Vec<_>>()
        .join(", ");
    match worlds
        .iter()
        .find(|w| !bundles.iter().any(|b| b.world_seed == **w))
    {
        Some(&w) => bail!("{}", missing(w, &among)),
        None => Ok(()),
    }
}

/// With --backbone learned: every named (or default) learned backbone of a world of the grid,
/// with its bundles; exactly one backbone per world (the base flights are that backbone's).
fn learned_bundles(a: &SeedsArgs, one: Option<PathBuf>) -> anyhow::Result<Vec<GridBundle>> {
    if a.allow_backbone_mismatch {
        bail!(
            "--allow-backbone-mismatch: with --backbone learned every backbone flies the bundle trained for it; a mismatch is refused, not recorded"
        );
    }
    if a.bundles.is_some() {
        bail!(
            "--bundles: with --backbone learned each backbone flies the bundles trained for it (DIR/raco and DIR/raco-*); name the backbones with --learned DIR,..."
        );
    }
    if a.sim_params.is_some() {
        bail!("--sim-params sets the simulated backbone; --backbone learned does not use it");
    }
    let named: Vec<(PathBuf, String)> = match (&a.learned, one) {
        (_, Some(d)) => vec![(d.clone(), d.display().to_string())],
        (Some(DirList(dirs)), None) => dirs
            .iter()
            .map(|d| (d.clone(), d.display().to_string()))
            .collect(),
        (None, None) => default_learned(),
    };
    let worlds = &a.world_seeds.0;
    let mut bundles: Vec<GridBundle> = Vec::new();
    for (k, (dir, label)) in named.iter().enumerate() {
        if named[..k].iter().any(|(d, _)| d == dir) {
            bail!("--learned: {label} is listed twice");
        }
        // The world first: a backbone of another world is not opened further (its bundle may
        // not be fitted yet).
        let (world, data, bytes) = learned_world(dir, label)?;
        if !worlds.contains(&world) {
            log::info!("{label}: trained on world seed {world}, not in --world-seeds; not used");
            continue;
        }
        if let Some(o) = bundles.iter().find(|o| o.world_seed == world) {
            bail!(
                "learned backbones {} and {label} are both trained on world seed {world}: the world's base flights would depend on which; name one",
                o.backbone.as_deref().unwrap_or(&o.label),
            );
        }
        bundles.extend(learned_bundles_of(dir, label, world, &data, &bytes)?);
    }
    every_world_has_one(worlds, &bundles, &named, |w, among| {
        format!(
            "world seed {w}: no learned backbone trained on embedded(seed={w}, …) among {among} (train one with `python -m raco_training train-backbone --embedded-seed {w}` and its bundle with `fit`, docs/tasks/learned-backbone.md, or pass --learned DIR,...)"
        )
    })?;
    Ok(bundles)
}

pub fn seeds(a: &SeedsArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let out = grid(a, &a.out, &["seeds.md", "seeds.json"])?;
    let md = markdown(&out);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    write_json(&out, a)?;
    let p = a.out.join("seeds.md");
    write_atomic(&p, md.as_bytes()).with_context(|| format!("cannot write {}", p.display()))?;
    log::info!(
        "{} cells in {:.1} s; wrote {} and seeds.json",
        out.cells.len() / SPLITS.len(),
        t0.elapsed().as_secs_f64(),
        p.display()
    );
    outln!("{md}")?;
    Ok(())
}

/// `OUT/seeds.json` with its provenance.
pub fn write_json(out: &SeedsOut, a: &SeedsArgs) -> anyhow::Result<()> {
    let prov = crate::provenance::provenance(None, &[("bootstrap_seed", a.bootstrap_seed)]);
    crate::commands::write_json(
        &a.out.join("seeds.json"),
        &crate::provenance::stamp(prov, out),
    )
}

/// Flies and scores the grid. `out_names` are the files the caller will write into `out_dir`
/// (checked against every input before anything flies).
pub fn grid(a: &SeedsArgs, out_dir: &Path, out_names: &[&str]) -> anyhow::Result<SeedsOut> {
    if !a.variant.needs_models() {
        bail!(
            "--variant {}: seeds compares RACO's learned corrections, which differ by bundle; a variant without models is the same for every bundle (use eval for it)",
            a.variant.as_str()
        );
    }
    if let Some(VariantList(also)) = &a.also
        && also.contains(&a.variant)
    {
        bail!(
            "--also {}: it is the --variant already; list the other variants",
            a.variant.as_str()
        );
    }
    let bundles = grid_bundles(a)?;
    let mut plan = crate::paths::Plan::new();
    for b in &bundles {
        plan.bundle(Some(&b.dir));
    }
    if let Some(f) = &a.sim_params {
        plan.input("--sim-params", f);
    }
    crate::paths::out_files(&mut plan, out_dir, out_names);
    plan.check()?;

    let boot = Bootstrap {
        samples: a.bootstrap.max(1),
        seed: a.bootstrap_seed,
    };
    let opts = ScoreOptions {
        profile: Profile::Hett2d,
        build: crate::args::build_config(&a.build),
        bootstrap: boot,
        allow_missing: false,
        association: Association::Claim,
    };
    let (worlds, sims) = (&a.world_seeds.0, &a.sim_seeds.0);
    let also: &[Variant] = a.also.as_ref().map_or(&[], |l| l.0.as_slice());
    // The model-free variants of --also, with their position in it.
    let free: Vec<(usize, Variant)> = also
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, v)| !v.needs_models())
        .collect();
    let t0 = std::time::Instant::now();
    // Every bundle is opened (and refused, if it is refused) before anything flies, in a session
    // of its world and backbone that the bundles of that world take in turn.
    let mut open: Option<(u64, String, crate::setup::Setup)> = None;
    for b in &bundles {
        let with = || format!("bundle {}", b.label);
        let (w, backbone) = (b.world_seed, b.backbone_arg());
        let held = match open.take() {
            Some(o) if o.0 == w && o.1 == backbone => open.insert(o),
            held => {
                drop(held);
                let s = setup(&runtime_args(a, w, sims[0], None, backbone.clone()))
                    .with_context(with)?;
                open.insert((w, backbone, s))
            }
        };
        let s = &mut held.2;
        s.set_bundle(&b.dir).with_context(with)?;
        for v in std::iter::once(&a.variant).chain(also) {
            s.session
                .check(*v, false)
                .map_err(|e| anyhow::anyhow!("bundle {}, --variant/--also {}: {e}", b.label, v))?;
        }
    }
    drop(open);
    let keys = variant_keys();
    let mkeys = margin_keys();
    let mut cells = Vec::new();
    // By position in `also` and in `free`.
    let mut also_cells: Vec<Vec<Cell>> = vec![Vec::new(); also.len()];
    let mut margin_cells: Vec<Vec<Cell>> = vec![Vec::new(); free.len()];
    let mut world_records = Vec::new();
    for &w in worlds {
        for (k, &sim) in sims.iter().enumerate() {
            // The base flights of this world and simulator seed, once, and the model-free
            // variants' (the same for every bundle).
            // The world's backbone: the simulator, or its one learned backbone.
            let world_backbone = bundles
                .iter()
                .find(|b| b.world_seed == w)
                .map_or_else(|| "simulated".to_string(), GridBundle::backbone_arg);
            let rt = runtime_args(a, w, sim, None, world_backbone.clone());
            let s0 = setup(&rt)?;
            if k == 0 {
                world_records.push(World {
                    world_seed: w,
                    data: s0.ds.source.clone(),
                    data_hash: s0.ds.data_hash.clone(),
                    backbone_identity: s0.session.backbone_identity.clone(),
                });
            }
            let mut base: BTreeMap<Split, Scored> = BTreeMap::new();
            let mut heuristic: BTreeMap<(usize, Split), Scored> = BTreeMap::new();
            for sp in SPLITS {
                crate::data::split_episodes(&s0.ds, sp, &rt.data)?;
                let b0 = fly_scored(&s0, sp, Variant::Base, &opts)?;
                for (j, (i, v)) in free.iter().enumerate() {
                    let what = format!("world seed {w}, simulator seed {sim}, {v}, {sp}");
                    let f = fly_scored(&s0, sp, *v, &opts)?;
                    let c = cell(w, sim, None, sp, &b0, &f, boot, &keys, &what)?;
                    also_cells[*i].push(c);
                    heuristic.insert((j, sp), f);
                }
                base.insert(sp, b0);
            }
            // Each bundle of the world flies in the base flights' session, with the same backbone
            // instance and what it has kept (the learned backbone's outputs, the simulator's
            // Stage-2 plans): the bundles are trained for the world's backbone.
            let mut s = s0;
            if also.iter().any(|v| v.needs_models()) {
                // Several model variants fly each split with the bundle, and ask many of the
                // same inputs (the pre-stage's, in every variant with the type filter): the memo
                // answers an input asked again.
                s.session.keep_model_outputs();
            }
            for b in bundles.iter().filter(|b| b.world_seed == w) {
                let with = || format!("bundle {}", b.label);
                // A world has one backbone (`grid_bundles`): every bundle of it was trained for
                // the backbone its base flew with.
                anyhow::ensure!(
                    b.backbone_arg() == world_backbone,
                    "bundle {}: flies --backbone {}, and its world's base flights flew {world_backbone}",
                    b.label,
                    b.backbone_arg()
                );
                s.set_bundle(&b.dir).with_context(with)?;
                for sp in SPLITS {
                    let what = |v: Variant| {
                        format!(
                            "world seed {w}, simulator seed {sim}, bundle {}, {v}, {sp}",
                            b.label
                        )
                    };
                    let b0 = base
                        .get(&sp)
                        .with_context(|| format!("{}: no base flights", what(a.variant)))?;
                    let f = fly_scored(&s, sp, a.variant, &opts)?;
                    let c = cell(w, sim, Some(b), sp, b0, &f, boot, &keys, &what(a.variant))?;
                    cells.push(c);
                    for (j, (_, v)) in free.iter().enumerate() {
                        let margin = format!("{}: margin over {v}", what(a.variant));
                        let h = heuristic
                            .get(&(j, sp))
                            .with_context(|| format!("{margin}: no {v} flights"))?;
                        let c = cell(w, sim, Some(b), sp, h, &f, boot, &mkeys, &margin)?;
                        margin_cells[j].push(c);
                    }
                    for (i, v) in also.iter().enumerate().filter(|(_, v)| v.needs_models()) {
                        let g = fly_scored(&s, sp, *v, &opts)?;
                        let c = cell(w, sim, Some(b), sp, b0, &g, boot, &keys, &what(*v))?;
                        also_cells[i].push(c);
                    }
                }
                // The bundle's memo starts empty (`set_bundle`): these are its own counts.
                let memo = s.session.output_memo_stats().map_or(String::new(), |m| {
                    format!(
                        "; model inputs: {} computed, {} from the memo",
                        m.misses, m.hits
                    )
                });
                log::info!(
                    "world {w}, simulator {sim}, training seed {}: done ({:.0} s so far{memo})",
                    b.training_seed,
                    t0.elapsed().as_secs_f64()
                );
            }
        }
    }
    let summaries = |cells: &[Cell], keys: &[String]| -> Vec<SplitSummary> {
        SPLITS
            .iter()
            .map(|sp| summarise(*sp, cells, keys))
            .collect()
    };
    let summary = summaries(&cells, &keys);
    // In the order of --also.
    let also_out: Vec<AlsoOut> = also
        .iter()
        .zip(also_cells)
        .map(|(v, cells)| AlsoOut {
            variant: v.as_str().to_string(),
            model_free: !v.needs_models(),
            summary: summaries(&cells, &keys),
            cells,
        })
        .collect();
    let margins: Vec<MarginOut> = free
        .iter()
        .map(|(_, v)| v)
        .zip(margin_cells)
        .map(|(v, cells)| MarginOut {
            against: v.as_str().to_string(),
            summary: summaries(&cells, &mkeys),
            cells,
        })
        .collect();
    log::info!(
        "seeds: {} cells of {} and {} more variants flown and scored in {:.1} s",
        cells.len() / SPLITS.len(),
        a.variant.as_str(),
        also.len(),
        t0.elapsed().as_secs_f64()
    );
    Ok(SeedsOut {
        embedded_scale: a.embedded_scale,
        variant: a.variant.as_str().to_string(),
        backbone: matches!(a.grid_backbone()?, GridBackbone::Learned(_)).then_some("learned"),
        world_seeds: worlds.clone(),
        sim_seeds: sims.clone(),
        worlds: world_records,
        bundles,
        profile: "hett_2d",
        association: "claim",
        bootstrap: boot,
        summary,
        cells,
        also: also_out,
        margins,
    })
}

/// One side of a paired cell: a split's flights scored with ô by the claim and by the rule.
struct Scored {
    claim: ScoreFile,
    rule: ScoreFile,
}

/// Flies one split with `variant` and scores it with ô by the claim and by the post-hoc rule.
fn fly_scored(
    s: &crate::setup::Setup,
    split: Split,
    variant: Variant,
    opts: &ScoreOptions,
) -> anyhow::Result<Scored> {
    let runs = run_variant(s, split, variant, false, s.backbone()?)?;
    let name = format!("raco-{}", variant.as_str());
    let trajs = trajectories(&runs, &name);
    let o = ScoreOptions {
        association: Association::Rule,
        ..*opts
    };
    // Both protocols score the same episodes: their records are made once, the two side by side.
    let files = SplitScorer::new(&s.ds, &s.scenes, split, opts)?
        .with_records()
        .score_each(&[(&trajs, &name, *opts), (&trajs, &name, o)])?;
    let [claim, rule]: [ScoreFile; 2] = files
        .try_into()
        .map_err(|_| anyhow::anyhow!("two protocols, two score files"))?;
    Ok(Scored { claim, rule })
}

/// One cell: `rhs` paired with `lhs` over the same episodes, each `M[rule]` key with both sides
/// scored by the rule, the others with both by the claim.
#[allow(clippy::too_many_arguments)]
fn cell(
    w: u64,
    sim: u64,
    b: Option<&GridBundle>,
    split: Split,
    lhs: &Scored,
    rhs: &Scored,
    boot: Bootstrap,
    keys: &[String],
    what: &str,
) -> anyhow::Result<Cell> {
    // The pairing is by position: every side must be the same episodes in order.
    let same = |f: &ScoreFile| {
        f.episodes.len() == lhs.claim.episodes.len()
            && f.episodes
                .iter()
                .zip(&lhs.claim.episodes)
                .all(|(x, y)| x.episode_id == y.episode_id)
    };
    if ![&lhs.rule, &rhs.claim, &rhs.rule].into_iter().all(same) {
        bail!("{what}: the two sides were flown on different episodes");
    }
    let d = paired(&lhs.claim.episodes, &rhs.claim.episodes, boot);
    let d_rule = keys
        .iter()
        .any(|k| k.ends_with("[rule]"))
        .then(|| paired(&lhs.rule.episodes, &rhs.rule.episodes, boot));
    let mut metrics = BTreeMap::new();
    for key in keys {
        let (m, deltas) = match key.strip_suffix("[rule]") {
            Some(m) => (
                m,
                d_rule
                    .as_ref()
                    .with_context(|| format!("{what}: {key} without a rule-scored side"))?,
            ),
            None => (key.as_str(), &d),
        };
        let x = deltas
            .get(m)
            .with_context(|| format!("{what}: the paired comparison has no {m}"))?;
        metrics.insert(
            key.clone(),
            CellMetric {
                base: x.a,
                variant: x.b,
                delta: x.delta,
                ci95: x.ci95,
                ci95_maps: x.ci95_maps,
            },
        );
    }
    Ok(Cell {
        world_seed: w,
        sim_seed: sim,
        training_seed: b.map(|b| b.training_seed),
        bundle: b.map(|b| b.label.clone()),
        split,
        episodes: rhs.claim.episodes.len(),
        metrics,
    })
}

fn summarise(split: Split, cells: &[Cell], keys: &[String]) -> SplitSummary {
    let of: Vec<&Cell> = cells.iter().filter(|c| c.split == split).collect();
    let mut metrics = BTreeMap::new();
    for m in keys {
        let get = |f: &dyn Fn(&CellMetric) -> f64| -> Vec<f64> {
            of.iter().map(|c| f(&c.metrics[m])).collect()
        };
        let count =
            |f: &dyn Fn(&CellMetric) -> bool| of.iter().filter(|c| f(&c.metrics[m])).count();
        // The base depends on the world and simulator seed only: once per pair, not per bundle.
        let mut pairs = std::collections::BTreeSet::new();
        let base: Vec<f64> = of
            .iter()
            .filter(|c| pairs.insert((c.world_seed, c.sim_seed)))
            .map(|c| c.metrics[m].base)
            .collect();
        metrics.insert(
            m.clone(),
            MetricSummary {
                base: spread(&base),
                variant: spread(&get(&|x| x.variant)),
                delta: spread(&get(&|x| x.delta)),
                cells_episode_ci_above_0: count(&|x| x.ci95[0] > 0.0),
                cells_episode_ci_below_0: count(&|x| x.ci95[1] < 0.0),
                cells_map_ci_above_0: count(&|x| x.ci95_maps[0] > 0.0),
                cells_map_ci_below_0: count(&|x| x.ci95_maps[1] < 0.0),
            },
        );
    }
    SplitSummary {
        split,
        cells: of.len(),
        metrics,
    }
}

/// The line that says what the grid is.
pub fn header(o: &SeedsOut) -> String {
    if o.backbone == Some("learned") {
        let mut backbones: Vec<&str> = Vec::new();
        for b in o.bundles.iter().filter_map(|b| b.backbone.as_deref()) {
            if !backbones.contains(&b) {
                backbones.push(b);
            }
        }
        return format!(
            "RACO-Base vs raco-{} over {} cells: world seeds {:?} × observation-noise seeds {:?}, each world's learned backbone ({}) with the RACO {} trained for it (training seeds {:?}); `embedded(scale={})`, profile hett_2d, ô by RACO's claim, paired bootstrap of {} resamples.",
            o.variant,
            o.cells.len() / SPLITS.len(),
            o.world_seeds,
            o.sim_seeds,
            backbones.join(", "),
            if o.bundles.len() > backbones.len() {
                "bundles"
            } else {
                "bundle"
            },
            o.bundles
                .iter()
                .map(|b| b.training_seed)
                .collect::<std::collections::BTreeSet<_>>(),
            o.embedded_scale,
            o.bootstrap.samples
        );
    }
    // The simulator's file, where it is not the compiled-in one (whose results keep their text).
    let default_sha = raco_runtime::world::params::SimParamFile::default_sha256();
    let simulator = o
        .worlds
        .first()
        .and_then(|w| w.backbone_identity.sha256.as_deref())
        .filter(|sha| *sha != default_sha)
        .map_or_else(String::new, |sha| {
            format!(
                " Simulator: the parameter file with sha256 {}… (--sim-params), not the compiled-in one.",
                &sha[..sha.len().min(12)]
            )
        });
    format!(
        "RACO-Base vs raco-{} over {} cells: world seeds {:?} × simulator seeds {:?}, with {} bundles (training seeds {:?}); `embedded(scale={})`, profile hett_2d, ô by RACO's claim, paired bootstrap of {} resamples.{simulator}",
        o.variant,
        o.cells.len() / SPLITS.len(),
        o.world_seeds,
        o.sim_seeds,
        o.bundles.len(),
        o.bundles
            .iter()
            .map(|b| b.training_seed)
            .collect::<std::collections::BTreeSet<_>>(),
        o.embedded_scale,
        o.bootstrap.samples
    )
}

/// The summary per split and the table of every cell.
pub fn tables(o: &SeedsOut) -> (Table, Table) {
    let mut summary = Table::new(
        "seeds",
        "Over seeds: mean ± SD over the cells",
        &[
            "Split",
            "cells",
            "Base SR",
            "RACO SR",
            "ΔSR",
            "ΔSR CI > 0 [episodes] {maps}",
            "ΔSR CI < 0",
            "ΔZone-SR",
            "ΔOSA",
            "ΔISR",
            "ΔFVR",
            "ΔFVR CI < 0",
            "ΔNE (m)",
        ],
        &format!(
            "{} In % (NE in m): mean ± sample SD over the cells [min, max] (Base SR over the world × {} pairs); \"CI > 0\" counts the cells whose paired 95% interval over episodes [..] / over maps {{..}} lies above zero. The cells are not independent: the bundles of a world share its base flights and its maps, so the SD describes the spread of the grid, not a sampling error.",
            header(o),
            if o.backbone == Some("learned") {
                "noise seed"
            } else {
                "simulator"
            }
        ),
    );
    for sp in &o.summary {
        let m = |k: &str| &sp.metrics[k];
        summary.push(vec![
            sp.split.to_string(),
            sp.cells.to_string(),
            mean_sd(&m("SR").base, 100.0),
            mean_sd(&m("SR").variant, 100.0),
            signed_spread(&m("SR").delta, 100.0),
            ci_counts(
                m("SR").cells_episode_ci_above_0,
                m("SR").cells_map_ci_above_0,
            ),
            ci_counts(
                m("SR").cells_episode_ci_below_0,
                m("SR").cells_map_ci_below_0,
            ),
            signed_spread(&m("Zone-SR").delta, 100.0),
            signed_spread(&m("OSA").delta, 100.0),
            signed_spread(&m("ISR").delta, 100.0),
            signed_spread(&m("FVR").delta, 100.0),
            ci_counts(
                m("FVR").cells_episode_ci_below_0,
                m("FVR").cells_map_ci_below_0,
            ),
            signed_spread(&m("NE").delta, 1.0),
        ]);
    }
    let mut each = Table::new(
        "seeds_cells",
        "Over seeds: every cell",
        &[
            "World",
            if o.backbone == Some("learned") {
                "Noise seed"
            } else {
                "Simulator"
            },
            "Training seed",
            "Split",
            "Episodes",
            "Base SR",
            "RACO SR",
            "ΔSR [episodes] {maps}",
            "ΔZone-SR",
            "ΔOSA",
            "ΔFVR",
        ],
        "In %; paired bootstrap 95% intervals over episodes [..] and over maps {..}; ô by RACO's claim.",
    );
    let iv = |m: &CellMetric| {
        format!(
            "{:+.2} [{:+.2}, {:+.2}] {{{:+.2}, {:+.2}}}",
            100.0 * m.delta,
            100.0 * m.ci95[0],
            100.0 * m.ci95[1],
            100.0 * m.ci95_maps[0],
            100.0 * m.ci95_maps[1]
        )
    };
    for c in &o.cells {
        let x = |k: &str| &c.metrics[k];
        each.push(vec![
            c.world_seed.to_string(),
            c.sim_seed.to_string(),
            c.training_seed
                .map_or_else(|| "—".to_string(), |t| t.to_string()),
            c.split.to_string(),
            c.episodes.to_string(),
            format!("{:.2}", 100.0 * x("SR").base),
            format!("{:.2}", 100.0 * x("SR").variant),
            iv(x("SR")),
            iv(x("Zone-SR")),
            iv(x("OSA")),
            iv(x("FVR")),
        ]);
    }
    (summary, each)
}

/// `{mean} ± {sd} [{min}, {max}]` of a delta, signed, times `u`.
fn signed_spread(x: &Spread, u: f64) -> String {
    format!(
        "{:+.2} ± {:.2} [{:+.2}, {:+.2}]",
        u * x.mean,
        u * x.sd,
        u * x.min,
        u * x.max
    )
}

/// `{mean} ± {sd}` times `u`.
fn mean_sd(x: &Spread, u: f64) -> String {
    format!("{:.2} ± {:.2}", u * x.mean, u * x.sd)
}

/// A delta's spread (in %) and how many cells have each interval above / below zero.
fn delta_cells(m: &MetricSummary) -> [String; 3] {
    [
        signed_spread(&m.delta, 100.0),
        ci_counts(m.cells_episode_ci_above_0, m.cells_map_ci_above_0),
        ci_counts(m.cells_episode_ci_below_0, m.cells_map_ci_below_0),
    ]
}

/// `[episodes] {maps}`: how many cells have each interval on one side of zero.
fn ci_counts(episodes: usize, maps: usize) -> String {
    format!("[{episodes}] {{{maps}}}")
}

/// With `--also`: every variant against RACO-Base (the `--variant` first), and the
/// `--variant`'s margin over each model-free one. Empty without `--also`.
pub fn also_tables(o: &SeedsOut) -> Vec<Table> {
    if o.also.is_empty() {
        return Vec::new();
    }
    let mut t = Table::new(
        "seeds_variants",
        "Over seeds: every variant against RACO-Base",
        &[
            "Variant",
            "Split",
            "cells",
            "SR",
            "ΔSR",
            "ΔSR CI > 0 [episodes] {maps}",
            "ΔSR CI < 0",
            "ΔZone-SR",
            "ΔOSA",
            "ΔFVR",
            "ΔOSA [rule]",
            "ΔFVR [rule]",
            "ΔFVR [rule] CI < 0",
        ],
        &format!(
            "The grid of the table above ({} cells per split for a variant with models; a variant without models, the same for every bundle, over the {} world × {} pairs). In %: mean ± sample SD over the cells [min, max]; ΔOSA and ΔFVR with ô by RACO's claim where the variant names an object, [rule] by the post-hoc rule for every episode; \"CI > 0\" counts the cells whose paired 95% interval over episodes [..] / over maps {{..}} lies above zero.",
            o.cells.len() / SPLITS.len(),
            o.world_seeds.len() * o.sim_seeds.len(),
            if o.backbone == Some("learned") {
                "noise seed"
            } else {
                "simulator"
            }
        ),
    );
    let rows = std::iter::once((o.variant.as_str(), &o.summary))
        .chain(o.also.iter().map(|x| (x.variant.as_str(), &x.summary)));
    for (v, summary) in rows {
        for sp in summary {
            let m = |k: &str| &sp.metrics[k];
            let fvr_rule = m(&rule_key("FVR"));
            let mut row = vec![
                v.to_string(),
                sp.split.to_string(),
                sp.cells.to_string(),
                mean_sd(&m("SR").variant, 100.0),
            ];
            row.extend(delta_cells(m("SR")));
            row.extend([
                signed_spread(&m("Zone-SR").delta, 100.0),
                signed_spread(&m("OSA").delta, 100.0),
                signed_spread(&m("FVR").delta, 100.0),
                signed_spread(&m(&rule_key("OSA")).delta, 100.0),
                signed_spread(&fvr_rule.delta, 100.0),
                ci_counts(
                    fvr_rule.cells_episode_ci_below_0,
                    fvr_rule.cells_map_ci_below_0,
                ),
            ]);
            t.push(row);
        }
    }
    let mut out = vec![t];
    if !o.margins.is_empty() {
        let mut m = Table::new(
            "seeds_margins",
            &format!(
                "Over seeds: raco-{}'s margin over each map-aware heuristic",
                o.variant
            ),
            &[
                "Heuristic",
                "Split",
                "cells",
                "Heuristic SR",
                "RACO SR",
                "ΔSR",
                "ΔSR CI > 0 [episodes] {maps}",
                "ΔSR CI < 0",
                "ΔZone-SR",
                "ΔOSA",
                "ΔFVR",
            ],
            &format!(
                "raco-{} minus the heuristic in each cell (the heuristic uses the same runtime object map and is the same for every bundle), paired over the same episodes; in %, mean ± sample SD over the cells [min, max]; ô by the claim where a method names an object.",
                o.variant
            ),
        );
        for x in &o.margins {
            for sp in &x.summary {
                let k = |k: &str| &sp.metrics[k];
                let mut row = vec![
                    x.against.clone(),
                    sp.split.to_string(),
                    sp.cells.to_string(),
                    mean_sd(&k("SR").base, 100.0),
                    mean_sd(&k("SR").variant, 100.0),
                ];
                row.extend(delta_cells(k("SR")));
                row.extend([
                    signed_spread(&k("Zone-SR").delta, 100.0),
                    signed_spread(&k("OSA").delta, 100.0),
                    signed_spread(&k("FVR").delta, 100.0),
                ]);
                m.push(row);
            }
        }
        out.push(m);
    }
    out
}

/// seeds.md: the summary, every cell, and with `--also` the variants' and margins' tables
/// (the summary's note says what the grid is).
pub fn markdown(o: &SeedsOut) -> String {
    let (summary, each) = tables(o);
    let mut md = format!("{}{}", table::markdown(&summary), table::markdown(&each));
    for t in also_tables(o) {
        md.push_str(&table::markdown(&t));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_manifest_data_string_gives_the_world() {
        assert_eq!(
            parse_embedded("embedded(seed=2, scale=1)"),
            Some((2, "1".to_string()))
        );
        assert_eq!(parse_embedded("data/citynav"), None);
        assert_eq!(parse_embedded("embedded(seed=x, scale=1)"), None);
    }

    #[test]
    fn spread_is_the_sample_sd() {
        let s = spread(&[1.0, 2.0, 3.0]);
        assert_eq!((s.mean, s.sd, s.min, s.max), (2.0, 1.0, 1.0, 3.0));
        assert_eq!(spread(&[4.0]).sd, 0.0);
    }
}
