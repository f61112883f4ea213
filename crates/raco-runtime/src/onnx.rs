//! ONNX Runtime: finding the library, opening RACO's two kinds of models, and a per-worker pool.
//!
//! The library is loaded at run time (`ort`'s `load-dynamic`), so a build never needs ONNX
//! Runtime and a missing wheel is an error message, not a link failure or a panic. [`init`]
//! finds it once per process: `ORT_DYLIB_PATH` if set, else the `onnxruntime` wheel of
//! `$PYTHON` (default `python3`), which `pip install -r python/requirements-run.txt` provides.
//!
//! A [`Model`] checks at load time that the file has the signature its [`ModelKind`] promises
//! (names, element types, ranks, the feature axis), so a wrong export fails with the file and
//! the offending input named, before any episode runs. `Session::run` takes `&mut self`, so
//! sessions are not shared: a [`ModelPool`] keeps one [`WorkerModels`] per concurrently running
//! thread and hands them out from a free list.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;
use ort::session::Session;
use ort::session::builder::{GraphOptimizationLevel, SessionBuilder};
use ort::value::{Outlet, TensorElementType, TensorRef, ValueType};
use serde::{Deserialize, Serialize};

/// Errors of the ONNX layer. Cloneable, because [`init`] caches its first result for the whole
/// process and hands the same error to every caller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OrtError {
    #[error("ONNX Runtime not found: {0}")]
    NotFound(String),
    #[error("ONNX Runtime could not be loaded ({message}): {path}")]
    Load { message: String, path: PathBuf },
    #[error("could not open ONNX model ({message}): {path}")]
    Open { message: String, path: PathBuf },
    #[error("ONNX model is not a valid {kind}: {message}: {path}")]
    Signature {
        kind: ModelKind,
        message: String,
        path: PathBuf,
    },
    #[error("bad input for ONNX model: {message}: {path}")]
    Input { message: String, path: PathBuf },
    #[error("ONNX Runtime failed ({message}): {path}")]
    Run { message: String, path: PathBuf },
    #[error("no model named {name:?} in the bundle (models: {known}): {dir}")]
    UnknownModel {
        name: String,
        known: String,
        dir: PathBuf,
    },
}

/// What a model file computes, and so which inputs and outputs it must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// skl2onnx's HistGradientBoostingClassifier with zipmap off: one float32 input `[n, d]`,
    /// outputs `label` (int64 `[n]`) and `probabilities` (float32 `[n, 2]`).
    Classifier,
    /// The candidate selector: inputs `tokens` (float32 `[b, k, t]`) and `mask` (bool `[b, k]`,
    /// true = a real candidate), output `scores` (float32 `[b, k]`).
    TokenScorer,
    /// A learned backbone's pointer policy ([`crate::learned`]): the token scorer's inputs, and
    /// outputs `scores` (float32 `[b, k]`) and `offsets` (float32 `[b, k, 2]`, a move relative
    /// to each token's reference point).
    TokenPolicy,
}

impl ModelKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ModelKind::Classifier => "classifier",
            ModelKind::TokenScorer => "token_scorer",
            ModelKind::TokenPolicy => "token_policy",
        }
    }

    /// Parses the manifest spelling (`"classifier"`, `"token_scorer"`).
    pub fn parse(s: &str) -> Option<ModelKind> {
        match s {
            "classifier" => Some(ModelKind::Classifier),
            "token_scorer" => Some(ModelKind::TokenScorer),
            "token_policy" => Some(ModelKind::TokenPolicy),
            _ => None,
        }
    }
}

impl std::fmt::Display for ModelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

const NO_WHEEL_HINT: &str = "pip install onnxruntime, or set ORT_DYLIB_PATH to libonnxruntime.so";

/// Exit status of [`FIND_LIBRARY_PY`] when there is no `onnxruntime` package to find.
const IMPORT_FAILED: i32 = 3;

/// Prints the wheel's `capi` folder, then the first sorted `libonnxruntime.so*` in it (or an
/// empty line). The wheel ships only the versioned name, so the glob is needed. The package is
/// found, not imported: `import onnxruntime` loads numpy and the library itself, which cost
/// 0.2–0.3 s of every `eval` on a 2-core machine; the runtime loads the library on its own.
const FIND_LIBRARY_PY: &str = "\
import glob, os, sys
from importlib.util import find_spec
try:
    spec = find_spec('onnxruntime')
