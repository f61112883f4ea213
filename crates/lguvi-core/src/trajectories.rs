//! Method trajectories to score: the project's native JSONL, CityNav/HETT result JSON
//! (`trajectory_logs` keyed by the episode tuple repr), and the dataset's own teacher flights.
//!
//! Native JSONL, one line per episode:
//! `{"episode_id": "('m', 1, 0)" | ["m", 1, 0] | {"map_name": "m", "object_id": 1, "desc_id": 0},
//!   "trajectory": [[x, y, z(, yaw, ...)], ...], "predicted_object_id": 7 (optional, may be null),
//!   "stage_boundaries": [i, ...] (optional), "method": "name" (optional), "extra": any JSON
//!   (optional, ignored: a tool's own per-episode data)}`. Points carry at least x, y, z; extra numbers
//! (yaw, pitch) are ignored by the metrics, except the last point's 4th number: the yaw (radians)
//! of the camera the Visible diagnostic places at x_T (absent or not finite: the heading of the
//! last move, see [`MethodTrajectory::stop_yaw`]). CityNav/HETT `trajectory_logs` poses are
//! `Pose4D` (x, y, z, yaw) and are read the same way.
//!
//! MCAP recordings (`raco-cli eval --record`, detected by the magic bytes or a `.mcap` name)
//! are read by [`crate::recording::parse_mcap_trajectories`]. The types both readers build
//! ([`TrajectorySet`], [`MethodTrajectory`], [`TrajectoryError`]) live in a module of their own,
//! re-exported here, so that `recording` does not import this file back.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use serde::Deserialize;
use serde_json::Value;

use crate::jsonscan;
use crate::model::{Episode, EpisodeId};
use crate::recording::{is_mcap, parse_mcap_trajectories};
pub use crate::trajectory_set::{
    MethodTrajectory, TrajectoryError, TrajectorySet, check_action_ends,
};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNative {
    episode_id: Value,
    trajectory: Vec<Vec<Option<f64>>>,
    #[serde(default)]
    predicted_object_id: Option<i64>,
    #[serde(default)]
    stage_boundaries: Vec<usize>,
    #[serde(default)]
    action_ends: Vec<usize>,
    #[serde(default)]
    #[allow(dead_code)]
    method: Option<String>,
    /// A tool's own per-episode data (e.g. RACO's decisions), carried along and ignored.
    #[serde(default)]
    #[allow(dead_code)]
    extra: Option<Value>,
}

fn parse_episode_id(v: &Value) -> Result<EpisodeId, String> {
    let bad = || {
        "expected a tuple repr string, a [map, object_id, desc_id] array or an object".to_string()
    };
    match v {
        Value::String(s) => EpisodeId::parse_tuple_repr(s)
            .ok_or_else(|| format!("not an episode tuple repr: {s:?}")),
        Value::Array(a) if a.len() == 3 => Ok(EpisodeId {
            map_name: a[0].as_str().ok_or_else(bad)?.to_string(),
            object_id: a[1].as_i64().ok_or_else(bad)?,
            desc_id: a[2].as_i64().ok_or_else(bad)?,
        }),
        Value::Object(o) => Ok(EpisodeId {
            map_name: o
                .get("map_name")
                .and_then(Value::as_str)
                .ok_or_else(bad)?
                .to_string(),
            object_id: o.get("object_id").and_then(Value::as_i64).ok_or_else(bad)?,
            desc_id: o.get("desc_id").and_then(Value::as_i64).ok_or_else(bad)?,
        }),
        _ => Err(bad()),
    }
}

/// Validates points: at least one, each with ≥ 3 finite numbers. Returns (field, reason) on error.
fn points_from(raw: &[Vec<Option<f64>>], field: &str) -> Result<Vec<[f64; 3]>, (String, String)> {
    if raw.is_empty() {
        return Err((field.to_string(), "empty trajectory".into()));
    }
    raw.iter()
        .enumerate()
        .map(|(i, p)| {
            if p.len() < 3 {
                return Err((
                    format!("{field}[{i}]"),
                    format!("a point needs x, y, z (got {} numbers)", p.len()),
                ));
            }
            let mut xyz = [0.0; 3];
            for (k, slot) in xyz.iter_mut().enumerate() {
                match p[k] {
                    Some(v) if v.is_finite() => {
                        if let Some(why) = crate::model::coord_out_of_range(v) {
                            return Err((format!("{field}[{i}][{k}]"), why));
                        }
                        *slot = v
                    }
                    _ => {
                        return Err((
                            format!("{field}[{i}][{k}]"),
                            "coordinate is not a finite number".into(),
                        ));
                    }
                }
            }
            Ok(xyz)
        })
        .collect()
}

