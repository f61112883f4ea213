//! `raco-cli reproduce`: every table and figure of the paper in one run, on the same episodes
//! and seeds, as `OUT/report.{md,json,html}` and `OUT/figures/*.svg`.
//!
//! Each finished (split, variant, map perturbation) run is cached in `OUT/cache/<key>.json`
//! (its scored episodes, trigger rates, and the decisions Fig. 3 draws); the key hashes
//! everything the run depends on, so a rerun reuses it and writes byte-identical reports. The
//! reports hold no measured time: the runs' compute time (from the cache when cached) and the
//! wall time of this invocation go to stderr and `OUT/timing.json`, so two fresh runs write
//! byte-identical reports.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use lguvi_core::lguvi::{Zone, build_record, build_split};
use lguvi_core::metrics::{Association, EpisodeMetrics, METRICS, Profile};
use lguvi_core::model::{ObjectType, Split};
use lguvi_core::score::{ScoreFile, ScoreOptions, score_split};
use lguvi_core::source::write_atomic;
use lguvi_core::stats::{Bootstrap, PairedDelta, paired};
use lguvi_core::summary::split_stats;
use lguvi_core::trajectories::{TrajectorySet, teacher};
use raco_runtime::eval::{
    Diagnosis, HIST_BIN_M, Perturbation, diagnose, path_change, runtime_scenes, trajectories,
    trigger_rates,
};
use raco_runtime::runner::Variant;
use raco_runtime::session::RunRequest;

use crate::args::RuntimeArgs;
use crate::report::{Figure, Panel, Section, Table, html, markdown, panel_svg};
use crate::setup::{Setup, random_trajectories, setup};

const MAIN_SPLITS: [Split; 3] = [Split::ValSeen, Split::ValUnseen, Split::TestUnseen];
const ABLATION_SPLITS: [Split; 2] = [Split::ValSeen, Split::ValUnseen];
const PERTURBATIONS: [(&str, &str); 7] = [
    ("delete=0.1", "Delete 10%"),
    ("delete=0.2", "Delete 20%"),
    ("delete=0.3", "Delete 30%"),
    ("position=5", "Position noise 5 m"),
    ("position=10", "Position noise 10 m"),
    ("category=0.1", "Category noise 10%"),
    ("category=0.2", "Category noise 20%"),
];

#[derive(Args, Debug)]
pub struct ReproduceArgs {
    #[command(flatten)]
    pub rt: RuntimeArgs,
    /// Output folder: report.md, report.json, report.html, figures/, cache/.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1000, value_parser = crate::commands::parse_bootstrap)]
    pub bootstrap: usize,
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Recompute every run (the cache is rewritten).
    #[arg(long)]
    pub no_cache: bool,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Triggers {
    pre: f64,
    boundary: f64,
    terminal: f64,
    boundary_gate_fired: f64,
    terminal_eligible: f64,
}

/// What Fig. 3 needs of one episode's run.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Decision {
    pre: bool,
    boundary: bool,
    terminal: bool,
    g0: [f64; 3],
    stage1_goal: [f64; 2],
    pre_anchor_id: Option<i64>,
    boundary_anchor_id: Option<i64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    trajectory: Vec<[f64; 3]>,
}

/// One cache entry: a finished, scored run.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct CachedRun {
    key: String,
    split: Split,
    variant: String,
    perturbation: String,
    /// Compute time of the run and its scoring when it was made.
    seconds: f64,
    triggers: Triggers,
    decisions: Vec<Decision>,
    /// Under the claim protocol (RACO's predicted_object_id where it names one).
    score: ScoreFile,
    /// Under the post-hoc association rule.
    score_rule: ScoreFile,
}

struct Ctx<'a> {
    a: &'a ReproduceArgs,
    s: Setup,
    cache: PathBuf,
    key_base: String,
    hits: usize,
    computed: usize,
    runs: BTreeMap<(Split, &'static str, &'static str), CachedRun>,
}

fn boot(a: &ReproduceArgs) -> Bootstrap {
    Bootstrap {
        samples: a.bootstrap.max(1),
        seed: a.bootstrap_seed,
    }
}

