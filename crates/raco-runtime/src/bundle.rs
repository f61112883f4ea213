//! The model bundle: one folder holding RACO's trained models and what they were trained on.
//!
//! A bundle is written by the training code (Python) and read here; `manifest.json` is the
//! contract between the two, and this comment is its reference:
//!
//! ```json
//! {
//!   "format": "raco-bundle/1",
//!   "models": {
//!     "<name>": {
//!       "file": "pre_gate.onnx",            // a file name inside the bundle folder
//!       "kind": "classifier",               // or "token_scorer"
//!       "features": ["f1", "f2"],           // ordered input features (token features for a scorer)
//!       "schema_hash": "<16 hex>",          // schema_hash(features), below
//!       "sha256": "<64 hex>",               // of the .onnx file
//!       "max_candidates": 32                // positive integer: required for token_scorer, optional otherwise
//!     }
//!   },
//!   "thresholds": { "<name>": 0.55 },       // optional; numbers only
//!   "provenance": {                         // required; any JSON object, typically
//!     "data_hash": "...", "seed": 17, "code_revision": "...", "created_by": "..."
//!   },
//!   "backbone": {                           // optional: the backbone it was trained for
//!     "kind": "simulated", "name": "simulated-hett", "sha256": "<64 hex>" | null
//!   }
//! }
//! ```
//!
//! Unknown keys at the top level or in a model entry are refused (a misspelt `max_candidate`
//! would otherwise vanish silently); `provenance` is free-form.
//!
//! [`Bundle::load`] refuses a bundle the runtime cannot use safely: a wrong format tag, a missing
//! required model, a model of the wrong kind, a feature list that differs from the runtime's
//! (named by the first differing position, so a renamed or reordered feature is caught rather
//! than silently fed the wrong column), a `schema_hash` that does not match its own feature
//! list, and a missing or modified `.onnx` file. Models the runtime does not ask for are
//! allowed and listed by [`Bundle::unused_models`].

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

use lguvi_core::hash::sha256_hex;
use lguvi_core::model::one_line;
use serde_json::{Map, Value};

use crate::onnx::{ModelKind, ModelPool, OrtError, PoolModel};

/// The manifest's `format` tag this runtime reads.
pub const BUNDLE_FORMAT: &str = "raco-bundle/1";

/// The version line hashed in front of the feature names by [`schema_hash`].
pub const FEATURES_TAG: &str = "raco-features/1";

/// Identifies an ordered feature list: the first 16 hex digits of the sha256 of
/// `"raco-features/1\n"` followed by the names joined with `"\n"`. Python writes manifests with
/// exactly this one-liner:
///
/// ```python
/// hashlib.sha256(("raco-features/1\n" + "\n".join(features)).encode()).hexdigest()[:16]
/// ```
pub fn schema_hash(features: &[&str]) -> String {
    let text = format!("{FEATURES_TAG}\n{}", features.join("\n"));
    sha256_hex(text.as_bytes())[..16].to_string()
}

/// A model the runtime needs from a bundle, with the feature order its code produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpectedModel<'a> {
    pub name: &'a str,
    pub kind: ModelKind,
    pub features: &'a [&'a str],
    /// When false, a bundle without this model is accepted (the runtime runs without it).
    pub required: bool,
}

/// One model entry of a loaded manifest, its file verified.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    pub name: String,
    /// The `.onnx` file, joined onto the bundle folder.
    pub path: PathBuf,
    pub kind: ModelKind,
    pub features: Vec<String>,
    pub schema_hash: String,
    pub sha256: String,
    pub max_candidates: Option<usize>,
}

