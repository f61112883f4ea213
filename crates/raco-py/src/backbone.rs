//! The backbone protocol: any Python object (a PyTorch policy, a scripted baseline) can stand
//! behind `raco_runtime::backbone::Backbone` and drive the executor.
//!
//! The object has
//! - `coarse_goal(episode: dict, scene: SceneInfo) -> dict | [x, y(, z)]`: the coarse goal g0,
//!   either as `{"coarse_goal": [x, y, z], "object_scores": [(id, score), ...] | {id: score}}`
//!   or as the point alone (z defaults to the map's flight altitude);
//! - `stage2_action(episode: dict, state: dict) -> None | [x, y]`: `None` stops, a point is one
//!   coarse step (up to 10 primitives) toward it;
//! - optionally `text_feature(episode: dict) -> list[float] | None`, in the map's image-feature
//!   space (its length must be the map's `image_dim`), and a `name` attribute;
//! - optionally, for a model that runs faster on batches (a GPU policy),
//!   `coarse_goal_batch(episodes: list[dict], scenes: list[SceneInfo]) -> list` and
//!   `stage2_action_batch(episodes: list[dict], states: list[dict]) -> list`: one result per
//!   input, in order, each what the single-episode method would return. With either, the runtime
//!   asks for a chunk's coarse goals in one call and flies the chunk's Stage 2 in lock step (one
//!   call per step over the episodes still flying; the method not defined is called per episode,
//!   in that lock-step order). A batch holds up to the object's `batch_size` episodes (default
//!   32). Each episode must get what a call of its own would: the runs may not depend on the
//!   batch. With several episodes failing in one lock-step run, the error raised is the first in
//!   time, which may be another episode's than an unbatched run would name.
//!
//! `episode` holds only what the agent is told: `key`, `map_name`, `instruction`, `start_xyz`,
//! `start_yaw_rad`. `state` holds `position` [x, y, z], `yaw_rad`, `handoff` [x, y] and
//! `handoff_yaw_rad` (where Stage 2 began, and the heading there),
//! `coarse_goal` [x, y, z] (the goal in force: Stage 1's after any pre-stage correction, or the
//! boundary anchor after a boundary replan), `step`
//! (Stage-2 actions taken so far), `actions_left`, and `trajectory` (an (n, 3) float64 array of
//! the poses so far).
//!
//! Each call attaches to the interpreter (takes the GIL) for its duration. Runs with a Python
//! backbone are serial, in episode order (one episode start to finish, or with a batch method
//! one chunk of episodes in lock step), so a stateful policy sees a deterministic sequence of
//! calls. A Python exception stops the run; the bindings raise `RacoError` naming the backbone
//! and the exception, with the exception as `__cause__` (a `KeyboardInterrupt` passes through
//! as itself).

use std::collections::HashMap;
use std::sync::Mutex;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use raco_runtime::backbone::{Backbone, BackboneError, CoarseOutput, Stage2Action, Stage2Context};
use raco_runtime::view::{RuntimeEpisode, SceneView};

use crate::convert::points_array;
use crate::error::{Error, Result};

/// The map of one scene as a backbone (or any caller) sees it: target-agnostic objects with
/// their category, geometry and image feature.
///
/// ```python
/// >>> rt = raco_py.Runtime(raco_py.Dataset.embedded(scale=0.03))
/// >>> scene = rt.scene("birmingham_block_0")
/// >>> i = scene.index_of(int(scene.ids[0]))
/// >>> i, scene.categories[i] in ("Building", "Car", "Ground", "Parking"), scene.references.shape
/// (0, True, (83, 2))
///
/// ```
#[pyclass(name = "SceneInfo", module = "raco_py", frozen)]
pub struct SceneInfo {
    view: SceneView,
    image_dim: usize,
}

impl SceneInfo {
    pub fn new(view: SceneView) -> SceneInfo {
        let image_dim = view
            .objects
            .iter()
            .find_map(|o| o.appearance.as_ref().map(Vec::len))
            .unwrap_or(0);
        SceneInfo { view, image_dim }
    }
}

fn flat_array<'py, const N: usize>(
    py: Python<'py>,
    rows: impl Iterator<Item = [f64; N]>,
) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = rows.flatten().collect();
    let n = flat.len() / N;
    Ok(PyArray1::from_vec(py, flat).reshape([n, N])?.into_any())
}

