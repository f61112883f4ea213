//! Tests of the whole generator (the per-part ones live beside each part).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::{BTreeMap, BTreeSet};
use std::sync::OnceLock;

use geo::{Contains, Intersects, LineString, Polygon};
use serde_json::Value;

use super::episodes::table1;
use super::text::mentions_category;
use super::*;
use crate::geometry as geom;
use crate::model::{ObjectType, SceneSplit, Split};
use crate::source::FileSource;

struct Parsed {
    src: MemSource,
    objects: Value,
    splits: Vec<(Split, Vec<Value>)>,
}

fn parse(cfg: SynthConfig) -> Parsed {
    let src = generate(&cfg).expect("generates");
    let objects = serde_json::from_slice(&src.files[paths::OBJECTS]).expect("objects parse");
    let splits = Split::ALL
        .iter()
        .map(|&sp| {
            let v: Value =
                serde_json::from_slice(&src.files[&paths::split_file(sp)]).expect("split parses");
            (sp, v.as_array().cloned().expect("array"))
        })
        .collect();
    Parsed {
        src,
        objects,
        splits,
    }
}

fn small() -> &'static Parsed {
    static P: OnceLock<Parsed> = OnceLock::new();
    P.get_or_init(|| {
        parse(SynthConfig {
            seed: DEFAULT_SEED,
            scale: DEFAULT_SCALE,
        })
    })
}

fn full() -> &'static Parsed {
    static P: OnceLock<Parsed> = OnceLock::new();
    P.get_or_init(|| {
        parse(SynthConfig {
            seed: DEFAULT_SEED,
            scale: 1.0,
        })
    })
}

fn map_of(r: &Value) -> String {
    let block = match &r["block"] {
        Value::String(s) => s.clone(),
        v => v.to_string(),
    };
    format!("{}_block_{block}", r["area"].as_str().expect("area"))
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("number")
}

fn kept(recs: &[Value]) -> Vec<&Value> {
    recs.iter()
        .filter(|r| f(&r["dist_marker_to_target"]) <= 30.0)
        .collect()
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let a = generate(&SynthConfig {
        seed: 0,
        scale: 0.05,
    })
    .expect("a");
    let b = generate(&SynthConfig {
        seed: 0,
        scale: 0.05,
    })
    .expect("b");
    let c = generate(&SynthConfig {
        seed: 1,
        scale: 0.05,
    })
    .expect("c");
    assert_eq!(a.files.len(), 8);
    assert_eq!(a.files, b.files);
    for (k, v) in &a.files {
        assert_ne!(Some(v), c.files.get(k), "{k} should depend on the seed");
    }
    assert_eq!(a.label, "embedded(seed=0, scale=0.05)");
    assert_eq!(a.describe(), a.label);
}

