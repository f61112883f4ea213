//! What the runtime may know: the episode as told to the agent and the target-agnostic map.
//!
//! Neither type can carry a target id, target position, candidate pool, distractor or label:
//! their constructors copy only the observable fields out of the loaded data. The episode key
//! is a hash of observable fields only (split, map, description number, record index,
//! instruction), so it neither names the target nor changes when ground truth does.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};

use lguvi_core::geometry::{Ring, repair_contour, shoelace};
use lguvi_core::maps;
use lguvi_core::model::{Episode, ObjectType, Pose, Scene, SceneObject};
use lguvi_core::perception::PerceptionScene;
use lguvi_core::source::{FileSource, paths};
use rayon::prelude::*;

/// What the agent is told at the start of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeEpisode {
    key: String,
    pub map_name: String,
    pub instruction: String,
    pub start_pose: Pose,
}

impl RuntimeEpisode {
    /// Copies the observable fields of a loaded episode.
    pub fn from_episode(ep: &Episode) -> RuntimeEpisode {
        RuntimeEpisode {
            key: runtime_key(ep),
            map_name: ep.id.map_name.clone(),
            instruction: ep.instruction.clone(),
            start_pose: *ep.start_pose(),
        }
    }

    /// For episodes that come from elsewhere (Python, replay files): the key is the caller's.
    pub fn new(key: String, map_name: String, instruction: String, start_pose: Pose) -> Self {
        RuntimeEpisode {
            key,
            map_name,
            instruction,
            start_pose,
        }
    }

    /// Opaque, stable per episode: for logs, seeds and result files.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// The opaque runtime key of an episode: 16 hex digits of FNV-1a over its observable fields.
pub fn runtime_key(ep: &Episode) -> String {
    let text = format!(
        "{}\u{1f}{}\u{1f}{}\u{1f}{}\u{1f}{}",
        ep.split, ep.id.map_name, ep.id.desc_id, ep.record_index, ep.instruction
    );
    format!("{:016x}", lguvi_core::rng::fnv1a64(text.as_bytes()))
}

/// An object as a map of the city shows it, plus the aerial image feature a camera sees of it.
/// No descriptions (they are annotations of targets).
#[derive(Debug, Clone, PartialEq)]
pub struct MapObject {
    pub id: i64,
    pub object_type: ObjectType,
    pub position: [f64; 3],
    pub dimension: [f64; 3],
    pub name: String,
    /// The repaired footprint (region types only).
    pub ring: Option<Ring>,
    /// p(a): the centre for cars; for region types the contour centroid when it lies inside
    /// the polygon, else an interior point on the horizontal line through the centroid.
    pub reference: [f64; 2],
    /// Footprint area in m² (box area for cars).
    pub area_m2: f64,
    /// Image feature of the object seen from above (the embedded dataset's appearance vector;
    /// None when the dataset has none).
    pub appearance: Option<Vec<f32>>,
}

/// The target-agnostic object map of one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneView {
    pub map_name: String,
    /// Sorted by id, each id once (as [`lguvi_core::model::Scene`]'s): [`SceneView::index_of`]
    /// and every lookup by id search it.
    pub objects: Vec<MapObject>,
    /// Flight altitude for this map: ground level + 50 m.
    pub flight_z: f64,
}

impl SceneView {
    pub fn from_scene(scene: &Scene, appearance: Option<&BTreeMap<i64, Vec<f32>>>) -> SceneView {
        let objects = scene
            .objects
            .iter()
            .map(|o| {
                let c = [o.position[0], o.position[1]];
                let (ring, reference, area) = if o.object_type.is_region() {
                    let (ring, _) = repair_contour(&o.contour, c, o.dimension);
                    let r = reference_point(&ring);
                    let a = ring.area_m2();
                    (Some(ring), r, a)
                } else {
                    (None, c, o.dimension[0] * o.dimension[1])
                };
                MapObject {
                    id: o.id,
                    object_type: o.object_type,
                    position: o.position,
                    dimension: o.dimension,
                    name: o.name.clone(),
                    ring,
                    reference,
                    area_m2: area,
                    appearance: appearance.and_then(|m| m.get(&o.id).cloned()),
                }
            })
            .collect();
        let ground = maps::meta(&scene.map_name).map_or(0.0, |m| m.ground_level_m);
        SceneView {
            map_name: scene.map_name.clone(),
            objects,
            flight_z: ground + lguvi_core::maps::FLIGHT_ALTITUDE_AGL_M,
        }
    }

    pub fn index_of(&self, id: i64) -> Option<usize> {
        self.objects.binary_search_by_key(&id, |o| o.id).ok()
    }
}