/// The 4th number of the last point, when there is one and it is finite.
fn last_yaw(raw: &[Vec<Option<f64>>]) -> Option<f64> {
    raw.last()
        .and_then(|p| p.get(3).copied().flatten())
        .filter(|y| y.is_finite())
}

/// Reads a trajectory file, detecting its format.
pub fn load_trajectories(path: &Path) -> Result<TrajectorySet, TrajectoryError> {
    load_trajectories_from(path, None)
}

/// Like [`load_trajectories`]; `mcap_topic` picks the trajectory channel of an MCAP recording
/// (default: the RACO variant's), and is refused for other formats.
pub fn load_trajectories_from(
    path: &Path,
    mcap_topic: Option<&str>,
) -> Result<TrajectorySet, TrajectoryError> {
    let p = path.display().to_string();
    let bytes = crate::source::read_input(path, crate::source::InputKind::Trajectories).map_err(
        |error| TrajectoryError::Io {
            path: p.clone(),
            error,
        },
    )?;
    let mcap_ext = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if mcap_ext {
        return parse_mcap_trajectories(&bytes, mcap_topic, &p);
    }
    parse_trajectories_from(&bytes, &p, mcap_topic)
}

/// Parses the bytes of a trajectory file, detecting its format (an MCAP recording by its magic
/// bytes); `path` names the file in messages. [`load_trajectories`] is this after reading the file.
pub fn parse_trajectories(bytes: &[u8], path: &str) -> Result<TrajectorySet, TrajectoryError> {
    parse_trajectories_from(bytes, path, None)
}

/// [`parse_trajectories`] with the MCAP channel to read (refused for other formats).
pub fn parse_trajectories_from(
    bytes: &[u8],
    path: &str,
    mcap_topic: Option<&str>,
) -> Result<TrajectorySet, TrajectoryError> {
    if is_mcap(bytes) {
        return parse_mcap_trajectories(bytes, mcap_topic, path);
    }
    if let Some(t) = mcap_topic {
        return Err(TrajectoryError::Format {
            path: path.to_string(),
            reason: format!("an MCAP topic (`{t}`) was given but the file is not MCAP"),
        });
    }
    if let Ok(entries) = jsonscan::split_object(bytes)
        && let Some((_, range)) = entries.iter().find(|(k, _)| k == "trajectory_logs")
    {
        return parse_citynav_result(bytes.get(range.clone()).unwrap_or_default(), path);
    }
    parse_native_jsonl(bytes, path)
}

/// The first line of a `raco-cli eval --runs` file: `{"provenance": {...}}`, no episode.
fn is_provenance_header(line: &str) -> bool {
    serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(line)
        .is_ok_and(|m| m.contains_key("provenance") && !m.contains_key("episode_id"))
}

fn parse_native_jsonl(bytes: &[u8], path: &str) -> Result<TrajectorySet, TrajectoryError> {
    let mut set = TrajectorySet {
        format: "native_jsonl",
        source: path.to_string(),
        ..Default::default()
    };
    let mut first_line: BTreeMap<EpisodeId, usize> = BTreeMap::new();
    let mut seen_line = false;
    for (i, line) in bytes.split(|&b| b == b'\n').enumerate() {
        let lineno = i + 1;
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let what = format!("line {lineno}");
        let rec_err = |field: String, reason: String| TrajectoryError::Record {
            path: path.to_string(),
            what: what.clone(),
            field,
            reason,
        };
        let text = jsonscan::sanitize(line)
            .map_err(|b| rec_err(b.field.clone(), "invalid UTF-8".into()))?;
        let first = !seen_line;
        seen_line = true;
        if first && is_provenance_header(&text) {
            continue;
        }
        let de = &mut serde_json::Deserializer::from_str(&text);
        let raw: RawNative = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            rec_err(
                if field == "." {
                    "(record)".into()
                } else {
                    field
                },
                e.inner().to_string(),
            )
        })?;
        let id = parse_episode_id(&raw.episode_id).map_err(|r| rec_err("episode_id".into(), r))?;
        let points = points_from(&raw.trajectory, "trajectory").map_err(|(f, r)| rec_err(f, r))?;
        check_action_ends(&raw.action_ends, points.len()).map_err(|(f, r)| rec_err(f, r))?;
        if let Some(prev) = first_line.insert(id.clone(), lineno) {
            return Err(TrajectoryError::Duplicate {
                path: path.to_string(),
                what: format!("line {lineno} (first at line {prev})"),
                episode: id.to_string(),
            });
        }
        set.by_episode.insert(
            id,
            MethodTrajectory {
                points,
                predicted_object_id: raw.predicted_object_id,
                stage_boundaries: raw.stage_boundaries,
                action_ends: raw.action_ends,
                stop_yaw_rad: last_yaw(&raw.trajectory),
                stop_camera_z: None,
            },
        );
    }
    if set.by_episode.is_empty() {
        return Err(TrajectoryError::Format {
            path: path.to_string(),
            reason: "no trajectory records".into(),
        });
    }
    Ok(set)
}

