//! Fuzz-target bodies for lguvi-core's input parsers (see `docs/fuzzing.md`).
//!
//! Each function takes the raw bytes of one input file, runs them through the same code path as
//! `raco-cli` (the loader behind a [`MemSource`], the trajectory parser, then the builder and
//! the scorer on whatever loaded) and asserts the parser's contract: it returns `Ok` or a clean
//! error — never a panic — and what it returns on `Ok` satisfies cheap invariants (finite
//! coordinates, consistent accounting, both bad-record policies agreeing). A violated contract
//! panics, which is what the fuzzer reports as a crash.
//!
//! The cargo-fuzz targets in `fuzz/` call these functions, and a stable `#[test]`
//! (`tests/it/fuzz_corpus.rs`) replays every committed corpus and regression file through them,
//! so the corpus is a regression suite of `cargo test` without a nightly toolchain.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::sync::OnceLock;

use crate::lguvi::{BuildConfig, PreparedScenes, build_split, contour_report};
use crate::loader::{BadRecordPolicy, LoadError, LoadOptions, load_dataset};
use crate::model::{Dataset, Split};
use crate::score::{ScoreError, ScoreOptions, score_split};
use crate::source::{MemSource, paths};
use crate::stats::Bootstrap;
use crate::trajectories::{TrajectoryError, TrajectorySet, parse_trajectories, teacher};

/// Objects of three maps of the embedded dataset (written by `fuzz/make_seeds.py`): the split
/// and trajectory targets load their episodes against them.
pub const FIXTURE_OBJECTS: &str = include_str!("fixture_objects.json");
/// Eight test_unseen episodes on the fixture's maps: the trajectory targets score against them.
pub const FIXTURE_TEST_UNSEEN: &str = include_str!("fixture_test_unseen.json");

/// The split the split-file target reads its input as.
pub const FUZZ_SPLIT: Split = Split::TestUnseen;

fn source(files: &[(&str, &[u8])]) -> MemSource {
    MemSource {
        files: files
            .iter()
            .map(|(p, b)| (p.to_string(), b.to_vec()))
            .collect(),
        label: "fuzz".into(),
    }
}

fn options(policy: BadRecordPolicy, splits: Vec<Split>) -> LoadOptions {
    LoadOptions {
        on_bad_record: policy,
        splits,
        ..LoadOptions::default()
    }
}

/// An error must be one line that names the file.
fn check_error(e: &LoadError) {
    let msg = e.to_string();
    assert!(!msg.contains('\n'), "multi-line error: {msg:?}");
    assert!(msg.contains("fuzz:"), "error does not name the file: {msg}");
}

