//! One RACO episode, end to end: the paper's algorithm (§3, S1.2–S1.4) for any [`Backbone`],
//! calling the correction stages of [`crate::stages`] in order ([`run_episode`]):
//! 1. parse the type cue; ask the backbone for g0; build A_run(g0, ĉ) (K = 32);
//! 2. **pre-stage** ([`crate::stages::pre`]): gate ρ_pre and ranker u_j; accept
//!    a* = argmax u when ρ_pre ≥ 0.55, u(a*) ≥ 0.05, Δu ≥ 0 and ‖p(a*) − g0‖ ≤ 80 m; Stage 1
//!    then flies to p(a*);
//! 3. **Stage 1**: coarse steps toward the (corrected) goal until within 5 m;
//! 4. **boundary** ([`crate::stages::boundary`]): selector scores over A_run
//!    (`lg_uvi_choice_scores`), gate p_B; when p_B > τ_B, the `top_score` picker takes the best
//!    anchor within 80 m of the UAV and RACO replans toward it until within 8 m or 8 extra
//!    coarse steps; otherwise Stage 2 starts from the original handoff;
//! 5. **Stage 2**: the backbone's actions from the handoff, within the action budget (20);
//! 6. **terminal** ([`crate::stages::terminal`]): with a_T the pre-stage anchor and
//!    d_T = ‖x_T − p(a_T)‖, for 20 ≤ d_T ≤ 35 the scorer rates each α ∈ {0, 0.5, 0.75, 1, 1.25};
//!    the argmax is applied when its score is > 0 and α > 0, moving x_T toward p(a_T) by
//!    min(α m_geo(d_T), d_T).
//!
//! Models run whenever the bundle has them ("shadow" mode in variants that do not act on
//! them), so the decisions a variant would take are always reported, and training can read
//! the features a full run would compute.
//!
//! This module also opens a bundle against the stages' feature lists ([`LoadedModels`]) and
//! keeps the older paths of what moved to [`crate::stages`], [`crate::models`] and
//! [`crate::variant`] as re-exports.

use std::collections::HashMap;
use std::sync::OnceLock;

use lguvi_core::model::ObjectType;
use lguvi_core::perception::PerceptionScene;
use lguvi_core::rng::Rng;
use serde::{Deserialize, Serialize};

use crate::anchors::AnchorIndex;
use crate::backbone::{Backbone, BackboneError, CoarseOutput, Stage2Action, Stage2Context};
use crate::bundle::{Bundle, ExpectedModel};
use crate::executor::{Flight, GOAL_TOLERANCE_M, MAX_ACTIONS, Stage};
use crate::models::memo::{OutputMemo, OutputMemoStats};
use crate::models::{OPTIONAL_THRESHOLD_NAMES, PROBABILITY_THRESHOLDS};
use crate::onnx::{ModelKind, ModelPool, OrtError};
use crate::parser::{self, ParsedInstruction};
use crate::stages::boundary::{self, BoundaryStage, BoundaryState};
use crate::stages::confirm::{self, ConfirmDecision, ConfirmOutcome, ConfirmRows, ConfirmState};
use crate::stages::context::{AnchorSet, EpisodeContext, landmarks};
use crate::stages::pre::{self, PreStage};
use crate::stages::selector::{self, SelectorScores, selector_features};
use crate::stages::terminal::{self, TerminalStage, TerminalState};
use crate::stages::{BOUNDARY_GATE, CONFIRM, PRE_GATE, PRE_RANKER, TERMINAL};
use crate::view::{RuntimeEpisode, SceneView};

pub use crate::models::{MODEL_NAMES, ModelName, Models, THRESHOLD_NAMES, Thresholds};
pub use crate::names::UnknownName;
pub use crate::stages::boundary::{
    BOUNDARY_ADMISSIBLE_M, BoundaryDecision, REPLAN_MAX_STEPS, REPLAN_TOLERANCE_M, boundary_pick,
};
pub use crate::stages::pre::{PRE_MAX_SHIFT_M, PreDecision, pre_accept};
pub use crate::stages::terminal::{
    TERMINAL_BAND_M, TerminalDecision, TerminalMode, terminal_choose, terminal_eligible,
    terminal_move,
};
pub use crate::variant::{Plan, Variant};

/// Why a bundle could not be used: refused (the caller's input) or ONNX Runtime failed.
#[derive(Debug, thiserror::Error)]
pub enum ModelsError {
    #[error(transparent)]
    Bundle(#[from] crate::bundle::BundleError),
    #[error(transparent)]
    Onnx(#[from] OrtError),
    #[error("bundle threshold `{name}` is not one the runtime reads ({known}): {path}")]
    UnknownThreshold {
        name: String,
        known: String,
        path: String,
    },
    #[error(
        "bundle manifest has no threshold `{name}` (it has: {present}); a complete bundle gives every one ({known}) rather than leave the runtime to a default: {path}"
    )]
    MissingThreshold {
        name: String,
        present: String,
        known: String,
        path: String,
    },
    #[error(
        "bundle manifest field `thresholds.{name}`: {value} is outside [0, 1] (it gates a probability): {path}"
    )]
    BadThreshold {
        name: String,
        value: f64,
        path: String,
    },
}

/// A loaded, validated bundle with its sessions.
pub struct LoadedModels {
    pub bundle: Bundle,
    /// The bundle's sessions (its output memo, once kept, answers for these models only).
    pub pool: ModelPool,
    pub thresholds: Thresholds,
    pub selector_features: Vec<String>,
    /// The models' outputs by input, once [`LoadedModels::keep_model_outputs`] asked for them.
    output_memo: Option<OutputMemo>,
}

