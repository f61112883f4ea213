//! `raco_py.Dataset`: a loaded CityNav/CityRefer dataset (a directory in the real layout, or
//! the embedded generator in memory), its LG-UVI records, Table 1 and the scorer.
//!
//! This is the evaluation side: episodes carry their ground truth here. The runtime
//! ([`crate::runtime`]) sees only the observable fields.

use std::collections::BTreeMap;
use std::path::PathBuf;

use lguvi_core::lguvi::{BuildConfig, PreparedScenes, build_split};
use lguvi_core::loader::{BadRecordPolicy, LoadOptions, load_dataset};
use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::{Dataset, Episode, EpisodeId, Split};
use lguvi_core::score::{ScoreFile, ScoreOptions, score_split};
use lguvi_core::source::{DirSource, FileSource, paths};
use lguvi_core::stats::Bootstrap;
use lguvi_core::summary::{split_stats, table1};
use lguvi_core::synth::{SynthConfig, generate};
use lguvi_core::trajectories::{MethodTrajectory, TrajectorySet, load_trajectories, teacher};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use raco_runtime::view::{AppearanceTable, load_appearance, runtime_key};
use raco_runtime::world::{AttributeTable, load_world_files};
use serde::Serialize;

use crate::convert::{points_array, to_py, trajectory_points_yaw};
use crate::error::{Error, Result};

/// A split name as the library knows it.
pub fn parse_split(s: &str) -> Result<Split> {
    Split::parse(s).ok_or_else(|| {
        Error::input(format!(
            "unknown split `{s}` (train_seen, val_seen, val_unseen, test_unseen)"
        ))
    })
}

fn parse_profile(s: &str) -> Result<Profile> {
    Profile::parse(s).ok_or_else(|| {
        Error::input(format!(
            "unknown profile `{s}` (hett_2d, citynav_mgp, citynav_vlnce, diagnostic_3d)"
        ))
    })
}

/// A loaded dataset with what the runtime needs from its files (appearance vectors, the
/// simulated world's attributes), read once at load.
///
/// ```python
/// >>> import raco_py
/// >>> ds = raco_py.Dataset.embedded(seed=0, scale=0.03)
/// >>> ds
/// Dataset(embedded(seed=0, scale=0.03), train_seen=656, val_seen=74, val_unseen=81, test_unseen=158)
/// >>> ds.accounting()["val_seen"]
/// {'bad_records_skipped': 0, 'episodes': 74, 'marker_filtered': 2, 'records_read': 76}
///
/// ```
#[pyclass(name = "Dataset", module = "raco_py", frozen)]
pub struct PyDataset {
    pub ds: Dataset,
    pub scenes: PreparedScenes,
    pub appearance: Option<AppearanceTable>,
    pub world_files: Option<(AttributeTable, u64)>,
}

impl PyDataset {
    fn from_source(ds: Dataset, src: &dyn FileSource) -> Result<PyDataset> {
        let appearance = load_appearance(src)?;
        let world_files = load_world_files(src)?;
        let scenes = PreparedScenes::new(&ds);
        Ok(PyDataset {
            ds,
            scenes,
            appearance,
            world_files,
        })
    }

    /// The episodes of a loaded split.
    pub fn split_episodes(&self, split: &str) -> Result<(Split, &[Episode])> {
        let s = parse_split(split)?;
        let eps = self.ds.splits.get(&s).ok_or_else(|| {
            Error::input(format!(
                "split {s} is not in the dataset ({})",
                self.ds.source
            ))
        })?;
        Ok((s, eps.episodes.as_slice()))
    }

    pub fn score_file(
        &self,
        split: Split,
        trajs: &TrajectorySet,
        method: &str,
        opts: &ScoreOptions,
    ) -> Result<ScoreFile> {
        let mut f = score_split(&self.ds, &self.scenes, split, trajs, method, opts)?;
        f.meta.tool = "raco_py".into();
        Ok(f)
    }
}

fn build_config(pool_seed: u64, max_hard_distractors: usize) -> BuildConfig {
    BuildConfig {
        seed: pool_seed,
        max_hard_distractors,
        ..BuildConfig::default()
    }
}

#[derive(Serialize)]
struct Accounting {
    records_read: usize,
    marker_filtered: usize,
    bad_records_skipped: usize,
    episodes: usize,
}

