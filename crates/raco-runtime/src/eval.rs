//! A whole split through the online protocol, in parallel, and the diagnostics of paper S4.
//!
//! Episodes run in parallel (rayon); results are collected in episode order, so every output
//! is byte-identical at any thread count. Map perturbations (S3) change only RACO's runtime
//! map; the backbone keeps seeing the clean world.

use std::collections::BTreeMap;

use lguvi_core::metrics::EpisodeMetrics;
use lguvi_core::model::{Dataset, EpisodeId, ObjectType, Split};
use lguvi_core::rng::Rng;
use lguvi_core::trajectories::{MethodTrajectory, TrajectorySet};
use rayon::prelude::*;
use serde::Serialize;

use crate::backbone::Backbone;
use crate::runner::{
    EpisodeRun, Job, Models, RunError, RunOptions, RuntimeScene, run_chunk, run_chunk_with_base,
};
use crate::view::{RuntimeEpisode, SceneView};

/// The largest `position=` σ accepted (metres): 10 km is far beyond any map, and a bound keeps
/// perturbed coordinates finite (σ = 1e308 overflowed them to infinity).
pub const MAX_POSITION_SIGMA_M: f64 = 10_000.0;

/// Synthetic object-map perturbations (paper S3), seeded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Perturbation {
    /// Fraction of map objects deleted.
    pub delete: f64,
    /// σ (m) of Gaussian noise on reference positions, per axis.
    pub position_sigma_m: f64,
    /// Fraction of objects whose category is replaced by another one.
    pub category: f64,
    pub seed: u64,
}

/// Why a `--perturb` spec was refused. `spec` (the offending `key=value` part) and `value` are
/// quoted escaped, so that a control character or a newline in them cannot break the one-line
/// message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PerturbationError {
    #[error("perturbation `{spec}`: expected key=value")]
    NotKeyValue { spec: String },
    #[error("perturbation `{spec}`: `{value}` is not a number")]
    NotANumber { spec: String, value: String },
    #[error("perturbation `{spec}`: must be a finite number ≥ 0")]
    Negative { spec: String },
    #[error("perturbation `{spec}`: σ must be ≤ {max} m", max = MAX_POSITION_SIGMA_M)]
    SigmaTooLarge { spec: String },
    #[error("perturbation `{spec}`: a fraction must be ≤ 1")]
    FractionTooLarge { spec: String },
    #[error("perturbation key `{key}`: expected delete, position or category")]
    UnknownKey { key: String },
}

impl Perturbation {
    pub fn is_none(&self) -> bool {
        self.delete == 0.0 && self.position_sigma_m == 0.0 && self.category == 0.0
    }