/// What [`LoadedModels::open`] asks of a bundle: the five models with the runtime's feature
/// lists (`selector` takes the selector features of the image dimension in use).
pub fn expected_models<'a>(selector: &'a [&'a str], require_all: bool) -> [ExpectedModel<'a>; 6] {
    ModelName::ALL.map(|name| {
        let (kind, features) = match name {
            ModelName::PreGate => (ModelKind::Classifier, PRE_GATE),
            ModelName::PreRanker => (ModelKind::Classifier, PRE_RANKER),
            ModelName::BoundaryGate => (ModelKind::Classifier, BOUNDARY_GATE),
            ModelName::Terminal => (ModelKind::Classifier, TERMINAL),
            ModelName::Selector => (ModelKind::TokenScorer, selector),
            ModelName::Confirm => (ModelKind::Classifier, CONFIRM),
        };
        ExpectedModel {
            name: name.as_str(),
            kind,
            features,
            required: require_all && !name.optional(),
        }
    })
}

impl LoadedModels {
    /// Loads `dir` against the runtime's feature lists (image features of `image_dim` values).
    /// With `require_all` every model of [`MODEL_NAMES`] must be present; otherwise a partial
    /// bundle loads (training uses one to compute the features of later stages).
    pub fn open(
        dir: &std::path::Path,
        image_dim: usize,
        require_all: bool,
    ) -> Result<LoadedModels, ModelsError> {
        Self::load(dir, image_dim, require_all, false)
    }

    /// [`LoadedModels::open`] with every check of the bundle (files, hashes, feature lists,
    /// thresholds) but no ONNX Runtime session yet: [`LoadedModels::ensure_open`] opens them, or
    /// the first model call. A session uses it so that a run that never calls a model (RACO-Base
    /// with a bundle) neither starts ONNX Runtime nor looks for it.
    pub fn open_deferred(
        dir: &std::path::Path,
        image_dim: usize,
        require_all: bool,
    ) -> Result<LoadedModels, ModelsError> {
        Self::load(dir, image_dim, require_all, true)
    }

    /// Opens the sessions of a deferred bundle (a no-op once open), so that a bad model file fails
    /// before a run, with the error [`LoadedModels::open`] gives.
    pub fn ensure_open(&self) -> Result<(), ModelsError> {
        Ok(self.pool.ensure_open()?)
    }

    fn load(
        dir: &std::path::Path,
        image_dim: usize,
        require_all: bool,
        deferred: bool,
    ) -> Result<LoadedModels, ModelsError> {
        let sel = selector_features(image_dim);
        let sel_refs: Vec<&str> = sel.iter().map(String::as_str).collect();
        let expected = expected_models(&sel_refs, require_all);
        let bundle = Bundle::load(dir, &expected)?;
        if let Some(name) = bundle.thresholds().keys().find(|k| {
            !THRESHOLD_NAMES.contains(&k.as_str())
                && !OPTIONAL_THRESHOLD_NAMES.contains(&k.as_str())
        }) {
            let known: Vec<&str> = THRESHOLD_NAMES
                .iter()
                .chain(&OPTIONAL_THRESHOLD_NAMES)
                .copied()
                .collect();
            return Err(ModelsError::UnknownThreshold {
                name: name.clone(),
                known: known.join(", "),
                path: bundle.manifest_path().display().to_string(),
            });
        }
        if let Some((name, value)) = bundle.thresholds().iter().find(|(k, v)| {
            PROBABILITY_THRESHOLDS.contains(&k.as_str()) && !(0.0..=1.0).contains(*v)
        }) {
            return Err(ModelsError::BadThreshold {
                name: name.clone(),
                value: *value,
                path: bundle.manifest_path().display().to_string(),
            });
        }
        // A complete bundle (what eval runs) must give every threshold: a missing or partial
        // `thresholds` object used to fall back to the defaults without a word. A partial bundle
        // (training's shadow runs) may still leave them out.
        if require_all
            && let Some(name) = THRESHOLD_NAMES
                .iter()
                .find(|n| bundle.threshold(n).is_none())
        {
            let present: Vec<&str> = bundle.thresholds().keys().map(String::as_str).collect();
            return Err(ModelsError::MissingThreshold {
                name: (*name).to_string(),
                present: if present.is_empty() {
                    "none".to_string()
                } else {
                    present.join(", ")
                },
                known: THRESHOLD_NAMES.join(", "),
                path: bundle.manifest_path().display().to_string(),
            });
        }
        let pool = if deferred {
            bundle.deferred_pool()
        } else {
            bundle.open_pool()?
        };
        let thresholds = Thresholds::from_bundle(&bundle);
        Ok(LoadedModels {
            bundle,
            pool,
            thresholds,
            selector_features: sel,
            output_memo: None,
        })
    }

    /// Keeps the models' outputs by input from now on, so that a later run asking the same
    /// inputs reads them instead of calling the models (`crate::models::memo`): for a caller
    /// that flies several variants of the same episodes. The runs are the same bytes (for
    /// models whose output depends on their input alone: the module docs there).
    pub fn keep_model_outputs(&mut self) {
        self.output_memo.get_or_insert_with(OutputMemo::default);
    }

    /// What the output memo did so far; `None` when outputs are not kept.
    pub fn output_memo_stats(&self) -> Option<OutputMemoStats> {
        self.output_memo.as_ref().map(OutputMemo::stats)
    }

