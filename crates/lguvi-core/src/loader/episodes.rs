//! `citynav/citynav_{split}.json`: `[ EpisodeRecord, … ]`.

use std::collections::BTreeMap;
use std::collections::HashMap;

use rayon::prelude::*;
use serde::Deserialize;

use super::raw::RawEpisode;
use super::records::{
    Coords, FileData, FirstString, LoadError, LoadOptions, Problem, parse_object_record, report,
    xyz_of,
};
use crate::jsonscan;
use crate::maps;
use crate::model::{Episode, EpisodeId, Pose, RecordIssue, Scene, Split, SplitEpisodes};

/// The record's key, best effort, for records that fail to parse: any of the four fields may
/// be missing or of the wrong type.
#[derive(Deserialize, Default)]
#[serde(default)]
struct KeyProbe {
    area: serde_json::Value,
    block: serde_json::Value,
    object_ids: serde_json::Value,
    ann_ids: serde_json::Value,
}

fn probe_key(text: &str) -> Option<String> {
    let p: KeyProbe = serde_json::from_str(text).ok()?;
    let area = p.area.as_str()?;
    let block = match &p.block {
        serde_json::Value::String(s) => {
            let s = s.trim();
            s.strip_prefix("block_").unwrap_or(s).to_string()
        }
        serde_json::Value::Number(n) => n.as_i64()?.to_string(),
        _ => return None,
    };
    let object_id = p.object_ids.get(0)?.as_i64()?;
    let desc_id = p.ann_ids.get(0)?.as_i64()?;
    Some(
        EpisodeId {
            map_name: format!("{area}_block_{block}"),
            object_id,
            desc_id,
        }
        .to_string(),
    )
}

/// A failed record: the problem and the key when it could be made out.
struct Failed {
    key: Option<String>,
    problem: Problem,
}

struct Ctx<'a> {
    file: &'a FileData,
    split: Split,
    scenes: &'a BTreeMap<String, Scene>,
    opts: &'a LoadOptions,
}

fn pose(p: &Coords<6>, i: usize) -> Result<Pose, Problem> {
    match p.get() {
        Some(&[x, y, z, yaw, pitch]) => Ok(Pose {
            xyz: [x, y, z],
            yaw_rad: yaw,
            pitch_rad: pitch,
        }),
        Some(&[x, y, z, dx, dy, dz]) => Ok(Pose {
            xyz: [x, y, z],
            yaw_rad: dy.atan2(dx),
            pitch_rad: dz.atan2(dx.hypot(dy)),
        }),
        _ => Err(Problem::new(
            format!("trajectory[{i}]"),
            format!(
                "pose has {} numbers, expected 5 [x, y, z, yaw, pitch] or 6 [x, y, z, dx, dy, dz]",
                p.len
            ),
        )),
    }
}

fn points(v: &[Coords<3>], name: &str) -> Result<Vec<[f64; 3]>, Problem> {
    if v.is_empty() {
        return Err(Problem::new(name, "must not be empty"));
    }
    v.iter()
        .enumerate()
        .map(|(i, p)| xyz_of(p, || format!("{name}[{i}]")))
        .collect()
}

/// The episode's instruction: the record's `descriptions[0]`, or (legacy CityNav behaviour)
/// objects.json's `descriptions[desc_id]` of the target object.
fn instruction(
    ctx: &Ctx<'_>,
    descriptions: Option<FirstString>,
    object: &crate::model::SceneObject,
    (object_id, desc_id): (i64, i64),
) -> Result<String, Problem> {
    if ctx.opts.legacy_instruction {
        let text = usize::try_from(desc_id)
            .ok()
            .and_then(|d| object.descriptions.get(d));
        return match text {
            Some(t) => Ok(t.clone()),
            None => Err(Problem::new(
                "ann_ids[0]",
                format!(
                    "description id {desc_id} out of range: object {object_id} has {} \
                     descriptions in objects.json",
                    object.descriptions.len()
                ),
            )),
        };
    }
    match descriptions {
        None => Err(Problem::new("descriptions", "missing field")),
        Some(FirstString(None)) => Err(Problem::new("descriptions", "must not be empty")),
        Some(FirstString(Some(first))) => Ok(first),
    }
}

/// A record the fast path left: sanitized, then parsed by serde (which names the field of an
/// error).
fn parse_slow(raw_bytes: &[u8], offset: usize) -> Result<RawEpisode, Failed> {
    let text = match jsonscan::sanitize(raw_bytes) {
        Ok(t) => t,
        Err(b) => {
            let lossy = String::from_utf8_lossy(raw_bytes);
            return Err(Failed {
                key: probe_key(&lossy),
                problem: Problem::new(
                    b.field,
                    format!("invalid UTF-8 at byte {} of the file", offset + b.offset),
                ),
            });
        }
    };
    parse_object_record(&text).map_err(|problem| Failed {
        key: probe_key(&text),
        problem,
    })
}

