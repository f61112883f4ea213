//! The learned backbone's feature tables, built by the runtime's own functions
//! (`raco_runtime::learned`), so that `raco_training.backbone` trains on exactly what
//! `--backbone learned:DIR` reads when it flies.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use raco_runtime::learned::{self, Stage2State};
use raco_runtime::view::{RuntimeEpisode, SceneView, scene_views};

use crate::dataset::PyDataset;
use crate::error::{Error, Result};

fn f32_array<'py>(py: Python<'py>, v: Vec<f32>, cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let n = v.len().checked_div(cols).unwrap_or(0);
    Ok(PyArray1::from_vec(py, v).reshape([n, cols])?.into_any())
}

/// One episode's Stage 1 rows: object features, text feature, object ids, centres.
type Stage1Rows = (Vec<f32>, Vec<f32>, Vec<i64>, Vec<f64>);

fn views(ds: &PyDataset) -> std::collections::BTreeMap<String, SceneView> {
    scene_views(&ds.ds, ds.appearance.as_ref())
}

/// Stage 1's table for a split: `objects` float32 `[n_tokens, s1_obj]` (every map object of
/// each episode's map, in map order), `text` float32 `[n_episodes, 256]`, `offsets` int64
/// `[n_episodes + 1]` (episode i's tokens are rows `offsets[i]..offsets[i+1]`), `object_ids`
/// int64 `[n_tokens]`, `centres` float64 `[n_tokens, 2]`, `episode_ids` (str).
#[pyfunction]
#[pyo3(signature = (dataset, split, appearance_dim = 32))]
pub fn learned_stage1_table<'py>(
    py: Python<'py>,
    dataset: &PyDataset,
    split: &str,
    appearance_dim: usize,
) -> Result<Bound<'py, PyDict>> {
    let (_, eps) = dataset.split_episodes(split)?;
    let maps = views(dataset);
    let per: Vec<Stage1Rows> = py.detach(|| {
        eps.par_iter()
            .map(|e| {
                let ep = RuntimeEpisode::from_episode(e);
                let scene = maps.get(&ep.map_name).ok_or_else(|| {
                    Error::input(format!(
                        "episode {}: map {} has no scene",
                        e.id, ep.map_name
                    ))
                })?;
                let rows = learned::stage1_objects(&ep, scene, appearance_dim)
                    .map_err(|m| Error::input(format!("episode {}: {m}", e.id)))?;
                let ids = scene.objects.iter().map(|o| o.id).collect();
                let centres = scene
                    .objects
                    .iter()
                    .flat_map(|o| [o.position[0], o.position[1]])
                    .collect();
                Ok((rows, learned::encode_text(&ep.instruction), ids, centres))
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let w = learned::s1_obj(appearance_dim);
    let mut offsets = vec![0i64];
    let (mut rows, mut text, mut ids, mut centres) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (r, t, i, c) in per {
        offsets.push(offsets.last().copied().unwrap_or(0) + i.len() as i64);
        rows.extend(r);
        text.extend(t);
        ids.extend(i);
        centres.extend(c);
    }
    let d = PyDict::new(py);
    d.set_item("objects", f32_array(py, rows, w)?)?;
    d.set_item("text", f32_array(py, text, learned::TEXT_DIM)?)?;
    d.set_item("offsets", PyArray1::from_vec(py, offsets))?;
    d.set_item("object_ids", PyArray1::from_vec(py, ids))?;
    let n = centres.len() / 2;
    d.set_item("centres", PyArray1::from_vec(py, centres).reshape([n, 2])?)?;
    d.set_item(
        "episode_ids",
        eps.iter().map(|e| e.id.to_string()).collect::<Vec<_>>(),
    )?;
    Ok(d)
}

/// Stage 2's table at given states of a split's episodes. `states` is float64 `[n, 8]`:
/// episode index (into the split), x, y, yaw (radians), coarse goal x, y, Stage-2 step,
/// actions left. Returns `tokens` float32 `[n_tokens, s2_fixed + appearance_dim]` (no text;
/// `text` float32 `[n_states, 256]`), `offsets` int64 `[n + 1]`, `refs` float64
/// `[n_tokens, 2]`, `object_ids` int64 `[n_tokens]` (−1 for STOP and MOVE).
#[pyfunction]
#[pyo3(signature = (dataset, split, states, appearance_dim = 32, max_visible = 40, obs_noise = 0.25, seed = 0))]
#[allow(clippy::too_many_arguments)]
pub fn learned_stage2_table<'py>(
    py: Python<'py>,
    dataset: &PyDataset,
    split: &str,
    states: PyReadonlyArray2<'py, f64>,
    appearance_dim: usize,
    max_visible: usize,
    obs_noise: f64,
    seed: u64,
) -> Result<Bound<'py, PyDict>> {
    let (_, eps) = dataset.split_episodes(split)?;
    if states.shape()[1] != 8 {
        return Err(Error::input(format!(
            "states has {} columns, expected 8 (episode index, x, y, yaw, goal x, goal y, step, actions left); the UAV flies at the map's flight altitude",
            states.shape()[1]
        )));
    }
    let states: Vec<[f64; 8]> = states
        .as_array()
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|j| r[j]))
        .collect();
    let maps = views(dataset);
    let per = py.detach(|| {
        // The perception scenes of the split's maps only.
        let used: std::collections::BTreeSet<&str> =
            eps.iter().map(|e| e.id.map_name.as_str()).collect();
        let percepts: std::collections::BTreeMap<&str, _> = maps
            .par_iter()
            .filter(|(k, _)| used.contains(k.as_str()))
            .map(|(k, v)| (k.as_str(), raco_runtime::view::perception_scene(v)))
            .collect();
        states
            .par_iter()
            .enumerate()
            .map(|(row, s)| {
                let whole = |j: usize, what: &str| -> Result<usize> {
                    let v = s[j];
                    if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v < 1e15 {
                        Ok(v as usize)
                    } else {
                        Err(Error::input(format!(
                            "states row {row}, column {j} ({what}): {v} is not a non-negative integer"
                        )))
                    }
                };
                if let Some(j) = (1..6).find(|&j| !s[j].is_finite()) {
                    return Err(Error::input(format!(
                        "states row {row}, column {j}: {} is not finite",
                        s[j]
                    )));
                }
                let i = whole(0, "episode index")?;
                let e = eps.get(i).ok_or_else(|| {
                    Error::input(format!(
                        "states row {row}: episode index {i} is not in {split} ({} episodes)",
                        eps.len()
                    ))
                })?;
                let ep = RuntimeEpisode::from_episode(e);
                let (Some(scene), Some(percept)) = (
                    maps.get(&ep.map_name),
                    percepts.get(ep.map_name.as_str()),
                ) else {
                    return Err(Error::input(format!(
                        "states row {row}: episode {}: map {} has no scene",
                        e.id, ep.map_name
                    )));
                };
                let state = Stage2State {
                    pos: [s[1], s[2], scene.flight_z],
                    yaw_rad: s[3],
                    coarse_goal: [s[4], s[5]],
                    step: whole(6, "step")?,
                    actions_left: whole(7, "actions left")?,
                };
                let t = learned::stage2_tokens(
                    &ep,
                    scene,
                    percept,
                    &state,
                    appearance_dim,
                    max_visible,
                    obs_noise,
                    seed,
                )
                .map_err(|m| Error::input(format!("states row {row}: {m}")))?;
                Ok((t, learned::encode_text(&ep.instruction)))
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let w = learned::S2_FIXED + appearance_dim;
    let mut offsets = vec![0i64];
    let (mut rows, mut text, mut refs, mut ids) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (t, tx) in per {
        offsets.push(offsets.last().copied().unwrap_or(0) + t.refs.len() as i64);
        rows.extend(t.rows);
        text.extend(tx);
        refs.extend(t.refs.iter().flatten().copied());
        ids.extend(t.ids.iter().map(|i| i.unwrap_or(-1)));
    }
    let d = PyDict::new(py);
    d.set_item("tokens", f32_array(py, rows, w)?)?;
    d.set_item("text", f32_array(py, text, learned::TEXT_DIM)?)?;
    d.set_item("offsets", PyArray1::from_vec(py, offsets))?;
    let n = refs.len() / 2;
    d.set_item("refs", PyArray1::from_vec(py, refs).reshape([n, 2])?)?;
    d.set_item("object_ids", PyArray1::from_vec(py, ids))?;
    Ok(d)
}

/// The instruction's text features (`raco_runtime::learned::encode_text`).
#[pyfunction]
pub fn learned_encode_text(instruction: &str) -> Vec<f32> {
    learned::encode_text(instruction)
}