    /// `delete=0.1`, `position=5`, `category=0.2` (comma-separated), or `none`. Fractions are in
    /// [0, 1], the position σ in [0, [`MAX_POSITION_SIGMA_M`]] metres.
    pub fn parse(s: &str, seed: u64) -> Result<Perturbation, PerturbationError> {
        let mut p = Perturbation {
            seed,
            ..Perturbation::default()
        };
        if s == "none" {
            return Ok(p);
        }
        for part in s.split(',') {
            // Messages quote the spec's text escaped (see [`PerturbationError`]).
            let spec = || part.escape_debug().to_string();
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| PerturbationError::NotKeyValue { spec: spec() })?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| PerturbationError::NotANumber {
                    spec: spec(),
                    value: v.escape_debug().to_string(),
                })?;
            if !v.is_finite() || v < 0.0 {
                return Err(PerturbationError::Negative { spec: spec() });
            }
            match k.trim() {
                "delete" if v <= 1.0 => p.delete = v,
                "category" if v <= 1.0 => p.category = v,
                "position" if v <= MAX_POSITION_SIGMA_M => p.position_sigma_m = v,
                "position" => return Err(PerturbationError::SigmaTooLarge { spec: spec() }),
                "delete" | "category" => {
                    return Err(PerturbationError::FractionTooLarge { spec: spec() });
                }
                other => {
                    return Err(PerturbationError::UnknownKey {
                        key: other.escape_debug().to_string(),
                    });
                }
            }
        }
        Ok(p)
    }

    pub fn apply(&self, view: &SceneView) -> SceneView {
        if self.is_none() {
            return view.clone();
        }
        let mut objects = Vec::with_capacity(view.objects.len());
        for o in &view.objects {
            let mut rng = Rng::derive(self.seed, &format!("perturb/{}/{}", view.map_name, o.id));
            if rng.bernoulli(self.delete) {
                continue;
            }
            let mut o = o.clone();
            if self.position_sigma_m > 0.0 {
                let (dx, dy) = (
                    self.position_sigma_m * rng.normal(),
                    self.position_sigma_m * rng.normal(),
                );
                o.position[0] += dx;
                o.position[1] += dy;
                o.reference = [o.reference[0] + dx, o.reference[1] + dy];
                if let Some(r) = &o.ring {
                    let pts: Vec<[f64; 2]> =
                        r.points.iter().map(|p| [p[0] + dx, p[1] + dy]).collect();
                    o.ring = Some(
                        lguvi_core::geometry::repair_contour(
                            &pts,
                            [o.position[0], o.position[1]],
                            o.dimension,
                        )
                        .0,
                    );
                }
            }
            if rng.bernoulli(self.category) {
                let others: Vec<ObjectType> = ObjectType::ALL
                    .into_iter()
                    .filter(|t| *t != o.object_type)
                    .collect();
                if let Some(t) = rng.pick(&others) {
                    o.object_type = *t;
                }
            }
            objects.push(o);
        }
        SceneView {
            map_name: view.map_name.clone(),
            objects,
            flight_z: view.flight_z,
        }
    }
}

/// The runtime maps of all scenes (perturbed when asked).
pub fn runtime_scenes(
    views: &BTreeMap<String, SceneView>,
    perturbation: &Perturbation,
) -> BTreeMap<String, RuntimeScene> {
    views
        .par_iter()
        .map(|(k, v)| {
            let mut scene = RuntimeScene::new(perturbation.apply(v));
            // The image-feature width is the sensor's, not the perturbed map's: a map whose
            // objects were all deleted still feeds the models vectors of that width.
            scene.image_dim = crate::runner::appearance_dim(v);
            (k.clone(), scene)
        })
        .collect::<Vec<_>>()
        .into_iter()
        .collect()
}

