//! The prepared runtime of the CLI's runtime commands: the dataset (and its prepared scenes for
//! scoring) with a [`raco_runtime::session::Session`] over it. The CLI's own policy lives here:
//! where the bundle comes from when none is named (`--bundle`, `$RACO_BUNDLE`, the repository's
//! `models/embedded`), how a refusal is worded with the CLI's flags, and the progress bar.
//! Everything else (world, maps, backbone, models, the checks before a run) is the session's.

use std::path::{Path, PathBuf};

use anyhow::bail;
use rayon::prelude::*;
use serde::Serialize;

use lguvi_core::lguvi::PreparedScenes;
use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::{Dataset, EpisodeId, Split};
use lguvi_core::score::ScoreOptions;
use lguvi_core::stats::Bootstrap;
use lguvi_core::trajectories::{MethodTrajectory, TrajectorySet};
use raco_runtime::backbone::Backbone;
use raco_runtime::runner::{EpisodeRun, Variant, random_flight};
use raco_runtime::session::{
    BackboneSpec, BundleSource, ModelUse, RunRequest, Session, SessionError, SessionOptions,
};
use raco_runtime::view::{RuntimeEpisode, load_appearance};
use raco_runtime::world::{CoarseMode, load_world_files};

use crate::args::{EvalArgs, RuntimeArgs};
use crate::data;

/// The environment variable naming the bundle to use when `--bundle` is not given.
pub const BUNDLE_ENV: &str = "RACO_BUNDLE";

/// The committed bundle of the repository this binary was built from.
pub const REPO_BUNDLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/embedded");

/// Where the bundle comes from when none is named, for the backbone `backbone` (as `--backbone`
/// spells it), with the name results show for it: `$RACO_BUNDLE`; then, for `learned:DIR`, the
/// bundle trained for that backbone in `DIR/raco`; else the committed bundle of the repository
/// the binary was built from (shown as `models/embedded`, so that result files do not depend on
/// where the checkout lies); never the current directory. `Ok(None)` when none exists; an error
/// when `$RACO_BUNDLE` names a folder without a manifest. (A bundle found for another backbone
/// is still refused by the session's backbone check.)
pub fn default_bundle_for(backbone: &str) -> anyhow::Result<Option<(PathBuf, String)>> {
    if let Some(dir) = backbone.strip_prefix("learned:")
        && std::env::var_os(BUNDLE_ENV).is_none_or(|v| v.is_empty())
    {
        let d = Path::new(dir).join("raco");
        return Ok(d.join("manifest.json").is_file().then(|| {
            let label = d.display().to_string();
            (d, label)
        }));
    }
    default_bundle()
}

/// [`default_bundle_for`] the simulated backbone.
pub fn default_bundle() -> anyhow::Result<Option<(PathBuf, String)>> {
    if let Some(v) = std::env::var_os(BUNDLE_ENV).filter(|v| !v.is_empty()) {
        let d = PathBuf::from(v);
        if !d.join("manifest.json").is_file() {
            bail!(
                "{BUNDLE_ENV}={} is not a model bundle (no manifest.json there)",
                d.display()
            );
        }
        let label = d.display().to_string();
        return Ok(Some((d, label)));
    }
    let repo = Path::new(REPO_BUNDLE);
    Ok(repo
        .join("manifest.json")
        .is_file()
        .then(|| (repo.to_path_buf(), "models/embedded".to_string())))
}

/// The refusal for a variant that needs models when no bundle is loaded.
pub fn needs_bundle_error(variant: Variant, no_bundle: bool) -> anyhow::Error {
    let why = if no_bundle {
        "--no-bundle was given".to_string()
    } else {
        format!(
            "none was found (no --bundle, {BUNDLE_ENV} unset, and no DIR/raco/manifest.json for --backbone learned:DIR or, for the others, no models/embedded in the repository this binary was built from)"
        )
    };
    anyhow::anyhow!(
        "variant {} needs a model bundle and {why}: pass --bundle DIR or set {BUNDLE_ENV}=DIR (train one with `python -m raco_training fit --backbone B --out DIR`); without a bundle only base, nearest-type and nearest-type+geometry-terminal run",
        variant.as_str()
    )
}

