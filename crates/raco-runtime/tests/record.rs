//! MCAP recordings of real runs on a small embedded dataset: written, read back by the
//! trajectory reader, byte-identical at any thread count, and refused cleanly when damaged.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeMap;

mod common;

use lguvi_core::lguvi::{BuildConfig, PreparedScenes};
use lguvi_core::model::{Dataset, EpisodeId, ObjectType, Split};
use lguvi_core::recording::{self, parse_mcap_trajectories};
use lguvi_core::score::{ScoreOptions, score_split};
use raco_runtime::eval::{Perturbation, run_split, runtime_scenes, trajectories};
use raco_runtime::record::{Recording, RunRecording, record_mcap};
use raco_runtime::runner::{EpisodeRun, RunOptions, RuntimeScene, Variant};
use raco_runtime::view::SceneView;
use raco_runtime::world::SimulatedBackbone;
use serde_json::Value;

struct World {
    ds: Dataset,
    scenes: PreparedScenes,
    views: BTreeMap<String, SceneView>,
    maps: BTreeMap<String, RuntimeScene>,
    sim: SimulatedBackbone,
}

const SPLIT: Split = Split::ValUnseen;
/// A model-free variant with all three decision kinds the recorder draws (pre-stage anchor,
/// terminal move), so the test needs no bundle.
const VARIANT: Variant = Variant::NearestTypeGeometryTerminal;

fn world() -> World {
    let common::SmallWorld { ds, views, files } = common::small_world();
    let maps = runtime_scenes(&views, &Perturbation::default());
    let sim = SimulatedBackbone::new(&ds, files, 3);
    let scenes = PreparedScenes::new(&ds);
    World {
        ds,
        scenes,
        views,
        maps,
        sim,
    }
}

fn run(w: &World, variant: Variant) -> Vec<(EpisodeId, EpisodeRun)> {
    let opts = RunOptions::new(variant, false);
    run_split(&w.ds, SPLIT, &w.views, &w.maps, &w.sim, None, &opts, &|| {}).unwrap()
}

type Runs = Vec<(EpisodeId, EpisodeRun)>;

/// Runs base and the variant, scores both and records them.
fn record(w: &World) -> (Vec<u8>, Runs, Runs) {
    let base = run(w, Variant::Base);
    let var = run(w, VARIANT);
    let opts = ScoreOptions::default();
    let f_base = score_split(
        &w.ds,
        &w.scenes,
        SPLIT,
        &trajectories(&base, "b"),
        "raco-base",
        &opts,
    )
    .unwrap();
    let f_var = score_split(
        &w.ds,
        &w.scenes,
        SPLIT,
        &trajectories(&var, "v"),
        "raco-v",
        &opts,
    )
    .unwrap();
    let bytes = record_mcap(&Recording {
        split: SPLIT,
        episodes: &w.ds.splits[&SPLIT].episodes,
        scenes: &w.scenes,
        build: BuildConfig::default(),
        world: &w.views,
        maps: &w.maps,
        runs: vec![
            RunRecording {
                label: "base",
                method: "raco-base",
                variant: Variant::Base,
                role: "base",
                runs: &base,
                scores: Some(&f_base),
            },
            RunRecording {
                label: VARIANT.as_str(),
                method: "raco-v",
                variant: VARIANT,
                role: "variant",
                runs: &var,
                scores: Some(&f_var),
            },
        ],
        provenance: BTreeMap::from([("sim_seed".to_string(), "3".to_string())]),
    })
    .unwrap();
    (bytes, base, var)
}

