//! ONNX parity and bundle refusal tests against the committed toy bundle
//! (`tests/data/toy_bundle`, written by `python/tools/make_test_models.py`): the classifier
//! against scikit-learn's predict_proba, the token scorer against numpy, and every way a
//! bundle is refused.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use raco_runtime::bundle::{Bundle, BundleError, ExpectedModel, schema_hash};
use raco_runtime::onnx::{self, Model, ModelKind, OrtError};
use rayon::prelude::*;
use serde_json::Value;
use sha2::{Digest, Sha256};

const GATE_FEATURES: [&str; 6] = ["f0", "f1", "f2", "f3", "f4", "f5"];
const TOKEN_FEATURES: [&str; 3] = ["t0", "t1", "t2"];
const TOLERANCE: f32 = 1e-5;

fn bundle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/toy_bundle")
}

fn expected() -> [ExpectedModel<'static>; 2] {
    [
        ExpectedModel {
            name: "toy_gate",
            kind: ModelKind::Classifier,
            features: &GATE_FEATURES,
            required: true,
        },
        ExpectedModel {
            name: "toy_scorer",
            kind: ModelKind::TokenScorer,
            features: &TOKEN_FEATURES,
            required: true,
        },
    ]
}

fn read_json(name: &str) -> Value {
    let text = std::fs::read_to_string(bundle_dir().join(name)).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The held-out rows, row-major, null = NaN.
fn clf_rows() -> (Vec<f32>, usize) {
    let json = read_json("clf_rows.json");
    let d = json["n_features"].as_u64().unwrap() as usize;
    let rows: Vec<f32> = json["rows"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter())
        .map(|v| v.as_f64().map_or(f32::NAN, |x| x as f32))
        .collect();
    (rows, d)
}

fn f32_list(value: &Value) -> Vec<f32> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect()
}

fn assert_close(got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= TOLERANCE,
            "value {i}: got {g}, expected {w}"
        );
    }
}

fn load() -> Bundle {
    Bundle::load(&bundle_dir(), &expected()).unwrap()
}

/// A writable copy of the toy bundle.
fn copy_bundle() -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(bundle_dir()).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), tmp.path().join(entry.file_name())).unwrap();
    }
    tmp
}

fn edit_manifest(dir: &Path, edit: impl FnOnce(&mut Value)) {
    let path = dir.join("manifest.json");
    let mut manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut manifest);
    std::fs::write(&path, serde_json::to_string_pretty(&manifest).unwrap()).unwrap();
}

fn load_error(dir: &Path, expected: &[ExpectedModel]) -> (BundleError, String) {
    let err = Bundle::load(dir, expected).unwrap_err();
    let text = err.to_string();
    assert!(!text.contains('\n'), "one line: {text}");
    (err, text)
}

#[test]
fn classifier_matches_sklearn() {
    let (rows, d) = clf_rows();
    assert_eq!(d, 6);
    assert!(
        rows.iter().any(|x| x.is_nan()),
        "the fixture must exercise NaN routing"
    );
    let want = f32_list(&read_json("clf_expected.json")["p_class1"]);
    assert_eq!(want.len(), 30);

    let pool = load().open_pool().unwrap();
    let got = pool
        .with(|w| w.predict_proba("toy_gate", &rows, d))
        .unwrap();
    assert_close(&got, &want);
    assert!(got.iter().any(|p| *p < 0.3) && got.iter().any(|p| *p > 0.7));

    // The first row has both NaN columns; check it alone too (a batch of one).
    assert!(rows[1].is_nan() && rows[4].is_nan());
    let first = pool
        .with(|w| w.predict_proba("toy_gate", &rows[..d], d))
        .unwrap();
    assert_close(&first, &want[..1]);
    let empty = pool.with(|w| w.predict_proba("toy_gate", &[], d)).unwrap();
    assert!(empty.is_empty());
}