/// A session error in the CLI's words: the refusal for want of a bundle names its flags.
pub fn session_error(e: SessionError, no_bundle: bool) -> anyhow::Error {
    match e {
        SessionError::NeedsBundle { variant } => needs_bundle_error(variant, no_bundle),
        other => other.into(),
    }
}

/// The prepared runtime: the dataset and the session over it.
pub struct Setup {
    pub ds: Dataset,
    pub scenes: PreparedScenes,
    pub session: Session,
    /// How results name the bundle: `bundle LABEL`, or why there is none.
    pub bundle_note: String,
    /// `--no-bundle` was given (as opposed to no bundle found).
    pub no_bundle: bool,
}

/// The bundle note of a run with `--no-bundle`.
pub const NO_BUNDLE: &str = "no model bundle (--no-bundle)";

/// Starts finding and loading ONNX Runtime on a thread of its own when the command will need it
/// (`needed`; the learned backbone always does), so that the `$PYTHON` subprocess that finds the
/// library runs while the dataset is read rather than after. The result is kept by
/// `raco_runtime::onnx::init` and met again, error included, where the sessions open.
/// `main` waits for it before the process ends ([`wait_for_onnx_runtime`]): a command that fails
/// early must not exit while that thread is inside the library's loading (which crashed with
/// SIGSEGV).
pub fn start_onnx_runtime_early(a: &RuntimeArgs, needed: bool) {
    let learned = a.backbone.starts_with("learned:");
    if (needed && !a.no_bundle) || learned {
        let handle = std::thread::spawn(|| {
            let _ = raco_runtime::onnx::init();
        });
        *EARLY_ONNX.lock().unwrap_or_else(|p| p.into_inner()) = Some(handle);
    }
}

static EARLY_ONNX: std::sync::Mutex<Option<std::thread::JoinHandle<()>>> =
    std::sync::Mutex::new(None);

/// Waits for the thread of [`start_onnx_runtime_early`], if one was started (a no-op otherwise).
pub fn wait_for_onnx_runtime() {
    let handle = EARLY_ONNX.lock().unwrap_or_else(|p| p.into_inner()).take();
    if let Some(h) = handle {
        let _ = h.join();
    }
}

pub fn setup(a: &RuntimeArgs) -> anyhow::Result<Setup> {
    setup_for(a, true, None)
}