except Exception as e:
    print(repr(e), file=sys.stderr)
    sys.exit(3)
if spec is None or not spec.submodule_search_locations:
    print(\"ModuleNotFoundError: No module named 'onnxruntime'\", file=sys.stderr)
    sys.exit(3)
capi = os.path.join(list(spec.submodule_search_locations)[0], 'capi')
found = sorted(glob.glob(os.path.join(capi, 'libonnxruntime.so*')))
print(capi)
print(found[0] if found else '')
";

/// Finds the ONNX Runtime shared library without loading it. `env_value` is the value of
/// `ORT_DYLIB_PATH` (empty counts as unset) and must name an existing file; otherwise `python`
/// is run as a subprocess to locate the `onnxruntime` wheel's library.
pub fn locate_library(env_value: Option<&str>, python: &str) -> Result<PathBuf, OrtError> {
    if let Some(value) = env_value.filter(|v| !v.is_empty()) {
        let path = PathBuf::from(value);
        if path.is_file() {
            return Ok(path);
        }
        return Err(OrtError::NotFound(format!(
            "ORT_DYLIB_PATH names no file: {value}"
        )));
    }
    let output = Command::new(python)
        .args(["-c", FIND_LIBRARY_PY])
        .output()
        .map_err(|e| {
            OrtError::NotFound(format!(
                "could not run {python} to look for the onnxruntime wheel ({e}; set PYTHON to \
                 the interpreter, or ORT_DYLIB_PATH to libonnxruntime.so)"
            ))
        })?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let last_stderr_line = stderr.lines().last().unwrap_or("").trim().to_string();
    match output.status.code() {
        Some(0) => {}
        Some(IMPORT_FAILED) => {
            return Err(OrtError::NotFound(format!(
                "{python} could not import onnxruntime ({NO_WHEEL_HINT}; {last_stderr_line})"
            )));
        }
        _ => {
            return Err(OrtError::NotFound(format!(
                "{python} failed while looking for onnxruntime ({}: {last_stderr_line}; \
                 set ORT_DYLIB_PATH to libonnxruntime.so)",
                output.status
            )));
        }
    }
    let mut lines = stdout.lines();
    let capi = lines.next().unwrap_or("").trim();
    match lines.next().map(str::trim) {
        Some(found) if !found.is_empty() => Ok(PathBuf::from(found)),
        _ => Err(OrtError::NotFound(format!(
            "the onnxruntime wheel of {python} has no libonnxruntime.so* ({NO_WHEEL_HINT}): {capi}"
        ))),
    }
}

struct Runtime {
    path: PathBuf,
    env: Environment,
}

fn runtime() -> Result<&'static Runtime, OrtError> {
    static RUNTIME: OnceLock<Result<Runtime, OrtError>> = OnceLock::new();
    RUNTIME
        .get_or_init(start_runtime)
        .as_ref()
        .map_err(Clone::clone)
}

fn start_runtime() -> Result<Runtime, OrtError> {
    let env_value = std::env::var_os("ORT_DYLIB_PATH").map(|v| v.to_string_lossy().into_owned());
    let python = std::env::var("PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".to_string());
    let path = locate_library(env_value.as_deref(), &python)?;
    let load_error = |message: String| OrtError::Load {
        message,
        path: path.clone(),
    };
    let env = ort::init_from(&path)
        .map_err(|e| load_error(e.to_string()))?
        .with_name("raco")
        .with_telemetry(false)
        .build()
        .map_err(|e| load_error(e.to_string()))?;
    Ok(Runtime { path, env })
}

/// Loads ONNX Runtime and creates the process's environment, once. The first result, success
/// or error, is returned to every later caller; on success it is the library's path.
pub fn init() -> Result<&'static Path, OrtError> {
    runtime().map(|r| r.path.as_path())
}

/// One ONNX Runtime session whose signature was checked against its [`ModelKind`].
#[derive(Debug)]
pub struct Model {
    session: Session,
    path: PathBuf,
    kind: ModelKind,
    /// The classifier's input name (read from the model); `tokens` for a token scorer.
    input: String,
    /// The feature axis (`d`, or `t` for tokens) when the model declares a static size.
    n_features: Option<usize>,
}

