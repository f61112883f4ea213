//! The LG-UVI builder (SPEC §3): per episode, the candidate pool, the hard distractors and the
//! type-aware inspection zone of the target.
//!
//! Definitions (reproduced independently by `tests/python/lguvi_reference.py`):
//! - *same-type neighbours*: the other objects of the target's map with the target's type,
//!   ordered by 2-D distance between their `position`s and the target's, ties by smaller id;
//! - *hard distractors* `D_h`: the first `max_hard_distractors` (15) of those;
//! - *candidate pool*: the target, the first `pool_nearest` (15) neighbours, then the remaining
//!   same-type objects ordered by `(fnv1a64("{seed}|{map}|{obj}|{desc}|{cand}"), cand)` until the
//!   pool holds `pool_cap` (32) objects;
//! - *zone*: Car → disc of `zone_radius_m` (20 m) around the centre; Building, Ground, Parking →
//!   the repaired contour buffered by 20 m (membership by exact polygon distance, see
//!   [`crate::geometry`]).
//!
//! Cost per episode is linear in the number of same-type objects of its map: no step compares
//! episodes with episodes or builds all pairs of objects.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::sync::OnceLock;

use rayon::prelude::*;
use serde::Serialize;

use crate::geometry::{ContourStatus, Ring, buffer_rings, repair_contour};
use crate::model::{Dataset, Episode, EpisodeId, ObjectType, Scene, Split, xy_distance_m};
use crate::rng::fnv1a64_continue;

/// Builder parameters. The defaults are the paper's (pool cap 32, 20 m zones) and ours
/// (15 nearest neighbours in the pool and as hard distractors, seed 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct BuildConfig {
    pub seed: u64,
    pub pool_cap: usize,
    pub pool_nearest: usize,
    pub max_hard_distractors: usize,
    pub zone_radius_m: f64,
}

impl Default for BuildConfig {
    fn default() -> Self {
        BuildConfig {
            seed: 0,
            pool_cap: 32,
            pool_nearest: 15,
            max_hard_distractors: 15,
            zone_radius_m: 20.0,
        }
    }
}

/// An object reduced to what inspection needs: its 2-D reference point and, for region types,
/// its repaired footprint.
#[derive(Debug, Clone)]
pub struct PreparedObject {
    pub id: i64,
    pub object_type: ObjectType,
    pub xy: [f64; 2],
    pub z: f64,
    pub ring: Option<Ring>,
    pub contour_status: Option<ContourStatus>,
}

impl PreparedObject {
    /// 2-D distance from `p` to the object's geometry: the centre for cars, the footprint
    /// polygon (0 inside) for region types.
    pub fn geometry_distance_m(&self, p: [f64; 2]) -> f64 {
        match &self.ring {
            Some(r) => r.distance_m(p),
            None => xy_distance_m(self.xy, p),
        }
    }
}

/// A scene ready for building and scoring: objects sorted by id, indices per type.
#[derive(Debug, Clone)]
pub struct PreparedScene {
    pub map_name: String,
    /// As [`PreparedScene::new`] made them: what is worked out per object on first use (the
    /// same-type neighbours, the zone buffer) is kept, so they must not be changed afterwards.
    pub objects: Vec<PreparedObject>,
    by_type: BTreeMap<ObjectType, Vec<usize>>,
    /// Per object, the decimal digits of its id (the bytes the pool's hashed tail hashes).
    digits: Vec<Digits>,
    /// Per object, its same-type neighbours as the builder needs them ([`Neighbours`]),
    /// computed on first use and shared by every episode of the object.
    neighbours: Vec<OnceLock<Neighbours>>,
    /// Per region object, its zone's buffer ([`buffer_rings`]) at the first radius asked (the
    /// radius's bits beside it), computed on first use and shared by every episode of the
    /// object; another radius is buffered afresh.
    buffers: Vec<OnceLock<KeptBuffer>>,
}

/// A zone buffer's exterior rings, with the bits of the radius they were made at.
type KeptBuffer = (u64, Vec<Vec<[f64; 2]>>);