    /// The names of the models present.
    pub fn present(&self) -> Vec<String> {
        MODEL_NAMES
            .iter()
            .filter(|n| self.bundle.model(n).is_some())
            .map(|s| s.to_string())
            .collect()
    }

    pub fn models(&self) -> Models<'_> {
        Models {
            pool: &self.pool,
            thresholds: self.thresholds,
            names: self.present(),
            memo: self.output_memo.as_ref(),
        }
    }
}

/// Which of RACO's anchors is the object it claims to inspect (the last one a correction acted
/// on): the terminal anchor a_T when the terminal refinement moved, else the boundary anchor
/// a_B* when the boundary replan flew, else the accepted pre-stage anchor a* when Stage 1 flew
/// to it; none when no correction acted (the flight is then the backbone's own, and ô follows
/// the association rule as for the base).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ClaimSource {
    Terminal,
    Boundary,
    Pre,
    /// Confirmed by the confirmation stage (`full+confirm`, [`crate::stages::confirm`]).
    Confirm,
    #[default]
    None,
}

impl ClaimSource {
    /// The claim and its anchor (an index into the anchors) from the three decisions.
    pub fn of(
        pre: &PreDecision,
        boundary: &BoundaryDecision,
        terminal: &TerminalDecision,
    ) -> (ClaimSource, Option<usize>) {
        match (pre.anchor, boundary.anchor) {
            (Some(k), _) if terminal.applied => (ClaimSource::Terminal, Some(k)),
            (_, Some(k)) if boundary.triggered => (ClaimSource::Boundary, Some(k)),
            (Some(k), _) if pre.triggered => (ClaimSource::Pre, Some(k)),
            _ => (ClaimSource::None, None),
        }
    }
}

/// What happened in one episode: the trajectory and every decision, all runtime-observable.
/// Deserialize reads back what Serialize wrote (the eval checkpoint journal), without `features`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRun {
    pub key: String,
    pub cue: Option<ObjectType>,
    pub g0: [f64; 3],
    pub stage1_goal: [f64; 2],
    pub pre_anchor_id: Option<i64>,
    pub boundary_anchor_id: Option<i64>,
    pub pre: PreDecision,
    pub boundary: BoundaryDecision,
    pub terminal: TerminalDecision,
    pub handoff: [f64; 2],
    pub trajectory: Vec<[f64; 3]>,
    pub stage_boundaries: Vec<usize>,
    /// Index of the pose ending each action step (see [`crate::executor::Flight`]).
    #[serde(default)]
    pub action_ends: Vec<usize>,
    /// The object RACO claims to inspect ([`ClaimSource`] says which anchor it is).
    #[serde(default)]
    pub predicted_object_id: Option<i64>,
    #[serde(default)]
    pub claim: ClaimSource,
    /// The confirmation stage's decision (`full+confirm` only; absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirm: Option<ConfirmDecision>,
    pub actions_used: usize,
    pub path_length_m: f64,
    #[serde(skip)]
    pub features: Option<FeatureLog>,
}

/// The feature rows an episode produced (for training exports).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeatureLog {
    pub anchor_ids: Vec<i64>,
    pub anchor_refs: Vec<[f64; 2]>,
    pub pre_gate: Vec<f32>,
    pub pre_ranker: Vec<f32>,
    pub selector_tokens: Vec<f32>,
    pub boundary_gate: Vec<f32>,
    /// Empty unless the terminal state was in the band.
    pub terminal: Vec<f32>,
    /// The counterfactual endpoint of each α row.
    pub terminal_endpoints: Vec<[f64; 2]>,
    /// x_T before refinement.
    pub x_t: [f64; 2],
    /// The confirmation stage's candidates at x_T (after the terminal step) and their rows.
    pub confirm: ConfirmRows,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Backbone(#[from] BackboneError),
    #[error(transparent)]
    Model(#[from] OrtError),
    #[error("map `{0}` is not in the scene map")]
    UnknownMap(String),
}

/// How many episodes run in lock step by default ([`run_chunk`]): each model is then called
/// once per phase for that many episodes. The runs do not depend on it. 64 is the batching
/// work's choice (issue 18): a chunk's selector tokens stay about 1 MB and there are enough
/// chunks to share among the workers. Timed against 32, 128, 256 and 512 on a full eval of
/// test_unseen at scale 1 (docs/performance.md, "The chunk size"): none was faster, 256 was
/// slower, and the peak RSS grows with it.
pub const DEFAULT_CHUNK: usize = 64;

/// Per-run options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    pub variant: Variant,
    pub log_features: bool,
    /// How many episodes [`crate::eval::run_episodes`] runs in lock step ([`run_chunk`]); the
    /// runs do not depend on it.
    pub chunk: usize,
}

impl RunOptions {
    /// `variant`, with feature rows kept when `log_features`, in chunks of
    /// [`DEFAULT_CHUNK`].
    pub fn new(variant: Variant, log_features: bool) -> RunOptions {
        RunOptions {
            variant,
            log_features,
            chunk: DEFAULT_CHUNK,
        }
    }
}

/// Everything about a scene the runtime prepares once.
pub struct RuntimeScene {
    pub view: SceneView,
    pub index: AnchorIndex,
    pub image_dim: usize,
    /// The runtime map's perception scene (footprints extruded from the ground), built on
    /// first use by the confirmation stage.
    percept: OnceLock<PerceptionScene>,
}