#[test]
fn trajectories_round_trip_through_the_recording() {
    let w = world();
    let (bytes, base, var) = record(&w);
    assert!(recording::is_mcap(&bytes));
    let n = w.ds.splits[&SPLIT].episodes.len();
    assert!(n > 20, "{n}");
    for (topic, runs) in [(None, &var), (Some("/trajectory/base"), &base)] {
        let set = parse_mcap_trajectories(&bytes, topic, "r.mcap").unwrap();
        assert_eq!(set.by_episode.len(), n);
        for (id, r) in runs.iter() {
            let t = &set.by_episode[id];
            // Exact: the JSON numbers round-trip f64.
            assert_eq!(t.points, r.trajectory, "{id}");
            assert_eq!(t.stage_boundaries, r.stage_boundaries, "{id}");
        }
    }
    // The variant really differs from base somewhere (else the default topic proves nothing).
    assert!(
        base.iter()
            .zip(&var)
            .any(|(a, b)| a.1.trajectory != b.1.trajectory)
    );
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let topics: Vec<&str> = summary
        .channels
        .values()
        .map(|c| c.topic.as_str())
        .collect();
    for t in [
        "/episode",
        "/lguvi/scene",
        "/raco/anchors",
        "/raco/paths",
        "/events",
        "/trajectory/base",
        "/trajectory/nearest-type+geometry-terminal",
        "/uav/base/pose",
        "/uav/nearest-type+geometry-terminal/pose",
        "/tf",
    ] {
        assert!(topics.contains(&t), "{t} missing from {topics:?}");
    }
    let stats = summary.stats.unwrap();
    let poses = |runs: &Runs| {
        runs.iter()
            .map(|(_, r)| r.trajectory.len() as u64)
            .sum::<u64>()
    };
    for c in summary.channels.values() {
        let want = match c.topic.as_str() {
            "/events" => continue,
            "/uav/base/pose" => poses(&base),
            "/tf" => poses(&base) + poses(&var),
            t if t.starts_with("/uav/") => poses(&var),
            _ => n as u64,
        };
        assert_eq!(stats.channel_message_counts[&c.id], want, "{}", c.topic);
    }
    let md = &summary.metadata_indexes;
    assert_eq!(md.len(), 2);
    let md = md.iter().find(|m| m.name == recording::PROVENANCE).unwrap();
    let prov = mcap::read::metadata(&bytes, md).unwrap();
    assert_eq!(prov.name, recording::PROVENANCE);
    assert_eq!(prov.metadata["sim_seed"], "3");
    assert_eq!(prov.metadata["episodes"], n.to_string());
}

#[test]
fn same_bytes_at_any_thread_count() {
    let w = world();
    let mut seen: Option<Vec<u8>> = None;
    for threads in [1, 2, 8] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let (bytes, _, _) = pool.install(|| record(&w));
        match &seen {
            None => seen = Some(bytes),
            Some(b) => assert!(*b == bytes, "{threads} threads gave other bytes"),
        }
    }
}

#[test]
fn a_damaged_recording_is_one_clear_error() {
    let w = world();
    let (bytes, _, _) = record(&w);
    // Truncations at a spread of lengths, including inside the first chunk and the summary.
    let step = (bytes.len() / 97).max(1);
    for n in (0..bytes.len()).step_by(step).chain([bytes.len() - 1]) {
        let err = parse_mcap_trajectories(&bytes[..n], None, "cut.mcap")
            .expect_err("truncated")
            .to_string();
        assert!(err.starts_with("bad MCAP recording: "), "{n}: {err}");
        assert!(err.ends_with(": cut.mcap"), "{err}");
    }
    // A flipped byte in the middle of a compressed chunk: the chunk CRC or zstd notices.
    let mut b = bytes.clone();
    let mid = bytes.len() / 3;
    b[mid] ^= 0xff;
    let err = parse_mcap_trajectories(&b, None, "flip.mcap")
        .expect_err("corrupt")
        .to_string();
    assert!(
        err.contains("chunk CRC mismatch") || err.contains("does not decompress"),
        "{err}"
    );
    assert!(err.ends_with(": flip.mcap"), "{err}");
}

/// Every message of the recording as (topic, log time, JSON).
fn messages(bytes: &[u8]) -> Vec<(String, u64, Value)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let v = serde_json::from_slice(&m.data).unwrap();
            (m.channel.topic.clone(), m.log_time, v)
        })
        .collect()
}

