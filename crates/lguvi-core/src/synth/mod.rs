//! The embedded synthetic dataset (SPEC §2.2): a deterministic generator that writes CityNav /
//! CityRefer files in exactly the real layout (SPEC §2.1), so every loader and command runs on
//! the same path as real data.
//!
//! - Maps: CityNav's 34 annotated maps with their real bounds and ground levels; train_seen and
//!   val_seen episodes on the 24 seen maps, val_unseen and test_unseen on their own maps.
//! - Objects ([`layout`]): buildings in clusters of similar ones (rectangles and L-shapes, ~25%
//!   with landmark names), parking lots with rows of cars, rows of cars along streets, irregular
//!   ground regions; sizes from the real CityRefer box sizes ([`sizes`]); no overlaps except
//!   cars inside their lot. Counts depend on the map's area, not on the scale.
//! - Attributes and appearance vectors ([`appearance`]), descriptions ([`text`]).
//! - Episodes ([`episodes`]): `round(scale × paper size)` per split survive CityNav's marker
//!   filter, plus ~3% records it drops; type mix of the paper's Table 1; human flights
//!   ([`teacher`]) whose markers land within 20 m of the target in 89% of kept episodes.
//!
//! Files: `cityrefer/objects.json`, `cityrefer/processed_descriptions.json`,
//! `citynav/citynav_{split}.json`, `lguvi_synth/object_appearance.json`,
//! `lguvi_synth/manifest.json`:
//! ```text
//! {"generator": "lguvi-synth/1", "seed": u64, "scale": f64, "appearance_dim": 32, "maps": 34,
//!  "objects": {"Building": n, "Car": n, "Ground": n, "Parking": n},
//!  "records": {"train_seen": n, "val_seen": n, "val_unseen": n, "test_unseen": n},
//!  "episodes_after_marker_filter": {split: n, ...}}
//! ```
//! Every random draw comes from `Rng::derive(seed, stream)` with a stream named after the map,
//! split or episode, so output never depends on the thread count.

pub mod appearance;
mod cars;
pub mod episodes;
pub mod layout;
pub mod names;
pub mod output;
mod phrases;
pub mod sizes;
pub mod teacher;
pub mod text;

#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;

use crate::maps;
use crate::model::{ObjectType, Split};
use crate::rng::Rng;
use crate::source::{MemSource, paths, write_atomic};

pub use appearance::APPEARANCE_DIM;
use episodes::EpSpec;
use layout::MapLayout;
use output::*;
use teacher::Flight;
use text::{Desc, MapText};

pub const DEFAULT_SEED: u64 = 0;
pub const DEFAULT_SCALE: f64 = 0.1;
pub const GENERATOR_VERSION: &str = "lguvi-synth/1";

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthConfig {
    pub seed: u64,
    pub scale: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seed: DEFAULT_SEED,
            scale: DEFAULT_SCALE,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("--embedded-scale must be > 0 and at most 10 (got {0})")]
    BadScale(f64),
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// Share of records whose `block` is written as an int (the rest as a string).
const BLOCK_INT_SHARE: f64 = 0.2;
/// Share of records whose trajectory uses the `[x,y,z,dx,dy,dz]` form.
const SIX_TUPLE_SHARE: f64 = 0.1;
/// Share of records whose `descriptions[0]` differs slightly from the CityRefer text.
const TEXT_VARIANT_SHARE: f64 = 0.01;
/// Share of records with a preceding waypoint in `target_positions`.
const WAYPOINT_SHARE: f64 = 0.15;

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn position(lay: &MapLayout, id: usize) -> [f64; 3] {
    let o = &lay.objects[id];
    let c = o.centre();
    [
        round3(c[0]),
        round3(c[1]),
        round3(lay.meta.ground_level_m + o.height / 2.0),
    ]
}

fn dimension(lay: &MapLayout, id: usize) -> [f64; 3] {
    let b = lay.objects[id].aabb;
    [
        round3(b[2] - b[0]),
        round3(b[3] - b[1]),
        round3(lay.objects[id].height),
    ]
}

/// What one planned episode became.
struct EpOut {
    desc: Desc,
    flight: Flight,
    block_int: bool,
    six: bool,
    variant: Option<String>,
    waypoint: Option<usize>,
}

