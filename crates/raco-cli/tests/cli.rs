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

/// `eval` and `score` parse only the split they work on; the other split files are hashed into
/// the data hash (the whole dataset's, as `stats` records it) but a bad one does not stop them.
#[test]
fn eval_and_score_parse_their_split_and_hash_the_others() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let data = tmp.path().join("data");
    for (rel, bytes) in files_under(&fixture("citynav_clean")) {
        let to = data.join(rel);
        std::fs::create_dir_all(to.parent().expect("parent")).expect("mkdir");
        std::fs::write(&to, bytes).expect("copy");
    }
    let d = s(&data);
    let hash_of = |path: &Path| -> String {
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(path).expect("json written")).expect("json");
        let meta = if v["meta"]["data_hash"].is_string() {
            &v["meta"]
        } else {
            &v["provenance"]
        };
        meta["data_hash"].as_str().expect("data_hash").to_string()
    };
    let stats = tmp.path().join("stats.json");
    ok(&["-q", "stats", "--data", d, "--json", s(&stats)]);
    let whole = hash_of(&stats);
    let score = tmp.path().join("score.json");
    let score_args = [
        "-q",
        "score",
        "--data",
        d,
        "--split",
        "val_seen",
        "--method",
        "teacher",
        "--json",
        s(&score),
    ];
    ok(&score_args);
    assert_eq!(hash_of(&score), whole);
    let eval = tmp.path().join("eval.json");
    let eval_args = [
        "-q",
        "eval",
        "--data",
        d,
        "--split",
        "val_seen",
        "--variant",
        "base",
        "--no-bundle",
        "--bootstrap",
        "50",
        "--json",
        s(&eval),
    ];
    ok(&eval_args);
    assert_eq!(hash_of(&eval), whole);

    // A bad record in another split (val_unseen's first `trajectory` misspelt): eval and score
    // of val_seen run, and with --skip-bad-records report nothing of val_unseen; `stats`, which
    // parses every split, refuses it in one line naming the record and the file.
    let other = data.join("citynav/citynav_val_unseen.json");
    let good = std::fs::read_to_string(&other).expect("read");
    std::fs::write(&other, good.replacen("\"trajectory\"", "\"trajectorX\"", 1)).expect("write");
    ok(&score_args);
    ok(&eval_args);
    assert_eq!(hash_of(&score), hash_of(&eval));
    assert_ne!(hash_of(&score), whole);
    let skipping = run(
        &[
            "score",
            "--data",
            d,
            "--split",
            "val_seen",
            "--method",
            "teacher",
            "--skip-bad-records",
        ],
        None,
    );
    assert!(skipping.status.success());
    let err = String::from_utf8_lossy(&skipping.stderr);
    assert!(!err.contains("val_unseen"), "{err}");
    let out = run(&["-q", "stats", "--data", d], None);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("record 0") && err.contains("citynav_val_unseen.json"),
        "{err}"
    );
    std::fs::write(&other, good).expect("restore");

    // Another split's file cut in half: eval and score of val_seen still run, and their hash
    // names the bytes as they are now…
    let cut = data.join("citynav/citynav_test_unseen.json");
    let bytes = std::fs::read(&cut).expect("read");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("cut");
    ok(&score_args);
    ok(&eval_args);
    assert_ne!(hash_of(&score), whole);
    assert_eq!(hash_of(&score), hash_of(&eval));
    // …while a command on that split, or on every split, refuses it, naming the file.
    for args in [
        &[
            "-q",
            "score",
            "--data",
            d,
            "--split",
            "test_unseen",
            "--method",
            "teacher",
        ][..],
        &["-q", "stats", "--data", d][..],
    ] {
        let out = run(args, None);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("citynav_test_unseen.json"), "{args:?}: {err}");
    }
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
        "Inspection diagnostics (paper Table 3; ô by RACO's claim",
        "RACO (nearest-type+geometry-terminal) [rule]",
        "RACO names an object in",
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
    // Both association protocols, each labelled in its file.
    assert_eq!(v["scores"]["variant"]["meta"]["association"], "claim");
    assert_eq!(v["scores"]["variant_rule"]["meta"]["association"], "rule");
    assert!(v["paired_vs_base_rule"]["FVR"]["delta"].is_number());
    let named = v["claims"]["named"].as_u64().expect("claims");
    assert!(named > 0, "the heuristic acts on some episodes");
    // The runs name the claimed object and the action-step ends.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&runs)
        .expect("runs")
        .lines()
        .skip(1)
        .map(|l| serde_json::from_str(l).expect("line"))
        .collect();
    let with_claim = lines
        .iter()
        .filter(|l| l["predicted_object_id"].is_i64())
        .count();
    assert_eq!(with_claim as u64, named);
    assert!(lines.iter().all(|l| l["action_ends"].is_array()));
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
    for m in ["SR", "OSR", "SPL", "OSA", "FVR"] {
        let v_eval = v["scores"]["variant"]["aggregate"][m]["mean"]
            .as_f64()
            .expect("metric");
        assert!(
            scored.contains(&format!("{:.2}", v_eval * 100.0)),
            "{m} {v_eval} not in {scored}"
        );
    }
    // Under the rule the runs file gives eval's rule scores.
    let scored_rule = ok(&[
        "score",
        "--split",
        "val_unseen",
        "--embedded-scale",
        "0.03",
        "--trajectories",
        s(&runs),
        "--association",
        "rule",
        "--format",
        "json",
    ]);
    let r: serde_json::Value = serde_json::from_str(&scored_rule).expect("json");
    assert_eq!(
        r["aggregate"]["FVR"]["mean"],
        v["scores"]["variant_rule"]["aggregate"]["FVR"]["mean"]
    );
    assert_eq!(r["meta"]["association"], "rule");
    // compare refuses to pair a claim file with a rule file.
    let (claim_f, rule_f) = (dir.path().join("claim.json"), dir.path().join("rule.json"));
    for (assoc, f) in [("claim", &claim_f), ("rule", &rule_f)] {
        ok(&[
            "score",
            "--split",
            "val_unseen",
            "--embedded-scale",
            "0.03",
            "--trajectories",
            s(&runs),
            "--association",
            assoc,
            "--bootstrap",
            "20",
            "--json",
            s(f),
        ]);
    }
    let out = run(&["compare", s(&claim_f), s(&rule_f)], None);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("association protocols differ"), "{err}");
}