#[pymethods]
impl SceneInfo {
    #[getter]
    fn map_name(&self) -> &str {
        &self.view.map_name
    }

    /// Flight altitude of the map (ground level + 50 m), metres.
    #[getter]
    fn flight_z(&self) -> f64 {
        self.view.flight_z
    }

    /// Length of the image features (0 when the dataset has none).
    #[getter]
    fn image_dim(&self) -> usize {
        self.image_dim
    }

    fn __len__(&self) -> usize {
        self.view.objects.len()
    }

    /// Object ids, ascending (int64, (n,)).
    #[getter]
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        PyArray1::from_vec(py, self.view.objects.iter().map(|o| o.id).collect())
    }

    /// Categories: "Building", "Car", "Ground" or "Parking".
    #[getter]
    fn categories(&self) -> Vec<&'static str> {
        self.view
            .objects
            .iter()
            .map(|o| o.object_type.as_str())
            .collect()
    }

    /// Object names (empty for unnamed objects).
    #[getter]
    fn names(&self) -> Vec<String> {
        self.view.objects.iter().map(|o| o.name.clone()).collect()
    }

    /// Centres (float64, (n, 3)).
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        flat_array(py, self.view.objects.iter().map(|o| o.position))
    }

    /// Box dimensions (float64, (n, 3)).
    #[getter]
    fn dimensions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        flat_array(py, self.view.objects.iter().map(|o| o.dimension))
    }

    /// Reference points p(a) (float64, (n, 2)).
    #[getter]
    fn references<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        flat_array(py, self.view.objects.iter().map(|o| o.reference))
    }

    /// Image features (float32, (n, image_dim)), or None when the dataset has none.
    #[getter]
    fn appearance<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        if self.image_dim == 0 {
            return Ok(None);
        }
        let d = self.image_dim;
        let mut flat = Vec::with_capacity(self.view.objects.len() * d);
        for o in &self.view.objects {
            match &o.appearance {
                Some(a) if a.len() == d => flat.extend_from_slice(a),
                _ => flat.extend(std::iter::repeat_n(0.0f32, d)),
            }
        }
        let n = self.view.objects.len();
        Ok(Some(
            PyArray1::from_vec(py, flat).reshape([n, d])?.into_any(),
        ))
    }

    /// Row of an object id, or None.
    fn index_of(&self, object_id: i64) -> Option<usize> {
        self.view.index_of(object_id)
    }

    /// Every object as a dict (id, category, name, position, dimension, reference, area_m2,
    /// footprint: the repaired contour for region types, else None).
    fn objects<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let rows = self
            .view
            .objects
            .iter()
            .map(|o| {
                let d = PyDict::new(py);
                d.set_item("id", o.id)?;
                d.set_item("category", o.object_type.as_str())?;
                d.set_item("name", &o.name)?;
                d.set_item("position", o.position.to_vec())?;
                d.set_item("dimension", o.dimension.to_vec())?;
                d.set_item("reference", o.reference.to_vec())?;
                d.set_item("area_m2", o.area_m2)?;
                d.set_item(
                    "footprint",
                    o.ring
                        .as_ref()
                        .map(|r| r.points.iter().map(|p| p.to_vec()).collect::<Vec<_>>()),
                )?;
                Ok(d)
            })
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, rows)
    }

    fn __repr__(&self) -> String {
        format!(
            "SceneInfo({}, {} objects, image_dim={})",
            self.view.map_name,
            self.view.objects.len(),
            self.image_dim
        )
    }
}

