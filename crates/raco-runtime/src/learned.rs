//! The learned two-stage backbone (`--backbone learned:DIR`): a goal predictor over the map and
//! a local pointer policy, both trained by `python -m raco_training train-backbone` on Train Seen
//! and run here through ONNX Runtime. Its errors are whatever its training left; nobody wrote
//! them (contrast [`crate::world::SimulatedBackbone`]).
//!
//! # What it reads
//! Only what an agent is told and what its camera sees: the instruction, the start pose, the
//! target-agnostic map ([`SceneView`]: names, types, positions, sizes, footprints, the aerial
//! image feature of each object) and, in Stage 2, the objects the camera sees at its pose
//! through the shared perception model ([`lguvi_core::perception`]: frustum and occlusion by
//! the extruded footprints), each seen through its image feature plus seeded Gaussian noise.
//! The types here hold no target id, position or label; the features are built by the functions
//! below, which `raco_py` also calls to build the training tables, so training and running
//! cannot disagree on a feature.
//!
//! # Models (a folder: `backbone.json`, `stage1.onnx`, `stage2.onnx`)
//! Both are token policies ([`ModelKind::TokenPolicy`]): a score per token and a 2-D offset per
//! token, in units of [`OFFSET_SCALE_M`].
//! - **Stage 1** (CityNav's map-based goal predictor, with the map as objects rather than a
//!   raster): one token per map object, [`S1_OBJ`] object features then the instruction's
//!   [`TEXT_DIM`] text features. g0 = the centre of the best-scoring object plus its offset (map
//!   frame); the softmax of the scores is the backbone's `object_scores` (the
//!   [`TOP_SCORES`] best).
//! - **Stage 2** (HETT-like local policy from the handoff): tokens STOP, MOVE (a free move from
//!   the UAV) and one per visible object (at most `max_visible`, nearest the nadir first), each
//!   [`S2_TOK`] features then the text features. The best token decides: STOP stops; MOVE flies
//!   one coarse step to the UAV's position plus its offset (body frame); an object flies to its
//!   centre plus its offset (body frame), and stops once within the executor's 5 m of that
//!   point. Each call is one coarse step through the executor (forward 5 m / turn ±30°
//!   primitives), as every backbone's Stage 2.
//!
//! It is a batching backbone ([`Backbone::batches`]): a chunk's Stage 1 is one call per group of
//! episodes with the same token count (the same map), and its Stage 2 flies in lock step, each
//! step one Stage-2 call per group of equal token count, without padding. A call never has a
//! batch of one: ONNX Runtime gives a batch of one other last bits of the scores and offsets
//! than a batch of two or more for k ≥ 6 (measured; which kernel takes another path for a
//! size-1 batch, probably the masked mean's reduction over `k`, was not pinned down); every batch of two or more gives each row the same bytes
//! whatever its neighbours, so a lone episode is run twice in one call (`[2, k, t]`) and the first
//! row kept. Each episode's outputs are thus the same at any chunk size and thread count
//! (tests/runtime.rs, `the_learned_backbone_gives_the_same_bytes_at_any_chunk_size`, and
//! `a_lone_episode_gets_the_bytes_it_gets_in_a_batch`).
//!
//! # Memo
//! Since each output is a function of its input alone, an instance keeps what it computed
//! (`learned/memo.rs`): Stage 1's output per episode and map, Stage 2's action per episode, map
//! and state (the episode and the state compared field by field, bit for bit; the map by
//! address, object count and name). A second flight over the same inputs reads them instead
//! of running the models: eval's variant pass asks Stage 1 every coarse goal its base pass
//! asked, and Stage 2 the same actions wherever no correction moved the flight before it. Like
//! the perception cache, the memo assumes one true scene per map for the instance's life. It
//! holds up to 131,072 (episode, map) slots and 1,048,576 Stage-2 actions, then starts again. The tests that
//! compare one call's bytes with another's turn it off ([`LearnedBackbone::without_memo`]);
//! `a_memo_gives_the_bytes_of_a_fresh_backbone` holds it to a fresh instance's bytes.

mod memo;

pub use memo::MemoStats;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use lguvi_core::model::ObjectType;
use lguvi_core::perception::{CameraPose, PerceptionScene};
use lguvi_core::rng::{Rng, fnv1a64};
use lguvi_core::source::{InputKind, read_input, sha256_input};
use serde::{Deserialize, Serialize};

use crate::backbone::{
    Backbone, BackboneError, BackboneIdentity, CoarseOutput, Stage2Action, Stage2Context,
};
use crate::executor::{GOAL_TOLERANCE_M, xy_dist};
use crate::onnx::{ModelKind, ModelPool, PoolModel};
use crate::view::{MapObject, PerceptionCache, RuntimeEpisode, SceneView};