fn make_episode(seed: u64, e: &EpSpec, lay: &MapLayout, text: &MapText<'_>) -> EpOut {
    let key = format!("{}/{}/{}/{}", e.split.as_str(), lay.map, e.obj, e.desc_id);
    let desc = text.describe(
        e.obj,
        e.no_category,
        &mut Rng::derive(seed, &format!("desc/{key}")),
    );
    let flight = teacher::fly(
        &lay.meta,
        position(lay, e.obj),
        e.class,
        &mut Rng::derive(seed, &format!("teacher/{key}")),
    );
    let mut rng = Rng::derive(seed, &format!("record/{key}"));
    let block_int = rng.bernoulli(BLOCK_INT_SHARE) && lay.block.parse::<i64>().is_ok();
    let six = rng.bernoulli(SIX_TUPLE_SHARE);
    let variant = rng
        .bernoulli(TEXT_VARIANT_SHARE)
        .then(|| text::variant(&desc.text, &mut rng));
    let waypoint = desc.reference.filter(|_| rng.bernoulli(WAYPOINT_SHARE));
    EpOut {
        desc,
        flight,
        block_int,
        six,
        variant,
        waypoint,
    }
}

fn ser_err(path: &str, e: serde_json::Error) -> SynthError {
    SynthError::Io {
        path: path.to_string(),
        source: std::io::Error::other(e),
    }
}

/// All files of the dataset, keyed by relative path (`crate::source::paths`), as a
/// `MemSource` labelled `embedded(seed=S, scale=X)`.
pub fn generate(cfg: &SynthConfig) -> Result<MemSource, SynthError> {
    let scale = cfg.scale;
    if !(scale.is_finite() && scale > 0.0 && scale <= 10.0) {
        return Err(SynthError::BadScale(scale));
    }
    let seed = cfg.seed;
    let annotated: Vec<(&str, &crate::model::MapMeta)> = maps::map_meta()
        .iter()
        .filter(|(name, _)| maps::scene_split(name).is_some())
        .map(|(n, m)| (n.as_str(), m))
        .collect();
    let mut layouts: Vec<MapLayout> = annotated
        .par_iter()
        .map(|(n, m)| layout::build(seed, n, m))
        .collect();
    assign_sizes(&mut layouts);
    let texts: Vec<MapText<'_>> = layouts.par_iter().map(MapText::new).collect();
    let index: BTreeMap<&str, usize> = layouts
        .iter()
        .enumerate()
        .map(|(i, l)| (l.map.as_str(), i))
        .collect();

    let mut plans: Vec<Vec<EpSpec>> = Split::ALL
        .iter()
        .map(|&sp| {
            let maps: Vec<usize> = maps::maps_for_split(sp)
                .iter()
                .filter_map(|m| index.get(m).copied())
                .collect();
            episodes::plan_split(seed, sp, scale, &layouts, &maps)
        })
        .collect();
    // Description ids: one per episode of an object, over all splits in file order.
    let mut n_desc: Vec<Vec<usize>> = layouts.iter().map(|l| vec![0; l.objects.len()]).collect();
    for e in plans.iter_mut().flatten() {
        e.desc_id = n_desc[e.map][e.obj];
        n_desc[e.map][e.obj] += 1;
    }
    let outs: Vec<Vec<EpOut>> = plans
        .iter()
        .map(|p| {
            p.par_iter()
                .map(|e| make_episode(seed, e, &layouts[e.map], &texts[e.map]))
                .collect()
        })
        .collect();

    // Descriptions of every object: the episodes' ones, or one of its own when never a target.
    let mut descs: Vec<Vec<Vec<Option<&Desc>>>> = n_desc
        .iter()
        .map(|v| v.iter().map(|&n| vec![None; n]).collect())
        .collect();
    for (e, o) in plans.iter().flatten().zip(outs.iter().flatten()) {
        descs[e.map][e.obj][e.desc_id] = Some(&o.desc);
    }
    let own: Vec<Vec<Option<Desc>>> = layouts
        .par_iter()
        .enumerate()
        .map(|(m, lay)| {
            (0..lay.objects.len())
                .map(|i| {
                    (n_desc[m][i] == 0).then(|| {
                        let mut rng = Rng::derive(seed, &format!("desc/object/{}/{i}", lay.map));
                        let no_cat = rng.bernoulli(episodes::NO_CATEGORY_SHARE);
                        texts[m].describe(i, no_cat, &mut rng)
                    })
                })
                .collect()
        })
        .collect();
    for (m, per) in own.iter().enumerate() {
        for (i, d) in per.iter().enumerate() {
            if let Some(d) = d {
                descs[m][i] = vec![Some(d)];
            }
        }
    }
    let descs: Vec<Vec<Vec<&Desc>>> = descs
        .into_iter()
        .map(|per| {
            per.into_iter()
                .map(|v| v.into_iter().flatten().collect())
                .collect()
        })
        .collect();

    let mut files: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    files.insert(paths::OBJECTS.to_string(), objects_json(&layouts, &descs)?);
    files.insert(
        paths::PROCESSED_DESCRIPTIONS.to_string(),
        processed_json(&layouts, &descs)?,
    );
    files.insert(
        paths::APPEARANCE.to_string(),
        appearance_json(seed, &layouts)?,
    );
    let split_files: Vec<(String, Result<Vec<u8>, SynthError>)> = Split::ALL
        .par_iter()
        .enumerate()
        .map(|(si, &sp)| {
            let path = paths::split_file(sp);
            let bytes = split_json(&path, sp, &plans[si], &outs[si], &layouts, &descs);
            (path, bytes)
        })
        .collect();
    for (path, bytes) in split_files {
        files.insert(path, bytes?);
    }
    let manifest = ManifestOut {
        generator: GENERATOR_VERSION,
        seed,
        scale,
        appearance_dim: APPEARANCE_DIM,
        maps: layouts.len(),
        objects: Ordered(
            ObjectType::ALL
                .iter()
                .map(|&k| {
                    (
                        k.as_str().to_string(),
                        layouts.iter().map(|l| l.count(k)).sum(),
                    )
                })
                .collect(),
        ),
        records: Ordered(
            Split::ALL
                .iter()
                .zip(&outs)
                .map(|(s, o)| (s.as_str().to_string(), o.len()))
                .collect(),
        ),
        episodes_after_marker_filter: Ordered(
            Split::ALL
                .iter()
                .zip(&outs)
                .map(|(s, o)| {
                    (
                        s.as_str().to_string(),
                        o.iter()
                            .filter(|x| x.flight.dist_marker_to_target <= 30.0)
                            .count(),
                    )
                })
                .collect(),
        ),
    };
    files.insert(
        paths::SYNTH_MANIFEST.to_string(),
        serde_json::to_vec(&manifest).map_err(|e| ser_err(paths::SYNTH_MANIFEST, e))?,
    );
    Ok(MemSource {
        files,
        label: format!("embedded(seed={seed}, scale={scale})"),
    })
}