thread_local! {
    /// Set while this thread runs a Python backbone's method: a `Runtime` call made from inside
    /// one would wait for the run that is calling it (a deadlock), so it is refused instead.
    static IN_CALLBACK: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether this thread is inside a Python backbone's `coarse_goal`, `stage2_action` or
/// `text_feature`.
pub fn in_backbone_call() -> bool {
    IN_CALLBACK.with(std::cell::Cell::get)
}

/// Marks the thread as inside a backbone method until dropped (nesting restores the outer mark).
struct CallbackScope(bool);

impl CallbackScope {
    fn enter() -> CallbackScope {
        CallbackScope(IN_CALLBACK.with(|c| c.replace(true)))
    }
}

impl Drop for CallbackScope {
    fn drop(&mut self) {
        IN_CALLBACK.with(|c| c.set(self.0));
    }
}

/// Episodes per batch call of a batching Python backbone without a `batch_size`.
pub const DEFAULT_BATCH: usize = 32;

/// A Python object behind the `Backbone` trait.
pub struct PyBackbone {
    obj: Py<PyAny>,
    name: String,
    /// The object's `fingerprint` (a str: a checkpoint hash, a version), when it has one.
    fingerprint: Option<String>,
    has_text: bool,
    /// The object defines `coarse_goal_batch(episodes, scenes)`.
    batch_coarse: bool,
    /// The object defines `stage2_action_batch(episodes, states)`.
    batch_stage2: bool,
    /// Its `batch_size` (episodes per batch call), when it sets one.
    batch_size: Option<usize>,
    /// One `SceneInfo` per map, made on first use.
    scenes: Mutex<HashMap<String, Py<SceneInfo>>>,
    /// The first Python exception of the current run (the trait's errors are strings).
    failure: Mutex<Option<PyErr>>,
}

impl PyBackbone {
    /// Checks the protocol's methods and reads the name.
    pub fn new(obj: &Bound<'_, PyAny>) -> Result<PyBackbone> {
        for m in ["coarse_goal", "stage2_action"] {
            let ok = obj.getattr(m).map(|a| a.is_callable()).unwrap_or(false);
            if !ok {
                return Err(Error::input(format!(
                    "backbone {}: has no method `{m}` (the protocol: coarse_goal(episode, scene), stage2_action(episode, state), optional text_feature(episode) and name)",
                    obj.get_type()
                        .name()
                        .map(|n| n.to_string())
                        .unwrap_or_default()
                )));
            }
        }
        let name = match obj
            .getattr("name")
            .ok()
            .and_then(|n| n.extract::<String>().ok())
        {
            Some(n) => n,
            None => obj.get_type().name()?.to_string(),
        };
        let has_text = obj
            .getattr("text_feature")
            .map(|a| a.is_callable())
            .unwrap_or(false);
        let callable = |m: &str| obj.getattr(m).map(|a| a.is_callable()).unwrap_or(false);
        let batch_coarse = callable("coarse_goal_batch");
        let batch_stage2 = callable("stage2_action_batch");
        let batch_size = match obj.getattr("batch_size") {
            Err(_) => None,
            Ok(b) if b.is_none() => None,
            Ok(b) => match b.extract::<usize>() {
                Ok(n) if n >= 1 => Some(n),
                _ => {
                    return Err(Error::input(format!(
                        "backbone {name}: `batch_size` must be a whole number of at least 1 (episodes per batch call), got {}",
                        b.repr().map(|r| r.to_string()).unwrap_or_default()
                    )));
                }
            },
        };
        let fingerprint = match obj.getattr("fingerprint") {
            Err(_) => None,
            Ok(f) if f.is_none() => None,
            Ok(f) => Some(f.extract::<String>().map_err(|_| {
                Error::input(format!(
                    "backbone {name}: `fingerprint` must be a str (what fixes its behaviour: a checkpoint hash, a version), got {}",
                    f.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                ))
            })?),
        };
        Ok(PyBackbone {
            obj: obj.clone().unbind(),
            name,
            fingerprint,
            has_text,
            batch_coarse,
            batch_stage2,
            batch_size,
            scenes: Mutex::new(HashMap::new()),
            failure: Mutex::new(None),
        })
    }

    /// `python` / its name / sha256 of its `fingerprint` (none without one: a bundle is then
    /// bound to the name alone).
    pub fn identity(&self) -> raco_runtime::backbone::BackboneIdentity {
        match &self.fingerprint {
            Some(f) => raco_runtime::backbone::BackboneIdentity::fingerprinted(
                "python",
                &self.name,
                f.as_bytes(),
            ),
            None => raco_runtime::backbone::BackboneIdentity {
                kind: "python".to_string(),
                name: self.name.clone(),
                sha256: None,
            },
        }
    }

    /// Episodes per batch call of a batching backbone: its `batch_size`, else
    /// [`DEFAULT_BATCH`].
    pub fn batch_size(&self) -> usize {
        self.batch_size.unwrap_or(DEFAULT_BATCH)
    }

    pub fn object<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.obj.bind(py).clone()
    }

    /// Forgets the failure of an earlier run.
    pub fn reset(&self) {
        *self.failure.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }

    /// The Python exception that stopped the last run, if any.
    pub fn take_failure(&self) -> Option<PyErr> {
        self.failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
    }

    /// The error to raise for a backbone's exception: `RacoError` with the exception as its
    /// cause; a `KeyboardInterrupt` or `SystemExit` passes through unchanged.
    pub fn failure_error(&self, py: Python<'_>, e: PyErr) -> Error {
        if e.is_instance_of::<pyo3::exceptions::PyException>(py) {
            Error::Runtime {
                message: format!("backbone {}: {e}", self.name),
                cause: Some(e),
            }
        } else {
            Error::Python(e)
        }
    }

    fn fail(&self, e: PyErr) -> BackboneError {
        let message = e.to_string();
        let mut slot = self.failure.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(e);
        }
        BackboneError {
            backbone: self.name.clone(),
            message,
        }
    }

    fn scene<'py>(&self, py: Python<'py>, view: &SceneView) -> PyResult<Bound<'py, SceneInfo>> {
        let mut m = self.scenes.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(s) = m.get(&view.map_name) {
            return Ok(s.bind(py).clone());
        }
        let s = Bound::new(py, SceneInfo::new(view.clone()))?;
        m.insert(view.map_name.clone(), s.clone().unbind());
        Ok(s)
    }

    fn image_dim(&self, py: Python<'_>, map_name: &str) -> Option<usize> {
        let m = self.scenes.lock().unwrap_or_else(|p| p.into_inner());
        m.get(map_name).map(|s| s.bind(py).get().image_dim)
    }
}