/// The folder format `backbone.json` declares.
pub const FORMAT: &str = "raco-learned-backbone/1";
/// Hashed bag of words and bigrams of the instruction.
pub const TEXT_DIM: usize = 256;
/// Offsets are predicted in units of this many metres.
pub const OFFSET_SCALE_M: f64 = 50.0;
/// Positions relative to the start pose are divided by this (Stage 1).
pub const MAP_SCALE_M: f64 = 500.0;
/// How many of Stage 1's best objects are reported as `object_scores`.
pub const TOP_SCORES: usize = 16;
/// Stage 1 object features before the text: type (4), appearance (`appearance_dim`), has
/// appearance, x, y in the start pose's frame / 500 m, distance / 500 m, log(1 + area) / 10,
/// height / 50 m, name–instruction word overlap.
pub const S1_FIXED: usize = 4 + 1 + 3 + 2 + 1;
/// Stage 2 token features before the text: kind (stop, move, object), type (4), observed
/// appearance (`appearance_dim`), has appearance, x, y in the body frame / 50 m, distance / 50 m,
/// log(1 + area) / 10, height / 50 m, unoccluded fraction, the coarse goal in the body frame /
/// 100 m (2), Stage-2 step / 20, actions left / 20, name–instruction overlap.
pub const S2_FIXED: usize = 3 + 4 + 1 + 2 + 1 + 1 + 1 + 1 + 2 + 1 + 1 + 1;

/// Stage 1's object feature count for a given appearance dimension.
pub const fn s1_obj(appearance_dim: usize) -> usize {
    S1_FIXED + appearance_dim
}

/// Stage 1's token width.
pub const fn s1_token(appearance_dim: usize) -> usize {
    s1_obj(appearance_dim) + TEXT_DIM
}

/// Stage 2's token width.
pub const fn s2_token(appearance_dim: usize) -> usize {
    S2_FIXED + appearance_dim + TEXT_DIM
}

/// `S1_OBJ` for the embedded dataset's 32-dimensional appearance.
pub const S1_OBJ: usize = s1_obj(32);
/// `S2_TOK` for the embedded dataset's 32-dimensional appearance (without text).
pub const S2_TOK: usize = S2_FIXED + 32;

/// Lower-case alphanumeric words.
pub fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

fn bucket(s: &str) -> usize {
    (fnv1a64(s.as_bytes()) % TEXT_DIM as u64) as usize
}

/// The instruction's text features: counts of its words and word bigrams hashed (FNV-1a) into
/// [`TEXT_DIM`] buckets, L2-normalised (all zero for an empty instruction).
pub fn encode_text(instruction: &str) -> Vec<f32> {
    let w = words(instruction);
    let mut v = vec![0f64; TEXT_DIM];
    for x in &w {
        v[bucket(x)] += 1.0;
    }
    for p in w.windows(2) {
        v[bucket(&format!("{} {}", p[0], p[1]))] += 1.0;
    }
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.iter()
        .map(|x| if n > 0.0 { (x / n) as f32 } else { 0.0 })
        .collect()
}

/// The share of an object's name words that occur in the instruction (0 for no name).
fn name_overlap(name: &str, instruction_words: &[String]) -> f32 {
    let n = words(name);
    if n.is_empty() {
        return 0.0;
    }
    let hit = n.iter().filter(|w| instruction_words.contains(w)).count();
    hit as f32 / n.len() as f32
}

fn type_onehot(t: ObjectType) -> [f32; 4] {
    let mut v = [0.0; 4];
    let i = ObjectType::ALL.iter().position(|x| *x == t).unwrap_or(0);
    v[i] = 1.0;
    v
}

/// `v` in the frame of a UAV with yaw `yaw` (x forward, y left).
fn to_body(v: [f64; 2], yaw: f64) -> [f64; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
}

