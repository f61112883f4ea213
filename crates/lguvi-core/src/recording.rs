//! MCAP recordings of evaluation runs, the contract shared by their writer
//! (`raco_runtime::record`) and the trajectory reader here.
//!
//! A recording has one time window per episode on the log timeline (no wall clock, so the
//! bytes depend on the inputs only). Channels, all `json`-encoded with `jsonschema` schemas:
//! - [`TOPIC_SCENE`] `foxglove.SceneUpdate`: map footprints, target, hard distractors, zone;
//! - [`TOPIC_ANCHORS`] `foxglove.SceneUpdate`: RACO's runtime anchors, g0 and the goals;
//! - `/trajectory/<run>` `foxglove.PosesInFrame`: one message per episode with the whole flight;
//! - `/uav/<run>/pose` `foxglove.PoseInFrame`: one message per pose of the flight, at its time;
//! - [`TOPIC_TF`] `foxglove.FrameTransform`: `map` → `uav_<run>` at every pose of every run;
//! - [`TOPIC_EPISODE`] `raco.EpisodeInfo`: episode id, window, runs and their metrics;
//! - [`TOPIC_EVENTS`] `raco.Event`: stage boundaries and correction decisions.
//!
//! The trajectory messages do not carry the episode id (Foxglove's schema has no field for
//! it): the reader pairs each with the `raco.EpisodeInfo` logged at the same time.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::model::{EpisodeId, one_line};
use crate::trajectory_set::{MethodTrajectory, TrajectoryError, TrajectorySet, check_action_ends};

/// Foxglove's JSON Schemas (copied from the Foxglove SDK) and the project's own.
pub const SCENE_UPDATE_SCHEMA: &str = include_str!("../schemas/foxglove/SceneUpdate.json");
pub const POSES_IN_FRAME_SCHEMA: &str = include_str!("../schemas/foxglove/PosesInFrame.json");
pub const POSE_IN_FRAME_SCHEMA: &str = include_str!("../schemas/foxglove/PoseInFrame.json");
pub const FRAME_TRANSFORM_SCHEMA: &str = include_str!("../schemas/foxglove/FrameTransform.json");
pub const EPISODE_INFO_SCHEMA: &str = include_str!("../schemas/raco/EpisodeInfo.json");
pub const EVENT_SCHEMA: &str = include_str!("../schemas/raco/Event.json");

pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
pub const POSES_IN_FRAME: &str = "foxglove.PosesInFrame";
pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
pub const EPISODE_INFO: &str = "raco.EpisodeInfo";
pub const EVENT: &str = "raco.Event";

pub const TOPIC_SCENE: &str = "/lguvi/scene";
pub const TOPIC_ANCHORS: &str = "/raco/anchors";
pub const TOPIC_EPISODE: &str = "/episode";
pub const TOPIC_EVENTS: &str = "/events";
/// Every run's `map` → `uav_<run>` transforms (Foxglove's 3D panel reads transforms from any
/// topic; `/tf` is the conventional one).
pub const TOPIC_TF: &str = "/tf";
/// The frame of every position: map-local metres, as in the dataset.
pub const FRAME_ID: &str = "map";
/// Name of the MCAP metadata record with the provenance of the run.
pub const PROVENANCE: &str = "raco.provenance";
/// Name of the MCAP metadata record indexing the episodes: episode id → its window on the
/// log timeline (`{"index":k,"start_ns":..,"end_ns":..}`, end exclusive).
pub const EPISODE_INDEX: &str = "raco.episodes";
/// Channel metadata key saying which run a trajectory channel holds (`base` or `variant`).
pub const ROLE_KEY: &str = "role";

/// The largest uncompressed chunk the reader accepts (the writer's chunks are ~1 MiB).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// The most bytes of `/episode` and trajectory messages the reader holds: a few well-compressed
/// chunks could otherwise unpack to more memory than the machine has. A recording of the whole
/// stress dataset (52,810 test episodes) holds about 0.7 GB of them (6.7 MB per 528 episodes).
pub const MAX_RETAINED_BYTES: u64 = 8 << 30;

/// The MCAP magic: the first 8 bytes of every MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

pub fn trajectory_topic(run_label: &str) -> String {
    format!("/trajectory/{run_label}")
}

