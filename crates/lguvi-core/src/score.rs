//! Scoring a method on a split: LG-UVI records × trajectories → a self-describing result file
//! (per-episode records in split-file order, aggregates with intervals, per-type breakdown, and
//! a `meta` block saying what produced it).

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::lguvi::{BuildConfig, BuildError, PreparedScenes, build_split};
use crate::metrics::{
    Association, Conventions, EpisodeMetrics, Profile, score_episode, stop_visible,
};
use crate::model::{Dataset, Split};
use crate::perception::PerceptionScene;
use crate::stats::{Bootstrap, Summary, TypeBreakdown, aggregate, per_type};
use crate::trajectory_set::TrajectorySet;

/// A record's `target_positions` and the object's `position` farther apart than this (3-D,
/// metres) are counted in [`ScoreMeta::goal_position_mismatches`] and warned about.
pub const GOAL_MISMATCH_WARN_M: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreOptions {
    pub profile: Profile,
    pub build: BuildConfig,
    pub bootstrap: Bootstrap,
    /// Score only the episodes that have a trajectory instead of refusing.
    pub allow_missing: bool,
    /// The method's claim (default) or the post-hoc rule for ô.
    pub association: Association,
}

impl Default for ScoreOptions {
    fn default() -> Self {
        ScoreOptions {
            profile: Profile::Hett2d,
            build: BuildConfig::default(),
            bootstrap: Bootstrap::default(),
            allow_missing: false,
            association: Association::Claim,
        }
    }
}

/// What produced a result file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreMeta {
    pub tool: String,
    pub version: String,
    pub profile: Profile,
    pub split: Split,
    pub method: String,
    pub data: String,
    pub data_hash: String,
    pub trajectories: String,
    pub trajectory_format: String,
    pub build: BuildConfig,
    pub bootstrap: Bootstrap,
    /// `claim` (the method's predicted_object_id where it gives one) or `rule`. This and the
    /// next three fields default when absent: result files written before they existed read
    /// back (their protocol was the claim's; their conventions were not recorded).
    #[serde(default)]
    pub association: Association,
    pub association_rule: String,
    /// How the profile turns trajectories into numbers (goal, sampling, ℓ*, episode filter).
    #[serde(default)]
    pub conventions: Conventions,
    pub records_read: usize,
    pub marker_filtered: usize,
    pub bad_records_skipped: usize,
    pub episodes_evaluated: usize,
    pub missing_trajectories: usize,
    pub extra_trajectories: usize,
    /// Episodes not scored because the profile's evaluator drops them (CityNav's 500-step
    /// teacher filter).
    #[serde(default)]
    pub profile_filtered: usize,
    /// Scored episodes whose record's target position is more than 1 m from the object's
    /// position (the goal the metrics use).
    #[serde(default)]
    pub goal_position_mismatches: usize,
    /// The episode selection (`raco-cli score --episodes/--limit`), when the split was cut.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection: Option<serde_json::Value>,
}

/// A result file (`raco-cli score --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreFile {
    pub meta: ScoreMeta,
    pub aggregate: BTreeMap<String, Summary>,
    pub per_type: BTreeMap<String, TypeBreakdown>,
    pub episodes: Vec<EpisodeMetrics>,
}

#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    #[error("split {split} is not loaded")]
    SplitNotLoaded { split: Split },
    #[error(
        "{count} of {total} episodes of {split} have no trajectory (first: {first}); pass --allow-missing to score the others: {path}"
    )]
    Missing {
        split: Split,
        count: usize,
        total: usize,
        first: String,
        path: String,
    },
    #[error("no episode of {split} has a trajectory in {path}")]
    NothingToScore { split: Split, path: String },
    #[error(transparent)]
    Build(#[from] BuildError),
    /// A figure came out as NaN or infinity; refused rather than written as `null`.
    #[error(
        "episode {episode}, field `{field}`: the figure is not a finite number (the trajectory's values are out of range): {path}"
    )]
    NonFinite {
        episode: String,
        field: &'static str,
        path: String,
    },
}

/// Scores `trajs` on `split`.
pub fn score_split(
    dataset: &Dataset,
    scenes: &PreparedScenes,
    split: Split,
    trajs: &TrajectorySet,
    method: &str,
    opts: &ScoreOptions,
) -> Result<ScoreFile, ScoreError> {
    SplitScorer::new(dataset, scenes, split, opts)?.score(trajs, method, opts)
}

/// Scoring on one split with one profile and one build configuration, for as many methods as
/// the caller has: the episodes the profile keeps, and, after [`SplitScorer::with_records`],
/// their LG-UVI records and the maps' perception scenes, made once instead of once per method
/// (`eval` scores five methods on the same episodes). Every [`SplitScorer::score`] gives the
/// bytes and the errors, in the same order, of [`score_split`] with the same arguments.
/// (When several episodes fail to build, which error comes back was never fixed: the build
/// runs in parallel, in `score_split` too.)
pub struct SplitScorer<'a> {
    dataset: &'a Dataset,
    scenes: &'a PreparedScenes,
    split: Split,
    data: &'a crate::model::SplitEpisodes,
    profile: Profile,
    build: BuildConfig,
    /// The split's episodes that the profile's evaluator keeps.
    kept: std::borrow::Cow<'a, [crate::model::Episode]>,
    ids: std::collections::BTreeSet<&'a crate::model::EpisodeId>,
    /// The records of every kept episode, when made (`with_records`) and their build succeeded.
    built: Option<Built<'a>>,
}

