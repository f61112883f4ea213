//! The simulated world's HETT-like backbone for the embedded dataset.
//!
//! It stands for a real two-stage model that looks at images: like such a model it may read
//! the world (the target, object attributes, image features) to produce *noisy* predictions.
//! It knows nothing of RACO and sits behind the same [`Backbone`] trait as any other backbone.
//! RACO's own modules never see this type's data; they see only its outputs.
//!
//! # Error structure (calibrated to the paper's diagnosis, Fig. 1)
//! Coarse goal g0, per episode (stream `sim-coarse/{key}` of the backbone seed):
//! - *far-off* (p = 0.15 seen, 0.22 unseen): near a wrong landmark, an object 80–250 m away;
//! - *drift* to a same-category look-alike within 60 m of the target: one sharing every
//!   attribute the instruction describes. With `n` look-alikes, p = min(0.65, (0.10 + 0.07 n)
//!   × (1 + 0.6 u)) where u = 1 on unseen maps; nearer look-alikes are likelier;
//! - otherwise *near-correct*: the target's centre plus Gaussian noise, σ = 10 m seen, 16 m
//!   unseen, per axis.
//!
//! The object scores it reports are its noisy image–text match for the objects of the cue's
//! type within 50 m of g0.
//!
//! Stage 2, from the handoff h (perception noise from stream `sim-stage2/{key}/{h}`: the same
//! handoff sees the same images): it perceives the objects of the cue's type (any type without a cue) within
//! the 45 m camera footprint, each through its image feature plus observation noise (σ = 0.25
//! seen, 0.35 unseen, of a unit vector's norm), scores cos(observation, text) − 0.35 · d/45 m
//! and flies toward the best; it stops (stream `sim-stop/{key}/{object}`: the same choice stops
//! the same way from any handoff) at a residual from that object: within |N(0, 8 m)|
//! (capped at 19 m) with p = 0.58 seen / 0.47 unseen; otherwise a near-miss, uniform in
//! 18–40 m, with p = 0.3; otherwise it wanders off, 40–80 m away; always on the side it came
//! from (± N(0, 40°)). Nothing perceived: it stops where it is.
//!
//! The text feature is a CLIP-like encoding: the unit sum of the world's directions of the
//! attribute values the instruction's target phrase names, and of its type cue.

use std::collections::{BTreeMap, HashMap};

use lguvi_core::model::{Dataset, ObjectType};
use lguvi_core::rng::Rng;
use lguvi_core::source::{FileSource, paths};
use lguvi_core::synth::APPEARANCE_DIM;
use lguvi_core::synth::appearance::Directions;

use crate::backbone::{Backbone, BackboneError, CoarseOutput, Stage2Action, Stage2Context};
use crate::executor::{GOAL_TOLERANCE_M, xy_dist};
use crate::parser;
use crate::view::{RuntimeEpisode, SceneView, SynthFileError, runtime_key};

pub const CAMERA_RADIUS_M: f64 = 45.0;
pub const LOOKALIKE_RADIUS_M: f64 = 60.0;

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

/// Difficulty knobs, seen maps first, unseen second.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SimParams {
    pub p_far: [f64; 2],
    pub drift_base: f64,
    pub drift_per_lookalike: f64,
    pub drift_unseen_factor: f64,
    pub drift_max: f64,
    pub goal_sigma_m: [f64; 2],
    pub obs_noise: [f64; 2],
    pub distance_penalty: f64,
    pub p_close_stop: [f64; 2],
    pub close_sigma_m: f64,
    /// Probability of a near-miss stop (uniform in `near_miss_m`) when not close; the rest
    /// wander off (uniform in `wander_m`).
    pub p_near_miss: [f64; 2],
    pub near_miss_m: [f64; 2],
    pub wander_m: [f64; 2],
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            p_far: [0.15, 0.22],
            drift_base: 0.10,
            drift_per_lookalike: 0.07,
            drift_unseen_factor: 0.6,
            drift_max: 0.65,
            goal_sigma_m: [10.0, 16.0],
            obs_noise: [0.25, 0.35],
            distance_penalty: 0.35,
            p_close_stop: [0.58, 0.47],
            close_sigma_m: 8.0,
            p_near_miss: [0.3, 0.3],
            near_miss_m: [18.0, 40.0],
            wander_m: [40.0, 80.0],
        }
    }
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
    truth: HashMap<String, Truth>,
    attrs: Option<AttributeTable>,
    /// (word, direction) of every attribute value, and the type directions.
    vocab: Vec<(Vec<String>, String, [f64; APPEARANCE_DIM])>,
    type_dirs: BTreeMap<ObjectType, [f64; APPEARANCE_DIM]>,
}

fn next_instance() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// The key of a Stage-2 plan: backbone instance, scene (address and size), map, episode key,
/// instruction and handoff (bit-exact).
type PlanKey = (u64, [usize; 2], String, String, String, [u64; 2]);
type Plan = Option<([f64; 2], usize)>;

