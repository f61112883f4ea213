//! MCAP recordings of real runs on a small embedded dataset: written, read back by the
//! trajectory reader, byte-identical at any thread count, and refused cleanly when damaged.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeMap;

use lguvi_core::lguvi::{BuildConfig, PreparedScenes};
use lguvi_core::loader::{LoadOptions, load_dataset};
use lguvi_core::model::{Dataset, EpisodeId, Split};
use lguvi_core::recording::{self, parse_mcap_trajectories};
use lguvi_core::score::{ScoreOptions, score_split};
use lguvi_core::synth::{SynthConfig, generate};
use raco_runtime::eval::{Perturbation, run_split, runtime_scenes, trajectories};
use raco_runtime::record::{Recording, RunRecording, record_mcap};
use raco_runtime::runner::{EpisodeRun, RunOptions, RuntimeScene, Variant};
use raco_runtime::view::{SceneView, load_appearance, scene_views};
use raco_runtime::world::{SimulatedBackbone, load_world_files};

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
    let src = generate(&SynthConfig {
        seed: 5,
        scale: 0.02,
    })
    .unwrap();
    let ds = load_dataset(&src, &LoadOptions::default()).unwrap();
    let app = load_appearance(&src).unwrap();
    let views = scene_views(&ds, app.as_ref());
    let maps = runtime_scenes(&views, &Perturbation::default());
    let sim = SimulatedBackbone::new(&ds, load_world_files(&src).unwrap(), 3);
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
    ] {
        assert!(topics.contains(&t), "{t} missing from {topics:?}");
    }
    let stats = summary.stats.unwrap();
    for c in summary.channels.values() {
        if c.topic != "/events" {
            assert_eq!(stats.channel_message_counts[&c.id], n as u64, "{}", c.topic);
        }
    }
    let md = &summary.metadata_indexes;
    assert_eq!(md.len(), 1);
    let prov = mcap::read::metadata(&bytes, &md[0]).unwrap();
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