impl Model {
    /// Opens `path` with one intra- and one inter-op thread and no spinning, and checks its
    /// signature. `n_features`, when given, must agree with the model's static feature axis if
    /// it declares one.
    pub fn open(
        path: &Path,
        kind: ModelKind,
        n_features: Option<usize>,
    ) -> Result<Model, OrtError> {
        let env = &runtime()?.env;
        let open_error = |e: ort::Error| OrtError::Open {
            message: e.to_string(),
            path: path.to_path_buf(),
        };
        if !path.is_file() {
            return Err(OrtError::Open {
                message: "no such file".to_string(),
                path: path.to_path_buf(),
            });
        }
        let session = single_threaded(env)
            .and_then(|mut b| b.commit_from_file(path))
            .map_err(open_error)?;
        let signature = check_signature(session.inputs(), session.outputs(), kind);
        let (input, declared) = signature.map_err(|message| OrtError::Signature {
            kind,
            message,
            path: path.to_path_buf(),
        })?;
        let mismatch = match (n_features, declared) {
            (Some(want), Some(declared)) if want != declared => Some(format!(
                "input {input:?} has {declared} features on its last axis, expected {want} \
                 (the bundle's feature list)"
            )),
            // A dynamic feature axis would take rows of any width: the feature list could not
            // be checked against the model at all.
            (Some(want), None) => Some(format!(
                "input {input:?} has a dynamic feature axis, expected a fixed {want} (the \
                 bundle's feature list)"
            )),
            _ => None,
        };
        if let Some(message) = mismatch {
            return Err(OrtError::Signature {
                kind,
                message,
                path: path.to_path_buf(),
            });
        }
        Ok(Model {
            session,
            path: path.to_path_buf(),
            kind,
            input,
            n_features: declared.or(n_features),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// The number of features per row (classifier) or per token (token scorer), when known.
    pub fn n_features(&self) -> Option<usize> {
        self.n_features
    }

    fn input_error(&self, message: String) -> OrtError {
        OrtError::Input {
            message,
            path: self.path.clone(),
        }
    }

    fn check_kind(&self, want: ModelKind) -> Result<(), OrtError> {
        if self.kind == want {
            return Ok(());
        }
        Err(self.input_error(format!("called as a {want}, but it is a {}", self.kind)))
    }

    fn check_width(&self, what: &str, got: usize) -> Result<(), OrtError> {
        match self.n_features {
            Some(want) if want != got => {
                Err(self.input_error(format!("{what} = {got}, the model takes {want} features")))
            }
            _ => Ok(()),
        }
    }

    /// P(class 1) for each of the `rows.len() / d` rows (row-major, NaN = missing), in one
    /// `run` call.
    pub fn predict_proba(&mut self, rows: &[f32], d: usize) -> Result<Vec<f32>, OrtError> {
        self.check_kind(ModelKind::Classifier)?;
        self.check_width("d", d)?;
        if d == 0 || !rows.len().is_multiple_of(d) {
            return Err(self.input_error(format!(
                "{} values are not whole rows of d = {d}",
                rows.len()
            )));
        }
        let n = rows.len() / d;
        if n == 0 {
            return Ok(Vec::new());
        }
        let tensor =
            TensorRef::from_array_view(([n, d], rows)).map_err(|e| run_error(&self.path, e))?;
        let result = self
            .session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| run_error(&self.path, e));
        let outputs = result?;
        let probabilities = outputs
            .get("probabilities")
            .map(|v| v.try_extract_tensor::<f32>());
        let (shape, values) = match probabilities {
            Some(Ok(extracted)) => extracted,
            Some(Err(e)) => return Err(run_error(&self.path, e)),
            None => return Err(run_error(&self.path, "no output `probabilities`")),
        };
        if shape[..] != [n as i64, 2] {
            return Err(run_error(
                &self.path,
                format!("`probabilities` has shape {shape}, expected [{n}, 2]"),
            ));
        }
        Ok(values.chunks_exact(2).map(|p| p[1]).collect())
    }

    /// Scores `b` groups of `k` candidates with `t` token features each; `mask` is `[b, k]`
    /// with true for real candidates. Returns `[b, k]` scores, row-major.
    pub fn score_tokens(
        &mut self,
        tokens: &[f32],
        mask: &[bool],
        b: usize,
        k: usize,
        t: usize,
    ) -> Result<Vec<f32>, OrtError> {
        self.check_kind(ModelKind::TokenScorer)?;
        self.run_tokens(tokens, mask, [b, k, t], false)
            .map(|(scores, _)| scores)
    }

    /// A token policy's `[b, k]` scores and `[b, k, 2]` offsets (row-major), inputs as for
    /// [`Model::score_tokens`].
    pub fn policy_tokens(
        &mut self,
        tokens: &[f32],
        mask: &[bool],
        b: usize,
        k: usize,
        t: usize,
    ) -> Result<(Vec<f32>, Vec<f32>), OrtError> {
        self.check_kind(ModelKind::TokenPolicy)?;
        self.run_tokens(tokens, mask, [b, k, t], true)
    }

    fn run_tokens(
        &mut self,
        tokens: &[f32],
        mask: &[bool],
        [b, k, t]: [usize; 3],
        with_offsets: bool,
    ) -> Result<(Vec<f32>, Vec<f32>), OrtError> {
        self.check_width("t", t)?;
        if tokens.len() != b * k * t || mask.len() != b * k {
            return Err(self.input_error(format!(
                "tokens has {} values and mask {}, expected b*k*t = {} and b*k = {} for \
                 [b, k, t] = [{b}, {k}, {t}]",
                tokens.len(),
                mask.len(),
                b * k * t,
                b * k
            )));
        }
        if b * k == 0 {
            return Ok((Vec::new(), Vec::new()));
        }
        let tokens = TensorRef::from_array_view(([b, k, t], tokens))
            .map_err(|e| run_error(&self.path, e))?;
        let mask =
            TensorRef::from_array_view(([b, k], mask)).map_err(|e| run_error(&self.path, e))?;
        let result = self
            .session
            .run(ort::inputs!["tokens" => tokens, "mask" => mask])
            .map_err(|e| run_error(&self.path, e));
        let outputs = result?;
        let scores = outputs.get("scores").map(|v| v.try_extract_tensor::<f32>());
        let (shape, values) = match scores {
            Some(Ok(extracted)) => extracted,
            Some(Err(e)) => return Err(run_error(&self.path, e)),
            None => return Err(run_error(&self.path, "no output `scores`")),
        };
        if shape[..] != [b as i64, k as i64] {
            return Err(run_error(
                &self.path,
                format!("`scores` has shape {shape}, expected [{b}, {k}]"),
            ));
        }
        let scores = values.to_vec();
        if !with_offsets {
            return Ok((scores, Vec::new()));
        }
        let (shape, values) = match outputs
            .get("offsets")
            .map(|v| v.try_extract_tensor::<f32>())
        {
            Some(Ok(extracted)) => extracted,
            Some(Err(e)) => return Err(run_error(&self.path, e)),
            None => return Err(run_error(&self.path, "no output `offsets`")),
        };
        if shape[..] != [b as i64, k as i64, 2] {
            return Err(run_error(
                &self.path,
                format!("`offsets` has shape {shape}, expected [{b}, {k}, 2]"),
            ));
        }
        Ok((scores, values.to_vec()))
    }
}

/// The session options, chosen once for every model (docs/raco.md, "ONNX Runtime sessions"):
/// - one intra- and one inter-op thread and no spinning: parallelism comes from running chunks
///   of episodes on rayon workers, and ONNX Runtime's own pools (or spinning threads) would
///   fight them for the same cores;
/// - the basic graph optimisations only (`Level1`: constant folding, redundant nodes and ONNX
///   Runtime's simple fusions). The extended ones (`Level2`/`Level3`, its default) fuse the
///   selector's residual adds and layer norms into `SkipLayerNormalization`, whose CPU kernel made
///   the selector about 1.4x slower (docs/performance.md, "ONNX Runtime's graph optimisations").
///   Leaving them out changes no other model's output bits, and the selector's in the last bits
///   only (at most 3.6e-7 where measured). One named level, not `Level3` less a list of fusion
///   names, so that a fusion a newer ONNX Runtime adds at the extended levels cannot change the
///   bits unnoticed;
/// - no memory pattern: a chunk's batch has a different number of rows at each call (the
///   episodes still running at that phase; the selector's padded token count), and a pattern
///   planned for one shape is thrown away at the next.
fn single_threaded(env: &Environment) -> Result<SessionBuilder, ort::Error> {
    Ok(Session::builder(env)?
        .with_intra_threads(1)?
        .with_inter_threads(1)?
        .with_intra_op_spinning(false)?
        .with_inter_op_spinning(false)?
        .with_optimization_level(GraphOptimizationLevel::Level1)?
        .with_memory_pattern(false)?)
}

fn run_error(path: &Path, e: impl std::fmt::Display) -> OrtError {
    OrtError::Run {
        message: e.to_string(),
        path: path.to_path_buf(),
    }
}

/// What an input or output must be: element type and rank.
struct Want {
    name: &'static str,
    ty: TensorElementType,
    rank: usize,
}

/// ONNX's spelling of an element type (`ort` prints Rust's: `f32`, `i64`).
fn type_name(ty: TensorElementType) -> String {
    match ty {
        TensorElementType::Float32 => "float32".to_string(),
        TensorElementType::Float64 => "float64".to_string(),
        TensorElementType::Int64 => "int64".to_string(),
        TensorElementType::Int32 => "int32".to_string(),
        TensorElementType::Bool => "bool".to_string(),
        TensorElementType::String => "string".to_string(),
        other => format!("{other:?}").to_lowercase(),
    }
}

fn describe(dtype: &ValueType) -> String {
    match dtype {
        ValueType::Tensor { ty, shape, .. } => {
            let dims: Vec<String> = shape
                .iter()
                .map(|d| {
                    if *d < 0 {
                        "?".to_string()
                    } else {
                        d.to_string()
                    }
                })
                .collect();
            format!("{} [{}]", type_name(*ty), dims.join(", "))
        }
        ValueType::Sequence(inner) => format!("a sequence of {}", describe(inner)),
        ValueType::Map { key, value } => {
            format!("a map {} -> {}", type_name(*key), type_name(*value))
        }
        ValueType::Optional(inner) => format!("an optional {}", describe(inner)),
    }
}

/// `"name" type [dims]` of each outlet, for error messages.
fn names(outlets: &[Outlet]) -> String {
    let names: Vec<String> = outlets
        .iter()
        .map(|o| format!("{:?} {}", o.name(), describe(o.dtype())))
        .collect();
    names.join(", ")
}

/// Checks `outlet` against `want`, returning its shape (`-1` for dynamic axes).
fn check_outlet<'a>(role: &str, outlet: &'a Outlet, want: &Want) -> Result<&'a [i64], String> {
    let found = describe(outlet.dtype());
    let expected = format!("{} of rank {}", type_name(want.ty), want.rank);
    match outlet.dtype() {
        ValueType::Tensor { ty, shape, .. } if *ty == want.ty && shape.len() == want.rank => {
            Ok(&shape[..])
        }
        _ => Err(format!(
            "{role} {:?} should be {expected}, found {found}",
            outlet.name()
        )),
    }
}

