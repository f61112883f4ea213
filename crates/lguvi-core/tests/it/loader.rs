//! The loader on the hand-written fixtures (`tests/fixtures/citynav_{clean,dirty}`, see
//! `tests/fixtures/README.md`) and on small in-memory datasets.

use std::collections::BTreeMap;
use std::f64::consts::FRAC_PI_4;

use lguvi_core::loader::{BadRecordPolicy, LoadError, LoadOptions, load_dataset};
use lguvi_core::source::{DirSource, FileSource, MemSource, paths};
use lguvi_core::{Dataset, ObjectType, Split};
use sha2::{Digest, Sha256};

const CLEAN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/citynav_clean"
);
const DIRTY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/fixtures/citynav_dirty"
);
const B1: &str = "birmingham_block_1";
const B5: &str = "birmingham_block_5";
const VAL_SEEN: &str = "citynav/citynav_val_seen.json";

fn skip() -> LoadOptions {
    LoadOptions {
        on_bad_record: BadRecordPolicy::Skip,
        ..LoadOptions::default()
    }
}

fn val_seen_only(mut o: LoadOptions) -> LoadOptions {
    o.splits = vec![Split::ValSeen];
    o
}

fn clean() -> Dataset {
    load_dataset(&DirSource::new(CLEAN), &LoadOptions::default()).unwrap()
}

fn dirty_skip() -> Dataset {
    load_dataset(&DirSource::new(DIRTY), &val_seen_only(skip())).unwrap()
}

/// A copy of a fixture directory in memory, so tests can edit single files.
fn mem_copy(root: &str) -> MemSource {
    let mut files = BTreeMap::new();
    let dir = DirSource::new(root);
    for rel in [
        paths::OBJECTS.to_string(),
        paths::PROCESSED_DESCRIPTIONS.to_string(),
        paths::split_file(Split::TrainSeen),
        paths::split_file(Split::ValSeen),
        paths::split_file(Split::ValUnseen),
        paths::split_file(Split::TestUnseen),
    ] {
        if let Some(b) = dir.read(&rel).unwrap() {
            files.insert(rel, b);
        }
    }
    MemSource {
        files,
        label: "mem".into(),
    }
}

fn replace(src: &mut MemSource, rel: &str, from: &str, to: &str) {
    let f = src.files.get_mut(rel).unwrap();
    let text = String::from_utf8_lossy(f).into_owned();
    assert!(text.contains(from), "{rel} contains {from}");
    // Keep invalid bytes: replace on the raw bytes.
    let pos = f
        .windows(from.len())
        .position(|w| w == from.as_bytes())
        .unwrap();
    f.splice(pos..pos + from.len(), to.bytes());
}

/// Objects: `{ map: { "<id>": object } }` from JSON snippets.
fn mem(files: &[(&str, &str)]) -> MemSource {
    MemSource {
        files: files
            .iter()
            .map(|(p, t)| (p.to_string(), t.as_bytes().to_vec()))
            .collect(),
        label: "mem".into(),
    }
}

const OBJ_CAR: &str = r#"{"map_name": "birmingham_block_1", "id": 1, "name": "", "object_type": "Car",
  "position": [160.5, 540.2, 10.8], "dimension": [4.6, 1.9, 1.5], "descriptions": ["a car", "the car"],
  "contour": [[158, 539], [163, 539], [163, 541], [158, 541]]}"#;