/// Runs every episode of `split`, in episode order.
#[allow(clippy::too_many_arguments)]
pub fn run_split(
    dataset: &Dataset,
    split: Split,
    world: &BTreeMap<String, SceneView>,
    maps: &BTreeMap<String, RuntimeScene>,
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    opts: &RunOptions,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<(EpisodeId, EpisodeRun)>, RunError> {
    let Some(eps) = dataset.splits.get(&split) else {
        return Ok(Vec::new());
    };
    run_episodes(&eps.episodes, world, maps, backbone, models, opts, tick)
}

/// The default chunk size, defined beside the runner that uses it.
pub use crate::runner::DEFAULT_CHUNK;

/// Runs `episodes` (any slice of a split: a checkpointed run goes chunk by chunk), in order,
/// `opts.chunk` episodes at a time in lock step on each worker. Each episode's run depends only
/// on that episode, so any chunking gives the same runs as the whole. An error is that of the
/// first failing chunk in episode order, at any thread count; once one is known, the chunks
/// after it are not flown.
pub fn run_episodes(
    episodes: &[lguvi_core::model::Episode],
    world: &BTreeMap<String, SceneView>,
    maps: &BTreeMap<String, RuntimeScene>,
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    opts: &RunOptions,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<(EpisodeId, EpisodeRun)>, RunError> {
    use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
    // The first chunk (in episode order) that failed so far. Rayon's collect into a `Result`
    // told whichever failing chunk it met first, so two errors could be told either way.
    let failed = AtomicUsize::new(usize::MAX);
    let chunks: Vec<_> = episodes
        .par_chunks(opts.chunk.max(1))
        .enumerate()
        .map(|(i, chunk)| {
            let runs = (i < failed.load(Relaxed)).then(|| {
                with_jobs(chunk, world, maps, |jobs| {
                    run_chunk(jobs, backbone, models, opts)
                })
            });
            if let Some(Err(_)) = &runs {
                failed.fetch_min(i, Relaxed);
            }
            chunk.iter().for_each(|_| tick());
            (chunk, runs)
        })
        .collect();
    let mut flown = Vec::with_capacity(episodes.len());
    for (chunk, runs) in chunks {
        // A chunk left out comes after the error that left it out, which is met first.
        let runs = runs.ok_or_else(|| not_flown(backbone))??;
        flown.extend(ids(chunk).zip(runs));
    }
    Ok(flown)
}

/// The error of a chunk left out with no error before it (which cannot happen: a chunk is left
/// out only after an earlier one failed).
fn not_flown(backbone: &dyn Backbone) -> RunError {
    RunError::Backbone(crate::backbone::BackboneError {
        backbone: backbone.name().to_string(),
        message: "a chunk of episodes was not flown, with no error before it".to_string(),
    })
}

/// What [`run_episodes_with_base`] returns: RACO-Base's runs and the variant's.
pub type BaseAndVariant = (Vec<(EpisodeId, EpisodeRun)>, Vec<(EpisodeId, EpisodeRun)>);

/// [`run_episodes`] under RACO-Base (with `base`, no models) and under `opts.variant` (with
/// `backbone`) in one pass: each episode is opened once, its instruction parsed, its coarse
/// goal asked of `backbone` and its anchors drawn, and both flights start from that
/// ([`crate::runner::run_chunk_with_base`]). The runs are those of the two `run_episodes`
/// calls byte for byte. `tick` is called once per episode, when both of its flights are done.
/// An error is the first base error in episode order, else the first of the variant; once one
/// is known, the chunks after it (and, after a variant error, their variant flights) are not
/// flown, since none of them can change which error that is.
#[allow(clippy::too_many_arguments)]
pub fn run_episodes_with_base(
    episodes: &[lguvi_core::model::Episode],
    world: &BTreeMap<String, SceneView>,
    maps: &BTreeMap<String, RuntimeScene>,
    base: &dyn Backbone,
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    opts: &RunOptions,
    tick: &(dyn Fn() + Sync),
) -> Result<BaseAndVariant, RunError> {
    use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
    debug_assert!(
        base.identity() == backbone.identity(),
        "base and the variant fly one backbone"
    );
    // The first chunk (in episode order) whose base, or else whose variant, failed so far.
    let (base_failed, variant_failed) =
        (AtomicUsize::new(usize::MAX), AtomicUsize::new(usize::MAX));
    let chunks: Vec<_> = episodes
        .par_chunks(opts.chunk.max(1))
        .enumerate()
        .map(|(i, chunk)| {
            let runs = (i < base_failed.load(Relaxed)).then(|| {
                let fly_variant =
                    || base_failed.load(Relaxed) == usize::MAX && i < variant_failed.load(Relaxed);
                with_jobs(chunk, world, maps, |jobs| {
                    run_chunk_with_base(jobs, base, backbone, models, opts, &fly_variant)
                })
            });
            match &runs {
                Some(Err(_)) => _ = base_failed.fetch_min(i, Relaxed),
                Some(Ok((_, Some(Err(_))))) => _ = variant_failed.fetch_min(i, Relaxed),
                _ => {}
            }
            chunk.iter().for_each(|_| tick());
            (chunk, runs)
        })
        .collect();
    // A chunk left out comes after the error that left it out, so the errors are met first.
    let skipped = || not_flown(backbone);
    let mut flown = Vec::with_capacity(chunks.len());
    for (chunk, runs) in chunks {
        flown.push((chunk, runs.ok_or_else(skipped)??));
    }
    let (mut base_runs, mut runs) = (Vec::new(), Vec::new());
    for (chunk, (b, v)) in flown {
        base_runs.extend(ids(chunk).zip(b));
        runs.extend(ids(chunk).zip(v.ok_or_else(skipped)??));
    }
    Ok((base_runs, runs))
}

/// The chunk's episodes as the runner's jobs (an error for a map that is not in `world` or
/// `maps`), handed to `f`.
fn with_jobs<R>(
    chunk: &[lguvi_core::model::Episode],
    world: &BTreeMap<String, SceneView>,
    maps: &BTreeMap<String, RuntimeScene>,
    f: impl FnOnce(&[Job<'_>]) -> Result<R, RunError>,
) -> Result<R, RunError> {
    let told: Vec<RuntimeEpisode> = chunk.iter().map(RuntimeEpisode::from_episode).collect();
    let jobs = chunk
        .iter()
        .zip(&told)
        .map(|(e, ep)| {
            let unknown = || RunError::UnknownMap(e.id.map_name.clone());
            Ok(Job {
                ep,
                world: world.get(&e.id.map_name).ok_or_else(unknown)?,
                map: maps.get(&e.id.map_name).ok_or_else(unknown)?,
            })
        })
        .collect::<Result<Vec<_>, RunError>>()?;
    f(&jobs)
}

fn ids(chunk: &[lguvi_core::model::Episode]) -> impl Iterator<Item = EpisodeId> + '_ {
    chunk.iter().map(|e| e.id.clone())
}

/// The runs as trajectories for lguvi-core's scorer: every 5 m pose with the action-step ends
/// (`hett_2d` samples there) and RACO's claimed object, which the scorer uses under the claim
/// protocol and ignores under the rule.
pub fn trajectories(runs: &[(EpisodeId, EpisodeRun)], label: &str) -> TrajectorySet {
    TrajectorySet {
        by_episode: runs
            .iter()
            .map(|(id, r)| {
                (
                    id.clone(),
                    MethodTrajectory {
                        points: r.trajectory.clone(),
                        predicted_object_id: r.predicted_object_id,
                        stage_boundaries: r.stage_boundaries.clone(),
                        action_ends: r.action_ends.clone(),
                        // The run logs positions only: the Visible camera takes the heading of
                        // the last move.
                        stop_yaw_rad: None,
                        stop_camera_z: None,
                    },
                )
            })
            .collect(),
        format: "raco_runtime",
        source: label.to_string(),
    }
}

/// How often RACO named an object, and from which anchor ([`crate::runner::ClaimSource`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct ClaimCounts {
    pub episodes: usize,
    pub named: usize,
    pub terminal: usize,
    pub boundary: usize,
    pub pre: usize,
    /// Named by the confirmation stage (`full+confirm`; written only when nonzero).
    #[serde(skip_serializing_if = "is_zero")]
    pub confirm: usize,
    /// Of those, re-approached (flew toward the confirmed object's zone).
    #[serde(skip_serializing_if = "is_zero")]
    pub confirm_reapproached: usize,
    /// Episodes where the confirmation stage ran and abstained.
    #[serde(skip_serializing_if = "is_zero")]
    pub confirm_abstained: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

pub fn claim_counts(runs: &[(EpisodeId, EpisodeRun)]) -> ClaimCounts {
    use crate::runner::ClaimSource;
    use crate::stages::ConfirmOutcome;
    let mut c = ClaimCounts {
        episodes: runs.len(),
        ..ClaimCounts::default()
    };
    let (mut c_reapproached, mut c_abstained) = (0, 0);
    for (_, r) in runs {
        if let Some(c) = &r.confirm {
            match c.outcome {
                ConfirmOutcome::Reapproached => c_reapproached += 1,
                ConfirmOutcome::Abstained => c_abstained += 1,
                ConfirmOutcome::Confirmed => {}
            }
        }
        match r.claim {
            ClaimSource::Terminal => c.terminal += 1,
            ClaimSource::Boundary => c.boundary += 1,
            ClaimSource::Pre => c.pre += 1,
            ClaimSource::Confirm => c.confirm += 1,
            ClaimSource::None => continue,
        }
        c.named += 1;
    }
    c.confirm_reapproached = c_reapproached;
    c.confirm_abstained = c_abstained;
    c
}

/// Per-module trigger rates (paper Table S5: activated at least once in an episode).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TriggerRates {
    pub episodes: usize,
    pub pre: f64,
    pub boundary: f64,
    pub terminal: f64,
    pub boundary_gate_fired: f64,
    pub terminal_eligible: f64,
}

pub fn trigger_rates(runs: &[(EpisodeId, EpisodeRun)]) -> TriggerRates {
    let n = runs.len().max(1) as f64;
    let rate =
        |f: &dyn Fn(&EpisodeRun) -> bool| runs.iter().filter(|(_, r)| f(r)).count() as f64 / n;
    TriggerRates {
        episodes: runs.len(),
        pre: rate(&|r| r.pre.triggered),
        boundary: rate(&|r| r.boundary.triggered),
        terminal: rate(&|r| r.terminal.applied),
        boundary_gate_fired: rate(&|r| r.boundary.fired),
        terminal_eligible: rate(&|r| r.terminal.eligible),
    }
}

/// Path-length change of a variant against base, paired by episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PathChange {
    pub mean_m: f64,
    pub median_m: f64,
    pub unchanged: usize,
    pub episodes: usize,
}

pub fn path_change(base: &[EpisodeMetrics], other: &[EpisodeMetrics]) -> PathChange {
    let mut d: Vec<f64> = base
        .iter()
        .zip(other)
        .map(|(a, b)| b.path_length_m - a.path_length_m)
        .collect();
    let n = d.len();
    let unchanged = d.iter().filter(|x| x.abs() < 1e-9).count();
    let mean_m = if n > 0 {
        d.iter().sum::<f64>() / n as f64
    } else {
        0.0
    };
    d.sort_by(f64::total_cmp);
    let median_m = match n {
        0 => 0.0,
        _ if n % 2 == 1 => d[n / 2],
        _ => (d[n / 2 - 1] + d[n / 2]) / 2.0,
    };
    PathChange {
        mean_m,
        median_m,
        unchanged,
        episodes: n,
    }
}

/// The failure diagnosis of paper Fig. 1, for one method's scored episodes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Diagnosis {
    pub episodes: usize,
    pub failures: usize,
    /// Failures whose terminal residual is in the 20–35 m band.
    pub near_miss_20_35: usize,
    /// Failures associated with a hard distractor (a same-category look-alike).
    pub distractor: usize,
    /// Failures farther than 80 m from the target.
    pub far_off: usize,
    /// Final-to-target residual histogram, 5 m bins from 0 to 100 m, then one bin for ≥ 100 m.
    pub residual_hist: Vec<usize>,
}

