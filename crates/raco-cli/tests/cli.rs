//! The CLI as a user runs it: real subprocesses, real files.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
}

fn run(args: &[&str], threads: Option<&str>) -> Output {
    let mut c = cli();
    c.args(args);
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t);
    }
    c.output().expect("raco-cli runs")
}

fn ok(args: &[&str]) -> String {
    let out = run(args, None);
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 stdout")
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures")
        .join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn files_under(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).expect("prefix").to_path_buf(),
                    std::fs::read(&p).expect("read"),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn synth_build_stats_score_compare() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let data = tmp.path().join("data");
    let data2 = tmp.path().join("data2");
    ok(&["synth", "--out", s(&data), "--scale", "0.02", "--seed", "3"]);
    ok(&[
        "synth",
        "--out",
        s(&data2),
        "--scale",
        "0.02",
        "--seed",
        "3",
    ]);
    let (a, b) = (files_under(&data), files_under(&data2));
    assert!(a.len() >= 7, "{} files", a.len());
    assert!(a == b, "same seed must give the same bytes");

    let out = tmp.path().join("lguvi");
    let out1 = tmp.path().join("lguvi_1thread");
    let table = ok(&["build", "--data", s(&data), "--out", s(&out)]);
    let single = run(&["build", "--data", s(&data), "--out", s(&out1)], Some("1"));
    assert!(single.status.success());
    assert!(
        files_under(&out) == files_under(&out1),
        "thread count changed the build output"
    );
    assert!(
        table.contains("Train Seen") && table.contains("center / contour"),
        "{table}"
    );
    for split in ["train_seen", "val_seen", "val_unseen", "test_unseen"] {
        let text =
            std::fs::read_to_string(out.join(format!("lguvi_{split}.jsonl"))).expect("split file");
        let first: serde_json::Value =
            serde_json::from_str(text.lines().next().expect("a record")).expect("json");
        assert!(
            first["candidate_pool"]
                .as_array()
                .is_some_and(|p| !p.is_empty() && p.len() <= 32)
        );
        assert_eq!(first["split"], split);
    }
    let stats = ok(&["stats", "--data", s(&data)]);
    assert!(
        stats.contains("records read") && stats.contains("Avg. Hard Distr."),
        "{stats}"
    );

    let j1 = tmp.path().join("teacher1.json");
    let j2 = tmp.path().join("teacher2.json");
    let o1 = run(
        &[
            "score",
            "--data",
            s(&data),
            "--split",
            "val_seen",
            "--method",
            "teacher",
            "--json",
            s(&j1),
        ],
        Some("1"),
    );
    let o2 = run(
        &[
            "score",
            "--data",
            s(&data),
            "--split",
            "val_seen",
            "--method",
            "teacher",
            "--json",
            s(&j2),
        ],
        Some("2"),
    );
    assert!(o1.status.success() && o2.status.success());
    assert_eq!(o1.stdout, o2.stdout);
    assert_eq!(
        std::fs::read(&j1).expect("j1"),
        std::fs::read(&j2).expect("j2"),
        "thread count changed the result"
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&j1).expect("j1")).expect("json");
    let sr = v["aggregate"]["SR"]["mean"].as_f64().expect("SR");
    assert!(sr > 0.8, "teacher SR {sr}");
    assert_eq!(v["meta"]["profile"], "hett_2d");
    assert_eq!(v["meta"]["method"], "teacher");

    let cmp = ok(&["compare", s(&j1), s(&j2)]);
    assert!(cmp.contains("SR (%)") && cmp.contains("1.0000"), "{cmp}");
}

