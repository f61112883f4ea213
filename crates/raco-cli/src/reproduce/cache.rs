//! The run cache: each finished (split, variant, map perturbation) run, scored, in
//! `OUT/cache/<key>.json`. The key hashes everything the run depends on (the binary's sources,
//! the data, the bundle, the backbone, the seeds, the bootstrap, the build options), so a rerun
//! reuses the entry and writes byte-identical reports.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use serde::{Deserialize, Serialize};

use lguvi_core::hash::sha256_hex;
use lguvi_core::metrics::{Association, EpisodeMetrics, Profile};
use lguvi_core::model::{EpisodeId, Split};
use lguvi_core::score::{ScoreFile, ScoreOptions, SplitScorer};
use lguvi_core::source::{InputKind, read_input, write_atomic};
use lguvi_core::stats::{PairedDelta, paired};
use lguvi_core::trajectories::TrajectorySet;
use raco_runtime::eval::{Perturbation, runtime_scenes, trajectories, trigger_rates};
use raco_runtime::runner::{EpisodeRun, Variant};
use raco_runtime::session::RunRequest;

use super::args::ReproduceArgs;
use crate::setup::Setup;

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Triggers {
    pub pre: f64,
    pub boundary: f64,
    pub terminal: f64,
    pub boundary_gate_fired: f64,
    pub terminal_eligible: f64,
    /// The confirmation stage (`full+confirm`): shares of episodes where it named an object,
    /// re-approached it, abstained (0 for every other variant and in older cache entries).
    #[serde(default)]
    pub confirm: f64,
    #[serde(default)]
    pub confirm_reapproached: f64,
    #[serde(default)]
    pub confirm_abstained: f64,
}

/// What Fig. 3 needs of one episode's run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Decision {
    pub pre: bool,
    pub boundary: bool,
    pub terminal: bool,
    pub g0: [f64; 3],
    pub stage1_goal: [f64; 2],
    /// Where stage 1 handed over to stage 2.
    #[serde(default)]
    pub handoff: [f64; 2],
    pub pre_anchor_id: Option<i64>,
    pub boundary_anchor_id: Option<i64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trajectory: Vec<[f64; 3]>,
}

/// One cache entry: a finished, scored run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CachedRun {
    key: String,
    split: Split,
    variant: String,
    perturbation: String,
    /// Compute time of the run and its scoring when it was made.
    pub seconds: f64,
    pub triggers: Triggers,
    pub decisions: Vec<Decision>,
    /// Under the claim protocol (RACO's predicted_object_id where it names one).
    pub score: ScoreFile,
    /// Under the post-hoc association rule.
    pub score_rule: ScoreFile,
}

/// The runs of one `reproduce` invocation, by (split, variant, map perturbation), and where
/// they are cached.
pub struct RunCache<'a> {
    pub a: &'a ReproduceArgs,
    pub s: Setup,
    dir: PathBuf,
    key_base: String,
    pub hits: usize,
    pub computed: usize,
    pub runs: BTreeMap<(Split, &'static str, &'static str), CachedRun>,
}

/// sha256 of the bundle's manifest, `none` without one.
pub fn bundle_sha(s: &Setup) -> String {
    match &s.session.models {
        Some(m) => m.bundle.manifest_sha256().to_string(),
        None => "none".into(),
    }
}