/// An object's same-type neighbours (see [`PreparedScene::neighbours`]).
#[derive(Debug, Clone)]
struct Neighbours {
    n_sorted: usize,
    order: Box<[usize]>,
}

/// A number's decimal digits, as `to_string` writes them.
#[derive(Debug, Clone, Copy)]
struct Digits {
    buf: [u8; 20],
    start: u8,
}

impl Digits {
    fn of(v: i64) -> Digits {
        let mut buf = [0u8; 20];
        let start = buf.len() - decimal(v, &mut buf).len();
        Digits {
            buf,
            start: start as u8,
        }
    }

    fn bytes(&self) -> &[u8] {
        self.buf.get(usize::from(self.start)..).unwrap_or_default()
    }
}

impl PreparedScene {
    pub fn new(scene: &Scene) -> PreparedScene {
        let objects: Vec<PreparedObject> = scene
            .objects
            .iter()
            .map(|o| {
                let xy = [o.position[0], o.position[1]];
                let (ring, status) = if o.object_type.is_region() {
                    let (r, s) = repair_contour(&o.contour, xy, o.dimension);
                    (Some(r), Some(s))
                } else {
                    (None, None)
                };
                PreparedObject {
                    id: o.id,
                    object_type: o.object_type,
                    xy,
                    z: o.position[2],
                    ring,
                    contour_status: status,
                }
            })
            .collect();
        let mut by_type: BTreeMap<ObjectType, Vec<usize>> = BTreeMap::new();
        for (i, o) in objects.iter().enumerate() {
            by_type.entry(o.object_type).or_default().push(i);
        }
        let digits = objects.iter().map(|o| Digits::of(o.id)).collect();
        let neighbours = objects.iter().map(|_| OnceLock::new()).collect();
        let buffers = objects.iter().map(|_| OnceLock::new()).collect();
        PreparedScene {
            map_name: scene.map_name.clone(),
            objects,
            by_type,
            digits,
            neighbours,
            buffers,
        }
    }

    /// The `radius_m` buffer of object `i`'s repaired footprint, as [`buffer_rings`] makes it
    /// (`None` for an object without one); the first radius asked is kept per object (the same
    /// bytes, made once for all the episodes of a target instead of once each).
    fn zone_buffer(&self, i: usize, radius_m: f64) -> Option<Vec<Vec<[f64; 2]>>> {
        let ring = self.objects.get(i)?.ring.as_ref()?;
        let bits = radius_m.to_bits();
        Some(
            match self
                .buffers
                .get(i)
                .map(|cell| cell.get_or_init(|| (bits, buffer_rings(ring, radius_m))))
            {
                Some((b, rings)) if *b == bits => rings.clone(),
                _ => buffer_rings(ring, radius_m),
            },
        )
    }