/// A body-frame vector in the map frame.
pub fn from_body(v: [f64; 2], yaw: f64) -> [f64; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

fn centre(o: &MapObject) -> [f64; 2] {
    [o.position[0], o.position[1]]
}

fn push_appearance(
    out: &mut Vec<f32>,
    o: &MapObject,
    dim: usize,
    noise: Option<(&mut Rng, f64)>,
) -> Result<(), String> {
    match &o.appearance {
        Some(a) if a.len() == dim => {
            match noise {
                Some((rng, sigma)) => {
                    out.extend(
                        a.iter()
                            .map(|&x| (f64::from(x) + sigma * rng.normal()) as f32),
                    );
                }
                None => out.extend_from_slice(a),
            }
            out.push(1.0);
        }
        Some(a) => {
            return Err(format!(
                "object {} has a {}-dimensional image feature, the backbone reads {dim}",
                o.id,
                a.len()
            ));
        }
        None => {
            out.extend(std::iter::repeat_n(0.0, dim));
            out.push(0.0);
        }
    }
    Ok(())
}

/// Stage 1's object features, one row of [`s1_obj`] per map object in `scene.objects` order
/// (the model's tokens are these rows each followed by the instruction's text features).
pub fn stage1_objects(
    ep: &RuntimeEpisode,
    scene: &SceneView,
    appearance_dim: usize,
) -> Result<Vec<f32>, String> {
    let mut out = Vec::with_capacity(scene.objects.len() * s1_obj(appearance_dim));
    push_stage1(ep, scene, appearance_dim, &[], &mut out)?;
    Ok(out)
}

/// Appends Stage 1's rows to `out`: each map object's [`s1_obj`] features, then `text`.
fn push_stage1(
    ep: &RuntimeEpisode,
    scene: &SceneView,
    appearance_dim: usize,
    text: &[f32],
    out: &mut Vec<f32>,
) -> Result<(), String> {
    let iw = words(&ep.instruction);
    let s = [ep.start_pose.xyz[0], ep.start_pose.xyz[1]];
    let yaw = ep.start_pose.yaw_rad;
    for o in &scene.objects {
        out.extend_from_slice(&type_onehot(o.object_type));
        push_appearance(out, o, appearance_dim, None)?;
        let c = centre(o);
        let rel = to_body([c[0] - s[0], c[1] - s[1]], yaw);
        out.push((rel[0] / MAP_SCALE_M) as f32);
        out.push((rel[1] / MAP_SCALE_M) as f32);
        out.push((xy_dist(c, s) / MAP_SCALE_M) as f32);
        out.push((o.area_m2.max(0.0).ln_1p() / 10.0) as f32);
        out.push((o.dimension[2] / 50.0) as f32);
        out.push(name_overlap(&o.name, &iw));
        out.extend_from_slice(text);
    }
    Ok(())
}

/// Appends Stage 1's tokens `[k, s1_token]` (row-major, k = the number of map objects) to
/// `out`; on an error `out` may hold part of them.
fn push_stage1_tokens(
    ep: &RuntimeEpisode,
    scene: &SceneView,
    appearance_dim: usize,
    out: &mut Vec<f32>,
) -> Result<(), String> {
    push_stage1(
        ep,
        scene,
        appearance_dim,
        &encode_text(&ep.instruction),
        out,
    )
}

/// Where Stage 2 stands when it chooses its next action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stage2State {
    pub pos: [f64; 3],
    pub yaw_rad: f64,
    pub coarse_goal: [f64; 2],
    pub step: usize,
    pub actions_left: usize,
}

impl Stage2State {
    /// Every field's bits (the memo's key of a state); the fields are named, so a new one does
    /// not compile until it is keyed too.
    fn bits(&self) -> memo::StateBits {
        let Stage2State {
            pos,
            yaw_rad,
            coarse_goal,
            step,
            actions_left,
        } = *self;
        [
            pos[0].to_bits(),
            pos[1].to_bits(),
            pos[2].to_bits(),
            yaw_rad.to_bits(),
            coarse_goal[0].to_bits(),
            coarse_goal[1].to_bits(),
            step as u64,
            actions_left as u64,
        ]
    }
}

/// Stage 2's tokens at one state: the token rows (without text), and each token's reference
/// point (the UAV for STOP and MOVE, the object's centre) and object id (`None` for STOP/MOVE).
#[derive(Debug, Clone, PartialEq)]
pub struct Stage2Tokens {
    pub rows: Vec<f32>,
    pub width: usize,
    pub refs: Vec<[f64; 2]>,
    pub ids: Vec<Option<i64>>,
}