#[test]
fn token_scorer_matches_numpy() {
    let case = read_json("scorer_cases.json");
    let (b, k, t) = (
        case["b"].as_u64().unwrap() as usize,
        case["k"].as_u64().unwrap() as usize,
        case["t"].as_u64().unwrap() as usize,
    );
    let tokens = f32_list(&case["tokens"]);
    let mask: Vec<bool> = case["mask"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_bool().unwrap())
        .collect();
    let want = f32_list(&case["scores"]);
    assert!(mask.contains(&false) && mask.contains(&true));

    let pool = load().open_pool().unwrap();
    let got = pool
        .with(|w| w.score_tokens("toy_scorer", &tokens, &mask, b, k, t))
        .unwrap();
    assert_close(&got, &want);
    for (score, real) in got.iter().zip(&mask) {
        assert_eq!(
            *score == -1e9,
            !real,
            "masked candidates score -1e9, real ones do not"
        );
    }

    let bad = pool.with(|w| w.score_tokens("toy_scorer", &tokens, &mask[1..], b, k, t));
    assert!(matches!(bad, Err(OrtError::Input { .. })), "{bad:?}");
}

#[test]
fn pool_gives_the_same_values_on_many_threads() {
    let (rows, d) = clf_rows();
    let pool = load().open_pool().unwrap();
    let serial: Vec<f32> = rows
        .chunks(d)
        .map(|row| pool.with(|w| w.predict_proba("toy_gate", row, d)).unwrap()[0])
        .collect();

    let threads = 4;
    let workers = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let parallel: Vec<f32> = workers.install(|| {
        (0..20)
            .into_par_iter()
            .flat_map_iter(|_| rows.chunks(d).collect::<Vec<_>>())
            .map(|row| pool.with(|w| w.predict_proba("toy_gate", row, d)).unwrap()[0])
            .collect()
    });
    assert_eq!(parallel.len(), 20 * serial.len());
    for chunk in parallel.chunks(serial.len()) {
        assert_eq!(
            chunk,
            serial.as_slice(),
            "same sessions settings, same values"
        );
    }
    let created = pool.workers_created();
    assert!(
        (1..=threads + 1).contains(&created),
        "{created} sets of sessions"
    );
}

#[test]
fn bundle_exposes_manifest_contents() {
    let bundle = load();
    assert_eq!(bundle.dir(), bundle_dir());
    assert_eq!(bundle.threshold("toy_gate"), Some(0.55));
    assert_eq!(bundle.threshold("toy_scorer"), None);
    assert_eq!(bundle.provenance()["seed"], 17);
    assert!(bundle.provenance()["data_hash"].is_string());
    assert!(bundle.unused_models().is_empty());
    let gate = bundle.model("toy_gate").unwrap();
    assert_eq!(gate.kind, ModelKind::Classifier);
    assert_eq!(gate.schema_hash, schema_hash(&GATE_FEATURES));
    assert_eq!(gate.path, bundle_dir().join("clf.onnx"));
    assert_eq!(gate.max_candidates, None);
    assert_eq!(bundle.model("toy_scorer").unwrap().max_candidates, Some(8));

    let only_gate = Bundle::load(&bundle_dir(), &expected()[..1]).unwrap();
    assert_eq!(only_gate.unused_models(), ["toy_scorer".to_string()]);

    let optional = ExpectedModel {
        name: "post_gate",
        kind: ModelKind::Classifier,
        features: &GATE_FEATURES,
        required: false,
    };
    let bundle = Bundle::load(&bundle_dir(), &[optional]).unwrap();
    assert!(bundle.model("post_gate").is_none());
    let required = ExpectedModel {
        required: true,
        ..optional
    };
    let (err, text) = load_error(&bundle_dir(), &[required]);
    assert!(matches!(err, BundleError::MissingModel { .. }));
    assert!(
        text.contains("\"post_gate\"") && text.contains("toy_gate, toy_scorer"),
        "{text}"
    );
}