    /// The other objects of object `ti`'s type as object indices: the `n_sorted` nearest
    /// first (2-D distance between `position`s, ties by smaller id), then the others in an
    /// order that does not matter (the pool's hashed tail is sorted by hash). Cached for the
    /// first `n_sorted` asked; a larger one is computed afresh.
    fn neighbours(&self, ti: usize, n_sorted: usize) -> std::borrow::Cow<'_, [usize]> {
        let cached = self
            .neighbours
            .get(ti)
            .map(|cell| cell.get_or_init(|| self.compute_neighbours(ti, n_sorted)));
        match cached {
            Some(c) if c.n_sorted >= n_sorted.min(c.order.len()) => {
                std::borrow::Cow::Borrowed(&c.order)
            }
            _ => std::borrow::Cow::Owned(self.compute_neighbours(ti, n_sorted).order.into()),
        }
    }

    fn compute_neighbours(&self, ti: usize, n_sorted: usize) -> Neighbours {
        let Some(target) = self.objects.get(ti) else {
            return Neighbours {
                n_sorted: 0,
                order: Box::default(),
            };
        };
        let mut near: Vec<(f64, i64, usize)> = self
            .of_type(target.object_type)
            .iter()
            .filter(|&&i| i != ti)
            .map(|&i| {
                let o = &self.objects[i];
                (xy_distance_m(o.xy, target.xy), o.id, i)
            })
            .collect();
        let by_distance =
            |a: &(f64, i64, usize), b: &(f64, i64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        let n = n_sorted.min(near.len());
        if n < near.len() && n > 0 {
            near.select_nth_unstable_by(n - 1, by_distance);
        }
        near[..n].sort_by(by_distance);
        // The rest grouped by the number of digits of their ids (a counting sort, stable), so
        // that the hashing loop over them runs the same number of steps case after case.
        let mut order: Vec<usize> = near.iter().map(|c| c.2).collect();
        let rest = order.get(n..).unwrap_or_default();
        let len_of = |i: usize| self.digits[i].bytes().len();
        let mut start = [0_usize; 21];
        for &i in rest {
            if let Some(c) = start.get_mut(len_of(i)) {
                *c += 1;
            }
        }
        let mut at = n;
        for c in &mut start {
            let count = *c;
            *c = at;
            at += count;
        }
        let mut grouped = vec![0_usize; rest.len()];
        for &i in rest {
            if let Some(c) = start.get_mut(len_of(i)) {
                if let Some(slot) = grouped.get_mut(*c - n) {
                    *slot = i;
                }
                *c += 1;
            }
        }
        order.truncate(n);
        order.extend(grouped);
        Neighbours {
            n_sorted: n,
            order: order.into(),
        }
    }

    pub fn index_of(&self, id: i64) -> Option<usize> {
        self.objects.binary_search_by_key(&id, |o| o.id).ok()
    }

    pub fn get(&self, id: i64) -> Option<&PreparedObject> {
        self.index_of(id).map(|i| &self.objects[i])
    }

    pub fn of_type(&self, t: ObjectType) -> &[usize] {
        self.by_type.get(&t).map(Vec::as_slice).unwrap_or(&[])
    }
}

/// All scenes of a dataset, prepared once and shared by the builder and the metrics.
#[derive(Debug, Clone, Default)]
pub struct PreparedScenes {
    pub scenes: BTreeMap<String, PreparedScene>,
}

impl PreparedScenes {
    pub fn new(dataset: &Dataset) -> PreparedScenes {
        let list: Vec<(&String, &Scene)> = dataset.scenes.iter().collect();
        let prepared: Vec<PreparedScene> = list
            .par_iter()
            .map(|(_, s)| PreparedScene::new(s))
            .collect();
        PreparedScenes {
            scenes: prepared
                .into_iter()
                .map(|s| (s.map_name.clone(), s))
                .collect(),
        }
    }
}

/// The inspection zone of a target.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "policy", rename_all = "snake_case")]
pub enum Zone {
    CenterRadius {
        radius_m: f64,
        center_xy: [f64; 2],
    },
    ContourBuffer {
        radius_m: f64,
        contour_status: ContourStatus,
        /// The repaired footprint the membership rule measures against.
        contour: Vec<[f64; 2]>,
        /// geo's 20 m buffer of it (exterior rings), when zone geometry was requested.
        #[serde(skip_serializing_if = "Option::is_none")]
        buffer: Option<Vec<Vec<[f64; 2]>>>,
    },
}

/// One LG-UVI record (one line of `lguvi_{split}.jsonl`).
#[derive(Debug, Clone, Serialize)]
pub struct LguviRecord {
    pub episode_id: EpisodeId,
    pub map_name: String,
    pub object_id: i64,
    pub desc_id: i64,
    pub split: Split,
    pub object_type: ObjectType,
    pub target_xyz: [f64; 3],
    pub start_xyz: [f64; 3],
    pub candidate_pool: Vec<i64>,
    pub hard_distractors: Vec<i64>,
    pub zone: Zone,
    /// Index of the target in its prepared scene (not serialised: an in-memory shortcut).
    #[serde(skip)]
    pub target_index: usize,
}

/// Why an episode could not be built (the loader already guarantees the target exists, so
/// this only fires for datasets assembled by hand).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BuildError {
    #[error("episode {episode}: map `{map}` has no objects")]
    UnknownMap { episode: String, map: String },
    #[error("episode {episode}: object {object_id} not in map `{map}`")]
    MissingTarget {
        episode: String,
        map: String,
        object_id: i64,
    },
}