fn find<'a>(
    role: &str,
    outlets: &'a [Outlet],
    want: &Want,
    hint: &str,
) -> Result<&'a [i64], String> {
    match outlets.iter().find(|o| o.name() == want.name) {
        Some(outlet) => check_outlet(role, outlet, want),
        None => Err(format!(
            "no {role} {:?} ({} of rank {}); the model's {role}s are: {}{hint}",
            want.name,
            type_name(want.ty),
            want.rank,
            names(outlets)
        )),
    }
}

/// The runtime batches rows (episodes' anchors, candidate sets), so axis 0 must be dynamic.
fn dynamic_batch(name: &str, shape: &[i64]) -> Result<(), String> {
    match shape.first() {
        Some(&n) if n >= 0 => Err(format!(
            "input {name:?}: expected a dynamic batch axis (?), found a fixed size {n}"
        )),
        _ => Ok(()),
    }
}

fn static_dim(dim: i64) -> Option<usize> {
    usize::try_from(dim).ok()
}

/// Checks inputs and outputs for `kind`; returns the feature input's name and its static
/// feature-axis size, if declared.
fn check_signature(
    inputs: &[Outlet],
    outputs: &[Outlet],
    kind: ModelKind,
) -> Result<(String, Option<usize>), String> {
    match kind {
        ModelKind::Classifier => {
            let [input] = inputs else {
                return Err(format!(
                    "expected exactly one input (float32 [n, d]), found {}: {}",
                    inputs.len(),
                    names(inputs)
                ));
            };
            let want_input = Want {
                name: "input",
                ty: TensorElementType::Float32,
                rank: 2,
            };
            let shape = check_outlet("input", input, &want_input)?;
            // raco_training and skl2onnx name it "input"; another name means another exporter
            // (or a model for another runtime), whose column order nothing vouches for.
            if input.name() != want_input.name {
                return Err(format!(
                    "input {:?}: expected the name \"input\" (float32 [?, d]), found {:?} {}",
                    input.name(),
                    input.name(),
                    describe(input.dtype())
                ));
            }
            dynamic_batch(input.name(), shape)?;
            let zipmap = "; was it converted with options={id(clf): {\"zipmap\": False}}?";
            find(
                "output",
                outputs,
                &Want {
                    name: "label",
                    ty: TensorElementType::Int64,
                    rank: 1,
                },
                zipmap,
            )?;
            let probabilities = find(
                "output",
                outputs,
                &Want {
                    name: "probabilities",
                    ty: TensorElementType::Float32,
                    rank: 2,
                },
                zipmap,
            )?;
            if let Some(classes) = static_dim(probabilities[1])
                && classes != 2
            {
                return Err(format!(
                    "output \"probabilities\" should have 2 classes, found {classes}"
                ));
            }
            Ok((input.name().to_string(), static_dim(shape[1])))
        }
        ModelKind::TokenScorer | ModelKind::TokenPolicy => {
            let tokens = Want {
                name: "tokens",
                ty: TensorElementType::Float32,
                rank: 3,
            };
            let mask = Want {
                name: "mask",
                ty: TensorElementType::Bool,
                rank: 2,
            };
            if let Some(extra) = inputs
                .iter()
                .find(|o| o.name() != tokens.name && o.name() != mask.name)
            {
                return Err(format!(
                    "unexpected input {:?} ({}); a token scorer takes only \"tokens\" and \"mask\"",
                    extra.name(),
                    describe(extra.dtype())
                ));
            }
            let token_shape = find("input", inputs, &tokens, "")?;
            dynamic_batch(tokens.name, token_shape)?;
            dynamic_batch(mask.name, find("input", inputs, &mask, "")?)?;
            find(
                "output",
                outputs,
                &Want {
                    name: "scores",
                    ty: TensorElementType::Float32,
                    rank: 2,
                },
                "",
            )?;
            if kind == ModelKind::TokenPolicy {
                find(
                    "output",
                    outputs,
                    &Want {
                        name: "offsets",
                        ty: TensorElementType::Float32,
                        rank: 3,
                    },
                    "",
                )?;
            }
            Ok((tokens.name.to_string(), static_dim(token_shape[2])))
        }
    }
}