impl RuntimeScene {
    pub fn new(view: SceneView) -> RuntimeScene {
        let index = AnchorIndex::new(&view);
        let image_dim = appearance_dim(&view);
        RuntimeScene {
            view,
            index,
            image_dim,
            percept: OnceLock::new(),
        }
    }

    /// What a camera sees of this map ([`crate::view::perception_scene`]; built once).
    pub fn percept(&self) -> &PerceptionScene {
        self.percept
            .get_or_init(|| crate::view::perception_scene(&self.view))
    }
}

/// The length of the scene's image features (0 when no object has an appearance vector).
pub fn appearance_dim(view: &SceneView) -> usize {
    view.objects
        .iter()
        .find_map(|o| o.appearance.as_ref().map(Vec::len))
        .unwrap_or(0)
}

/// One episode to run: what the agent is told, the map the backbone sees (the clean one) and
/// RACO's (possibly perturbed) runtime map.
#[derive(Clone, Copy)]
pub struct Job<'a> {
    pub ep: &'a RuntimeEpisode,
    pub world: &'a SceneView,
    pub map: &'a RuntimeScene,
}

/// Runs one episode: [`run_chunk`] with a chunk of one. `world` is the map the backbone sees
/// (the clean one); `map` is RACO's (possibly perturbed) runtime map.
pub fn run_episode(
    ep: &RuntimeEpisode,
    world: &SceneView,
    map: &RuntimeScene,
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    opts: &RunOptions,
) -> Result<EpisodeRun, RunError> {
    let mut runs = run_chunk(&[Job { ep, world, map }], backbone, models, opts)?;
    Ok(runs.remove(0))
}