/// p(a) of a region: centroid if inside, else the middle of the widest inside interval of the
/// horizontal line through the centroid (an interior point), else the first vertex.
pub fn reference_point(ring: &Ring) -> [f64; 2] {
    let c = centroid(&ring.points);
    if ring.contains(c) {
        return c;
    }
    let y = c[1];
    let pts = &ring.points;
    let mut xs: Vec<f64> = Vec::new();
    let mut j = pts.len() - 1;
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[j]);
        if (a[1] > y) != (b[1] > y) {
            xs.push((b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0]);
        }
        j = i;
    }
    xs.sort_by(f64::total_cmp);
    let best = xs
        .chunks_exact(2)
        .max_by(|p, q| (p[1] - p[0]).total_cmp(&(q[1] - q[0])));
    match best {
        Some(iv) => [(iv[0] + iv[1]) / 2.0, y],
        None => pts.first().copied().unwrap_or(c),
    }
}

fn centroid(pts: &[[f64; 2]]) -> [f64; 2] {
    let a = shoelace(pts);
    if a.abs() < 1e-9 {
        let n = pts.len().max(1) as f64;
        let (sx, sy) = pts.iter().fold((0.0, 0.0), |s, p| (s.0 + p[0], s.1 + p[1]));
        return [sx / n, sy / n];
    }
    let (mut cx, mut cy) = (0.0, 0.0);
    for i in 0..pts.len() {
        let (p, q) = (pts[i], pts[(i + 1) % pts.len()]);
        let cross = p[0] * q[1] - q[0] * p[1];
        cx += (p[0] + q[0]) * cross;
        cy += (p[1] + q[1]) * cross;
    }
    // shoelace() is the signed area (½ Σ cross).
    [cx / (6.0 * a), cy / (6.0 * a)]
}

/// Appearance vectors per map and object id, from `lguvi_synth/object_appearance.json`.
pub type AppearanceTable = BTreeMap<String, BTreeMap<i64, Vec<f32>>>;

/// The fields of `lguvi_synth/manifest.json` the runtime relies on.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct SynthManifest {
    pub generator: String,
    pub seed: u64,
    pub appearance_dim: usize,
}

/// Why the embedded generator's files (`lguvi_synth/manifest.json`,
/// `lguvi_synth/object_appearance.json`) were refused: one line naming the file, and the field
/// or record where there is one. (No `source()`: the message already holds the cause.)
#[derive(Debug, thiserror::Error)]
pub enum SynthFileError {
    #[error("cannot read the generator manifest ({error}): {file}")]
    ReadManifest { file: String, error: std::io::Error },
    #[error("generator manifest, field `{field}`: {reason}: {file}")]
    BadManifest {
        field: String,
        reason: String,
        file: String,
    },
    #[error(
        "generator manifest, field `generator`: {found:?}, this runtime reads {want:?}: {file}"
    )]
    Generator {
        found: String,
        want: &'static str,
        file: String,
    },
    #[error("cannot read appearance file: {error}: {file}")]
    ReadAppearance { file: String, error: std::io::Error },
    #[error("bad appearance file, field `{field}`: {reason}: {file}")]
    BadAppearance {
        field: String,
        reason: String,
        file: String,
    },
    /// `map` and `key` are already on one line.
    #[error("bad appearance file: map `{map}`, key `{key}` is not an object id: {file}")]
    ObjectId {
        map: String,
        key: String,
        file: String,
    },
    /// `map` and `key` are already on one line; `from` says where `expected` comes from.
    #[error(
        "appearance file: record `{map}/{key}`, field `appearance`: {found} values, expected {expected} ({from}): {file}"
    )]
    Dimension {
        map: String,
        key: String,
        found: usize,
        expected: usize,
        from: &'static str,
        file: String,
    },
    /// The attributes' reader (`world::load_world_files`).
    #[error("cannot read {file}: {error}")]
    Read { file: String, error: std::io::Error },
    /// The attributes' reader: `reason` is serde's message.
    #[error("bad appearance file: {reason}: {file}")]
    BadAttributes { reason: String, file: String },
}

/// Parses JSON keeping the path of the field that failed: `Err((field, reason))`, the reason
/// without serde's "at line L column C" (the callers name the record themselves).
pub(crate) fn from_json_at<T: serde::de::DeserializeOwned>(
    bytes: &[u8],
) -> Result<T, (String, String)> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = e.path().to_string();
        let reason = e.into_inner().to_string();
        let reason = reason.split(" at line ").next().unwrap_or_default();
        (field, reason.to_string())
    })
}

/// Reads and checks the embedded generator's manifest when the dataset has one: a generator
/// other than [`lguvi_core::synth::GENERATOR_VERSION`] wrote files this runtime may misread.
pub fn load_synth_manifest(src: &dyn FileSource) -> Result<Option<SynthManifest>, SynthFileError> {
    let file = src.display(paths::SYNTH_MANIFEST);
    let Some(bytes) =
        src.read(paths::SYNTH_MANIFEST)
            .map_err(|error| SynthFileError::ReadManifest {
                file: file.clone(),
                error,
            })?
    else {
        return Ok(None);
    };
    let m: SynthManifest =
        from_json_at(&bytes).map_err(|(field, reason)| SynthFileError::BadManifest {
            field,
            reason,
            file: file.clone(),
        })?;
    let want = lguvi_core::synth::GENERATOR_VERSION;
    if m.generator != want {
        return Err(SynthFileError::Generator {
            found: m.generator,
            want,
            file,
        });
    }
    Ok(Some(m))
}

