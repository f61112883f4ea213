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
//! so each is flown once and paired with every bundle of its world.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;

use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::Split;
use lguvi_core::score::{ScoreFile, ScoreOptions, score_split};
use lguvi_core::source::write_atomic;
use lguvi_core::stats::{Bootstrap, PairedDelta, paired};
use raco_runtime::eval::trajectories;
use raco_runtime::runner::Variant;

use crate::args::{BuildArgs, DataArgs, RuntimeArgs, parse_variant};
use crate::setup::{run_variant, setup};

/// The splits of the headline.
const SPLITS: [Split; 3] = [Split::ValSeen, Split::ValUnseen, Split::TestUnseen];
/// The metrics reported per cell and aggregated (the paired deltas carry every metric).
const REPORTED: [&str; 6] = ["SR", "Zone-SR", "OSA", "ISR", "FVR", "NE"];

#[derive(Args, Debug)]
pub struct SeedsArgs {
    /// World seeds: the embedded dataset's --embedded-seed values (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = [0u64, 1, 2], value_name = "N,...")]
    pub world_seeds: Vec<u64>,
    /// Simulator seeds: the simulated backbone's --sim-seed values (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = [0u64, 1, 2], value_name = "N,...")]
    pub sim_seeds: Vec<u64>,
    /// A bundle folder (repeatable); its manifest names the world seed and training seed it was
    /// trained for. Default: models/embedded and every folder under models/seeds of the
    /// repository this binary was built from.
    #[arg(long = "bundle", value_name = "DIR")]
    pub bundles: Vec<PathBuf>,
    /// Scale of the embedded dataset (1: the paper's episode counts).
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub embedded_scale: f64,
    /// The variant compared with RACO-Base.
    #[arg(long, default_value = "full", value_parser = parse_variant)]
    pub variant: Variant,
    /// The simulated backbone's parameter file (default: the compiled-in one).
    #[arg(long, value_name = "FILE")]
    pub sim_params: Option<PathBuf>,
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

/// A bundle of the grid and what its manifest says it was trained on.
#[derive(Debug, Clone, Serialize)]
struct GridBundle {
    dir: PathBuf,
    world_seed: u64,
    training_seed: u64,
    trained_scale: String,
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
    training_seed: u64,
    bundle: String,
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
    base: Spread,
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

#[derive(Serialize)]
struct SeedsOut<'a> {
    embedded_scale: f64,
    variant: &'a str,
    world_seeds: &'a [u64],
    sim_seeds: &'a [u64],
    bundles: &'a [GridBundle],
    profile: &'static str,
    association: &'static str,
    bootstrap: Bootstrap,
    summary: Vec<SplitSummary>,
    cells: Vec<Cell>,
}

/// The default bundles: models/embedded and every folder of models/seeds (sorted).
fn default_bundles() -> anyhow::Result<Vec<PathBuf>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut out = vec![root.join("models/embedded")];
    let seeds = root.join("models/seeds");
    if let Ok(rd) = std::fs::read_dir(&seeds) {
        let mut dirs: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("manifest.json").is_file())
            .collect();
        dirs.sort();
        out.extend(dirs);
    }
    Ok(out)
}

/// Reads a bundle's world seed, scale and training seed from its manifest.
fn grid_bundle(dir: &Path) -> anyhow::Result<GridBundle> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("--bundle {}: cannot read {}", dir.display(), path.display()))?;
    let m: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let prov = &m["provenance"];
    let data = prov["data"].as_str().with_context(|| {
        format!(
            "{}, field `provenance.data`: missing or not a string",
            path.display()
        )
    })?;
    let (seed, scale) = parse_embedded(data).with_context(|| {
        format!(
            "{}, field `provenance.data`: `{data}` is not the embedded dataset (embedded(seed=N, scale=S)); seeds evaluates bundles trained on an embedded world",
            path.display()
        )
    })?;
    let training_seed = prov["seed"].as_u64().with_context(|| {
        format!(
            "{}, field `provenance.seed`: missing or not a whole number",
            path.display()
        )
    })?;
    Ok(GridBundle {
        dir: dir.to_path_buf(),
        world_seed: seed,
        training_seed,
        trained_scale: scale,
    })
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

fn runtime_args(a: &SeedsArgs, world: u64, sim: u64, bundle: Option<&Path>) -> RuntimeArgs {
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
        backbone: "simulated".to_string(),
        sim_seed: sim,
        sim_params: a.sim_params.clone(),
        perturb: "none".to_string(),
        perturb_seed: 0,
        allow_backbone_mismatch: false,
    }
}