#[test]
fn eval_never_substitutes_a_variant() {
    // The default variant (full) with --no-bundle: refused, not replaced by a heuristic.
    for args in [
        vec!["eval", "--split", "val_seen", "--no-bundle"],
        vec![
            "eval",
            "--split",
            "val_seen",
            "--no-bundle",
            "--variant",
            "full",
        ],
    ] {
        let mut all = args.clone();
        all.extend(["--embedded-scale", "0.03"]);
        let out = run(&all, None);
        assert_eq!(out.status.code(), Some(1), "{all:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("variant full needs a model bundle and --no-bundle was given")
                && err.contains("--bundle DIR or set RACO_BUNDLE=DIR"),
            "{err}"
        );
        assert_eq!(
            err.lines().filter(|l| l.starts_with("error")).count(),
            1,
            "{err}"
        );
        assert!(out.stdout.is_empty());
    }
    // The same through a config file.
    let dir = tempfile::tempdir().expect("tmp");
    let cfg = dir.path().join("run.toml");
    std::fs::write(&cfg, "[eval]\nno-bundle = true\nsplit = \"val_seen\"\n").expect("cfg");
    let out = run(
        &["--config", s(&cfg), "eval", "--embedded-scale", "0.03"],
        None,
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs a model bundle"));
    // $RACO_BUNDLE naming a folder that is no bundle is an error naming the variable.
    let out = cli()
        .args(["eval", "--split", "val_seen", "--embedded-scale", "0.03"])
        .env("RACO_BUNDLE", dir.path())
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("RACO_BUNDLE=") && err.contains("no manifest.json"),
        "{err}"
    );
}