impl<'a> RunCache<'a> {
    /// The cache in `dir` (which exists) for the runs of `a` on `s`.
    pub fn new(a: &'a ReproduceArgs, s: Setup, dir: PathBuf) -> RunCache<'a> {
        // Everything a run's numbers depend on, the code included (a hash of the binary's
        // sources from build.rs), and deliberately not the git revision: with it, every
        // commit, docs-only ones too, would recompute every run (docs/cli.md, "Provenance").
        let key_base = format!(
            "raco-cli {} source {}\ndata={}\nbundle={}\nbackbone={} {}\nsim_seed={}\nperturb_seed={}\nbootstrap={}/{}\nbuild={:?}",
            env!("CARGO_PKG_VERSION"),
            env!("RACO_SOURCE_HASH"),
            s.ds.data_hash,
            bundle_sha(&s),
            s.session.backbone_label,
            s.session.backbone_identity.describe(),
            a.rt.sim_seed,
            a.rt.perturb_seed,
            a.bootstrap.max(1),
            a.bootstrap_seed,
            crate::args::build_config(&a.rt.build),
        );
        RunCache {
            a,
            s,
            dir,
            key_base,
            hits: 0,
            computed: 0,
            runs: BTreeMap::new(),
        }
    }

    /// Scores trajectory sets of `split` as every table of the report does (hett_2d), side by
    /// side, their records made once; the results in the order given, and the first error in
    /// that order.
    pub fn score_each(
        &self,
        split: Split,
        jobs: &[(&TrajectorySet, &str, Association)],
    ) -> anyhow::Result<Vec<ScoreFile>> {
        let opts = |association| ScoreOptions {
            profile: Profile::Hett2d,
            build: crate::args::build_config(&self.a.rt.build),
            bootstrap: self.a.boot(),
            allow_missing: false,
            association,
        };
        let jobs: Vec<(&TrajectorySet, &str, ScoreOptions)> =
            jobs.iter().map(|&(t, m, a)| (t, m, opts(a))).collect();
        Ok(
            SplitScorer::new(&self.s.ds, &self.s.scenes, split, &opts(Association::Claim))?
                .with_records()
                .score_each(&jobs)?,
        )
    }

    /// The run of `variant` on `split` with the runtime map perturbed by `perturb`, from the
    /// cache when it is there.
    pub fn run(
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

    /// A run made earlier by [`RunCache::run`].
    pub fn get(&self, sp: Split, v: Variant, p: &'static str) -> anyhow::Result<&CachedRun> {
        self.runs
            .get(&(sp, v.as_str(), p))
            .with_context(|| format!("run {sp} {} {p} missing", v.as_str()))
    }

    /// The scored episodes of a run (claim protocol), empty when it was not made.
    pub fn eps(&self, split: Split, v: Variant, p: &'static str) -> &[EpisodeMetrics] {
        self.runs
            .get(&(split, v.as_str(), p))
            .map_or(&[], |r| r.score.episodes.as_slice())
    }

    /// [`RunCache::eps`] under the post-hoc association rule.
    pub fn eps_rule(&self, split: Split, v: Variant, p: &'static str) -> &[EpisodeMetrics] {
        self.runs
            .get(&(split, v.as_str(), p))
            .map_or(&[], |r| r.score_rule.episodes.as_slice())
    }

    /// Whether the run was made (a variant the bundle cannot fly is left out).
    pub fn has(&self, sp: Split, v: Variant) -> bool {
        self.runs.contains_key(&(sp, v.as_str(), "none"))
    }

    /// `b` − `a` on `sp`, paired, both on the clean map; both under the rule when `rule`.
    pub fn pair_between(
        &self,
        sp: Split,
        a: Variant,
        b: Variant,
        rule: bool,
    ) -> BTreeMap<String, PairedDelta> {
        if rule {
            paired(
                self.eps_rule(sp, a, "none"),
                self.eps_rule(sp, b, "none"),
                self.a.boot(),
            )
        } else {
            paired(
                self.eps(sp, a, "none"),
                self.eps(sp, b, "none"),
                self.a.boot(),
            )
        }
    }

    /// `v` − RACO-Base on `sp`, paired, both on the clean map (claim protocol).
    pub fn pair(&self, sp: Split, v: Variant) -> BTreeMap<String, PairedDelta> {
        paired(
            self.eps(sp, Variant::Base, "none"),
            self.eps(sp, v, "none"),
            self.a.boot(),
        )
    }

    /// [`RunCache::pair`] with `v` under the post-hoc rule.
    pub fn pair_rule(&self, sp: Split, v: Variant) -> BTreeMap<String, PairedDelta> {
        paired(
            self.eps(sp, Variant::Base, "none"),
            self.eps_rule(sp, v, "none"),
            self.a.boot(),
        )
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
        let path = self.dir.join(format!("{key}.json"));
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
            let bytes = read_input(&path, InputKind::ResultFile)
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
        let (runs, n) = self.fly(split, variant, perturb, &label)?;
        let method = format!("raco-{}", variant.as_str());
        let trajs = trajectories(&runs, &method);
        let [score, score_rule]: [ScoreFile; 2] = self
            .score_each(
                split,
                &[
                    (&trajs, &method, Association::Claim),
                    (&trajs, &method, Association::Rule),
                ],
            )?
            .try_into()
            .map_err(|_| anyhow::anyhow!("two protocols, two score files"))?;
        let tr = trigger_rates(&runs);
        let cc = raco_runtime::eval::claim_counts(&runs);
        let share = |k: usize| k as f64 / runs.len().max(1) as f64;
        // Trajectories only where Fig. 3 draws them.
        let keep = split == Split::ValUnseen
            && perturb == "none"
            && matches!(variant, Variant::Base | Variant::Full);
        let seconds = (t0.elapsed().as_secs_f64() * 1000.0).round() / 1000.0;
        let run = CachedRun {
            key,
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
                confirm: share(cc.confirm),
                confirm_reapproached: share(cc.confirm_reapproached),
                confirm_abstained: share(cc.confirm_abstained),
            },
            decisions: runs.iter().map(|(_, r)| decision(r, keep)).collect(),
            score,
            score_rule,
        };
        let bytes = serde_json::to_vec(&run).context("serialising a cache entry")?;
        write_atomic(&path, &bytes).with_context(|| format!("cannot write {}", path.display()))?;
        log::info!("  {label}: ran {n} episodes in {seconds:.2} s");
        self.computed += 1;
        Ok(run)
    }

    /// Flies `variant` on `split` over the runtime map perturbed by `perturb`; the runs and
    /// the number of episodes.
    fn fly(
        &self,
        split: Split,
        variant: Variant,
        perturb: &str,
        label: &str,
    ) -> anyhow::Result<(Vec<(EpisodeId, EpisodeRun)>, usize)> {
        let s = &self.s;
        let p = Perturbation::parse(perturb, self.a.rt.perturb_seed)?;
        let perturbed;
        let maps = if p.is_none() {
            &s.session.maps
        } else {
            perturbed = runtime_scenes(&s.session.world, &p);
            &perturbed
        };
        let eps = s.episodes(split);
        let n = eps.len();
        let pb = crate::setup::progress(n, label);
        let tick = || pb.inc(1);
        let req = RunRequest {
            maps: Some(maps),
            ..RunRequest::result(variant)
        };
        let runs = s.run(eps, &req, &tick)?;
        pb.finish_and_clear();
        Ok((runs, n))
    }
}

/// What the figures need of one run (the trajectory only when `keep_trajectory`).
pub fn decision(r: &EpisodeRun, keep_trajectory: bool) -> Decision {
    Decision {
        pre: r.pre.triggered,
        boundary: r.boundary.triggered,
        terminal: r.terminal.applied,
        g0: r.g0,
        stage1_goal: r.stage1_goal,
        handoff: r.handoff,
        pre_anchor_id: r.pre_anchor_id,
        boundary_anchor_id: r.boundary_anchor_id,
        trajectory: if keep_trajectory {
            r.trajectory.clone()
        } else {
            Vec::new()
        },
    }
}