pub fn seeds(a: &SeedsArgs) -> anyhow::Result<()> {
    if a.world_seeds.is_empty() || a.sim_seeds.is_empty() {
        bail!("--world-seeds and --sim-seeds each need at least one seed");
    }
    if a.variant == Variant::Base {
        bail!("--variant base compares the base with itself; name a RACO variant (default full)");
    }
    let dirs = if a.bundles.is_empty() {
        default_bundles()?
    } else {
        a.bundles.clone()
    };
    let mut bundles = Vec::new();
    for d in &dirs {
        let b = grid_bundle(d)?;
        if a.world_seeds.contains(&b.world_seed) {
            bundles.push(b);
        } else {
            log::info!(
                "{}: trained for world seed {}, not in --world-seeds; not used",
                d.display(),
                b.world_seed
            );
        }
    }
    for w in &a.world_seeds {
        if !bundles.iter().any(|b| b.world_seed == *w) {
            bail!(
                "world seed {w}: no bundle trained on embedded(seed={w}, …) among {} (train one with `make train-all`, or pass --bundle DIR)",
                dirs.iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    let mut plan = crate::paths::Plan::new();
    for b in &bundles {
        plan.bundle(Some(&b.dir));
    }
    if let Some(f) = &a.sim_params {
        plan.input("--sim-params", f);
    }
    crate::paths::out_files(&mut plan, &a.out, &["seeds.md", "seeds.json"]);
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
    let t0 = std::time::Instant::now();
    let mut cells = Vec::new();
    for &w in &a.world_seeds {
        for &sim in &a.sim_seeds {
            // The base flights of this world and simulator seed, once.
            let s0 = setup(&runtime_args(a, w, sim, None))?;
            let mut base: BTreeMap<Split, ScoreFile> = BTreeMap::new();
            for sp in SPLITS {
                crate::data::split_episodes(&s0.ds, sp, &runtime_args(a, w, sim, None).data)?;
                let runs = run_variant(&s0, sp, Variant::Base, false, s0.backbone()?)?;
                let f = score_split(
                    &s0.ds,
                    &s0.scenes,
                    sp,
                    &trajectories(&runs, "raco-base"),
                    "raco-base",
                    &opts,
                )?;
                base.insert(sp, f);
            }
            drop(s0);
            for b in bundles.iter().filter(|b| b.world_seed == w) {
                let s = setup(&runtime_args(a, w, sim, Some(&b.dir)))?;
                for sp in SPLITS {
                    let runs = run_variant(&s, sp, a.variant, false, s.backbone()?)?;
                    let name = format!("raco-{}", a.variant.as_str());
                    let f = score_split(
                        &s.ds,
                        &s.scenes,
                        sp,
                        &trajectories(&runs, &name),
                        &name,
                        &opts,
                    )?;
                    let d = paired(&base[&sp].episodes, &f.episodes, boot);
                    cells.push(cell(w, sim, b, sp, f.episodes.len(), &d)?);
                }
                log::info!(
                    "world {w}, simulator {sim}, training seed {}: done ({:.0} s so far)",
                    b.training_seed,
                    t0.elapsed().as_secs_f64()
                );
            }
        }
    }
    let summary: Vec<SplitSummary> = SPLITS.iter().map(|sp| summarise(*sp, &cells)).collect();
    let out = SeedsOut {
        embedded_scale: a.embedded_scale,
        variant: a.variant.as_str(),
        world_seeds: &a.world_seeds,
        sim_seeds: &a.sim_seeds,
        bundles: &bundles,
        profile: "hett_2d",
        association: "claim",
        bootstrap: boot,
        summary,
        cells,
    };
    let seeds_used: Vec<(&str, u64)> = vec![("bootstrap_seed", a.bootstrap_seed)];
    let prov = crate::provenance::provenance(None, &seeds_used);
    let md = markdown(&out)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    crate::commands::write_json(
        &a.out.join("seeds.json"),
        &crate::provenance::stamp(prov, &out),
    )?;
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

fn cell(
    w: u64,
    sim: u64,
    b: &GridBundle,
    split: Split,
    episodes: usize,
    d: &BTreeMap<String, PairedDelta>,
) -> anyhow::Result<Cell> {
    let mut metrics = BTreeMap::new();
    for m in REPORTED {
        let x = d
            .get(m)
            .with_context(|| format!("the paired comparison has no {m}"))?;
        metrics.insert(
            m.to_string(),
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
        training_seed: b.training_seed,
        bundle: b.dir.display().to_string(),
        split,
        episodes,
        metrics,
    })
}

fn summarise(split: Split, cells: &[Cell]) -> SplitSummary {
    let of: Vec<&Cell> = cells.iter().filter(|c| c.split == split).collect();
    let mut metrics = BTreeMap::new();
    for m in REPORTED {
        let get = |f: &dyn Fn(&CellMetric) -> f64| -> Vec<f64> {
            of.iter().map(|c| f(&c.metrics[m])).collect()
        };
        let count =
            |f: &dyn Fn(&CellMetric) -> bool| of.iter().filter(|c| f(&c.metrics[m])).count();
        metrics.insert(
            m.to_string(),
            MetricSummary {
                base: spread(&get(&|x| x.base)),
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

fn markdown(o: &SeedsOut<'_>) -> anyhow::Result<String> {
    let mut s = String::new();
    let n_cells = o.cells.len() / SPLITS.len();
    writeln!(
        s,
        "**Seeds: RACO-Base vs raco-{} over {} cells** (world seeds {:?} × simulator seeds {:?}, with {} bundles: training seeds {:?}; `embedded(scale={})`, profile hett_2d, ô by RACO's claim, paired bootstrap of {} resamples)\n",
        o.variant,
        n_cells,
        o.world_seeds,
        o.sim_seeds,
        o.bundles.len(),
        o.bundles
            .iter()
            .map(|b| b.training_seed)
            .collect::<std::collections::BTreeSet<_>>(),
        o.embedded_scale,
        o.bootstrap.samples
    )?;
    writeln!(
        s,
        "| Split | cells | Base SR | RACO SR | ΔSR | ΔSR CI > 0 [episodes] {{maps}} | ΔSR CI < 0 | ΔZone-SR | ΔOSA | ΔISR | ΔFVR | ΔFVR CI < 0 | ΔNE (m) |"
    )?;
    writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    let ms = |x: &Spread, u: f64| format!("{:.2} ± {:.2}", u * x.mean, u * x.sd);
    let md = |x: &Spread, u: f64| {
        format!(
            "{:+.2} ± {:.2} [{:+.2}, {:+.2}]",
            u * x.mean,
            u * x.sd,
            u * x.min,
            u * x.max
        )
    };
    for sp in &o.summary {
        let m = |k: &str| &sp.metrics[k];
        writeln!(
            s,
            "| {} | {} | {} | {} | {} | [{}] {{{}}} | [{}] {{{}}} | {} | {} | {} | {} | [{}] {{{}}} | {} |",
            sp.split,
            sp.cells,
            ms(&m("SR").base, 100.0),
            ms(&m("SR").variant, 100.0),
            md(&m("SR").delta, 100.0),
            m("SR").cells_episode_ci_above_0,
            m("SR").cells_map_ci_above_0,
            m("SR").cells_episode_ci_below_0,
            m("SR").cells_map_ci_below_0,
            md(&m("Zone-SR").delta, 100.0),
            md(&m("OSA").delta, 100.0),
            md(&m("ISR").delta, 100.0),
            md(&m("FVR").delta, 100.0),
            m("FVR").cells_episode_ci_below_0,
            m("FVR").cells_map_ci_below_0,
            md(&m("NE").delta, 1.0),
        )?;
    }
    writeln!(
        s,
        "\n*In % (NE in m): mean ± sample SD over the cells [min, max]; \"CI > 0\" counts the cells whose paired 95% interval over episodes [..] / over maps {{..}} lies above zero.*\n"
    )?;
    writeln!(
        s,
        "| World | Simulator | Training seed | Split | Episodes | Base SR | RACO SR | ΔSR [episodes] {{maps}} | ΔZone-SR | ΔFVR |"
    )?;
    writeln!(s, "|---|---|---|---|---|---|---|---|---|---|")?;
    for c in &o.cells {
        let x = |k: &str| &c.metrics[k];
        let iv = |m: &CellMetric, u: f64| {
            format!(
                "{:+.2} [{:+.2}, {:+.2}] {{{:+.2}, {:+.2}}}",
                u * m.delta,
                u * m.ci95[0],
                u * m.ci95[1],
                u * m.ci95_maps[0],
                u * m.ci95_maps[1]
            )
        };
        writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {} | {} | {} |",
            c.world_seed,
            c.sim_seed,
            c.training_seed,
            c.split,
            c.episodes,
            100.0 * x("SR").base,
            100.0 * x("SR").variant,
            iv(x("SR"), 100.0),
            iv(x("Zone-SR"), 100.0),
            iv(x("FVR"), 100.0),
        )?;
    }
    Ok(s)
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
