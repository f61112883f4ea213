//! One prepared RACO runtime, shared by every front end (`raco-cli eval`, `checkpoint`,
//! `record`, `reproduce`, `features` and `raco_py.Runtime`).
//!
//! A [`Session`] holds what a run needs beside the dataset: the world the backbone perceives,
//! RACO's (possibly perturbed) runtime maps, the backbone, the loaded model bundle and the
//! options they were built with. [`Session::open`] assembles them in one order; every run goes
//! through [`Session::run_episodes`] / [`Session::run_split`], which refuse a variant that
//! cannot run as asked (no bundle, or a partial bundle for a result) instead of running another;
//! [`Session::score`] scores runs with LG-UVI.
//!
//! The session does not own the dataset (`raco_py` shares it as a Python object): the methods
//! that need it take it. Wording that names a front end's flags (`--bundle`, `Runtime(...,
//! bundle=DIR)`) stays in the front end, which maps [`SessionError::NeedsBundle`] to its own
//! message; every other error's text is the same everywhere.

use std::collections::BTreeMap;
use std::path::PathBuf;

use lguvi_core::lguvi::PreparedScenes;
use lguvi_core::model::{Dataset, Episode, EpisodeId, Split};
use lguvi_core::score::{ScoreError, ScoreFile, ScoreOptions, score_split};

use crate::backbone::{Backbone, BackboneIdentity, ReplayBackbone};
use crate::eval::{Perturbation, run_episodes, runtime_scenes, trajectories};
use crate::models::memo::OutputMemoStats;
use crate::runner::{
    EpisodeRun, LoadedModels, Models, ModelsError, RunError, RunOptions, RuntimeScene, Variant,
};
use crate::view::{AppearanceTable, SceneView, scene_views};
use crate::world::{AttributeTable, SimParams, SimParamsError, SimulatedBackbone};

/// The simulated backbone's attribute file, as `world::load_world_files` reads it.
pub type WorldFiles = Option<(AttributeTable, u64)>;

/// Which backbone the session flies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BackboneSpec {
    /// The embedded dataset's HETT-like simulated backbone, with the seed of its noise and its
    /// parameter file (`None`: the compiled-in `sim_hett_camera.toml`).
    Simulated { seed: u64, params: Option<PathBuf> },
    /// Recorded backbone outputs (JSONL, `raco-cli eval --record-backbone`).
    Replay(PathBuf),
    /// The learned two-stage backbone in a folder ([`crate::learned`]), with the seed of its
    /// observation noise.
    Learned { dir: PathBuf, seed: u64 },
    /// A backbone the front end owns (a Python object) and passes to every run; `label` is
    /// how results describe it, `identity` what a bundle is checked against.
    External {
        label: String,
        identity: BackboneIdentity,
    },
}

impl BackboneSpec {
    /// `simulated`, `replay:FILE` or `learned:DIR` (`sim_seed` seeds the simulator's noise or
    /// the learned backbone's observation noise); `None` for anything else (each front end
    /// lists what it accepts in its own words).
    pub fn parse(s: &str, sim_seed: u64) -> Option<Self> {
        if s == "simulated" {
            Some(Self::Simulated {
                seed: sim_seed,
                params: None,
            })
        } else if let Some(d) = s.strip_prefix("learned:") {
            Some(Self::Learned {
                dir: PathBuf::from(d),
                seed: sim_seed,
            })
        } else {
            s.strip_prefix("replay:")
                .map(|f| Self::Replay(PathBuf::from(f)))
        }
    }
}

/// The bundle to load: its folder and the name results show for it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BundleSource {
    pub dir: PathBuf,
    pub label: String,
}

/// How a session is built.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    pub backbone: BackboneSpec,
    /// RACO's runtime-map perturbation as given (`none`, `delete=0.1,position=5`, ...).
    pub perturb: String,
    pub perturb_seed: u64,
    pub bundle: Option<BundleSource>,
    /// Refuse a partial bundle at load time (results); feature tables load partial ones.
    pub require_all_models: bool,
    /// Run a bundle with a backbone other than the one it was trained for (marked in every
    /// result through [`Session::backbone_mismatch`]) instead of refusing.
    pub allow_backbone_mismatch: bool,
    /// How many episodes run in lock step, phase by phase, so that each model is called once
    /// per phase for all of them ([`crate::runner::run_chunk`]; default
    /// [`crate::runner::DEFAULT_CHUNK`]). The runs do not depend on it. 1 runs each episode start
    /// to finish before the next, so a backbone sees one episode's calls at a time.
    pub chunk: usize,
}