fn parse_citynav_result(logs: &[u8], path: &str) -> Result<TrajectorySet, TrajectoryError> {
    let mut set = TrajectorySet {
        format: "citynav_result_json",
        source: path.to_string(),
        ..Default::default()
    };
    let entries = jsonscan::split_object(logs).map_err(|e| TrajectoryError::Format {
        path: path.to_string(),
        reason: format!("trajectory_logs: {e}"),
    })?;
    for (key, range) in entries {
        let what = format!("record `{key}`");
        let rec_err = |field: String, reason: String| TrajectoryError::Record {
            path: path.to_string(),
            what: what.clone(),
            field,
            reason,
        };
        let id = EpisodeId::parse_tuple_repr(&key).ok_or_else(|| {
            rec_err(
                "trajectory_logs key".into(),
                "not an episode tuple repr".into(),
            )
        })?;
        let text = jsonscan::sanitize(&logs[range]).map_err(|b| {
            rec_err(
                format!("trajectory_logs.{}", b.field),
                "invalid UTF-8".into(),
            )
        })?;
        let value: Value = serde_json::from_str(&text)
            .map_err(|e| rec_err("trajectory_logs".into(), e.to_string()))?;
        let Value::Array(items) = value else {
            return Err(rec_err(
                "trajectory_logs".into(),
                "expected a list of poses".into(),
            ));
        };
        // Poses are lists of numbers, or objects with a `position` list.
        let raw: Vec<Vec<Option<f64>>> = items
            .iter()
            .map(|it| {
                let arr = match it {
                    Value::Object(o) => o
                        .get("position")
                        .and_then(Value::as_array)
                        .cloned()
                        .unwrap_or_default(),
                    Value::Array(a) => a.clone(),
                    _ => Vec::new(),
                };
                arr.iter().map(Value::as_f64).collect()
            })
            .collect();
        let points = points_from(&raw, "trajectory_logs").map_err(|(f, r)| rec_err(f, r))?;
        if set.by_episode.contains_key(&id) {
            return Err(TrajectoryError::Duplicate {
                path: path.to_string(),
                what,
                episode: id.to_string(),
            });
        }
        let stop_yaw_rad = last_yaw(&raw);
        set.by_episode.insert(
            id,
            MethodTrajectory {
                stop_yaw_rad,
                ..MethodTrajectory::new(points, None)
            },
        );
    }
    Ok(set)
}