/// Stage 2's tokens at `state` (see the module docs). The observation noise of each object is
/// drawn from `seed`, the episode key, the step and the object id, so the same state is seen
/// the same way on every run and at any thread count.
#[allow(clippy::too_many_arguments)]
pub fn stage2_tokens(
    ep: &RuntimeEpisode,
    scene: &SceneView,
    percept: &PerceptionScene,
    state: &Stage2State,
    appearance_dim: usize,
    max_visible: usize,
    obs_noise: f64,
    seed: u64,
) -> Result<Stage2Tokens, String> {
    let iw = words(&ep.instruction);
    let pos = [state.pos[0], state.pos[1]];
    let yaw = state.yaw_rad;
    let width = S2_FIXED + appearance_dim;
    // The scene's objects are sorted by id (its own lookup, no map built per step).
    let mut seen: Vec<(f64, i64, f64, usize)> = percept
        .view(CameraPose::new(state.pos, yaw))
        .into_iter()
        .filter(|s| s.visible())
        .filter_map(|s| {
            scene.index_of(s.object_id).map(|i| {
                let o = &scene.objects[i];
                (
                    xy_dist(centre(o), pos),
                    s.object_id,
                    s.unoccluded_fraction,
                    i,
                )
            })
        })
        .collect();
    seen.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    seen.truncate(max_visible);
    let g = to_body(
        [state.coarse_goal[0] - pos[0], state.coarse_goal[1] - pos[1]],
        yaw,
    );
    let tail = [
        (g[0] / 100.0) as f32,
        (g[1] / 100.0) as f32,
        state.step as f32 / 20.0,
        state.actions_left as f32 / 20.0,
    ];
    let n = 2 + seen.len();
    let mut rows = Vec::with_capacity(n * width);
    let mut refs = Vec::with_capacity(n);
    let mut ids = Vec::with_capacity(n);
    for kind in 0..2 {
        let mut k = [0f32; 3];
        k[kind] = 1.0;
        rows.extend_from_slice(&k);
        rows.extend(std::iter::repeat_n(0.0, 4 + appearance_dim + 1 + 6));
        rows.extend_from_slice(&tail);
        rows.push(0.0);
        refs.push(pos);
        ids.push(None);
    }
    let sigma = obs_noise / (appearance_dim.max(1) as f64).sqrt();
    for (d, id, unoccluded, i) in seen {
        let o = &scene.objects[i];
        rows.extend_from_slice(&[0.0, 0.0, 1.0]);
        rows.extend_from_slice(&type_onehot(o.object_type));
        let mut rng = Rng::derive(
            seed,
            &format!("learned-obs/{}/{}/{}", ep.key(), state.step, id),
        );
        push_appearance(&mut rows, o, appearance_dim, Some((&mut rng, sigma)))?;
        let c = centre(o);
        let rel = to_body([c[0] - pos[0], c[1] - pos[1]], yaw);
        rows.push((rel[0] / OFFSET_SCALE_M) as f32);
        rows.push((rel[1] / OFFSET_SCALE_M) as f32);
        rows.push((d / OFFSET_SCALE_M) as f32);
        rows.push((o.area_m2.max(0.0).ln_1p() / 10.0) as f32);
        rows.push((o.dimension[2] / 50.0) as f32);
        rows.push(unoccluded as f32);
        rows.extend_from_slice(&tail);
        rows.push(name_overlap(&o.name, &iw));
        refs.push(c);
        ids.push(Some(id));
    }
    debug_assert_eq!(rows.len(), n * width);
    Ok(Stage2Tokens {
        rows,
        width,
        refs,
        ids,
    })
}

/// Appends each row of width `w` to `out`, followed by the text features.
fn push_with_text(rows: &[f32], w: usize, text: &[f32], out: &mut Vec<f32>) {
    for r in rows.chunks_exact(w) {
        out.extend_from_slice(r);
        out.extend_from_slice(text);
    }
}

/// One model file of the folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    pub file: String,
    pub sha256: String,
}

/// `backbone.json`: what the runtime needs to run the folder's models; anything else the
/// trainer writes (its report) is kept under `training` and hashed with the rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedConfig {
    pub format: String,
    pub name: String,
    pub appearance_dim: usize,
    pub text_dim: usize,
    pub max_visible: usize,
    /// σ of the observation noise on a seen object's image feature (its norm; per component
    /// σ/√dim).
    pub obs_noise: f64,
    pub stage1: ModelFile,
    pub stage2: ModelFile,
    #[serde(default)]
    pub training: serde_json::Value,
}

/// The learned backbone: its folder's two models in a session pool, a perception scene per map
/// built on first use from the map it is given (the world), and its memo (module doc, "Memo").
/// One instance flies one world: a caller with another world, or one that changes a map in
/// place, opens a new instance.
pub struct LearnedBackbone {
    config: LearnedConfig,
    dir: PathBuf,
    sha256: String,
    pool: ModelPool,
    seed: u64,
    percept: PerceptionCache,
    /// What this instance computed, by input (module doc, "Memo").
    memo: memo::Memo,
}

fn load_error(dir: &Path, message: impl std::fmt::Display) -> BackboneError {
    BackboneError {
        backbone: format!("learned:{}", dir.display()),
        message: message.to_string(),
    }
}

