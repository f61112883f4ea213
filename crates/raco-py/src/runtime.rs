//! `raco_py.Runtime`: the RACO runtime on a dataset, with a backbone and an optional model
//! bundle — online runs, their LG-UVI scores, and the training feature tables.
//!
//! With a Rust backbone (`"simulated"`, `"replay:FILE"`) episodes run in parallel on rayon
//! with the GIL released; results are in episode order and identical at any thread count.
//! With a Python backbone they run one at a time, in episode order, on one worker thread that
//! takes the GIL for each backbone call (see [`crate::backbone`]).

use std::collections::BTreeMap;
use std::path::PathBuf;

use lguvi_core::lguvi::BuildConfig;
use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::{Episode, EpisodeId, Split};
use lguvi_core::score::{ScoreFile, ScoreOptions};
use lguvi_core::source::write_atomic;
use lguvi_core::stats::{Bootstrap, paired};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use raco_runtime::backbone::Backbone;
use raco_runtime::eval::{claim_counts, diagnose, path_change, trajectories, trigger_rates};
use raco_runtime::features;
use raco_runtime::offline::{build_confirm_table, build_tables};
use raco_runtime::record::{Recording, RunRecording, bundle_provenance, record_mcap};
use raco_runtime::runner::{EpisodeRun, LoadedModels, Variant};
use raco_runtime::session::{
    BackboneSpec, BundleSource, ModelUse, RunRequest, Session, SessionOptions,
};
use serde_json::json;

use crate::backbone::{PyBackbone, SceneInfo};
use crate::convert::{f32_array, i64_array, json_to_py, to_py};
use crate::dataset::PyDataset;
use crate::error::{Error, Result};

fn parse_variant(s: &str) -> Result<Variant> {
    s.parse()
        .map_err(|e: raco_runtime::names::UnknownName| Error::input(e.to_string()))
}

/// The five feature groups: (table name, feature names).
fn feature_groups(image_dim: usize) -> Vec<(&'static str, Vec<String>)> {
    let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    vec![
        ("pre_gate", own(features::PRE_GATE)),
        ("pre_ranker", own(features::PRE_RANKER)),
        ("boundary_gate", own(features::BOUNDARY_GATE)),
        ("terminal", own(features::TERMINAL)),
        ("selector", features::selector_features(image_dim)),
    ]
}

fn hash(names: &[String]) -> String {
    let r: Vec<&str> = names.iter().map(String::as_str).collect();
    raco_runtime::bundle::schema_hash(&r)
}

/// Episodes run between two looks for Ctrl-C (KeyboardInterrupt) in `Runtime.run`, `evaluate`
/// and `feature_tables`.
const RUN_CHUNK: usize = 32;

