//! One RACO episode, end to end, and a whole split in parallel.
//!
//! The flow (paper §3, S1.2–S1.4), for any [`Backbone`]:
//! 1. parse the type cue; ask the backbone for g0; build A_run(g0, ĉ) (K = 32);
//! 2. **pre-stage**: gate ρ_pre and ranker u_j; accept a* = argmax u when ρ_pre ≥ 0.55,
//!    u(a*) ≥ 0.05, Δu ≥ 0 and ‖p(a*) − g0‖ ≤ 80 m; Stage 1 then flies to p(a*);
//! 3. **Stage 1**: coarse steps toward the (corrected) goal until within 5 m;
//! 4. **boundary**: selector scores over A_run (`lg_uvi_choice_scores`), gate p_B; when
//!    p_B > τ_B, the `top_score` picker takes the best anchor within 80 m of the UAV and RACO
//!    replans toward it until within 8 m or 8 extra coarse steps; otherwise Stage 2 starts from
//!    the original handoff;
//! 5. **Stage 2**: the backbone's actions from the handoff, within the action budget (20);
//! 6. **terminal**: with a_T the pre-stage anchor and d_T = ‖x_T − p(a_T)‖, for 20 ≤ d_T ≤ 35
//!    the scorer rates each α ∈ {0, 0.5, 0.75, 1, 1.25}; the argmax is applied when its score
//!    is > 0 and α > 0, moving x_T toward p(a_T) by min(α m_geo(d_T), d_T).
//!
//! The terminal score is the scorer's log-odds against the bundle's probability threshold
//! `terminal_prob` (default 0.5): score = logit(p) − logit(τ_T), so "score > 0" is "p > τ_T".
//!
//! Models run whenever the bundle has them ("shadow" mode in variants that do not act on
//! them), so the decisions a variant would take are always reported, and training can read
//! the features a full run would compute.

use std::collections::HashMap;

use lguvi_core::model::ObjectType;
use lguvi_core::rng::Rng;
use serde::{Deserialize, Serialize};

use crate::anchors::{Anchor, AnchorIndex};
use crate::backbone::{Backbone, BackboneError, Stage2Action, Stage2Context};
use crate::bundle::Bundle;
use crate::executor::{Flight, GOAL_TOLERANCE_M, MAX_ACTIONS, Stage, xy_dist};
use crate::features::{
    self, ALPHAS, AnchorStats, BoundaryState, EpisodeContext, TerminalState, m_geo,
};
use crate::onnx::{ModelPool, OrtError};
use crate::parser::{self, ParsedInstruction};
use crate::view::{RuntimeEpisode, SceneView};

pub const PRE_MAX_SHIFT_M: f64 = 80.0;
pub const BOUNDARY_ADMISSIBLE_M: f64 = 80.0;
pub const REPLAN_TOLERANCE_M: f64 = 8.0;
pub const REPLAN_MAX_STEPS: usize = 8;
pub const TERMINAL_BAND_M: [f64; 2] = [20.0, 35.0];

/// The threshold names a bundle may set (a misspelt one would silently keep the default).
pub const THRESHOLD_NAMES: [&str; 6] = [
    "pre_gate",
    "pre_rank",
    "pre_margin",
    "boundary_gate",
    "terminal_prob",
    "terminal_score",
];

/// Decision thresholds; defaults are the paper's, a bundle overrides them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Thresholds {
    pub pre_gate: f64,
    pub pre_rank: f64,
    pub pre_margin: f64,
    pub boundary_gate: f64,
    pub terminal_prob: f64,
    pub terminal_score: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            pre_gate: 0.55,
            pre_rank: 0.05,
            pre_margin: 0.0,
            boundary_gate: 0.7934106296,
            terminal_prob: 0.5,
            terminal_score: 0.0,
        }
    }
}

impl Thresholds {
    pub fn from_bundle(b: &Bundle) -> Thresholds {
        let d = Thresholds::default();
        let g = |k: &str, v: f64| b.threshold(k).unwrap_or(v);
        Thresholds {
            pre_gate: g("pre_gate", d.pre_gate),
            pre_rank: g("pre_rank", d.pre_rank),
            pre_margin: g("pre_margin", d.pre_margin),
            boundary_gate: g("boundary_gate", d.boundary_gate),
            terminal_prob: g("terminal_prob", d.terminal_prob),
            terminal_score: g("terminal_score", d.terminal_score),
        }
    }
}