impl LearnedBackbone {
    /// Opens `dir` (see the module docs); `seed` seeds the observation noise. Every problem is
    /// one error naming the file and the field.
    pub fn open(dir: &Path, seed: u64) -> Result<LearnedBackbone, BackboneError> {
        let cfg_path = dir.join("backbone.json");
        let bytes = read_input(&cfg_path, InputKind::BundleManifest)
            .map_err(|e| load_error(dir, format!("cannot read {}: {e}", cfg_path.display())))?;
        let config: LearnedConfig =
            crate::view::from_json_at(&bytes).map_err(|(field, reason)| {
                let at = if field.is_empty() || field == "." {
                    String::new()
                } else {
                    format!("field `{field}`: ")
                };
                load_error(dir, format!("{}: {at}{reason}", cfg_path.display()))
            })?;
        if config.format != FORMAT {
            return Err(load_error(
                dir,
                format!(
                    "{}: field `format` is {:?}, expected {FORMAT:?}",
                    cfg_path.display(),
                    config.format
                ),
            ));
        }
        if config.text_dim != TEXT_DIM {
            return Err(load_error(
                dir,
                format!(
                    "{}: field `text_dim` is {}, this runtime encodes {TEXT_DIM}",
                    cfg_path.display(),
                    config.text_dim
                ),
            ));
        }
        for (field, m) in [("stage1", &config.stage1), ("stage2", &config.stage2)] {
            let p = dir.join(&m.file);
            // Hashed streaming, as a bundle's models (never read whole here).
            let got = sha256_input(&p, InputKind::Model)
                .map_err(|e| load_error(dir, format!("cannot read {}: {e}", p.display())))?;
            if got != m.sha256 {
                return Err(load_error(
                    dir,
                    format!(
                        "{}: field `{field}.sha256` is {}, the file {} has {got}",
                        cfg_path.display(),
                        m.sha256,
                        p.display()
                    ),
                ));
            }
        }
        let specs = vec![
            PoolModel {
                name: "stage1".into(),
                path: dir.join(&config.stage1.file),
                kind: ModelKind::TokenPolicy,
                n_features: s1_token(config.appearance_dim),
            },
            PoolModel {
                name: "stage2".into(),
                path: dir.join(&config.stage2.file),
                kind: ModelKind::TokenPolicy,
                n_features: s2_token(config.appearance_dim),
            },
        ];
        let pool = ModelPool::open(specs, dir).map_err(|e| load_error(dir, e))?;
        Ok(LearnedBackbone {
            sha256: lguvi_core::hash::sha256_hex(&bytes),
            config,
            dir: dir.to_path_buf(),
            pool,
            seed,
            percept: PerceptionCache::default(),
            memo: memo::Memo::default(),
        })
    }

    /// Without its memo (module doc, "Memo"): every call runs the models, as the tests that
    /// compare one call's bytes with another's need.
    pub fn without_memo(mut self) -> Self {
        self.memo = memo::Memo::off();
        self
    }

    /// What its memo holds and how often it answered.
    pub fn memo_stats(&self) -> MemoStats {
        self.memo.stats()
    }

    pub fn config(&self) -> &LearnedConfig {
        &self.config
    }

    /// Refuses a dataset whose image features have another dimension than the backbone was
    /// trained on (`image_dim` 0: the dataset has none, and the backbone sees zeros, said once).
    pub fn check_image_dim(&self, image_dim: usize) -> Result<(), BackboneError> {
        if image_dim == 0 {
            log::info!(
                "note: the dataset has no image features; the learned backbone {} sees every object's as zero",
                self.config.name
            );
            return Ok(());
        }
        if image_dim != self.config.appearance_dim {
            return Err(load_error(
                &self.dir,
                format!(
                    "{}: field `appearance_dim` is {}, and the dataset's image features have {image_dim} dimensions",
                    self.dir.join("backbone.json").display(),
                    self.config.appearance_dim
                ),
            ));
        }
        Ok(())
    }

    fn error(&self, message: impl std::fmt::Display) -> BackboneError {
        BackboneError {
            backbone: self.config.name.clone(),
            message: message.to_string(),
        }
    }

    /// The Stage-2 state a [`Stage2Context`] describes (what Stage 2's tokens are made from).
    pub fn stage2_state(ctx: &Stage2Context<'_>) -> Stage2State {
        Stage2State {
            pos: ctx.flight.pos,
            yaw_rad: ctx.flight.yaw_rad,
            coarse_goal: [ctx.coarse_goal[0], ctx.coarse_goal[1]],
            step: ctx.step,
            actions_left: ctx.flight.actions_left(),
        }
    }
}

/// Each Stage-2 input as the memo names it: its episode, map and state bits.
fn memo_keys<'a>(
    items: &[(&'a RuntimeEpisode, &'a SceneView, Stage2State)],
) -> impl ExactSizeIterator<Item = (&'a RuntimeEpisode, &'a SceneView, memo::StateBits)> {
    items
        .iter()
        .map(|(ep, scene, state)| (*ep, *scene, state.bits()))
}