/// The per-pose topic of a run: one `foxglove.PoseInFrame` per pose of its flights.
pub fn pose_topic(run_label: &str) -> String {
    format!("/uav/{run_label}/pose")
}

/// The frame that follows a run's drone (child of `map` in the `/tf` transforms).
pub fn uav_frame(run_label: &str) -> String {
    format!("uav_{run_label}")
}

pub fn is_mcap(bytes: &[u8]) -> bool {
    bytes.starts_with(MAGIC)
}

/// Decompresses a chunk into at most the size its header declares, checks its CRC and walks
/// the records inside with lengths bounded by the chunk. The mcap crate's streaming reader sizes
/// its buffer from a record length read out of the decompressed bytes before the chunk's CRC can
/// be checked, so a damaged chunk could ask for exabytes (found by fuzzing); after this check
/// every length it reads is inside a whole, checksummed chunk.
fn check_chunk(header: &mcap::records::ChunkHeader, data: &[u8]) -> Result<(), String> {
    use std::io::Read;
    let declared = header.uncompressed_size;
    let cap = usize::try_from(declared).map_err(|_| "chunk too large".to_string())?;
    let bytes: Vec<u8> = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, cap).map_err(|e| {
            format!("zstd chunk does not decompress within its declared {declared} bytes ({e})")
        })?,
        "lz4" => {
            let mut out = Vec::new();
            lz4::Decoder::new(data)
                .and_then(|d| d.take(declared.saturating_add(1)).read_to_end(&mut out))
                .map_err(|e| format!("lz4 chunk does not decompress ({e})"))?;
            out
        }
        other => {
            return Err(format!(
                "unsupported chunk compression {:?}",
                one_line(other)
            ));
        }
    };
    if bytes.len() as u64 != declared {
        return Err(format!(
            "chunk decompresses to {} bytes, its header says {declared}",
            bytes.len()
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&bytes) != header.uncompressed_crc {
        return Err("chunk CRC mismatch (the chunk is damaged)".to_string());
    }
    for (i, r) in mcap::read::LinearReader::sans_magic(&bytes).enumerate() {
        r.map_err(|e| format!("record {i} inside the chunk is damaged ({e})"))?;
    }
    Ok(())
}

/// Stage boundaries, action ends and the claimed object of the chosen run of one episode.
type RunInfo = (Vec<usize>, Vec<usize>, Option<i64>);

/// What the reader needs from a `raco.EpisodeInfo` message.
#[derive(Deserialize)]
struct InfoView {
    episode_id: String,
    runs: Vec<RunView>,
}

#[derive(Deserialize)]
struct RunView {
    trajectory_topic: String,
    stage_boundaries: Vec<usize>,
    /// Absent in recordings made before per-action-step scoring: every pose is scored then.
    #[serde(default)]
    action_ends: Vec<usize>,
    #[serde(default)]
    predicted_object_id: Option<i64>,
}

#[derive(Deserialize)]
struct PosesView {
    poses: Vec<PoseView>,
}

#[derive(Deserialize)]
struct PoseView {
    position: Xyz,
}

#[derive(Deserialize)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

fn decode<'a, T: Deserialize<'a>>(data: &'a [u8]) -> Result<T, (String, String)> {
    let de = &mut serde_json::Deserializer::from_slice(data);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        let field = if field == "." {
            "(message)".to_string()
        } else {
            field
        };
        (field, e.into_inner().to_string())
    })
}

/// Channels seen (topic → role, schema), the `raco.EpisodeInfo` messages (log time, index,
/// bytes) and the trajectory messages by topic (log time, bytes), in file order.
struct Collected {
    channels: BTreeMap<String, (Option<String>, Option<String>)>,
    infos: Vec<(u64, usize, Vec<u8>)>,
    poses: BTreeMap<String, Vec<(u64, Vec<u8>)>>,
}

/// The episode, run info and message index of each `raco.EpisodeInfo`, by log time.
type ByTime = BTreeMap<u64, (EpisodeId, RunInfo, usize)>;