fn episode_dict<'py>(py: Python<'py>, ep: &RuntimeEpisode) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("key", ep.key())?;
    d.set_item("map_name", &ep.map_name)?;
    d.set_item("instruction", &ep.instruction)?;
    d.set_item("start_xyz", ep.start_pose.xyz.to_vec())?;
    d.set_item("start_yaw_rad", ep.start_pose.yaw_rad)?;
    Ok(d)
}

fn value_error(message: String) -> PyErr {
    pyo3::exceptions::PyValueError::new_err(message)
}

/// [x, y] or [x, y, z] of finite numbers within ±1e7 m (`lguvi_core::model::MAX_COORD_M`).
fn point(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    let p: Vec<f64> = obj
        .extract()
        .map_err(|_| value_error(format!("{what}: expected [x, y] or [x, y, z] numbers")))?;
    if !(2..=3).contains(&p.len()) || p.iter().any(|x| !x.is_finite()) {
        return Err(value_error(format!(
            "{what}: expected 2 or 3 finite numbers, got {p:?}"
        )));
    }
    if let Some(why) = p
        .iter()
        .find_map(|x| lguvi_core::model::coord_out_of_range(*x))
    {
        return Err(value_error(format!("{what}: {why}")));
    }
    Ok(p)
}

fn object_scores(obj: &Bound<'_, PyAny>) -> PyResult<Vec<(i64, f32)>> {
    if obj.is_none() {
        return Ok(Vec::new());
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        return d
            .iter()
            .map(|(k, v)| Ok((k.extract::<i64>()?, v.extract::<f32>()?)))
            .collect::<PyResult<Vec<_>>>()
            .map_err(|_| value_error("object_scores: expected {object_id: score}".into()));
    }
    obj.extract::<Vec<(i64, f32)>>().map_err(|_| {
        value_error("object_scores: expected a list of (object_id, score) pairs".into())
    })
}

/// Reads what `coarse_goal` returned (a dict with `coarse_goal` and optional `object_scores`,
/// or the point alone).
fn coarse_output(out: &Bound<'_, PyAny>, scene: &SceneView) -> PyResult<CoarseOutput> {
    let (goal, scores) = match out.cast::<PyDict>() {
        Ok(d) => {
            let g = d.get_item("coarse_goal")?.ok_or_else(|| {
                value_error("coarse_goal returned a dict without `coarse_goal`".into())
            })?;
            let sc = match d.get_item("object_scores")? {
                Some(v) => object_scores(&v)?,
                None => Vec::new(),
            };
            (point(&g, "coarse_goal")?, sc)
        }
        Err(_) => (point(out, "coarse_goal")?, Vec::new()),
    };
    let z = goal.get(2).copied().unwrap_or(scene.flight_z);
    Ok(CoarseOutput {
        coarse_goal: [goal[0], goal[1], z],
        object_scores: scores,
    })
}