/// The most token values (f32) a thread keeps between calls of `run_grouped`: 64 MiB, over
/// twice what Stage 1 holds for 64 episodes on a map of 345 objects (test_unseen's largest
/// at scale 1).
const TOKENS_KEPT: usize = 16 << 20;

/// A model's scores and offsets for one input.
type PolicyOutput = (Vec<f32>, Vec<f32>);

/// The index of the largest score (the first of equal ones); `None` when empty.
fn argmax(v: &[f32]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, x) in v.iter().enumerate() {
        if best.is_none_or(|b| *x > v[b]) {
            best = Some(i);
        }
    }
    best
}

impl Backbone for LearnedBackbone {
    fn name(&self) -> &str {
        &self.config.name
    }

    /// Kind `learned`, fingerprinted by `backbone.json` (which holds its models' sha256).
    fn identity(&self) -> BackboneIdentity {
        BackboneIdentity {
            kind: "learned".to_string(),
            name: self.config.name.clone(),
            sha256: Some(self.sha256.clone()),
        }
    }

    fn coarse_goal(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<CoarseOutput, BackboneError> {
        self.coarse_goal_batch(&[(ep, scene)])
            .pop()
            .unwrap_or_else(|| Err(self.error("no coarse goal")))
    }

    fn stage2_action(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
        ctx: &Stage2Context<'_>,
    ) -> Result<Stage2Action, BackboneError> {
        let state = Self::stage2_state(ctx);
        self.stage2_batch(&[(ep, scene, state)])
            .pop()
            .unwrap_or_else(|| Err(self.error("no Stage-2 action")))
    }

    fn batches(&self) -> bool {
        true
    }

    /// One ONNX call per group of episodes with the same token count (see `run_grouped`)
    /// for those its memo does not hold.
    fn coarse_goal_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView)],
    ) -> Vec<Result<CoarseOutput, BackboneError>> {
        self.through_memo(
            items,
            self.memo.coarse(items),
            |todo| self.stage1_fresh(todo),
            |todo, fresh| self.memo.keep_coarse(todo, fresh),
        )
    }

    fn stage2_action_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView, Stage2Context<'_>)],
    ) -> Vec<Result<Stage2Action, BackboneError>> {
        let states: Vec<_> = items
            .iter()
            .map(|(ep, scene, ctx)| (*ep, *scene, Self::stage2_state(ctx)))
            .collect();
        self.stage2_batch(&states)
    }
}

impl LearnedBackbone {
    /// Stage 1 of these inputs through the model, one call per group of equal token count.
    fn stage1_fresh(
        &self,
        items: &[(&RuntimeEpisode, &SceneView)],
    ) -> Vec<Result<CoarseOutput, BackboneError>> {
        let dim = self.config.appearance_dim;
        let ks: Vec<usize> = items.iter().map(|(_, scene)| scene.objects.len()).collect();
        let outputs = self.run_grouped("stage1", &ks, s1_token(dim), |i, out| {
            let (ep, scene) = items[i];
            push_stage1_tokens(ep, scene, dim, out).map_err(|e| self.error(e))
        });
        items
            .iter()
            .zip(outputs)
            .map(|((ep, scene), out)| {
                let (scores, offsets) = out?;
                Ok(decode_stage1(ep, scene, &scores, &offsets))
            })
            .collect()
    }

    /// The outputs of `items`: the memo's where it had them (`known`), the others computed by
    /// `fresh` (in order, one per item) and kept by `keep`.
    fn through_memo<I: Copy, T>(
        &self,
        items: &[I],
        known: Vec<Option<T>>,
        fresh: impl FnOnce(&[I]) -> Vec<Result<T, BackboneError>>,
        keep: impl FnOnce(&[I], &[Result<T, BackboneError>]),
    ) -> Vec<Result<T, BackboneError>> {
        let todo: Vec<I> = items
            .iter()
            .zip(&known)
            .filter(|(_, k)| k.is_none())
            .map(|(item, _)| *item)
            .collect();
        let computed = fresh(&todo);
        debug_assert_eq!(computed.len(), todo.len(), "one output per input");
        keep(&todo, &computed);
        let mut computed = computed.into_iter();
        known
            .into_iter()
            .map(|k| match k {
                Some(v) => Ok(v),
                None => computed
                    .next()
                    .unwrap_or_else(|| Err(self.error("no model output"))),
            })
            .collect()
    }