/// The dict of one episode (ground truth included: this is the evaluation side).
fn episode_dict<'py>(py: Python<'py>, e: &Episode) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("episode_id", e.id.to_string())?;
    d.set_item("key", runtime_key(e))?;
    d.set_item("split", e.split.as_str())?;
    d.set_item("map_name", &e.id.map_name)?;
    d.set_item("object_id", e.id.object_id)?;
    d.set_item("desc_id", e.id.desc_id)?;
    d.set_item("record_index", e.record_index)?;
    d.set_item("instruction", &e.instruction)?;
    d.set_item("start_xyz", e.start_pose().xyz.to_vec())?;
    d.set_item("start_yaw_rad", e.start_pose().yaw_rad)?;
    d.set_item("target_xyz", e.target_position.to_vec())?;
    d.set_item("dist_marker_to_target_m", e.dist_marker_to_target)?;
    Ok(d)
}

/// An episode key: the tuple repr string, or a (map_name, object_id, desc_id) tuple.
fn episode_key(k: &Bound<'_, PyAny>) -> Result<EpisodeId> {
    if let Ok(s) = k.cast::<PyString>() {
        let s = s.to_str()?;
        return EpisodeId::parse_tuple_repr(s)
            .ok_or_else(|| Error::input(format!("not an episode tuple repr: {s:?}")));
    }
    if let Ok(t) = k.cast::<PyTuple>()
        && let Ok((map_name, object_id, desc_id)) = t.extract::<(String, i64, i64)>()
    {
        return Ok(EpisodeId {
            map_name,
            object_id,
            desc_id,
        });
    }
    Err(Error::input(format!(
        "trajectory key {}: expected an episode tuple repr string or a (map_name, object_id, desc_id) tuple",
        k.repr().map(|r| r.to_string()).unwrap_or_default()
    )))
}

/// An optional finite number of a trajectory entry (`None` when absent or None).
fn optional_finite(entry: &Bound<'_, PyDict>, key: &str, what: &str) -> Result<Option<f64>> {
    match entry.get_item(key)? {
        Some(v) if !v.is_none() => match v.extract::<f64>() {
            Ok(x) if x.is_finite() => Ok(Some(x)),
            _ => Err(Error::input(format!(
                "{what}, field `{key}`: expected a finite number or None"
            ))),
        },
        _ => Ok(None),
    }
}

/// The fields of a trajectory entry (`score`'s dict form and its list form alike).
const ENTRY_FIELDS: [&str; 7] = [
    "trajectory",
    "predicted_object_id",
    "stage_boundaries",
    "action_ends",
    "stop_yaw_rad",
    "stop_camera_z",
    "extra",
];

/// The other fields of a `Runtime.run()` dict (`episode_id` and the run's decisions): an entry
/// of `score`'s list form may carry them, and scoring reads none of them. The serialised fields
/// of `raco_runtime::runner::EpisodeRun`: one added there and not here makes `score(run())`
/// refuse it, which `test_score_of_run_output_equals_evaluate_and_the_dict_form` catches.
const RUN_FIELDS: [&str; 14] = [
    "episode_id",
    "key",
    "cue",
    "g0",
    "stage1_goal",
    "pre_anchor_id",
    "boundary_anchor_id",
    "pre",
    "boundary",
    "terminal",
    "handoff",
    "claim",
    "actions_used",
    "path_length_m",
];