/// Stage 2's `state` dict (the module's docs list its keys).
fn state_dict<'py>(py: Python<'py>, ctx: &Stage2Context<'_>) -> PyResult<Bound<'py, PyDict>> {
    let f = ctx.flight;
    let st = PyDict::new(py);
    st.set_item("position", f.pos.to_vec())?;
    st.set_item("yaw_rad", f.yaw_rad)?;
    st.set_item("handoff", ctx.handoff.to_vec())?;
    st.set_item("handoff_yaw_rad", ctx.handoff_yaw)?;
    st.set_item("coarse_goal", ctx.coarse_goal.to_vec())?;
    st.set_item("step", ctx.step)?;
    st.set_item("actions_left", f.actions_left())?;
    let traj: Vec<[f64; 3]> = f.poses.iter().map(|p| p.xyz).collect();
    st.set_item("trajectory", points_array(py, &traj).map_err(PyErr::from)?)?;
    Ok(st)
}

/// Reads what `stage2_action` returned (`None` stops, a point is one coarse step).
fn stage2_output(out: &Bound<'_, PyAny>) -> PyResult<Stage2Action> {
    if out.is_none() {
        return Ok(Stage2Action::Stop);
    }
    let p = point(out, "stage2_action")?;
    Ok(Stage2Action::MoveTo([p[0], p[1]]))
}

/// A batch method's result as one item per input: a list (or any sequence) of exactly `n`.
fn batch_items<'py>(
    out: &Bound<'py, PyAny>,
    method: &str,
    n: usize,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let items: Vec<Bound<'py, PyAny>> = out.extract().map_err(|_| {
        value_error(format!(
            "{method}: expected a list with one result per input ({n}), got {}",
            out.get_type()
                .name()
                .map(|t| t.to_string())
                .unwrap_or_default()
        ))
    })?;
    if items.len() != n {
        return Err(value_error(format!(
            "{method}: returned {} results for {n} inputs",
            items.len()
        )));
    }
    Ok(items)
}

/// A bad item of a batch result, named by the method, its index and the episode's key.
fn item_error(py: Python<'_>, method: &str, i: usize, ep: &RuntimeEpisode, e: &PyErr) -> PyErr {
    value_error(format!(
        "{method}[{i}] (episode {}): {}",
        ep.key(),
        e.value(py)
    ))
}

impl PyBackbone {
    /// Every item's error when a batch call failed as a whole (the first exception is kept for
    /// the run's `RacoError`).
    fn fail_all<T>(&self, e: PyErr, n: usize) -> Vec<std::result::Result<T, BackboneError>> {
        let err = self.fail(e);
        (0..n).map(|_| Err(err.clone())).collect()
    }
}

impl Backbone for PyBackbone {
    fn name(&self) -> &str {
        &self.name
    }

    fn coarse_goal(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
    ) -> std::result::Result<CoarseOutput, BackboneError> {
        let _scope = CallbackScope::enter();
        Python::attach(|py| {
            let call = || -> PyResult<CoarseOutput> {
                py.check_signals()?;
                let s = self.scene(py, scene)?;
                let out = self
                    .obj
                    .bind(py)
                    .call_method1("coarse_goal", (episode_dict(py, ep)?, s))?;
                coarse_output(&out, scene)
            };
            call().map_err(|e| self.fail(e))
        })
    }

    fn stage2_action(
        &self,
        ep: &RuntimeEpisode,
        _scene: &SceneView,
        ctx: &Stage2Context<'_>,
    ) -> std::result::Result<Stage2Action, BackboneError> {
        let _scope = CallbackScope::enter();
        Python::attach(|py| {
            let call = || -> PyResult<Stage2Action> {
                py.check_signals()?;
                let out = self.obj.bind(py).call_method1(
                    "stage2_action",
                    (episode_dict(py, ep)?, state_dict(py, ctx)?),
                )?;
                stage2_output(&out)
            };
            call().map_err(|e| self.fail(e))
        })
    }