/// `open` of every spec, on the calling thread and up to `threads - 1` scoped threads (fewer
/// when the system refuses one), each taking the next spec; the results in `specs`' order, so
/// the error told is the first there, whichever finished first.
fn open_side_by_side<T: Send>(
    specs: &[PoolModel],
    threads: usize,
    open: impl Fn(&PoolModel) -> Result<T, OrtError> + Sync,
) -> Result<Vec<T>, OrtError> {
    let next = AtomicUsize::new(0);
    let work = || {
        let mut mine = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(spec) = specs.get(i) else {
                return mine;
            };
            mine.push((i, open(spec)));
        }
    };
    let mut opened: Vec<_> = std::thread::scope(|scope| {
        let others: Vec<_> = (1..threads.clamp(1, specs.len().max(1)))
            .map_while(|_| std::thread::Builder::new().spawn_scoped(scope, work).ok())
            .collect();
        let mut all = work();
        for h in others {
            all.extend(h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
        }
        all
    });
    // Back into `specs`' order, so that the first error there is the one told.
    opened.sort_by_key(|(i, _)| *i);
    opened.into_iter().map(|(_, m)| m).collect()
}

/// Opens one bundle model, its signature errors naming it.
fn open_spec(s: &PoolModel) -> Result<(String, Model), OrtError> {
    let model = Model::open(&s.path, s.kind, Some(s.n_features)).map_err(|e| match e {
        OrtError::Signature {
            kind,
            message,
            path,
        } => OrtError::Signature {
            kind,
            message: format!("bundle model {}, {message}", s.name),
            path,
        },
        other => other,
    })?;
    Ok((s.name.clone(), model))
}

