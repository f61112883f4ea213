//! The simulated world's HETT-like backbone for the embedded dataset.
//!
//! It stands for a real two-stage model that looks at images: like such a model it may read
//! the world (the target, object attributes, image features) to produce *noisy* predictions.
//! It knows nothing of RACO: it does not call RACO's instruction parser, anchors, features or
//! stages (a test reads this module's imports), and it sits behind the same [`Backbone`] trait
//! as any other backbone. RACO's own modules never see this type's data, only its outputs.
//!
//! Its parameters live in one data file, by default `crates/raco-runtime/data/sim_hett_camera.toml`
//! ([`params`]; `sim_hett.toml` is the disc view's), each with its source; results name the file by its sha256. Pairs are
//! `[seen maps, unseen maps]`; the values below are the parameters' names.
//!
//! # Reading the instruction ([`language`])
//! A bag of words with attention exp(−i / `word_decay`) along the sentence. The text feature is
//! the unit sum of the world's feature directions the words name (attribute values, category
//! nouns). The instruction *describes* the target with those of the target's attribute values
//! whose words it contains.
//!
//! # Coarse goal g0 (stream `sim-coarse/{key}` of the backbone seed)
//! One noise model for every mode: g0 = the chosen object's centre + N(0, `goal_sigma_m`²)
//! per axis, where the object is
//! - *far-off* (p = `p_far`): a wrong object `far_band_m` from the target;
//! - *drift* to a look-alike: a same-type object within `lookalike_radius_m` of the target
//!   sharing every described attribute. With `n` look-alikes, p = min(`drift_max`,
//!   (`drift_base` + `drift_per_lookalike` n)(1 + `drift_unseen_factor` u)), u = 1 on unseen
//!   maps; nearer ones likelier (weight 1 / (1 + d / `drift_distance_scale_m`));
//! - otherwise *near-correct*: the target.
//!
//! Stage 1 also reports scores: its noisy (σ = `score_noise`) image–text match for every
//! object within `score_radius_m` of g0.
//!
//! # Stage 2, from the handoff h (perception noise from stream `sim-stage2/{key}/{h}`)
//! It perceives every object the shared camera model sees from the handoff pose (the default
//! file's `[stage2_view]` = `camera`, [`crate::view::perception_scene`]; a file without it, like
//! `sim_hett.toml`, sees every object within the yaw-free disc of radius `camera_radius_m`) through its image
//! feature plus observation noise (σ = `obs_noise`), scores cos(observation, text) −
//! `distance_penalty` · d / radius (+ N(0, `choice_noise`²)) and flies toward the best. Its stop
//! (stream `sim-stop/{key}/{object}`: the same choice stops the same way from any handoff) is
//! defined against the *true object*, on the side it came from (± N(0, `approach_sigma_deg`²)):
//! - with p = `p_close_stop`, within |N(0, `close_sigma_m`²)| (capped at `close_cap_m`) of its
//!   centre;
//! - otherwise with p = `p_near_miss`, `near_miss_m` from it;
//! - otherwise it wanders off, `wander_m` from it;
//!
//! where "from it" is from its centre, or, with `stops_from_footprint`, from its footprint for
//! region types (the centre for cars).
//!
//! Nothing perceived: it stops where it is.

pub mod language;
pub mod params;

use std::collections::{BTreeMap, HashMap};
use std::sync::{Mutex, PoisonError};

use lguvi_core::model::{Dataset, ObjectType};
use lguvi_core::perception::CameraPose;
use lguvi_core::rng::Rng;
use lguvi_core::source::{FileSource, paths};
use lguvi_core::synth::APPEARANCE_DIM;
use lguvi_core::synth::appearance::Directions;

use crate::backbone::{Backbone, BackboneError, CoarseOutput, Stage2Action, Stage2Context};
use crate::executor::{GOAL_TOLERANCE_M, xy_dist};
use crate::view::{
    MapObject, PerceptionCache, RuntimeEpisode, SceneView, SynthFileError, runtime_key,
};

use language::Lexicon;
pub use params::{SimParamFile, SimParams, SimParamsError, Stage2View};

/// Object attributes per map and id, from the appearance file.
pub type AttributeTable = BTreeMap<String, BTreeMap<i64, BTreeMap<String, String>>>;