/// One trajectory entry: `{"trajectory": points, "predicted_object_id": id?, ...}` (fields
/// [`ENTRY_FIELDS`], and `also` besides); `what` names the entry in errors.
fn entry_trajectory(
    entry: &Bound<'_, PyDict>,
    what: &str,
    also: &[&str],
) -> Result<MethodTrajectory> {
    for key in entry.keys() {
        let key: String = key.extract().unwrap_or_default();
        if !ENTRY_FIELDS.contains(&key.as_str()) && !also.contains(&key.as_str()) {
            let others = if also.is_empty() {
                ""
            } else {
                ", or a field of a Runtime.run() dict"
            };
            return Err(Error::input(format!(
                "{what}: unknown field `{key}` ({}{others})",
                ENTRY_FIELDS.join(", ")
            )));
        }
    }
    let t = entry
        .get_item("trajectory")?
        .ok_or_else(|| Error::input(format!("{what}: missing field `trajectory`")))?;
    let predicted = match entry.get_item("predicted_object_id")? {
        Some(p) if !p.is_none() => Some(p.extract::<i64>().map_err(|_| {
            Error::input(format!(
                "{what}, field `predicted_object_id`: expected an integer or None"
            ))
        })?),
        _ => None,
    };
    let indices = |field: &str| -> Result<Vec<usize>> {
        match entry.get_item(field)? {
            Some(s) if !s.is_none() => s.extract::<Vec<usize>>().map_err(|_| {
                Error::input(format!(
                    "{what}, field `{field}`: expected a list of indices"
                ))
            }),
            _ => Ok(Vec::new()),
        }
    };
    let stages = indices("stage_boundaries")?;
    let ends = indices("action_ends")?;
    let (points, yaw) = trajectory_points_yaw(&t, what)?;
    let stop_yaw_rad = optional_finite(entry, "stop_yaw_rad", what)?.or(yaw);
    let stop_camera_z = optional_finite(entry, "stop_camera_z", what)?;
    checked(
        what,
        MethodTrajectory {
            points,
            predicted_object_id: predicted,
            stage_boundaries: stages,
            action_ends: ends,
            stop_yaw_rad,
            stop_camera_z,
        },
    )
}

/// `t` once its `action_ends` fit its points.
fn checked(what: &str, t: MethodTrajectory) -> Result<MethodTrajectory> {
    lguvi_core::trajectories::check_action_ends(&t.action_ends, t.points.len())
        .map_err(|(f, r)| Error::input(format!("{what}, field `{f}`: {r}")))?;
    Ok(t)
}

/// `{episode: {"trajectory": points, "predicted_object_id": id?, "stage_boundaries": [...]?}}`,
/// or `{episode: points}`.
fn trajectories_from_dict(d: &Bound<'_, PyDict>) -> Result<TrajectorySet> {
    let mut set = TrajectorySet {
        format: "python",
        source: "python dict".into(),
        ..TrajectorySet::default()
    };
    for (k, v) in d.iter() {
        let id = episode_key(&k)?;
        let what = format!("trajectory of episode {id}");
        let traj = if let Ok(entry) = v.cast::<PyDict>() {
            entry_trajectory(entry, &what, &[])?
        } else {
            let (points, yaw) = trajectory_points_yaw(&v, &what)?;
            checked(
                &what,
                MethodTrajectory {
                    points,
                    predicted_object_id: None,
                    stage_boundaries: Vec::new(),
                    action_ends: Vec::new(),
                    stop_yaw_rad: yaw,
                    stop_camera_z: None,
                },
            )?
        };
        if set.by_episode.insert(id.clone(), traj).is_some() {
            return Err(Error::input(format!(
                "duplicate trajectory for episode {id}"
            )));
        }
    }
    Ok(set)
}