fn score(
    ctx: &Ctx<'_>,
    split: Split,
    t: &TrajectorySet,
    method: &str,
    association: Association,
) -> anyhow::Result<ScoreFile> {
    let opts = ScoreOptions {
        profile: Profile::Hett2d,
        build: crate::commands::build_config(&ctx.a.rt.build),
        bootstrap: boot(ctx.a),
        allow_missing: false,
        association,
    };
    Ok(score_split(
        &ctx.s.ds,
        &ctx.s.scenes,
        split,
        t,
        method,
        &opts,
    )?)
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl Ctx<'_> {
    /// The run of `variant` on `split` with the runtime map perturbed by `perturb`, from the
    /// cache when it is there.
    fn run(
        &mut self,
        split: Split,
        variant: Variant,
        perturb: &'static str,
    ) -> anyhow::Result<&CachedRun> {
        let id = (split, variant.as_str(), perturb);
        if !self.runs.contains_key(&id) {
            let r = self.load_or_run(split, variant, perturb)?;
            self.runs.insert(id, r);
        }
        self.runs.get(&id).context("run missing from the table")
    }

    fn load_or_run(
        &mut self,
        split: Split,
        variant: Variant,
        perturb: &str,
    ) -> anyhow::Result<CachedRun> {
        let key = sha256_hex(
            format!(
                "{}\nvariant={}\nsplit={split}\nperturb={perturb}",
                self.key_base,
                variant.as_str()
            )
            .as_bytes(),
        )[..24]
            .to_string();
        let path = self.cache.join(format!("{key}.json"));
        let label = format!(
            "{split} {}{}",
            variant.as_str(),
            if perturb == "none" {
                String::new()
            } else {
                format!(" [{perturb}]")
            }
        );
        if !self.a.no_cache && path.is_file() {
            let bytes =
                lguvi_core::source::read_input(&path, lguvi_core::source::InputKind::ResultFile)
                    .with_context(|| format!("cannot read {}", path.display()))?;
            match serde_json::from_slice::<CachedRun>(&bytes) {
                Ok(r) if r.key == key => {
                    log::info!("  {label}: cached");
                    self.hits += 1;
                    return Ok(r);
                }
                _ => log::info!(
                    "  {label}: cache entry unreadable, recomputing ({})",
                    path.display()
                ),
            }
        }
        let t0 = Instant::now();
        let s = &self.s;
        let p = Perturbation::parse(perturb, self.a.rt.perturb_seed).map_err(anyhow::Error::msg)?;
        let perturbed;
        let maps = if p.is_none() {
            &s.session.maps
        } else {
            perturbed = runtime_scenes(&s.session.world, &p);
            &perturbed
        };
        let eps = s.episodes(split);
        let n = eps.len();
        let pb = crate::setup::progress(n, &label);
        let tick = || pb.inc(1);
        let req = RunRequest {
            maps: Some(maps),
            ..RunRequest::result(variant)
        };
        let runs = s.run(eps, &req, &tick)?;
        pb.finish_and_clear();
        let method = format!("raco-{}", variant.as_str());
        let trajs = trajectories(&runs, &method);
        let sc = score(self, split, &trajs, &method, Association::Claim)?;
        let sc_rule = score(self, split, &trajs, &method, Association::Rule)?;
        let tr = trigger_rates(&runs);
        // Trajectories only where Fig. 3 draws them.
        let keep = split == Split::ValUnseen
            && perturb == "none"
            && matches!(variant, Variant::Base | Variant::Full);
        let decisions = runs
            .iter()
            .map(|(_, r)| Decision {
                pre: r.pre.triggered,
                boundary: r.boundary.triggered,
                terminal: r.terminal.applied,
                g0: r.g0,
                stage1_goal: r.stage1_goal,
                pre_anchor_id: r.pre_anchor_id,
                boundary_anchor_id: r.boundary_anchor_id,
                trajectory: if keep {
                    r.trajectory.clone()
                } else {
                    Vec::new()
                },
            })
            .collect();
        let seconds = (t0.elapsed().as_secs_f64() * 1000.0).round() / 1000.0;
        let run = CachedRun {
            key: key.clone(),
            split,
            variant: variant.as_str().to_string(),
            perturbation: perturb.to_string(),
            seconds,
            triggers: Triggers {
                pre: tr.pre,
                boundary: tr.boundary,
                terminal: tr.terminal,
                boundary_gate_fired: tr.boundary_gate_fired,
                terminal_eligible: tr.terminal_eligible,
            },
            decisions,
            score: sc,
            score_rule: sc_rule,
        };
        let bytes = serde_json::to_vec(&run).context("serialising a cache entry")?;
        write_atomic(&path, &bytes).with_context(|| format!("cannot write {}", path.display()))?;
        log::info!("  {label}: ran {n} episodes in {seconds:.2} s");
        self.computed += 1;
        Ok(run)
    }

    fn eps(&self, split: Split, v: Variant, p: &'static str) -> &[EpisodeMetrics] {
        self.runs
            .get(&(split, v.as_str(), p))
            .map_or(&[], |r| r.score.episodes.as_slice())
    }

    /// [`Ctx::eps`] under the post-hoc association rule.
    fn eps_rule(&self, split: Split, v: Variant, p: &'static str) -> &[EpisodeMetrics] {
        self.runs
            .get(&(split, v.as_str(), p))
            .map_or(&[], |r| r.score_rule.episodes.as_slice())
    }
}