/// Reads the appearance file when the dataset has one (`Ok(None)` otherwise). Only the vectors
/// are kept: the attribute names next to them are the generator's labels, not observations.
/// Every vector must be as long as the manifest's `appearance_dim` (or, without a
/// manifest, as the first one): a short vector would silently shift the selector's features.
/// (A value beyond f32's range is refused by the parser, and JSON has no NaN.)
pub fn load_appearance(src: &dyn FileSource) -> Result<Option<AppearanceTable>, SynthFileError> {
    let file = src.display(paths::APPEARANCE);
    let Some(bytes) =
        src.read(paths::APPEARANCE)
            .map_err(|error| SynthFileError::ReadAppearance {
                file: file.clone(),
                error,
            })?
    else {
        return Ok(None);
    };
    let manifest = load_synth_manifest(src)?;
    #[derive(serde::Deserialize)]
    struct Entry {
        appearance: Vec<f32>,
    }
    let parsed: BTreeMap<String, BTreeMap<String, Entry>> =
        from_json_at(&bytes).map_err(|(field, reason)| SynthFileError::BadAppearance {
            field,
            reason,
            file: file.clone(),
        })?;
    let mut want = manifest.map(|m| (m.appearance_dim, "the manifest's appearance_dim"));
    let mut out = AppearanceTable::new();
    for (map, objs) in parsed {
        let mut m = BTreeMap::new();
        for (id, e) in objs {
            let id_num: i64 = id.parse().map_err(|_| SynthFileError::ObjectId {
                map: lguvi_core::model::one_line(&map).into_owned(),
                key: lguvi_core::model::one_line(&id).into_owned(),
                file: file.clone(),
            })?;
            let n = e.appearance.len();
            match want {
                Some((dim, from)) if dim != n => {
                    return Err(SynthFileError::Dimension {
                        map: lguvi_core::model::one_line(&map).into_owned(),
                        key: lguvi_core::model::one_line(&id).into_owned(),
                        found: n,
                        expected: dim,
                        from,
                        file,
                    });
                }
                None => want = Some((n, "the first vector's length")),
                _ => {}
            }
            m.insert(id_num, e.appearance);
        }
        out.insert(map, m);
    }
    Ok(Some(out))
}

/// The map views of every scene of a dataset.
pub fn scene_views(
    dataset: &lguvi_core::model::Dataset,
    appearance: Option<&AppearanceTable>,
) -> BTreeMap<String, SceneView> {
    // One map per task: the maps do not depend on each other.
    dataset
        .scenes
        .par_iter()
        .map(|(name, s)| {
            (
                name.clone(),
                SceneView::from_scene(s, appearance.and_then(|a| a.get(name))),
            )
        })
        .collect::<Vec<_>>()
        .into_iter()
        .collect()
}

/// The target-agnostic perception scene of a map: the objects' footprints (the repaired ring of
/// region types; a car's box) extruded from the map's ground to their tops. Every backbone that
/// looks sees through it: the learned backbone's Stage 2, the simulated backbone's Stage 2 with
/// `stage2_view = camera`, and RACO's confirmation stage.
pub fn perception_scene(scene: &SceneView) -> PerceptionScene {
    let objects = scene
        .objects
        .iter()
        .map(|o| SceneObject {
            id: o.id,
            name: String::new(),
            object_type: o.object_type,
            position: o.position,
            dimension: o.dimension,
            descriptions: Vec::new(),
            contour: o
                .ring
                .as_ref()
                .map(|r| r.points.clone())
                .unwrap_or_default(),
        })
        .collect();
    let ground = scene.flight_z - lguvi_core::maps::FLIGHT_ALTITUDE_AGL_M;
    PerceptionScene::with_ground(&Scene::new(scene.map_name.clone(), objects), ground)
}

/// Each map's [`perception_scene`], built on first use and shared across threads (the scene of
/// a map is the same whichever thread builds it, so results do not depend on the thread count).
/// Keyed by map name: the backbones that hold one see the true world, one scene per map.
#[derive(Debug, Default)]
pub struct PerceptionCache(Mutex<BTreeMap<String, Arc<PerceptionScene>>>);

impl PerceptionCache {
    pub fn get(&self, scene: &SceneView) -> Arc<PerceptionScene> {
        // A poisoned lock only means another thread panicked while inserting; the map holds
        // complete entries either way.
        let mut m = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        m.entry(scene.map_name.clone())
            .or_insert_with(|| Arc::new(perception_scene(scene)))
            .clone()
    }
}