#[test]
fn eval_finds_the_bundle_outside_the_repository_root() {
    // Run from an unrelated directory: the committed bundle is found from the build's source
    // path (not the current directory) and full RACO runs.
    let dir = tempfile::tempdir().expect("tmp");
    let args = [
        "eval",
        "--split",
        "val_seen",
        "--embedded-scale",
        "0.03",
        "--bootstrap",
        "20",
    ];
    let out = cli()
        .args(args)
        .current_dir(dir.path())
        .env_remove("RACO_BUNDLE")
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("RACO (full)") && text.contains("models/embedded"),
        "{text}"
    );
    // $RACO_BUNDLE wins over the repository's bundle.
    let copy = dir.path().join("b");
    std::fs::create_dir(&copy).expect("mkdir");
    for e in std::fs::read_dir(repo().join("models/embedded")).expect("bundle") {
        let e = e.expect("entry");
        std::fs::copy(e.path(), copy.join(e.file_name())).expect("copy");
    }
    let out = cli()
        .args(args)
        .current_dir(dir.path())
        .env("RACO_BUNDLE", &copy)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text2 = String::from_utf8_lossy(&out.stdout);
    assert!(
        text2.contains(&format!("bundle {}", copy.display())),
        "{text2}"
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

/// A bundle runs only with the backbone its manifest says it was trained for: another one is
/// refused with one line naming both; `--allow-backbone-mismatch` runs it and marks the result.
/// A replay of the simulated backbone's outputs (its `recorded_backbone` header) is that
/// backbone, so the committed bundle flies it without a flag.
#[test]
fn a_bundle_is_bound_to_the_backbone_it_was_trained_for() {
    let dir = tempfile::tempdir().expect("tmp");
    let b = dir.path().join("bundle");
    std::fs::create_dir(&b).expect("mkdir");
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/embedded");
    for e in std::fs::read_dir(&repo).expect("bundle") {
        let p = e.expect("entry").path();
        std::fs::copy(&p, b.join(p.file_name().expect("name"))).expect("copy");
    }
    let mpath = b.join("manifest.json");
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&mpath).expect("read")).expect("json");
    m["backbone"] = serde_json::json!({"kind": "python", "name": "my-vln", "sha256": null});
    std::fs::write(&mpath, serde_json::to_vec(&m).expect("ser")).expect("write");
    let json = dir.path().join("eval.json");
    let base = [
        "eval",
        "--split",
        "val_seen",
        "--embedded-scale",
        "0.03",
        "--bootstrap",
        "20",
        "--bundle",
        s(&b),
        "--json",
        s(&json),
    ];
    let out = run(&base, None);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = err
        .lines()
        .find(|l| l.starts_with("error"))
        .expect("an error");
    assert!(
        line.contains("was trained for backbone my-vln (python, no fingerprint)")
            && line.contains("this run flies simulated-hett (simulated, sha256 ")
            && line.contains("--allow-backbone-mismatch")
            && line.contains("manifest.json"),
        "{err}"
    );
    assert!(!json.exists(), "no result file on a refusal");
    let mut allowed = base.to_vec();
    allowed.push("--allow-backbone-mismatch");
    let out = run(&allowed, None);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("result")).expect("json");
    let mm = &v["meta"]["backbone_mismatch"];
    assert_eq!(mm["trained_for"]["name"], "my-vln");
    assert_eq!(mm["flown"]["name"], "simulated-hett");
    // Replay of the simulated backbone: bound like the simulator itself.
    let rec = dir.path().join("rec.jsonl");
    ok(&[
        "eval",
        "--split",
        "val_seen",
        "--embedded-scale",
        "0.03",
        "--bootstrap",
        "20",
        "--variant",
        "base",
        "--no-bundle",
        "--record-backbone",
        s(&rec),
    ]);
    let head = std::fs::read_to_string(&rec).expect("rec");
    assert!(
        head.starts_with("{\"recorded_backbone\":{\"kind\":\"simulated\""),
        "{head:.200}"
    );
    let spec = format!("replay:{}", s(&rec));
    ok(&[
        "eval",
        "--split",
        "val_seen",
        "--embedded-scale",
        "0.03",
        "--bootstrap",
        "20",
        "--backbone",
        &spec,
    ]);
    let out = run(
        &[
            "eval",
            "--split",
            "val_seen",
            "--embedded-scale",
            "0.03",
            "--backbone",
            &spec,
            "--bundle",
            s(&b),
        ],
        None,
    );
    assert_eq!(
        out.status.code(),
        Some(1),
        "the replay is the simulator: my-vln's bundle is refused"
    );
}