/// Writes `generate()`'s files under `dir` (each atomically).
pub fn write_to_dir(cfg: &SynthConfig, dir: &Path) -> Result<MemSource, SynthError> {
    let src = generate(cfg)?;
    for (rel, bytes) in &src.files {
        let path = dir.join(rel);
        write_atomic(&path, bytes).map_err(|source| SynthError::Io {
            path: path.display().to_string(),
            source,
        })?;
    }
    Ok(src)
}

/// Adds the `size` attribute: the tercile of footprint area among all objects of the type.
fn assign_sizes(layouts: &mut [MapLayout]) {
    for kind in ObjectType::ALL {
        let areas: Vec<f64> = layouts
            .iter()
            .flat_map(|l| l.objects.iter())
            .filter(|o| o.kind == kind)
            .map(|o| o.area)
            .collect();
        let t = appearance::Terciles::from_values(areas);
        for o in layouts
            .iter_mut()
            .flat_map(|l| l.objects.iter_mut())
            .filter(|o| o.kind == kind)
        {
            o.attrs.insert("size", t.class(o.area));
        }
    }
}

fn objects_json(layouts: &[MapLayout], descs: &[Vec<Vec<&Desc>>]) -> Result<Vec<u8>, SynthError> {
    let by_map: BTreeMap<&str, Ordered<ObjectOut<'_>>> = layouts
        .iter()
        .zip(descs)
        .map(|(lay, d)| {
            let objs = (0..lay.objects.len())
                .map(|i| {
                    let o = &lay.objects[i];
                    let out = ObjectOut {
                        map_name: &lay.map,
                        id: i as i64,
                        name: &o.name,
                        object_type: o.kind.as_str(),
                        position: position(lay, i),
                        dimension: dimension(lay, i),
                        descriptions: d[i].iter().map(|x| x.text.as_str()).collect(),
                        contour: &o.poly,
                    };
                    (i.to_string(), out)
                })
                .collect();
            (lay.map.as_str(), Ordered(objs))
        })
        .collect();
    serde_json::to_vec(&by_map).map_err(|e| ser_err(paths::OBJECTS, e))
}

