//! Conversions between the libraries' types and Python objects.
//!
//! Results go out through serde: a library type is serialised to a `serde_json::Value` and
//! turned into dicts, lists, str, int, float, bool and None by [`json_to_py`], so the Python
//! side sees exactly the fields of the JSON files the CLI writes. Numbers keep their kind
//! (integers stay `int`, floats `float`); non-finite floats are `None`, as serde_json writes
//! them. Tables go out as numpy arrays. Inputs (trajectories) are read from lists or numpy
//! arrays of any float dtype and memory order.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde::Serialize;
use serde_json::Value;

use crate::error::{Error, Result};

/// A JSON value as plain Python objects.
pub fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) => {
            let items = a
                .iter()
                .map(|x| json_to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// Any serialisable library value as Python objects.
pub fn to_py<'py, T: Serialize + ?Sized>(py: Python<'py>, value: &T) -> Result<Bound<'py, PyAny>> {
    let v = serde_json::to_value(value)
        .map_err(|e| Error::runtime(format!("cannot convert a result to Python: {e}")))?;
    Ok(json_to_py(py, &v)?)
}

/// A flat buffer as a C-ordered numpy array of `shape`.
fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> Result<Bound<'py, PyAny>> {
    check_len(data.len(), shape)?;
    Ok(PyArray1::from_vec(py, data)
        .reshape(shape.to_vec())?
        .into_any())
}

/// float32 features as a numpy array of `shape`.
pub fn f32_array<'py>(
    py: Python<'py>,
    data: Vec<f32>,
    shape: &[usize],
) -> Result<Bound<'py, PyAny>> {
    array(py, data, shape)
}

/// int64 labels and groups as a numpy array of `shape`.
pub fn i64_array<'py>(
    py: Python<'py>,
    data: Vec<i64>,
    shape: &[usize],
) -> Result<Bound<'py, PyAny>> {
    array(py, data, shape)
}

/// An (n, 3) float64 array of points.
pub fn points_array<'py>(py: Python<'py>, points: &[[f64; 3]]) -> Result<Bound<'py, PyAny>> {
    let flat: Vec<f64> = points.iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([points.len(), 3])?
        .into_any())
}

fn check_len(len: usize, shape: &[usize]) -> Result<()> {
    let want: usize = shape.iter().product();
    if len == want {
        Ok(())
    } else {
        Err(Error::runtime(format!(
            "internal error: {len} values for an array of shape {shape:?}"
        )))
    }
}

/// Reads the points of a trajectory: an (n, ≥3) numpy array of floats (any order, float64 or
/// float32) or a sequence of [x, y, z, ...] sequences. Extra columns (yaw, ...) are ignored,
/// as in the native trajectory format. `what` names the trajectory in errors.
pub fn trajectory_points(obj: &Bound<'_, PyAny>, what: &str) -> Result<Vec<[f64; 3]>> {
    trajectory_points_yaw(obj, what).map(|(points, _)| points)
}

/// [`trajectory_points`] and, as in the native trajectory format, the last point's 4th number
/// when it is there and finite: the yaw of the Visible diagnostic's camera at x_T.
pub fn trajectory_points_yaw(
    obj: &Bound<'_, PyAny>,
    what: &str,
) -> Result<(Vec<[f64; 3]>, Option<f64>)> {
    let rows: Vec<Vec<f64>> = if let Ok(a) = obj.extract::<PyReadonlyArray2<'_, f64>>() {
        rows_of(&a)
    } else if let Ok(a) = obj.extract::<PyReadonlyArray2<'_, f32>>() {
        let v = a.as_array();
        v.rows()
            .into_iter()
            .map(|r| r.iter().map(|&x| f64::from(x)).collect())
            .collect()
    } else if let Ok(a) = obj.extract::<numpy::PyReadonlyArrayDyn<'_, f64>>() {
        return Err(Error::input(format!(
            "{what}, field `trajectory`: expected an array of shape (n, 3), got {} dimension(s)",
            a.ndim()
        )));
    } else {
        obj.extract::<Vec<Vec<f64>>>().map_err(|_| {
            Error::input(format!(
                "{what}, field `trajectory`: expected an (n, 3) float array or a list of [x, y, z] points"
            ))
        })?
    };
    if rows.is_empty() {
        return Err(Error::input(format!(
            "{what}, field `trajectory`: empty trajectory"
        )));
    }
    let yaw = rows
        .last()
        .and_then(|p| p.get(3).copied())
        .filter(|y| y.is_finite());
    let points = rows
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if p.len() < 3 {
                return Err(Error::input(format!(
                    "{what}, field `trajectory[{i}]`: a point needs x, y, z (got {} numbers)",
                    p.len()
                )));
            }
            let mut xyz = [0.0; 3];
            for (k, slot) in xyz.iter_mut().enumerate() {
                if !p[k].is_finite() {
                    return Err(Error::input(format!(
                        "{what}, field `trajectory[{i}][{k}]`: coordinate is not a finite number"
                    )));
                }
                if let Some(why) = lguvi_core::model::coord_out_of_range(p[k]) {
                    return Err(Error::input(format!(
                        "{what}, field `trajectory[{i}][{k}]`: {why}"
                    )));
                }
                *slot = p[k];
            }
            Ok(xyz)
        })
        .collect::<Result<Vec<[f64; 3]>>>()?;
    Ok((points, yaw))
}

