//! `eval --record` and `score --trajectories FILE.mcap` as a user runs them: real subprocesses,
//! the committed bundle, real files.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(args)
        .output()
        .expect("raco-cli runs")
}

fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn bundle() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/embedded")
}

const DATA: [&str; 4] = ["--split", "val_unseen", "--embedded-scale", "0.03"];

fn eval_record(dir: &Path, threads: &str) -> (PathBuf, PathBuf, PathBuf) {
    let rec = dir.join(format!("runs-{threads}.mcap"));
    let runs = dir.join(format!("runs-{threads}.jsonl"));
    let json = dir.join(format!("eval-{threads}.json"));
    let mut args = vec!["eval"];
    args.extend(DATA);
    let b = bundle();
    args.extend([
        "--bundle",
        s(&b),
        "--bootstrap",
        "50",
        "--threads",
        threads,
        "--record",
        s(&rec),
        "--runs",
        s(&runs),
        "--json",
        s(&json),
    ]);
    ok(&args);
    (rec, runs, json)
}

fn score(traj: &Path, topic: Option<&str>, json: &Path) {
    let mut args = vec!["score"];
    args.extend(DATA);
    args.extend([
        "--bootstrap",
        "50",
        "--trajectories",
        s(traj),
        "--method",
        "m",
        "--json",
        s(json),
    ]);
    if let Some(t) = topic {
        args.extend(["--mcap-topic", t]);
    }
    ok(&args);
}

/// The result file without the two lines that name the input (file and format).
/// A score file without what names its input: the trajectory file, its format, and the config
/// hash (the trajectory path is part of the configuration).
fn without_input(p: &Path) -> String {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .filter(|l| {
            !l.trim_start().starts_with("\"trajectories\":")
                && !l.trim_start().starts_with("\"trajectory_format\":")
                && !l.trim_start().starts_with("\"config_hash\":")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn recording_scores_like_the_runs_file_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let (rec, runs, eval_json) = eval_record(dir.path(), "1");
    let bytes = std::fs::read(&rec).unwrap();
    assert!(bytes.starts_with(b"\x89MCAP0\r\n"), "not an MCAP file");
    for t in ["2", "8"] {
        let (other, _, _) = eval_record(dir.path(), t);
        assert!(
            std::fs::read(&other).unwrap() == bytes,
            "--threads {t} wrote other bytes"
        );
    }
    // No temporary file is left beside the recording.
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");

    // The variant's channel by default: the same scores as the JSONL runs, byte for byte.
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
    score(&rec, None, &a);
    score(&runs, None, &b);
    assert_eq!(without_input(&a), without_input(&b));
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&a).unwrap()).unwrap();
    assert_eq!(meta["meta"]["trajectory_format"], "mcap");
    assert_eq!(meta["meta"]["episodes_evaluated"], 81);

    // The base channel: the eval's own base scores, episode by episode.
    let c = dir.path().join("c.json");
    score(&rec, Some("/trajectory/base"), &c);
    let got: serde_json::Value = serde_json::from_slice(&std::fs::read(&c).unwrap()).unwrap();
    let want: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&eval_json).unwrap()).unwrap();
    assert_eq!(got["episodes"], want["scores"]["base"]["episodes"]);
    assert_eq!(got["aggregate"], want["scores"]["base"]["aggregate"]);
    assert_ne!(
        got["episodes"], meta["episodes"],
        "base and full should differ"
    );

    // Damaged recordings: exit 1 and one line naming the file.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let bad_topic = ["--mcap-topic", "/trajectory/nope"];
    for (file, extra, want) in [
        (&cut, &[][..], "MCAP data is corrupt or truncated"),
        (&rec, &bad_topic[..], "no channel `/trajectory/nope`"),
    ] {
        let mut args = vec!["score"];
        args.extend(DATA);
        args.extend(["--trajectories", s(file)]);
        args.extend(extra);
        let out = run(&args);
        assert_eq!(out.status.code(), Some(1));
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or_default();
        assert!(last.starts_with("error: bad MCAP recording: "), "{err}");
        assert!(last.contains(want), "{err}");
        assert!(last.ends_with(s(file)), "{err}");
    }
}