#[test]
fn output_does_not_depend_on_thread_count() {
    let cfg = SynthConfig {
        seed: 3,
        scale: 0.02,
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let a = one.install(|| generate(&cfg)).expect("a");
    let b = generate(&cfg).expect("b");
    assert_eq!(a.files, b.files);
}

#[test]
fn bad_scales_are_refused() {
    for s in [0.0, -1.0, 10.5, f64::NAN, f64::INFINITY] {
        let e = generate(&SynthConfig { seed: 0, scale: s });
        assert!(matches!(e, Err(SynthError::BadScale(_))), "{s}");
    }
    let msg = SynthError::BadScale(0.0).to_string();
    assert_eq!(msg, "--embedded-scale must be > 0 and at most 10 (got 0)");
}

#[test]
fn kept_counts_are_exact() {
    for (p, scale) in [(small(), 0.1), (full(), 1.0)] {
        for (sp, recs) in &p.splits {
            let k = kept(recs).len();
            assert_eq!(
                k,
                (scale * sp.paper_episodes() as f64).round() as usize,
                "{sp} at {scale}"
            );
            let extra = recs.len() - k;
            assert!(
                extra > 0 && (extra as f64 - 0.03 * k as f64).abs() <= 1.0,
                "{sp}: {extra} extra"
            );
            assert!(recs.iter().all(|r| r["split"] == sp.as_str()));
        }
    }
    let p = full();
    let counts: Vec<usize> = p.splits.iter().map(|(_, r)| kept(r).len()).collect();
    assert_eq!(counts, vec![21_878, 2_470, 2_697, 5_281]);
}

#[test]
fn type_mix_follows_table1() {
    for (p, scale) in [(small(), 0.1), (full(), 1.0)] {
        for (sp, recs) in &p.splits {
            let mut n: BTreeMap<String, usize> = BTreeMap::new();
            for r in kept(recs) {
                let o = &p.objects[map_of(r)][r["object_ids"][0].to_string()];
                *n.entry(o["object_type"].as_str().expect("type").to_string())
                    .or_default() += 1;
            }
            for (kind, want) in ObjectType::ALL.iter().zip(table1(*sp)) {
                let got = n.get(kind.as_str()).copied().unwrap_or(0) as f64;
                assert!(
                    (got - scale * want as f64).abs() <= 1.0,
                    "{sp} {kind}: {got} vs {}",
                    scale * want as f64
                );
            }
        }
    }
}

fn polygon(o: &Value) -> Polygon<f64> {
    let pts: Vec<(f64, f64)> = o["contour"]
        .as_array()
        .expect("contour")
        .iter()
        .map(|p| (f(&p[0]), f(&p[1])))
        .collect();
    Polygon::new(LineString::from(pts), vec![])
}

#[test]
fn objects_in_bounds_without_overlaps() {
    let p = small();
    let objs = p.objects.as_object().expect("maps");
    assert_eq!(objs.len(), 34);
    let mut total = 0;
    for (map, by_id) in objs {
        let meta = maps::meta(map).expect("known map");
        assert!(maps::scene_split(map).is_some());
        let b = meta.bounds;
        let list: Vec<(&String, &Value)> = by_id.as_object().expect("objects").iter().collect();
        let polys: Vec<Polygon<f64>> = list.iter().map(|(_, o)| polygon(o)).collect();
        let boxes: Vec<[f64; 4]> = list
            .iter()
            .map(|(_, o)| {
                let (c, d) = (&o["position"], &o["dimension"]);
                [
                    f(&c[0]) - f(&d[0]) / 2.0,
                    f(&c[1]) - f(&d[1]) / 2.0,
                    f(&c[0]) + f(&d[0]) / 2.0,
                    f(&c[1]) + f(&d[1]) / 2.0,
                ]
            })
            .collect();
        for (i, (key, o)) in list.iter().enumerate() {
            let c = o["contour"].as_array().expect("contour");
            assert!(
                c.len() >= 4 && c.first() != c.last(),
                "{map}/{key} open ring"
            );
            assert!(
                geom::shoelace(&c.iter().map(|p| [f(&p[0]), f(&p[1])]).collect::<Vec<_>>()) > 0.0,
                "ccw"
            );
            for p in c {
                let (x, y) = (f(&p[0]), f(&p[1]));
                assert!(
                    x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3],
                    "{map}/{key} outside bounds"
                );
            }
            let z = f(&o["position"][2]) - meta.ground_level_m;
            assert!(
                (z - f(&o["dimension"][2]) / 2.0).abs() < 2e-3,
                "{map}/{key} z"
            );
            for j in i + 1..list.len() {
                let (bi, bj) = (boxes[i], boxes[j]);
                if bi[0] > bj[2] + 0.01
                    || bj[0] > bi[2] + 0.01
                    || bi[1] > bj[3] + 0.01
                    || bj[1] > bi[3] + 0.01
                {
                    continue;
                }
                if polys[i].intersects(&polys[j]) {
                    let (ti, tj) = (o["object_type"].as_str(), list[j].1["object_type"].as_str());
                    let ok = (ti == Some("Parking")
                        && tj == Some("Car")
                        && polys[i].contains(&polys[j]))
                        || (tj == Some("Parking")
                            && ti == Some("Car")
                            && polys[j].contains(&polys[i]));
                    assert!(ok, "{map}: {key} overlaps {}", list[j].0);
                }
            }
        }
        total += list.len();
    }
    assert!(total > 6000, "{total} objects");
}