fn parse_episode(
    ctx: &Ctx<'_>,
    index: usize,
    raw_bytes: &[u8],
    offset: usize,
) -> Result<Episode, Failed> {
    // Plain records are read by the fast path, straight from the bytes (such a record is one
    // sanitize would pass through unchanged); anything else, and every error, by sanitize and
    // serde.
    let raw: RawEpisode = match super::fast::episode(raw_bytes) {
        Some(raw) => raw,
        None => parse_slow(raw_bytes, offset)?,
    };
    let block = raw.block.0;
    let map_name = format!("{}_block_{}", raw.area, block);
    let (first_object, first_ann) = (raw.object_ids.0, raw.ann_ids.0);
    // The key is only written for a failing record.
    let fail = |problem: Problem| Failed {
        key: first_object.zip(first_ann).map(|(object_id, desc_id)| {
            EpisodeId {
                map_name: map_name.clone(),
                object_id,
                desc_id,
            }
            .to_string()
        }),
        problem,
    };
    if maps::meta(&map_name).is_none() {
        return Err(fail(Problem::new(
            "block",
            format!(
                "unknown map `{map_name}` (area `{}`, block `{block}`)",
                raw.area
            ),
        )));
    }
    let Some(object_id) = first_object else {
        return Err(fail(Problem::new("object_ids", "must not be empty")));
    };
    let Some(desc_id) = first_ann else {
        return Err(fail(Problem::new("ann_ids", "must not be empty")));
    };
    let Some(object) = ctx.scenes.get(&map_name).and_then(|s| s.get(object_id)) else {
        return Err(fail(Problem::new(
            "object_ids[0]",
            format!("object id {object_id} not in objects.json for map {map_name}"),
        )));
    };
    let instruction =
        instruction(ctx, raw.descriptions, object, (object_id, desc_id)).map_err(&fail)?;
    if raw.trajectory.is_empty() {
        return Err(fail(Problem::new("trajectory", "must not be empty")));
    }
    let trajectory = raw
        .trajectory
        .iter()
        .enumerate()
        .map(|(i, p)| pose(p, i))
        .collect::<Result<Vec<_>, _>>()
        .map_err(&fail)?;
    let marker_positions = points(&raw.marker_positions, "marker_positions").map_err(&fail)?;
    // Every target position is checked as `points` does; only the last is kept.
    if raw.target_positions.is_empty() {
        return Err(fail(Problem::new("target_positions", "must not be empty")));
    }
    let mut target_position = [0.0; 3];
    for (i, p) in raw.target_positions.iter().enumerate() {
        target_position = xyz_of(p, || format!("target_positions[{i}]")).map_err(&fail)?;
    }
    if raw.split != ctx.split.as_str() {
        return Err(fail(Problem::new(
            "split",
            format!(
                "split `{}` does not match the file's split `{}`",
                raw.split, ctx.split
            ),
        )));
    }
    Ok(Episode {
        id: EpisodeId {
            map_name,
            object_id,
            desc_id,
        },
        split: ctx.split,
        area: raw.area,
        block,
        instruction,
        trajectory,
        marker_positions,
        target_position,
        total_score: raw.total_score.0,
        dist_marker_to_target: raw.dist_marker_to_target.0,
        dist_start_to_target: raw.dist_start_to_target.map(|d| d.0),
        record_index: index,
    })
}

/// Loads one split file: parses records in parallel, then (in file order) applies the policy,
/// the duplicate check and the marker filter.
/// Splits one split file into its records (done beside the objects, which it does not need).
pub(super) fn scan_split(file: &FileData) -> Result<Vec<std::ops::Range<usize>>, LoadError> {
    jsonscan::split_array(&file.bytes).map_err(|error| LoadError::Scan {
        file: file.display.clone(),
        error,
    })
}

pub(super) fn load_split(
    file: &FileData,
    ranges: Vec<std::ops::Range<usize>>,
    split: Split,
    scenes: &BTreeMap<String, Scene>,
    opts: &LoadOptions,
) -> Result<SplitEpisodes, LoadError> {
    let ctx = Ctx {
        file,
        split,
        scenes,
        opts,
    };
    let parsed: Vec<Result<Episode, Failed>> = ranges
        .par_iter()
        .enumerate()
        .map(|(i, r)| {
            let raw = file.bytes.get(r.clone()).unwrap_or_default();
            parse_episode(&ctx, i, raw, r.start)
        })
        .collect();
    let mut out = SplitEpisodes {
        episodes: Vec::with_capacity(parsed.len()),
        records_read: ranges.len(),
        marker_filtered: 0,
        issues: Vec::new(),
    };
    let mut first_at: HashMap<EpisodeId, usize> = HashMap::with_capacity(parsed.len());
    let mk_issue = |index: usize, key: Option<String>, p: Problem| RecordIssue {
        file: ctx.file.display.clone(),
        index,
        key,
        field: p.field,
        reason: p.reason,
    };
    for (index, result) in parsed.into_iter().enumerate() {
        let ep = match result {
            Ok(ep) => ep,
            Err(f) => {
                report(
                    opts.on_bad_record,
                    &mut out.issues,
                    mk_issue(index, f.key, f.problem),
                )?;
                continue;
            }
        };
        if let Some(&first) = first_at.get(&ep.id) {
            let p = Problem::new(
                "ann_ids[0]",
                format!("duplicate episode, first at record {first}"),
            );
            report(
                opts.on_bad_record,
                &mut out.issues,
                mk_issue(index, Some(ep.id.to_string()), p),
            )?;
            continue;
        }
        first_at.insert(ep.id.clone(), index);
        if opts.marker_filter && ep.dist_marker_to_target > opts.marker_filter_m {
            out.marker_filtered += 1;
            continue;
        }
        out.episodes.push(ep);
    }
    Ok(out)
}
