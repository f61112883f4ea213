//! Replays the committed fuzz corpus and every crash regression of raco-runtime's targets
//! (`fuzz/corpus/<target>/`, `fuzz/regressions/<target>/`) through the fuzz-target bodies, so
//! they stay a regression suite of `cargo test` without nightly (see docs/fuzzing.md).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use raco_runtime::fuzzing;

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd.filter_map(|e| e.ok().map(|e| e.path())).collect(),
        Err(_) => Vec::new(),
    };
    out.retain(|p| p.is_file());
    out.sort();
    out
}

/// Runs `body` on every corpus and regression file of `target`; names each file that panics.
fn replay(target: &str, body: fn(&[u8])) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let corpus = files(&root.join("corpus").join(target));
    assert!(
        corpus.len() >= 3,
        "fuzz/corpus/{target} is missing or nearly empty ({} files)",
        corpus.len()
    );
    let mut all = corpus;
    all.extend(files(&root.join("regressions").join(target)));
    let failed: Vec<String> = all
        .iter()
        .filter(|p| {
            let data = std::fs::read(p).unwrap();
            std::panic::catch_unwind(|| body(&data)).is_err()
        })
        .map(|p| p.display().to_string())
        .collect();
    assert!(
        failed.is_empty(),
        "{target}: {} inputs panic: {failed:#?}",
        failed.len()
    );
}

#[test]
fn manifest_corpus() {
    replay("manifest", fuzzing::manifest);
}

#[test]
fn backbone_jsonl_corpus() {
    replay("backbone_jsonl", fuzzing::backbone_jsonl);
}

#[test]
fn perturb_spec_corpus() {
    replay("perturb_spec", fuzzing::perturb_spec);
}

#[test]
fn appearance_corpus() {
    replay("appearance", fuzzing::appearance);
}

/// The appearance reader quotes a bad key: escaped, so the error stays on one line.
#[test]
fn appearance_key_errors_stay_on_one_line() {
    use lguvi_core::source::{MemSource, paths};
    let src = MemSource {
        files: [(
            paths::APPEARANCE.to_string(),
            br#"{"m\n": {"x\u0000": {"appearance": [0.5]}}}"#.to_vec(),
        )]
        .into(),
        label: "d".into(),
    };
    let e = raco_runtime::view::load_appearance(&src).unwrap_err();
    assert_eq!(
        e,
        "bad appearance file: map `m\\n`, key `x\\u{0}` is not an object id: \
         d:lguvi_synth/object_appearance.json"
    );
}