thread_local! {
    /// The last Stage-2 plan computed on this thread: the plan depends only on the episode, its
    /// map and the handoff, and Stage 2 asks for it at every step of an episode.
    static LAST_PLAN: std::cell::RefCell<Option<(PlanKey, Plan)>> =
        const { std::cell::RefCell::new(None) };
}

fn surface_words(name: &str, value: &str) -> Vec<String> {
    let v = value.to_lowercase();
    let w: Vec<&str> = match (name, v.as_str()) {
        ("size", "medium") => vec!["medium-sized", "medium"],
        ("cover", "open") => vec!["open-air"],
        ("kind", "pitch") => vec!["pitch", "playing"],
        ("kind", "square") => vec!["square"],
        _ => vec![],
    };
    if w.is_empty() {
        vec![v]
    } else {
        w.into_iter().map(str::to_string).collect()
    }
}

impl SimulatedBackbone {
    /// `world`: the attribute table and generator seed ([`load_world_files`]); without it the
    /// backbone perceives by geometry only (no image features, no look-alike attributes).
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
        let mut vocab = Vec::new();
        let mut type_dirs = BTreeMap::new();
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
            for (k, v) in seen {
                let d = dirs.direction(&format!("{k}={v}"));
                vocab.push((surface_words(&k, &v), format!("{k}={v}"), d));
            }
            for t in ObjectType::ALL {
                type_dirs.insert(t, dirs.direction(&format!("type={}", t.as_str())));
            }
            table
        });
        SimulatedBackbone {
            instance: next_instance(),
            seed,
            params: SimParams::default(),
            truth,
            attrs,
            vocab,
            type_dirs,
        }
    }

    pub fn with_params(mut self, params: SimParams) -> Self {
        self.params = params;
        self.instance = next_instance();
        self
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

    /// The attribute values the instruction's target phrase names.
    fn described(&self, words: &[String]) -> Vec<&str> {
        self.vocab
            .iter()
            .filter(|(w, _, _)| w.iter().any(|x| words.iter().any(|t| t == x)))
            .map(|(_, kv, _)| kv.as_str())
            .collect()
    }

    /// Same-type objects within 60 m of the target that share every described attribute.
    fn lookalikes(&self, scene: &SceneView, t: &Truth, words: &[String]) -> Vec<usize> {
        let Some(ti) = scene.index_of(t.target_id) else {
            return Vec::new();
        };
        let ty = scene.objects[ti].object_type;
        let described = self.described(words);
        let matches = |j: usize| -> bool {
            let Some(a) = self.attrs_of(&scene.map_name, scene.objects[j].id) else {
                return true;
            };
            described.iter().all(|kv| {
                kv.split_once('=')
                    .is_some_and(|(k, v)| a.get(k).is_some_and(|x| x == v))
            })
        };
        scene
            .objects
            .iter()
            .enumerate()
            .filter(|(j, o)| {
                *j != ti
                    && o.object_type == ty
                    && xy_dist(o.reference, t.target_xy) <= LOOKALIKE_RADIUS_M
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
        let words = parser::parse(&ep.instruction).target_words;
        let looks = self.lookalikes(scene, t, &words);
        let n = looks.len() as f64;
        let p_drift = if looks.is_empty() {
            0.0
        } else {
            ((p.drift_base + p.drift_per_lookalike * n) * (1.0 + p.drift_unseen_factor * u as f64))
                .min(p.drift_max)
        };
        let r = rng.f64();
        if r < p.p_far[u] {
            let far: Vec<usize> = scene
                .objects
                .iter()
                .enumerate()
                .filter(|(_, o)| {
                    let d = xy_dist(o.reference, t.target_xy);
                    (80.0..=250.0).contains(&d)
                })
                .map(|(j, _)| j)
                .collect();
            let base = match rng.pick(&far) {
                Some(&j) => scene.objects[j].reference,
                None => {
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    [
                        t.target_xy[0] + 150.0 * a.cos(),
                        t.target_xy[1] + 150.0 * a.sin(),
                    ]
                }
            };
            return Ok((
                CoarseMode::FarOff,
                [base[0] + 8.0 * rng.normal(), base[1] + 8.0 * rng.normal()],
            ));
        }
        if r < p.p_far[u] + p_drift {
            let w: Vec<f64> = looks
                .iter()
                .map(|&j| 1.0 / (1.0 + xy_dist(scene.objects[j].reference, t.target_xy) / 20.0))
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
            let b = scene.objects[pick].reference;
            return Ok((
                CoarseMode::Drift,
                [b[0] + 4.0 * rng.normal(), b[1] + 4.0 * rng.normal()],
            ));
        }
        let s = p.goal_sigma_m[u];
        Ok((
            CoarseMode::NearCorrect,
            [
                t.target_xy[0] + s * rng.normal(),
                t.target_xy[1] + s * rng.normal(),
            ],
        ))
    }

    fn text(&self, instruction: &str) -> Option<[f64; APPEARANCE_DIM]> {
        if self.vocab.is_empty() {
            return None;
        }
        let parsed = parser::parse(instruction);
        let mut s = [0.0; APPEARANCE_DIM];
        if let Some(d) = parsed.cue.and_then(|c| self.type_dirs.get(&c)) {
            s.iter_mut().zip(d).for_each(|(a, b)| *a += b);
        }
        let described = self.described(&parsed.target_words);
        for (_, kv, d) in &self.vocab {
            if described.contains(&kv.as_str()) {
                s.iter_mut().zip(d).for_each(|(a, b)| *a += b);
            }
        }
        let n = s.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n < 1e-12 {
            return None;
        }
        s.iter_mut().for_each(|x| *x /= n);
        Some(s)
    }

    /// Stage 2's decision from handoff `h`: the waypoint it stops at and the object it chose.
    pub fn stage2_plan(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
        h: [f64; 2],
    ) -> Result<Option<([f64; 2], usize)>, BackboneError> {
        let t = self.truth(ep)?;
        let u = usize::from(t.unseen);
        let p = &self.params;
        let mut rng = Rng::derive(
            self.seed,
            &format!("sim-stage2/{}/{:.3},{:.3}", ep.key(), h[0], h[1]),
        );
        let cue = parser::parse(&ep.instruction).cue;
        let text = self.text(&ep.instruction);
        let mut best: Option<(f64, usize)> = None;
        for (j, o) in scene.objects.iter().enumerate() {
            if cue.is_some_and(|c| o.object_type != c) {
                continue;
            }
            let d = xy_dist(o.reference, h);
            if d > CAMERA_RADIUS_M {
                continue;
            }
            let sim = match (&text, &o.appearance) {
                (Some(tx), Some(app)) => {
                    let sigma = p.obs_noise[u] / (APPEARANCE_DIM as f64).sqrt();
                    let obs: Vec<f64> = app
                        .iter()
                        .map(|&a| f64::from(a) + sigma * rng.normal())
                        .collect();
                    let n = obs.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
                    obs.iter().zip(tx).map(|(a, b)| a * b).sum::<f64>() / n
                }
                _ => 0.0,
            };
            let score = sim - p.distance_penalty * d / CAMERA_RADIUS_M + 0.02 * rng.normal();
            if best.is_none_or(|b| score > b.0) {
                best = Some((score, j));
            }
        }
        let Some((_, j)) = best else {
            return Ok(None);
        };
        // How the local policy stops at an object is a property of (episode, object), not of
        // the exact handoff: the same choice gives the same stop wherever Stage 2 began.
        let mut rng = Rng::derive(
            self.seed,
            &format!("sim-stop/{}/{}", ep.key(), scene.objects[j].id),
        );
        let c = scene.objects[j].reference;
        let r = if rng.bernoulli(p.p_close_stop[u]) {
            (p.close_sigma_m * rng.normal()).abs().min(19.0)
        } else if rng.bernoulli(p.p_near_miss[u]) {
            rng.range(p.near_miss_m[0], p.near_miss_m[1])
        } else {
            rng.range(p.wander_m[0], p.wander_m[1])
        };
        let back = (h[1] - c[1]).atan2(h[0] - c[0]);
        let a = if xy_dist(h, c) < 1e-6 {
            rng.range(0.0, std::f64::consts::TAU)
        } else {
            back + 40f64.to_radians() * rng.normal()
        };
        Ok(Some(([c[0] + r * a.cos(), c[1] + r * a.sin()], j)))
    }
}

impl Backbone for SimulatedBackbone {
    fn name(&self) -> &str {
        "simulated-hett"
    }

    /// Named `simulated-hett`, fingerprinted by its parameters ([`SimParams`] as JSON), not its noise
    /// seed: a bundle trained with one seed's flights serves the simulator under any seed, as
    /// a learned backbone's bundle serves it whatever its sampling seed.
    fn identity(&self) -> crate::backbone::BackboneIdentity {
        crate::backbone::BackboneIdentity {
            kind: "simulated".to_string(),
            name: self.name().to_string(),
            sha256: Some(lguvi_core::hash::sha256_hex(
                &serde_json::to_vec(&self.params).unwrap_or_default(),
            )),
        }
    }

    fn coarse_goal(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<CoarseOutput, BackboneError> {
        let (_, g) = self.coarse(ep, scene)?;
        let mut rng = Rng::derive(self.seed, &format!("sim-scores/{}", ep.key()));
        let cue = parser::parse(&ep.instruction).cue;
        let text = self.text(&ep.instruction);
        let mut object_scores = Vec::new();
        for o in &scene.objects {
            if cue.is_some_and(|c| o.object_type != c) || xy_dist(o.reference, g) > 50.0 {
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
            object_scores.push((o.id, (sim + 0.15 * rng.normal()) as f32));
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
        let bits = [ctx.handoff[0].to_bits(), ctx.handoff[1].to_bits()];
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
                let p = self.stage2_plan(ep, scene, ctx.handoff)?;
                let key: PlanKey = (
                    self.instance,
                    ids,
                    scene.map_name.clone(),
                    ep.key().to_string(),
                    ep.instruction.clone(),
                    bits,
                );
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