/// Reads the attributes and the generator seed of the embedded dataset (`Ok(None)` when the
/// dataset has no appearance file, e.g. real CityNav data).
pub fn load_world_files(
    src: &dyn FileSource,
) -> Result<Option<(AttributeTable, u64)>, SynthFileError> {
    let read = |p: &str| {
        src.read(p).map_err(|error| SynthFileError::Read {
            file: src.display(p),
            error,
        })
    };
    let (Some(app), Some(man)) = (
        read(paths::APPEARANCE)?,
        crate::view::load_synth_manifest(src)?,
    ) else {
        return Ok(None);
    };
    #[derive(serde::Deserialize)]
    struct Entry {
        attributes: BTreeMap<String, String>,
    }
    let parsed: BTreeMap<String, BTreeMap<String, Entry>> =
        serde_json::from_slice(&app).map_err(|e| SynthFileError::BadAttributes {
            reason: e.to_string(),
            file: src.display(paths::APPEARANCE),
        })?;
    let mut out = AttributeTable::new();
    for (map, objs) in parsed {
        let m = out.entry(map).or_default();
        for (id, e) in objs {
            if let Ok(id) = id.parse::<i64>() {
                m.insert(id, e.attributes);
            }
        }
    }
    Ok(Some((out, man.seed)))
}

#[derive(Debug, Clone)]
struct Truth {
    target_id: i64,
    target_xy: [f64; 2],
    unseen: bool,
}

/// How the coarse goal of an episode was produced (for the Fig. 1 diagnosis).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CoarseMode {
    NearCorrect,
    Drift,
    FarOff,
}

pub struct SimulatedBackbone {
    /// Distinguishes instances in the per-thread plan cache (new for every parameter change).
    instance: u64,
    seed: u64,
    params: SimParams,
    /// The sha256 of the parameter file's bytes (the backbone's identity).
    params_sha256: String,
    truth: HashMap<String, Truth>,
    attrs: Option<AttributeTable>,
    lexicon: Lexicon,
    /// What Stage 2 perceives (the file's `[stage2_view]`).
    view: Stage2View,
    /// With [`Stage2View::Camera`]: each map's perception scene, built on first use.
    percept: PerceptionCache,
    /// The Stage-2 plans this instance has made ([`PlanMemo`]).
    plans: PlanMemo,
}

fn next_instance() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// The key of a Stage-2 plan: backbone instance, scene (address and size), map, episode key,
/// instruction and handoff with the yaw there (bit-exact; the yaw 0 when nothing looks).
type PlanKey = (u64, [usize; 2], String, String, String, [u64; 3]);
type Plan = Option<([f64; 2], usize)>;

/// How many plans a [`PlanMemo`] holds before it starts again: the base flights of a split of
/// 52,810 episodes (test_unseen at `--scale 10`) fit. Full, with its three strings an entry and
/// the table's spare room, that is a few tens of MiB (eval's peak at scale 10 rose by 21 MiB,
/// docs/scale.md); emptying it keeps the table's capacity.
const PLAN_MEMO_CAP: usize = 1 << 16;

/// The Stage-2 plans an instance has made, by key. A plan is a function of its key, so a second
/// flight from the same handoff (a variant's flight where nothing was corrected before Stage 2
/// starts, the same handoff as the base flight's) reads it instead of planning again; what is
/// flown is the same either way. Emptied when it reaches [`PLAN_MEMO_CAP`] entries, and for a
/// new instance ([`SimulatedBackbone::with_params`], [`SimulatedBackbone::with_view`]).
///
/// The key names the scene by address, object count and map name, as [`LAST_PLAN`]'s does, not
/// by its contents: like its [`PerceptionCache`], an instance assumes one true scene per map
/// for its whole life. A caller that changes a [`SceneView`] in place, or flies the same
/// instance over another world, must build a new instance.
#[derive(Debug, Default)]
struct PlanMemo(Mutex<HashMap<PlanKey, Plan>>);

impl PlanMemo {
    fn get(&self, key: &PlanKey) -> Option<Plan> {
        // A poisoned lock only means another thread panicked between two complete entries.
        let m = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        m.get(key).copied()
    }

    fn len(&self) -> usize {
        self.0.lock().unwrap_or_else(PoisonError::into_inner).len()
    }

    fn insert(&self, key: PlanKey, plan: Plan) {
        let mut m = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if m.len() >= PLAN_MEMO_CAP {
            m.clear();
        }
        m.insert(key, plan);
    }
}