/// A model of a [`ModelPool`]: its name in the bundle, file, kind and feature count.
#[derive(Debug, Clone, PartialEq)]
pub struct PoolModel {
    pub name: String,
    pub path: PathBuf,
    pub kind: ModelKind,
    pub n_features: usize,
}

/// One session per bundle model, owned by one thread at a time.
#[derive(Debug)]
pub struct WorkerModels {
    models: Vec<(String, Model)>,
    dir: PathBuf,
}

impl WorkerModels {
    /// Opens a session per spec, on the calling thread and on up to `threads - 1` scoped
    /// threads of its own (not rayon's: a rayon worker waiting for them could take up a job
    /// that waits for this pool), each taking the next model ([`open_side_by_side`]). The
    /// first set, opened before any flight while the workers would sit idle, uses one thread
    /// per rayon thread; a worker's own later set, opened while the others fly, uses one. The
    /// error, if any, is the first in `specs`' order (the models after a bad one are opened
    /// too).
    fn open(specs: &[PoolModel], dir: &Path, threads: usize) -> Result<WorkerModels, OrtError> {
        Ok(WorkerModels {
            models: open_side_by_side(specs, threads, open_spec)?,
            dir: dir.to_path_buf(),
        })
    }

    /// The session of the bundle model `name`.
    pub fn model(&mut self, name: &str) -> Result<&mut Model, OrtError> {
        if let Some(i) = self.models.iter().position(|(n, _)| n == name) {
            return Ok(&mut self.models[i].1);
        }
        let known: Vec<&str> = self.models.iter().map(|(n, _)| n.as_str()).collect();
        Err(OrtError::UnknownModel {
            name: name.to_string(),
            known: known.join(", "),
            dir: self.dir.clone(),
        })
    }