/// Runs the episodes of a chunk through the paper's algorithm in lock step, phase by phase, so
/// that each model runs once per phase over the rows of every episode of the chunk (the
/// selector once per group of equally many anchors, [`Models::score_chunk`]). An episode's run
/// depends only on that episode: any chunk gives the runs of one episode at a time, byte for
/// byte, in the order of `jobs`.
pub fn run_chunk(
    jobs: &[Job<'_>],
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    opts: &RunOptions,
) -> Result<Vec<EpisodeRun>, RunError> {
    let plan = opts.variant.plan();
    // 1. The type cue, the backbone's coarse goal g0 and the runtime anchors A_run(g0, ĉ).
    let parsed = parse_chunk(jobs);
    let coarse = coarse_chunk(jobs, backbone)?;
    let eps = (jobs.iter().zip(&parsed).zip(coarse))
        .map(|((job, parsed), coarse)| InFlight::open(*job, parsed, backbone, plan, coarse))
        .collect::<Result<Vec<_>, _>>()?;
    fly_chunk(eps, backbone, models, plan, opts.log_features)
}

/// What [`run_chunk_with_base`] flies: RACO-Base's runs, and the variant's or its error (`None`:
/// not flown, as its caller asked).
pub type WithBase = (Vec<EpisodeRun>, Option<Result<Vec<EpisodeRun>, RunError>>);

/// [`run_chunk`] of RACO-Base and of `opts.variant` from one opening: each instruction is
/// parsed, each coarse goal asked of `backbone` and each anchor set drawn once, and both
/// flights start from them. The runs are those of `run_chunk` under base with `base` and no
/// models, and of `run_chunk` under `opts` with `backbone`, byte for byte (an episode's
/// opening does not depend on the variant; the anchors are drawn again only for a variant
/// without the type filter). `base` and `backbone` must fly the same backbone, or one a
/// wrapper of the other (a [`crate::backbone::Recorder`]); the coarse goals are asked of
/// `backbone` alone. The outer error is the base's (an opening error included), the inner one
/// the variant's; the variant is flown only when `fly_variant()`, asked once the base flights
/// are done, says so (a caller that already holds an error that decides its outcome).
pub fn run_chunk_with_base(
    jobs: &[Job<'_>],
    base: &dyn Backbone,
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    opts: &RunOptions,
    fly_variant: &dyn Fn() -> bool,
) -> Result<WithBase, RunError> {
    let (base_plan, plan) = (Variant::Base.plan(), opts.variant.plan());
    let parsed = parse_chunk(jobs);
    let coarse = coarse_chunk(jobs, backbone)?;
    let mut base_eps = Vec::with_capacity(jobs.len());
    let mut eps = Vec::with_capacity(jobs.len());
    for ((job, parsed), coarse) in jobs.iter().zip(&parsed).zip(coarse) {
        let (ctx, g0) = episode_context(*job, backbone, parsed, coarse)?;
        let (base_set, set) = if base_plan.type_filter == plan.type_filter {
            let set = AnchorSet::new(ctx, plan.type_filter);
            (set.clone(), set)
        } else {
            (
                AnchorSet::new(ctx.clone(), base_plan.type_filter),
                AnchorSet::new(ctx, plan.type_filter),
            )
        };
        base_eps.push(InFlight::start(*job, base_set, g0, base_plan));
        eps.push(InFlight::start(*job, set, g0, plan));
    }
    let base_runs = fly_chunk(base_eps, base, None, base_plan, false)?;
    let runs = fly_variant().then(|| fly_chunk(eps, backbone, models, plan, opts.log_features));
    Ok((base_runs, runs))
}

/// Each job's instruction, parsed.
fn parse_chunk(jobs: &[Job<'_>]) -> Vec<ParsedInstruction> {
    jobs.iter()
        .map(|j| parser::parse(&j.ep.instruction))
        .collect()
}

/// A batching backbone is asked for every coarse goal of the chunk at once; any other one
/// episode by episode, in order, as it always was (`None` here: [`episode_context`] asks).
fn coarse_chunk(
    jobs: &[Job<'_>],
    backbone: &dyn Backbone,
) -> Result<Vec<Option<CoarseOutput>>, RunError> {
    if backbone.batches() {
        let items: Vec<_> = jobs.iter().map(|j| (j.ep, j.world)).collect();
        Ok(backbone
            .coarse_goal_batch(&items)
            .into_iter()
            .map(|r| r.map(Some))
            .collect::<Result<_, _>>()?)
    } else {
        Ok(vec![None; jobs.len()])
    }
}

/// Phases 2 to 7 of [`run_chunk`] for episodes opened under `plan`.
fn fly_chunk(
    mut eps: Vec<InFlight<'_>>,
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    plan: Plan,
    log: bool,
) -> Result<Vec<EpisodeRun>, RunError> {
    // 2. Pre-stage: Stage 1 flies to p(a*) instead of g0 when Γ_pre accepts a*.
    let sets: Vec<_> = eps.iter().map(|e| &e.set).collect();
    let pre = pre::decide_chunk(&sets, models, plan.nearest_type, plan.pre_acts(), log)?;

    // 3. Stage 1: coarse steps toward the (corrected) goal until within 5 m.
    for (e, pre) in eps.iter_mut().zip(pre) {
        e.fly_stage1(pre);
    }

    // 4. Boundary: selector scores and the gate p_B at x1; the bounded replan toward a_B*.
    let queries: Vec<_> = eps.iter().map(|e| (&e.set, e.s1.x1)).collect();
    let sel = selector::score_chunk(&queries, models, log)?;
    for (e, sel) in eps.iter_mut().zip(sel) {
        e.stages.sel = sel;
    }
    let states: Vec<_> = eps.iter().map(|e| (&e.set, e.boundary_state())).collect();
    let boundary = boundary::decide_chunk(&states, models)?;
    for (e, boundary) in eps.iter_mut().zip(boundary) {
        e.replan(boundary, plan.boundary);
    }

    // 5. Stage 2: the backbone's actions from the handoff, toward p(a_B*) after a replan.
    if backbone.batches() {
        fly_stage2_lockstep(&mut eps, backbone, plan.max_actions())?;
    } else {
        for e in &mut eps {
            e.fly_stage2(backbone, plan.max_actions())?;
        }
    }

    // 6. Terminal: the move toward p(a_T) when d_T is in the band, a_T the pre-stage anchor.
    let states: Vec<_> = eps.iter().map(|e| e.terminal_state()).collect();
    let terminal = terminal::decide_chunk(&states, plan.terminal, models, log)?;
    for (e, t) in eps.iter_mut().zip(terminal) {
        e.apply_terminal(t);
    }

    // 7. Confirmation (`full+confirm`): the verifier over the objects seen from x_T; its rows
    // are also kept for training in any run that logs features.
    if plan.confirm || log {
        for e in &mut eps {
            e.stages.confirm_rows = confirm::rows(&e.set, &e.confirm_state());
        }
    }
    if plan.confirm
        && let Some(m) = models.filter(|m| m.has(ModelName::Confirm))
    {
        let rows: Vec<&ConfirmRows> = eps.iter().map(|e| &e.stages.confirm_rows).collect();
        let p = confirm::score_chunk(&rows, m)?;
        let tau = (
            m.thresholds.confirm.unwrap_or(CONFIRM_DEFAULT),
            m.thresholds.confirm_reapproach.unwrap_or(1.0),
        );
        for (e, p) in eps.iter_mut().zip(&p) {
            e.confirm(p, tau);
        }
    }
    Ok(eps.into_iter().map(|e| e.finish(log)).collect())
}

/// τ_confirm of a bundle that has `confirm.onnx` but sets no `confirm` threshold.
pub const CONFIRM_DEFAULT: f64 = 0.5;

/// One episode of a chunk between the phases of [`run_chunk`]: its anchors, its flight and
/// what the stages decided so far (default until they have).
struct InFlight<'a> {
    job: Job<'a>,
    set: AnchorSet<'a>,
    g0: [f64; 3],
    flight: Flight,
    s1: Stage1Run,
    s2: Stage2Run,
    stages: Stages,
}

impl<'a> InFlight<'a> {
    fn open(
        job: Job<'a>,
        parsed: &'a ParsedInstruction,
        backbone: &dyn Backbone,
        plan: Plan,
        coarse: Option<CoarseOutput>,
    ) -> Result<Self, RunError> {
        let (ctx, g0) = episode_context(job, backbone, parsed, coarse)?;
        Ok(InFlight::start(
            job,
            AnchorSet::new(ctx, plan.type_filter),
            g0,
            plan,
        ))
    }

    /// An episode opened with its anchors `set` (drawn under `plan`'s type filter), before
    /// any phase.
    fn start(job: Job<'a>, set: AnchorSet<'a>, g0: [f64; 3], plan: Plan) -> Self {
        InFlight {
            job,
            set,
            g0,
            flight: Flight::new(job.ep.start_pose, job.map.view.flight_z, plan.max_actions()),
            s1: Stage1Run::default(),
            s2: Stage2Run::default(),
            stages: Stages::default(),
        }
    }

    /// Stage 1 toward p(a*) when the pre-stage acted, else toward g0.
    fn fly_stage1(&mut self, pre: PreStage) {
        let goal = pre
            .decision
            .acted()
            .map_or(self.set.ctx.g0, |k| self.set.reference(k));
        self.stages.pre = pre;
        self.s1 = fly_stage1(&mut self.flight, goal);
    }

    /// What the boundary gate reads at x1.
    fn boundary_state(&self) -> BoundaryState<'_> {
        BoundaryState {
            flight: &self.flight,
            stage1_from: self.s1.from,
            stage1_goal: self.s1.goal,
            stage1_steps: self.s1.steps,
            stage1_reached: self.s1.reached,
            pre: &self.stages.pre.decision,
            sel: &self.stages.sel.scores,
        }
    }

    /// The bounded replan toward a_B*, when the variant acts on the boundary.
    fn replan(&mut self, mut boundary: BoundaryStage, acts: bool) {
        if acts {
            let set = &self.set;
            boundary
                .decision
                .replan(&mut self.flight, |k| set.reference(k));
        }
        self.stages.boundary = boundary;
    }

    /// Stage 2's coarse goal: Stage 1's, or p(a_B*) after a replan.
    fn stage2_goal(&self) -> [f64; 3] {
        let at = |k: usize| self.set.reference(k);
        let g = self
            .stages
            .boundary
            .decision
            .acted()
            .map_or(self.s1.goal, at);
        [g[0], g[1], self.job.map.view.flight_z]
    }

    /// Stage 2 toward Stage 1's goal, or p(a_B*) after a replan.
    fn fly_stage2(&mut self, backbone: &dyn Backbone, max_actions: usize) -> Result<(), RunError> {
        let goal = self.stage2_goal();
        let (ep, world) = (self.job.ep, self.job.world);
        self.s2 = fly_stage2(ep, world, backbone, &mut self.flight, goal, max_actions)?;
        Ok(())
    }

    /// What the terminal scorer reads at x_T, a_T the pre-stage anchor (none without one).
    fn terminal_state(&self) -> Option<(&AnchorSet<'a>, TerminalState<'_>)> {
        let a_t = self.stages.pre.decision.anchor?;
        let state = TerminalState {
            flight: &self.flight,
            stage2_from: self.s2.from,
            stage2_steps: self.s2.steps,
            x1: self.s1.x1,
            stage1_goal: self.s1.goal,
            pre: &self.stages.pre.decision,
            boundary: &self.stages.boundary.decision,
            sel: &self.stages.sel.scores,
            anchor: a_t,
        };
        Some((&self.set, state))
    }

    /// Flies the terminal move, if any.
    fn apply_terminal(&mut self, terminal: TerminalStage) {
        terminal.apply(&mut self.flight);
        self.stages.terminal = terminal;
    }

    /// What the confirmation stage reads at x_T (after the terminal step).
    fn confirm_state(&self) -> ConfirmState<'_> {
        let st = &self.stages;
        let (_, claim) = ClaimSource::of(
            &st.pre.decision,
            &st.boundary.decision,
            &st.terminal.decision,
        );
        ConfirmState {
            flight: &self.flight,
            percept: self.job.map.percept(),
            pre: &st.pre.decision,
            boundary: &st.boundary.decision,
            terminal: &st.terminal.decision,
            sel: &st.sel.scores,
            claim,
        }
    }

    /// The confirmation decision from the verifier's scores `p`, and the re-approach.
    fn confirm(&mut self, p: &[f32], (tau_c, tau_r): (f64, f64)) {
        let xt = self.flight.xy();
        let (mut d, fly) =
            confirm::decide(&self.set, &self.stages.confirm_rows, p, xt, tau_c, tau_r);
        if let Some(obj) = fly {
            let steps = confirm::reapproach(&mut self.flight, &self.set.ctx.scene.objects[obj]);
            if steps > 0 {
                d.outcome = ConfirmOutcome::Reapproached;
                d.reapproach_steps = steps;
            }
        }
        self.stages.confirm = Some(d);
    }

    /// The run's record.
    fn finish(self, log_features: bool) -> EpisodeRun {
        let route = Route::new(self.g0, &self.s1, &self.s2);
        record(
            self.job.ep,
            &self.set,
            route,
            self.flight,
            self.stages,
            log_features,
        )
    }
}

/// The episode's fixed context on RACO's runtime map: the backbone's coarse goal g0 (returned
/// too, with its height), object scores and text feature, and the landmarks the instruction
/// names.
fn episode_context<'a>(
    job: Job<'a>,
    backbone: &dyn Backbone,
    parsed: &'a ParsedInstruction,
    coarse: Option<CoarseOutput>,
) -> Result<(EpisodeContext<'a>, [f64; 3]), RunError> {
    let (ep, map) = (job.ep, job.map);
    let scene = &map.view;
    let coarse = match coarse {
        Some(c) => c,
        None => backbone.coarse_goal(ep, job.world)?,
    };
    let g0 = coarse.coarse_goal;
    let object_scores: HashMap<usize, f32> = coarse
        .object_scores
        .iter()
        .filter_map(|(id, s)| scene.index_of(*id).map(|i| (i, *s)))
        .collect();
    let text = backbone.text_feature(ep);
    if let Some(t) = &text
        && map.image_dim > 0
        && t.len() != map.image_dim
    {
        return Err(RunError::Backbone(BackboneError {
            backbone: backbone.name().to_string(),
            message: format!(
                "episode {}: text feature has {} values, the map's image features {}",
                ep.key(),
                t.len(),
                map.image_dim
            ),
        }));
    }
    let ctx = EpisodeContext {
        scene,
        index: &map.index,
        parsed,
        start: ep.start_pose.xy(),
        g0: [g0[0], g0[1]],
        object_scores,
        text,
        landmarks: landmarks(scene, parsed),
        image_dim: map.image_dim,
    };
    Ok((ctx, g0))
}