    /// A Python object batches when it defines `coarse_goal_batch` or `stage2_action_batch`.
    fn batches(&self) -> bool {
        self.batch_coarse || self.batch_stage2
    }

    fn coarse_goal_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView)],
    ) -> Vec<std::result::Result<CoarseOutput, BackboneError>> {
        if !self.batch_coarse {
            return items
                .iter()
                .map(|(ep, scene)| self.coarse_goal(ep, scene))
                .collect();
        }
        let _scope = CallbackScope::enter();
        Python::attach(|py| {
            let call = || -> PyResult<Vec<PyResult<CoarseOutput>>> {
                py.check_signals()?;
                let episodes = PyList::empty(py);
                let scenes = PyList::empty(py);
                for (ep, scene) in items {
                    episodes.append(episode_dict(py, ep)?)?;
                    scenes.append(self.scene(py, scene)?)?;
                }
                let out = self
                    .obj
                    .bind(py)
                    .call_method1("coarse_goal_batch", (episodes, scenes))?;
                let outs = batch_items(&out, "coarse_goal_batch", items.len())?;
                Ok(outs
                    .iter()
                    .zip(items)
                    .enumerate()
                    .map(|(i, (o, (ep, scene)))| {
                        coarse_output(o, scene)
                            .map_err(|e| item_error(py, "coarse_goal_batch", i, ep, &e))
                    })
                    .collect())
            };
            match call() {
                Ok(v) => v.into_iter().map(|r| r.map_err(|e| self.fail(e))).collect(),
                Err(e) => self.fail_all(e, items.len()),
            }
        })
    }

    fn stage2_action_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView, Stage2Context<'_>)],
    ) -> Vec<std::result::Result<Stage2Action, BackboneError>> {
        if !self.batch_stage2 {
            return items
                .iter()
                .map(|(ep, scene, ctx)| self.stage2_action(ep, scene, ctx))
                .collect();
        }
        let _scope = CallbackScope::enter();
        Python::attach(|py| {
            let call = || -> PyResult<Vec<PyResult<Stage2Action>>> {
                py.check_signals()?;
                let episodes = PyList::empty(py);
                let states = PyList::empty(py);
                for (ep, _, ctx) in items {
                    episodes.append(episode_dict(py, ep)?)?;
                    states.append(state_dict(py, ctx)?)?;
                }
                let out = self
                    .obj
                    .bind(py)
                    .call_method1("stage2_action_batch", (episodes, states))?;
                let outs = batch_items(&out, "stage2_action_batch", items.len())?;
                Ok(outs
                    .iter()
                    .zip(items)
                    .enumerate()
                    .map(|(i, (o, (ep, _, _)))| {
                        stage2_output(o)
                            .map_err(|e| item_error(py, "stage2_action_batch", i, ep, &e))
                    })
                    .collect())
            };
            match call() {
                Ok(v) => v.into_iter().map(|r| r.map_err(|e| self.fail(e))).collect(),
                Err(e) => self.fail_all(e, items.len()),
            }
        })
    }

    fn text_feature(&self, ep: &RuntimeEpisode) -> Option<Vec<f32>> {
        if !self.has_text {
            return None;
        }
        // The trait has no error channel here: a failure is kept and raised after the run.
        let _scope = CallbackScope::enter();
        Python::attach(|py| {
            let call = || -> PyResult<Option<Vec<f32>>> {
                let out = self
                    .obj
                    .bind(py)
                    .call_method1("text_feature", (episode_dict(py, ep)?,))?;
                if out.is_none() {
                    return Ok(None);
                }
                let v: Vec<f32> = out.extract().map_err(|_| {
                    value_error("text_feature: expected a sequence of floats or None".into())
                })?;
                if let Some(d) = self.image_dim(py, &ep.map_name)
                    && d != v.len()
                {
                    return Err(value_error(format!(
                        "text_feature returned {} values, the map's image features have {d}",
                        v.len()
                    )));
                }
                Ok(Some(v))
            };
            call().unwrap_or_else(|e| {
                self.fail(e);
                None
            })
        })
    }
}