/// The human flights of the dataset scored as a method: the recorded poses, then the last
/// marker (where the annotator said the target is) as the terminal point.
pub fn teacher(episodes: &[Episode]) -> TrajectorySet {
    // Built in parallel, then as one sorted run: `BTreeMap::from_iter` sorts stably and keeps
    // the last of equal keys, as inserting one by one does.
    let entries: Vec<(EpisodeId, MethodTrajectory)> = episodes
        .par_iter()
        .map(|ep| {
            let mut points: Vec<[f64; 3]> = Vec::with_capacity(ep.trajectory.len() + 1);
            points.extend(ep.trajectory.iter().map(|p| p.xyz));
            if let Some(m) = ep.marker_positions.last() {
                points.push(*m);
            }
            // The marker is not a UAV pose: the camera stays at the last recorded pose's
            // altitude and yaw, above the marker.
            let last = ep.trajectory.last();
            (
                ep.id.clone(),
                MethodTrajectory {
                    stop_yaw_rad: last.map(|p| p.yaw_rad),
                    stop_camera_z: last
                        .filter(|_| !ep.marker_positions.is_empty())
                        .map(|p| p.xyz[2]),
                    ..MethodTrajectory::new(points, None)
                },
            )
        })
        .collect();
    TrajectorySet {
        format: "teacher",
        source: "dataset teacher trajectories".into(),
        by_episode: entries.into_iter().collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &[u8]) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write");
        (dir, p)
    }

    #[test]
    fn action_ends_are_validated() {
        let good = b"{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0,50],[5,0,50],[10,0,50],[15,0,50]], \"action_ends\": [1, 1, 3]}\n";
        let t = parse_trajectories(good, "good.jsonl").expect("parses");
        let tr = t.by_episode.values().next().expect("one");
        assert_eq!(tr.action_ends, vec![1, 1, 3]);
        // Sampling keeps the first point, each step end once, and the last point.
        assert_eq!(tr.scored_points(true).len(), 3);
        assert_eq!(tr.scored_points(false).len(), 4);
        for (ends, want) in [
            (
                "[1, 9]",
                "field `action_ends[1]`: index 9 is past the last of the 4 points",
            ),
            (
                "[2, 1]",
                "field `action_ends[1]`: index 1 is before the previous one (2)",
            ),
        ] {
            let text = format!(
                "{{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0,50],[5,0,50],[10,0,50],[15,0,50]], \"action_ends\": {ends}}}\n"
            );
            let err = parse_trajectories(text.as_bytes(), "bad.jsonl").expect_err("refused");
            let msg = err.to_string();
            assert!(msg.contains(want) && msg.contains("line 1"), "{msg}");
        }
    }

    #[test]
    fn native_jsonl_all_id_forms() {
        let text = b"{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0,50],[3,4,50,0.5]], \"predicted_object_id\": 7}\n\n\
{\"episode_id\": [\"m\", 2, 1], \"trajectory\": [[1,1,1]]}\n\
{\"episode_id\": {\"map_name\": \"m\", \"object_id\": 3, \"desc_id\": 0}, \"trajectory\": [[1,1,1]], \"predicted_object_id\": null}\n";
        let (_d, p) = write("t.jsonl", text);
        let set = load_trajectories(&p).expect("parses");
        assert_eq!(set.format, "native_jsonl");
        assert_eq!(set.by_episode.len(), 3);
        let t = &set.by_episode[&EpisodeId {
            map_name: "m".into(),
            object_id: 1,
            desc_id: 0,
        }];
        assert_eq!(t.points, vec![[0.0, 0.0, 50.0], [3.0, 4.0, 50.0]]);
        assert_eq!(t.predicted_object_id, Some(7));
    }

    #[test]
    fn native_jsonl_skips_a_provenance_header_only_on_the_first_line() {
        let rec = "{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0,50]]}\n";
        let header = "{\"provenance\": {\"tool\": \"raco-cli\"}}\n";
        let (_d, p) = write("h.jsonl", format!("\n{header}{rec}").as_bytes());
        assert_eq!(load_trajectories(&p).expect("parses").by_episode.len(), 1);
        let (_d, p) = write("h2.jsonl", format!("{rec}{header}").as_bytes());
        let e = load_trajectories(&p).expect_err("a header after a record is a bad record");
        assert!(e.to_string().contains("line 2"), "{e}");
    }

    #[test]
    fn native_jsonl_errors_name_line_and_field() {
        let cases: [(&[u8], &str); 5] = [
            (b"{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": []}\n", "line 1, field `trajectory`: empty trajectory"),
            (b"{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0,NaN]]}\n", "field `trajectory[0][2]`: coordinate is not a finite number"),
            (b"{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0]]}\n", "field `trajectory[0]`: a point needs x, y, z"),
            (b"{\"episode_id\": \"m-1-0\", \"trajectory\": [[0,0,0]]}\n", "field `episode_id`: not an episode tuple repr"),
            (b"{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0,0]]}\n{\"episode_id\": \"('m', 1, 0)\", \"trajectory\": [[0,0,0]]}\n", "line 2 (first at line 1): duplicate trajectory"),
        ];
        for (text, want) in cases {
            let (_d, p) = write("t.jsonl", text);
            let err = load_trajectories(&p).expect_err("must fail").to_string();
            assert!(err.contains(want), "{err:?} should contain {want:?}");
            assert!(err.ends_with(&p.display().to_string()), "{err}");
        }
    }

    #[test]
    fn citynav_result_json() {
        let text = br#"{"config": {"x": 1}, "trajectory_logs": {"('birmingham_block_5', 1, 1)": [[1,2,3,0.1,0.0],[4,5,6,0.2,0.0]],
            "('birmingham_block_5', 2, 0)": [{"position": [7,8,9]}]}}"#;
        let (_d, p) = write("r.json", text);
        let set = load_trajectories(&p).expect("parses");
        assert_eq!(set.format, "citynav_result_json");
        let id = EpisodeId::parse_tuple_repr("('birmingham_block_5', 1, 1)").expect("id");
        assert_eq!(
            set.by_episode[&id].points,
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
        );
        assert_eq!(set.by_episode.len(), 2);
        let (_d, p) = write("r.json", br#"{"trajectory_logs": {"bad key": [[1,2,3]]}}"#);
        let err = load_trajectories(&p).expect_err("bad key").to_string();
        assert!(
            err.contains("record `bad key`, field `trajectory_logs key`"),
            "{err}"
        );
    }
}