/// The prepared runtime, every model required when `require_all_models`. When `only` names a
/// split, only its episodes are parsed (a command that flies that split alone: `eval`,
/// `features`); the data hash is the same either way.
pub fn setup_for(
    a: &RuntimeArgs,
    require_all_models: bool,
    only: Option<Split>,
) -> anyhow::Result<Setup> {
    let spec = BackboneSpec::parse(&a.backbone, a.sim_seed);
    let simulated = matches!(spec, Some(BackboneSpec::Simulated { .. }));
    // The appearance file is read twice, for the runtime's image features and for the
    // simulated backbone's attributes: both beside the dataset's parse, which does not need
    // them. Their errors come where they came when they were read after it.
    let (ds, src, (appearance, world_files)) =
        data::open_with_source_beside(&a.data, only, |src| {
            rayon::join(
                || load_appearance(src),
                || simulated.then(|| load_world_files(src)),
            )
        })?;
    let src: &dyn lguvi_core::source::FileSource = src.as_ref();
    let appearance = appearance.map_err(anyhow::Error::msg)?;
    let Some(mut backbone) = spec else {
        bail!(
            "unknown backbone `{}` (simulated, replay:FILE or learned:DIR)",
            a.backbone
        );
    };
    match (&mut backbone, &a.sim_params) {
        (BackboneSpec::Simulated { params, .. }, Some(f)) => *params = Some(f.clone()),
        (_, Some(f)) => bail!(
            "--sim-params {} sets the simulated backbone's parameters, and this run flies --backbone {}",
            f.display(),
            a.backbone
        ),
        _ => {}
    }
    let bundle = match (&a.bundle, a.no_bundle) {
        (_, true) => None,
        (Some(d), _) => Some((d.clone(), d.display().to_string())),
        (None, false) => default_bundle_for(&a.backbone)?,
    };
    let options = SessionOptions {
        backbone,
        perturb: a.perturb.clone(),
        perturb_seed: a.perturb_seed,
        bundle: bundle.map(|(dir, label)| BundleSource { dir, label }),
        require_all_models,
        allow_backbone_mismatch: a.allow_backbone_mismatch,
        chunk: raco_runtime::eval::DEFAULT_CHUNK,
    };
    let world_files = move || world_files.unwrap_or_else(|| load_world_files(src));
    let session = Session::open(&ds, appearance.as_ref(), world_files, options)
        .map_err(|e| session_error(e, a.no_bundle))?;
    let bundle_note = match session.bundle_note() {
        Some(n) => n,
        None if a.no_bundle => NO_BUNDLE.to_string(),
        None => "no model bundle found".to_string(),
    };
    let scenes = PreparedScenes::new(&ds);
    Ok(Setup {
        ds,
        scenes,
        session,
        bundle_note,
        no_bundle: a.no_bundle,
    })
}

impl Setup {
    /// Goes on under the bundle in `dir`, as `--bundle DIR` would have opened it, keeping the
    /// dataset, the maps and the backbone with what it has kept: `seeds`, whose bundles of a
    /// world and simulator seed fly with the backbone that flew its base. On an error the setup
    /// is left as it was.
    pub fn set_bundle(&mut self, dir: &Path) -> anyhow::Result<()> {
        let bundle = BundleSource {
            dir: dir.to_path_buf(),
            label: dir.display().to_string(),
        };
        self.session
            .set_bundle(Some(bundle))
            .map_err(|e| session_error(e, false))?;
        self.no_bundle = false;
        self.bundle_note = self
            .session
            .bundle_note()
            .unwrap_or_else(|| NO_BUNDLE.to_string());
        Ok(())
    }

    /// The session's backbone (the CLI opens only backbones the session owns).
    pub fn backbone(&self) -> anyhow::Result<&dyn Backbone> {
        self.session
            .backbone()
            .ok_or_else(|| anyhow::anyhow!("no backbone: {}", self.session.backbone_label))
    }

    /// Runs one variant of the runtime on a split of episodes (models consulted only where
    /// the variant acts on them, or in shadow mode for feature tables); refuses a variant that
    /// cannot run as asked.
    pub fn run(
        &self,
        episodes: &[lguvi_core::model::Episode],
        req: &RunRequest<'_>,
        tick: &(dyn Fn() + Sync),
    ) -> anyhow::Result<Vec<(EpisodeId, EpisodeRun)>> {
        self.session
            .run_episodes(episodes, req, tick)
            .map_err(|e| session_error(e, self.no_bundle))
    }

    /// The episodes of `split` (none when the split is absent).
    pub fn episodes(&self, split: Split) -> &[lguvi_core::model::Episode] {
        self.ds.splits.get(&split).map_or(&[][..], |e| &e.episodes)
    }
}

/// Progress of `n` episodes labelled `what` (split and variant): `progress.rs`.
pub fn progress(n: usize, what: &str) -> crate::progress::Progress {
    crate::progress::Progress::new(n as u64, what)
}