#[test]
fn objects_per_map_and_ids() {
    let p = small();
    for (map, by_id) in p.objects.as_object().expect("maps") {
        let by_id = by_id.as_object().expect("objects");
        let ids: BTreeSet<i64> = by_id
            .iter()
            .map(|(k, o)| {
                assert_eq!(
                    o["id"].as_i64().map(|i| i.to_string()).as_deref(),
                    Some(k.as_str())
                );
                assert_eq!(o["map_name"].as_str(), Some(map.as_str()));
                assert!(
                    !o["descriptions"]
                        .as_array()
                        .expect("descriptions")
                        .is_empty()
                );
                o["id"].as_i64().expect("id")
            })
            .collect();
        assert_eq!(ids.len(), by_id.len());
        assert_eq!(
            ids.iter().copied().collect::<Vec<_>>(),
            (0..by_id.len() as i64).collect::<Vec<_>>()
        );
        let mut n: BTreeMap<&str, usize> = BTreeMap::new();
        for o in by_id.values() {
            *n.entry(o["object_type"].as_str().expect("type"))
                .or_default() += 1;
        }
        assert_eq!(n.len(), 4, "{map} has every type: {n:?}");
        let b = maps::meta(map).expect("meta").bounds;
        if (b[2] - b[0]) > 380.0 && (b[3] - b[1]) > 380.0 {
            let get = |k: &str| n.get(k).copied().unwrap_or(0);
            assert!((40..=90).contains(&get("Building")), "{map} {n:?}");
            assert!((120..=300).contains(&get("Car")), "{map} {n:?}");
            assert!((6..=15).contains(&get("Parking")), "{map} {n:?}");
            assert!((4..=12).contains(&get("Ground")), "{map} {n:?}");
        }
        let named = by_id
            .values()
            .filter(|o| o["name"].as_str() != Some(""))
            .count();
        assert!(named > 0, "{map}");
    }
}

#[test]
fn records_reference_their_objects() {
    for p in [small(), full()] {
        let mut keys = BTreeSet::new();
        let mut same_text = 0;
        let mut total = 0;
        for (sp, recs) in &p.splits {
            let want = match sp {
                Split::TrainSeen | Split::ValSeen => SceneSplit::Seen,
                Split::ValUnseen => SceneSplit::ValUnseen,
                Split::TestUnseen => SceneSplit::TestUnseen,
            };
            for r in recs {
                let map = map_of(r);
                assert_eq!(maps::scene_split(&map), Some(want), "{map} in {sp}");
                let id = r["object_ids"][0].as_i64().expect("id");
                let desc = r["ann_ids"][0].as_u64().expect("desc") as usize;
                let o = &p.objects[&map][id.to_string()];
                assert!(o.is_object(), "{map}/{id} exists");
                assert!(keys.insert((map.clone(), id, desc)), "unique episode id");
                let texts = o["descriptions"].as_array().expect("descriptions");
                assert!(desc < texts.len());
                if texts[desc] == r["descriptions"][0] {
                    same_text += 1;
                }
                total += 1;
                let tp = r["target_positions"].as_array().expect("targets");
                assert_eq!(tp.last(), Some(&o["position"]));
                let m = &r["marker_positions"][0];
                assert_eq!(m[2], o["position"][2]);
                let d = (f(&m[0]) - f(&o["position"][0])).hypot(f(&m[1]) - f(&o["position"][1]));
                assert!((d - f(&r["dist_marker_to_target"])).abs() < 1e-3);
            }
        }
        let share = same_text as f64 / total as f64;
        assert!(share < 1.0 && share > 0.97, "{share}");
    }
}