thread_local! {
    /// The hashed tail's running selection, kept per thread so that no episode allocates it.
    static TAIL: RefCell<Vec<(u64, i64)>> = const { RefCell::new(Vec::new()) };
}

/// Builds one episode's record.
pub fn build_record(
    scene: &PreparedScene,
    episode: &Episode,
    cfg: &BuildConfig,
    zone_geometry: bool,
) -> Result<LguviRecord, BuildError> {
    let id = &episode.id;
    let ti = scene
        .index_of(id.object_id)
        .ok_or_else(|| BuildError::MissingTarget {
            episode: id.to_string(),
            map: id.map_name.clone(),
            object_id: id.object_id,
        })?;
    let target = &scene.objects[ti];
    // Every same-type object but the target, the nearest `n_near` first by (distance, id).
    let want = cfg.pool_nearest.max(cfg.max_hard_distractors);
    let near = scene.neighbours(ti, want);
    let n_near = want.min(near.len());
    let hard_distractors: Vec<i64> = near
        .iter()
        .take(cfg.max_hard_distractors.min(n_near))
        .map(|&i| scene.objects[i].id)
        .collect();

    let mut pool = Vec::with_capacity(cfg.pool_cap);
    if cfg.pool_cap > 0 {
        pool.push(target.id);
    }
    let take_near = cfg
        .pool_nearest
        .min(n_near)
        .min(cfg.pool_cap.saturating_sub(1));
    pool.extend(near[..take_near].iter().map(|&i| scene.objects[i].id));
    let need = cfg.pool_cap.saturating_sub(pool.len());
    if need > 0 {
        // FNV-1a is a stream: hash the shared prefix `{seed}|{map}|{obj}|{desc}|` once, then
        // each candidate's id.
        let mut buf = [0u8; 20];
        let mut base = fnv1a64_continue(0xcbf2_9ce4_8422_2325, decimal_u64(cfg.seed, &mut buf));
        base = fnv1a64_continue(base, b"|");
        base = fnv1a64_continue(base, id.map_name.as_bytes());
        base = fnv1a64_continue(base, b"|");
        base = fnv1a64_continue(base, decimal(id.object_id, &mut buf));
        base = fnv1a64_continue(base, b"|");
        base = fnv1a64_continue(base, decimal(id.desc_id, &mut buf));
        base = fnv1a64_continue(base, b"|");
        // The `need` smallest (hash, id) of the rest, ascending: an insertion into a sorted
        // run, which most candidates leave at one comparison with its largest.
        TAIL.with_borrow_mut(|tail| {
            tail.clear();
            for &i in &near[take_near..] {
                let c = (
                    fnv1a64_continue(base, scene.digits[i].bytes()),
                    scene.objects[i].id,
                );
                if tail.len() == need {
                    if tail.last().is_some_and(|&last| c >= last) {
                        continue;
                    }
                    tail.pop();
                }
                let at = tail.partition_point(|&t| t < c);
                tail.insert(at, c);
            }
            pool.extend(tail.iter().map(|c| c.1));
        });
    }

    let zone = match &target.ring {
        None => Zone::CenterRadius {
            radius_m: cfg.zone_radius_m,
            center_xy: target.xy,
        },
        Some(ring) => Zone::ContourBuffer {
            radius_m: cfg.zone_radius_m,
            contour_status: target.contour_status.unwrap_or(ContourStatus::Valid),
            contour: ring.points.clone(),
            buffer: zone_geometry
                .then(|| scene.zone_buffer(ti, cfg.zone_radius_m))
                .flatten(),
        },
    };
    Ok(LguviRecord {
        episode_id: id.clone(),
        map_name: id.map_name.clone(),
        object_id: id.object_id,
        desc_id: id.desc_id,
        split: episode.split,
        object_type: target.object_type,
        target_xyz: episode.target_position,
        start_xyz: episode.start_pose().xyz,
        candidate_pool: pool,
        hard_distractors,
        zone,
        target_index: ti,
    })
}