    /// Runs `model` once per group of inputs with the same token count `k` (`[b, k, t]`, no
    /// padding, every token real); a group of one is run as `[2, k, t]`, the input twice, and its
    /// first row kept, because ONNX Runtime gives a batch of one other last bits than a batch of
    /// two or more, while every batch of two or more gives each row the same bytes (module doc).
    /// So each input's scores and offsets do not depend on which inputs share its call
    /// (`the_learned_backbone_gives_the_same_bytes_at_any_chunk_size` in tests/runtime.rs holds it
    /// to that). Input `i` has `ks[i]` tokens, which `fill(i, out)` appends to `out` (`k` × `t`
    /// values); an input whose `fill` fails gets that error and leaves its group, and one with
    /// `k` = 0 gets empty outputs. A group's tokens are written straight into one buffer per
    /// thread, kept from call to call (Stage 1's: 26.4 MB for 64 episodes on a map of 345
    /// objects): a fresh buffer for each input and each call paid its page faults again every
    /// time (docs/performance.md, "Base and the variant from one opening").
    fn run_grouped(
        &self,
        model: &str,
        ks: &[usize],
        t: usize,
        fill: impl Fn(usize, &mut Vec<f32>) -> Result<(), BackboneError>,
    ) -> Vec<Result<PolicyOutput, BackboneError>> {
        thread_local! {
            static TOKENS: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        let mut out: Vec<Option<Result<PolicyOutput, BackboneError>>> =
            ks.iter().map(|_| None).collect();
        let mut by_k: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (i, &k) in ks.iter().enumerate() {
            by_k.entry(k).or_default().push(i);
        }
        // Taken out of its cell for the calls (nothing borrows it meanwhile), put back after.
        let mut tokens = TOKENS.take();
        {
            let tokens = &mut tokens;
            for (k, idx) in by_k {
                tokens.clear();
                let mut rows = Vec::with_capacity(idx.len());
                for &i in &idx {
                    let start = tokens.len();
                    match fill(i, tokens) {
                        Ok(()) if tokens.len() - start == k * t => rows.push(i),
                        Ok(()) => {
                            let got = tokens.len() - start;
                            tokens.truncate(start);
                            out[i] = Some(Err(self.error(format!(
                                "{model}: {got} token values for {k} tokens of {t}"
                            ))));
                        }
                        Err(e) => {
                            tokens.truncate(start);
                            out[i] = Some(Err(e));
                        }
                    }
                }
                if k == 0 {
                    for &i in &rows {
                        out[i] = Some(Ok((Vec::new(), Vec::new())));
                    }
                    continue;
                }
                if rows.is_empty() {
                    continue;
                }
                // A lone input twice: never a batch of one (see above).
                if rows.len() == 1 {
                    tokens.extend_from_within(..);
                }
                let b = rows.len().max(2);
                let mask = vec![true; b * k];
                let result = self
                    .pool
                    .with(|w| w.policy_tokens(model, tokens, &mask, [b, k, t]))
                    .map_err(|e| self.error(e));
                for (r, &i) in rows.iter().enumerate() {
                    out[i] = Some(match &result {
                        Ok((s, o)) => Ok((
                            s[r * k..(r + 1) * k].to_vec(),
                            o[r * k * 2..(r + 1) * k * 2].to_vec(),
                        )),
                        Err(e) => Err(e.clone()),
                    });
                }
            }
        }
        // Kept for the next call unless a chunk far larger than the default's made it huge.
        if tokens.capacity() <= TOKENS_KEPT {
            tokens.clear();
            TOKENS.set(tokens);
        }
        out.into_iter()
            .map(|o| o.unwrap_or_else(|| Err(self.error("no model output"))))
            .collect()
    }

    /// Stage 2's decisions at the given states: its memo's where it holds them, the others
    /// from the model.
    fn stage2_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView, Stage2State)],
    ) -> Vec<Result<Stage2Action, BackboneError>> {
        self.through_memo(
            items,
            self.memo.stage2(memo_keys(items)),
            |todo| self.stage2_fresh(todo),
            |todo, fresh| self.memo.keep_stage2(memo_keys(todo), fresh),
        )
    }

    /// Stage 2's decisions at the given states, one ONNX call per group of equal token count.
    fn stage2_fresh(
        &self,
        items: &[(&RuntimeEpisode, &SceneView, Stage2State)],
    ) -> Vec<Result<Stage2Action, BackboneError>> {
        let dim = self.config.appearance_dim;
        let prepared: Vec<Result<Stage2Tokens, BackboneError>> = items
            .iter()
            .map(|(ep, scene, state)| {
                let percept = self.percept.get(scene);
                stage2_tokens(
                    ep,
                    scene,
                    &percept,
                    state,
                    dim,
                    self.config.max_visible,
                    self.config.obs_noise,
                    self.seed,
                )
                .map_err(|e| self.error(e))
            })
            .collect();
        // An input whose tokens failed is left out of the calls (its k is never read).
        let ks: Vec<usize> = prepared
            .iter()
            .map(|t| t.as_ref().map_or(0, |t| t.refs.len()))
            .collect();
        let outputs = self.run_grouped("stage2", &ks, s2_token(dim), |i, out| {
            let toks = prepared[i].as_ref().map_err(Clone::clone)?;
            let text = encode_text(&items[i].0.instruction);
            push_with_text(&toks.rows, toks.width, &text, out);
            Ok(())
        });
        items
            .iter()
            .zip(prepared)
            .zip(outputs)
            .map(|(((_, _, state), toks), out)| {
                let toks = toks?;
                let (scores, offsets) = out?;
                Ok(decode_stage2(state, &toks, &scores, &offsets))
            })
            .collect()
    }
}