#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    // `error`, not `source`: the cause is in the message already, and anyhow's `{:#}` would
    // print a source a second time after the path.
    #[error("cannot read the bundle manifest ({error}): {path}")]
    Read {
        error: std::io::Error,
        path: PathBuf,
    },
    #[error("bundle manifest is not valid JSON ({message}): {path}")]
    Json { message: String, path: PathBuf },
    #[error("bundle manifest field `{field}`: {message}: {path}")]
    Field {
        field: String,
        message: String,
        path: PathBuf,
    },
    #[error("bundle format is {found:?}, this runtime reads {BUNDLE_FORMAT:?}: {path}")]
    Format { found: String, path: PathBuf },
    #[error("bundle has no model {name:?}, which the runtime requires (models: {present}): {path}")]
    MissingModel {
        name: String,
        present: String,
        path: PathBuf,
    },
    #[error(
        "bundle model {name}: kind is {found} in the bundle but {expected} in the runtime: {path}"
    )]
    Kind {
        name: String,
        found: ModelKind,
        expected: ModelKind,
        path: PathBuf,
    },
    #[error("bundle model {name}: {detail} (schema {bundle_schema} vs {runtime_schema}): {path}")]
    Features {
        name: String,
        detail: String,
        bundle_schema: String,
        runtime_schema: String,
        path: PathBuf,
    },
    #[error(
        "bundle model {name}: schema_hash is {found} but its feature list hashes to {computed} \
         (edited by hand?): {path}"
    )]
    SchemaHash {
        name: String,
        found: String,
        computed: String,
        path: PathBuf,
    },
    #[error("bundle model {name}: model file is missing: {path}")]
    MissingFile { name: String, path: PathBuf },
    #[error("bundle model {name}: cannot read the model file ({error}): {path}")]
    ReadFile {
        name: String,
        error: std::io::Error,
        path: PathBuf,
    },
    #[error(
        "bundle model {name}: file has sha256 {found}, the manifest says {expected} (changed \
         after the bundle was written): {path}"
    )]
    Sha256 {
        name: String,
        found: String,
        expected: String,
        path: PathBuf,
    },
}

/// A loaded and verified bundle folder.
#[derive(Debug, Clone)]
pub struct Bundle {
    dir: PathBuf,
    manifest_path: PathBuf,
    models: BTreeMap<String, ModelSpec>,
    unused: Vec<String>,
    thresholds: BTreeMap<String, f64>,
    provenance: Value,
    manifest_sha256: String,
    backbone: Option<crate::backbone::BackboneIdentity>,
}

const TOP_KEYS: [&str; 5] = ["format", "models", "thresholds", "provenance", "backbone"];
const MODEL_KEYS: [&str; 6] = [
    "file",
    "kind",
    "features",
    "schema_hash",
    "sha256",
    "max_candidates",
];

/// Reads typed fields out of the manifest, naming the JSON path of anything wrong.
struct Fields<'p> {
    manifest: &'p Path,
}