/// How the terminal state is treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TerminalMode {
    None,
    /// No refinement, one more action in the budget (21).
    ActionLen21,
    /// A constant 5 m move toward p(a_T) in the band.
    Fixed5m,
    /// The learned scorer over α (full RACO).
    ScaleAdaptive,
    /// α = 1 always in the band (the geometry-terminal heuristic).
    Geometry,
}

/// Every variant of SPEC §5 behind one flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Base,
    PreOnly,
    BoundaryOnly,
    PreBoundary,
    Full,
    FullNoTypeFilter,
    TerminalNone,
    ActionLen21,
    Fixed5m,
    ScaleAdaptive,
    NearestType,
    NearestTypeGeometryTerminal,
}

impl Variant {
    pub const ALL: [Variant; 12] = [
        Variant::Base,
        Variant::PreOnly,
        Variant::BoundaryOnly,
        Variant::PreBoundary,
        Variant::Full,
        Variant::FullNoTypeFilter,
        Variant::TerminalNone,
        Variant::ActionLen21,
        Variant::Fixed5m,
        Variant::ScaleAdaptive,
        Variant::NearestType,
        Variant::NearestTypeGeometryTerminal,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Variant::Base => "base",
            Variant::PreOnly => "pre-only",
            Variant::BoundaryOnly => "boundary-only",
            Variant::PreBoundary => "pre+boundary",
            Variant::Full => "full",
            Variant::FullNoTypeFilter => "full-no-type-filter",
            Variant::TerminalNone => "terminal-none",
            Variant::ActionLen21 => "action-len-21",
            Variant::Fixed5m => "fixed-5m",
            Variant::ScaleAdaptive => "scale-adaptive",
            Variant::NearestType => "nearest-type",
            Variant::NearestTypeGeometryTerminal => "nearest-type+geometry-terminal",
        }
    }

    pub fn parse(s: &str) -> Option<Variant> {
        Variant::ALL.into_iter().find(|v| v.as_str() == s)
    }

    /// (pre, boundary, terminal, type filter, nearest-type heuristic)
    pub fn plan(self) -> (bool, bool, TerminalMode, bool, bool) {
        use TerminalMode as T;
        match self {
            Variant::Base => (false, false, T::None, true, false),
            Variant::PreOnly => (true, false, T::None, true, false),
            Variant::BoundaryOnly => (false, true, T::None, true, false),
            Variant::PreBoundary | Variant::TerminalNone => (true, true, T::None, true, false),
            Variant::Full | Variant::ScaleAdaptive => (true, true, T::ScaleAdaptive, true, false),
            Variant::FullNoTypeFilter => (true, true, T::ScaleAdaptive, false, false),
            Variant::ActionLen21 => (true, true, T::ActionLen21, true, false),
            Variant::Fixed5m => (true, true, T::Fixed5m, true, false),
            Variant::NearestType => (false, false, T::None, true, true),
            Variant::NearestTypeGeometryTerminal => (false, false, T::Geometry, true, true),
        }
    }

    /// The bundle models the variant acts on: the pre-stage gate and ranker when the pre-stage
    /// acts (and for the terminal refinement, whose anchor is the ranker's), the boundary gate
    /// and the selector when the boundary acts, the terminal scorer for the scale-adaptive
    /// terminal.
    pub fn required_models(self) -> Vec<&'static str> {
        let (pre, boundary, terminal, _, heuristic) = self.plan();
        let mut out = Vec::new();
        if heuristic {
            return out;
        }
        if pre || terminal != TerminalMode::None {
            out.extend(["pre_gate", "pre_ranker"]);
        }
        if boundary {
            out.extend(["selector", "boundary_gate"]);
        }
        if terminal == TerminalMode::ScaleAdaptive {
            out.push("terminal");
        }
        out
    }

    /// The models of [`Variant::required_models`] that `present` lacks (a partial bundle).
    pub fn missing_models(self, present: &[String]) -> Vec<&'static str> {
        self.required_models()
            .into_iter()
            .filter(|m| !present.iter().any(|p| p == m))
            .collect()
    }

    /// Whether the variant needs the learned models.
    pub fn needs_models(self) -> bool {
        !matches!(
            self,
            Variant::Base | Variant::NearestType | Variant::NearestTypeGeometryTerminal
        )
    }
}

