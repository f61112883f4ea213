//! The simulated backbone is an instrument: frozen parameters with sources, and no path into
//! RACO's decision code.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeSet;
use std::path::PathBuf;

use raco_runtime::world::Stage2View;
use raco_runtime::world::params::{DEFAULT_FILE_TEXT, SimParamFile};

/// The sha256 of `crates/raco-runtime/data/sim_hett_camera.toml`, the compiled-in default (Stage 2
/// through the shared camera model). Changing the file means changing this hash, the one in
/// docs/raco.md, and saying why in the commit (results change).
const PINNED_SHA256: &str = "0426e90411db5caa5a18a3dc5c621601844e3f163ab4244bc48cd39d049abdd0";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_parameter_file_changes_only_with_its_hash_and_its_doc() {
    let sha = SimParamFile::sha256(DEFAULT_FILE_TEXT);
    assert_eq!(
        sha, PINNED_SHA256,
        "sim_hett_camera.toml changed: pin its new sha256 here and in docs/raco.md, and say why in the commit"
    );
    let doc = std::fs::read_to_string(root().join("../../docs/raco.md")).unwrap();
    assert!(
        doc.contains(&sha),
        "docs/raco.md does not name the simulator's parameter file hash {sha}"
    );
    let f = SimParamFile::parse(DEFAULT_FILE_TEXT, "sim_hett_camera.toml").unwrap();
    for (name, source, _) in f.params.sources() {
        let documented = doc.contains(&format!("`{name}`"));
        assert!(
            documented,
            "docs/raco.md does not describe parameter `{name}` ({source})"
        );
    }
    assert!(
        f.calibration.is_some(),
        "the committed file records its calibration"
    );
}

/// The sha256 of `crates/raco-runtime/data/sim_hett.toml` (Stage 2 through the yaw-free disc,
/// the default until 2026-12-24; `--sim-params`), pinned like the default's.
const DISC_SHA256: &str = "ea72179b578c0c95f58ba0b6ea702fe209978b93f13c8ec187261419c4b3d2fd";

#[test]
fn the_default_is_the_disc_file_with_a_camera_and_its_own_fit() {
    let text = std::fs::read_to_string(root().join("data/sim_hett.toml")).unwrap();
    let sha = SimParamFile::sha256(&text);
    assert_eq!(
        sha, DISC_SHA256,
        "sim_hett.toml changed: pin its new sha256 here and in docs/raco.md, and say why in the commit"
    );
    let doc = std::fs::read_to_string(root().join("../../docs/raco.md")).unwrap();
    assert!(doc.contains(&sha), "docs/raco.md does not name {sha}");
    let disc = SimParamFile::parse(&text, "sim_hett.toml").unwrap();
    let cam = SimParamFile::default_file();
    assert_eq!(cam.view(), Stage2View::Camera);
    assert_eq!(disc.view(), Stage2View::Disc);
    // Every value but the fitted one is the disc file's; the calibration names the file itself,
    // which calibrate-sim reproduces byte for byte from it (docs/raco.md).
    let (mut a, b) = (cam.params.values(), disc.params.values());
    assert_ne!(a.p_close_stop, b.p_close_stop);
    a.p_close_stop = b.p_close_stop;
    assert_eq!(a, b);
    let fitted: Vec<&str> = cam
        .params
        .sources()
        .into_iter()
        .filter(|(_, _, fit)| fit.is_some())
        .map(|(name, _, _)| name)
        .collect();
    assert_eq!(fitted, ["p_close_stop"]);
    let command = &cam.calibration.as_ref().unwrap().command;
    assert!(
        command.ends_with("--sim-params crates/raco-runtime/data/sim_hett_camera.toml"),
        "{command}"
    );
}

/// Every `crate::<module>` the simulator's files name.
fn crate_modules(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, _) in text.match_indices("crate::") {
        let rest = &text[i + "crate::".len()..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let before = text[..i].chars().last();
        // `raco_runtime::…`-style paths and `$crate` are not this crate's modules.
        if !matches!(before, Some(c) if c.is_alphanumeric() || c == '_' || c == '$') {
            out.insert(name);
        }
    }
    out
}

#[test]
fn the_simulator_imports_nothing_of_racos_decision_code() {
    // The backbone trait and its I/O types, the episode/map views, the action executor's
    // geometry: what any backbone sees. Nothing of the parser, anchors, stages, features,
    // models, bundle, runner, variants or session.
    let allowed: BTreeSet<String> = ["backbone", "executor", "view", "world"]
        .into_iter()
        .map(String::from)
        .collect();
    let dir = root().join("src/world");
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "rs") {
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(!text.contains("super::super"), "{}", path.display());
            let used = crate_modules(&text);
            let bad: Vec<_> = used.difference(&allowed).collect();
            assert!(bad.is_empty(), "{} uses crate::{bad:?}", path.display());
            files += 1;
        }
    }
    assert!(files >= 3, "read {files} files of {}", dir.display());
    // The check itself can fail.
    assert!(crate_modules("use crate::parser;\nx = crate::anchors::f()").contains("parser"));
    assert!(!crate_modules("raco_runtime::crate_x; $crate::out").contains("out"));
}

#[test]
fn the_simulators_category_words_are_the_generators() {
    let sim: BTreeSet<&str> = raco_runtime::world::language::TYPE_WORDS
        .iter()
        .flat_map(|(_, ws)| ws.iter().copied())
        .collect();
    let generator: BTreeSet<&str> = lguvi_core::synth::text::CATEGORY_WORDS
        .iter()
        .copied()
        .collect();
    assert_eq!(sim, generator);
}