#[test]
fn human_markers_within_20m_share() {
    for p in [small(), full()] {
        let all: Vec<&Value> = p.splits.iter().flat_map(|(_, r)| kept(r)).collect();
        let close = all
            .iter()
            .filter(|r| f(&r["dist_marker_to_target"]) <= 20.0)
            .count();
        let share = close as f64 / all.len() as f64;
        assert!((0.85..=0.93).contains(&share), "{share}");
        for (_, recs) in &p.splits {
            let k = kept(recs);
            let s = k
                .iter()
                .filter(|r| f(&r["dist_marker_to_target"]) <= 20.0)
                .count() as f64
                / k.len() as f64;
            assert!((0.88..=0.90).contains(&s), "{s}");
        }
    }
}

#[test]
fn descriptions_without_category_share() {
    let p = small();
    let recs: Vec<&Value> = p.splits.iter().flat_map(|(_, r)| r.iter()).collect();
    let none = recs
        .iter()
        .filter(|r| !mentions_category(r["descriptions"][0].as_str().expect("text")))
        .count();
    let share = none as f64 / recs.len() as f64;
    assert!((0.08..=0.12).contains(&share), "{share}");
    let distinct: BTreeSet<&str> = recs
        .iter()
        .filter_map(|r| r["descriptions"][0].as_str())
        .collect();
    assert!(
        distinct.len() as f64 > 0.6 * recs.len() as f64,
        "varied texts"
    );
}

#[test]
fn record_layout_variants() {
    let p = small();
    let recs: Vec<&Value> = p.splits.iter().flat_map(|(_, r)| r.iter()).collect();
    let n = recs.len() as f64;
    let ints = recs.iter().filter(|r| r["block"].is_i64()).count() as f64;
    assert!((0.15..=0.25).contains(&(ints / n)), "{}", ints / n);
    assert!(
        recs.iter()
            .all(|r| r["block"].is_i64() || r["block"].is_string())
    );
    let six = recs
        .iter()
        .filter(|r| r["trajectory"][0].as_array().map(Vec::len) == Some(6))
        .count() as f64;
    assert!((0.07..=0.13).contains(&(six / n)), "{}", six / n);
    let waypoints = recs
        .iter()
        .filter(|r| r["target_positions"].as_array().map(Vec::len) == Some(2))
        .count();
    assert!(waypoints > 0);
    for r in &recs {
        let t = r["trajectory"].as_array().expect("trajectory");
        assert!((15..=80).contains(&t.len()), "{}", t.len());
        assert!(
            t.iter()
                .all(|p| matches!(p.as_array().map(Vec::len), Some(5 | 6)))
        );
        let meta = maps::meta(&map_of(r)).expect("meta");
        let agl0 = f(&t[0][2]) - meta.ground_level_m;
        assert!((79.0..=151.0).contains(&agl0), "{agl0}");
        let agl1 = f(&t[t.len() - 1][2]) - meta.ground_level_m;
        assert!((29.0..=61.0).contains(&agl1), "{agl1}");
        let ds = f(&r["dist_start_to_target"]);
        let b = meta.bounds;
        if (b[2] - b[0]) > 380.0 && (b[3] - b[1]) > 380.0 {
            assert!((60.0..=200.0).contains(&ds), "{ds}");
        }
        assert!((0.0..=5.0).contains(&f(&r["total_score"])));
    }
}

