//! Replays the committed fuzz corpus and every crash regression of raco-runtime's targets
//! (`fuzz/corpus/<target>/`, `fuzz/regressions/<target>/`) through the fuzz-target bodies, so
//! they stay a regression suite of `cargo test` without nightly (see docs/fuzzing.md).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use raco_runtime::fuzzing;

fn replay(target: &str, body: fn(&[u8])) {
    lguvi_core::fuzzing::replay_corpus(target, body);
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
        e.to_string(),
        "bad appearance file: map `m\\n`, key `x\\u{0}` is not an object id: \
         d:lguvi_synth/object_appearance.json"
    );
}