/// How Stage 1 went: where it began (pose index), its goal, its coarse steps, whether it got
/// within 5 m, and its endpoint x1.
#[derive(Default)]
struct Stage1Run {
    from: usize,
    goal: [f64; 2],
    steps: usize,
    reached: bool,
    x1: [f64; 2],
}

/// Stage 1: coarse steps toward `goal` until within 5 m.
fn fly_stage1(flight: &mut Flight, goal: [f64; 2]) -> Stage1Run {
    flight.begin(Stage::Stage1);
    let from = flight.poses.len();
    let r = flight.fly_to(goal, GOAL_TOLERANCE_M, usize::MAX);
    Stage1Run {
        from,
        goal,
        steps: r.steps,
        reached: r.reached,
        x1: flight.xy(),
    }
}

/// How Stage 2 went: where it began (pose index and handoff point), how many actions the
/// backbone took, and where it ended (x_T before any terminal move).
#[derive(Default)]
struct Stage2Run {
    from: usize,
    handoff: [f64; 2],
    handoff_yaw: f64,
    steps: usize,
    x_t: [f64; 2],
}

/// Stage 2: the backbone's actions from the handoff toward `goal`, one coarse step each, until
/// it stops or the budget is spent.
fn fly_stage2(
    ep: &RuntimeEpisode,
    world: &SceneView,
    backbone: &dyn Backbone,
    flight: &mut Flight,
    goal: [f64; 3],
    max_actions: usize,
) -> Result<Stage2Run, RunError> {
    flight.begin(Stage::Stage2);
    let from = flight.poses.len();
    let handoff = flight.xy();
    let handoff_yaw = flight.yaw_rad;
    let mut step = 0;
    while flight.actions_left() > 0 && step < max_actions {
        let a = backbone.stage2_action(
            ep,
            world,
            &Stage2Context {
                flight,
                handoff,
                handoff_yaw,
                coarse_goal: goal,
                step,
            },
        )?;
        step += 1;
        match a {
            Stage2Action::MoveTo(p) => {
                if !flight.coarse_step(p) {
                    // Already there: the backbone asked for nothing; count it as a stop.
                    break;
                }
            }
            Stage2Action::Stop => break,
        }
    }
    Ok(Stage2Run {
        from,
        handoff,
        handoff_yaw,
        steps: step,
        x_t: flight.xy(),
    })
}