fn processed_json(layouts: &[MapLayout], descs: &[Vec<Vec<&Desc>>]) -> Result<Vec<u8>, SynthError> {
    let by_map: BTreeMap<&str, Ordered<Vec<ProcessedOut<'_>>>> = layouts
        .iter()
        .zip(descs)
        .map(|(lay, d)| {
            let objs = d
                .iter()
                .enumerate()
                .map(|(i, list)| {
                    let v = list
                        .iter()
                        .map(|x| ProcessedOut {
                            target: &x.target,
                            landmarks: &x.landmarks,
                            surroundings: &x.surroundings,
                        })
                        .collect();
                    (i.to_string(), v)
                })
                .collect();
            (lay.map.as_str(), Ordered(objs))
        })
        .collect();
    serde_json::to_vec(&by_map).map_err(|e| ser_err(paths::PROCESSED_DESCRIPTIONS, e))
}

fn appearance_json(seed: u64, layouts: &[MapLayout]) -> Result<Vec<u8>, SynthError> {
    let vectors: Vec<Vec<Vec<f32>>> = layouts
        .par_iter()
        .map(|lay| {
            let mut dirs = appearance::Directions::new(seed);
            lay.objects
                .iter()
                .enumerate()
                .map(|(i, o)| {
                    let mut rng = Rng::derive(seed, &format!("appearance/{}/{i}", lay.map));
                    dirs.appearance(o.kind, &o.attrs, &mut rng)
                })
                .collect()
        })
        .collect();
    let by_map: BTreeMap<&str, Ordered<AppearanceOut<'_>>> = layouts
        .iter()
        .zip(&vectors)
        .map(|(lay, v)| {
            let objs = lay
                .objects
                .iter()
                .zip(v)
                .enumerate()
                .map(|(i, (o, a))| {
                    (
                        i.to_string(),
                        AppearanceOut {
                            attributes: &o.attrs,
                            appearance: a,
                        },
                    )
                })
                .collect();
            (lay.map.as_str(), Ordered(objs))
        })
        .collect();
    serde_json::to_vec(&by_map).map_err(|e| ser_err(paths::APPEARANCE, e))
}

fn split_json(
    path: &str,
    split: Split,
    plan: &[EpSpec],
    outs: &[EpOut],
    layouts: &[MapLayout],
    descs: &[Vec<Vec<&Desc>>],
) -> Result<Vec<u8>, SynthError> {
    let records: Vec<RecordOut<'_>> = plan
        .iter()
        .zip(outs)
        .map(|(e, o)| {
            let lay = &layouts[e.map];
            let text = o
                .variant
                .as_deref()
                .unwrap_or(descs[e.map][e.obj][e.desc_id].text.as_str());
            let mut target_positions = Vec::with_capacity(2);
            if let Some(w) = o.waypoint {
                target_positions.push(position(lay, w));
            }
            target_positions.push(position(lay, e.obj));
            RecordOut {
                area: &lay.area_name,
                block: match lay.block.parse::<i64>() {
                    Ok(b) if o.block_int => BlockOut::Int(b),
                    _ => BlockOut::Str(&lay.block),
                },
                object_ids: [e.obj as i64],
                ann_ids: [e.desc_id as i64],
                descriptions: [text],
                trajectory: if o.six {
                    TrajectoryOut::Six(o.flight.poses.iter().map(teacher::six_tuple).collect())
                } else {
                    TrajectoryOut::Five(&o.flight.poses)
                },
                marker_positions: [o.flight.marker],
                target_positions,
                total_score: o.flight.total_score,
                dist_marker_to_target: o.flight.dist_marker_to_target,
                split: split.as_str(),
                dist_start_to_target: o.flight.dist_start_to_target,
            }
        })
        .collect();
    serde_json::to_vec(&records).map_err(|e| ser_err(path, e))
}