/// The decimal digits of `v` (as `to_string` writes them), without allocating.
fn decimal_u64(v: u64, buf: &mut [u8; 20]) -> &[u8] {
    let mut n = v;
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    &buf[i..]
}

/// The decimal digits of `v` (as `to_string` writes them), without allocating: those of |v|
/// (at most 19), after a `-` when negative.
fn decimal(v: i64, buf: &mut [u8; 20]) -> &[u8] {
    let mut i = buf.len() - decimal_u64(v.unsigned_abs(), buf).len();
    if v < 0 {
        i -= 1;
        buf[i] = b'-';
    }
    &buf[i..]
}

/// Builds all episodes of a split, in split-file order, in parallel.
pub fn build_split(
    scenes: &PreparedScenes,
    episodes: &[Episode],
    cfg: &BuildConfig,
    zone_geometry: bool,
) -> Result<Vec<LguviRecord>, BuildError> {
    episodes
        .par_iter()
        .map(|ep| {
            let scene =
                scenes
                    .scenes
                    .get(&ep.id.map_name)
                    .ok_or_else(|| BuildError::UnknownMap {
                        episode: ep.id.to_string(),
                        map: ep.id.map_name.clone(),
                    })?;
            build_record(scene, ep, cfg, zone_geometry)
        })
        .collect()
}

/// How many records [`write_jsonl`] serialises in one piece of work (a few MB of JSON).
pub const RECORDS_PER_PART: usize = 1024;

/// Pieces of [`RECORDS_PER_PART`] records [`write_jsonl`] serialises as one batch (it holds two
/// batches at once).
const PARTS_AT_ONCE: usize = 4;

/// Writes `records` to `w`, one compact JSON line each (`lguvi_{split}.jsonl`), in order:
/// pieces of `per_part` records (0 counts as 1) are serialised in parallel, four
/// (`PARTS_AT_ONCE`) at a time, and each such batch is written once its pieces are done, while
/// the next batch is serialised; so the file's bytes are never held whole (two batches at
/// most), and the writes, most of whose time is the kernel's, run beside the serialisation.
/// The bytes are those of one record after another (`per_part` changes nothing but the work's
/// size); a batch's error is returned after the batches before it are written, as when they
/// were written one after another.
pub fn write_jsonl(
    w: &mut dyn std::io::Write,
    records: &[LguviRecord],
    per_part: usize,
) -> std::io::Result<()> {
    let per_part = per_part.max(1);
    let serialise = |batch: &[LguviRecord]| -> std::io::Result<Vec<Vec<u8>>> {
        batch
            .par_chunks(per_part)
            .map(|run| -> std::io::Result<Vec<u8>> {
                let mut bytes = Vec::with_capacity(run.len() * 4096);
                for r in run {
                    serde_json::to_writer(&mut bytes, r)?;
                    bytes.push(b'\n');
                }
                Ok(bytes)
            })
            .collect()
    };
    let mut batches = records.chunks(per_part.saturating_mul(PARTS_AT_ONCE));
    let mut ready = batches.next().map(serialise);
    while let Some(parts) = ready.take() {
        let parts = parts?;
        let next = batches.next();
        // The writer stays on this thread (`w` need not be `Send`); the next batch goes to the
        // pool.
        rayon::in_place_scope(|scope| -> std::io::Result<()> {
            if let Some(batch) = next {
                let slot = &mut ready;
                scope.spawn(move |_| *slot = Some(serialise(batch)));
            }
            for part in &parts {
                w.write_all(part)?;
            }
            Ok(())
        })?;
    }
    Ok(())
}

/// Contour repairs over all region objects of the dataset (reported by `build` and `stats`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ContourReport {
    /// type → status → count
    pub by_type: BTreeMap<String, BTreeMap<String, usize>>,
    pub repaired: usize,
    pub fallback_box: usize,
}