fn k(metric: &str) -> f64 {
    if metric == "NE" { 1.0 } else { 100.0 }
}

fn val(f: &ScoreFile, m: &str) -> String {
    format!(
        "{:.2}",
        f.aggregate.get(m).map_or(f64::NAN, |s| s.mean) * k(m)
    )
}

fn delta(d: &BTreeMap<String, PairedDelta>, m: &str) -> String {
    match d.get(m) {
        Some(x) => {
            let s = k(m);
            format!(
                "{:+.2} [{:+.2}, {:+.2}]",
                x.delta * s,
                x.ci95[0] * s,
                x.ci95[1] * s
            )
        }
        None => "–".into(),
    }
}

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

fn arrow(m: &str) -> String {
    let down = matches!(m, "NE" | "FVR");
    format!("{m}{}", if down { "↓" } else { "↑" })
}

pub fn reproduce(a: &ReproduceArgs) -> anyhow::Result<()> {
    crate::paths::check_reproduce(a)?;
    let t_start = Instant::now();
    if a.rt.perturb != "none" {
        bail!("reproduce runs its own map perturbations (S4); --perturb is not used here");
    }
    log::info!("[1/5] setup: dataset, world, backbone, bundle");
    let s = setup(&a.rt)?;
    if s.session.models.is_none() {
        bail!(
            "reproduce needs a model bundle (--bundle DIR, or models/embedded in the current directory)"
        );
    }
    for sp in MAIN_SPLITS {
        // reproduce needs val_seen, val_unseen and test_unseen, each with episodes.
        crate::data::split_episodes(&s.ds, sp, &a.rt.data)?;
    }
    let bundle_sha = match &s.session.models {
        Some(m) => m.bundle.manifest_sha256().to_string(),
        None => "none".into(),
    };
    let cache = a.out.join("cache");
    std::fs::create_dir_all(&cache)
        .with_context(|| format!("cannot create {}", cache.display()))?;
    std::fs::create_dir_all(a.out.join("figures"))
        .with_context(|| format!("cannot create {}", a.out.join("figures").display()))?;
    // Everything a run's numbers depend on, the code included (a hash of the binary's sources
    // from build.rs), and deliberately not the git revision: with it, every commit, docs-only
    // ones too, would recompute every run (docs/cli.md, "Provenance").
    let key_base = format!(
        "raco-cli {} source {}\ndata={}\nbundle={bundle_sha}\nbackbone={}\nsim_seed={}\nperturb_seed={}\nbootstrap={}/{}\nbuild={:?}",
        env!("CARGO_PKG_VERSION"),
        env!("RACO_SOURCE_HASH"),
        s.ds.data_hash,
        s.session.backbone_label,
        a.rt.sim_seed,
        a.rt.perturb_seed,
        a.bootstrap.max(1),
        a.bootstrap_seed,
        crate::commands::build_config(&a.rt.build),
    );
    let mut ctx = Ctx {
        a,
        s,
        cache,
        key_base,
        hits: 0,
        computed: 0,
        runs: BTreeMap::new(),
    };

    log::info!("[2/5] main results and inspection diagnostics (Tables 2, 3, S5)");
    for sp in MAIN_SPLITS {
        ctx.run(sp, Variant::Base, "none")?;
        ctx.run(sp, Variant::Full, "none")?;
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
            ctx.run(sp, v, "none")?;
        }
    }
    log::info!("[4/5] map-aware heuristics (S3) and map perturbations (S4)");
    for v in [Variant::NearestType, Variant::NearestTypeGeometryTerminal] {
        ctx.run(Split::TestUnseen, v, "none")?;
    }
    for (p, _) in PERTURBATIONS {
        ctx.run(Split::ValUnseen, Variant::Full, p)?;
    }
    log::info!("[5/5] tables, figures, report");
    let mut reference = BTreeMap::new();
    for sp in MAIN_SPLITS {
        let eps = &ctx.s.ds.splits[&sp].episodes;
        let r = score(
            &ctx,
            sp,
            &random_trajectories(&ctx.s, sp, 0),
            "random",
            Association::Claim,
        )?;
        let t = score(&ctx, sp, &teacher(eps), "teacher", Association::Claim)?;
        reference.insert(sp, (r, t));
    }
    let sections = build_sections(&ctx, &reference)?;

    let compute_s: f64 = ctx.runs.values().map(|r| r.seconds).sum();
    let prov = ctx
        .s
        .session
        .models
        .as_ref()
        .map(|m| m.bundle.provenance().clone());
    let header = vec![
        format!(
            "Generated by `raco-cli reproduce` {} on {} (data hash {}), backbone {}, {} (manifest sha256 {}), profile hett_2d.",
            env!("CARGO_PKG_VERSION"),
            ctx.s.ds.source,
            &ctx.s.ds.data_hash,
            ctx.s.session.backbone_label,
            ctx.s.bundle_note,
            &bundle_sha[..16.min(bundle_sha.len())]
        ),
        format!(
            "Seeds: simulated backbone {}, map perturbations {}, random flights 0, candidate pool {}; paired bootstrap of {} resamples (seed {}); every Δ is paired on the same episodes, with its 95% interval.",
            a.rt.sim_seed,
            a.rt.perturb_seed,
            a.rt.build.pool_seed,
            a.bootstrap.max(1),
            a.bootstrap_seed
        ),
        // No time here: a measured figure would make two fresh runs differ (timing.json has it).
        format!(
            "Runs: {} (split × variant × map perturbation); their compute time and this invocation's wall time are in timing.json and on stderr, not in the reports, which are byte-identical across runs.",
            ctx.runs.len()
        ),
    ];
    let title = "RACO / LG-UVI reproduction";
    let md = markdown(title, &header, &sections);
    let page = html(title, &header, &sections);
    let mut tables = BTreeMap::new();
    for t in sections.iter().flat_map(|s| s.tables.iter()) {
        tables.insert(t.id.clone(), t);
    }
    let mut figures = Vec::new();
    for f in sections.iter().flat_map(|s| s.figures.iter()) {
        let p = a.out.join("figures").join(&f.file);
        write_atomic(&p, f.svg.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        figures
            .push(serde_json::json!({"file": format!("figures/{}", f.file), "caption": f.caption}));
    }
    let json = serde_json::json!({
        "meta": {
            "tool": "raco-cli",
            "version": env!("CARGO_PKG_VERSION"),
            "data": ctx.s.ds.source,
            "data_hash": ctx.s.ds.data_hash,
            "backbone": ctx.s.session.backbone_label,
            "sim_seed": a.rt.sim_seed,
            "perturb_seed": a.rt.perturb_seed,
            "bundle": ctx.s.bundle_note,
            "bundle_manifest_sha256": bundle_sha,
            "bundle_provenance": prov,
            "thresholds": ctx.s.session.models.as_ref().map(|m| m.thresholds),
            "bootstrap": boot(a),
            "profile": "hett_2d",
            "runs": ctx.runs.len(),
        },
        "header": header,
        "tables": tables,
        "figures": figures,
    });
    let json = crate::provenance::stamp(
        crate::provenance::provenance(Some(&ctx.s.ds.data_hash), &[]),
        &json,
    );
    let mut jb = serde_json::to_vec_pretty(&json).context("serialising the report")?;
    jb.push(b'\n');
    for (name, bytes) in [
        ("report.md", md.as_bytes()),
        ("report.html", page.as_bytes()),
        ("report.json", jb.as_slice()),
    ] {
        let p = a.out.join(name);
        write_atomic(&p, bytes).with_context(|| format!("cannot write {}", p.display()))?;
    }
    let wall = t_start.elapsed().as_secs_f64();
    let timing = serde_json::json!({"wall_seconds": wall, "compute_seconds": compute_s, "runs": ctx.runs.len(), "cached": ctx.hits, "computed": ctx.computed});
    let tp = a.out.join("timing.json");
    write_atomic(&tp, timing.to_string().as_bytes())
        .with_context(|| format!("cannot write {}", tp.display()))?;
    outln!(
        "wrote {}, report.json, report.html and {} figures to {}",
        a.out.join("report.md").display(),
        figures.len(),
        a.out.display()
    )?;
    log::info!(
        "reproduce: {} runs ({} cached, {} computed), total time {wall:.2} s",
        ctx.runs.len(),
        ctx.hits,
        ctx.computed
    );
    Ok(())
}