/// A bundle flown with a backbone it was not trained for (`allow_backbone_mismatch`): every
/// result file carries this.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct BackboneMismatch {
    /// What the bundle says it was trained for (`None`: it does not say).
    pub trained_for: Option<BackboneIdentity>,
    /// The backbone this session flies.
    pub flown: BackboneIdentity,
}

/// Which models a run consults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelUse {
    /// Only a variant that acts on the models runs them; base and the heuristics skip them.
    Needed,
    /// Every variant runs the loaded models, in shadow mode where it does not act on them, so
    /// each run also reports what the gates would have done (feature tables, `raco_py`).
    Shadow,
}

/// One run of a variant.
#[derive(Clone, Copy)]
pub struct RunRequest<'a> {
    pub variant: Variant,
    /// Keep the feature rows (training tables). Tables come from partial bundles by design
    /// (the stage being fitted has no model yet); a result never does.
    pub log_features: bool,
    pub models: ModelUse,
    /// Fly this backbone instead of the session's own (a recorder around it, a Python object).
    pub backbone: Option<&'a dyn Backbone>,
    /// Fly over these runtime maps instead of the session's (another perturbation).
    pub maps: Option<&'a BTreeMap<String, RuntimeScene>>,
}

impl<'a> RunRequest<'a> {
    /// A result run of `variant` with the session's backbone and maps.
    pub fn result(variant: Variant) -> Self {
        Self {
            variant,
            log_features: false,
            models: ModelUse::Needed,
            backbone: None,
            maps: None,
        }
    }
}

/// What a run consults ([`Session::run_episodes`]): the models (none when it needs none), its
/// options and its runtime maps.
type Prepared<'s> = (
    Option<Models<'s>>,
    RunOptions,
    &'s BTreeMap<String, RuntimeScene>,
);

