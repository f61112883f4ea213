//! The one place where Rust errors become Python exceptions (polars `polars-python/src/error.rs`).
//!
//! - [`InputError`] (a `ValueError`): the caller's input is wrong — a dataset that does not
//!   load, a bundle that is refused, a bad trajectory, an unknown split, variant or profile.
//!   The message is the library's one line, which names the file, record and field.
//! - [`RacoError`] (a `RuntimeError`): running failed — ONNX Runtime, a backbone (a Python
//!   backbone's own exception is chained as `__cause__`), an internal inconsistency.
//!
//! Every fallible call in the bindings returns [`Error`]; `?` converts the library's error
//! types into it, and PyO3 turns it into the exception through `From<Error> for PyErr`.

use lguvi_core::lguvi::BuildError;
use lguvi_core::loader::LoadError;
use lguvi_core::score::ScoreError;
use lguvi_core::synth::SynthError;
use lguvi_core::trajectories::TrajectoryError;
use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use raco_runtime::backbone::ReplayError;
use raco_runtime::bundle::BundleError;
use raco_runtime::eval::PerturbationError;
use raco_runtime::offline::TablesError;
use raco_runtime::onnx::OrtError;
use raco_runtime::runner::RunError;
use raco_runtime::view::SynthFileError;

create_exception!(
    raco_py,
    InputError,
    PyValueError,
    "Bad input: a dataset, bundle, trajectory or name the library refuses (one line naming the file, record and field)."
);
create_exception!(
    raco_py,
    RacoError,
    PyRuntimeError,
    "Running failed: ONNX Runtime, a backbone (a Python backbone's exception is the __cause__), or an internal error."
);

/// What can go wrong in a binding call.
#[derive(Debug)]
pub enum Error {
    /// Bad input: raised as [`InputError`].
    Input(String),
    /// A failure while running: raised as [`RacoError`], with an optional Python cause.
    Runtime {
        message: String,
        cause: Option<PyErr>,
    },
    /// A Python exception that passes through unchanged (a conversion's `TypeError`, a
    /// `KeyboardInterrupt` inside a backbone call).
    Python(PyErr),
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn input(message: impl Into<String>) -> Error {
        Error::Input(message.into())
    }

    pub fn runtime(message: impl Into<String>) -> Error {
        Error::Runtime {
            message: message.into(),
            cause: None,
        }
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Input(m) => InputError::new_err(m),
            Error::Runtime { message, cause } => {
                let err = RacoError::new_err(message);
                if let Some(c) = cause {
                    pyo3::Python::attach(|py| err.set_cause(py, Some(c)));
                }
                err
            }
            Error::Python(e) => e,
        }
    }
}

impl From<PyErr> for Error {
    fn from(e: PyErr) -> Error {
        Error::Python(e)
    }
}

impl From<LoadError> for Error {
    fn from(e: LoadError) -> Error {
        Error::Input(e.to_string())
    }
}

impl From<SynthError> for Error {
    fn from(e: SynthError) -> Error {
        match e {
            SynthError::BadScale(s) => {
                Error::Input(format!("scale must be > 0 and at most 10 (got {s})"))
            }
            other => Error::runtime(other.to_string()),
        }
    }
}

impl From<BuildError> for Error {
    fn from(e: BuildError) -> Error {
        Error::Input(e.to_string())
    }
}

impl From<ScoreError> for Error {
    fn from(e: ScoreError) -> Error {
        // `--allow-missing` is the CLI's spelling; say what the Python caller passes.
        Error::Input(
            e.to_string()
                .replace("--allow-missing", "allow_missing=True"),
        )
    }
}

impl From<TrajectoryError> for Error {
    fn from(e: TrajectoryError) -> Error {
        Error::Input(e.to_string())
    }
}

impl From<BundleError> for Error {
    fn from(e: BundleError) -> Error {
        Error::Input(e.to_string())
    }
}

impl From<PerturbationError> for Error {
    fn from(e: PerturbationError) -> Error {
        Error::Input(e.to_string())
    }
}

impl From<ReplayError> for Error {
    fn from(e: ReplayError) -> Error {
        Error::Input(e.to_string())
    }
}

impl From<SynthFileError> for Error {
    fn from(e: SynthFileError) -> Error {
        Error::Input(e.to_string())
    }
}

/// The training tables of runs the bindings made themselves: a failure is theirs, not the
/// caller's.
impl From<TablesError> for Error {
    fn from(e: TablesError) -> Error {
        Error::runtime(e.to_string())
    }
}

impl From<OrtError> for Error {
    fn from(e: OrtError) -> Error {
        Error::runtime(e.to_string())
    }
}

impl From<RunError> for Error {
    fn from(e: RunError) -> Error {
        Error::runtime(e.to_string())
    }
}

/// A bundle refusal is the caller's input; an ONNX Runtime failure is a runtime error.
pub fn models_error(e: raco_runtime::runner::ModelsError) -> Error {
    match e {
        raco_runtime::runner::ModelsError::Bundle(b) => Error::Input(b.to_string()),
        raco_runtime::runner::ModelsError::Onnx(o) => Error::runtime(o.to_string()),
        e @ (raco_runtime::runner::ModelsError::UnknownThreshold { .. }
        | raco_runtime::runner::ModelsError::MissingThreshold { .. }
        | raco_runtime::runner::ModelsError::BadThreshold { .. }) => Error::Input(e.to_string()),
    }
}

/// A session refusal is the caller's input (worded with `Runtime(...)`'s arguments where it
/// names one); a failed run is a runtime error.
impl From<raco_runtime::session::SessionError> for Error {
    fn from(e: raco_runtime::session::SessionError) -> Error {
        use raco_runtime::session::SessionError as S;
        match e {
            S::Models(m) => models_error(m),
            S::NeedsBundle { variant } => Error::Input(format!(
                "variant {} needs a model bundle (Runtime(..., bundle=DIR)); without one only base, nearest-type and nearest-type+geometry-terminal run",
                variant.as_str()
            )),
            S::Run(r) => r.into(),
            e @ S::NoBackbone(_) => Error::runtime(e.to_string()),
            e @ (S::Perturbation(_)
            | S::WorldFiles(_)
            | S::Replay(_)
            | S::Learned(_)
            | S::SimParams(_)
            | S::PartialBundle { .. }
            | S::BackboneMismatch { .. }) => Error::Input(e.to_string()),
        }
    }
}