fn ns(t: &Value) -> u64 {
    t["sec"].as_u64().unwrap() * 1_000_000_000 + t["nsec"].as_u64().unwrap()
}

fn xyz(v: &Value) -> [f64; 3] {
    [0, 1, 2].map(|i| v[["x", "y", "z"][i]].as_f64().unwrap())
}

/// The episode index: episode id → [start, end) of its window.
fn episode_index(bytes: &[u8]) -> BTreeMap<String, (u64, u64)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let md = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == recording::EPISODE_INDEX)
        .expect("an episode index");
    let md = mcap::read::metadata(bytes, md).unwrap();
    md.metadata
        .iter()
        .map(|(id, v)| {
            let v: Value = serde_json::from_str(v).unwrap();
            let (a, b) = (
                v["start_ns"].as_u64().unwrap(),
                v["end_ns"].as_u64().unwrap(),
            );
            (id.clone(), (a, b))
        })
        .collect()
}

#[test]
fn every_pose_is_a_message_and_a_transform_at_its_step() {
    let w = world();
    let (bytes, base, var) = record(&w);
    let msgs = messages(&bytes);
    let index = episode_index(&bytes);
    let eps = &w.ds.splits[&SPLIT].episodes;
    assert_eq!(index.len(), eps.len());
    // Every message lies in its episode's window; the windows are disjoint.
    let mut windows: Vec<(u64, u64)> = index.values().copied().collect();
    windows.sort();
    assert!(
        windows.windows(2).all(|p| p[0].1 <= p[1].0),
        "windows overlap"
    );
    for (topic, t, _) in &msgs {
        assert!(
            windows.iter().any(|&(a, b)| a <= *t && *t < b),
            "{topic} at {t}"
        );
    }
    for (label, runs) in [("base", &base), (VARIANT.as_str(), &var)] {
        let topic = recording::pose_topic(label);
        let frame = recording::uav_frame(label);
        for (id, run) in runs.iter() {
            let (a, b) = index[&id.to_string()];
            let inside = |m: &&(String, u64, Value)| a <= m.1 && m.1 < b;
            let poses: Vec<_> = msgs
                .iter()
                .filter(|m| m.0 == topic)
                .filter(inside)
                .collect();
            let tfs: Vec<_> = msgs
                .iter()
                .filter(|m| m.0 == "/tf" && m.2["child_frame_id"] == frame.as_str())
                .filter(inside)
                .collect();
            assert_eq!(poses.len(), run.trajectory.len(), "{label} {id}");
            assert_eq!(tfs.len(), run.trajectory.len(), "{label} {id}");
            for (i, (p, tf)) in poses.iter().zip(&tfs).enumerate() {
                let t = ns(&p.2["timestamp"]);
                assert_eq!(
                    t,
                    a + i as u64 * raco_runtime::record::STEP_NS,
                    "{label} {id} {i}"
                );
                assert_eq!((p.1, tf.1, ns(&tf.2["timestamp"])), (t, t, t));
                assert_eq!(
                    xyz(&p.2["pose"]["position"]),
                    run.trajectory[i],
                    "{label} {id}"
                );
                assert_eq!(tf.2["parent_frame_id"], "map");
                assert_eq!(tf.2["translation"], p.2["pose"]["position"]);
                assert_eq!(tf.2["rotation"], p.2["pose"]["orientation"]);
                let q = &tf.2["rotation"];
                assert_eq!((q["x"].as_f64(), q["y"].as_f64()), (Some(0.0), Some(0.0)));
            }
            // The heading follows the move: the yaw of pose 0 points at pose 1.
            if let [p0, p1, ..] = run.trajectory[..] {
                let (dx, dy) = (p1[0] - p0[0], p1[1] - p0[1]);
                if dx != 0.0 || dy != 0.0 {
                    let q = &poses[0].2["pose"]["orientation"];
                    let yaw = 2.0 * q["z"].as_f64().unwrap().atan2(q["w"].as_f64().unwrap());
                    let d = (yaw - dy.atan2(dx)).rem_euclid(std::f64::consts::TAU);
                    assert!(d.min(std::f64::consts::TAU - d) < 1e-9, "{label} {id}");
                }
            }
        }
    }
}