pub const HIST_BIN_M: f64 = 5.0;
pub const HIST_BINS: usize = 20;

pub fn diagnose(eps: &[EpisodeMetrics]) -> Diagnosis {
    let mut hist = vec![0; HIST_BINS + 1];
    for e in eps {
        let b = ((e.ne_m / HIST_BIN_M).floor() as usize).min(HIST_BINS);
        hist[b] += 1;
    }
    let fails: Vec<&EpisodeMetrics> = eps.iter().filter(|e| !e.sr).collect();
    Diagnosis {
        episodes: eps.len(),
        failures: fails.len(),
        near_miss_20_35: fails
            .iter()
            .filter(|e| (20.0..=35.0).contains(&e.ne_m))
            .count(),
        distractor: fails.iter().filter(|e| e.fvr).count(),
        far_off: fails.iter().filter(|e| e.ne_m > 80.0).count(),
        residual_hist: hist,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    /// Found by fuzzing (fuzz/regressions/perturb_spec/newline_in_spec): the spec's text was
    /// echoed raw, so a newline in it broke the one-line error.
    #[test]
    fn spec_errors_stay_on_one_line() {
        for spec in ["a\nb", "delete=\n1x", "x\r=1", "\u{0}"] {
            let e = Perturbation::parse(spec, 0).unwrap_err().to_string();
            assert!(!e.contains('\n') && !e.contains('\r'), "{e:?}");
        }
        let e = Perturbation::parse("shift=1", 0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "perturbation key `shift`: expected delete, position or category"
        );
    }

    /// Found by fuzzing (fuzz/regressions/perturb_spec/huge_position_sigma): `position=1e308`
    /// was accepted and moved objects to infinity.
    #[test]
    fn position_sigma_is_bounded() {
        let p = Perturbation::parse("position=10000", 0).unwrap();
        assert_eq!(p.position_sigma_m, MAX_POSITION_SIGMA_M);
        let e = Perturbation::parse("position=001e308", 0).unwrap_err();
        assert!(e.to_string().contains("σ must be ≤ 10000 m"), "{e}");
    }
}
