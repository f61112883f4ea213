//! Fuzz-target bodies for raco-runtime's input parsers (see `docs/fuzzing.md`): the model
//! bundle's `manifest.json`, the replay backbone's JSONL, the `--perturb` spec and the embedded
//! dataset's appearance file. Like `lguvi_core::fuzzing`, each function runs the real code path
//! and asserts the contract (`Ok` or a clean one-line error naming the file, never a panic;
//! cheap invariants on `Ok`); `tests/fuzz_corpus.rs` replays the committed corpus through them.
#![allow(clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use lguvi_core::fuzzing::FIXTURE_OBJECTS;
use lguvi_core::loader::{LoadOptions, load_dataset};
use lguvi_core::model::Dataset;
use lguvi_core::source::{MemSource, paths};

use crate::backbone::ReplayBackbone;
use crate::bundle::{Bundle, BundleError};
use crate::eval::Perturbation;
use crate::models::THRESHOLD_NAMES;
use crate::runner::expected_models;
use crate::stages::selector_features;
use crate::view::{SceneView, load_appearance, scene_views};
use crate::world::load_world_files;

/// The embedded dataset's generator manifest, read beside a fuzzed appearance file.
const SYNTH_MANIFEST: &str = include_str!("fuzzing_synth_manifest.json");

/// The committed bundle: a fuzzed manifest is checked against its real model files.
fn bundle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/embedded")
}

fn one_line(msg: &str, names: &str) {
    assert!(!msg.contains('\n'), "multi-line error: {msg:?}");
    assert!(msg.contains(names), "error does not name {names}: {msg}");
}

/// `manifest.json` of a model bundle, against the runtime's feature lists (32-dimensional
/// image features, as the embedded dataset has), with the committed bundle's model files.
pub fn manifest(data: &[u8]) {
    // `Bundle::load` reads the manifest as UTF-8 text; other bytes are a read error there.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let sel = selector_features(32);
    let sel_refs: Vec<&str> = sel.iter().map(String::as_str).collect();
    let dir = bundle_dir();
    for require_all in [true, false] {
        let expected = expected_models(&sel_refs, require_all);
        let path = dir.join("manifest.json");
        match Bundle::from_manifest(&dir, path.clone(), text, &expected) {
            Ok(b) => {
                assert_eq!(b.manifest_path(), path);
                assert!(b.provenance().is_object());
                for m in b.models() {
                    assert!(!m.features.is_empty());
                    assert_eq!(m.schema_hash.len(), 16);
                    assert_eq!(m.sha256.len(), 64);
                    assert!(m.path.starts_with(&dir), "model file outside the bundle");
                }
                for e in expected.iter().filter(|e| e.required) {
                    assert!(
                        b.model(e.name).is_some(),
                        "required model {} absent",
                        e.name
                    );
                }
                let _ = b
                    .thresholds()
                    .keys()
                    .all(|k| THRESHOLD_NAMES.contains(&k.as_str()));
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.contains('\n'), "multi-line error: {msg:?}");
                let names_file = match &e {
                    BundleError::MissingFile { .. }
                    | BundleError::ReadFile { .. }
                    | BundleError::Sha256 { .. } => msg.contains(".onnx") || msg.contains('/'),
                    _ => msg.ends_with("manifest.json"),
                };
                assert!(names_file, "error does not name its file: {msg}");
            }
        }
    }
}

/// The replay backbone's JSONL (`raco-cli eval --backbone replay:FILE`). What parses must
/// write back (`to_jsonl`) and parse again to the same records.
pub fn backbone_jsonl(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match ReplayBackbone::from_jsonl_text(text, "fuzz.jsonl") {
        Ok(replay) => {
            let records: Vec<_> = replay.records().values().cloned().collect();
            for r in &records {
                assert!(r.coarse_goal.iter().all(|v| v.is_finite()));
                assert!(r.object_scores.iter().all(|(_, s)| s.is_finite()));
                assert!(r.text_feature.iter().flatten().all(|v| v.is_finite()));
                assert!(r.handoff.iter().flatten().all(|v| v.is_finite()));
                assert!(r.stage2.iter().flatten().flatten().all(|v| v.is_finite()));
            }
            let bytes = ReplayBackbone::to_jsonl(None, &records).expect("records serialise");
            let text = String::from_utf8(bytes).expect("JSON is UTF-8");
            let again = ReplayBackbone::from_jsonl_text(&text, "again.jsonl")
                .unwrap_or_else(|e| panic!("written records do not parse again: {e}"));
            assert_eq!(
                again.records(),
                replay.records(),
                "records do not round-trip"
            );
        }
        Err(e) => one_line(&e.to_string(), "fuzz.jsonl"),
    }
}