/// g0 and the object scores from Stage 1's outputs (the start when the map has no object).
fn decode_stage1(
    ep: &RuntimeEpisode,
    scene: &SceneView,
    scores: &[f32],
    offsets: &[f32],
) -> CoarseOutput {
    let k = scene.objects.len();
    let Some(j) = argmax(scores).filter(|_| k > 0 && offsets.len() == 2 * k) else {
        let s = ep.start_pose.xyz;
        return CoarseOutput {
            coarse_goal: [s[0], s[1], scene.flight_z],
            object_scores: Vec::new(),
        };
    };
    let c = centre(&scene.objects[j]);
    let g = [
        c[0] + f64::from(offsets[2 * j]) * OFFSET_SCALE_M,
        c[1] + f64::from(offsets[2 * j + 1]) * OFFSET_SCALE_M,
    ];
    let m = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f64> = scores.iter().map(|s| f64::from(s - m).exp()).collect();
    let z: f64 = e.iter().sum();
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|a, b| scores[*b].total_cmp(&scores[*a]).then(a.cmp(b)));
    let object_scores = order
        .into_iter()
        .take(TOP_SCORES)
        .map(|i| (scene.objects[i].id, (e[i] / z) as f32))
        .collect();
    CoarseOutput {
        coarse_goal: [g[0], g[1], scene.flight_z],
        object_scores,
    }
}

/// The action from Stage 2's outputs: STOP (token 0), a MOVE (token 1) or a flight to a seen
/// object's centre plus its offset; a target within the executor's tolerance is a stop.
fn decode_stage2(
    state: &Stage2State,
    toks: &Stage2Tokens,
    scores: &[f32],
    offsets: &[f32],
) -> Stage2Action {
    let j = argmax(scores).unwrap_or(0);
    if j == 0 || offsets.len() < 2 * (j + 1) {
        return Stage2Action::Stop;
    }
    let off = from_body(
        [
            f64::from(offsets[2 * j]) * OFFSET_SCALE_M,
            f64::from(offsets[2 * j + 1]) * OFFSET_SCALE_M,
        ],
        state.yaw_rad,
    );
    let r = toks.refs[j];
    let target = [r[0] + off[0], r[1] + off[1]];
    if xy_dist(target, [state.pos[0], state.pos[1]]) <= GOAL_TOLERANCE_M {
        Stage2Action::Stop
    } else {
        Stage2Action::MoveTo(target)
    }
}

impl std::fmt::Debug for LearnedBackbone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedBackbone")
            .field("dir", &self.dir)
            .field("name", &self.config.name)
            .field("sha256", &self.sha256)
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_encoding_is_normalised_and_order_aware() {
        let a = encode_text("the red car near the tall building");
        let n: f32 = a.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-5);
        let b = encode_text("the tall car near the red building");
        assert_ne!(a, b, "bigrams distinguish word order");
        assert!(encode_text("").iter().all(|x| *x == 0.0));
        assert_eq!(encode_text("Red, CAR!"), encode_text("red car"));
    }

    #[test]
    fn body_frame_round_trips() {
        for yaw in [0.0, 0.7, -2.5, 3.1] {
            let v = [3.0, -4.0];
            let b = to_body(v, yaw);
            let w = from_body(b, yaw);
            assert!((w[0] - v[0]).abs() < 1e-12 && (w[1] - v[1]).abs() < 1e-12);
        }
        // Facing +y, a point ahead is +x in the body frame.
        let b = to_body([0.0, 10.0], std::f64::consts::FRAC_PI_2);
        assert!((b[0] - 10.0).abs() < 1e-9 && b[1].abs() < 1e-9);
    }

    #[test]
    fn argmax_takes_the_first_of_equals() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0, 2.0]), Some(1));
        assert_eq!(argmax(&[]), None);
    }
}