    /// [`Model::predict_proba`] of the classifier `name`.
    pub fn predict_proba(
        &mut self,
        name: &str,
        rows: &[f32],
        d: usize,
    ) -> Result<Vec<f32>, OrtError> {
        self.model(name)?.predict_proba(rows, d)
    }

    /// [`Model::policy_tokens`] of the token policy `name`.
    pub fn policy_tokens(
        &mut self,
        name: &str,
        tokens: &[f32],
        mask: &[bool],
        [b, k, t]: [usize; 3],
    ) -> Result<(Vec<f32>, Vec<f32>), OrtError> {
        self.model(name)?.policy_tokens(tokens, mask, b, k, t)
    }

    /// [`Model::score_tokens`] of the token scorer `name`.
    pub fn score_tokens(
        &mut self,
        name: &str,
        tokens: &[f32],
        mask: &[bool],
        b: usize,
        k: usize,
        t: usize,
    ) -> Result<Vec<f32>, OrtError> {
        self.model(name)?.score_tokens(tokens, mask, b, k, t)
    }
}

/// Sessions for many threads. [`ModelPool::with`] lends a [`WorkerModels`] from a free list, or
/// opens a new one when all are in use, so the pool grows to the number of threads that ever
/// run at once (one set of sessions per rayon worker, never one per episode).
#[derive(Debug)]
pub struct ModelPool {
    specs: Vec<PoolModel>,
    dir: PathBuf,
    free: Mutex<Vec<WorkerModels>>,
    created: AtomicUsize,
}

impl ModelPool {
    /// Initialises ONNX Runtime and opens one set of sessions now (as [`ModelPool::ensure_open`]
    /// does), so that a bad model file fails here rather than mid-run. `dir` names the bundle in
    /// errors.
    pub fn open(specs: Vec<PoolModel>, dir: &Path) -> Result<ModelPool, OrtError> {
        let pool = ModelPool::deferred(specs, dir);
        pool.ensure_open()?;
        Ok(pool)
    }