pub fn contour_report(scenes: &PreparedScenes) -> ContourReport {
    let mut rep = ContourReport::default();
    for s in scenes.scenes.values() {
        for o in &s.objects {
            if let Some(st) = o.contour_status {
                *rep.by_type
                    .entry(o.object_type.to_string())
                    .or_default()
                    .entry(st.as_str().to_string())
                    .or_default() += 1;
                match st {
                    ContourStatus::Repaired => rep.repaired += 1,
                    ContourStatus::FallbackBox => rep.fallback_box += 1,
                    ContourStatus::Valid => {}
                }
            }
        }
    }
    rep
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Pose, SceneObject};

    fn obj(id: i64, t: ObjectType, x: f64, y: f64) -> SceneObject {
        SceneObject {
            id,
            name: String::new(),
            object_type: t,
            position: [x, y, 1.0],
            dimension: [4.0, 2.0, 1.5],
            descriptions: vec![],
            contour: vec![
                [x - 2.0, y - 1.0],
                [x + 2.0, y - 1.0],
                [x + 2.0, y + 1.0],
                [x - 2.0, y + 1.0],
            ],
        }
    }

    fn episode(obj_id: i64) -> Episode {
        Episode {
            id: EpisodeId {
                map_name: "m".into(),
                object_id: obj_id,
                desc_id: 0,
            },
            split: Split::ValSeen,
            area: "birmingham".into(),
            block: "1".into(),
            instruction: String::new(),
            trajectory: vec![Pose {
                xyz: [0.0, 0.0, 50.0],
                yaw_rad: 0.0,
                pitch_rad: 0.0,
            }],
            marker_positions: vec![[0.0, 0.0, 0.0]],
            target_position: [0.0, 0.0, 1.0],
            total_score: 0.0,
            dist_marker_to_target: 0.0,
            dist_start_to_target: None,
            record_index: 0,
        }
    }

    #[test]
    fn pool_and_distractors_follow_the_definition() {
        // 40 cars on a line, 10 m apart, and one building that must never enter a car's pool.
        let mut objs: Vec<SceneObject> = (0..40)
            .map(|i| obj(i, ObjectType::Car, i as f64 * 10.0, 0.0))
            .collect();
        objs.push(obj(100, ObjectType::Building, 5.0, 5.0));
        let scene = PreparedScene::new(&Scene::new("m".into(), objs));
        let rec =
            build_record(&scene, &episode(20), &BuildConfig::default(), false).expect("builds");
        // Nearest by distance then id: 19, 21 (10 m), 18, 22 (20 m), ...
        assert_eq!(&rec.hard_distractors[..4], &[19, 21, 18, 22]);
        assert_eq!(rec.hard_distractors.len(), 15);
        assert_eq!(rec.candidate_pool.len(), 32);
        assert_eq!(rec.candidate_pool[0], 20);
        assert_eq!(&rec.candidate_pool[1..16], rec.hard_distractors.as_slice());
        assert!(!rec.candidate_pool.contains(&100));
        let mut uniq = rec.candidate_pool.clone();
        uniq.sort();
        uniq.dedup();
        assert_eq!(uniq.len(), 32);
        // Another seed changes only the hashed tail.
        let other = build_record(
            &scene,
            &episode(20),
            &BuildConfig {
                seed: 9,
                ..BuildConfig::default()
            },
            false,
        )
        .expect("builds");
        assert_eq!(other.candidate_pool[..16], rec.candidate_pool[..16]);
        assert_ne!(other.candidate_pool[16..], rec.candidate_pool[16..]);
    }

    #[test]
    fn decimal_digits_match_to_string() {
        let mut buf = [0u8; 20];
        for v in [0i64, 7, 10, 12345, -3, i64::MAX, i64::MIN] {
            assert_eq!(decimal(v, &mut buf), v.to_string().as_bytes());
        }
    }

    #[test]
    fn small_maps_give_small_pools() {
        let objs = vec![
            obj(1, ObjectType::Car, 0.0, 0.0),
            obj(2, ObjectType::Car, 3.0, 0.0),
        ];
        let scene = PreparedScene::new(&Scene::new("m".into(), objs));
        let rec =
            build_record(&scene, &episode(1), &BuildConfig::default(), false).expect("builds");
        assert_eq!(rec.candidate_pool, vec![1, 2]);
        assert_eq!(rec.hard_distractors, vec![2]);
        assert!(matches!(rec.zone, Zone::CenterRadius { .. }));
        assert_eq!(
            build_record(&scene, &episode(7), &BuildConfig::default(), false).err(),
            Some(BuildError::MissingTarget {
                episode: "('m', 7, 0)".into(),
                map: "m".into(),
                object_id: 7
            })
        );
    }

    /// The buffer kept per object is the one made afresh, at the radius kept and at any other.
    #[test]
    fn a_kept_zone_buffer_is_the_one_made_afresh() {
        let objs: Vec<SceneObject> = (0..3)
            .map(|i| obj(i, ObjectType::Building, i as f64 * 30.0, 4.0 * i as f64))
            .collect();
        let scene = PreparedScene::new(&Scene::new("m".into(), objs));
        let buffer_of = |rec: &LguviRecord| match &rec.zone {
            Zone::ContourBuffer { buffer, .. } => buffer.clone(),
            Zone::CenterRadius { .. } => None,
        };
        for radius in [20.0, 20.0, 35.0, 20.0, 7.5] {
            let cfg = BuildConfig {
                zone_radius_m: radius,
                ..BuildConfig::default()
            };
            for id in 0..3 {
                let rec = build_record(&scene, &episode(id), &cfg, true).expect("builds");
                let ring = scene.objects[rec.target_index]
                    .ring
                    .as_ref()
                    .expect("a region");
                let fresh = buffer_rings(ring, radius);
                assert!(!fresh.is_empty());
                assert_eq!(buffer_of(&rec), Some(fresh), "object {id} at {radius} m");
                // The first radius asked (20 m) is the one kept.
                let kept = scene.buffers[rec.target_index].get().expect("kept");
                assert_eq!(kept.0, 20.0_f64.to_bits());
                let without = build_record(&scene, &episode(id), &cfg, false).expect("builds");
                assert_eq!(buffer_of(&without), None);
            }
        }
    }

    /// Any piece size gives the bytes of one record after another.
    #[test]
    fn jsonl_pieces_change_nothing_but_the_work() {
        let objs: Vec<SceneObject> = (0..40)
            .map(|i| {
                let t = if i % 3 == 0 {
                    ObjectType::Building
                } else {
                    ObjectType::Car
                };
                obj(i, t, i as f64 * 10.0, (i % 7) as f64)
            })
            .collect();
        let scene = PreparedScene::new(&Scene::new("m".into(), objs));
        let records: Vec<LguviRecord> = (0..40)
            .map(|id| build_record(&scene, &episode(id), &BuildConfig::default(), true))
            .collect::<Result<_, _>>()
            .expect("builds");
        let mut one_by_one = Vec::new();
        for r in &records {
            serde_json::to_writer(&mut one_by_one, r).expect("serialises");
            one_by_one.push(b'\n');
        }
        for per_part in [0, 1, 2, 3, 5, 39, 40, RECORDS_PER_PART] {
            let mut out = Vec::new();
            write_jsonl(&mut out, &records, per_part).expect("writes");
            assert_eq!(out, one_by_one, "{per_part} records a piece");
        }
        // A writer that fails part-way (a full disk): the error comes back, after the bytes
        // before it, whatever batch is being serialised beside the write.
        struct Full {
            got: Vec<u8>,
            room: usize,
        }
        impl std::io::Write for Full {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                if self.got.len() + b.len() > self.room {
                    return Err(std::io::Error::other("no space left"));
                }
                self.got.extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        for room in [0, 1, one_by_one.len() / 3, one_by_one.len() - 1] {
            let mut w = Full {
                got: Vec::new(),
                room,
            };
            let e = write_jsonl(&mut w, &records, 1).expect_err("a full writer fails");
            assert_eq!(e.to_string(), "no space left");
            // Every record that fitted was written, in order (one record a piece, and `Full`
            // takes a piece whole or not at all).
            let mut end = 0;
            for r in &records {
                let n = serde_json::to_vec(r).expect("serialises").len() + 1;
                if end + n > room {
                    break;
                }
                end += n;
            }
            assert_eq!(w.got, one_by_one[..end], "room {room}");
        }
    }
}