/// Reads the trajectories of one run from an MCAP recording. `topic` picks the channel;
/// without it, the channel whose metadata says `role: variant` (the RACO variant's run).
/// `file` names the input in errors. Every failure is one [`TrajectoryError`] naming the
/// channel, the message (index on its channel, and episode when known) and the field.
pub fn parse_mcap_trajectories(
    bytes: &[u8],
    topic: Option<&str>,
    file: &str,
) -> Result<TrajectorySet, TrajectoryError> {
    let format_err = |reason: String| TrajectoryError::Mcap {
        path: file.to_string(),
        reason,
    };
    scan_records(bytes).map_err(format_err)?;
    let c = collect(bytes).map_err(format_err)?;
    let topic = pick_topic(&c.channels, topic).map_err(format_err)?;
    let by_time = episodes_by_time(&c.infos, &topic, file)?;
    let mut set = TrajectorySet {
        format: "mcap",
        source: file.to_string(),
        ..Default::default()
    };
    for (k, (t, data)) in c.poses.get(&topic).into_iter().flatten().enumerate() {
        let episode = by_time.get(t);
        let what = match episode {
            Some((id, _, _)) => format!("channel `{topic}` message {k} (episode {id})"),
            None => format!("channel `{topic}` message {k}"),
        };
        let rec_err = |field: String, reason: String| TrajectoryError::Record {
            path: file.to_string(),
            what: what.clone(),
            field,
            reason,
        };
        let Some((id, info, _)) = episode else {
            return Err(rec_err(
                "(log time)".into(),
                format!("no `{TOPIC_EPISODE}` message at log time {t} ns names its episode"),
            ));
        };
        let traj = trajectory(data, info).map_err(|(f, r)| rec_err(f, r))?;
        if set.by_episode.insert(id.clone(), traj).is_some() {
            return Err(TrajectoryError::Duplicate {
                path: file.to_string(),
                what,
                episode: id.to_string(),
            });
        }
    }
    if set.by_episode.is_empty() {
        return Err(format_err(format!("channel `{topic}` has no messages")));
    }
    Ok(set)
}

/// The streaming reader allocates what a chunk header declares: refuse absurd sizes first (a
/// record scan without decompression), so a crafted file is an error, not an abort; then
/// every chunk is decompressed within its declared size and its CRC checked.
fn scan_records(bytes: &[u8]) -> Result<(), String> {
    let records = mcap::read::LinearReader::new(bytes)
        .map_err(|e| format!("not a readable MCAP file ({e})"))?;
    for (k, r) in records.enumerate() {
        match r {
            Err(e) => {
                return Err(format!(
                    "MCAP data is corrupt or truncated at record {k} ({e})"
                ));
            }
            Ok(mcap::records::Record::Chunk { header, .. })
                if header.uncompressed_size > MAX_CHUNK_BYTES =>
            {
                return Err(format!(
                    "record {k}: a chunk declares {} bytes uncompressed (at most {MAX_CHUNK_BYTES} are read)",
                    header.uncompressed_size
                ));
            }
            Ok(mcap::records::Record::Chunk { header, data }) => {
                check_chunk(&header, &data).map_err(|e| format!("record {k}: {e}"))?;
            }
            Ok(_) => {}
        }
    }
    Ok(())
}

/// Every channel and the messages of interest, with at most [`MAX_RETAINED_BYTES`] kept.
fn collect(bytes: &[u8]) -> Result<Collected, String> {
    // Chunk CRCs are checked: a damaged chunk is reported as such, not as bad JSON inside it.
    let stream =
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::ValidateChunkCrcs.into())
            .map_err(|e| format!("not a readable MCAP file ({e})"))?;
    let mut c = Collected {
        channels: BTreeMap::new(),
        infos: Vec::new(),
        poses: BTreeMap::new(),
    };
    let mut retained: u64 = 0;
    for (read, m) in stream.enumerate() {
        let m = m.map_err(|e| {
            format!("MCAP data is corrupt or truncated after {read} messages ({e})")
        })?;
        let ch = &m.channel;
        c.channels.entry(ch.topic.clone()).or_insert_with(|| {
            (
                ch.metadata.get(ROLE_KEY).cloned(),
                ch.schema.as_ref().map(|s| s.name.clone()),
            )
        });
        let is_poses = ch.schema.as_ref().is_some_and(|s| s.name == POSES_IN_FRAME);
        if ch.topic == TOPIC_EPISODE || is_poses {
            retained += m.data.len() as u64;
            if retained > MAX_RETAINED_BYTES {
                return Err(format!(
                    "more than {MAX_RETAINED_BYTES} bytes of episode and trajectory messages (message {read}): not read"
                ));
            }
        }
        if ch.topic == TOPIC_EPISODE {
            c.infos
                .push((m.log_time, c.infos.len(), m.data.into_owned()));
        } else if is_poses {
            c.poses
                .entry(ch.topic.clone())
                .or_default()
                .push((m.log_time, m.data.into_owned()));
        }
    }
    Ok(c)
}

