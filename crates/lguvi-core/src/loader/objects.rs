//! `cityrefer/objects.json` and `cityrefer/processed_descriptions.json`: `{ map: { "<id>": … } }`.

use std::collections::BTreeMap;
use std::collections::btree_map::Entry;
use std::ops::Range;

use rayon::prelude::*;
use serde::Deserialize;

use super::records::{
    BadRecordPolicy, Coord, FileData, LoadError, Problem, parse_object_record, parse_record,
    report, xyz,
};
use crate::jsonscan;
use crate::model::{ObjectType, ProcessedDescription, RecordIssue, Scene, SceneObject};

pub(super) struct Objects {
    pub scenes: BTreeMap<String, Scene>,
    pub issues: Vec<RecordIssue>,
}

pub(super) struct Processed {
    pub entries: BTreeMap<String, BTreeMap<i64, Vec<ProcessedDescription>>>,
    pub issues: Vec<RecordIssue>,
}

/// One `"<id>": value` entry of a two-level keyed file.
struct Keyed {
    map: String,
    key: String,
    range: Range<usize>,
}

impl Keyed {
    fn label(&self) -> String {
        format!("{}/{}", self.map, self.key)
    }
}

/// Splits `{ map: { key: value } }` into its entries, in file order.
fn split_two_levels(file: &FileData) -> Result<(Vec<String>, Vec<Keyed>), LoadError> {
    let scan_err = |error| LoadError::Scan {
        file: file.display.clone(),
        error,
    };
    let maps = jsonscan::split_object(&file.bytes).map_err(scan_err)?;
    let mut names = Vec::with_capacity(maps.len());
    let mut out = Vec::new();
    for (map_index, (map, range)) in maps.into_iter().enumerate() {
        let inner = file.bytes.get(range.clone()).unwrap_or_default();
        let entries = jsonscan::split_object(inner).map_err(|e| {
            // Offsets are relative to the map's value; the element is the map's index.
            let mut e = e.shifted(range.start);
            if e.element.is_none() || matches!(e.kind, jsonscan::ScanErrorKind::NotAnObject { .. })
            {
                e.element = Some(map_index);
            }
            scan_err(e)
        })?;
        for (key, r) in entries {
            out.push(Keyed {
                map: map.clone(),
                key,
                range: r.start + range.start..r.end + range.start,
            });
        }
        names.push(map);
    }
    Ok((names, out))
}

#[derive(Deserialize)]
#[serde(expecting = "an object record (a JSON object)")]
struct RawObject {
    map_name: String,
    id: i64,
    #[serde(default)]
    name: Option<String>,
    object_type: String,
    position: Vec<Coord>,
    dimension: Vec<Coord>,
    descriptions: Vec<String>,
    contour: Vec<Vec<Coord>>,
}

/// An object id key, written as the integer itself: `"01"`, `"13 "` or `"+5"` used to be read as
/// 1, 13 and 5, so two spellings could name one object.
fn strict_id(key: &str) -> Result<i64, ()> {
    match key.parse::<i64>() {
        Ok(id) if id.to_string() == key => Ok(id),
        _ => Err(()),
    }
}

fn parse_object(bytes: &[u8], k: &Keyed) -> Result<SceneObject, Problem> {
    let raw_bytes = bytes.get(k.range.clone()).unwrap_or_default();
    let text = jsonscan::sanitize(raw_bytes).map_err(|b| {
        Problem::new(
            b.field,
            format!(
                "invalid UTF-8 at byte {} of the file",
                k.range.start + b.offset
            ),
        )
    })?;
    let raw: RawObject = parse_object_record(&text)?;
    if raw.map_name != k.map {
        return Err(Problem::new(
            "map_name",
            format!(
                "map_name `{}` does not match its key `{}`",
                raw.map_name, k.map
            ),
        ));
    }
    if crate::maps::meta(&k.map).is_none() {
        return Err(Problem::new(
            "map_name",
            format!("unknown map `{}` (not one of the CityNav maps)", k.map),
        ));
    }
    match strict_id(&k.key) {
        Ok(id) if id == raw.id => {}
        Ok(_) => {
            return Err(Problem::new(
                "id",
                format!("id {} does not match its key `{}`", raw.id, k.key),
            ));
        }
        Err(()) => {
            return Err(Problem::new(
                "id",
                format!(
                    "key `{}` is not an integer object id written plainly (no spaces, sign or leading zeros)",
                    k.key
                ),
            ));
        }
    }
    let object_type = ObjectType::parse(&raw.object_type).ok_or_else(|| {
        Problem::new(
            "object_type",
            format!(
                "unknown object type `{}` (expected Building, Car, Ground or Parking)",
                raw.object_type
            ),
        )
    })?;
    let position = xyz(&raw.position, || "position".into())?;
    let dimension = xyz(&raw.dimension, || "dimension".into())?;
    if let Some(i) = dimension.iter().position(|d| *d < 0.0) {
        return Err(Problem::new(
            format!("dimension[{i}]"),
            format!("{} is negative (a size)", dimension[i]),
        ));
    }
    if raw.contour.len() > crate::geometry::MAX_CONTOUR_VERTICES {
        return Err(Problem::new(
            "contour",
            format!(
                "{} vertices, over the cap of {} per contour",
                raw.contour.len(),
                crate::geometry::MAX_CONTOUR_VERTICES
            ),
        ));
    }
    let mut contour = Vec::with_capacity(raw.contour.len());
    for (i, p) in raw.contour.iter().enumerate() {
        match p.as_slice() {
            [x, y] => contour.push([x.0, y.0]),
            _ => {
                return Err(Problem::new(
                    format!("contour[{i}]"),
                    format!("expected 2 numbers [x, y], got {}", p.len()),
                ));
            }
        }
    }
    Ok(SceneObject {
        id: raw.id,
        name: raw.name.unwrap_or_default(),
        object_type,
        position,
        dimension,
        descriptions: raw.descriptions,
        contour,
    })
}