/// `[{"episode_id": id, "trajectory": points, ...}, ...]`: what `Runtime.run()` returns (its
/// other fields are allowed and not read), or any list of such entries. Errors name the entry
/// by its index and episode.
fn trajectories_from_list(l: &Bound<'_, PyList>) -> Result<TrajectorySet> {
    let mut set = TrajectorySet {
        format: "python",
        source: "python list".into(),
        ..TrajectorySet::default()
    };
    let mut first_at: BTreeMap<EpisodeId, usize> = BTreeMap::new();
    for (i, item) in l.iter().enumerate() {
        let entry = item.cast::<PyDict>().map_err(|_| {
            Error::input(format!(
                "trajectories[{i}]: expected a dict with `episode_id` and `trajectory` (a Runtime.run() entry), got {}",
                item.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
        let key = entry.get_item("episode_id")?.ok_or_else(|| {
            Error::input(format!("trajectories[{i}]: missing field `episode_id`"))
        })?;
        let id = episode_key(&key).map_err(|e| match e {
            Error::Input(m) => Error::input(format!("trajectories[{i}], field `episode_id`: {m}")),
            other => other,
        })?;
        let what = format!("trajectories[{i}] (episode {id})");
        let traj = entry_trajectory(entry, &what, &RUN_FIELDS)?;
        if let Some(j) = first_at.get(&id) {
            return Err(Error::input(format!(
                "{what}: duplicate trajectory for episode {id} (also trajectories[{j}])"
            )));
        }
        first_at.insert(id.clone(), i);
        set.by_episode.insert(id, traj);
    }
    Ok(set)
}

#[pymethods]
impl PyDataset {
    /// The embedded synthetic dataset, generated in memory (the real layout, same loader).
    ///
    /// ```python
    /// >>> raco_py.Dataset.embedded().source  # the defaults, as the signature says
    /// 'embedded(seed=0, scale=0.1)'
    /// >>> raco_py.Dataset.embedded(scale=0.03).splits
    /// ['train_seen', 'val_seen', 'val_unseen', 'test_unseen']
    ///
    /// ```
    #[staticmethod]
    #[pyo3(signature = (seed = lguvi_core::synth::DEFAULT_SEED, scale = lguvi_core::synth::DEFAULT_SCALE), text_signature = "(seed=0, scale=0.1)")]
    fn embedded(py: Python<'_>, seed: u64, scale: f64) -> Result<PyDataset> {
        py.detach(|| {
            let src = generate(&SynthConfig { seed, scale })?;
            let ds = load_dataset(&src, &LoadOptions::default())?;
            PyDataset::from_source(ds, &src)
        })
    }

    /// A dataset directory in the CityNav/CityRefer layout; only the split files present
    /// are loaded. A malformed record raises `InputError` naming file, record and field,
    /// unless `skip_bad_records` (then it is listed in `issues`).
    ///
    /// ```python
    /// >>> raco_py.Dataset.load("no/such/dir")
    /// Traceback (most recent call last):
    ///     ...
    /// raco_py.InputError: dataset directory does not exist: no/such/dir
    ///
    /// ```
    #[staticmethod]
    #[pyo3(signature = (path, skip_bad_records = false, marker_filter = true, legacy_instruction = false))]
    fn load(
        py: Python<'_>,
        path: PathBuf,
        skip_bad_records: bool,
        marker_filter: bool,
        legacy_instruction: bool,
    ) -> Result<PyDataset> {
        py.detach(|| {
            if !path.is_dir() {
                return Err(Error::input(format!(
                    "dataset directory does not exist: {}",
                    path.display()
                )));
            }
            let present: Vec<Split> = Split::ALL
                .into_iter()
                .filter(|s| path.join(paths::split_file(*s)).is_file())
                .collect();
            if present.is_empty() {
                return Err(Error::input(format!(
                    "no split file (citynav/citynav_{{split}}.json) in the dataset: {}",
                    path.display()
                )));
            }
            let src = DirSource::new(&path);
            let opts = LoadOptions {
                on_bad_record: if skip_bad_records {
                    BadRecordPolicy::Skip
                } else {
                    BadRecordPolicy::Refuse
                },
                marker_filter,
                legacy_instruction,
                splits: present,
                ..LoadOptions::default()
            };
            let ds = load_dataset(&src, &opts)?;
            PyDataset::from_source(ds, &src)
        })
    }

    /// Where the dataset came from: a directory, or `embedded(seed=…, scale=…)`.
    #[getter]
    fn source(&self) -> &str {
        &self.ds.source
    }

    /// sha256 of the dataset files read (recorded in every result).
    #[getter]
    fn data_hash(&self) -> &str {
        &self.ds.data_hash
    }

    /// The loaded splits, in the library's order.
    #[getter]
    fn splits(&self) -> Vec<&'static str> {
        self.ds.splits.keys().map(|s| s.as_str()).collect()
    }

    /// Map names of the scenes.
    #[getter]
    fn maps(&self) -> Vec<String> {
        self.ds.scenes.keys().cloned().collect()
    }

    /// Skipped bad records (only with `skip_bad_records=True`), one line each.
    #[getter]
    fn issues(&self) -> Vec<String> {
        self.ds
            .object_issues
            .iter()
            .chain(self.ds.splits.values().flat_map(|s| s.issues.iter()))
            .map(ToString::to_string)
            .collect()
    }

    /// Per split: records read, marker-filtered, bad records skipped, episodes evaluated.
    fn accounting<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyAny>> {
        let a: BTreeMap<&str, Accounting> = self
            .ds
            .splits
            .iter()
            .map(|(s, d)| {
                (
                    s.as_str(),
                    Accounting {
                        records_read: d.records_read,
                        marker_filtered: d.marker_filtered,
                        bad_records_skipped: d.issues.len(),
                        episodes: d.episodes.len(),
                    },
                )
            })
            .collect();
        to_py(py, &a)
    }

    /// The episodes of a split in split-file order, ground truth included.
    fn episodes<'py>(&self, py: Python<'py>, split: &str) -> Result<Vec<Bound<'py, PyDict>>> {
        let (_, eps) = self.split_episodes(split)?;
        Ok(eps
            .iter()
            .map(|e| episode_dict(py, e))
            .collect::<PyResult<Vec<_>>>()?)
    }

    /// The paper's Table 1: one dict per split (or the plain-text table with `text=True`).
    ///
    /// ```python
    /// >>> ds = raco_py.Dataset.embedded(scale=0.03)
    /// >>> print(ds.table1(text=True).splitlines()[2])
    /// Val Seen            74        32      37       4        1       29.81            14.61  center / contour
    ///
    /// ```
    #[pyo3(signature = (pool_seed = 0, max_hard_distractors = 15, text = false))]
    fn table1<'py>(
        &self,
        py: Python<'py>,
        pool_seed: u64,
        max_hard_distractors: usize,
        text: bool,
    ) -> Result<Bound<'py, PyAny>> {
        let cfg = build_config(pool_seed, max_hard_distractors);
        let rows = py.detach(|| -> Result<Vec<_>> {
            let mut rows = Vec::new();
            for (split, sd) in &self.ds.splits {
                rows.push(split_stats(
                    *split,
                    &build_split(&self.scenes, &sd.episodes, &cfg, false)?,
                ));
            }
            Ok(rows)
        })?;
        if text {
            Ok(PyString::new(py, &table1(&rows)).into_any())
        } else {
            to_py(py, &rows)
        }
    }

    /// The LG-UVI records of a split (the lines of `lguvi_{split}.jsonl`), as dicts.
    #[pyo3(signature = (split, pool_seed = 0, max_hard_distractors = 15, zone_geometry = true))]
    fn lguvi_records<'py>(
        &self,
        py: Python<'py>,
        split: &str,
        pool_seed: u64,
        max_hard_distractors: usize,
        zone_geometry: bool,
    ) -> Result<Bound<'py, PyAny>> {
        let (_, eps) = self.split_episodes(split)?;
        let cfg = build_config(pool_seed, max_hard_distractors);
        let records = py.detach(|| build_split(&self.scenes, eps, &cfg, zone_geometry))?;
        to_py(py, &records)
    }

    /// The dataset's human (teacher) flights in the form `score` takes: the marker appended
    /// as the last point, and the camera the Visible diagnostic places there (the last
    /// recorded pose's yaw, `stop_yaw_rad`, and altitude, `stop_camera_z`).
    ///
    /// ```python
    /// >>> teacher = raco_py.Dataset.embedded(scale=0.03).teacher_trajectories("val_seen")
    /// >>> entry = teacher["('cambridge_block_9', 260, 0)"]
    /// >>> entry["trajectory"].shape[1], entry["predicted_object_id"]  # a human names no object
    /// (3, None)
    /// >>> bool(entry["stop_camera_z"] > entry["trajectory"][-1, 2])  # above the marker
    /// True
    ///
    /// ```
    fn teacher_trajectories<'py>(
        &self,
        py: Python<'py>,
        split: &str,
    ) -> Result<Bound<'py, PyDict>> {
        let (_, eps) = self.split_episodes(split)?;
        let set = teacher(eps);
        let d = PyDict::new(py);
        for (id, t) in &set.by_episode {
            let entry = PyDict::new(py);
            entry.set_item("trajectory", points_array(py, &t.points)?)?;
            entry.set_item("predicted_object_id", t.predicted_object_id)?;
            // The camera of the Visible diagnostic: the last recorded pose's yaw, and its
            // altitude above the annotator's marker (x_T is the marker, not a UAV pose).
            entry.set_item("stop_yaw_rad", t.stop_yaw_rad)?;
            entry.set_item("stop_camera_z", t.stop_camera_z)?;
            d.set_item(id.to_string(), entry)?;
        }
        Ok(d)
    }

    /// Scores a method on a split. `trajectories` is one of
    /// - a dict keyed by episode id (tuple repr string or tuple) whose values are
    ///   `{"trajectory": (n, 3) array or list of points, "predicted_object_id": int | None,
    ///   "stage_boundaries", "action_ends": [int], "stop_yaw_rad", "stop_camera_z" (optional)}`
    ///   or the points alone;
    /// - a list of such entries that also carry `"episode_id"`: what `Runtime.run()` returns
    ///   can be passed as it is (its other fields are allowed and not read), and scores as
    ///   `Runtime.evaluate` scores the same runs;
    /// - a path to a native JSONL or CityNav result JSON file.
    ///
    /// `association` is `"claim"` (the method's predicted_object_id where given; the paper's
    /// protocol) or `"rule"` (the post-hoc same-type rule for every episode). Returns the
    /// result file (meta, aggregate, per_type, episodes) as a dict. Units: `aggregate` and
    /// `per_type` hold means over episodes, rates as fractions in [0, 1] (not percent) and
    /// `NE` in metres; each episode record has the same metrics under lower-case keys
    /// (`NE` → `ne_m`, `Zone-SR` → `zone`, the others lower-cased: `sr`, `osr`, `spl`, `osa`,
    /// `isr`, `fvr`, `visible`, `visr`), booleans for the 0/1 ones
    /// (`raco_py.frames.METRIC_KEYS`). `raco_py.to_pandas(r)` / `to_arrow(r)` give one row per
    /// episode.
    ///
    /// ```python
    /// >>> ds = raco_py.Dataset.embedded(scale=0.03)
    /// >>> mine = {e["episode_id"]: [e["start_xyz"], e["target_xyz"]] for e in ds.episodes("val_seen")}
    /// >>> r = ds.score("val_seen", mine, method="straight-to-target", bootstrap=100)
    /// >>> sorted(r["aggregate"])
    /// ['FVR', 'ISR', 'NE', 'OSA', 'OSR', 'SPL', 'SR', 'VISR', 'Visible', 'Zone-SR']
    /// >>> r["aggregate"]["SR"]["mean"], r["meta"]["method"]  # a fraction: 1.0 is 100 %
    /// (1.0, 'straight-to-target')
    /// >>> ep = r["episodes"][0]
    /// >>> ep["episode_id"], ep["sr"], ep["ne_m"]
    /// ("('cambridge_block_9', 260, 0)", True, 0.0)
    ///
    /// ```
    #[pyo3(signature = (split, trajectories, method = None, profile = "hett_2d", bootstrap = 1000, bootstrap_seed = 0, allow_missing = false, pool_seed = 0, max_hard_distractors = 15, association = "claim"))]
    #[allow(clippy::too_many_arguments)]
    fn score<'py>(
        &self,
        py: Python<'py>,
        split: &str,
        trajectories: &Bound<'py, PyAny>,
        method: Option<String>,
        profile: &str,
        bootstrap: usize,
        bootstrap_seed: u64,
        allow_missing: bool,
        pool_seed: u64,
        max_hard_distractors: usize,
        association: &str,
    ) -> Result<Bound<'py, PyAny>> {
        let (s, _) = self.split_episodes(split)?;
        let profile = parse_profile(profile)?;
        let association = Association::parse(association).ok_or_else(|| {
            Error::input(format!("unknown association `{association}` (claim, rule)"))
        })?;
        let (set, default_method) = if let Ok(d) = trajectories.cast::<PyDict>() {
            (trajectories_from_dict(d)?, "python".to_string())
        } else if let Ok(l) = trajectories.cast::<PyList>() {
            (trajectories_from_list(l)?, "python".to_string())
        } else if let Ok(p) = trajectories.extract::<PathBuf>() {
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "method".into());
            (py.detach(|| load_trajectories(&p))?, name)
        } else {
            return Err(Error::input(
                "trajectories: expected a dict {episode_id: {\"trajectory\": points, ...}}, a list of Runtime.run() dicts [{\"episode_id\": id, \"trajectory\": points, ...}], or a path to a trajectory file",
            ));
        };
        let opts = ScoreOptions {
            profile,
            build: build_config(pool_seed, max_hard_distractors),
            bootstrap: Bootstrap {
                samples: bootstrap.max(1),
                seed: bootstrap_seed,
            },
            allow_missing,
            association,
        };
        let method = method.unwrap_or(default_method);
        let f = py.detach(|| self.score_file(s, &set, &method, &opts))?;
        to_py(py, &f)
    }

    fn __repr__(&self) -> String {
        let counts: Vec<String> = self
            .ds
            .splits
            .iter()
            .map(|(s, d)| format!("{s}={}", d.episodes.len()))
            .collect();
        format!("Dataset({}, {})", self.ds.source, counts.join(", "))
    }
}