#[test]
fn appearance_and_manifest() {
    let p = small();
    let app: Value = serde_json::from_slice(&p.src.files[paths::APPEARANCE]).expect("appearance");
    for (map, by_id) in p.objects.as_object().expect("maps") {
        for (id, o) in by_id.as_object().expect("objects") {
            let a = &app[map][id];
            let v = a["appearance"].as_array().expect("vector");
            assert_eq!(v.len(), APPEARANCE_DIM);
            let norm: f64 = v.iter().map(|x| f(x) * f(x)).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-4);
            let attrs = a["attributes"].as_object().expect("attributes");
            assert!(["small", "medium", "large"].contains(&attrs["size"].as_str().expect("size")));
            let keys: Vec<&str> = attrs.keys().map(String::as_str).collect();
            let want: &[&str] = match o["object_type"].as_str().expect("type") {
                "Car" => &["body", "colour", "size"],
                "Building" => &["colour", "roof", "shape", "size"],
                "Parking" => &["cover", "size", "surface"],
                _ => &["kind", "size", "surface"],
            };
            assert_eq!(keys, want);
        }
    }
    // Attributes and appearance depend on the map only, not on the number of episodes.
    assert_eq!(
        p.src.files[paths::APPEARANCE],
        full().src.files[paths::APPEARANCE]
    );
    let m: Value = serde_json::from_slice(&p.src.files[paths::SYNTH_MANIFEST]).expect("manifest");
    assert_eq!(m["generator"], GENERATOR_VERSION);
    assert_eq!(m["seed"], 0);
    assert_eq!(m["scale"], 0.1);
    assert_eq!(m["maps"], 34);
    assert_eq!(m["episodes_after_marker_filter"]["test_unseen"], 528);
    assert_eq!(
        m["records"]["train_seen"].as_u64(),
        Some(p.splits[0].1.len() as u64)
    );
    let n_obj: u64 = ["Building", "Car", "Ground", "Parking"]
        .iter()
        .map(|k| m["objects"][k].as_u64().expect("n"))
        .sum();
    let total: usize = p
        .objects
        .as_object()
        .expect("maps")
        .values()
        .map(|v| v.as_object().map_or(0, |o| o.len()))
        .sum();
    assert_eq!(n_obj as usize, total);
    let proc: Value =
        serde_json::from_slice(&p.src.files[paths::PROCESSED_DESCRIPTIONS]).expect("processed");
    for (map, by_id) in p.objects.as_object().expect("maps") {
        for (id, o) in by_id.as_object().expect("objects") {
            let entries = proc[map][id].as_array().expect("entries");
            assert_eq!(
                entries.len(),
                o["descriptions"].as_array().map_or(0, Vec::len)
            );
            assert!(entries.iter().all(|e| e["target"].is_string()
                && e["landmarks"].is_array()
                && e["surroundings"].is_array()));
        }
    }
}

#[test]
fn write_to_dir_writes_the_same_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = SynthConfig {
        seed: 2,
        scale: 0.01,
    };
    let src = write_to_dir(&cfg, dir.path()).expect("writes");
    for (rel, bytes) in &src.files {
        assert_eq!(
            &std::fs::read(dir.path().join(rel)).expect("read back"),
            bytes,
            "{rel}"
        );
    }
    let blocked = dir.path().join("cityrefer/objects.json/x");
    let e = write_to_dir(&cfg, &blocked);
    assert!(matches!(e, Err(SynthError::Io { .. })));
}

#[test]
fn the_loader_reads_it_without_issues() {
    use crate::loader::{LoadOptions, load_dataset};
    let p = small();
    let ds = load_dataset(&p.src, &LoadOptions::default()).expect("loads under the refuse policy");
    assert!(
        ds.object_issues.is_empty(),
        "{:?}",
        ds.object_issues.first()
    );
    assert_eq!(ds.scenes.len(), 34);
    for (sp, recs) in &p.splits {
        let s = &ds.splits[sp];
        assert!(s.issues.is_empty());
        assert_eq!(s.records_read, recs.len());
        assert_eq!(s.episodes.len(), kept(recs).len());
        assert_eq!(s.marker_filtered, recs.len() - s.episodes.len());
    }
    assert_eq!(ds.source, "embedded(seed=0, scale=0.1)");
}