/// Loads `src` under both policies and checks that they agree: the same scan errors, and under
/// `Refuse` exactly the first issue `Skip` reported (or success when it reported none).
fn load_both(src: &MemSource, splits: Vec<Split>) -> Option<Dataset> {
    let skip = load_dataset(src, &options(BadRecordPolicy::Skip, splits.clone()));
    let refuse = load_dataset(src, &options(BadRecordPolicy::Refuse, splits));
    match (skip, refuse) {
        (Err(a), Err(b)) => {
            check_error(&a);
            assert_eq!(
                a.to_string(),
                b.to_string(),
                "policies disagree on a file error"
            );
            assert!(a.issue().is_none(), "Skip returned a record error: {a}");
            None
        }
        (Ok(_), Err(e)) if e.issue().is_none() => {
            panic!("Refuse failed with a file error Skip did not see: {e}")
        }
        (Err(e), Ok(_)) => panic!("Skip failed where Refuse loaded: {e}"),
        (Ok(ds), refused) => {
            let first = ds
                .object_issues
                .first()
                .or_else(|| ds.splits.values().find_map(|s| s.issues.first()));
            match (first, refused) {
                (None, Ok(_)) => {}
                (Some(i), Err(e)) => {
                    check_error(&e);
                    assert_eq!(e.issue(), Some(i), "Refuse stopped at another record");
                }
                (None, Err(e)) => panic!("Refuse failed but Skip saw no issue: {e}"),
                (Some(i), Ok(_)) => panic!("Refuse loaded a file with a bad record: {i}"),
            }
            for i in ds
                .object_issues
                .iter()
                .chain(ds.splits.values().flat_map(|s| &s.issues))
            {
                let line = i.to_string();
                assert!(!line.contains('\n'), "multi-line issue: {line:?}");
            }
            check_dataset(&ds);
            Some(ds)
        }
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn check_dataset(ds: &Dataset) {
    for (map, scene) in &ds.scenes {
        assert_eq!(&scene.map_name, map);
        assert!(scene.objects.windows(2).all(|w| w[0].id < w[1].id));
        for o in &scene.objects {
            assert!(
                finite(&o.position) && finite(&o.dimension),
                "object {}",
                o.id
            );
            assert!(o.contour.iter().all(|p| finite(p)), "object {}", o.id);
        }
    }
    for (split, s) in &ds.splits {
        assert_eq!(
            s.records_read,
            s.episodes.len() + s.marker_filtered + s.issues.len(),
            "accounting of {split}"
        );
        for e in &s.episodes {
            assert_eq!(e.split, *split);
            assert!(!e.trajectory.is_empty());
            assert!(
                e.trajectory
                    .iter()
                    .all(|p| finite(&p.xyz) && p.yaw_rad.is_finite() && p.pitch_rad.is_finite())
            );
            assert!(e.marker_positions.iter().all(|p| finite(p)));
            assert!(finite(&e.target_position));
            let scene = ds.scenes.get(&e.id.map_name).expect("episode map loaded");
            assert!(scene.get(e.id.object_id).is_some(), "episode target loaded");
        }
    }
}

/// Builds every loaded split and scores its teacher flights (a few bootstrap samples).
fn build_and_score(ds: &Dataset) {
    let scenes = PreparedScenes::new(ds);
    let _ = contour_report(&scenes);
    let cfg = BuildConfig::default();
    for (split, s) in &ds.splits {
        let recs = build_split(&scenes, &s.episodes, &cfg, true).expect("loaded episodes build");
        assert_eq!(recs.len(), s.episodes.len());
        for r in &recs {
            assert!(r.candidate_pool.len() <= cfg.pool_cap);
            assert_eq!(r.candidate_pool.first(), Some(&r.object_id));
            assert!(r.hard_distractors.len() <= cfg.max_hard_distractors);
            assert!(!r.hard_distractors.contains(&r.object_id));
        }
        if s.episodes.is_empty() {
            continue;
        }
        score(ds, &scenes, *split, &teacher(&s.episodes));
    }
}

fn score(ds: &Dataset, scenes: &PreparedScenes, split: Split, trajs: &TrajectorySet) {
    let opts = ScoreOptions {
        bootstrap: Bootstrap {
            samples: 8,
            seed: 0,
        },
        allow_missing: true,
        ..ScoreOptions::default()
    };
    match score_split(ds, scenes, split, trajs, "fuzz", &opts) {
        Ok(file) => {
            assert!(file.episodes.len() <= ds.splits[&split].episodes.len());
            // The result file must serialise (NaN would not).
            serde_json::to_string(&file).expect("score file serialises");
        }
        Err(ScoreError::NothingToScore { .. }) => {}
        Err(e) => panic!("scoring failed: {e}"),
    }
}

/// `cityrefer/objects.json`.
pub fn objects_json(data: &[u8]) {
    let src = source(&[(paths::OBJECTS, data)]);
    if let Some(ds) = load_both(&src, vec![]) {
        build_and_score(&ds);
    }
}

/// `cityrefer/processed_descriptions.json` beside an empty `objects.json`.
pub fn processed_descriptions(data: &[u8]) {
    let src = source(&[
        (paths::OBJECTS, b"{}"),
        (paths::PROCESSED_DESCRIPTIONS, data),
    ]);
    if let Some(ds) = load_both(&src, vec![]) {
        for descs in ds.processed_descriptions.iter().flat_map(|m| m.values()) {
            let _ = descs.len();
        }
    }
}

/// `citynav/citynav_test_unseen.json` beside the fixture's `objects.json`, then built and its
/// teacher flights scored.
pub fn split_file(data: &[u8]) {
    let rel = paths::split_file(FUZZ_SPLIT);
    let src = source(&[(paths::OBJECTS, FIXTURE_OBJECTS.as_bytes()), (&rel, data)]);
    if let Some(ds) = load_both(&src, vec![FUZZ_SPLIT]) {
        build_and_score(&ds);
    }
}

/// The fixture dataset and its prepared scenes, loaded once.
fn fixture() -> &'static (Dataset, PreparedScenes) {
    static FIXTURE: OnceLock<(Dataset, PreparedScenes)> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let rel = paths::split_file(FUZZ_SPLIT);
        let src = source(&[
            (paths::OBJECTS, FIXTURE_OBJECTS.as_bytes()),
            (&rel, FIXTURE_TEST_UNSEEN.as_bytes()),
        ]);
        let ds = load_dataset(&src, &options(BadRecordPolicy::Refuse, vec![FUZZ_SPLIT]))
            .expect("the fuzz fixture loads");
        let scenes = PreparedScenes::new(&ds);
        (ds, scenes)
    })
}

