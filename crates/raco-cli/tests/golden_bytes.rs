//! The bytes of the main results on the embedded default, pinned: `eval --split test_unseen`
//! (`--json`, `--runs`, `--record`) and `reproduce` (report.json/md/html and every figure SVG;
//! the PNG and PDF beside each are rendered with the machine's fonts, so they are checked for
//! validity in tests/reproduce.rs, not pinned here).
//!
//! A refactor must leave every result byte-identical (issue 13); this test holds the hashes
//! taken before it, in `tests/fixtures/golden_bytes.txt`. Provenance is the one part that may
//! differ between builds (git revision, dirty flag), so it is left out of what is hashed: the
//! `provenance` object of the JSON files, the first line of the runs JSONL and the metadata
//! records of the MCAP file (its messages are hashed in order, with topic and log time).
//!
//! When a change is *meant* to move a result, rewrite the fixture with
//! `UPDATE_GOLDEN=1 cargo test --release -p raco-cli --test golden_bytes`, and say in the
//! commit message which result moved and why.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use sha2::{Digest, Sha256};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/golden_bytes.txt")
}

fn ok(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(args)
        .current_dir(repo())
        .env_remove("RAYON_NUM_THREADS")
        .env_remove("RACO_BUNDLE")
        .output()
        .expect("raco-cli runs");
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The JSON file without its `provenance` object, as its own bytes otherwise: the object is
/// cut out of the parsed value and the rest re-serialised (serde_json keeps key order).
fn json_hash(path: &Path) -> String {
    let mut v: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let had = v.as_object_mut().unwrap().remove("provenance").is_some();
    assert!(had, "{} has a provenance object", path.display());
    hex(serde_json::to_string_pretty(&v).unwrap().as_bytes())
}

fn runs_hash(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let (first, rest) = text.split_once('\n').unwrap();
    assert!(
        first.starts_with("{\"provenance\""),
        "first line is provenance"
    );
    hex(rest.as_bytes())
}

fn mcap_hash(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap();
    let mut h = Sha256::new();
    let mut n = 0usize;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        h.update(m.channel.topic.as_bytes());
        h.update(m.log_time.to_le_bytes());
        h.update((m.data.len() as u64).to_le_bytes());
        h.update(&m.data);
        n += 1;
    }
    assert!(n > 0, "the recording has messages");
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn current() -> BTreeMap<String, String> {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = |p: &str| d.join(p).to_str().unwrap().to_string();
    ok(&[
        "eval",
        "--split",
        "test_unseen",
        "--json",
        &s("eval.json"),
        "--runs",
        &s("runs.jsonl"),
        "--record",
        &s("runs.mcap"),
    ]);
    // reproduce defaults to the paper's scale; the golden is pinned at the other commands' 0.1.
    ok(&[
        "reproduce",
        "--embedded-scale",
        "0.1",
        "--out",
        &s("reproduce"),
    ]);
    let mut out = BTreeMap::new();
    out.insert("eval.json".into(), json_hash(&d.join("eval.json")));
    out.insert("runs.jsonl".into(), runs_hash(&d.join("runs.jsonl")));
    out.insert("runs.mcap".into(), mcap_hash(&d.join("runs.mcap")));
    let r = d.join("reproduce");
    out.insert(
        "reproduce/report.json".into(),
        json_hash(&r.join("report.json")),
    );
    for f in ["report.md", "report.html"] {
        out.insert(
            format!("reproduce/{f}"),
            hex(&std::fs::read(r.join(f)).unwrap()),
        );
    }
    let mut figs: Vec<_> = std::fs::read_dir(r.join("figures"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
        .collect();
    figs.sort();
    assert!(!figs.is_empty(), "reproduce wrote figures");
    for f in figs {
        let name = f.file_name().unwrap().to_str().unwrap().to_string();
        out.insert(
            format!("reproduce/figures/{name}"),
            hex(&std::fs::read(&f).unwrap()),
        );
    }
    out
}

#[test]
fn main_results_are_byte_identical_to_the_pinned_hashes() {
    let now = current();
    let body: String = now.iter().map(|(k, v)| format!("{v}  {k}\n")).collect();
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        let head =
            "# sha256 of the main results on the embedded default; see tests/golden_bytes.rs\n";
        std::fs::write(fixture(), format!("{head}{body}")).unwrap();
        return;
    }
    let pinned = std::fs::read_to_string(fixture()).expect("the fixture exists");
    let pinned: BTreeMap<String, String> = pinned
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let (h, k) = l.split_once("  ").unwrap();
            (k.to_string(), h.to_string())
        })
        .collect();
    let moved: Vec<_> = pinned
        .keys()
        .chain(now.keys())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .filter(|k| pinned.get(*k) != now.get(*k))
        .collect();
    assert!(
        moved.is_empty(),
        "these results are no longer byte-identical to the pinned ones: {moved:?} \
         (an intended change: UPDATE_GOLDEN=1, see the module docs)"
    );
}