#[test]
fn footprints_are_extruded_to_the_objects_heights() {
    let w = world();
    let (bytes, _, _) = record(&w);
    let mut seen = 0;
    let mut maps_done = std::collections::BTreeSet::new();
    for (topic, _, msg) in messages(&bytes) {
        if topic != "/lguvi/scene" {
            continue;
        }
        let map = msg["entities"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["id"].as_str().unwrap().starts_with("map/"))
            .unwrap();
        let name = map["id"].as_str().unwrap()["map/".len()..].to_string();
        if !maps_done.insert(name.clone()) {
            continue;
        }
        let view = &w.views[&name];
        let mut tris = map["triangles"].as_array().unwrap().iter();
        let mut cubes = map["cubes"].as_array().unwrap().iter();
        for t in ObjectType::ALL {
            let objs: Vec<_> = view.objects.iter().filter(|o| o.object_type == t).collect();
            let rings: Vec<_> = objs
                .iter()
                .filter_map(|o| Some((o, o.ring.as_ref()?)))
                .collect();
            if !rings.is_empty() {
                let prim = tris.next().expect("a triangle list per object type");
                let pts: Vec<[f64; 3]> =
                    prim["points"].as_array().unwrap().iter().map(xyz).collect();
                let idx = prim["indices"].as_array().unwrap();
                assert_eq!(idx.len() % 3, 0);
                assert!(
                    idx.iter()
                        .all(|i| (i.as_u64().unwrap() as usize) < pts.len())
                );
                let mut at = 0;
                for (o, ring) in rings {
                    let n = ring.points.len();
                    let block = &pts[at..at + 2 * n];
                    at += 2 * n;
                    let lo = block.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min);
                    let hi = block.iter().map(|p| p[2]).fold(f64::NEG_INFINITY, f64::max);
                    let h = o.dimension[2];
                    assert!(
                        ((hi - lo) - h).abs() <= 0.011,
                        "object {}: {lo}..{hi}, height {h}",
                        o.id
                    );
                    assert!(
                        (lo - (o.position[2] - h / 2.0)).abs() <= 0.006,
                        "object {}",
                        o.id
                    );
                    // Bottom ring then top ring, each the footprint to 1 cm (counter-clockwise:
                    // a clockwise ring is reversed).
                    let near = |p: [f64; 3], q: [f64; 2]| {
                        (p[0] - q[0]).abs().max((p[1] - q[1]).abs()) <= 0.006
                    };
                    let fwd = (0..n).all(|k| near(block[k], ring.points[k]));
                    let rev = (0..n).all(|k| near(block[k], ring.points[n - 1 - k]));
                    assert!(
                        fwd || rev,
                        "object {}: the prism is not its footprint",
                        o.id
                    );
                    for k in 0..n {
                        assert_eq!(block[k][..2], block[n + k][..2], "object {}", o.id);
                        assert_eq!((block[k][2], block[n + k][2]), (lo, hi), "object {}", o.id);
                    }
                    seen += 1;
                }
                assert_eq!(at, pts.len(), "{t:?}: points beyond the objects' prisms");
            }
            for o in objs.iter().filter(|o| o.ring.is_none()) {
                let c = cubes.next().expect("a cube per object without a ring");
                let z = c["size"]["z"].as_f64().unwrap();
                assert!((z - o.dimension[2]).abs() <= 0.011, "object {}", o.id);
                seen += 1;
            }
        }
        assert!(
            tris.next().is_none() && cubes.next().is_none(),
            "{name}: extra volumes"
        );
    }
    assert!(seen > 50, "{seen}");
}