/// Rows of a 2-D array through its strided view: correct for C order, Fortran order and slices
/// (`as_slice` would misread anything but C order).
fn rows_of(a: &PyReadonlyArray2<'_, f64>) -> Vec<Vec<f64>> {
    a.as_array()
        .rows()
        .into_iter()
        .map(|r| r.to_vec())
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn json_values_keep_their_python_types() {
        Python::initialize();
        Python::attach(|py| -> PyResult<()> {
            let v: Value = serde_json::json!({
                "i": -3, "u": u64::MAX, "f": 1.5, "s": "x", "b": true, "n": null,
                "a": [1, [2.0, "y"]], "o": {"k": []}
            });
            let o = json_to_py(py, &v)?;
            let d = o.cast::<PyDict>()?;
            let get = |k: &str| d.get_item(k).ok().flatten().expect("key present");
            assert_eq!(get("i").extract::<i64>()?, -3);
            assert_eq!(get("u").extract::<u64>()?, u64::MAX);
            assert!(get("i").is_instance_of::<pyo3::types::PyInt>());
            assert!(get("f").is_instance_of::<pyo3::types::PyFloat>());
            assert_eq!(get("f").extract::<f64>()?, 1.5);
            assert_eq!(get("s").extract::<String>()?, "x");
            assert!(get("b").extract::<bool>()?);
            assert!(get("n").is_none());
            let a = get("a");
            assert_eq!(a.len()?, 2);
            assert_eq!(a.get_item(1)?.get_item(0)?.extract::<f64>()?, 2.0);
            assert_eq!(get("o").get_item("k")?.len()?, 0);
            // Round trip through Python's json module gives the same document.
            let json = py.import("json")?;
            let text: String = json.call_method1("dumps", (o,))?.extract()?;
            let back: Value = serde_json::from_str(&text).expect("valid JSON");
            assert_eq!(back, v);
            Ok(())
        })
        .expect("conversion works");
    }

    #[test]
    fn trajectories_from_lists_and_fortran_arrays() {
        Python::initialize();
        Python::attach(|py| -> PyResult<()> {
            let list = PyList::new(py, [vec![1.0, 2.0, 3.0], vec![4.0, 5.0, 6.0, 0.5]])?;
            let pts = trajectory_points(list.as_any(), "t").map_err(PyErr::from)?;
            assert_eq!(pts, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
            let np = py.import("numpy")?;
            let a = np.call_method1(
                "asfortranarray",
                (list.get_item(0)?.extract::<Vec<f64>>()?,),
            )?;
            let a2 = np.call_method1(
                "asfortranarray",
                (np.call_method1("array", ([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],))?,),
            )?;
            assert!(trajectory_points(&a, "t").is_err());
            let pts = trajectory_points(&a2, "t").map_err(PyErr::from)?;
            assert_eq!(pts, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
            let bad = PyList::new(py, [vec![1.0, f64::NAN, 3.0]])?;
            let e = trajectory_points(bad.as_any(), "t")
                .err()
                .map(|e| format!("{e:?}"));
            assert!(e.is_some_and(|m| m.contains("trajectory[0][1]")));
            Ok(())
        })
        .expect("conversion works");
    }
}
