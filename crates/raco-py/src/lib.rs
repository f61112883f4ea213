//! # raco-py
//!
//! The Python bindings (`import raco_py`; this is its private native module `raco_py._native`).
//! They convert types and call into `lguvi-core` and `raco-runtime`, nothing more:
//!
//! - [`dataset`]: `Dataset` — loading (real layout or embedded), episodes, LG-UVI records,
//!   Table 1, scoring trajectories;
//! - [`runtime`]: `Runtime` — online runs with a variant and a bundle, their evaluation, the
//!   feature tables and offline labels as numpy arrays, the feature schema;
//! - [`backbone`]: the backbone protocol (a Python object behind the `Backbone` trait) and
//!   `SceneInfo`, the map a backbone sees;
//! - [`convert`]: JSON values, numpy arrays and trajectories across the boundary;
//! - [`error`]: the one Rust → Python exception mapping (`InputError`, `RacoError`).
//!
//! Parallel work (loading, building, scoring, runs with a Rust backbone) releases the GIL.

use pyo3::prelude::*;

pub mod backbone;
pub mod convert;
pub mod dataset;
pub mod error;
pub mod learned;
pub mod runtime;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The compiled-in simulator parameter file's sha256: the identity a bundle trained for the
    // default simulated backbone records (`backbone.sha256`), whatever checkout is at hand.
    m.add(
        "DEFAULT_SIM_PARAMS_SHA256",
        raco_runtime::world::SimParamFile::default_sha256(),
    )?;
    m.add("InputError", py.get_type::<error::InputError>())?;
    m.add("RacoError", py.get_type::<error::RacoError>())?;
    m.add_class::<dataset::PyDataset>()?;
    m.add_class::<runtime::PyRuntime>()?;
    m.add_class::<backbone::SceneInfo>()?;
    m.add_function(wrap_pyfunction!(learned::learned_stage1_table, m)?)?;
    m.add_function(wrap_pyfunction!(learned::learned_stage2_table, m)?)?;
    m.add_function(wrap_pyfunction!(learned::learned_encode_text, m)?)?;
    Ok(())
}