/// Stage 2 of a chunk's episodes in lock step for a batching backbone: at each step one
/// [`Backbone::stage2_action_batch`] call for every episode still flying, each episode's loop
/// and stopping rule exactly as in [`fly_stage2`].
fn fly_stage2_lockstep(
    eps: &mut [InFlight<'_>],
    backbone: &dyn Backbone,
    max_actions: usize,
) -> Result<(), RunError> {
    let goals: Vec<[f64; 3]> = eps.iter().map(InFlight::stage2_goal).collect();
    let mut active = Vec::with_capacity(eps.len());
    for (i, e) in eps.iter_mut().enumerate() {
        e.flight.begin(Stage::Stage2);
        e.s2 = Stage2Run {
            from: e.flight.poses.len(),
            handoff: e.flight.xy(),
            handoff_yaw: e.flight.yaw_rad,
            steps: 0,
            x_t: e.flight.xy(),
        };
        active.push(i);
    }
    loop {
        active.retain(|&i| eps[i].flight.actions_left() > 0 && eps[i].s2.steps < max_actions);
        if active.is_empty() {
            break;
        }
        let actions = {
            let items: Vec<_> = active
                .iter()
                .map(|&i| {
                    let e = &eps[i];
                    (
                        e.job.ep,
                        e.job.world,
                        Stage2Context {
                            flight: &e.flight,
                            handoff: e.s2.handoff,
                            handoff_yaw: e.s2.handoff_yaw,
                            coarse_goal: goals[i],
                            step: e.s2.steps,
                        },
                    )
                })
                .collect();
            backbone.stage2_action_batch(&items)
        };
        let mut still = Vec::with_capacity(active.len());
        for (&i, a) in active.iter().zip(actions) {
            let e = &mut eps[i];
            e.s2.steps += 1;
            let go_on = match a? {
                Stage2Action::MoveTo(p) => e.flight.coarse_step(p),
                Stage2Action::Stop => false,
            };
            if go_on {
                still.push(i);
            }
        }
        active = still;
    }
    for e in eps.iter_mut() {
        e.s2.x_t = e.flight.xy();
    }
    Ok(())
}

/// What the stages decided, with the rows they read.
#[derive(Default)]
struct Stages {
    pre: PreStage,
    sel: SelectorScores,
    boundary: BoundaryStage,
    terminal: TerminalStage,
    /// The confirmation stage's candidates and rows (empty unless it ran or features are kept).
    confirm_rows: ConfirmRows,
    /// Its decision (`full+confirm` only).
    confirm: Option<ConfirmDecision>,
}

/// The points of the route the run reports.
struct Route {
    g0: [f64; 3],
    stage1_goal: [f64; 2],
    handoff: [f64; 2],
    /// x_T before any terminal move.
    x_t: [f64; 2],
}

impl Route {
    fn new(g0: [f64; 3], s1: &Stage1Run, s2: &Stage2Run) -> Route {
        Route {
            g0,
            stage1_goal: s1.goal,
            handoff: s2.handoff,
            x_t: s2.x_t,
        }
    }
}

/// The run's record: the flight, the decisions, the claimed object and (with `log_features`)
/// the feature rows.
fn record(
    ep: &RuntimeEpisode,
    set: &AnchorSet<'_>,
    route: Route,
    flight: Flight,
    stages: Stages,
    log_features: bool,
) -> EpisodeRun {
    let ctx = &set.ctx;
    let ids: Vec<i64> = set
        .anchors
        .iter()
        .map(|a| ctx.scene.objects[a.index].id)
        .collect();
    let (pre, boundary, terminal) = (
        stages.pre.decision,
        stages.boundary.decision,
        stages.terminal.decision,
    );
    let (mut claim, claimed) = ClaimSource::of(&pre, &boundary, &terminal);
    let mut predicted = claimed.map(|k| ids[k]);
    // The confirmation stage replaces full's claim: its confirmed object, or none.
    if let Some(c) = &stages.confirm {
        predicted = c.object_id;
        claim = if predicted.is_some() {
            ClaimSource::Confirm
        } else {
            ClaimSource::None
        };
    }
    let features = log_features.then(|| FeatureLog {
        anchor_ids: ids.clone(),
        anchor_refs: (0..set.anchors.len()).map(|k| set.reference(k)).collect(),
        pre_gate: stages.pre.gate_row,
        pre_ranker: stages.pre.ranker_rows,
        selector_tokens: stages.sel.tokens,
        boundary_gate: stages.boundary.row,
        terminal: stages.terminal.rows,
        terminal_endpoints: stages.terminal.endpoints,
        x_t: route.x_t,
        confirm: stages.confirm_rows,
    });
    EpisodeRun {
        key: ep.key().to_string(),
        cue: ctx.parsed.cue,
        g0: route.g0,
        stage1_goal: route.stage1_goal,
        pre_anchor_id: pre.anchor.map(|k| ids[k]),
        boundary_anchor_id: boundary.anchor.map(|k| ids[k]),
        pre,
        boundary,
        terminal,
        handoff: route.handoff,
        path_length_m: flight.path_length_from(0),
        trajectory: flight.poses.iter().map(|p| p.xyz).collect(),
        stage_boundaries: flight.stages.iter().map(|s| s.1).collect(),
        action_ends: flight.action_ends,
        predicted_object_id: predicted,
        claim,
        confirm: stages.confirm,
        actions_used: flight.actions_used,
        features,
    }
}

/// The Random row: every action a coarse step of 10 random primitives (seeded per episode).
/// Returns the poses and the index of the pose ending each action step.
pub fn random_flight(
    ep: &RuntimeEpisode,
    scene: &SceneView,
    seed: u64,
) -> (Vec<[f64; 3]>, Vec<usize>) {
    let mut rng = Rng::derive(seed, &format!("random/{}", ep.key()));
    let mut pos = [ep.start_pose.xyz[0], ep.start_pose.xyz[1], scene.flight_z];
    let mut yaw = ep.start_pose.yaw_rad;
    let mut out = vec![ep.start_pose.xyz];
    let mut ends = Vec::with_capacity(MAX_ACTIONS);
    for _ in 0..MAX_ACTIONS {
        for _ in 0..crate::executor::MOVE_ITERATION {
            match rng.below(3) {
                0 => {
                    pos[0] += crate::executor::FORWARD_M * yaw.cos();
                    pos[1] += crate::executor::FORWARD_M * yaw.sin();
                    out.push(pos);
                }
                1 => yaw += crate::executor::TURN_DEG.to_radians(),
                _ => yaw -= crate::executor::TURN_DEG.to_radians(),
            }
        }
        ends.push(out.len() - 1);
    }
    (out, ends)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decisions(
        pre: (Option<usize>, bool),
        boundary: (Option<usize>, bool),
        applied: bool,
    ) -> (PreDecision, BoundaryDecision, TerminalDecision) {
        (
            PreDecision {
                anchor: pre.0,
                triggered: pre.1,
                ..PreDecision::default()
            },
            BoundaryDecision {
                anchor: boundary.0,
                triggered: boundary.1,
                ..BoundaryDecision::default()
            },
            TerminalDecision {
                applied,
                ..TerminalDecision::default()
            },
        )
    }

    #[test]
    fn the_claim_is_the_last_anchor_a_correction_acted_on() {
        let claim = |(p, b, t): (PreDecision, BoundaryDecision, TerminalDecision)| {
            ClaimSource::of(&p, &b, &t)
        };
        let both = ((Some(1), true), (Some(2), true));
        assert_eq!(
            claim(decisions(both.0, both.1, true)),
            (ClaimSource::Terminal, Some(1))
        );
        assert_eq!(
            claim(decisions(both.0, both.1, false)),
            (ClaimSource::Boundary, Some(2))
        );
        assert_eq!(
            claim(decisions((Some(1), true), (Some(2), false), false)),
            (ClaimSource::Pre, Some(1))
        );
        assert_eq!(
            claim(decisions((Some(1), false), (Some(2), false), false)),
            (ClaimSource::None, None)
        );
    }

    #[test]
    fn expected_models_follow_the_model_names() {
        let sel = ["s"];
        let e = expected_models(&sel, true);
        let names: Vec<&str> = e.iter().map(|m| m.name).collect();
        assert_eq!(names, MODEL_NAMES);
        assert_eq!(e[0].features, PRE_GATE);
        assert_eq!(e[4].features, ["s"]);
        assert_eq!(e[4].kind, ModelKind::TokenScorer);
    }
}