/// The trajectory channel to read: `topic` when given, else the one with role `variant`.
fn pick_topic(
    channels: &BTreeMap<String, (Option<String>, Option<String>)>,
    topic: Option<&str>,
) -> Result<String, String> {
    let listing = || {
        channels
            .iter()
            .filter(|(_, (_, s))| s.as_deref() == Some(POSES_IN_FRAME))
            .map(|(t, _)| t.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let topic = match topic {
        Some(t) => t.to_string(),
        None => channels
            .iter()
            .find(|(_, (role, _))| role.as_deref() == Some("variant"))
            .map(|(t, _)| t.clone())
            .ok_or_else(|| {
                format!(
                    "no trajectory channel with role `variant`; pick one of [{}] with --mcap-topic",
                    listing()
                )
            })?,
    };
    match channels.get(&topic) {
        None => Err(format!(
            "no channel `{topic}` (trajectory channels: [{}])",
            listing()
        )),
        Some((_, schema)) if schema.as_deref() != Some(POSES_IN_FRAME) => Err(format!(
            "channel `{topic}` has schema {}, not {POSES_IN_FRAME}",
            schema.as_deref().unwrap_or("(none)")
        )),
        Some(_) => Ok(topic),
    }
}

/// Episodes by log time; each brings the stage boundaries, action ends and claim of the run
/// on `topic`.
fn episodes_by_time(
    infos: &[(u64, usize, Vec<u8>)],
    topic: &str,
    file: &str,
) -> Result<ByTime, TrajectoryError> {
    let mut by_time: ByTime = BTreeMap::new();
    for (t, k, data) in infos {
        let rec_err = |field: String, reason: String| TrajectoryError::Record {
            path: file.to_string(),
            what: format!("channel `{TOPIC_EPISODE}` message {k}"),
            field,
            reason,
        };
        let info: InfoView = decode(data).map_err(|(f, r)| rec_err(f, r))?;
        let id = EpisodeId::parse_tuple_repr(&info.episode_id).ok_or_else(|| {
            rec_err(
                "episode_id".into(),
                format!("not an episode tuple repr: {:?}", info.episode_id),
            )
        })?;
        let bounds = info
            .runs
            .into_iter()
            .find(|r| r.trajectory_topic == topic)
            .map(|r| (r.stage_boundaries, r.action_ends, r.predicted_object_id))
            .unwrap_or_default();
        if let Some((prev, _, pk)) = by_time.insert(*t, (id.clone(), bounds, *k)) {
            return Err(TrajectoryError::Duplicate {
                path: file.to_string(),
                what: format!(
                    "channel `{TOPIC_EPISODE}` messages {pk} and {k} share log time {t} ns ({prev})"
                ),
                episode: id.to_string(),
            });
        }
    }
    Ok(by_time)
}

/// One trajectory message with its episode's run info; errors are (field, reason).
fn trajectory(data: &[u8], info: &RunInfo) -> Result<MethodTrajectory, (String, String)> {
    let msg: PosesView = decode(data)?;
    if msg.poses.is_empty() {
        return Err(("poses".into(), "empty trajectory".into()));
    }
    let mut points = Vec::with_capacity(msg.poses.len());
    for (i, p) in msg.poses.iter().enumerate() {
        let xyz = [p.position.x, p.position.y, p.position.z];
        let field = |a: usize| format!("poses[{i}].position.{}", ["x", "y", "z"][a]);
        if let Some(a) = xyz.iter().position(|v| !v.is_finite()) {
            return Err((field(a), "coordinate is not a finite number".into()));
        }
        if let Some((a, why)) = xyz
            .iter()
            .enumerate()
            .find_map(|(a, v)| crate::model::coord_out_of_range(*v).map(|w| (a, w)))
        {
            return Err((field(a), why));
        }
        points.push(xyz);
    }
    let (bounds, action_ends, predicted_object_id) = info;
    if let Some(&b) = bounds.iter().find(|&&b| b > points.len()) {
        return Err((
            "stage_boundaries".into(),
            format!(
                "boundary {b} is past the end of the {} poses (raco.EpisodeInfo)",
                points.len()
            ),
        ));
    }
    check_action_ends(action_ends, points.len())
        .map_err(|(f, r)| (f, format!("{r} (raco.EpisodeInfo)")))?;
    Ok(MethodTrajectory {
        points,
        predicted_object_id: *predicted_object_id,
        stage_boundaries: bounds.clone(),
        action_ends: action_ends.clone(),
        // Recorded poses carry a yaw, but the reader keeps positions: the Visible camera takes
        // the heading of the last move.
        stop_yaw_rad: None,
        stop_camera_z: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ID: &str = "('m', 1, 0)";

    /// A minimal recording: one episode, a trajectory channel per (topic, role, payload).
    fn mcap_with(info: &str, trajs: &[(&str, &str, &str)]) -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(std::io::Cursor::new(Vec::new()))
            .expect("writer");
        let none = BTreeMap::new();
        let si = w
            .add_schema(EPISODE_INFO, "jsonschema", EPISODE_INFO_SCHEMA.as_bytes())
            .expect("schema");
        let sp = w
            .add_schema(
                POSES_IN_FRAME,
                "jsonschema",
                POSES_IN_FRAME_SCHEMA.as_bytes(),
            )
            .expect("schema");
        let ci = w
            .add_channel(si, TOPIC_EPISODE, "json", &none)
            .expect("channel");
        let header = |channel_id| mcap::records::MessageHeader {
            channel_id,
            sequence: 0,
            log_time: 5,
            publish_time: 5,
        };
        w.write_to_known_channel(&header(ci), info.as_bytes())
            .expect("write");
        for (topic, role, data) in trajs {
            let md = BTreeMap::from([(ROLE_KEY.to_string(), role.to_string())]);
            let c = w.add_channel(sp, topic, "json", &md).expect("channel");
            w.write_to_known_channel(&header(c), data.as_bytes())
                .expect("write");
        }
        w.finish().expect("finish");
        w.into_inner().into_inner()
    }

    fn info(bounds: &str) -> String {
        format!(
            r#"{{"episode_id": "{ID}", "runs": [{{"trajectory_topic": "/trajectory/full", "stage_boundaries": {bounds}}}]}}"#
        )
    }

    fn poses(xs: &[&str]) -> String {
        let p: Vec<String> = xs
            .iter()
            .map(|x| {
                format!(
                    r#"{{"position": {{"x": {x}, "y": 2.5, "z": 50}}, "orientation": {{"x": 0, "y": 0, "z": 0, "w": 1}}}}"#
                )
            })
            .collect();
        format!(
            r#"{{"timestamp": {{"sec": 0, "nsec": 5}}, "frame_id": "map", "poses": [{}]}}"#,
            p.join(",")
        )
    }

    #[test]
    fn reads_the_variant_by_default_and_a_named_topic() {
        let good = poses(&["1", "2.25"]);
        let other = poses(&["7"]);
        let bytes = mcap_with(
            &info("[0, 1]"),
            &[
                ("/trajectory/base", "base", other.as_str()),
                ("/trajectory/full", "variant", good.as_str()),
            ],
        );
        let set = parse_mcap_trajectories(&bytes, None, "r.mcap").expect("parses");
        assert_eq!(set.format, "mcap");
        let id = EpisodeId::parse_tuple_repr(ID).expect("id");
        let t = &set.by_episode[&id];
        assert_eq!(t.points, vec![[1.0, 2.5, 50.0], [2.25, 2.5, 50.0]]);
        assert_eq!(t.stage_boundaries, vec![0, 1]);
        let base = parse_mcap_trajectories(&bytes, Some("/trajectory/base"), "r.mcap")
            .expect("base parses");
        assert_eq!(base.by_episode[&id].points, vec![[7.0, 2.5, 50.0]]);
        // The base run has no entry in `runs`: no stage boundaries, not an error.
        assert!(base.by_episode[&id].stage_boundaries.is_empty());
    }

    #[test]
    fn errors_name_file_channel_message_episode_and_field() {
        let bad_x = poses(&["1", "\"a\""]);
        let one = poses(&["1"]);
        let empty = poses(&[]);
        let cases: Vec<(Vec<u8>, Option<&str>, &str)> = vec![
            (
                mcap_with(&info("[0]"), &[("/trajectory/full", "variant", &bad_x)]),
                None,
                "channel `/trajectory/full` message 0 (episode ('m', 1, 0)), field `poses[1].position.x`: invalid type: string \"a\", expected f64",
            ),
            (
                mcap_with(&info("[0]"), &[("/trajectory/full", "variant", &empty)]),
                None,
                "message 0 (episode ('m', 1, 0)), field `poses`: empty trajectory",
            ),
            (
                mcap_with(&info("[0, 3]"), &[("/trajectory/full", "variant", &one)]),
                None,
                "field `stage_boundaries`: boundary 3 is past the end of the 1 poses",
            ),
            (
                mcap_with(
                    r#"{"episode_id": "m-1-0", "runs": []}"#,
                    &[("/trajectory/full", "variant", &one)],
                ),
                None,
                "channel `/episode` message 0, field `episode_id`: not an episode tuple repr",
            ),
            (
                mcap_with(
                    r#"{"episode_id": "('m', 1, 0)", "runs": [{"trajectory_topic": 3}]}"#,
                    &[("/trajectory/full", "variant", &one)],
                ),
                None,
                "channel `/episode` message 0, field `runs[0].trajectory_topic`",
            ),
            (
                mcap_with(&info("[0]"), &[("/trajectory/full", "base", &one)]),
                None,
                "no trajectory channel with role `variant`; pick one of [/trajectory/full]",
            ),
            (
                mcap_with(&info("[0]"), &[("/trajectory/full", "variant", &one)]),
                Some("/trajectory/x"),
                "no channel `/trajectory/x` (trajectory channels: [/trajectory/full])",
            ),
            (
                mcap_with(&info("[0]"), &[("/trajectory/full", "variant", &one)]),
                Some(TOPIC_EPISODE),
                "channel `/episode` has schema raco.EpisodeInfo, not foxglove.PosesInFrame",
            ),
            (
                b"\x89MCAP0\r\nnot really".to_vec(),
                None,
                "bad MCAP recording: MCAP data is corrupt or truncated at record 0",
            ),
        ];
        for (bytes, topic, want) in cases {
            let err = parse_mcap_trajectories(&bytes, topic, "dir/r.mcap")
                .expect_err("must fail")
                .to_string();
            assert!(err.contains(want), "{err:?} should contain {want:?}");
            assert!(err.ends_with(": dir/r.mcap"), "{err}");
        }
    }

    /// Offset of the first record with `opcode` (records: opcode u8, length u64 LE, body).
    fn record_offset(bytes: &[u8], opcode: u8) -> usize {
        let mut at = MAGIC.len();
        while bytes[at] != opcode {
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
            at += 9 + len as usize;
        }
        at
    }

    #[test]
    fn a_chunk_declaring_a_huge_size_is_refused_before_any_allocation() {
        let traj = poses(&["1"]);
        let mut bytes = mcap_with(&info("[0]"), &[("/trajectory/full", "variant", &traj)]);
        // Chunk body: message_start_time u64, message_end_time u64, uncompressed_size u64, ...
        let at = record_offset(&bytes, 0x06) + 9 + 16;
        bytes[at..at + 8].copy_from_slice(&(1u64 << 60).to_le_bytes());
        let err = parse_mcap_trajectories(&bytes, None, "big.mcap")
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("a chunk declares 1152921504606846976 bytes uncompressed"),
            "{err}"
        );
    }

    #[test]
    fn every_truncation_and_byte_flip_is_an_error_or_a_subset_never_a_panic() {
        let traj = poses(&["1", "2"]);
        let bytes = mcap_with(&info("[0]"), &[("/trajectory/full", "variant", &traj)]);
        for n in 0..bytes.len() {
            let r = parse_mcap_trajectories(&bytes[..n], None, "t.mcap");
            let err = r.expect_err("a truncated file is refused").to_string();
            assert!(err.starts_with("bad MCAP recording: "), "{err}");
        }
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x5a;
            // Either refused with a message, or (a flip in padding, a name, a number) read.
            if let Err(e) = parse_mcap_trajectories(&b, None, "t.mcap") {
                assert!(e.to_string().ends_with(": t.mcap"), "{e}");
            }
        }
    }
}