thread_local! {
    /// The last Stage-2 plan computed on this thread: the plan depends only on the episode, its
    /// map and the handoff, and Stage 2 asks for it at every step of an episode.
    static LAST_PLAN: std::cell::RefCell<Option<(PlanKey, Plan)>> =
        const { std::cell::RefCell::new(None) };
}

/// An object's true centre (its `position`), not a runtime anchor.
fn centre(o: &MapObject) -> [f64; 2] {
    [o.position[0], o.position[1]]
}

/// 2-D distance from `p` to the object's geometry: its footprint (0 inside) for region types,
/// its centre for cars.
fn geometry_distance(o: &MapObject, p: [f64; 2]) -> f64 {
    match &o.ring {
        Some(r) => r.distance_m(p),
        None => xy_dist(centre(o), p),
    }
}

/// The point on the ray from the object's centre along unit `u` that lies `r` m from its
/// geometry (r > 0; beyond the footprint for region types).
fn point_at_distance(o: &MapObject, u: [f64; 2], r: f64) -> [f64; 2] {
    let c = centre(o);
    let at = |t: f64| [c[0] + t * u[0], c[1] + t * u[1]];
    if o.ring.is_none() {
        return at(r);
    }
    // Step out until the point is at least r away, then bisect: the distance grows along the
    // ray once it has left the footprint.
    let (mut lo, mut hi) = (0.0, r);
    while geometry_distance(o, at(hi)) < r && hi < 5_000.0 {
        lo = hi;
        hi += r.max(1.0);
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if geometry_distance(o, at(mid)) < r {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at(hi)
}

impl SimulatedBackbone {
    /// `world`: the attribute table and generator seed ([`load_world_files`]); without it the
    /// backbone perceives by geometry only (no image features, no look-alike attributes).
    /// Parameters: the compiled-in file ([`SimulatedBackbone::with_params`] for another).
    pub fn new(dataset: &Dataset, world: Option<(AttributeTable, u64)>, seed: u64) -> Self {
        let mut truth = HashMap::new();
        for (split, eps) in &dataset.splits {
            let unseen = matches!(
                split,
                lguvi_core::model::Split::ValUnseen | lguvi_core::model::Split::TestUnseen
            );
            for e in &eps.episodes {
                truth.insert(
                    runtime_key(e),
                    Truth {
                        target_id: e.id.object_id,
                        target_xy: [e.target_position[0], e.target_position[1]],
                        unseen,
                    },
                );
            }
        }
        let mut lexicon = Lexicon::default();
        let attrs = world.map(|(table, gen_seed)| {
            let mut dirs = Directions::new(gen_seed);
            let mut seen = std::collections::BTreeSet::new();
            for objs in table.values() {
                for a in objs.values() {
                    for (k, v) in a {
                        seen.insert((k.clone(), v.clone()));
                    }
                }
            }
            let attributes: Vec<(String, String, [f64; APPEARANCE_DIM])> = seen
                .into_iter()
                .map(|(k, v)| {
                    let d = dirs.direction(&format!("{k}={v}"));
                    (k, v, d)
                })
                .collect();
            let types: BTreeMap<ObjectType, [f64; APPEARANCE_DIM]> = ObjectType::ALL
                .into_iter()
                .map(|t| (t, dirs.direction(&format!("type={}", t.as_str()))))
                .collect();
            lexicon = Lexicon::new(&attributes, &types);
            table
        });
        SimulatedBackbone {
            instance: next_instance(),
            seed,
            params: SimParams::default(),
            params_sha256: SimParamFile::default_sha256().to_string(),
            truth,
            attrs,
            lexicon,
            // The compiled-in file's own view, so that its identity (the sha256 above) and what
            // Stage 2 flies can never disagree, whichever view that file names.
            view: SimParamFile::default_file().view(),
            percept: PerceptionCache::default(),
            plans: PlanMemo::default(),
        }
    }

    /// Stage 2 perceives as `view` says (a file's [`SimParamFile::view`]).
    pub fn with_view(mut self, view: Stage2View) -> Self {
        self.view = view;
        self.instance = next_instance();
        self.plans = PlanMemo::default();
        self
    }

    pub fn view(&self) -> Stage2View {
        self.view
    }

    /// Flies with `params`, identified by `sha256` (of the file they were read from). The view is
    /// not part of `params`: set it from the same file with [`Self::with_view`].
    pub fn with_params(mut self, params: SimParams, sha256: String) -> Self {
        self.params = params;
        self.params_sha256 = sha256;
        self.instance = next_instance();
        self.plans = PlanMemo::default();
        self
    }

    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// How many Stage-2 plans this instance holds for a later flight from the same handoff: a
    /// diagnostic for tests, not a stable interface (what is flown does not depend on it).
    #[doc(hidden)]
    pub fn plans_held(&self) -> usize {
        self.plans.len()
    }

    fn truth(&self, ep: &RuntimeEpisode) -> Result<&Truth, BackboneError> {
        self.truth.get(ep.key()).ok_or_else(|| BackboneError {
            backbone: "simulated".into(),
            message: format!(
                "episode key {} is not part of the simulated world (was the dataset changed?)",
                ep.key()
            ),
        })
    }

    fn attrs_of(&self, map: &str, id: i64) -> Option<&BTreeMap<String, String>> {
        self.attrs.as_ref()?.get(map)?.get(&id)
    }

    /// The target's attribute values (`name=value`) whose words the instruction contains.
    fn described(&self, scene: &SceneView, t: &Truth, instruction: &str) -> Vec<(String, String)> {
        let Some(a) = self.attrs_of(&scene.map_name, t.target_id) else {
            return Vec::new();
        };
        let ws = language::words(instruction);
        a.iter()
            .filter(|(k, v)| {
                language::surface_words(k, v)
                    .iter()
                    .any(|s| ws.iter().any(|w| w == s))
            })
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// Same-type objects near the target that share every described attribute.
    fn lookalikes(&self, scene: &SceneView, t: &Truth, instruction: &str) -> Vec<usize> {
        let Some(ti) = scene.index_of(t.target_id) else {
            return Vec::new();
        };
        let ty = scene.objects[ti].object_type;
        let described = self.described(scene, t, instruction);
        let matches = |j: usize| -> bool {
            let Some(a) = self.attrs_of(&scene.map_name, scene.objects[j].id) else {
                return true;
            };
            described
                .iter()
                .all(|(k, v)| a.get(k).is_some_and(|x| x == v))
        };
        scene
            .objects
            .iter()
            .enumerate()
            .filter(|(j, o)| {
                *j != ti
                    && o.object_type == ty
                    && xy_dist(centre(o), t.target_xy) <= self.params.lookalike_radius_m
            })
            .map(|(j, _)| j)
            .filter(|&j| matches(j))
            .collect()
    }

    /// How g0 was produced and where it is; also used by the diagnosis.
    pub fn coarse(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<(CoarseMode, [f64; 2]), BackboneError> {
        let t = self.truth(ep)?;
        let u = usize::from(t.unseen);
        let p = &self.params;
        let mut rng = Rng::derive(self.seed, &format!("sim-coarse/{}", ep.key()));
        let looks = self.lookalikes(scene, t, &ep.instruction);
        let n = looks.len() as f64;
        let p_drift = if looks.is_empty() {
            0.0
        } else {
            ((p.drift_base + p.drift_per_lookalike * n) * (1.0 + p.drift_unseen_factor * u as f64))
                .min(p.drift_max)
        };
        let r = rng.f64();
        let (mode, base) = if r < p.p_far[u] {
            let far: Vec<usize> = scene
                .objects
                .iter()
                .enumerate()
                .filter(|(_, o)| {
                    let d = xy_dist(centre(o), t.target_xy);
                    (p.far_band_m[0]..=p.far_band_m[1]).contains(&d)
                })
                .map(|(j, _)| j)
                .collect();
            let base = match rng.pick(&far) {
                Some(&j) => centre(&scene.objects[j]),
                None => {
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    let d = 0.5 * (p.far_band_m[0] + p.far_band_m[1]);
                    [t.target_xy[0] + d * a.cos(), t.target_xy[1] + d * a.sin()]
                }
            };
            (CoarseMode::FarOff, base)
        } else if r < p.p_far[u] + p_drift {
            let w: Vec<f64> = looks
                .iter()
                .map(|&j| {
                    1.0 / (1.0
                        + xy_dist(centre(&scene.objects[j]), t.target_xy)
                            / p.drift_distance_scale_m)
                })
                .collect();
            let total: f64 = w.iter().sum();
            let mut x = rng.f64() * total;
            let mut pick = looks[looks.len() - 1];
            for (k, wk) in w.iter().enumerate() {
                if x < *wk {
                    pick = looks[k];
                    break;
                }
                x -= wk;
            }
            (CoarseMode::Drift, centre(&scene.objects[pick]))
        } else {
            (CoarseMode::NearCorrect, t.target_xy)
        };
        let s = p.goal_sigma_m[u];
        Ok((
            mode,
            [base[0] + s * rng.normal(), base[1] + s * rng.normal()],
        ))
    }

    fn text(&self, instruction: &str) -> Option<[f64; APPEARANCE_DIM]> {
        if self.lexicon.is_empty() {
            return None;
        }
        self.lexicon.encode(instruction, self.params.word_decay)
    }

    /// Stage 2's decision from handoff `h`, facing `yaw_rad` there: the waypoint it stops at and
    /// the object it chose. The yaw matters only with [`Stage2View::Camera`].
    pub fn stage2_plan(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
        h: [f64; 2],
        yaw_rad: f64,
    ) -> Result<Option<([f64; 2], usize)>, BackboneError> {
        let t = self.truth(ep)?;
        let u = usize::from(t.unseen);
        let p = &self.params;
        let mut rng = Rng::derive(
            self.seed,
            &format!("sim-stage2/{}/{:.3},{:.3}", ep.key(), h[0], h[1]),
        );
        let text = self.text(&ep.instruction);
        // With a camera: the objects it sees at the handoff, at flight altitude (sorted ids).
        let seen: Option<Vec<i64>> = match self.view {
            Stage2View::Disc => None,
            Stage2View::Camera => Some(
                self.percept
                    .get(scene)
                    .visible_ids(CameraPose::new([h[0], h[1], scene.flight_z], yaw_rad)),
            ),
        };
        debug_assert!(seen.as_ref().is_none_or(|ids| ids.is_sorted()));
        let mut best: Option<(f64, usize)> = None;
        for (j, o) in scene.objects.iter().enumerate() {
            let d = xy_dist(centre(o), h);
            let unseen = match &seen {
                None => d > p.camera_radius_m,
                Some(ids) => ids.binary_search(&o.id).is_err(),
            };
            if unseen {
                continue;
            }
            let sim = match (&text, &o.appearance) {
                (Some(tx), Some(app)) => {
                    // The noisy observation of every appearance value in turn, its squared
                    // norm and its dot product with the text summed as it is drawn: the same
                    // draws and the same order of additions as summing a collected vector
                    // (`Sum` for f64 starts at -0.0), without one.
                    let sigma = p.obs_noise[u] / (APPEARANCE_DIM as f64).sqrt();
                    let (mut norm2, mut dot) = (-0.0_f64, -0.0_f64);
                    for (i, &a) in app.iter().enumerate() {
                        let x = f64::from(a) + sigma * rng.normal();
                        norm2 += x * x;
                        if let Some(b) = tx.get(i) {
                            dot += x * b;
                        }
                    }
                    dot / norm2.sqrt().max(1e-12)
                }
                _ => 0.0,
            };
            let score =
                sim - p.distance_penalty * d / p.camera_radius_m + p.choice_noise * rng.normal();
            if best.is_none_or(|b| score > b.0) {
                best = Some((score, j));
            }
        }
        let Some((_, j)) = best else {
            return Ok(None);
        };
        Ok(Some((self.stop_at(ep, &scene.objects[j], h, u), j)))
    }

    /// Where the local policy stops at object `o`, approached from `h`: a property of
    /// (episode, object), not of the exact handoff, so the same choice gives the same stop
    /// wherever Stage 2 began (up to the side it came from).
    /// `u`: 1 on unseen maps.
    fn stop_at(&self, ep: &RuntimeEpisode, o: &MapObject, h: [f64; 2], u: usize) -> [f64; 2] {
        let p = &self.params;
        let mut rng = Rng::derive(self.seed, &format!("sim-stop/{}/{}", ep.key(), o.id));
        let c = centre(o);
        let close = rng.bernoulli(p.p_close_stop[u]);
        let r = if close {
            (p.close_sigma_m * rng.normal()).abs().min(p.close_cap_m)
        } else if rng.bernoulli(p.p_near_miss[u]) {
            rng.range(p.near_miss_m[0], p.near_miss_m[1])
        } else {
            rng.range(p.wander_m[0], p.wander_m[1])
        };
        let back = (h[1] - c[1]).atan2(h[0] - c[0]);
        let a = if xy_dist(h, c) < 1e-6 {
            rng.range(0.0, std::f64::consts::TAU)
        } else {
            back + p.approach_sigma_deg.to_radians() * rng.normal()
        };
        let dir = [a.cos(), a.sin()];
        if close || !p.stops_from_footprint {
            [c[0] + r * dir[0], c[1] + r * dir[1]]
        } else {
            point_at_distance(o, dir, r)
        }
    }
}

impl Backbone for SimulatedBackbone {
    fn name(&self) -> &str {
        "simulated-hett"
    }

    /// Named `simulated-hett`, fingerprinted by its parameter file (the sha256 of its bytes), not
    /// its noise seed: a bundle trained with one seed's flights serves the simulator under any
    /// seed, as a learned backbone's bundle serves it whatever its sampling seed.
    fn identity(&self) -> crate::backbone::BackboneIdentity {
        crate::backbone::BackboneIdentity {
            kind: "simulated".to_string(),
            name: self.name().to_string(),
            sha256: Some(self.params_sha256.clone()),
        }
    }

    fn coarse_goal(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<CoarseOutput, BackboneError> {
        let (_, g) = self.coarse(ep, scene)?;
        let mut rng = Rng::derive(self.seed, &format!("sim-scores/{}", ep.key()));
        let text = self.text(&ep.instruction);
        let mut object_scores = Vec::new();
        for o in &scene.objects {
            if xy_dist(centre(o), g) > self.params.score_radius_m {
                continue;
            }
            let sim = match (&text, &o.appearance) {
                (Some(tx), Some(app)) => app
                    .iter()
                    .zip(tx)
                    .map(|(a, b)| f64::from(*a) * b)
                    .sum::<f64>(),
                _ => 0.0,
            };
            object_scores.push((o.id, (sim + self.params.score_noise * rng.normal()) as f32));
        }
        Ok(CoarseOutput {
            coarse_goal: [g[0], g[1], scene.flight_z],
            object_scores,
        })
    }

    fn stage2_action(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
        ctx: &Stage2Context<'_>,
    ) -> Result<Stage2Action, BackboneError> {
        let ids = [std::ptr::from_ref(scene) as usize, scene.objects.len()];
        // The heading at the handoff (the same at every step of Stage 2, so every step asks
        // for the same plan); nothing looks with the disc.
        let yaw = match self.view {
            Stage2View::Disc => 0.0,
            Stage2View::Camera => ctx.handoff_yaw,
        };
        let bits = [
            ctx.handoff[0].to_bits(),
            ctx.handoff[1].to_bits(),
            yaw.to_bits(),
        ];
        // Compared field by field: a hit (every step after the first) allocates nothing.
        let cached = LAST_PLAN.with(|c| {
            c.borrow()
                .as_ref()
                .and_then(|((inst, sc, map, key, text, h), plan)| {
                    (*inst == self.instance
                        && *sc == ids
                        && *h == bits
                        && map == &scene.map_name
                        && key == ep.key()
                        && text == &ep.instruction)
                        .then_some(*plan)
                })
        });
        let plan = match cached {
            Some(p) => p,
            None => {
                let key: PlanKey = (
                    self.instance,
                    ids,
                    scene.map_name.clone(),
                    ep.key().to_string(),
                    ep.instruction.clone(),
                    bits,
                );
                let p = match self.plans.get(&key) {
                    Some(p) => p,
                    None => {
                        let p = self.stage2_plan(ep, scene, ctx.handoff, yaw)?;
                        self.plans.insert(key.clone(), p);
                        p
                    }
                };
                LAST_PLAN.with(|c| *c.borrow_mut() = Some((key, p)));
                p
            }
        };
        let Some((w, _)) = plan else {
            return Ok(Stage2Action::Stop);
        };
        if xy_dist(ctx.flight.xy(), w) > GOAL_TOLERANCE_M {
            Ok(Stage2Action::MoveTo(w))
        } else {
            Ok(Stage2Action::Stop)
        }
    }

    fn text_feature(&self, ep: &RuntimeEpisode) -> Option<Vec<f32>> {
        self.text(&ep.instruction)
            .map(|t| t.iter().map(|&x| x as f32).collect())
    }
}