/// The model names and kinds of a RACO bundle.
pub const MODEL_NAMES: [&str; 5] = [
    "pre_gate",
    "pre_ranker",
    "boundary_gate",
    "terminal",
    "selector",
];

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

/// The thresholds compared with a model's probability (the others, `terminal_score`, with a score).
const PROBABILITY_THRESHOLDS: [&str; 5] = [
    "pre_gate",
    "pre_rank",
    "pre_margin",
    "boundary_gate",
    "terminal_prob",
];

/// A loaded, validated bundle with its sessions.
pub struct LoadedModels {
    pub bundle: Bundle,
    pub pool: ModelPool,
    pub thresholds: Thresholds,
    pub selector_features: Vec<String>,
}

/// What [`LoadedModels::open`] asks of a bundle: the five models with the runtime's feature
/// lists (`selector` takes the selector features of the image dimension in use).
pub fn expected_models<'a>(
    selector: &'a [&'a str],
    require_all: bool,
) -> [crate::bundle::ExpectedModel<'a>; 5] {
    use crate::bundle::ExpectedModel;
    use crate::onnx::ModelKind;
    [
        ExpectedModel {
            name: "pre_gate",
            kind: ModelKind::Classifier,
            features: features::PRE_GATE,
            required: require_all,
        },
        ExpectedModel {
            name: "pre_ranker",
            kind: ModelKind::Classifier,
            features: features::PRE_RANKER,
            required: require_all,
        },
        ExpectedModel {
            name: "boundary_gate",
            kind: ModelKind::Classifier,
            features: features::BOUNDARY_GATE,
            required: require_all,
        },
        ExpectedModel {
            name: "terminal",
            kind: ModelKind::Classifier,
            features: features::TERMINAL,
            required: require_all,
        },
        ExpectedModel {
            name: "selector",
            kind: ModelKind::TokenScorer,
            features: selector,
            required: require_all,
        },
    ]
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
        let sel = features::selector_features(image_dim);
        let sel_refs: Vec<&str> = sel.iter().map(String::as_str).collect();
        let expected = expected_models(&sel_refs, require_all);
        let bundle = Bundle::load(dir, &expected)?;
        if let Some(name) = bundle
            .thresholds()
            .keys()
            .find(|k| !THRESHOLD_NAMES.contains(&k.as_str()))
        {
            return Err(ModelsError::UnknownThreshold {
                name: name.clone(),
                known: THRESHOLD_NAMES.join(", "),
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
        let pool = bundle.open_pool()?;
        let thresholds = Thresholds::from_bundle(&bundle);
        Ok(LoadedModels {
            bundle,
            pool,
            thresholds,
            selector_features: sel,
        })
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
        }
    }
}

/// The models a run may use, with their thresholds.
pub struct Models<'a> {
    pub pool: &'a ModelPool,
    pub thresholds: Thresholds,
    pub names: Vec<String>,
}