fn issue(file: &FileData, index: usize, k: &Keyed, p: Problem) -> RecordIssue {
    RecordIssue {
        file: file.display.clone(),
        index,
        key: Some(k.label()),
        field: p.field,
        reason: p.reason,
    }
}

/// Loads `objects.json`. Record index = entry order over the whole file; key = `map/id`.
pub(super) fn load_objects(file: &FileData, policy: BadRecordPolicy) -> Result<Objects, LoadError> {
    let (names, entries) = split_two_levels(file)?;
    let parsed: Vec<Result<SceneObject, Problem>> = entries
        .par_iter()
        .map(|k| parse_object(&file.bytes, k))
        .collect();
    let mut by_map: BTreeMap<String, BTreeMap<i64, (usize, SceneObject)>> =
        names.into_iter().map(|n| (n, BTreeMap::new())).collect();
    let mut issues = Vec::new();
    for (index, (k, result)) in entries.iter().zip(parsed).enumerate() {
        let obj = match result {
            Ok(o) => o,
            Err(p) => {
                report(policy, &mut issues, issue(file, index, k, p))?;
                continue;
            }
        };
        let scene = by_map.entry(k.map.clone()).or_default();
        match scene.entry(obj.id) {
            Entry::Occupied(first) => {
                let p = Problem::new(
                    "id",
                    format!(
                        "duplicate object id {}, first at record {}",
                        obj.id,
                        first.get().0
                    ),
                );
                report(policy, &mut issues, issue(file, index, k, p))?;
            }
            Entry::Vacant(v) => {
                v.insert((index, obj));
            }
        }
    }
    let scenes = by_map
        .into_iter()
        .map(|(map, objs)| {
            let objects = objs.into_values().map(|(_, o)| o).collect();
            (map.clone(), Scene::new(map, objects))
        })
        .collect();
    Ok(Objects { scenes, issues })
}

/// Loads `processed_descriptions.json`. Index = entry order over the file; key = `map/id`.
pub(super) fn load_processed(
    file: &FileData,
    policy: BadRecordPolicy,
) -> Result<Processed, LoadError> {
    let (names, entries) = split_two_levels(file)?;
    let parsed: Vec<Result<(i64, Vec<ProcessedDescription>), Problem>> = entries
        .par_iter()
        .map(|k| {
            let raw_bytes = file.bytes.get(k.range.clone()).unwrap_or_default();
            let text = jsonscan::sanitize(raw_bytes).map_err(|b| {
                Problem::new(
                    b.field,
                    format!(
                        "invalid UTF-8 at byte {} of the file",
                        k.range.start + b.offset
                    ),
                )
            })?;
            let id = strict_id(&k.key).map_err(|_| {
                Problem::new(".", format!("key `{}` is not an integer object id", k.key))
            })?;
            let v: Vec<ProcessedDescription> = parse_record(&text)?;
            Ok((id, v))
        })
        .collect();
    let mut out: BTreeMap<String, BTreeMap<i64, (usize, Vec<ProcessedDescription>)>> =
        names.into_iter().map(|n| (n, BTreeMap::new())).collect();
    let mut issues = Vec::new();
    for (index, (k, result)) in entries.iter().zip(parsed).enumerate() {
        match result {
            Err(p) => report(policy, &mut issues, issue(file, index, k, p))?,
            Ok((id, v)) => match out.entry(k.map.clone()).or_default().entry(id) {
                Entry::Occupied(first) => {
                    let p = Problem::new(
                        ".",
                        format!(
                            "duplicate entry for object {id}, first at record {}",
                            first.get().0
                        ),
                    );
                    report(policy, &mut issues, issue(file, index, k, p))?;
                }
                Entry::Vacant(slot) => {
                    slot.insert((index, v));
                }
            },
        }
    }
    let entries = out
        .into_iter()
        .map(|(m, objs)| (m, objs.into_iter().map(|(id, (_, v))| (id, v)).collect()))
        .collect();
    Ok(Processed { entries, issues })
}