type Reference = BTreeMap<Split, (ScoreFile, ScoreFile)>;

fn build_sections(ctx: &Ctx<'_>, reference: &Reference) -> anyhow::Result<Vec<Section>> {
    let b = boot(ctx.a);
    let s = &ctx.s;
    let run = |sp: Split, v: Variant, p: &'static str| -> anyhow::Result<&CachedRun> {
        ctx.runs
            .get(&(sp, v.as_str(), p))
            .with_context(|| format!("run {sp} {} {p} missing", v.as_str()))
    };
    let pair = |sp: Split, v: Variant| {
        paired(
            ctx.eps(sp, Variant::Base, "none"),
            ctx.eps(sp, v, "none"),
            b,
        )
    };
    let pair_rule = |sp: Split, v: Variant| {
        paired(
            ctx.eps(sp, Variant::Base, "none"),
            ctx.eps_rule(sp, v, "none"),
            b,
        )
    };
    let mut out = Vec::new();

    // Table 1.
    let mut t1 = Table::new(
        "table1",
        "Table 1: LG-UVI statistics",
        &lguvi_core::summary::TABLE1_COLUMNS,
        "From `raco-cli stats`: candidate pools and hard distractors of the LG-UVI builder.",
    );
    let cfg = crate::commands::build_config(&ctx.a.rt.build);
    for (split, sd) in &s.ds.splits {
        let st = split_stats(*split, &build_split(&s.scenes, &sd.episodes, &cfg, false)?);
        let mut row = vec![split.to_string(), st.episodes.to_string()];
        for t in ObjectType::ALL {
            row.push(st.by_type.get(t.as_str()).copied().unwrap_or(0).to_string());
        }
        row.push(format!("{:.2}", st.avg_candidates));
        row.push(format!("{:.2}", st.avg_hard_distractors));
        row.push(st.zone_policy.clone());
        t1.push(row);
    }
    out.push(Section {
        id: "table1".into(),
        title: "LG-UVI statistics (Table 1)".into(),
        tables: vec![t1],
        ..Section::default()
    });

    // Table 2 and its paired differences.
    let mut head = vec!["Model".to_string()];
    for sp in MAIN_SPLITS {
        for m in &METRICS[..4] {
            head.push(format!("{sp} {}", arrow(m)));
        }
    }
    let head_ref: Vec<&str> = head.iter().map(String::as_str).collect();
    let mut t2 = Table::new(
        "main",
        "Table 2: main results",
        &head_ref,
        "NE in metres, SR / OSR / SPL in %. Random, Human (teacher), RACO-Base and RACO run on the same episodes.",
    );
    for (name, which) in [
        ("Random", 0),
        ("Human (teacher)", 1),
        ("RACO-Base", 2),
        ("RACO (full)", 3),
    ] {
        let mut row = vec![name.to_string()];
        for sp in MAIN_SPLITS {
            let f = match which {
                0 => &reference[&sp].0,
                1 => &reference[&sp].1,
                2 => &run(sp, Variant::Base, "none")?.score,
                _ => &run(sp, Variant::Full, "none")?.score,
            };
            for m in &METRICS[..4] {
                row.push(val(f, m));
            }
        }
        t2.push(row);
    }
    let mut dh = vec!["Split".to_string()];
    dh.extend(METRICS.iter().map(|m| format!("Δ{m}")));
    let dh_ref: Vec<&str> = dh.iter().map(String::as_str).collect();
    let mut t2d = Table::new(
        "main_deltas",
        "Paired differences RACO (full) − RACO-Base [95% CI]",
        &dh_ref,
        "Paired bootstrap over episodes; NE in metres, the rest in points. OSA, ISR and FVR by RACO's claim (Table 3 gives them by the rule too).",
    );
    for sp in MAIN_SPLITS {
        let d = pair(sp, Variant::Full);
        let mut row = vec![sp.to_string()];
        row.extend(METRICS.iter().map(|m| delta(&d, m)));
        t2d.push(row);
    }
    out.push(Section {
        id: "main".into(),
        title: "Main results (Table 2)".into(),
        tables: vec![t2, t2d],
        ..Section::default()
    });

    // Table 3.
    let mut t3 = Table::new(
        "inspection",
        "Table 3: inspection diagnostics",
        &[
            "Split",
            "Model",
            "Zone-SR↑",
            "OSA↑",
            "ISR↑",
            "FVR↓",
            "ΔZone-SR vs base",
            "ΔOSA vs base",
            "ΔISR vs base",
            "ΔFVR vs base",
        ],
        "In %; Δ paired against RACO-Base with the 95% interval. ô: [claim] RACO's predicted_object_id where it names one (the paper's protocol; elsewhere the rule), [rule] the post-hoc same-type rule for every episode. RACO-Base names no object, so its ô is the rule's under both.",
    );
    for sp in MAIN_SPLITS {
        let d = pair(sp, Variant::Full);
        let d_rule = pair_rule(sp, Variant::Full);
        let rows: [(&str, Option<&BTreeMap<String, PairedDelta>>); 3] = [
            ("RACO-Base", None),
            ("RACO (full) [claim]", Some(&d)),
            ("RACO (full) [rule]", Some(&d_rule)),
        ];
        for (k, (name, deltas)) in rows.into_iter().enumerate() {
            let r = run(
                sp,
                if k == 0 { Variant::Base } else { Variant::Full },
                "none",
            )?;
            let f = if k == 2 { &r.score_rule } else { &r.score };
            let mut row = vec![sp.to_string(), name.to_string()];
            row.extend(METRICS[4..].iter().map(|m| val(f, m)));
            row.extend(
                METRICS[4..]
                    .iter()
                    .map(|m| deltas.map_or_else(String::new, |d| delta(d, m))),
            );
            t3.push(row);
        }
    }
    out.push(Section {
        id: "inspection".into(),
        title: "Inspection diagnostics (Table 3)".into(),
        tables: vec![t3],
        ..Section::default()
    });

    // Table 5.
    let t5_metrics = ["SR", "OSR", "SPL", "NE", "Zone-SR", "FVR"];
    let t5_rows = [
        ("RACO-Base", Variant::Base),
        ("Pre-stage only", Variant::PreOnly),
        ("Boundary only", Variant::BoundaryOnly),
        ("Pre-stage + boundary", Variant::PreBoundary),
        ("Full w/o type filtering", Variant::FullNoTypeFilter),
        ("Full RACO", Variant::Full),
    ];
    let mut h5 = vec!["Variant".to_string()];
    for sp in ABLATION_SPLITS {
        for m in t5_metrics {
            h5.push(format!("{sp} {}", arrow(m)));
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
    for (name, v) in t5_rows {
        let mut row = vec![name.to_string()];
        for sp in ABLATION_SPLITS {
            let f = &run(sp, v, "none")?.score;
            row.extend(t5_metrics.iter().map(|m| val(f, m)));
        }
        t5.push(row);
    }
    for sp in ABLATION_SPLITS {
        for (name, v) in &t5_rows[1..] {
            let d = pair(sp, *v);
            let mut row = vec![sp.to_string(), name.to_string()];
            row.extend(t5_metrics.iter().map(|m| delta(&d, m)));
            t5d.push(row);
        }
    }
    out.push(Section {
        id: "ablation".into(),
        title: "Module ablation (Table 5)".into(),
        tables: vec![t5, t5d],
        ..Section::default()
    });

    // S2.
    let s2_metrics = ["SR", "SPL", "NE", "Zone-SR", "ISR"];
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
        for (name, v) in [
            ("No terminal", Variant::PreBoundary),
            ("Action len. 21", Variant::ActionLen21),
            ("Fixed 5 m", Variant::Fixed5m),
            ("Scale-adaptive", Variant::Full),
        ] {
            let f = &run(sp, v, "none")?.score;
            let d = pair(sp, v);
            let mut row = vec![sp.to_string(), name.to_string()];
            row.extend(s2_metrics.iter().map(|m| val(f, m)));
            row.push(delta(&d, "SR"));
            row.push(delta(&d, "ISR"));
            s2.push(row);
        }
    }
    out.push(Section {
        id: "terminal".into(),
        title: "Terminal ablation (S2)".into(),
        tables: vec![s2],
        ..Section::default()
    });

    // S3.
    let mut s3 = Table::new(
        "heuristics",
        "Table S3: map-aware heuristics (test_unseen)",
        &["Method", "SR↑", "OSR↑", "SPL↑", "ΔSR vs base"],
        "The heuristics use the same runtime object map as RACO.",
    );
    for (name, v) in [
        ("RACO-Base", Variant::Base),
        ("nearest-type", Variant::NearestType),
        (
            "nearest-type+geometry-terminal",
            Variant::NearestTypeGeometryTerminal,
        ),
        ("RACO (full)", Variant::Full),
    ] {
        let f = &run(Split::TestUnseen, v, "none")?.score;
        let d = if v == Variant::Base {
            String::new()
        } else {
            delta(&pair(Split::TestUnseen, v), "SR")
        };
        s3.push(vec![
            name.to_string(),
            val(f, "SR"),
            val(f, "OSR"),
            val(f, "SPL"),
            d,
        ]);
    }
    out.push(Section {
        id: "heuristics".into(),
        title: "Map-aware heuristics (S3)".into(),
        tables: vec![s3],
        ..Section::default()
    });

    // S4.
    let clean = ctx.eps(Split::ValUnseen, Variant::Full, "none");
    let mut s4 = Table::new(
        "perturbations",
        "Table S4: map perturbations (val_unseen, full RACO)",
        &["Condition", "SR↑", "ΔSR vs clean map", "ΔSR vs base"],
        "Only RACO's runtime map is perturbed; the backbone sees the clean world. ΔSR paired against the clean-map full run.",
    );
    let f_clean = &run(Split::ValUnseen, Variant::Full, "none")?.score;
    s4.push(vec![
        "Clean map".into(),
        val(f_clean, "SR"),
        String::new(),
        delta(&pair(Split::ValUnseen, Variant::Full), "SR"),
    ]);
    for (p, name) in PERTURBATIONS {
        let r = run(Split::ValUnseen, Variant::Full, p)?;
        let dc = paired(clean, &r.score.episodes, b);
        let db = paired(
            ctx.eps(Split::ValUnseen, Variant::Base, "none"),
            &r.score.episodes,
            b,
        );
        s4.push(vec![
            name.to_string(),
            val(&r.score, "SR"),
            delta(&dc, "SR"),
            delta(&db, "SR"),
        ]);
    }
    out.push(Section {
        id: "perturbations".into(),
        title: "Map perturbations (S4)".into(),
        tables: vec![s4],
        ..Section::default()
    });

    // S5.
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
        let r = run(sp, Variant::Full, "none")?;
        let t = r.triggers;
        let pc = path_change(ctx.eps(sp, Variant::Base, "none"), &r.score.episodes);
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
    out.push(Section {
        id: "triggers".into(),
        title: "Trigger rates and path length (S5)".into(),
        tables: vec![s5],
        ..Section::default()
    });

    // Fig. 1.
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
        let db = diagnose(ctx.eps(sp, Variant::Base, "none"));
        let df = diagnose(ctx.eps(sp, Variant::Full, "none"));
        for (name, d) in [("RACO-Base", &db), ("RACO (full)", &df)] {
            f1.push(symptom_row(sp, name, d));
        }
        figs.push(Figure {
            file: format!("fig1_residuals_{sp}.svg"),
            caption: format!("Fig. 1 ({sp}): final-to-target residuals of RACO-Base and RACO (full); the 20–35 m near-miss band shaded."),
            svg: crate::report::residual_histogram(&[("RACO-Base", "#7f7f7f", &db.residual_hist), ("RACO (full)", "#d62728", &df.residual_hist)], HIST_BIN_M),
        });
    }
    out.push(Section {
        id: "fig1".into(),
        title: "Failure diagnosis (Fig. 1)".into(),
        tables: vec![f1],
        figures: figs,
        ..Section::default()
    });

    // Fig. 3.
    out.push(fig3(ctx, &cfg)?);
    Ok(out)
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