/// The fixture's objects (three maps of the embedded dataset) and their runtime map views.
fn fixture() -> &'static (Dataset, BTreeMap<String, SceneView>) {
    static FIXTURE: OnceLock<(Dataset, BTreeMap<String, SceneView>)> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let src = MemSource {
            files: [(
                paths::OBJECTS.to_string(),
                FIXTURE_OBJECTS.as_bytes().to_vec(),
            )]
            .into(),
            label: "fixture".into(),
        };
        let opts = LoadOptions {
            splits: vec![],
            ..LoadOptions::default()
        };
        let ds = load_dataset(&src, &opts).expect("the fuzz fixture loads");
        let views = scene_views(&ds, None);
        (ds, views)
    })
}

fn view_is_finite(v: &SceneView) -> bool {
    v.flight_z.is_finite()
        && v.objects.iter().all(|o| {
            o.position.iter().all(|x| x.is_finite())
                && o.reference.iter().all(|x| x.is_finite())
                && o.area_m2.is_finite()
                && o.ring
                    .iter()
                    .flat_map(|r| &r.points)
                    .all(|p| p[0].is_finite() && p[1].is_finite())
        })
}

/// The `--perturb` spec, applied to the fixture's map views.
pub fn perturb_spec(data: &[u8]) {
    let Ok(spec) = std::str::from_utf8(data) else {
        return;
    };
    match Perturbation::parse(spec, 7) {
        Ok(p) => {
            assert!((0.0..=1.0).contains(&p.delete) && (0.0..=1.0).contains(&p.category));
            assert!(p.position_sigma_m.is_finite() && p.position_sigma_m >= 0.0);
            let (_, views) = fixture();
            for v in views.values() {
                let out = p.apply(v);
                assert_eq!(out, p.apply(v), "perturbation is not deterministic");
                assert!(out.objects.len() <= v.objects.len());
                if p.delete == 0.0 {
                    assert_eq!(out.objects.len(), v.objects.len());
                }
                assert!(view_is_finite(&out), "perturbed map has a non-finite value");
            }
        }
        Err(e) => one_line(&e.to_string(), "perturbation"),
    }
}

/// `lguvi_synth/object_appearance.json`, read by both its readers (the runtime map's image
/// features in `view.rs`, the simulated backbone's attributes in `world.rs`).
pub fn appearance(data: &[u8]) {
    let src = MemSource {
        files: [
            (paths::APPEARANCE.to_string(), data.to_vec()),
            (
                paths::SYNTH_MANIFEST.to_string(),
                SYNTH_MANIFEST.as_bytes().to_vec(),
            ),
        ]
        .into(),
        label: "fuzz".into(),
    };
    match load_appearance(&src) {
        Ok(table) => {
            let table = table.expect("the file is present");
            for vectors in table.values().flat_map(|m| m.values()) {
                assert!(
                    vectors.iter().all(|x| x.is_finite()),
                    "non-finite appearance value"
                );
            }
            let (ds, _) = fixture();
            let views = scene_views(ds, Some(&table));
            assert!(views.values().all(view_is_finite));
        }
        Err(e) => one_line(&e.to_string(), "fuzz:"),
    }
    match load_world_files(&src) {
        Ok(world) => {
            let (table, seed) = world.expect("both files are present");
            assert_eq!(seed, 0);
            let _ = table.len();
        }
        Err(e) => one_line(&e.to_string(), "fuzz:"),
    }
}