#[test]
fn bad_input_is_one_line_exit_1_and_writes_nothing() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let json = tmp.path().join("r.json");
    let missing = tmp.path().join("nope");
    let out = run(
        &[
            "score",
            "--data",
            s(&missing),
            "--split",
            "val_seen",
            "--method",
            "teacher",
            "--json",
            s(&json),
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("does not exist") && err.contains("nope"),
        "{err}"
    );

    let usage = run(
        &["score", "--split", "val_sen", "--method", "teacher"],
        None,
    );
    assert_eq!(usage.status.code(), Some(1), "a usage error is bad input");
    assert!(String::from_utf8_lossy(&usage.stderr).contains("unknown split `val_sen`"));
    assert_eq!(run(&["--help"], None).status.code(), Some(0));

    let traj = tmp.path().join("t.jsonl");
    std::fs::write(
        &traj,
        "{\"episode_id\": \"('birmingham_block_1', 0, 0)\", \"trajectory\": [[1, 2]]}\n",
    )
    .expect("write");
    let out = run(
        &[
            "score",
            "--data",
            s(&fixture("citynav_clean")),
            "--split",
            "val_seen",
            "--trajectories",
            s(&traj),
            "--json",
            s(&json),
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 1, field `trajectory[0]`") && err.contains("t.jsonl"),
        "{err}"
    );
    assert!(!json.exists(), "no result file on error");
}

#[test]
fn dirty_fixture_refused_or_skipped_with_counts() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out_dir = tmp.path().join("lguvi");
    let refused = run(
        &[
            "build",
            "--data",
            s(&fixture("citynav_dirty")),
            "--out",
            s(&out_dir),
        ],
        None,
    );
    assert_eq!(refused.status.code(), Some(1));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("record") && err.contains("field") && err.contains("citynav_dirty"),
        "{err}"
    );
    assert!(!out_dir.join("lguvi_build_report.json").exists());

    let table = ok(&[
        "build",
        "--data",
        s(&fixture("citynav_dirty")),
        "--out",
        s(&out_dir),
        "--skip-bad-records",
    ]);
    assert!(
        table.contains("1 repaired (convex hull), 1 replaced by the footprint box"),
        "{table}"
    );
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out_dir.join("lguvi_build_report.json")).expect("report"),
    )
    .expect("json");
    assert!(
        report["bad_records"]
            .as_array()
            .is_some_and(|a| a.len() >= 8),
        "{report}"
    );
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn eval_runs_the_online_protocol_and_prints_the_tables() {
    let dir = tempfile::tempdir().expect("tmp");
    let json = dir.path().join("eval.json");
    let runs = dir.path().join("runs.jsonl");
    let args = [
        "eval",
        "--split",
        "val_unseen",
        "--variant",
        "nearest-type+geometry-terminal",
        "--no-bundle",
        "--embedded-scale",
        "0.03",
        "--bootstrap",
        "50",
        "--json",
        s(&json),
        "--runs",
        s(&runs),
    ];
    let out = ok(&args);
    for want in [
        "Main results (paper Table 2, hett_2d)",
        "Random",
        "Human (teacher)",
        "RACO-Base",
        "RACO (nearest-type+geometry-terminal)",
        "Inspection diagnostics (paper Table 3)",
        "trigger rates (S5): pre-stage",
        "path length vs base",
        "failure diagnosis (Fig. 1), RACO-Base",
        "simulated backbone coarse goals",
    ] {
        assert!(out.contains(want), "missing `{want}` in\n{out}");
    }
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("json written")).expect("json");
    assert_eq!(v["meta"]["variant"], "nearest-type+geometry-terminal");
    assert!(
        v["meta"]["data_hash"]
            .as_str()
            .is_some_and(|h| h.len() == 64)
    );
    assert!(v["scores"]["variant"]["aggregate"]["SR"]["mean"].is_number());
    // The same bytes at one thread, and the runs file scores back through `score`.
    let one = run(&args, Some("1"));
    assert!(one.status.success());
    assert_eq!(String::from_utf8_lossy(&one.stdout), out);
    let scored = ok(&[
        "score",
        "--split",
        "val_unseen",
        "--embedded-scale",
        "0.03",
        "--trajectories",
        s(&runs),
        "--method",
        "heuristic",
    ]);
    let sr_eval = v["scores"]["variant"]["aggregate"]["SR"]["mean"]
        .as_f64()
        .expect("SR");
    assert!(
        scored.contains(&format!("{:.2}", sr_eval * 100.0)),
        "{scored}"
    );
}

#[test]
fn eval_refuses_model_variants_without_a_bundle_and_bad_bundles() {
    let out = run(
        &[
            "eval",
            "--split",
            "val_seen",
            "--variant",
            "pre-only",
            "--no-bundle",
            "--embedded-scale",
            "0.03",
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("needs a model bundle"), "{err}");
    assert!(out.stdout.is_empty());
    let dir = tempfile::tempdir().expect("tmp");
    let out = run(
        &[
            "eval",
            "--split",
            "val_seen",
            "--bundle",
            s(dir.path()),
            "--embedded-scale",
            "0.03",
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("manifest.json"));
    let out = run(&["eval", "--variant", "best"], None);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown variant `best`"));
}

#[test]
fn eval_full_with_the_committed_bundle() {
    let bundle = repo().join("models/embedded");
    let out = ok(&[
        "eval",
        "--split",
        "val_seen",
        "--variant",
        "full",
        "--bundle",
        s(&bundle),
        "--embedded-scale",
        "0.03",
        "--bootstrap",
        "50",
    ]);
    assert!(out.contains("RACO (full)"), "{out}");
    assert!(out.contains("bundle"), "{out}");
}