impl Fields<'_> {
    /// Field names and messages may quote the manifest's keys: their control characters are
    /// escaped so that the error stays on one line.
    fn error(&self, field: &str, message: impl Into<String>) -> BundleError {
        BundleError::Field {
            field: one_line(field).into_owned(),
            message: one_line(&message.into()).into_owned(),
            path: self.manifest.to_path_buf(),
        }
    }

    fn object<'v>(
        &self,
        value: &'v Value,
        field: &str,
    ) -> Result<&'v Map<String, Value>, BundleError> {
        value.as_object().ok_or_else(|| {
            self.error(
                field,
                format!("expected an object, found {}", kind_of(value)),
            )
        })
    }

    fn get<'v>(
        &self,
        obj: &'v Map<String, Value>,
        key: &str,
        at: &str,
    ) -> Result<&'v Value, BundleError> {
        obj.get(key)
            .ok_or_else(|| self.error(&join(at, key), "missing"))
    }

    fn string<'v>(&self, value: &'v Value, field: &str) -> Result<&'v str, BundleError> {
        value.as_str().ok_or_else(|| {
            self.error(
                field,
                format!("expected a string, found {}", kind_of(value)),
            )
        })
    }

    fn only_keys(
        &self,
        obj: &Map<String, Value>,
        known: &[&str],
        at: &str,
    ) -> Result<(), BundleError> {
        match obj.keys().find(|k| !known.contains(&k.as_str())) {
            Some(key) => Err(self.error(
                &join(at, key),
                format!("unknown field (known: {})", known.join(", ")),
            )),
            None => Ok(()),
        }
    }

    fn hex_field(&self, value: &Value, field: &str, len: usize) -> Result<String, BundleError> {
        let s = self.string(value, field)?;
        if s.len() != len || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(self.error(field, format!("expected {len} hex digits, found {s:?}")));
        }
        Ok(s.to_ascii_lowercase())
    }

    fn model(&self, dir: &Path, name: &str, value: &Value) -> Result<ModelSpec, BundleError> {
        let at = format!("models.{name}");
        let obj = self.object(value, &at)?;
        self.only_keys(obj, &MODEL_KEYS, &at)?;

        let file_field = join(&at, "file");
        let file = self.string(self.get(obj, "file", &at)?, &file_field)?;
        let mut components = Path::new(file).components();
        if !matches!(
            (components.next(), components.next()),
            (Some(Component::Normal(_)), None)
        ) || file.chars().any(char::is_control)
        {
            return Err(self.error(
                &file_field,
                format!("expected a file name inside the bundle folder, found {file:?}"),
            ));
        }

        let kind_field = join(&at, "kind");
        let kind_text = self.string(self.get(obj, "kind", &at)?, &kind_field)?;
        let kind = ModelKind::parse(kind_text).ok_or_else(|| {
            self.error(
                &kind_field,
                format!("expected \"classifier\" or \"token_scorer\", found {kind_text:?}"),
            )
        })?;

        let features_field = join(&at, "features");
        let list = self.get(obj, "features", &at)?;
        let list = list.as_array().ok_or_else(|| {
            self.error(
                &features_field,
                format!("expected an array of names, found {}", kind_of(list)),
            )
        })?;
        let features = list
            .iter()
            .enumerate()
            .map(|(i, v)| {
                Ok(self
                    .string(v, &format!("{features_field}[{i}]"))?
                    .to_string())
            })
            .collect::<Result<Vec<String>, BundleError>>()?;
        if features.is_empty() {
            return Err(self.error(&features_field, "empty feature list"));
        }
        // Names are joined with "\n" for the schema hash, so they must not contain one.
        for (i, feature) in features.iter().enumerate() {
            if feature.is_empty() || feature.contains('\n') {
                return Err(self.error(
                    &format!("{features_field}[{i}]"),
                    format!("expected a non-empty name without newlines, found {feature:?}"),
                ));
            }
            if features[..i].contains(feature) {
                return Err(self.error(
                    &format!("{features_field}[{i}]"),
                    format!("duplicate feature name {feature:?}"),
                ));
            }
        }

        let schema_hash = self.hex_field(
            self.get(obj, "schema_hash", &at)?,
            &join(&at, "schema_hash"),
            16,
        )?;
        let sha256 = self.hex_field(self.get(obj, "sha256", &at)?, &join(&at, "sha256"), 64)?;

        let max_field = join(&at, "max_candidates");
        let max_candidates = match obj.get("max_candidates") {
            None if kind == ModelKind::TokenScorer => {
                return Err(self.error(&max_field, "missing (required for a token_scorer)"));
            }
            None => None,
            Some(v) => match v.as_u64().and_then(|n| usize::try_from(n).ok()) {
                Some(n) if n > 0 => Some(n),
                _ => {
                    return Err(self.error(
                        &max_field,
                        format!("expected a positive integer, found {v}"),
                    ));
                }
            },
        };

        Ok(ModelSpec {
            name: name.to_string(),
            path: dir.join(file),
            kind,
            features,
            schema_hash,
            sha256,
            max_candidates,
        })
    }
}

fn join(at: &str, key: &str) -> String {
    if at.is_empty() {
        key.to_string()
    } else {
        format!("{at}.{key}")
    }
}