impl std::fmt::Debug for SplitScorer<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SplitScorer")
            .field("split", &self.split)
            .field("profile", &self.profile)
            .field("build", &self.build)
            .field("kept", &self.kept.len())
            .field("records", &self.built.as_ref().map(|b| b.records.len()))
            .finish_non_exhaustive()
    }
}

/// Records, their perception scenes and the count of goal-position mismatches among them.
struct Built<'a> {
    records: Vec<crate::lguvi::LguviRecord>,
    perception: BTreeMap<&'a str, PerceptionScene>,
    goal_position_mismatches: usize,
}

impl<'a> Built<'a> {
    fn new(
        dataset: &'a Dataset,
        scenes: &PreparedScenes,
        episodes: &[crate::model::Episode],
        build: &BuildConfig,
    ) -> Result<Self, ScoreError> {
        let records = build_split(scenes, episodes, build, false)?;
        let perception = perception_scenes(dataset, &records);
        let goal_position_mismatches = records
            .iter()
            .filter(|rec| {
                let o = &scenes.scenes[&rec.map_name].objects[rec.target_index];
                crate::model::xyz_distance_m(rec.target_xyz, [o.xy[0], o.xy[1], o.z])
                    > GOAL_MISMATCH_WARN_M
            })
            .count();
        Ok(Built {
            records,
            perception,
            goal_position_mismatches,
        })
    }
}

impl<'a> SplitScorer<'a> {
    /// The episodes of `split` that `opts.profile` keeps; no record is built yet.
    pub fn new(
        dataset: &'a Dataset,
        scenes: &'a PreparedScenes,
        split: Split,
        opts: &ScoreOptions,
    ) -> Result<Self, ScoreError> {
        let data = dataset
            .splits
            .get(&split)
            .ok_or(ScoreError::SplitNotLoaded { split })?;
        // The profile's evaluator drops some episodes outright; they need no trajectory.
        let kept: std::borrow::Cow<'a, [crate::model::Episode]> =
            match opts.profile.teacher_step_limit() {
                Some(limit) if data.episodes.iter().any(|e| teacher_steps(e) > limit) => data
                    .episodes
                    .iter()
                    .filter(|e| teacher_steps(e) <= limit)
                    .cloned()
                    .collect::<Vec<_>>()
                    .into(),
                _ => std::borrow::Cow::Borrowed(data.episodes.as_slice()),
            };
        Ok(SplitScorer {
            dataset,
            scenes,
            split,
            data,
            profile: opts.profile,
            build: opts.build,
            kept,
            ids: data.episodes.iter().map(|e| &e.id).collect(),
            built: None,
        })
    }

    /// Builds the records of every kept episode once, for every later [`SplitScorer::score`]
    /// whose trajectories cover them all. A build that fails is not kept: each score then
    /// builds what it scores and returns the error where [`score_split`] does.
    pub fn with_records(mut self) -> Self {
        self.built = Built::new(self.dataset, self.scenes, &self.kept, &self.build).ok();
        self
    }

    /// Whether the records of every kept episode are made (`with_records`, and their build
    /// succeeded).
    pub fn has_records(&self) -> bool {
        self.built.is_some()
    }

    /// Scores `trajs` as `method`: [`score_split`] on this split with `opts`. Options with
    /// another profile or build configuration than this scorer's are scored afresh (the build
    /// compared bit for bit, so a NaN radius is the same radius).
    pub fn score(
        &self,
        trajs: &TrajectorySet,
        method: &str,
        opts: &ScoreOptions,
    ) -> Result<ScoreFile, ScoreError> {
        // Every field by name: a field added to BuildConfig stops this from compiling.
        let same_build = |a: &BuildConfig, b: &BuildConfig| {
            let BuildConfig {
                seed,
                pool_cap,
                pool_nearest,
                max_hard_distractors,
                zone_radius_m,
            } = *a;
            seed == b.seed
                && pool_cap == b.pool_cap
                && pool_nearest == b.pool_nearest
                && max_hard_distractors == b.max_hard_distractors
                && zone_radius_m.to_bits() == b.zone_radius_m.to_bits()
        };
        if opts.profile != self.profile || !same_build(&opts.build, &self.build) {
            return SplitScorer::new(self.dataset, self.scenes, self.split, opts)?
                .score_kept(trajs, method, opts);
        }
        self.score_kept(trajs, method, opts)
    }

    /// [`SplitScorer::score`] of several trajectory sets side by side (each `(trajectories,
    /// method, options)`), the files in the order given and the first error in that order,
    /// as when they are scored one after the other.
    pub fn score_each(
        &self,
        jobs: &[(&TrajectorySet, &str, ScoreOptions)],
    ) -> Result<Vec<ScoreFile>, ScoreError> {
        jobs.par_iter()
            .map(|(t, method, opts)| self.score(t, method, opts))
            .collect::<Vec<_>>()
            .into_iter()
            .collect()
    }