#[test]
fn renamed_feature_is_refused_by_position() {
    let dir = copy_bundle();
    edit_manifest(dir.path(), |m| {
        m["models"]["toy_gate"]["features"][3] = "f3_renamed".into();
    });
    let (err, text) = load_error(dir.path(), &expected());
    assert!(matches!(err, BundleError::Features { .. }), "{text}");
    assert!(
        text.contains(r#"bundle model toy_gate: feature 3 is "f3_renamed" in the bundle but "f3" in the runtime"#),
        "{text}"
    );
    assert!(text.contains(&schema_hash(&GATE_FEATURES)), "{text}");
    assert!(text.ends_with(&format!("{}", dir.path().join("manifest.json").display())));
}

#[test]
fn missing_and_extra_trailing_features_are_refused() {
    let seven = ["f0", "f1", "f2", "f3", "f4", "f5", "f6"];
    let runtime_longer = ExpectedModel {
        name: "toy_gate",
        kind: ModelKind::Classifier,
        features: &seven,
        required: true,
    };
    let (_, text) = load_error(&bundle_dir(), &[runtime_longer]);
    assert!(
        text.contains(r#"feature 6 "f6" is missing from the bundle"#),
        "{text}"
    );

    let runtime_shorter = ExpectedModel {
        features: &seven[..5],
        ..runtime_longer
    };
    let (_, text) = load_error(&bundle_dir(), &[runtime_shorter]);
    assert!(
        text.contains(r#"feature 5 "f5" is extra in the bundle"#),
        "{text}"
    );
}

#[test]
fn wrong_kind_and_stale_schema_hash_are_refused() {
    let as_scorer = ExpectedModel {
        name: "toy_gate",
        kind: ModelKind::TokenScorer,
        features: &GATE_FEATURES,
        required: true,
    };
    let (err, text) = load_error(&bundle_dir(), &[as_scorer]);
    assert!(matches!(err, BundleError::Kind { .. }), "{text}");
    assert!(
        text.contains("kind is classifier in the bundle but token_scorer"),
        "{text}"
    );

    let dir = copy_bundle();
    edit_manifest(dir.path(), |m| {
        m["models"]["toy_scorer"]["schema_hash"] = "0123456789abcdef".into();
    });
    let (err, text) = load_error(dir.path(), &expected());
    assert!(matches!(err, BundleError::SchemaHash { .. }), "{text}");
    assert!(
        text.contains("toy_scorer") && text.contains(&schema_hash(&TOKEN_FEATURES)),
        "{text}"
    );
}

#[test]
fn tampered_model_file_is_refused() {
    let dir = copy_bundle();
    let path = dir.path().join("clf.onnx");
    let mut bytes = std::fs::read(&path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x01;
    std::fs::write(&path, bytes).unwrap();
    let (err, text) = load_error(dir.path(), &expected());
    assert!(matches!(err, BundleError::Sha256 { .. }), "{text}");
    assert!(
        text.contains("sha256") && text.ends_with(&path.display().to_string()),
        "{text}"
    );
}

#[test]
fn missing_model_file_is_refused() {
    let dir = copy_bundle();
    let path = dir.path().join("scorer.onnx");
    std::fs::remove_file(&path).unwrap();
    let (err, text) = load_error(dir.path(), &expected());
    assert!(matches!(err, BundleError::MissingFile { .. }), "{text}");
    assert!(
        text.contains("toy_scorer") && text.ends_with(&path.display().to_string()),
        "{text}"
    );
}

#[test]
fn wrong_format_and_broken_manifests_are_refused() {
    let dir = copy_bundle();
    let manifest = dir.path().join("manifest.json");
    edit_manifest(dir.path(), |m| m["format"] = "raco-bundle/0".into());
    let (err, text) = load_error(dir.path(), &expected());
    assert!(matches!(err, BundleError::Format { .. }), "{text}");
    assert!(text.contains("\"raco-bundle/0\"") && text.ends_with(&manifest.display().to_string()));

    let full = std::fs::read_to_string(bundle_dir().join("manifest.json")).unwrap();
    std::fs::write(&manifest, &full[..full.len() / 2]).unwrap();
    let (err, text) = load_error(dir.path(), &expected());
    assert!(matches!(err, BundleError::Json { .. }), "{text}");
    assert!(
        text.contains("line") && text.ends_with(&manifest.display().to_string()),
        "{text}"
    );

    std::fs::write(&manifest, &full).unwrap();
    edit_manifest(dir.path(), |m| {
        m["models"]["toy_gate"]["features"][2] = 5.into()
    });
    let (_, text) = load_error(dir.path(), &expected());
    assert!(
        text.contains("`models.toy_gate.features[2]`: expected a string, found a number"),
        "{text}"
    );

    std::fs::write(&manifest, &full).unwrap();
    edit_manifest(dir.path(), |m| {
        m["models"]["toy_scorer"]["max_candidate"] = 8.into();
    });
    let (_, text) = load_error(dir.path(), &expected());
    assert!(
        text.contains("`models.toy_scorer.max_candidate`: unknown field"),
        "{text}"
    );

    std::fs::write(&manifest, &full).unwrap();
    edit_manifest(dir.path(), |m| {
        m["models"]["toy_gate"]["file"] = "../clf.onnx".into()
    });
    let (_, text) = load_error(dir.path(), &expected());
    assert!(text.contains("`models.toy_gate.file`"), "{text}");

    let empty = tempfile::tempdir().unwrap();
    let (err, text) = load_error(empty.path(), &expected());
    assert!(matches!(err, BundleError::Read { .. }), "{text}");
    assert!(text.ends_with(&empty.path().join("manifest.json").display().to_string()));
}

#[test]
fn model_of_the_wrong_kind_fails_when_the_pool_opens() {
    // The manifest is consistent (hashes updated) but claims the scorer file is a classifier.
    let dir = copy_bundle();
    let scorer = std::fs::read(dir.path().join("scorer.onnx")).unwrap();
    std::fs::write(dir.path().join("clf.onnx"), &scorer).unwrap();
    let manifest = read_json("manifest.json");
    let scorer_sha = manifest["models"]["toy_scorer"]["sha256"].clone();
    edit_manifest(dir.path(), |m| {
        m["models"]["toy_gate"]["sha256"] = scorer_sha
    });
    let bundle = Bundle::load(dir.path(), &expected()).unwrap();
    let err = bundle.open_pool().unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, OrtError::Signature { .. }), "{text}");
    assert!(
        text.contains(r#"not a valid classifier: bundle model toy_gate, expected exactly one input (float32 [n, d]), found 2: "tokens" float32 [?, ?, 3], "mask" bool [?, ?]"#),
        "{text}"
    );
    assert!(
        text.ends_with(&dir.path().join("clf.onnx").display().to_string()),
        "{text}"
    );
}

#[test]
fn model_checks_its_signature_and_inputs() {
    let clf = bundle_dir().join("clf.onnx");
    let err = Model::open(&clf, ModelKind::TokenScorer, None).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("\"input\"") && text.contains("token scorer takes only"),
        "{text}"
    );
    assert!(text.ends_with(&clf.display().to_string()), "{text}");

    let err = Model::open(&clf, ModelKind::Classifier, Some(5)).unwrap_err();
    assert!(
        err.to_string()
            .contains("has 6 features on its last axis, expected 5"),
        "{err}"
    );

    let mut model = Model::open(&clf, ModelKind::Classifier, Some(6)).unwrap();
    assert_eq!(model.n_features(), Some(6));
    let bad_width = model.predict_proba(&[0.0; 10], 5).unwrap_err();
    assert!(
        bad_width.to_string().contains("d = 5, the model takes 6"),
        "{bad_width}"
    );
    let ragged = model.predict_proba(&[0.0; 10], 6).unwrap_err();
    assert!(
        ragged
            .to_string()
            .contains("10 values are not whole rows of d = 6"),
        "{ragged}"
    );
    let wrong_call = model.score_tokens(&[], &[], 0, 0, 6).unwrap_err();
    assert!(
        wrong_call.to_string().contains("called as a token_scorer"),
        "{wrong_call}"
    );

    let pool = load().open_pool().unwrap();
    let unknown = pool
        .with(|w| w.predict_proba("pre_gate", &[0.0; 6], 6))
        .unwrap_err();
    let text = unknown.to_string();
    assert!(matches!(unknown, OrtError::UnknownModel { .. }), "{text}");
    assert!(
        text.contains("\"pre_gate\"") && text.contains("toy_gate, toy_scorer"),
        "{text}"
    );
}

#[test]
fn init_is_cached_and_the_library_is_located() {
    let first = onnx::init().unwrap();
    let second = onnx::init().unwrap();
    assert!(std::ptr::eq(first, second));
    assert!(first.is_file());

    let found = onnx::locate_library(None, "python3").unwrap();
    assert!(found.is_file());
    assert!(
        found
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("libonnxruntime.so"),
        "{}",
        found.display()
    );
    assert_eq!(
        onnx::locate_library(Some(first.to_str().unwrap()), "none").unwrap(),
        first
    );
}

#[test]
fn library_location_errors_name_what_was_tried() {
    let err = onnx::locate_library(Some("/nonexistent/libonnxruntime.so"), "python3").unwrap_err();
    let text = err.to_string();
    assert!(text.starts_with("ONNX Runtime not found"), "{text}");
    assert!(text.contains("ORT_DYLIB_PATH") && text.contains("/nonexistent/libonnxruntime.so"));

    let err = onnx::locate_library(None, "no-such-python-3.99").unwrap_err();
    let text = err.to_string();
    assert!(text.contains("could not run no-such-python-3.99"), "{text}");
    // Empty ORT_DYLIB_PATH counts as unset.
    assert!(onnx::locate_library(Some(""), "no-such-python-3.99").is_err());
}

#[cfg(unix)]
#[test]
fn python_without_the_wheel_is_a_clear_error() {
    use std::os::unix::fs::PermissionsExt;
    // `python3 -S` skips site-packages, so `import onnxruntime` fails as with no wheel installed.
    let tmp = tempfile::tempdir().unwrap();
    let script = tmp.path().join("python-no-site");
    std::fs::write(&script, "#!/bin/sh\nexec python3 -S \"$@\"\n").unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let python = script.to_str().unwrap();
    let err = onnx::locate_library(None, python).unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with(&format!(
            "ONNX Runtime not found: {python} could not import onnxruntime"
        )),
        "{text}"
    );
    assert!(
        text.contains("pip install onnxruntime, or set ORT_DYLIB_PATH"),
        "{text}"
    );
}

/// Models whose signature is wrong in one way (`python/tools/make_bad_models.py`), put in place of
/// the toy gate with the manifest's sha256 updated, so only the signature check can refuse them.
#[test]
fn a_model_with_the_wrong_signature_is_refused_before_use() {
    let bad = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bad_models");
    let cases = [
        ("good", None),
        (
            "wrong_width",
            Some(
                r#"input "input" has 5 features on its last axis, expected 6 (the bundle's feature list)"#,
            ),
        ),
        (
            "wrong_dtype",
            Some(r#"input "input" should be float32 of rank 2, found float64 [?, 6]"#),
        ),
        (
            "wrong_name",
            Some(
                r#"input "features": expected the name "input" (float32 [?, d]), found "features" float32 [?, 6]"#,
            ),
        ),
        (
            "fixed_batch",
            Some(r#"input "input": expected a dynamic batch axis (?), found a fixed size 1"#),
        ),
        (
            "dynamic_width",
            Some(r#"input "input" has a dynamic feature axis, expected a fixed 6"#),
        ),
    ];
    for (stem, want) in cases {
        let dir = copy_bundle();
        let bytes = std::fs::read(bad.join(format!("{stem}.onnx"))).unwrap();
        std::fs::write(dir.path().join("clf.onnx"), &bytes).unwrap();
        let sha: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        edit_manifest(dir.path(), |m| {
            m["models"]["toy_gate"]["sha256"] = Value::from(sha)
        });
        let bundle = Bundle::load(dir.path(), &expected()).unwrap();
        match (bundle.open_pool(), want) {
            (Ok(pool), None) => {
                let p = pool
                    .with(|w| w.predict_proba("toy_gate", &[0.0; 6], 6))
                    .unwrap();
                assert_eq!(p.len(), 1);
            }
            (Err(e), Some(want)) => {
                let text = e.to_string();
                assert!(matches!(e, OrtError::Signature { .. }), "{stem}: {text}");
                assert!(
                    text.contains(&format!(
                        "not a valid classifier: bundle model toy_gate, {want}"
                    )),
                    "{stem}: {text}"
                );
                assert!(
                    text.ends_with(&dir.path().join("clf.onnx").display().to_string()),
                    "{text}"
                );
            }
            (Ok(_), Some(want)) => panic!("{stem} was accepted; expected `{want}`"),
            (Err(e), None) => panic!("{stem} was refused: {e}"),
        }
    }
    // The sha256 check comes first: the same file without the manifest updated is refused as
    // tampered, before ONNX Runtime ever parses it.
    let dir = copy_bundle();
    std::fs::copy(bad.join("good.onnx"), dir.path().join("clf.onnx")).unwrap();
    let err = Bundle::load(dir.path(), &expected()).unwrap_err();
    assert!(matches!(err, BundleError::Sha256 { .. }), "{err}");
}