fn kind_of(value: &Value) -> &'static str {
    match value {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Describes the first difference between the bundle's and the runtime's feature lists.
fn feature_difference(bundle: &[String], runtime: &[&str]) -> Option<String> {
    if let Some(i) = bundle
        .iter()
        .zip(runtime)
        .position(|(b, r)| b.as_str() != *r)
    {
        return Some(format!(
            "feature {i} is {:?} in the bundle but {:?} in the runtime",
            bundle[i], runtime[i]
        ));
    }
    let (nb, nr) = (bundle.len(), runtime.len());
    if nb < nr {
        return Some(format!(
            "the bundle has {nb} features, the runtime {nr}: feature {nb} {:?} is missing from the bundle",
            runtime[nb]
        ));
    }
    if nb > nr {
        return Some(format!(
            "the bundle has {nb} features, the runtime {nr}: feature {nr} {:?} is extra in the bundle",
            bundle[nr]
        ));
    }
    None
}

impl Bundle {
    /// Reads `dir/manifest.json` and checks it against what the runtime expects; see the module
    /// documentation for what is refused. Every model file is hashed, so loading costs one read
    /// of each `.onnx` file.
    pub fn load(dir: &Path, expected: &[ExpectedModel]) -> Result<Bundle, BundleError> {
        let manifest_path = dir.join("manifest.json");
        let bytes = lguvi_core::source::read_input(
            &manifest_path,
            lguvi_core::source::InputKind::BundleManifest,
        )
        .map_err(|error| BundleError::Read {
            error,
            path: manifest_path.clone(),
        })?;
        let text = String::from_utf8(bytes).map_err(|e| BundleError::Read {
            error: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
            path: manifest_path.clone(),
        })?;
        Self::from_manifest(dir, manifest_path, &text, expected)
    }

    /// [`Bundle::load`] after reading the manifest: `text` is the content of `manifest_path`
    /// (messages name it); model files are still read from `dir`.
    pub fn from_manifest(
        dir: &Path,
        manifest_path: PathBuf,
        text: &str,
        expected: &[ExpectedModel],
    ) -> Result<Bundle, BundleError> {
        let root: Value = serde_json::from_str(text).map_err(|e| BundleError::Json {
            message: e.to_string(),
            path: manifest_path.clone(),
        })?;
        let fields = Fields {
            manifest: &manifest_path,
        };
        let top = fields.object(&root, "(root)")?;
        let format = fields.string(fields.get(top, "format", "")?, "format")?;
        if format != BUNDLE_FORMAT {
            return Err(BundleError::Format {
                found: format.to_string(),
                path: manifest_path.clone(),
            });
        }
        fields.only_keys(top, &TOP_KEYS, "")?;

        let mut models = BTreeMap::new();
        for (name, value) in fields.object(fields.get(top, "models", "")?, "models")? {
            // Names appear in every later message (and must match the runtime's to be used).
            if name.is_empty() || name.chars().any(char::is_control) {
                return Err(fields.error(
                    &format!("models.{name}"),
                    format!("expected a model name without control characters, found {name:?}"),
                ));
            }
            models.insert(name.clone(), fields.model(dir, name, value)?);
        }

        let mut thresholds = BTreeMap::new();
        if let Some(value) = top.get("thresholds") {
            for (name, v) in fields.object(value, "thresholds")? {
                let x = v.as_f64().ok_or_else(|| {
                    fields.error(
                        &format!("thresholds.{name}"),
                        format!("expected a number, found {}", kind_of(v)),
                    )
                })?;
                thresholds.insert(name.clone(), x);
            }
        }

        let provenance = fields.get(top, "provenance", "")?;
        fields.object(provenance, "provenance")?;
        let backbone = match top.get("backbone") {
            None => None,
            Some(v) => Some(
                serde_json::from_value::<crate::backbone::BackboneIdentity>(v.clone()).map_err(
                    |e| fields.error("backbone", format!("not a backbone identity ({e})")),
                )?,
            ),
        };

        for want in expected {
            let Some(spec) = models.get(want.name) else {
                if want.required {
                    let present: Vec<&str> = models.keys().map(String::as_str).collect();
                    return Err(BundleError::MissingModel {
                        name: want.name.to_string(),
                        present: present.join(", "),
                        path: manifest_path.clone(),
                    });
                }
                continue;
            };
            if spec.kind != want.kind {
                return Err(BundleError::Kind {
                    name: spec.name.clone(),
                    found: spec.kind,
                    expected: want.kind,
                    path: manifest_path.clone(),
                });
            }
            if let Some(detail) = feature_difference(&spec.features, want.features) {
                return Err(BundleError::Features {
                    name: spec.name.clone(),
                    detail,
                    bundle_schema: spec.schema_hash.clone(),
                    runtime_schema: schema_hash(want.features),
                    path: manifest_path.clone(),
                });
            }
        }

        for spec in models.values() {
            let names: Vec<&str> = spec.features.iter().map(String::as_str).collect();
            let computed = schema_hash(&names);
            if computed != spec.schema_hash {
                return Err(BundleError::SchemaHash {
                    name: spec.name.clone(),
                    found: spec.schema_hash.clone(),
                    computed,
                    path: manifest_path.clone(),
                });
            }
            verify_file(spec)?;
        }

        let unused = models
            .keys()
            .filter(|name| !expected.iter().any(|e| e.name == name.as_str()))
            .cloned()
            .collect();
        Ok(Bundle {
            dir: dir.to_path_buf(),
            manifest_path,
            models,
            unused,
            thresholds,
            provenance: provenance.clone(),
            manifest_sha256: sha256_hex(text.as_bytes()),
            backbone,
        })
    }

    /// sha256 (hex) of the manifest as read: identifies the bundle in result files, caches and
    /// checkpoints (the manifest holds every model file's sha256).
    pub fn manifest_sha256(&self) -> &str {
        &self.manifest_sha256
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn manifest_path(&self) -> &Path {
        &self.manifest_path
    }

    pub fn model(&self, name: &str) -> Option<&ModelSpec> {
        self.models.get(name)
    }

    /// Every model of the manifest, by name.
    pub fn models(&self) -> impl Iterator<Item = &ModelSpec> {
        self.models.values()
    }

    /// Models in the manifest that no [`ExpectedModel`] asked for, by name. They are verified
    /// and opened like the others; callers usually warn about them.
    pub fn unused_models(&self) -> &[String] {
        &self.unused
    }

    pub fn threshold(&self, name: &str) -> Option<f64> {
        self.thresholds.get(name).copied()
    }

    pub fn thresholds(&self) -> &BTreeMap<String, f64> {
        &self.thresholds
    }

    /// The backbone the bundle was trained for: the manifest's `backbone` block; for a bundle
    /// written before there was one, its `provenance.backbone` label (`simulated-hett (seed 0)`
    /// names `simulated-hett`), without a fingerprint. `None` when the bundle says neither.
    pub fn trained_for(&self) -> Option<crate::backbone::BackboneIdentity> {
        if let Some(b) = &self.backbone {
            return Some(b.clone());
        }
        let label = self.provenance.get("backbone")?.as_str()?;
        let name = match label.rsplit_once(" (seed ") {
            Some((name, rest)) if rest.ends_with(')') => name,
            _ => label,
        };
        Some(crate::backbone::BackboneIdentity {
            kind: "legacy".to_string(),
            name: name.to_string(),
            sha256: None,
        })
    }

    /// The manifest's `provenance` object, to copy into result files.
    pub fn provenance(&self) -> &Value {
        &self.provenance
    }

    /// Initialises ONNX Runtime and opens the bundle's models once now (so that a bad file fails
    /// now, not mid-run; [`ModelPool::ensure_open`]); rayon workers then get their own sessions
    /// from the pool.
    pub fn open_pool(&self) -> Result<ModelPool, OrtError> {
        ModelPool::open(self.pool_models(), &self.dir)
    }

    /// The pool of [`Bundle::open_pool`], opened only when first asked for
    /// ([`ModelPool::deferred`]).
    pub fn deferred_pool(&self) -> ModelPool {
        ModelPool::deferred(self.pool_models(), &self.dir)
    }

    fn pool_models(&self) -> Vec<PoolModel> {
        self.models
            .values()
            .map(|m| PoolModel {
                name: m.name.clone(),
                path: m.path.clone(),
                kind: m.kind,
                n_features: m.features.len(),
            })
            .collect()
    }
}

fn verify_file(spec: &ModelSpec) -> Result<(), BundleError> {
    // Hashed streaming (1 MB at a time): a huge file is not read into memory first.
    let found =
        match lguvi_core::source::sha256_input(&spec.path, lguvi_core::source::InputKind::Model) {
            Ok(h) => h,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(BundleError::MissingFile {
                    name: spec.name.clone(),
                    path: spec.path.clone(),
                });
            }
            Err(error) => {
                return Err(BundleError::ReadFile {
                    name: spec.name.clone(),
                    error,
                    path: spec.path.clone(),
                });
            }
        };
    if found != spec.sha256 {
        return Err(BundleError::Sha256 {
            name: spec.name.clone(),
            found,
            expected: spec.sha256.clone(),
            path: spec.path.clone(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_hash_matches_python() {
        // hashlib.sha256(("raco-features/1\n" + "\n".join(names)).encode()).hexdigest()[:16]
        assert_eq!(
            schema_hash(&["f0", "f1", "f2", "f3", "f4", "f5"]),
            "2cdfe3971099de7c"
        );
        assert_eq!(schema_hash(&["t0", "t1", "t2"]), "d1ef8967db58904e");
        assert_ne!(schema_hash(&["a", "b"]), schema_hash(&["b", "a"]));
    }

    #[test]
    fn first_difference_is_named() {
        let bundle: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        assert_eq!(feature_difference(&bundle, &["a", "b", "c"]), None);
        assert_eq!(
            feature_difference(&bundle, &["a", "x", "c"]).as_deref(),
            Some("feature 1 is \"b\" in the bundle but \"x\" in the runtime")
        );
        let missing = feature_difference(&bundle, &["a", "b", "c", "d"]).unwrap_or_default();
        assert!(missing.contains("feature 3 \"d\" is missing"), "{missing}");
        let extra = feature_difference(&bundle, &["a", "b"]).unwrap_or_default();
        assert!(extra.contains("feature 2 \"c\" is extra"), "{extra}");
    }
}