    /// The score with this scorer's profile and build configuration (`opts` has them).
    fn score_kept(
        &self,
        trajs: &TrajectorySet,
        method: &str,
        opts: &ScoreOptions,
    ) -> Result<ScoreFile, ScoreError> {
        let (dataset, scenes, split, data) = (self.dataset, self.scenes, self.split, self.data);
        let profile_filtered = data.episodes.len() - self.kept.len();
        let all: &[crate::model::Episode] = &self.kept;
        let missing: Vec<&crate::model::Episode> = all
            .iter()
            .filter(|e| !trajs.by_episode.contains_key(&e.id))
            .collect();
        if let Some(first) = missing.first()
            && !opts.allow_missing
        {
            return Err(ScoreError::Missing {
                split,
                count: missing.len(),
                total: all.len(),
                first: first.id.to_string(),
                path: trajs.source.clone(),
            });
        }
        let extra = trajs
            .by_episode
            .keys()
            .filter(|k| !self.ids.contains(k))
            .count();
        let fresh;
        let built = match &self.built {
            // Every kept episode has a trajectory: the records made once serve.
            Some(b) if missing.is_empty() => b,
            _ => {
                // Usually every episode has a trajectory: borrow the split instead of copying it.
                let scored: std::borrow::Cow<'_, [crate::model::Episode]> = if missing.is_empty() {
                    std::borrow::Cow::Borrowed(all)
                } else {
                    all.iter()
                        .filter(|e| trajs.by_episode.contains_key(&e.id))
                        .cloned()
                        .collect::<Vec<_>>()
                        .into()
                };
                if scored.is_empty() && !all.is_empty() {
                    return Err(ScoreError::NothingToScore {
                        split,
                        path: trajs.source.clone(),
                    });
                }
                fresh = Built::new(dataset, scenes, &scored, &self.build)?;
                &fresh
            }
        };
        let episodes: Vec<EpisodeMetrics> = built
            .records
            .par_iter()
            .map(|rec| {
                // Both lookups succeed: records were built from episodes with trajectories,
                // and `build_split` found each record's scene.
                let scene = &scenes.scenes[&rec.map_name];
                let traj = &trajs.by_episode[&rec.episode_id];
                let mut m = score_episode(opts.profile, opts.association, rec, scene, traj);
                // A map the dataset lacks (scenes prepared elsewhere): nothing is seen.
                m.set_visible(
                    built
                        .perception
                        .get(rec.map_name.as_str())
                        .is_some_and(|p| stop_visible(rec, p, traj)),
                );
                m
            })
            .collect();
        if let Some((m, field)) = episodes
            .iter()
            .find_map(|m| m.first_non_finite().map(|f| (m, f)))
        {
            return Err(ScoreError::NonFinite {
                episode: m.episode_id.to_string(),
                field,
                path: trajs.source.clone(),
            });
        }
        Ok(ScoreFile {
            meta: ScoreMeta {
                tool: "raco-cli".into(),
                version: env!("CARGO_PKG_VERSION").into(),
                profile: opts.profile,
                split,
                method: method.to_string(),
                data: dataset.source.clone(),
                data_hash: dataset.data_hash.clone(),
                trajectories: trajs.source.clone(),
                trajectory_format: trajs.format.to_string(),
                build: opts.build,
                bootstrap: opts.bootstrap,
                association: opts.association,
                association_rule: opts.association.description().into(),
                conventions: opts.profile.conventions(),
                records_read: data.records_read,
                marker_filtered: data.marker_filtered,
                bad_records_skipped: data.issues.len(),
                episodes_evaluated: episodes.len(),
                missing_trajectories: missing.len(),
                extra_trajectories: extra,
                profile_filtered,
                goal_position_mismatches: built.goal_position_mismatches,
                selection: None,
            },
            aggregate: aggregate(&episodes, opts.bootstrap),
            per_type: per_type(&episodes),
            episodes,
        })
    }
}

/// The perception model of every map the records are on, each built once (in parallel).
fn perception_scenes<'a>(
    dataset: &'a Dataset,
    records: &[crate::lguvi::LguviRecord],
) -> BTreeMap<&'a str, PerceptionScene> {
    let maps: std::collections::BTreeSet<&str> =
        records.iter().map(|r| r.map_name.as_str()).collect();
    let maps: Vec<&str> = maps.into_iter().collect();
    // Keyed by the dataset's own map names, so the scenes outlive the records.
    maps.par_iter()
        .filter_map(|&m| {
            let (name, scene) = dataset.scenes.get_key_value(m)?;
            Some((name.as_str(), PerceptionScene::new(scene)))
        })
        .collect::<Vec<_>>()
        .into_iter()
        .collect()
}

/// Actions of an episode's teacher rollout as CityNav counts them for its 500-action filter: one
/// move per step between the recorded human poses, then STOP — as many as the poses.
pub fn teacher_steps(e: &crate::model::Episode) -> usize {
    e.trajectory.len()
}