/// calibrate-sim reads Train Seen only, fits p_close_stop to the published SR, keeps every
/// source, refuses a target out of reach with nothing written, and the file it writes is a
/// simulator of its own: `--sim-params` flies it under another identity, which the committed
/// bundle (trained for the compiled-in file) refuses.
#[test]
fn calibrate_sim_writes_a_parameter_file_that_names_a_new_simulator() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("sim.toml");
    let line = ok(&[
        "-q",
        "calibrate-sim",
        "--embedded-scale",
        "0.03",
        "--out",
        s(&out),
    ]);
    assert!(
        line.contains("calibrated on ") && line.contains("train_seen episodes"),
        "{line}"
    );
    let text = std::fs::read_to_string(&out).expect("written");
    let f = raco_runtime::world::SimParamFile::parse(&text, "sim.toml").expect("parses");
    let reached = f.calibration.as_ref().expect("calibration").targets["train_seen_sr"];
    assert!((reached[1] - 0.423).abs() < 0.02, "{reached:?}");
    assert!(text.contains("scale=0.03) train_seen"), "{text}");
    // The record names the template even when none was given: the compiled-in file.
    assert!(
        text.contains("--sim-params crates/raco-runtime/data/sim_hett_camera.toml\""),
        "{text}"
    );
    let default = raco_runtime::world::SimParamFile::default_file();
    assert_eq!(f.params.sources(), default.params.sources());
    // A template whose other parameters rule the target out is refused, nothing written.
    let hard = tmp.path().join("hard.toml");
    let mut h = default.clone();
    h.params.p_far.value = [1.0, 1.0];
    std::fs::write(&hard, h.to_toml()).expect("write");
    let bad_out = tmp.path().join("bad.toml");
    let o = run(
        &[
            "-q",
            "calibrate-sim",
            "--embedded-scale",
            "0.03",
            "--sim-params",
            s(&hard),
            "--out",
            s(&bad_out),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("p_close_stop") && err.contains("out of reach"),
        "{err}"
    );
    assert!(!bad_out.exists());
    // The written file flies as another simulator: the committed bundle refuses it.
    let o = run(
        &[
            "-q",
            "eval",
            "--embedded-scale",
            "0.03",
            "--split",
            "val_seen",
            "--sim-params",
            s(&out),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("trained for backbone simulated-hett"), "{err}");
    let base = ok(&[
        "-q",
        "eval",
        "--embedded-scale",
        "0.03",
        "--split",
        "val_seen",
        "--variant",
        "base",
        "--no-bundle",
        "--sim-params",
        s(&out),
    ]);
    assert!(base.contains("RACO-Base"), "{base}");
}

/// The disc view's bundle (`models/disc/embedded`, the default until the camera became the
/// compiled-in simulator) is refused with the default file, the refusal naming both simulators in
/// one line, and flies with the file it was trained for, giving the results it gave as the
/// default (the conventions snapshot's numbers before the switch).
#[test]
fn the_disc_bundle_flies_with_its_own_file_and_is_refused_with_the_default() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let bundle = repo.join("models/disc/embedded");
    let disc = repo.join("crates/raco-runtime/data/sim_hett.toml");
    let args = [
        "-q",
        "eval",
        "--embedded-scale",
        "0.03",
        "--split",
        "val_seen",
        "--bundle",
        s(&bundle),
    ];
    let o = run(&args, None);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("trained for backbone simulated-hett (simulated, sha256 ea72179b578c)")
            && err.contains("this run flies simulated-hett (simulated, sha256 0426e90411db)"),
        "{err}"
    );
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    let mut with_file = args.to_vec();
    with_file.extend(["--sim-params", s(&disc)]);
    let table = ok(&with_file);
    let row = |name: &str| {
        table
            .lines()
            .find(|l| l.starts_with(name))
            .map(|l| l.split_whitespace().collect::<Vec<_>>())
            .unwrap_or_default()
    };
    // NE, SR, OSR, SPL of the main table.
    assert_eq!(
        row("RACO-Base").get(1..),
        Some(&["41.51", "51.35", "77.03", "48.02"][..]),
        "{table}"
    );
    assert_eq!(
        row("RACO (full) ").get(2..),
        Some(&["39.45", "56.76", "79.73", "52.69"][..]),
        "{table}"
    );
}