fn objects_with(extra: &str) -> String {
    format!(r#"{{"birmingham_block_1": {{"1": {OBJ_CAR}{extra}}}}}"#)
}

fn episode(fields: &[(&str, &str)]) -> String {
    let mut base: Vec<(String, String)> = [
        ("area", r#""birmingham""#),
        ("block", "1"),
        ("object_ids", "[1]"),
        ("ann_ids", "[0]"),
        ("descriptions", r#"["the white car"]"#),
        (
            "trajectory",
            "[[60.0, 450.0, 60.0, 0.5, -0.1], [150.0, 530.0, 40.0, 0.7, -0.2]]",
        ),
        ("marker_positions", "[[161.0, 540.0, 10.8]]"),
        ("target_positions", "[[160.5, 540.2, 10.8]]"),
        ("total_score", "0.8"),
        ("dist_marker_to_target", "0.54"),
        ("split", r#""val_seen""#),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    for (k, v) in fields {
        match base.iter_mut().find(|(bk, _)| bk == k) {
            Some(slot) if *v == "<absent>" => slot.1 = String::new(),
            Some(slot) => slot.1 = v.to_string(),
            None => base.push((k.to_string(), v.to_string())),
        }
    }
    let body: Vec<String> = base
        .iter()
        .filter(|(_, v)| !v.is_empty())
        .map(|(k, v)| format!("\"{k}\": {v}"))
        .collect();
    format!("{{{}}}", body.join(", "))
}

fn one_split(objects: &str, records: &[String]) -> MemSource {
    let arr = format!("[{}]", records.join(",\n"));
    mem(&[(paths::OBJECTS, objects), (VAL_SEEN, &arr)])
}

fn load_skip(src: &MemSource) -> Dataset {
    load_dataset(src, &val_seen_only(skip())).unwrap()
}

// ---------------------------------------------------------------- clean fixture

#[test]
fn clean_fixture_loads_with_default_options() {
    let ds = clean();
    assert_eq!(ds.scenes.len(), 2);
    for map in [B1, B5] {
        let scene = &ds.scenes[map];
        assert_eq!(scene.map_name, map);
        assert_eq!(scene.objects.len(), 6);
        let ids: Vec<i64> = scene.objects.iter().map(|o| o.id).collect();
        assert_eq!(ids, vec![0, 1, 2, 3, 4, 5]);
        for t in ObjectType::ALL {
            assert!(
                scene.objects.iter().any(|o| o.object_type == t),
                "{map} has a {t}"
            );
        }
    }
    assert!(ds.object_issues.is_empty());
    assert_eq!(ds.scenes[B1].get(0).unwrap().name, "Victoria Square House");
    assert_eq!(ds.scenes[B1].get(5).unwrap().contour.len(), 6);

    let counts: Vec<(Split, usize, usize, usize, usize)> = ds
        .splits
        .iter()
        .map(|(s, e)| {
            (
                *s,
                e.records_read,
                e.marker_filtered,
                e.episodes.len(),
                e.issues.len(),
            )
        })
        .collect();
    assert_eq!(
        counts,
        vec![
            (Split::TrainSeen, 0, 0, 0, 0),
            (Split::ValSeen, 5, 1, 4, 0),
            (Split::ValUnseen, 3, 0, 3, 0),
            (Split::TestUnseen, 0, 0, 0, 0),
        ]
    );
    let vs = &ds.splits[&Split::ValSeen].episodes;
    assert_eq!(
        vs.iter().map(|e| e.record_index).collect::<Vec<_>>(),
        vec![0, 1, 2, 4]
    );
    // Block as int, as string and as "block_1": all the same map.
    for e in vs {
        assert_eq!(
            (e.area.as_str(), e.block.as_str(), e.id.map_name.as_str()),
            ("birmingham", "1", B1)
        );
        assert_eq!(e.split, Split::ValSeen);
    }
    assert_eq!(vs[0].id.to_string(), "('birmingham_block_1', 0, 0)");
    assert_eq!(vs[2].id.to_string(), "('birmingham_block_1', 3, 1)");
    assert_eq!(vs[0].target_position, [120.0, 520.0, 25.0]);
    assert_eq!(vs[0].marker_positions, vec![[121.2, 519.1, 25.0]]);
    assert_eq!(vs[0].trajectory.len(), 5);
    assert_eq!(vs[3].trajectory.len(), 4);
    assert_eq!(vs[0].total_score, 0.9);
    // dist_start_to_target: present, absent, null.
    assert_eq!(vs[0].dist_start_to_target, Some(92.195445));
    assert_eq!(vs[3].dist_start_to_target, None);
    let vu = &ds.splits[&Split::ValUnseen].episodes;
    assert_eq!(vu[2].dist_start_to_target, None);
    assert!(vu.iter().all(|e| e.id.map_name == B5 && e.block == "5"));

    let pd = ds.processed_descriptions.as_ref().unwrap();
    assert_eq!(pd[B1].keys().copied().collect::<Vec<_>>(), vec![0, 1, 3]);
    assert_eq!(pd[B1][&0][0].landmarks, vec!["clock tower", "square"]);
    assert_eq!(pd[B1][&3][0].target, "car park");
    assert!(pd[B1][&3][0].surroundings.is_empty());
    assert_eq!(pd[B5][&0].len(), 1);

    assert_eq!(ds.source, DirSource::new(CLEAN).describe());
    assert_eq!(ds.data_hash.len(), 64);
    assert!(
        ds.data_hash
            .bytes()
            .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
    );
}

#[test]
fn five_and_six_tuple_poses() {
    let ds = clean();
    let vs = &ds.splits[&Split::ValSeen].episodes;
    // 5-tuple: yaw and pitch as written.
    let p = vs[0].trajectory[0];
    assert_eq!(p.xyz, [60.0, 450.0, 60.027]);
    assert_eq!((p.yaw_rad, p.pitch_rad), (0.86217, -0.1));
    // 6-tuple [x, y, z, dx, dy, dz] = [.., 1, 1, -sqrt 2]: yaw 45°, pitch −45°.
    let p = ds.splits[&Split::ValUnseen].episodes[1].trajectory[0];
    assert_eq!(p.xyz, [450.0, 850.0, 59.036]);
    assert!((p.yaw_rad - FRAC_PI_4).abs() < 1e-12, "{}", p.yaw_rad);
    assert!((p.pitch_rad + FRAC_PI_4).abs() < 1e-12, "{}", p.pitch_rad);
    // The other poses of that 6-tuple trajectory point at the target.
    let e = &vs[1];
    for p in &e.trajectory[..e.trajectory.len() - 1] {
        let to = (e.target_position[1] - p.xyz[1]).atan2(e.target_position[0] - p.xyz[0]);
        assert!((p.yaw_rad - to).abs() < 1e-4, "{} vs {to}", p.yaw_rad);
        // dz = sin(-0.1) over a unit horizontal direction: pitch = atan(sin(-0.1)).
        assert!(
            (p.pitch_rad - (-0.1f64).sin().atan()).abs() < 1e-5,
            "{}",
            p.pitch_rad
        );
    }
}

#[test]
fn marker_filter_flag_and_threshold() {
    let off = LoadOptions {
        marker_filter: false,
        ..LoadOptions::default()
    };
    let ds = load_dataset(&DirSource::new(CLEAN), &off).unwrap();
    let vs = &ds.splits[&Split::ValSeen];
    assert_eq!(
        (vs.records_read, vs.marker_filtered, vs.episodes.len()),
        (5, 0, 5)
    );
    assert_eq!(vs.episodes[3].dist_marker_to_target, 35.0);

    let wide = LoadOptions {
        marker_filter_m: 35.0,
        ..LoadOptions::default()
    };
    let ds = load_dataset(&DirSource::new(CLEAN), &wide).unwrap();
    // The filter is strict: 35.0 > 35.0 is false.
    assert_eq!(ds.splits[&Split::ValSeen].episodes.len(), 5);
    let tight = LoadOptions {
        marker_filter_m: 1.0,
        ..LoadOptions::default()
    };
    let ds = load_dataset(&DirSource::new(CLEAN), &tight).unwrap();
    let vs = &ds.splits[&Split::ValSeen];
    assert_eq!((vs.marker_filtered, vs.episodes.len()), (5, 0));
}

#[test]
fn legacy_instruction_flag() {
    let ds = clean();
    let e = &ds.splits[&Split::ValSeen].episodes[2];
    assert_eq!(e.instruction, "the parking lot with 2 cars in it");
    let legacy = LoadOptions {
        legacy_instruction: true,
        ..LoadOptions::default()
    };
    let ds = load_dataset(&DirSource::new(CLEAN), &legacy).unwrap();
    let vs = &ds.splits[&Split::ValSeen].episodes;
    assert_eq!(vs[2].instruction, "The parking lot with two cars in it.");
    assert_eq!(vs[1].instruction, "A white hatchback next to the red car.");
    for e in vs {
        let obj = ds.scenes[&e.id.map_name].get(e.id.object_id).unwrap();
        assert_eq!(e.instruction, obj.descriptions[e.id.desc_id as usize]);
    }
}

#[test]
fn legacy_instruction_out_of_range_is_an_issue() {
    let src = one_split(
        &objects_with(""),
        &[
            episode(&[("ann_ids", "[7]")]),
            episode(&[("ann_ids", "[-1]"), ("descriptions", "[]")]),
            episode(&[("ann_ids", "[1]"), ("descriptions", "<absent>")]),
        ],
    );
    let legacy = LoadOptions {
        legacy_instruction: true,
        ..val_seen_only(skip())
    };
    let ds = load_dataset(&src, &legacy).unwrap();
    let s = &ds.splits[&Split::ValSeen];
    let got: Vec<(usize, &str)> = s
        .issues
        .iter()
        .map(|i| (i.index, i.field.as_str()))
        .collect();
    assert_eq!(got, vec![(0, "ann_ids[0]"), (1, "ann_ids[0]")]);
    assert!(
        s.issues[0].reason.contains("description id 7 out of range"),
        "{}",
        s.issues[0].reason
    );
    assert_eq!(s.episodes.len(), 1);
    assert_eq!(s.episodes[0].instruction, "the car");
    // Without the flag, empty or missing record descriptions are issues.
    let ds = load_skip(&src);
    let got: Vec<(usize, &str, &str)> = ds.splits[&Split::ValSeen]
        .issues
        .iter()
        .map(|i| (i.index, i.field.as_str(), i.reason.as_str()))
        .collect();
    assert_eq!(
        got,
        vec![
            (1, "descriptions", "must not be empty"),
            (2, "descriptions", "missing field")
        ]
    );
}

// ---------------------------------------------------------------- dirty fixture

/// (record index, episode key, field, message fragment): the README table.
const DIRTY_ISSUES: [(usize, &str, &str, &str); 10] = [
    (
        1,
        "('birmingham_block_1', 1, 0)",
        "descriptions[0]",
        "invalid UTF-8",
    ),
    (
        2,
        "('birmingham_block_1', 2, 0)",
        "target_positions",
        "missing field",
    ),
    (
        3,
        "('birmingham_block_1', 0, 1)",
        "trajectory[1][2]",
        "coordinate is not a finite number",
    ),
    (
        6,
        "('cambridge_block_99', 0, 0)",
        "block",
        "unknown map `cambridge_block_99`",
    ),
    (
        7,
        "('birmingham_block_1', 42, 0)",
        "object_ids[0]",
        "object id 42 not in objects.json for map birmingham_block_1",
    ),
    (
        9,
        "('birmingham_block_1', 1, 1)",
        "ann_ids[0]",
        "duplicate episode, first at record 8",
    ),
    (
        10,
        "('birmingham_block_1', 2, 1)",
        "trajectory[0][0]",
        "invalid type: string \"61.0\", expected a finite number",
    ),
    (
        11,
        "('birmingham_block_1', 2, 1)",
        "trajectory[2]",
        "pose has 4 numbers",
    ),
    (
        12,
        "('birmingham_block_1', 5, 0)",
        "object_ids[0]",
        "object id 5 not in objects.json for map birmingham_block_1",
    ),
    (
        15,
        "('birmingham_block_1', 4, 1)",
        "split",
        "split `val_unseen` does not match the file's split `val_seen`",
    ),
];

#[test]
fn dirty_fixture_under_skip_reports_every_bad_record() {
    let ds = dirty_skip();
    let file = DirSource::new(DIRTY).display(VAL_SEEN);
    let s = &ds.splits[&Split::ValSeen];
    assert_eq!(s.issues.len(), DIRTY_ISSUES.len(), "{:#?}", s.issues);
    for (issue, (index, key, field, fragment)) in s.issues.iter().zip(DIRTY_ISSUES) {
        assert_eq!(issue.index, index, "{issue}");
        assert_eq!(issue.key.as_deref(), Some(key), "{issue}");
        assert_eq!(issue.field, field, "{issue}");
        assert!(
            issue.reason.contains(fragment),
            "{issue}: wanted {fragment:?}"
        );
        assert_eq!(issue.file, file);
    }
    // The bad byte's offset is the file's.
    let bytes = std::fs::read(&file).unwrap();
    let off: usize = s.issues[0]
        .reason
        .rsplit("byte ")
        .next()
        .and_then(|t| t.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(bytes[off], 0xFF);
}

#[test]
fn dirty_fixture_counts() {
    let ds = dirty_skip();
    let s = &ds.splits[&Split::ValSeen];
    assert_eq!(
        (s.records_read, s.marker_filtered, s.episodes.len()),
        (16, 1, 5)
    );
    let kept: Vec<usize> = s.episodes.iter().map(|e| e.record_index).collect();
    assert_eq!(kept, vec![0, 4, 5, 8, 14]);
    // "NaN" inside a string is text, not a number.
    assert_eq!(
        s.episodes[4].instruction,
        "The building whose sign reads NaN Infinity."
    );
    // The first of the duplicate pair is kept, with its own score.
    assert_eq!(s.episodes[3].total_score, 0.9);
    assert_eq!(ds.splits.len(), 1);
    assert!(ds.processed_descriptions.is_none());

    // Objects: the unknown type is dropped; degenerate and bow-tie contours load as read.
    assert_eq!(ds.object_issues.len(), 1);
    let oi = &ds.object_issues[0];
    assert_eq!(
        (oi.index, oi.key.as_deref(), oi.field.as_str()),
        (5, Some("birmingham_block_1/5"), "object_type")
    );
    assert!(oi.reason.contains("unknown object type `Tree`"), "{oi}");
    assert_eq!(oi.file, DirSource::new(DIRTY).display(paths::OBJECTS));
    let scene = &ds.scenes[B1];
    assert_eq!(scene.objects.len(), 5);
    assert!(scene.get(5).is_none());
    assert_eq!(
        scene.get(3).unwrap().contour,
        vec![[200.0, 595.0], [238.0, 598.0]]
    );
    assert_eq!(
        scene.get(4).unwrap().contour,
        vec![
            [151.0, 538.0],
            [175.0, 552.0],
            [175.0, 538.0],
            [151.0, 552.0]
        ]
    );
    let on_contour_objects: Vec<i64> = s
        .episodes
        .iter()
        .filter(|e| [3, 4].contains(&e.id.object_id))
        .map(|e| e.id.object_id)
        .collect();
    assert_eq!(on_contour_objects, vec![3, 4]);
}

#[test]
fn refuse_returns_the_first_issue() {
    // objects.json is read first: its bad record is the first issue.
    let err = load_dataset(
        &DirSource::new(DIRTY),
        &val_seen_only(LoadOptions::default()),
    )
    .unwrap_err();
    let objects = DirSource::new(DIRTY).display(paths::OBJECTS);
    let msg = err.to_string();
    assert!(
        msg.starts_with(
            "record 5 (`birmingham_block_1/5`), field `object_type`: unknown object type"
        ),
        "{msg}"
    );
    assert!(msg.ends_with(&format!(": {objects}")), "{msg}");
    assert!(!msg.contains('\n'));
    assert!(matches!(err, LoadError::BadRecord(_)));
    assert_eq!(err.issue().unwrap().index, 5);

    // With that object fixed, the first bad episode record (the invalid byte) is the error.
    let mut src = mem_copy(DIRTY);
    replace(&mut src, paths::OBJECTS, "\"Tree\"", "\"Building\"");
    let err = load_dataset(&src, &val_seen_only(LoadOptions::default())).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with(
            "record 1 (`('birmingham_block_1', 1, 0)`), field `descriptions[0]`: invalid UTF-8"
        ),
        "{msg}"
    );
    assert!(
        msg.ends_with(": mem:citynav/citynav_val_seen.json"),
        "{msg}"
    );
    let i = err.issue().unwrap();
    assert_eq!((i.index, i.field.as_str()), (1, "descriptions[0]"));

    // And under Skip the fixed object is kept, so record 12 loads.
    let ds = load_dataset(&src, &val_seen_only(skip())).unwrap();
    assert!(ds.object_issues.is_empty());
    let s = &ds.splits[&Split::ValSeen];
    assert_eq!(s.issues.len(), DIRTY_ISSUES.len() - 1);
    assert!(s.episodes.iter().any(|e| e.record_index == 12));
}

#[test]
fn refuse_names_a_nan_coordinate() {
    let src = one_split(
        &objects_with(""),
        &[
            episode(&[]),
            episode(&[
                ("ann_ids", "[1]"),
                ("trajectory", "[[1, 2, 3, 0, 0], [4, NaN, 6, 0, 0]]"),
            ]),
        ],
    );
    let err = load_dataset(&src, &val_seen_only(LoadOptions::default())).unwrap_err();
    assert_eq!(
        err.to_string(),
        "record 1 (`('birmingham_block_1', 1, 1)`), field `trajectory[1][1]`: coordinate is not a \
         finite number: mem:citynav/citynav_val_seen.json"
    );
}

#[test]
fn missing_files() {
    // All four splits requested by default; the dirty fixture has only val_seen.
    let err = load_dataset(&DirSource::new(DIRTY), &skip()).unwrap_err();
    let train = DirSource::new(DIRTY).display(&paths::split_file(Split::TrainSeen));
    assert!(matches!(err, LoadError::MissingFile { .. }));
    assert_eq!(
        err.to_string(),
        format!("required file is missing: {train}")
    );

    let mut src = mem_copy(CLEAN);
    src.files.remove(paths::OBJECTS);
    let err = load_dataset(&src, &LoadOptions::default()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "required file is missing: mem:cityrefer/objects.json"
    );

    // An unrequested split may be missing; processed descriptions are optional.
    let mut src = mem_copy(CLEAN);
    src.files.remove(&paths::split_file(Split::ValUnseen));
    src.files.remove(paths::PROCESSED_DESCRIPTIONS);
    let opts = LoadOptions {
        splits: vec![Split::ValSeen, Split::TestUnseen, Split::ValSeen],
        ..LoadOptions::default()
    };
    let ds = load_dataset(&src, &opts).unwrap();
    assert_eq!(
        ds.splits.keys().copied().collect::<Vec<_>>(),
        vec![Split::ValSeen, Split::TestUnseen]
    );
    assert!(ds.processed_descriptions.is_none());
    assert!(load_dataset(&src, &LoadOptions::default()).is_err());

    let opts = LoadOptions {
        splits: vec![],
        ..LoadOptions::default()
    };
    let ds = load_dataset(&src, &opts).unwrap();
    assert!(ds.splits.is_empty());
    assert_eq!(ds.scenes.len(), 2);
}

#[test]
fn hash_only_splits_are_hashed_like_loaded_ones_but_not_parsed() {
    let all = clean();
    let val = LoadOptions {
        splits: vec![Split::ValSeen],
        hash_only: vec![Split::TestUnseen, Split::TrainSeen, Split::ValUnseen],
        ..LoadOptions::default()
    };
    let ds = load_dataset(&DirSource::new(CLEAN), &val).unwrap();
    // The whole dataset's hash, in whatever order the lists name the splits.
    assert_eq!(ds.data_hash, all.data_hash);
    assert_eq!(
        ds.splits.keys().copied().collect::<Vec<_>>(),
        vec![Split::ValSeen]
    );
    assert_eq!(
        ds.splits[&Split::ValSeen].episodes,
        all.splits[&Split::ValSeen].episodes
    );
    assert_eq!(ds.scenes, all.scenes);
    // Without the hash-only splits the hash is another one: it covers what was read.
    let alone = load_dataset(
        &DirSource::new(CLEAN),
        &val_seen_only(LoadOptions::default()),
    );
    assert_ne!(alone.unwrap().data_hash, all.data_hash);
    // A split in both lists is loaded.
    let both = LoadOptions {
        splits: vec![Split::ValSeen],
        hash_only: vec![Split::ValSeen, Split::TestUnseen],
        ..LoadOptions::default()
    };
    let ds = load_dataset(&DirSource::new(CLEAN), &both).unwrap();
    assert_eq!(
        ds.splits.keys().copied().collect::<Vec<_>>(),
        vec![Split::ValSeen]
    );

    // A hash-only file is never parsed: a bad record in it does not stop the others loading…
    let mut src = mem_copy(CLEAN);
    let vu = paths::split_file(Split::ValUnseen);
    let text = String::from_utf8(src.files[&vu].clone()).unwrap();
    let bad = text.replacen("\"trajectory\"", "\"trajectorX\"", 1);
    src.files.insert(vu.clone(), bad.into_bytes());
    let ds = load_dataset(&src, &val).unwrap();
    assert_eq!(
        ds.splits[&Split::ValSeen].episodes,
        all.splits[&Split::ValSeen].episodes
    );
    assert!(ds.object_issues.is_empty() && ds.splits[&Split::ValSeen].issues.is_empty());
    let err = load_dataset(&src, &LoadOptions::default()).unwrap_err();
    assert!(err.to_string().contains("citynav_val_unseen.json"), "{err}");
    src.files.insert(vu, text.into_bytes());
    // …nor does a file cut in half…
    let mut src = mem_copy(CLEAN);
    let f = src
        .files
        .get_mut(&paths::split_file(Split::TestUnseen))
        .unwrap();
    f.truncate(f.len() / 2);
    let ds = load_dataset(&src, &val).unwrap();
    assert_eq!(
        ds.splits[&Split::ValSeen].episodes,
        all.splits[&Split::ValSeen].episodes
    );
    assert_ne!(ds.data_hash, all.data_hash, "the hash covers its bytes");
    // …while loading it is an error naming it.
    let err = load_dataset(&src, &LoadOptions::default()).unwrap_err();
    assert!(
        err.to_string().contains("citynav_test_unseen.json"),
        "{err}"
    );
    // But it must exist, like a loaded one.
    src.files.remove(&paths::split_file(Split::TestUnseen));
    let err = load_dataset(&src, &val).unwrap_err();
    assert_eq!(
        err.to_string(),
        "required file is missing: mem:citynav/citynav_test_unseen.json"
    );
}

#[test]
fn unsplittable_files_are_errors_naming_the_file() {
    let mut src = mem_copy(CLEAN);
    let f = src.files.get_mut(VAL_SEEN).unwrap();
    f.truncate(f.len() / 2);
    let err = load_dataset(&src, &skip()).unwrap_err();
    assert!(matches!(err, LoadError::Scan { .. }));
    let msg = err.to_string();
    assert!(
        msg.starts_with("file is truncated (element 2) at byte"),
        "{msg}"
    );
    assert!(
        msg.ends_with(": mem:citynav/citynav_val_seen.json"),
        "{msg}"
    );

    let src = mem(&[(paths::OBJECTS, "{}"), (VAL_SEEN, "{\"a\": 1}")]);
    let err = load_dataset(&src, &val_seen_only(skip())).unwrap_err();
    assert_eq!(
        err.to_string(),
        "expected a JSON array (`[`), found `{` at byte 0: mem:citynav/citynav_val_seen.json"
    );
    let src = mem(&[
        (paths::OBJECTS, r#"{"birmingham_block_1": [1, 2]}"#),
        (VAL_SEEN, "[]"),
    ]);
    let err = load_dataset(&src, &val_seen_only(skip())).unwrap_err();
    assert_eq!(
        err.to_string(),
        "expected a JSON object (`{`), found `[` (element 0) at byte 23: mem:cityrefer/objects.json"
    );
    let src = mem(&[(paths::OBJECTS, "{}"), (VAL_SEEN, "[1] [2]")]);
    let err = load_dataset(&src, &val_seen_only(skip())).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("unexpected `[` after the end of the value at byte 4")
    );
}

#[test]
fn episode_shape_issues() {
    let cases: Vec<(String, &str, &str)> = vec![
        (
            episode(&[("trajectory", "[]")]),
            "trajectory",
            "must not be empty",
        ),
        (
            episode(&[("object_ids", "[]")]),
            "object_ids",
            "must not be empty",
        ),
        (
            episode(&[("ann_ids", "[]")]),
            "ann_ids",
            "must not be empty",
        ),
        (
            episode(&[("marker_positions", "[]")]),
            "marker_positions",
            "must not be empty",
        ),
        (
            episode(&[("marker_positions", "[[1, 2]]")]),
            "marker_positions[0]",
            "expected 3 numbers",
        ),
        (
            episode(&[("target_positions", "[]")]),
            "target_positions",
            "must not be empty",
        ),
        (
            episode(&[("target_positions", "[[1, 2, 3], [1, 2, 3, 4]]")]),
            "target_positions[1]",
            "expected 3 numbers",
        ),
        (
            episode(&[("block", "1.5")]),
            "block",
            "invalid type: floating point",
        ),
        (episode(&[("block", r#""""#)]), "block", "empty block"),
        (
            episode(&[("block", r#""block_77""#)]),
            "block",
            "unknown map `birmingham_block_77`",
        ),
        (
            episode(&[("area", "3")]),
            "area",
            "invalid type: integer `3`",
        ),
        (
            episode(&[("total_score", "Infinity")]),
            "total_score",
            "value is not a finite number",
        ),
        (
            episode(&[("dist_marker_to_target", "-Infinity")]),
            "dist_marker_to_target",
            "not a finite",
        ),
        (
            episode(&[("dist_start_to_target", r#""far""#)]),
            "dist_start_to_target",
            "invalid type",
        ),
        (
            episode(&[("object_ids", r#"["1"]"#)]),
            "object_ids[0]",
            "invalid type: string",
        ),
        (
            episode(&[("trajectory", "[[1, 2, 3, 4, 5, 6, 7]]")]),
            "trajectory[0]",
            "pose has 7 numbers",
        ),
        (
            episode(&[("descriptions", "[null]")]),
            "descriptions[0]",
            "invalid type: null",
        ),
        (
            "[1, 2]".to_string(),
            ".",
            "expected a JSON object, found `[`",
        ),
        ("\"text\"".to_string(), ".", "expected a JSON object"),
        (
            episode(&[("split", r#""test""#)]),
            "split",
            "split `test` does not match",
        ),
    ];
    let records: Vec<String> = cases.iter().map(|(r, _, _)| r.clone()).collect();
    let ds = load_skip(&one_split(&objects_with(""), &records));
    let s = &ds.splits[&Split::ValSeen];
    assert_eq!(s.records_read, cases.len());
    assert_eq!(s.issues.len(), cases.len(), "{:#?}", s.issues);
    for (i, (issue, (_, field, fragment))) in s.issues.iter().zip(&cases).enumerate() {
        assert_eq!(issue.index, i);
        assert_eq!(issue.field, *field, "{issue}");
        assert!(
            issue.reason.contains(fragment),
            "{issue}: wanted {fragment:?}"
        );
    }
    // Keys are made out where the key fields parse, even when another field does not.
    assert_eq!(
        s.issues[0].key.as_deref(),
        Some("('birmingham_block_1', 1, 0)")
    );
    assert_eq!(s.issues[1].key, None);
    assert_eq!(
        s.issues[9].key.as_deref(),
        Some("('birmingham_block_77', 1, 0)")
    );
    assert_eq!(s.issues[17].key, None);
}

#[test]
fn object_issues_and_keys() {
    let bad = |id_key: &str, body: &str| format!(r#", "{id_key}": {body}"#);
    let obj = |fields: &str| {
        format!(
            r#"{{"map_name": "birmingham_block_1", "name": null, "object_type": "Ground",
            "descriptions": [], "dimension": [1, 1, 1], {fields}}}"#
        )
    };
    let mut extra = String::new();
    extra += &bad(
        "2",
        &obj(r#""id": 3, "position": [1, 2, 3], "contour": []"#),
    ); // 1
    extra += &bad(
        "x",
        &obj(r#""id": 4, "position": [1, 2, 3], "contour": []"#),
    ); // 2
    extra += &bad("5", &obj(r#""id": 5, "position": [1, 2], "contour": []"#)); // 3
    extra += &bad(
        "6",
        &obj(r#""id": 6, "position": [1, 2, 3], "contour": [[1, 2], [3, 4, 5]]"#),
    ); // 4
    extra += &bad(
        "7",
        &obj(r#""id": 7, "position": [1, 2, NaN], "contour": []"#),
    ); // 5
    extra += &bad(
        "1",
        &obj(r#""id": 1, "position": [1, 2, 3], "contour": []"#),
    ); // 6: duplicate
    extra += &bad(
        "8",
        r#"{"map_name": "cambridge_block_4", "id": 8, "name": "", "object_type": "Car",
        "position": [1, 2, 3], "dimension": [1, 1, 1], "descriptions": [], "contour": []}"#,
    ); // 7
    extra += &bad("9", &obj(r#""id": 9, "position": [1, 2, 3]"#)); // 8
    extra += &bad(
        "10",
        &obj(r#""id": 10, "position": [1, 2, 3], "contour": [[1, 2]]"#),
    ); // 9: ok
    let objects = format!(
        r#"{{"birmingham_block_1": {{"1": {OBJ_CAR}{extra}}}, "cambridge_block_4": {{}}}}"#
    );
    let src = one_split(&objects, &[episode(&[])]);
    let ds = load_skip(&src);
    let got: Vec<(usize, &str, &str)> = ds
        .object_issues
        .iter()
        .map(|i| (i.index, i.key.as_deref().unwrap(), i.field.as_str()))
        .collect();
    assert_eq!(
        got,
        vec![
            (1, "birmingham_block_1/2", "id"),
            (2, "birmingham_block_1/x", "id"),
            (3, "birmingham_block_1/5", "position"),
            (4, "birmingham_block_1/6", "contour[1]"),
            (5, "birmingham_block_1/7", "position[2]"),
            (6, "birmingham_block_1/1", "id"),
            (7, "birmingham_block_1/8", "map_name"),
            (8, "birmingham_block_1/9", "contour"),
        ],
        "{:#?}",
        ds.object_issues
    );
    let reasons: Vec<&str> = ds.object_issues.iter().map(|i| i.reason.as_str()).collect();
    assert_eq!(reasons[0], "id 3 does not match its key `2`");
    assert_eq!(
        reasons[1],
        "key `x` is not an integer object id written plainly (no spaces, sign or leading zeros)"
    );
    assert_eq!(reasons[2], "expected 3 numbers [x, y, z], got 2");
    assert_eq!(reasons[4], "coordinate is not a finite number");
    assert_eq!(reasons[5], "duplicate object id 1, first at record 0");
    assert_eq!(
        reasons[6],
        "map_name `cambridge_block_4` does not match its key `birmingham_block_1`"
    );
    assert_eq!(reasons[7], "missing field");
    let scene = &ds.scenes[B1];
    assert_eq!(
        scene.objects.iter().map(|o| o.id).collect::<Vec<_>>(),
        vec![1, 10]
    );
    assert_eq!(scene.get(10).unwrap().name, "");
    assert_eq!(scene.get(1).unwrap().object_type, ObjectType::Car);
    assert!(ds.scenes["cambridge_block_4"].objects.is_empty());
    assert_eq!(ds.splits[&Split::ValSeen].episodes.len(), 1);

    let err = load_dataset(&src, &val_seen_only(LoadOptions::default())).unwrap_err();
    assert_eq!(
        err.to_string(),
        "record 1 (`birmingham_block_1/2`), field `id`: id 3 does not match its key `2`: \
         mem:cityrefer/objects.json"
    );
}

#[test]
fn processed_description_issues() {
    let pd = r#"{"birmingham_block_1": {"1": [{"target": "car"}], "2": [{"landmarks": []}],
        "x": [], "3": {"target": "car"}, "1": [], "4": [{"target": "car", "landmarks": ["a", 5]}]}}"#;
    let src = mem(&[
        (paths::OBJECTS, &objects_with("")),
        (paths::PROCESSED_DESCRIPTIONS, pd),
        (VAL_SEEN, "[]"),
    ]);
    let ds = load_skip(&src);
    let got: Vec<(usize, &str, &str)> = ds
        .object_issues
        .iter()
        .map(|i| (i.index, i.field.as_str(), i.reason.as_str()))
        .collect();
    assert_eq!(got[0], (1, "[0].target", "missing field"));
    assert_eq!(got[1], (2, ".", "key `x` is not an integer object id"));
    assert_eq!((got[2].0, got[2].1), (3, "."));
    assert!(got[2].2.starts_with("invalid type: map"), "{}", got[2].2);
    assert_eq!(
        got[3],
        (4, ".", "duplicate entry for object 1, first at record 0")
    );
    assert_eq!((got[4].0, got[4].1), (5, "[0].landmarks[1]"));
    assert_eq!(got.len(), 5);
    assert!(
        ds.object_issues
            .iter()
            .all(|i| i.file == "mem:cityrefer/processed_descriptions.json")
    );
    let pd = ds.processed_descriptions.unwrap();
    assert_eq!(pd[B1].len(), 1);
    assert_eq!(pd[B1][&1][0].target, "car");

    let err = load_dataset(&src, &val_seen_only(LoadOptions::default())).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("record 1 (`birmingham_block_1/2`), field `[0].target`")
    );
}

#[test]
fn data_hash_covers_the_files_read_in_order() {
    let src = mem_copy(CLEAN);
    let opts = LoadOptions {
        splits: vec![Split::ValUnseen, Split::ValSeen],
        ..LoadOptions::default()
    };
    let ds = load_dataset(&src, &opts).unwrap();
    let mut h = Sha256::new();
    for rel in [
        paths::OBJECTS.to_string(),
        paths::PROCESSED_DESCRIPTIONS.to_string(),
        paths::split_file(Split::ValSeen),
        paths::split_file(Split::ValUnseen),
    ] {
        h.update(rel.as_bytes());
        h.update([0u8]);
        h.update(&src.files[&rel]);
    }
    let want: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(ds.data_hash, want);
    assert_eq!(ds.source, "mem");

    // The same files from disk hash the same; one changed byte changes it.
    let disk = load_dataset(&DirSource::new(CLEAN), &opts).unwrap();
    assert_eq!(disk.data_hash, want);
    let mut changed = src.clone();
    replace(&mut changed, VAL_SEEN, "0.75", "0.76");
    assert_ne!(load_dataset(&changed, &opts).unwrap().data_hash, want);
    assert_ne!(clean().data_hash, want);
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let clean = load_dataset(&DirSource::new(CLEAN), &LoadOptions::default()).unwrap();
            let dirty = load_dataset(&DirSource::new(DIRTY), &val_seen_only(skip())).unwrap();
            let refused = load_dataset(
                &DirSource::new(DIRTY),
                &val_seen_only(LoadOptions::default()),
            )
            .unwrap_err()
            .to_string();
            // Many records, so rayon really splits the work.
            let big: Vec<String> = (0..2000)
                .map(|i| match i % 7 {
                    3 => episode(&[
                        ("ann_ids", &format!("[{i}]")),
                        ("trajectory", "[[1, 2, NaN, 0, 0]]"),
                    ]),
                    5 => episode(&[("ann_ids", &format!("[{}]", i - 1))]),
                    _ => episode(&[("ann_ids", &format!("[{i}]"))]),
                })
                .collect();
            let big = load_skip(&one_split(&objects_with(""), &big));
            format!("{clean:?}\n{dirty:?}\n{refused}\n{big:?}")
        })
    };
    let one = run(1);
    assert_eq!(one, run(4));
    assert_eq!(one, run(3));
}