/// A trajectory file (format detection included, as `raco-cli score --trajectories` reads it),
/// scored against the fixture's episodes when it parses.
fn trajectories(data: &[u8]) {
    let read = parse_trajectories(data, "fuzz.traj");
    if let Ok(set) = &read {
        // A JSONL file without records is an error; an empty `trajectory_logs` (or a recording
        // without episodes) is not.
        assert!(!set.by_episode.is_empty() || set.format != "native_jsonl");
    }
    check_trajectories(read, "fuzz.traj");
}

/// The contract of every trajectory reader: a set of finite, non-empty trajectories that scores
/// against the fixture, or one error line that names the file.
fn check_trajectories(read: Result<TrajectorySet, TrajectoryError>, file: &str) {
    match read {
        Ok(set) => {
            for t in set.by_episode.values() {
                assert!(!t.points.is_empty());
                assert!(t.points.iter().all(|p| finite(p)));
            }
            let (ds, scenes) = fixture();
            score(ds, scenes, FUZZ_SPLIT, &set);
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.contains('\n'), "multi-line error: {msg:?}");
            assert!(msg.ends_with(file), "error does not name the file: {msg}");
        }
    }
}

/// Native trajectory JSONL (`raco-cli score --trajectories runs.jsonl`).
pub fn trajectory_jsonl(data: &[u8]) {
    trajectories(data);
}

/// CityNav/HETT result JSON with `trajectory_logs` (the same entry point as
/// [`trajectory_jsonl`]: format detection is part of the path; the corpora differ).
pub fn citynav_result_json(data: &[u8]) {
    trajectories(data);
}

/// An MCAP recording (`raco-cli score --trajectories runs.mcap`): the reader over both
/// trajectory channels (the variant's by default, and the base run's), then, when it reads, the
/// points are checked and the set scored against the fixture's episodes (their ids differ, so
/// every trajectory is an extra one: the scorer's bookkeeping is what runs).
pub fn mcap(data: &[u8]) {
    let base = crate::recording::trajectory_topic("base");
    for topic in [None, Some(base.as_str())] {
        check_trajectories(
            crate::trajectories::parse_trajectories_from(data, "fuzz.mcap", topic),
            "fuzz.mcap",
        );
    }
}

fn corpus_files(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out: Vec<std::path::PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd.filter_map(|e| e.ok().map(|e| e.path())).collect(),
        Err(_) => Vec::new(),
    };
    out.retain(|p| p.is_file());
    out.sort();
    out
}

/// Runs `body` on every committed corpus and regression file of `target` (`fuzz/corpus/<target>/`,
/// `fuzz/regressions/<target>/` of this repository) and names each file that panics: the stable
/// `cargo test` replay of both crates' fuzz targets.
pub fn replay_corpus(target: &str, body: fn(&[u8])) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let corpus = corpus_files(&root.join("corpus").join(target));
    assert!(
        corpus.len() >= 3,
        "fuzz/corpus/{target} is missing or nearly empty ({} files)",
        corpus.len()
    );
    let mut all = corpus;
    all.extend(corpus_files(&root.join("regressions").join(target)));
    let failed: Vec<String> = all
        .iter()
        .filter(|p| match std::fs::read(p) {
            Ok(data) => std::panic::catch_unwind(|| body(&data)).is_err(),
            Err(_) => true,
        })
        .map(|p| p.display().to_string())
        .collect();
    assert!(
        failed.is_empty(),
        "{target}: {} inputs panic or cannot be read: {failed:#?}",
        failed.len()
    );
}