/// Runs one variant of the runtime on a split, with a progress bar.
pub fn run_variant(
    s: &Setup,
    split: Split,
    variant: Variant,
    log_features: bool,
    backbone: &dyn Backbone,
) -> anyhow::Result<Vec<(EpisodeId, EpisodeRun)>> {
    s.session
        .check(variant, log_features)
        .map_err(|e| session_error(e, s.no_bundle))?;
    let eps = s.episodes(split);
    let pb = progress(eps.len(), &format!("{split} {}", variant.as_str()));
    let tick = || pb.inc(1);
    let req = RunRequest {
        variant,
        log_features,
        models: ModelUse::Needed,
        backbone: Some(backbone),
        maps: None,
    };
    let runs = s.run(eps, &req, &tick)?;
    pb.finish_and_clear();
    Ok(runs)
}

/// [`run_variant`] of RACO-Base with `base` and of `variant` with `backbone`, in one pass over
/// the split (`Session::run_episodes_with_base`: the same runs), with one progress bar.
pub fn run_with_base(
    s: &Setup,
    split: Split,
    variant: Variant,
    base: &dyn Backbone,
    backbone: &dyn Backbone,
) -> anyhow::Result<raco_runtime::eval::BaseAndVariant> {
    let eps = s.episodes(split);
    let pb = progress(eps.len(), &format!("{split} base+{}", variant.as_str()));
    let tick = || pb.inc(1);
    let req = RunRequest {
        variant,
        log_features: false,
        models: ModelUse::Needed,
        backbone: Some(backbone),
        maps: None,
    };
    let runs = s
        .session
        .run_episodes_with_base(eps, &req, Some(base), &tick)
        .map_err(|e| session_error(e, s.no_bundle))?;
    pb.finish_and_clear();
    Ok(runs)
}

/// How `eval` scores runs (or any trajectories): the hett_2d profile, `a`'s build options and
/// bootstrap, every episode required.
pub fn score_options(a: &EvalArgs, association: Association) -> ScoreOptions {
    ScoreOptions {
        profile: Profile::Hett2d,
        build: crate::args::build_config(&a.rt.build),
        bootstrap: Bootstrap {
            samples: a.bootstrap.max(1),
            seed: a.bootstrap_seed,
        },
        allow_missing: false,
        association,
    }
}

pub fn random_trajectories(s: &Setup, split: Split, seed: u64) -> TrajectorySet {
    let eps =
        s.ds.splits
            .get(&split)
            .map(|e| e.episodes.as_slice())
            .unwrap_or(&[]);
    TrajectorySet {
        // Each flight depends on its episode and the seed alone: flown in parallel.
        by_episode: eps
            .par_iter()
            .filter_map(|e| {
                let v = s.session.world.get(&e.id.map_name)?;
                let (points, action_ends) =
                    random_flight(&RuntimeEpisode::from_episode(e), v, seed);
                Some((
                    e.id.clone(),
                    MethodTrajectory {
                        action_ends,
                        ..MethodTrajectory::new(points, None)
                    },
                ))
            })
            .collect(),
        format: "random",
        source: format!("random (seed {seed})"),
    }
}

/// Shares of the simulated backbone's coarse-goal modes.
#[derive(Debug, Clone, Serialize, Default)]
pub struct CoarseModes {
    pub near_correct: usize,
    pub drift: usize,
    pub far_off: usize,
}

pub fn coarse_modes(s: &Setup, split: Split) -> Option<CoarseModes> {
    let sim = s.session.simulated()?;
    let eps = s.ds.splits.get(&split)?;
    let modes: Vec<CoarseMode> = eps
        .episodes
        .par_iter()
        .map(|e| {
            let v = s.session.world.get(&e.id.map_name)?;
            Some(sim.coarse(&RuntimeEpisode::from_episode(e), v).ok()?.0)
        })
        .collect::<Option<_>>()?;
    let mut m = CoarseModes::default();
    for mode in modes {
        match mode {
            CoarseMode::NearCorrect => m.near_correct += 1,
            CoarseMode::Drift => m.drift += 1,
            CoarseMode::FarOff => m.far_off += 1,
        }
    }
    Some(m)
}
