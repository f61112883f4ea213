//! Replays the committed fuzz corpus and every crash regression (`fuzz/corpus/<target>/`,
//! `fuzz/regressions/<target>/`) through the fuzz-target bodies, so the corpus is a stable
//! regression suite without nightly (see docs/fuzzing.md).

use lguvi_core::fuzzing;

fn replay(target: &str, body: fn(&[u8])) {
    lguvi_core::fuzzing::replay_corpus(target, body);
}

#[test]
fn objects_json_corpus() {
    replay("objects_json", fuzzing::objects_json);
}

#[test]
fn processed_descriptions_corpus() {
    replay("processed_descriptions", fuzzing::processed_descriptions);
}

#[test]
fn split_file_corpus() {
    replay("split_file", fuzzing::split_file);
}

#[test]
fn trajectory_jsonl_corpus() {
    replay("trajectory_jsonl", fuzzing::trajectory_jsonl);
}

#[test]
fn citynav_result_json_corpus() {
    replay("citynav_result_json", fuzzing::citynav_result_json);
}

/// The fixture the split and trajectory targets load against passes its own checks (it is
/// loaded, built and scored), and so do clean errors.
#[test]
fn fixture_passes_the_contract() {
    fuzzing::split_file(fuzzing::FIXTURE_TEST_UNSEEN.as_bytes());
    fuzzing::objects_json(fuzzing::FIXTURE_OBJECTS.as_bytes());
    fuzzing::split_file(b"[{\"area\": 1}]");
    fuzzing::trajectory_jsonl(b"{\"episode_id\": 3}\n");
}

#[test]
fn mcap_corpus() {
    replay("mcap", fuzzing::mcap);
}