/// Why a session could not be built or a run could not go ahead.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The perturbation spec does not parse.
    #[error(transparent)]
    Perturbation(#[from] crate::eval::PerturbationError),
    /// The simulated backbone's world file is unreadable.
    #[error(transparent)]
    WorldFiles(#[from] crate::view::SynthFileError),
    /// The simulator's parameter file is unreadable or invalid.
    #[error(transparent)]
    SimParams(#[from] SimParamsError),
    /// The replay file is unreadable.
    #[error(transparent)]
    Replay(#[from] crate::backbone::ReplayError),
    /// The learned backbone's folder does not load.
    #[error(transparent)]
    Learned(#[from] crate::backbone::BackboneError),
    #[error(transparent)]
    Models(#[from] ModelsError),
    /// The variant acts on models and no bundle is loaded: the front end words the refusal
    /// with its own flags.
    #[error("variant {} needs a model bundle", .variant.as_str())]
    NeedsBundle { variant: Variant },
    #[error(
        "variant {} acts on the models {} that the {bundle} lacks (a partial bundle): pass a complete bundle, or a variant whose models it has",
        .variant.as_str(),
        .missing.join(", ")
    )]
    PartialBundle {
        variant: Variant,
        missing: Vec<&'static str>,
        bundle: String,
    },
    /// The bundle was trained for another backbone (or does not say which).
    #[error(
        "the {bundle} was trained for backbone {trained_for}, and this run flies {flown}: train a bundle for this backbone (python -m raco_training fit --backbone ...), or accept the mismatch explicitly (--allow-backbone-mismatch; raco_py: allow_backbone_mismatch=True), which marks every result file: {manifest}"
    )]
    BackboneMismatch {
        bundle: String,
        trained_for: String,
        flown: String,
        manifest: String,
    },
    /// An external backbone was named at open and not passed to the run.
    #[error("the session's backbone ({0}) is external and this run was given none")]
    NoBackbone(String),
    #[error(transparent)]
    Run(#[from] RunError),
}

/// A bundle runs only with the backbone it was trained for, unless the mismatch is allowed;
/// then the mismatch is returned, for every result file to carry.
fn check_backbone(
    models: &LoadedModels,
    source: &BundleSource,
    flown: &BackboneIdentity,
    allow: bool,
) -> Result<Option<BackboneMismatch>, SessionError> {
    let trained_for = models.bundle.trained_for();
    if trained_for.as_ref().is_some_and(|t| t.same_backbone(flown)) {
        return Ok(None);
    }
    if allow {
        log::warn!(
            "the bundle {} was trained for {}; flying {} as asked (--allow-backbone-mismatch), and every result says so",
            source.label,
            trained_for.as_ref().map_or(
                "an unnamed backbone".to_string(),
                BackboneIdentity::describe
            ),
            flown.describe()
        );
        return Ok(Some(BackboneMismatch {
            trained_for,
            flown: flown.clone(),
        }));
    }
    Err(SessionError::BackboneMismatch {
        bundle: format!("bundle {}", source.label),
        trained_for: trained_for
            .map_or("(none: its manifest names no backbone)".to_string(), |t| {
                t.describe()
            }),
        flown: flown.describe(),
        manifest: models.bundle.manifest_path().display().to_string(),
    })
}

/// The bundle's models, checked now (their sessions opened by `check` or `run_episodes` once a
/// run will call a model: RACO-Base with a bundle, named for its identity, never starts ONNX
/// Runtime), and the backbone mismatch, when allowed.
fn load_bundle(
    bundle: Option<&BundleSource>,
    image_dim: usize,
    flown: &BackboneIdentity,
    options: &SessionOptions,
) -> Result<(Option<LoadedModels>, Option<BackboneMismatch>), SessionError> {
    let Some(b) = bundle else {
        return Ok((None, None));
    };
    let m = LoadedModels::open_deferred(&b.dir, image_dim, options.require_all_models)?;
    let mismatch = check_backbone(&m, b, flown, options.allow_backbone_mismatch)?;
    Ok((Some(m), mismatch))
}

enum OwnedBackbone {
    Simulated(Box<SimulatedBackbone>),
    Replay(ReplayBackbone),
    Learned(Box<crate::learned::LearnedBackbone>),
    External,
}

/// The prepared runtime (see the module docs).
pub struct Session {
    /// The world the backbone perceives (every object, clean).
    pub world: BTreeMap<String, SceneView>,
    /// RACO's runtime maps (perturbed when asked).
    pub maps: BTreeMap<String, RuntimeScene>,
    pub models: Option<LoadedModels>,
    pub perturbation: Perturbation,
    pub options: SessionOptions,
    /// How results describe the backbone, e.g. `simulated-hett (seed 0)`.
    pub backbone_label: String,
    /// The width of the map's image features (the selector's token width follows it).
    pub image_dim: usize,
    /// Who the backbone is (what the bundle was checked against).
    pub backbone_identity: BackboneIdentity,
    /// Set when the bundle was trained for another backbone and the mismatch was allowed.
    pub backbone_mismatch: Option<BackboneMismatch>,
    backbone: OwnedBackbone,
    /// Whether the bundle's outputs are kept by input ([`Session::keep_model_outputs`]).
    keep_outputs: bool,
}

impl Session {
    /// Builds the world and runtime maps from `ds` (and its appearance table, when the dataset
    /// has one), the backbone, and loads the bundle. `world_files` is called only for the
    /// simulated backbone.
    pub fn open(
        ds: &Dataset,
        appearance: Option<&AppearanceTable>,
        world_files: impl FnOnce() -> Result<WorldFiles, crate::view::SynthFileError>,
        options: SessionOptions,
    ) -> Result<Self, SessionError> {
        let perturbation = Perturbation::parse(&options.perturb, options.perturb_seed)?;
        let world = scene_views(ds, appearance);
        let maps = runtime_scenes(&world, &perturbation);
        let image_dim = maps.values().map(|m| m.image_dim).max().unwrap_or(0);
        let (backbone, backbone_label, backbone_identity) = match &options.backbone {
            BackboneSpec::Simulated { seed, params } => {
                let files = world_files()?;
                if files.is_none() {
                    log::info!(
                        "note: the dataset has no lguvi_synth appearance file; the simulated backbone perceives by geometry only"
                    );
                }
                let mut sim = SimulatedBackbone::new(ds, files, *seed);
                if let Some(f) = params {
                    let (p, view, sha) = SimParams::from_file(f)?;
                    sim = sim.with_params(p, sha).with_view(view);
                }
                let identity = sim.identity();
                (
                    OwnedBackbone::Simulated(Box::new(sim)),
                    format!("simulated-hett (seed {seed})"),
                    identity,
                )
            }
            BackboneSpec::Replay(f) => {
                let replay = ReplayBackbone::from_jsonl(f)?;
                let identity = replay.identity();
                (
                    OwnedBackbone::Replay(replay),
                    format!("replay ({})", f.display()),
                    identity,
                )
            }
            BackboneSpec::Learned { dir, seed } => {
                let learned = crate::learned::LearnedBackbone::open(dir, *seed)?;
                learned.check_image_dim(image_dim)?;
                let identity = learned.identity();
                (
                    OwnedBackbone::Learned(Box::new(learned)),
                    format!("{} ({}, seed {seed})", identity.name, dir.display()),
                    identity,
                )
            }
            BackboneSpec::External { label, identity } => {
                (OwnedBackbone::External, label.clone(), identity.clone())
            }
        };
        let (models, backbone_mismatch) = load_bundle(
            options.bundle.as_ref(),
            image_dim,
            &backbone_identity,
            &options,
        )?;
        Ok(Self {
            world,
            maps,
            models,
            perturbation,
            options,
            backbone_label,
            image_dim,
            backbone_identity,
            backbone_mismatch,
            backbone,
            keep_outputs: false,
        })
    }

    /// From now on the bundle's models, and any bundle [`Session::set_bundle`] loads later, keep
    /// their outputs by input, so that a run asking inputs an earlier run asked reads the
    /// outputs instead of calling the models (`crate::models::memo`). For a caller that flies
    /// several variants of the same episodes in one session (`reproduce`, `seeds`); the runs are
    /// the same bytes as without (for models whose output depends on their input alone, as the
    /// runtime's batching assumes). Off by default: one run would only pay for the digests.
    pub fn keep_model_outputs(&mut self) {
        self.keep_outputs = true;
        if let Some(m) = &mut self.models {
            m.keep_model_outputs();
        }
    }

    /// What the bundle's output memo did so far; `None` without a bundle or when outputs are
    /// not kept.
    pub fn output_memo_stats(&self) -> Option<OutputMemoStats> {
        self.models
            .as_ref()
            .and_then(LoadedModels::output_memo_stats)
    }

    /// The session's own backbone; `None` for an external one.
    pub fn backbone(&self) -> Option<&dyn Backbone> {
        match &self.backbone {
            OwnedBackbone::Simulated(s) => Some(s.as_ref()),
            OwnedBackbone::Replay(r) => Some(r),
            OwnedBackbone::Learned(l) => Some(l.as_ref()),
            OwnedBackbone::External => None,
        }
    }

    /// The simulated backbone, when the session flies it (its coarse-goal modes are a
    /// diagnostic of the world, not of RACO).
    pub fn simulated(&self) -> Option<&SimulatedBackbone> {
        match &self.backbone {
            OwnedBackbone::Simulated(s) => Some(s),
            _ => None,
        }
    }

    /// The same world, runtime maps and backbone, with what the backbone has kept (its memo of
    /// Stage-2 plans or outputs), under another bundle (or none), loaded and checked against the
    /// backbone as [`Session::open`] does. On an error the session is left as it was.
    pub fn set_bundle(&mut self, bundle: Option<BundleSource>) -> Result<(), SessionError> {
        let (models, mismatch) = load_bundle(
            bundle.as_ref(),
            self.image_dim,
            &self.backbone_identity,
            &self.options,
        )?;
        self.models = models;
        if self.keep_outputs {
            self.keep_model_outputs();
        }
        self.backbone_mismatch = mismatch;
        self.options.bundle = bundle;
        Ok(())
    }

    /// `bundle DIR` (with the bundle's label), or `None` without a bundle.
    pub fn bundle_note(&self) -> Option<String> {
        self.options
            .bundle
            .as_ref()
            .map(|b| format!("bundle {}", b.label))
    }

    /// Opens the bundle's ONNX Runtime sessions now (a no-op without a bundle or once open), for a
    /// caller that will call models whatever it runs and wants a broken ONNX Runtime or model file
    /// to fail before anything else: `reproduce`, and `raco_py.Runtime`, which always runs the
    /// models in shadow mode.
    pub fn open_models(&self) -> Result<(), SessionError> {
        if let Some(m) = &self.models {
            m.ensure_open()?;
        }
        Ok(())
    }

    /// Whether `variant` can run: it needs a bundle when it acts on models, and for a result
    /// (`log_features` false) the bundle must hold every model it acts on.
    pub fn check(&self, variant: Variant, log_features: bool) -> Result<(), SessionError> {
        let Some(m) = &self.models else {
            return if variant.needs_models() {
                Err(SessionError::NeedsBundle { variant })
            } else {
                Ok(())
            };
        };
        if !log_features {
            let missing = variant.missing_models(&m.present());
            if !missing.is_empty() {
                return Err(SessionError::PartialBundle {
                    variant,
                    missing,
                    bundle: self.bundle_note().unwrap_or_default(),
                });
            }
        }
        if variant.needs_models() || log_features {
            m.ensure_open()?;
        }
        Ok(())
    }

    /// Runs `episodes` (a split or any chunk of one) in order; each episode's run depends only
    /// on that episode, so chunks give the same runs as the whole.
    pub fn run_episodes(
        &self,
        episodes: &[Episode],
        req: &RunRequest<'_>,
        tick: &(dyn Fn() + Sync),
    ) -> Result<Vec<(EpisodeId, EpisodeRun)>, SessionError> {
        self.check(req.variant, req.log_features)?;
        let backbone = self.flown(req.backbone)?;
        let (models, opts, maps) = self.prepared(req)?;
        Ok(run_episodes(
            episodes,
            &self.world,
            maps,
            backbone,
            models.as_ref(),
            &opts,
            tick,
        )?)
    }

    /// The backbone a run flies: `given`, else the session's own.
    fn flown<'s>(
        &'s self,
        given: Option<&'s dyn Backbone>,
    ) -> Result<&'s dyn Backbone, SessionError> {
        given
            .or_else(|| self.backbone())
            .ok_or_else(|| SessionError::NoBackbone(self.backbone_label.clone()))
    }

    /// The models `req` consults (their sessions opened), its options and its runtime maps.
    fn prepared<'s>(&'s self, req: &RunRequest<'s>) -> Result<Prepared<'s>, SessionError> {
        let consult = match req.models {
            ModelUse::Shadow => true,
            ModelUse::Needed => req.variant.needs_models() || req.log_features,
        };
        let models = match &self.models {
            Some(m) if consult => {
                m.ensure_open()?;
                Some(m.models())
            }
            _ => None,
        };
        let opts = RunOptions {
            variant: req.variant,
            log_features: req.log_features,
            chunk: self.options.chunk,
        };
        Ok((models, opts, req.maps.unwrap_or(&self.maps)))
    }

    /// [`Session::run_episodes`] of RACO-Base (a result run, with `base` or the session's
    /// backbone) and of `req`, in one pass: each episode is opened once (its instruction
    /// parsed, its coarse goal asked of `req`'s backbone, its anchors drawn) and both flights
    /// start from it ([`crate::eval::run_episodes_with_base`]). The runs are those of the two
    /// calls byte for byte; `base` and `req.backbone` must fly the same backbone, or one a
    /// wrapper of the other (a [`crate::backbone::Recorder`]). The variant is checked before
    /// anything flies; `tick` is called once per episode.
    pub fn run_episodes_with_base(
        &self,
        episodes: &[Episode],
        req: &RunRequest<'_>,
        base: Option<&dyn Backbone>,
        tick: &(dyn Fn() + Sync),
    ) -> Result<crate::eval::BaseAndVariant, SessionError> {
        // RACO-Base needs no model, so only the variant can be refused.
        self.check(req.variant, req.log_features)?;
        let (base, backbone) = (self.flown(base)?, self.flown(req.backbone)?);
        let (models, opts, maps) = self.prepared(req)?;
        Ok(crate::eval::run_episodes_with_base(
            episodes,
            &self.world,
            maps,
            base,
            backbone,
            models.as_ref(),
            &opts,
            tick,
        )?)
    }

    /// Runs every episode of `split` of `ds` (none when the split is absent).
    pub fn run_split(
        &self,
        ds: &Dataset,
        split: Split,
        req: &RunRequest<'_>,
        tick: &(dyn Fn() + Sync),
    ) -> Result<Vec<(EpisodeId, EpisodeRun)>, SessionError> {
        let eps = ds.splits.get(&split).map_or(&[][..], |e| &e.episodes);
        self.run_episodes(eps, req, tick)
    }

    /// Scores `runs` as method `method` with LG-UVI (the trajectories carry the action ends
    /// and RACO's claimed object; `opts.association` says whether the claim is used).
    pub fn score(
        &self,
        ds: &Dataset,
        scenes: &PreparedScenes,
        split: Split,
        runs: &[(EpisodeId, EpisodeRun)],
        method: &str,
        opts: &ScoreOptions,
    ) -> Result<ScoreFile, ScoreError> {
        score_split(ds, scenes, split, &trajectories(runs, method), method, opts)
    }
}