/// Fig. 3: the first val_unseen episode (in episode order) where each stage acted and RACO
/// succeeded while base failed (relaxed to "acted and RACO succeeded", then "acted").
fn fig3(ctx: &Ctx<'_>, cfg: &lguvi_core::lguvi::BuildConfig) -> anyhow::Result<Section> {
    let sp = Split::ValUnseen;
    let s = &ctx.s;
    let full = ctx
        .runs
        .get(&(sp, "full", "none"))
        .context("full run on val_unseen missing")?;
    let base = ctx
        .runs
        .get(&(sp, "base", "none"))
        .context("base run on val_unseen missing")?;
    let eps = &s.ds.splits[&sp].episodes;
    let mut figs = Vec::new();
    let mut text = Vec::new();
    for (stage, name) in [
        ("pre", "pre-stage correction"),
        ("boundary", "boundary correction"),
        ("terminal", "terminal refinement"),
    ] {
        let acted = |d: &Decision| match stage {
            "pre" => d.pre,
            "boundary" => d.boundary,
            _ => d.terminal,
        };
        let n = eps
            .len()
            .min(full.decisions.len())
            .min(base.score.episodes.len());
        let ok = |i: usize| full.score.episodes[i].sr;
        let bfail = |i: usize| !base.score.episodes[i].sr;
        let pick = (0..n)
            .find(|&i| acted(&full.decisions[i]) && ok(i) && bfail(i))
            .or_else(|| (0..n).find(|&i| acted(&full.decisions[i]) && ok(i)))
            .or_else(|| (0..n).find(|&i| acted(&full.decisions[i])));
        let Some(i) = pick else {
            text.push(format!(
                "Fig. 3 ({name}): no val_unseen episode where it acted."
            ));
            continue;
        };
        let ep = &eps[i];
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
        let anchors = [d.pre_anchor_id, d.boundary_anchor_id];
        let objects = view
            .objects
            .iter()
            .map(|o| {
                let ring = match &o.ring {
                    Some(r) => r.points.clone(),
                    None => {
                        let (x, y, hx, hy) = (
                            o.position[0],
                            o.position[1],
                            o.dimension[0] / 2.0,
                            o.dimension[1] / 2.0,
                        );
                        vec![
                            [x - hx, y - hy],
                            [x + hx, y - hy],
                            [x + hx, y + hy],
                            [x - hx, y + hy],
                        ]
                    }
                };
                (
                    ring,
                    o.id == rec.object_id,
                    rec.hard_distractors.contains(&o.id),
                    anchors.contains(&Some(o.id)),
                )
            })
            .collect();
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
        let svg = panel_svg(&Panel {
            title: format!("{name}: {}", ep.id),
            subtitle: format!(
                "base NE {:.1} m ({}), RACO NE {:.1} m ({})",
                bm.ne_m,
                mark(bm.sr),
                fm.ne_m,
                mark(fm.sr)
            ),
            objects,
            target_xy: [rec.target_xyz[0], rec.target_xyz[1]],
            zone_circle,
            zone_rings,
            base: &base.decisions[i].trajectory,
            raco: &d.trajectory,
            g0: [d.g0[0], d.g0[1]],
            stage1_goal: d.stage1_goal,
        });
        figs.push(Figure {
            file: format!("fig3_{stage}.svg"),
            caption: format!(
                "Fig. 3, {name}: {}; instruction: “{}”",
                ep.id, ep.instruction
            ),
            svg,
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