/// The dicts of `Runtime.run`: each run's decisions and trajectory plus `episode_id`.
fn run_dicts<'py>(py: Python<'py>, runs: &[(EpisodeId, EpisodeRun)]) -> Result<Bound<'py, PyList>> {
    let rows = runs
        .iter()
        .map(|(id, r)| {
            let d = to_py(py, r)?;
            d.set_item("episode_id", id.to_string())?;
            Ok(d)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(PyList::new(py, rows)?)
}

/// The RACO runtime on a dataset with a backbone and an optional model bundle:
/// `Runtime(dataset, bundle=None, backbone=None, sim_seed=0, perturb="none", perturb_seed=0,
/// require_all_models=False, threads=None, allow_backbone_mismatch=False, sim_params=None)`. A
/// bundle runs only with the backbone it was trained for (its manifest's `backbone`); `allow_backbone_mismatch`
/// runs it anyway and records the mismatch in every result's `meta`.
///
/// ```python
/// >>> import raco_py
/// >>> ds = raco_py.Dataset.embedded(scale=0.03)
/// >>> rt = raco_py.Runtime(ds, bundle="models/embedded")  # run from the repository root
/// >>> rt.backbone, rt.models
/// ('simulated-hett (seed 0)', ['pre_gate', 'pre_ranker', 'boundary_gate', 'terminal', 'selector', 'confirm'])
/// >>> ev = rt.evaluate("val_seen", "full", bootstrap=100)
/// >>> base, full = (ev["scores"][k]["aggregate"]["SR"]["mean"] for k in ("base", "variant"))
/// >>> 0.0 <= base <= 1.0 and 0.0 <= full <= 1.0
/// True
///
/// ```
#[pyclass(name = "Runtime", module = "raco_py", frozen)]
pub struct PyRuntime {
    dataset: Py<PyDataset>,
    /// World, runtime maps, the simulated or replay backbone, the models: `raco_runtime`'s.
    session: Session,
    /// A Python backbone, passed to every run (the session's backbone is external then).
    python: Option<PyBackbone>,
    bundle_dir: Option<PathBuf>,
    sim_seed: u64,
    /// A pool of its own: one thread for a Python backbone, `threads` when given.
    pool: Option<rayon::ThreadPool>,
    /// Held for the duration of a run with a Python backbone.
    python_runs: std::sync::Mutex<()>,
}

impl PyRuntime {
    fn ds(&self) -> &PyDataset {
        self.dataset.get()
    }

    /// Runs a variant on a split (GIL released), in episode order.
    fn runs(
        &self,
        py: Python<'_>,
        split: &str,
        variant: &str,
        log_features: bool,
    ) -> Result<(Split, Vec<(EpisodeId, EpisodeRun)>)> {
        if crate::backbone::in_backbone_call() {
            return Err(Error::input(
                "re-entrant call: a Python backbone's coarse_goal, stage2_action or text_feature cannot run a Runtime (run, evaluate, feature_tables) while the run that called it is in progress",
            ));
        }
        let variant = parse_variant(variant)?;
        // A variant that cannot run as asked is refused (no bundle; a partial bundle for a
        // result: training tables come from partial bundles by design).
        self.session.check(variant, log_features)?;
        let ds = self.ds();
        let (s, _) = ds.split_episodes(split)?;
        // Models run in shadow mode in every variant: each run reports what the gates would do.
        let req = RunRequest {
            variant,
            log_features,
            models: ModelUse::Shadow,
            backbone: self.python.as_ref().map(|b| b as &dyn Backbone),
            maps: None,
        };
        let episodes = ds
            .ds
            .splits
            .get(&s)
            .map(|e| e.episodes.as_slice())
            .unwrap_or(&[]);
        let work = |chunk: &[Episode]| self.session.run_episodes(chunk, &req, &|| {});
        let python = self.python.as_ref();
        let (result, failure, interrupt) = py.detach(|| {
            // One run at a time through a Python backbone: its calls stay in episode order
            // and its failure belongs to this run.
            let _serial =
                python.map(|_| self.python_runs.lock().unwrap_or_else(|p| p.into_inner()));
            if let Some(b) = python {
                b.reset();
            }
            // Chunk by chunk, with a look for Ctrl-C between chunks (each episode's run depends
            // only on that episode, so the chunks give the same runs as one call).
            let mut runs = Vec::with_capacity(episodes.len());
            // A batching Python backbone's batch may be larger than the look for Ctrl-C.
            let piece = python.map_or(RUN_CHUNK, |b| {
                if b.batches() {
                    b.batch_size().max(RUN_CHUNK)
                } else {
                    RUN_CHUNK
                }
            });
            for chunk in episodes.chunks(piece) {
                let r = match &self.pool {
                    Some(p) => p.install(|| work(chunk)),
                    None => work(chunk),
                };
                let failure = python.and_then(|b| b.take_failure());
                match r {
                    Ok(v) if failure.is_none() => runs.extend(v),
                    other => return (other.map(|_| Vec::new()), failure, None),
                }
                if let Err(e) = Python::attach(|py| py.check_signals()) {
                    return (Ok(Vec::new()), None, Some(e));
                }
            }
            (Ok(runs), None, None)
        });
        if let Some(e) = interrupt {
            return Err(Error::Python(e));
        }
        if let (Some(b), Some(e)) = (python, failure) {
            return Err(b.failure_error(py, e));
        }
        Ok((s, result?))
    }

    fn score_runs(
        &self,
        split: Split,
        runs: &[(EpisodeId, EpisodeRun)],
        method: &str,
        opts: &ScoreOptions,
    ) -> Result<lguvi_core::score::ScoreFile> {
        self.ds()
            .score_file(split, &trajectories(runs, method), method, opts)
    }

    fn meta(&self, split: Split, variant: &str) -> serde_json::Value {
        let ds = &self.ds().ds;
        json!({
            "tool": "raco_py",
            "version": env!("CARGO_PKG_VERSION"),
            "split": split,
            "variant": variant,
            "backbone": self.session.backbone_label,
            "sim_seed": self.sim_seed,
            "data": ds.source,
            "data_hash": ds.data_hash,
            "bundle": self.bundle_note(),
            "bundle_provenance": self.session.models.as_ref().map(|m| m.bundle.provenance()),
            "thresholds": self.session.models.as_ref().map(|m| m.thresholds),
            "perturbation": self.session.perturbation,
            "backbone_identity": self.session.backbone_identity,
            "backbone_mismatch": self.session.backbone_mismatch,
        })
    }

    /// `evaluate(..., record=PATH)`: base and the variant as one MCAP recording.
    fn write_recording(
        &self,
        path: &std::path::Path,
        split: Split,
        variant: Variant,
        base: (&[(EpisodeId, EpisodeRun)], &ScoreFile),
        var: (&[(EpisodeId, EpisodeRun)], &ScoreFile),
        boot: Bootstrap,
    ) -> Result<()> {
        let ds = self.ds();
        let (_, eps) = ds.split_episodes(split.as_str())?;
        let vname = format!("raco-{}", variant.as_str());
        // With variant "base" the two runs are one: recorded once, as the variant.
        let mut runs = Vec::new();
        if variant != Variant::Base {
            runs.push(RunRecording {
                label: "base",
                method: "raco-base",
                variant: Variant::Base,
                role: "base",
                runs: base.0,
                scores: Some(base.1),
            });
        }
        runs.push(RunRecording {
            label: variant.as_str(),
            method: &vname,
            variant,
            role: "variant",
            runs: var.0,
            scores: Some(var.1),
        });
        let mut provenance: BTreeMap<String, String> = BTreeMap::from([
            (
                "tool".into(),
                format!("raco_py {}", env!("CARGO_PKG_VERSION")),
            ),
            ("variant".into(), variant.as_str().into()),
            ("data".into(), ds.ds.source.clone()),
            ("data_hash".into(), ds.ds.data_hash.clone()),
            ("backbone".into(), self.session.backbone_label.clone()),
            ("sim_seed".into(), self.sim_seed.to_string()),
            ("perturb".into(), self.session.options.perturb.clone()),
            (
                "perturbation".into(),
                json!(self.session.perturbation).to_string(),
            ),
            ("bootstrap".into(), boot.samples.to_string()),
            ("bootstrap_seed".into(), boot.seed.to_string()),
            ("bundle".into(), self.bundle_note()),
        ]);
        if let Some(m) = &self.session.models {
            provenance.extend(bundle_provenance(&m.bundle));
        }
        let bytes = record_mcap(&Recording {
            split,
            episodes: eps,
            scenes: &ds.scenes,
            build: BuildConfig::default(),
            world: &self.session.world,
            maps: &self.session.maps,
            runs,
            provenance,
        })
        .map_err(|e| Error::runtime(e.to_string()))?;
        write_atomic(path, &bytes)
            .map_err(|e| Error::input(format!("cannot write {}: {e}", path.display())))
    }

    fn bundle_note(&self) -> String {
        match &self.bundle_dir {
            Some(d) => format!("bundle {}", d.display()),
            None => "no model bundle".into(),
        }
    }
}

#[pymethods]
impl PyRuntime {
    /// `backbone` is `"simulated"` (the embedded dataset's HETT-like backbone, seeded by
    /// `sim_seed`), `"replay:FILE"` (recorded outputs, JSONL) or a Python object following the
    /// backbone protocol. `bundle` is a model-bundle folder; a partial bundle loads unless
    /// `require_all_models`. `perturb` changes RACO's runtime map only (`delete=0.1`,
    /// `position=5`, `category=0.2`, comma-separated). `threads` sizes a pool of its own
    /// (default: rayon's global pool); results do not depend on it. `sim_params` is a
    /// simulator parameter file (format `sim-hett/2`, `raco-cli --sim-params`) for the simulated
    /// backbone (default: the compiled-in `sim_hett_camera.toml`); the backbone's identity is then the
    /// sha256 of that file's bytes. It is refused with any other backbone.
    #[new]
    #[pyo3(signature = (dataset, bundle = None, backbone = None, sim_seed = 0, perturb = "none", perturb_seed = 0, require_all_models = false, threads = None, allow_backbone_mismatch = false, sim_params = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        dataset: Py<PyDataset>,
        bundle: Option<PathBuf>,
        backbone: Option<&Bound<'_, PyAny>>,
        sim_seed: u64,
        perturb: &str,
        perturb_seed: u64,
        require_all_models: bool,
        threads: Option<usize>,
        allow_backbone_mismatch: bool,
        sim_params: Option<PathBuf>,
    ) -> Result<PyRuntime> {
        let ds = dataset.get();
        let (mut spec, python) = match backbone {
            None => (
                BackboneSpec::Simulated {
                    seed: sim_seed,
                    params: None,
                },
                None,
            ),
            Some(obj) => match obj.extract::<String>() {
                Ok(s) => match BackboneSpec::parse(&s, sim_seed) {
                    Some(spec) => (spec, None),
                    None => {
                        return Err(Error::input(format!(
                            "unknown backbone `{s}` (\"simulated\", \"replay:FILE\", \"learned:DIR\", or a Python object with coarse_goal and stage2_action)"
                        )));
                    }
                },
                Err(_) => {
                    let b = PyBackbone::new(obj)?;
                    let label = format!("python ({})", b.name());
                    let identity = b.identity();
                    (BackboneSpec::External { label, identity }, Some(b))
                }
            },
        };
        if let Some(file) = sim_params {
            match &mut spec {
                BackboneSpec::Simulated { params, .. } => *params = Some(file),
                _ => {
                    return Err(Error::input(format!(
                        "sim_params={} is the simulated backbone's parameter file; backbone={} does not read it",
                        file.display(),
                        match backbone {
                            Some(b) => b.repr().map(|r| r.to_string()).unwrap_or_default(),
                            None => "None".into(),
                        }
                    )));
                }
            }
        }
        let pool_threads = match (&python, threads) {
            (Some(_), _) => Some(1),
            (None, Some(0)) => return Err(Error::input("threads must be at least 1")),
            (None, t) => t,
        };
        let pool = match pool_threads {
            Some(n) => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| Error::runtime(format!("cannot start the worker threads: {e}")))?,
            ),
            None => None,
        };
        let options = SessionOptions {
            backbone: spec,
            perturb: perturb.to_string(),
            perturb_seed,
            bundle: bundle.as_ref().map(|d| BundleSource {
                dir: d.clone(),
                label: d.display().to_string(),
            }),
            require_all_models,
            allow_backbone_mismatch,
            // A Python backbone sees one episode's calls at a time, start to finish (the
            // protocol's promise to a stateful policy): chunks of one. One that defines a
            // batch method is called once per chunk and flies the chunk's Stage 2 in lock step.
            chunk: match &python {
                Some(b) if !b.batches() => 1,
                Some(b) => b.batch_size(),
                None => raco_runtime::eval::DEFAULT_CHUNK,
            },
        };
        let session = py.detach(|| {
            let open = || {
                let session = Session::open(
                    &ds.ds,
                    ds.appearance.as_ref(),
                    || Ok(ds.world_files.clone()),
                    options,
                )?;
                // Every run consults the models (shadow mode), so a broken ONNX Runtime or model
                // file is refused here, as before sessions were opened lazily.
                session.open_models()?;
                Ok::<_, raco_runtime::session::SessionError>(session)
            };
            // The maps are built in parallel: on the runtime's own pool when it has one, as
            // its runs are.
            match &pool {
                Some(p) => p.install(open),
                None => open(),
            }
        })?;
        Ok(PyRuntime {
            dataset,
            session,
            python,
            bundle_dir: bundle,
            sim_seed,
            pool,
            python_runs: std::sync::Mutex::new(()),
        })
    }

    /// The dataset the runtime runs on.
    #[getter(dataset)]
    fn dataset_object(&self, py: Python<'_>) -> Py<PyDataset> {
        self.dataset.clone_ref(py)
    }

    /// How the backbone is described in results, e.g. `simulated-hett (seed 0)`.
    #[getter]
    fn backbone(&self) -> &str {
        &self.session.backbone_label
    }

    /// The Python backbone object, when there is one.
    #[getter]
    fn backbone_object<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.python.as_ref().map(|b| b.object(py))
    }

    /// Who the backbone is, `{"kind", "name", "sha256"}`: what a bundle trained with this
    /// runtime records (`raco_training`) and what a bundle is checked against.
    #[getter]
    fn backbone_identity<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyAny>> {
        to_py(py, &self.session.backbone_identity)
    }

    /// The bundle was trained for another backbone and `allow_backbone_mismatch` let it run:
    /// `{"trained_for", "flown"}`, else None.
    #[getter]
    fn backbone_mismatch<'py>(&self, py: Python<'py>) -> Result<Option<Bound<'py, PyAny>>> {
        self.session
            .backbone_mismatch
            .as_ref()
            .map(|m| to_py(py, m))
            .transpose()
    }

    /// The bundle folder, or None.
    #[getter]
    fn bundle(&self) -> Option<PathBuf> {
        self.bundle_dir.clone()
    }

    /// Names of the bundle's models that the runtime uses (empty without a bundle).
    #[getter]
    fn models(&self) -> Vec<String> {
        self.session
            .models
            .as_ref()
            .map(LoadedModels::present)
            .unwrap_or_default()
    }

    /// The decision thresholds in force (the bundle's, else the paper's defaults).
    #[getter]
    fn thresholds<'py>(&self, py: Python<'py>) -> Result<Bound<'py, PyAny>> {
        let t = self
            .session
            .models
            .as_ref()
            .map(|m| m.thresholds)
            .unwrap_or_default();
        to_py(py, &t)
    }

    /// The bundle's provenance block, or None.
    #[getter]
    fn bundle_provenance<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.session
            .models
            .as_ref()
            .map(|m| json_to_py(py, m.bundle.provenance()))
            .transpose()
    }

    /// Length of the map's image features (the selector's token width depends on it).
    #[getter]
    fn image_dim(&self) -> usize {
        self.session.image_dim
    }

    /// The runtime map perturbation as given, e.g. `"none"` or `"delete=0.1"`.
    #[getter]
    fn perturb(&self) -> &str {
        &self.session.options.perturb
    }

    /// Every variant name `run` and `evaluate` take.
    ///
    /// ```python
    /// >>> raco_py.Runtime.variants()[:5]
    /// ['base', 'pre-only', 'boundary-only', 'pre+boundary', 'full']
    ///
    /// ```
    #[staticmethod]
    fn variants() -> Vec<&'static str> {
        Variant::ALL.iter().map(|v| v.as_str()).collect()
    }

    /// A map: the clean one the backbone sees, or with `runtime=True` RACO's (perturbed) map.
    ///
    /// ```python
    /// >>> rt = raco_py.Runtime(raco_py.Dataset.embedded(scale=0.03))
    /// >>> scene = rt.scene("birmingham_block_0")
    /// >>> scene, scene.positions.shape
    /// (SceneInfo(birmingham_block_0, 83 objects, image_dim=32), (83, 3))
    ///
    /// ```
    #[pyo3(signature = (map_name, runtime = false))]
    fn scene(&self, map_name: &str, runtime: bool) -> Result<SceneInfo> {
        let view = if runtime {
            self.session.maps.get(map_name).map(|m| &m.view)
        } else {
            self.session.world.get(map_name)
        };
        view.map(|v| SceneInfo::new(v.clone()))
            .ok_or_else(|| Error::input(format!("map `{map_name}` is not in the dataset")))
    }

    /// Flies every episode of `split` with `variant`; one dict per episode in split order:
    /// the run's decisions and trajectory (the `extra` of `raco-cli eval --runs`) plus
    /// `episode_id`.
    ///
    /// ```python
    /// >>> rt = raco_py.Runtime(raco_py.Dataset.embedded(scale=0.03))  # no bundle: base runs
    /// >>> first = rt.run("val_seen", "base")[0]
    /// >>> first["episode_id"], len(first["trajectory"][0]), first["stage_boundaries"]
    /// ("('cambridge_block_9', 260, 0)", 3, [1, 11])
    ///
    /// ```
    #[pyo3(signature = (split, variant = "full"))]
    fn run<'py>(&self, py: Python<'py>, split: &str, variant: &str) -> Result<Bound<'py, PyList>> {
        let (_, runs) = self.runs(py, split, variant, false)?;
        run_dicts(py, &runs)
    }

    /// Runs base and `variant` on `split` and scores both with LG-UVI: `scores` {base,
    /// variant, variant_rule} (result files; `variant` with ô by RACO's claimed
    /// `predicted_object_id` where it names one, the paper's protocol, `variant_rule` by the
    /// post-hoc rule for every episode), `paired_vs_base` / `paired_vs_base_rule` (deltas with
    /// 95% paired bootstrap CI and McNemar p), `claims` (how often RACO named an object),
    /// `trigger_rates`, `path_change_vs_base`, `diagnosis_base` /
    /// `diagnosis_variant` (paper Fig. 1) and `meta`.
    /// With `record`, both runs are also written to that path as an MCAP recording (the file
    /// of `raco-cli eval --record`; docs/formats.md). With `return_runs=True` the result also
    /// has `runs` {base, variant}: the runs that were scored, as `run()` returns them (the
    /// same dicts `run(split, "base")` and `run(split, variant)` give), so one call gives both.
    /// Units as in `Dataset.score`: rates are fractions in [0, 1], `NE` and `*_m` are metres;
    /// `paired_vs_base` deltas are in the metric's own unit (a fraction for rates).
    /// `raco_py.to_pandas(ev)` / `to_arrow(ev)` give one row per episode.
    ///
    /// ```python
    /// >>> rt = raco_py.Runtime(raco_py.Dataset.embedded(scale=0.03))
    /// >>> ev = rt.evaluate("val_seen", "base", bootstrap=10, return_runs=True)
    /// >>> sorted(ev["runs"]), len(ev["runs"]["variant"]) == len(ev["scores"]["variant"]["episodes"])
    /// (['base', 'variant'], True)
    /// >>> ev["runs"]["base"][0]["episode_id"] == ev["scores"]["base"]["episodes"][0]["episode_id"]
    /// True
    ///
    /// ```
    #[pyo3(signature = (split, variant = "full", profile = "hett_2d", bootstrap = 1000, bootstrap_seed = 0, record = None, return_runs = false))]
    #[allow(clippy::too_many_arguments)]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        split: &str,
        variant: &str,
        profile: &str,
        bootstrap: usize,
        bootstrap_seed: u64,
        record: Option<PathBuf>,
        return_runs: bool,
    ) -> Result<Bound<'py, PyAny>> {
        let profile = Profile::parse(profile).ok_or_else(|| {
            Error::input(format!(
                "unknown profile `{profile}` (hett_2d, citynav_mgp, citynav_vlnce, diagnostic_3d)"
            ))
        })?;
        let v = parse_variant(variant)?;
        let (s, base) = self.runs(py, split, "base", false)?;
        let (_, runs) = self.runs(py, split, variant, false)?;
        let boot = Bootstrap {
            samples: bootstrap.max(1),
            seed: bootstrap_seed,
        };
        let opts = ScoreOptions {
            profile,
            bootstrap: boot,
            ..ScoreOptions::default()
        };
        let vname = format!("raco-{}", v.as_str());
        let out = py.detach(|| -> Result<serde_json::Value> {
            let f_base = self.score_runs(s, &base, "raco-base", &opts)?;
            let f_var = self.score_runs(s, &runs, &vname, &opts)?;
            let rule = ScoreOptions {
                association: Association::Rule,
                ..opts
            };
            let f_var_rule = self.score_runs(s, &runs, &vname, &rule)?;
            let deltas = paired(&f_base.episodes, &f_var.episodes, boot);
            let deltas_rule = paired(&f_base.episodes, &f_var_rule.episodes, boot);
            if let Some(path) = &record {
                self.write_recording(path, s, v, (&base, &f_base), (&runs, &f_var), boot)?;
            }
            let mut meta = self.meta(s, v.as_str());
            if let Some(m) = meta.as_object_mut() {
                m.insert("bootstrap".into(), json!(boot));
                m.insert("profile".into(), json!(profile));
            }
            Ok(json!({
                "meta": meta,
                "trigger_rates": trigger_rates(&runs),
                "path_change_vs_base": path_change(&f_base.episodes, &f_var.episodes),
                "diagnosis_base": diagnose(&f_base.episodes),
                "diagnosis_variant": diagnose(&f_var.episodes),
                "claims": claim_counts(&runs),
                "scores": {"base": f_base, "variant": f_var, "variant_rule": f_var_rule},
                "paired_vs_base": deltas,
                "paired_vs_base_rule": deltas_rule,
            }))
        })?;
        let out = json_to_py(py, &out)?;
        if return_runs {
            let both = PyDict::new(py);
            both.set_item("base", run_dicts(py, &base)?)?;
            both.set_item("variant", run_dicts(py, &runs)?)?;
            out.set_item("runs", both)?;
        }
        Ok(out)
    }

    /// The training tables of `split`: frozen-backbone (base) runs with the runtime's feature
    /// rows, joined with offline labels — the arrays `raco-cli features` writes as .npy
    /// (float32 features, int64 labels and groups), plus `episode_ids`, `features` and
    /// `schema_hash` per table (pre_gate, pre_ranker, boundary_gate, terminal, selector) and
    /// `meta`. The rows come from runs of `variant` (default base: the frozen backbone alone);
    /// bundle models the variant does not act on run in shadow mode, so later-stage features see
    /// the earlier stages' outputs. `raco-cli features --variant V` writes the same arrays.
    ///
    /// ```python
    /// >>> t = raco_py.Runtime(raco_py.Dataset.embedded(scale=0.03)).feature_tables("train_seen")
    /// >>> t["pre_gate"].shape == (656, len(t["features"]["pre_gate"])), t["pre_gate"].dtype
    /// (True, dtype('float32'))
    ///
    /// ```
    #[pyo3(signature = (split = "train_seen", variant = "base"))]
    fn feature_tables<'py>(
        &self,
        py: Python<'py>,
        split: &str,
        variant: &str,
    ) -> Result<Bound<'py, PyDict>> {
        let (s, runs) = self.runs(py, split, variant, true)?;
        let (_, eps) = self.ds().split_episodes(split)?;
        let truth: BTreeMap<EpisodeId, &Episode> = eps.iter().map(|e| (e.id.clone(), e)).collect();
        let groups = feature_groups(self.session.image_dim);
        let token_len = groups.last().map_or(0, |g| g.1.len());
        let t = py.detach(|| build_tables(&runs, &truth, token_len))?;
        let n = t.episode_ids.len();
        let d = PyDict::new(py);
        let table = |data: Vec<f32>, rows: usize, cols: usize| f32_array(py, data, &[rows, cols]);
        d.set_item(
            "pre_gate",
            table(t.pre_gate.data, t.pre_gate.rows, t.pre_gate.cols)?,
        )?;
        d.set_item(
            "pre_ranker",
            table(t.pre_ranker.data, t.pre_ranker.rows, t.pre_ranker.cols)?,
        )?;
        d.set_item(
            "boundary_gate",
            table(
                t.boundary_gate.data,
                t.boundary_gate.rows,
                t.boundary_gate.cols,
            )?,
        )?;
        d.set_item(
            "terminal",
            table(t.terminal.data, t.terminal.rows, t.terminal.cols)?,
        )?;
        d.set_item(
            "selector_tokens",
            f32_array(py, t.selector_tokens, &[n, t.selector_k, t.selector_t])?,
        )?;
        d.set_item(
            "selector_mask",
            i64_array(py, t.selector_mask, &[n, t.selector_k])?,
        )?;
        d.set_item("selector_target", i64_array(py, t.selector_target, &[n])?)?;
        d.set_item("ne", f32_array(py, t.ne, &[n])?)?;
        for (name, v) in [
            ("s0", t.s0),
            ("c0", t.c0),
            ("teacher_class", t.teacher_class),
            ("y_boundary", t.y_boundary),
            ("ranker_group", t.ranker_group),
            ("ranker_class", t.ranker_class),
            ("terminal_group", t.terminal_group),
            ("terminal_outcome", t.terminal_outcome),
        ] {
            let len = v.len();
            d.set_item(name, i64_array(py, v, &[len])?)?;
        }
        d.set_item("episode_ids", t.episode_ids)?;
        let (feats, hashes) = (PyDict::new(py), PyDict::new(py));
        for (name, names) in &groups {
            hashes.set_item(name, hash(names))?;
            feats.set_item(name, names)?;
        }
        d.set_item("features", feats)?;
        d.set_item("schema_hash", hashes)?;
        let mut meta = self.meta(s, variant);
        if let Some(m) = meta.as_object_mut() {
            m.insert("shadow_models".into(), json!(self.models()));
            m.insert("image_dim".into(), json!(self.session.image_dim));
        }
        d.set_item("meta", json_to_py(py, &meta)?)?;
        Ok(d)
    }

    /// The confirmation verifier's training table (issue 16) from runs of `variant` (default
    /// `full`: the verifier scores the objects seen where full RACO stops): `confirm` [rows,
    /// features] float32 (one row per object visible from x_T after the terminal step),
    /// `confirm_group` (the episode's index), `confirm_object_id`, `confirm_label` (1: the
    /// target; labels come from ground truth after the runs), `target_visible` per episode,
    /// `episode_ids`, `features`, `schema_hash` and `meta`.
    ///
    /// ```python
    /// >>> t = raco_py.Runtime(raco_py.Dataset.embedded(scale=0.03)).confirm_table("train_seen", "base")
    /// >>> t["confirm"].shape[1] == len(t["features"]), t["confirm"].shape[0] == t["confirm_label"].shape[0]
    /// (True, True)
    ///
    /// ```
    #[pyo3(signature = (split = "train_seen", variant = "full"))]
    fn confirm_table<'py>(
        &self,
        py: Python<'py>,
        split: &str,
        variant: &str,
    ) -> Result<Bound<'py, PyDict>> {
        let (s, runs) = self.runs(py, split, variant, true)?;
        let (_, eps) = self.ds().split_episodes(split)?;
        let truth: BTreeMap<EpisodeId, &Episode> = eps.iter().map(|e| (e.id.clone(), e)).collect();
        let t = py.detach(|| build_confirm_table(&runs, &truth))?;
        let d = PyDict::new(py);
        d.set_item(
            "confirm",
            f32_array(py, t.rows.data, &[t.rows.rows, t.rows.cols])?,
        )?;
        let n = t.episode_ids.len();
        for (name, v) in [
            ("confirm_group", t.group),
            ("confirm_object_id", t.object_id),
            ("confirm_label", t.label),
        ] {
            let len = v.len();
            d.set_item(name, i64_array(py, v, &[len])?)?;
        }
        d.set_item("target_visible", i64_array(py, t.target_visible, &[n])?)?;
        d.set_item("episode_ids", t.episode_ids)?;
        let names: Vec<String> = features::CONFIRM.iter().map(|s| s.to_string()).collect();
        d.set_item("schema_hash", hash(&names))?;
        d.set_item("features", names)?;
        let mut meta = self.meta(s, variant);
        if let Some(m) = meta.as_object_mut() {
            m.insert("shadow_models".into(), json!(self.models()));
        }
        d.set_item("meta", json_to_py(py, &meta)?)?;
        Ok(d)
    }

    /// The feature lists and schema hashes of every table, without running anything:
    /// `{"features": {table: [names]}, "schema_hash": {table: hash}, "image_dim": d}`.
    fn schema<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (feats, hashes) = (PyDict::new(py), PyDict::new(py));
        for (name, names) in feature_groups(self.session.image_dim) {
            hashes.set_item(name, hash(&names))?;
            feats.set_item(name, names)?;
        }
        // The confirmation verifier's rows (`confirm_table`, not part of `feature_tables`).
        let confirm: Vec<String> = features::CONFIRM.iter().map(|s| s.to_string()).collect();
        hashes.set_item("confirm", hash(&confirm))?;
        feats.set_item("confirm", confirm)?;
        let d = PyDict::new(py);
        d.set_item("features", feats)?;
        d.set_item("schema_hash", hashes)?;
        d.set_item("image_dim", self.session.image_dim)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Runtime({}, backbone={}, {})",
            self.ds().ds.source,
            self.session.backbone_label,
            self.bundle_note()
        )
    }
}