    /// A pool that opens nothing yet: ONNX Runtime is initialised (which may run `$PYTHON` to find
    /// the library) and the first set of sessions opened by [`ModelPool::ensure_open`] or the
    /// first [`ModelPool::with`]. For a run that may never call a model (RACO-Base with a bundle
    /// named only for its identity), which then pays for none of it.
    pub fn deferred(specs: Vec<PoolModel>, dir: &Path) -> ModelPool {
        ModelPool {
            specs,
            dir: dir.to_path_buf(),
            free: Mutex::new(Vec::new()),
            created: AtomicUsize::new(0),
        }
    }

    /// Opens the first set of sessions if none is open yet, so that a bad model file fails before
    /// a run starts, not inside it: from the calling thread, its models side by side on up to
    /// one thread per rayon thread (`WorkerModels::open`). With more than one bad
    /// model the error is the first in the pool's order (the bundle's models by name). A no-op
    /// for a pool made by [`ModelPool::open`].
    pub fn ensure_open(&self) -> Result<(), OrtError> {
        let mut free = self.free.lock().unwrap_or_else(|p| p.into_inner());
        if self.created.load(Ordering::Relaxed) > 0 {
            return Ok(());
        }
        init()?;
        let threads = rayon::current_num_threads();
        free.push(WorkerModels::open(&self.specs, &self.dir, threads)?);
        self.created.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    /// Runs `f` with a set of sessions that no other thread uses meanwhile.
    pub fn with<R>(
        &self,
        f: impl FnOnce(&mut WorkerModels) -> Result<R, OrtError>,
    ) -> Result<R, OrtError> {
        // A panic inside `f` drops that worker instead of returning it, so a poisoned list
        // still holds only sound workers.
        let taken = self.free.lock().unwrap_or_else(|p| p.into_inner()).pop();
        let mut worker = match taken {
            Some(worker) => worker,
            None => {
                init()?;
                let worker = WorkerModels::open(&self.specs, &self.dir, 1)?;
                self.created.fetch_add(1, Ordering::Relaxed);
                worker
            }
        };
        let result = f(&mut worker);
        self.free
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(worker);
        result
    }

    /// How many sets of sessions the pool has opened so far.
    pub fn workers_created(&self) -> usize {
        self.created.load(Ordering::Relaxed)
    }

    pub fn models(&self) -> &[PoolModel] {
        &self.specs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(name: &str) -> PoolModel {
        PoolModel {
            name: name.to_string(),
            path: PathBuf::from(format!("{name}.onnx")),
            kind: ModelKind::Classifier,
            n_features: 1,
        }
    }

    /// The first spec's error is told even when it comes last in time: the first spec fails
    /// only after the others have failed (they wait for nothing, it waits until they are done).
    #[test]
    fn side_by_side_tells_the_first_error_in_spec_order() {
        let specs: Vec<PoolModel> = ["a", "b", "c", "d"].map(spec).to_vec();
        let failed = AtomicUsize::new(0);
        let open = |s: &PoolModel| -> Result<String, OrtError> {
            if s.name == "a" {
                let t = std::time::Instant::now();
                while failed.load(Ordering::SeqCst) < 3 && t.elapsed().as_secs() < 5 {
                    std::thread::yield_now();
                }
            } else {
                failed.fetch_add(1, Ordering::SeqCst);
            }
            Err(OrtError::Open {
                message: s.name.clone(),
                path: s.path.clone(),
            })
        };
        for threads in [2, 4] {
            failed.store(0, Ordering::SeqCst);
            let e = open_side_by_side(&specs, threads, open).unwrap_err();
            assert_eq!(
                e.to_string(),
                "could not open ONNX model (a): a.onnx",
                "{threads}"
            );
        }
        // Every result comes back, in order, on any number of threads.
        for threads in [0, 1, 3, 8] {
            let names = open_side_by_side(&specs, threads, |s| Ok(s.name.clone())).unwrap();
            assert_eq!(names, ["a", "b", "c", "d"], "{threads}");
        }
    }
}