impl Models<'_> {
    fn has(&self, name: &str) -> bool {
        self.names.iter().any(|n| n == name)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PreDecision {
    /// Index into the anchors of a* (argmax u, or the nearest type match for the heuristic).
    pub anchor: Option<usize>,
    pub rho: f64,
    pub u_top: f64,
    pub u_margin: f64,
    pub shift_m: f64,
    pub accepted: bool,
    pub triggered: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct BoundaryDecision {
    pub prob: f64,
    pub fired: bool,
    pub anchor: Option<usize>,
    pub triggered: bool,
    pub steps: usize,
    pub reached: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TerminalDecision {
    pub d_t_m: f64,
    pub eligible: bool,
    pub alpha: f64,
    pub score: f64,
    pub move_m: f64,
    pub applied: bool,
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
    #[default]
    None,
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

/// Per-run options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    pub variant: Variant,
    pub log_features: bool,
}

/// Everything about a scene the runtime prepares once.
pub struct RuntimeScene {
    pub view: SceneView,
    pub index: AnchorIndex,
    pub image_dim: usize,
}

impl RuntimeScene {
    pub fn new(view: SceneView) -> RuntimeScene {
        let index = AnchorIndex::new(&view);
        let image_dim = appearance_dim(&view);
        RuntimeScene {
            view,
            index,
            image_dim,
        }
    }
}

/// The length of the scene's image features (0 when no object has an appearance vector).
pub fn appearance_dim(view: &SceneView) -> usize {
    view.objects
        .iter()
        .find_map(|o| o.appearance.as_ref().map(Vec::len))
        .unwrap_or(0)
}

/// Whether the pre-stage correction is accepted (Γ_pre of S1.2).
pub fn pre_accept(rho: f64, u_top: f64, u_margin: f64, shift_m: f64, th: &Thresholds) -> bool {
    rho >= th.pre_gate
        && u_top >= th.pre_rank
        && u_margin >= th.pre_margin
        && shift_m <= PRE_MAX_SHIFT_M
}

/// The `top_score` picker: the best-scoring anchor at most 80 m from the UAV (ties → first).
pub fn boundary_pick(scores: &[f64], distances_m: &[f64]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (k, (&s, &d)) in scores.iter().zip(distances_m).enumerate() {
        if d <= BOUNDARY_ADMISSIBLE_M && s.is_finite() && best.is_none_or(|b| s > scores[b]) {
            best = Some(k);
        }
    }
    best
}

/// Is d_T in the terminal band [20, 35] m?
pub fn terminal_eligible(d_t: f64) -> bool {
    (TERMINAL_BAND_M[0]..=TERMINAL_BAND_M[1]).contains(&d_t)
}

/// The move of scale α at residual d_T, capped by d_T.
pub fn terminal_move(d_t: f64, alpha: f64) -> f64 {
    (alpha * m_geo(d_t)).min(d_t).max(0.0)
}

/// Argmax over the α scores (ties → smaller α); applied when its score > threshold and α > 0.
pub fn terminal_choose(scores: &[f64], threshold: f64) -> (usize, bool) {
    let mut best = 0;
    for (k, &s) in scores.iter().enumerate() {
        if s > scores[best] {
            best = k;
        }
    }
    let apply = scores.get(best).is_some_and(|&s| s > threshold) && ALPHAS[best] > 0.0;
    (best, apply)
}

fn logit(p: f64) -> f64 {
    let p = p.clamp(1e-7, 1.0 - 1e-7);
    (p / (1.0 - p)).ln()
}

fn argmax_margin(u: &[f64]) -> Option<(usize, f64, f64)> {
    let mut best: Option<usize> = None;
    for (k, &x) in u.iter().enumerate() {
        if best.is_none_or(|b| x > u[b]) {
            best = Some(k);
        }
    }
    let b = best?;
    let second = u
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != b)
        .map(|(_, &x)| x)
        .fold(f64::NEG_INFINITY, f64::max);
    let margin = if second.is_finite() {
        u[b] - second
    } else {
        u[b]
    };
    Some((b, u[b], margin))
}

/// Names of map objects mentioned in the instruction.
fn landmarks(scene: &SceneView, parsed: &ParsedInstruction) -> Vec<usize> {
    if parsed.proper_names.is_empty() {
        return Vec::new();
    }
    let names: Vec<String> = parsed
        .proper_names
        .iter()
        .map(|n| n.to_lowercase())
        .collect();
    scene
        .objects
        .iter()
        .enumerate()
        .filter(|(_, o)| !o.name.is_empty() && names.iter().any(|n| *n == o.name.to_lowercase()))
        .map(|(j, _)| j)
        .collect()
}

/// Runs one episode. `world` is the map the backbone sees (the clean one); `map` is RACO's
/// (possibly perturbed) runtime map.
pub fn run_episode(
    ep: &RuntimeEpisode,
    world: &SceneView,
    map: &RuntimeScene,
    backbone: &dyn Backbone,
    models: Option<&Models<'_>>,
    opts: &RunOptions,
) -> Result<EpisodeRun, RunError> {
    let (do_pre, do_boundary, terminal_mode, type_filter, heuristic) = opts.variant.plan();
    let max_actions = if terminal_mode == TerminalMode::ActionLen21 {
        MAX_ACTIONS + 1
    } else {
        MAX_ACTIONS
    };
    let scene = &map.view;
    let parsed = parser::parse(&ep.instruction);
    let coarse = backbone.coarse_goal(ep, world)?;
    let g0 = coarse.coarse_goal;
    let g0xy = [g0[0], g0[1]];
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
        parsed: &parsed,
        start: ep.start_pose.xy(),
        g0: g0xy,
        object_scores,
        text,
        landmarks: landmarks(scene, &parsed),
        image_dim: map.image_dim,
    };
    let anchors: Vec<Anchor> = map.index.anchors(scene, g0xy, parsed.cue, type_filter);
    let st: AnchorStats = ctx.anchor_stats(&anchors);
    let mut log = FeatureLog {
        anchor_ids: anchors.iter().map(|a| scene.objects[a.index].id).collect(),
        anchor_refs: anchors
            .iter()
            .map(|a| scene.objects[a.index].reference)
            .collect(),
        ..FeatureLog::default()
    };
    let th = models.map_or_else(Thresholds::default, |m| m.thresholds);

    // Pre-stage.
    let mut pre = PreDecision::default();
    let gate_row = ctx.pre_gate(&anchors, &st);
    let rank_rows = ctx.pre_ranker(&anchors, &st);
    if heuristic {
        let nearest = anchors
            .iter()
            .enumerate()
            .filter(|(_, a)| a.type_match || parsed.cue.is_none())
            .min_by(|x, y| {
                x.1.distance_m
                    .total_cmp(&y.1.distance_m)
                    .then(x.0.cmp(&y.0))
            });
        if let Some((k, a)) = nearest {
            pre.anchor = Some(k);
            pre.shift_m = a.distance_m;
            pre.accepted = a.distance_m <= PRE_MAX_SHIFT_M;
        }
    } else if let Some(m) = models.filter(|m| m.has("pre_gate") && m.has("pre_ranker"))
        && !anchors.is_empty()
    {
        {
            let (rho, u) = m.pool.with(|w| {
                let rho = w.predict_proba("pre_gate", &gate_row, features::PRE_GATE.len())?;
                let u = w.predict_proba("pre_ranker", &rank_rows, features::PRE_RANKER.len())?;
                Ok((rho, u))
            })?;
            let u: Vec<f64> = u.into_iter().map(f64::from).collect();
            pre.rho = rho.first().copied().map_or(0.0, f64::from);
            if let Some((k, top, margin)) = argmax_margin(&u) {
                pre.anchor = Some(k);
                pre.u_top = top;
                pre.u_margin = margin;
                pre.shift_m = anchors[k].distance_m;
                pre.accepted = pre_accept(pre.rho, top, margin, pre.shift_m, &th);
            }
        }
    }
    pre.triggered = pre.accepted && (do_pre || heuristic);
    let stage1_goal = match (pre.triggered, pre.anchor) {
        (true, Some(k)) => scene.objects[anchors[k].index].reference,
        _ => g0xy,
    };

    // Stage 1.
    let mut flight = Flight::new(ep.start_pose, scene.flight_z, max_actions);
    flight.begin(Stage::Stage1);
    let s1_from = flight.poses.len();
    let s1 = flight.fly_to(stage1_goal, GOAL_TOLERANCE_M, usize::MAX);
    let x1 = flight.xy();

    // Boundary.
    let mut boundary = BoundaryDecision::default();
    let mut sel: Vec<f64> = Vec::new();
    let tokens = ctx.selector_tokens(&anchors, &st, x1);
    if let Some(m) = models.filter(|m| m.has("selector"))
        && !anchors.is_empty()
    {
        let t = tokens.len() / anchors.len();
        let mask = vec![true; anchors.len()];
        sel = m
            .pool
            .with(|w| w.score_tokens("selector", &tokens, &mask, 1, anchors.len(), t))?
            .into_iter()
            .map(f64::from)
            .collect();
    }
    let bstate = BoundaryState {
        flight: &flight,
        stage1_from: s1_from,
        stage1_goal,
        stage1_steps: s1.steps,
        stage1_reached: s1.reached,
        pre: &pre,
        sel: &sel,
    };
    let brow = ctx.boundary_gate(&anchors, &st, &bstate);
    if let Some(m) = models.filter(|m| m.has("boundary_gate")) {
        let p = m
            .pool
            .with(|w| w.predict_proba("boundary_gate", &brow, features::BOUNDARY_GATE.len()))?;
        boundary.prob = p.first().copied().map_or(0.0, f64::from);
        boundary.fired = boundary.prob > th.boundary_gate;
        if !sel.is_empty() {
            let d: Vec<f64> = anchors
                .iter()
                .map(|a| xy_dist(scene.objects[a.index].reference, x1))
                .collect();
            boundary.anchor = boundary_pick(&sel, &d);
        }
    }
    if do_boundary
        && boundary.fired
        && let Some(k) = boundary.anchor
    {
        boundary.triggered = true;
        flight.begin(Stage::Replan);
        let r = flight.fly_to(
            scene.objects[anchors[k].index].reference,
            REPLAN_TOLERANCE_M,
            REPLAN_MAX_STEPS,
        );
        boundary.steps = r.steps;
        boundary.reached = r.reached;
    }

    // Stage 2, toward the coarse goal in force: p(a_B*) after a boundary replan (S1.3).
    let stage2_goal = match (boundary.triggered, boundary.anchor) {
        (true, Some(k)) => scene.objects[anchors[k].index].reference,
        _ => stage1_goal,
    };
    flight.begin(Stage::Stage2);
    let s2_from = flight.poses.len();
    let handoff = flight.xy();
    let mut step = 0;
    while flight.actions_left() > 0 && step < max_actions {
        let a = backbone.stage2_action(
            ep,
            world,
            &Stage2Context {
                flight: &flight,
                handoff,
                coarse_goal: [stage2_goal[0], stage2_goal[1], scene.flight_z],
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

    // Terminal.
    let mut terminal = TerminalDecision::default();
    log.x_t = flight.xy();
    if let Some(k) = pre.anchor {
        let pa = scene.objects[anchors[k].index].reference;
        let xt = flight.xy();
        let d_t = xy_dist(xt, pa);
        terminal.d_t_m = d_t;
        terminal.eligible = terminal_eligible(d_t);
        if terminal.eligible {
            let tstate = TerminalState {
                flight: &flight,
                stage2_from: s2_from,
                stage2_steps: step,
                x1,
                stage1_goal,
                pre: &pre,
                boundary: &boundary,
                sel: &sel,
                anchor: k,
            };
            let rows = ctx.terminal(&anchors, &st, &tstate);
            let toward = |mv: f64| {
                if d_t > 0.0 {
                    [
                        xt[0] + mv * (pa[0] - xt[0]) / d_t,
                        xt[1] + mv * (pa[1] - xt[1]) / d_t,
                    ]
                } else {
                    xt
                }
            };
            if opts.log_features {
                log.terminal_endpoints = ALPHAS
                    .iter()
                    .map(|&a| toward(terminal_move(d_t, a)))
                    .collect();
            }
            let choice: Option<(usize, f64, bool)> = match terminal_mode {
                TerminalMode::ScaleAdaptive => match models.filter(|m| m.has("terminal")) {
                    Some(m) => {
                        let p = m.pool.with(|w| {
                            w.predict_proba("terminal", &rows, features::TERMINAL.len())
                        })?;
                        let scores: Vec<f64> = p
                            .iter()
                            .map(|&x| logit(f64::from(x)) - logit(th.terminal_prob))
                            .collect();
                        let (b, apply) = terminal_choose(&scores, th.terminal_score);
                        Some((b, scores.get(b).copied().unwrap_or(0.0), apply))
                    }
                    None => None,
                },
                TerminalMode::Geometry => Some((3, 0.0, true)),
                _ => None,
            };
            match (terminal_mode, choice) {
                (TerminalMode::Fixed5m, _) => {
                    // Reported as the equivalent scale of the geometry move (5 m = α · m_geo).
                    terminal.alpha = 5.0 / m_geo(d_t);
                    terminal.move_m = 5.0f64.min(d_t);
                    terminal.applied = true;
                }
                (_, Some((b, score, apply))) => {
                    terminal.alpha = ALPHAS[b];
                    terminal.score = score;
                    if apply {
                        terminal.move_m = terminal_move(d_t, ALPHAS[b]);
                        terminal.applied = terminal.move_m > 0.0;
                    }
                }
                _ => {}
            }
            if terminal.applied {
                flight.begin(Stage::Terminal);
                flight.displace(toward(terminal.move_m));
            }
            log.terminal = rows;
        }
    }
    if opts.log_features {
        log.pre_gate = gate_row;
        log.pre_ranker = rank_rows;
        log.selector_tokens = tokens;
        log.boundary_gate = brow;
    }
    let path_length_m = flight.path_length_from(0);
    let anchor_id = |k: usize| log.anchor_ids[k];
    let (claim, predicted_object_id) = match (pre.anchor, boundary.anchor) {
        (Some(k), _) if terminal.applied => (ClaimSource::Terminal, Some(anchor_id(k))),
        (_, Some(k)) if boundary.triggered => (ClaimSource::Boundary, Some(anchor_id(k))),
        (Some(k), _) if pre.triggered => (ClaimSource::Pre, Some(anchor_id(k))),
        _ => (ClaimSource::None, None),
    };
    Ok(EpisodeRun {
        key: ep.key().to_string(),
        cue: parsed.cue,
        g0,
        stage1_goal,
        pre_anchor_id: pre.anchor.map(|k| log.anchor_ids[k]),
        boundary_anchor_id: boundary.anchor.map(|k| log.anchor_ids[k]),
        pre,
        boundary,
        terminal,
        handoff,
        trajectory: flight.poses.iter().map(|p| p.xyz).collect(),
        stage_boundaries: flight.stages.iter().map(|s| s.1).collect(),
        action_ends: flight.action_ends,
        predicted_object_id,
        claim,
        actions_used: flight.actions_used,
        path_length_m,
        features: opts.log_features.then_some(log),
    })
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

    #[test]
    fn pre_stage_rule_boundaries() {
        let th = Thresholds::default();
        assert!(pre_accept(0.55, 0.05, 0.0, 80.0, &th));
        assert!(!pre_accept(0.5499, 0.05, 0.0, 80.0, &th));
        assert!(!pre_accept(0.55, 0.0499, 0.0, 80.0, &th));
        assert!(!pre_accept(0.55, 0.05, -1e-9, 80.0, &th));
        assert!(!pre_accept(0.55, 0.05, 0.0, 80.001, &th));
    }

    #[test]
    fn boundary_picker_respects_80m() {
        assert_eq!(
            boundary_pick(&[0.9, 0.5, 0.7], &[80.01, 10.0, 80.0]),
            Some(2)
        );
        assert_eq!(boundary_pick(&[0.9], &[81.0]), None);
        assert_eq!(boundary_pick(&[0.5, 0.5], &[1.0, 1.0]), Some(0));
        assert_eq!(boundary_pick(&[], &[]), None);
    }

    #[test]
    fn terminal_band_and_moves() {
        assert!(!terminal_eligible(19.99));
        assert!(terminal_eligible(20.0));
        assert!(terminal_eligible(35.0));
        assert!(!terminal_eligible(35.01));
        assert_eq!(terminal_move(20.0, 1.0), 5.0);
        assert_eq!(terminal_move(27.0, 1.25), 12.5);
        assert_eq!(terminal_move(34.0, 1.25), 18.75);
        assert_eq!(terminal_move(35.0, 0.0), 0.0);
        assert_eq!(terminal_move(19.0, 1.0), 0.0);
        // Capped by d_T (cannot overshoot the anchor).
        assert!(terminal_move(30.0, 1.25) <= 30.0);
        assert_eq!(terminal_choose(&[0.1, 0.3, 0.3, -1.0, 0.0], 0.0), (1, true));
        assert_eq!(terminal_choose(&[0.4, 0.3, 0.1, 0.2, 0.0], 0.0), (0, false));
        assert_eq!(
            terminal_choose(&[-0.4, -0.3, -0.1, -0.2, -0.5], 0.0),
            (2, false)
        );
    }

    #[test]
    fn every_model_variant_names_the_models_it_acts_on() {
        for v in Variant::ALL {
            assert_eq!(v.needs_models(), !v.required_models().is_empty(), "{v:?}");
        }
        let all: Vec<String> = MODEL_NAMES.iter().map(|s| s.to_string()).collect();
        assert!(Variant::Full.missing_models(&all).is_empty());
        let pre_only = vec!["pre_gate".to_string(), "pre_ranker".to_string()];
        assert!(Variant::PreOnly.missing_models(&pre_only).is_empty());
        assert_eq!(
            Variant::Full.missing_models(&pre_only),
            vec!["selector", "boundary_gate", "terminal"]
        );
    }

    #[test]
    fn variants_round_trip() {
        for v in Variant::ALL {
            assert_eq!(Variant::parse(v.as_str()), Some(v));
        }
        assert!(!Variant::NearestType.needs_models());
        assert!(Variant::Full.needs_models());
    }
}
