//! The CLI's conventions (docs/cli.md) with the real binary: exit codes, stdout/stderr, `-q` /
//! `-v`, `--threads`, the config file and `--show-config`, provenance in every result file,
//! and snapshots of the help and of the table and JSON output.
//!
//! The snapshots are insta's, in `tests/snapshots/conventions__*.snap`. A drifted snapshot fails
//! the test (outside CI insta also leaves the new output beside it as `*.snap.new`); after an
//! intended change of the output, accept it with
//! `INSTA_UPDATE=always cargo test --release -p raco-cli --test conventions` (or `cargo insta
//! review`, if the optional cargo-insta is installed) and review the diff. Volatile fields
//! (version, git revision, paths) are redacted, and the per-episode lists of the JSON are cut to
//! their first two records (the aggregates cover them).
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const SUBCOMMANDS: [&str; 13] = [
    "synth",
    "build",
    "stats",
    "score",
    "compare",
    "eval",
    "features",
    "reproduce",
    "plot",
    "seeds",
    "calibrate-sim",
    "doctor",
    "completions",
];

/// The small embedded dataset every test here runs on.
const SMALL: [&str; 4] = ["--embedded-scale", "0.03", "--bootstrap", "50"];

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs from the repository root, so `--bundle models/embedded` and the printed paths are the
/// same on every machine.
fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(args)
        .current_dir(repo())
        .env_remove("RAYON_NUM_THREADS")
        .output()
        .expect("raco-cli runs")
}

fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "{args:?} failed ({:?}): {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).expect("utf-8 stdout")
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).expect("utf-8 stderr")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn with(base: &[&str], more: &[&str]) -> Vec<String> {
    base.iter().chain(more).map(|x| x.to_string()).collect()
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn read_json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).expect("result file")).expect("json")
}

// ---------------------------------------------------------------- snapshots

/// Checks `actual` against the snapshot `name` (insta's file `conventions__{name}.snap`).
///
/// Insta compares with trailing whitespace trimmed; every output here ends in exactly one
/// newline, and that is checked too, so the text is pinned byte for byte.
fn assert_snapshot(name: &str, actual: &str) {
    assert!(
        actual.ends_with('\n') && !actual.ends_with("\n\n"),
        "{name}: the output does not end in exactly one newline: {actual:?}"
    );
    insta::assert_snapshot!(name, actual);
}

/// Replaces what changes from build to build and cuts per-episode lists.
fn redact(v: &mut Value) {
    match v {
        Value::Object(m) => {
            for (k, x) in m.iter_mut() {
                match (k.as_str(), &*x) {
                    ("version", Value::String(_)) => *x = "[version]".into(),
                    ("git_revision" | "git_dirty", _) => *x = "[git]".into(),
                    ("episodes", Value::Array(a)) if a.len() > 2 => {
                        let n = a.len();
                        let mut keep: Vec<Value> = a[..2].to_vec();
                        keep.push(format!("[{} more episodes]", n - 2).into());
                        *x = Value::Array(keep);
                    }
                    _ => {}
                }
                redact(x);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(redact),
        _ => {}
    }
}

fn json_snapshot(name: &str, text: &str) -> Value {
    let mut v: Value = serde_json::from_str(text).expect("stdout is JSON");
    let raw = v.clone();
    redact(&mut v);
    assert_snapshot(
        name,
        &(serde_json::to_string_pretty(&v).expect("json") + "\n"),
    );
    raw
}

#[test]
fn help_of_every_subcommand() {
    let top = ok(&["--help"]);
    assert_snapshot("help", &stdout(&top));
    // Every subcommand the top-level help lists has its help snapshot.
    let listed: Vec<String> = stdout(&top)
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|c| c != "help")
        .collect();
    assert_eq!(
        listed, SUBCOMMANDS,
        "SUBCOMMANDS is the help's list, in order"
    );
    for sub in SUBCOMMANDS {
        let out = ok(&[sub, "--help"]);
        assert_snapshot(&format!("help_{sub}"), &stdout(&out));
    }
    // The git revision after the version: tests/ux.rs checks it against `git rev-parse HEAD`.
    let v = ok(&["--version"]);
    assert!(
        stdout(&v).starts_with(&format!("raco-cli {} (git ", env!("CARGO_PKG_VERSION"))),
        "{}",
        stdout(&v)
    );
}

#[test]
fn stats_table_and_json() {
    let table = ok(&["stats", "--embedded-scale", "0.03"]);
    assert_snapshot("stats_table", &stdout(&table));
    let json = ok(&["stats", "--embedded-scale", "0.03", "--format", "json"]);
    let v = json_snapshot("stats_json", &stdout(&json));
    assert_eq!(v["provenance"]["command"], "stats");
}

#[test]
fn score_teacher_table_and_json() {
    let args = with(
        &["score", "--split", "val_seen", "--method", "teacher"],
        &SMALL,
    );
    let table = ok(&refs(&args));
    assert_snapshot("score_teacher_table", &stdout(&table));
    let dir = tempfile::tempdir().expect("tmp");
    let file = dir.path().join("score.json");
    let json = ok(&refs(&with(
        &refs(&args),
        &["--format", "json", "--json", s(&file)],
    )));
    json_snapshot("score_teacher_json", &stdout(&json));
    // --format json prints what --json writes.
    assert_eq!(
        std::fs::read_to_string(&file).expect("file"),
        stdout(&json),
        "stdout JSON and the result file differ"
    );
}

#[test]
fn eval_table_and_json() {
    let args = with(
        &["eval", "--split", "val_seen", "--bundle", "models/embedded"],
        &SMALL,
    );
    let table = ok(&refs(&args));
    assert_snapshot("eval_table", &stdout(&table));
    let json = ok(&refs(&with(&refs(&args), &["--format", "json"])));
    let v = json_snapshot("eval_json", &stdout(&json));
    assert_eq!(v["meta"]["variant"], "full");
    assert_eq!(v["provenance"]["seeds"]["random_seed"], 0);
}

// ---------------------------------------------------------------- exit codes, stderr

#[test]
fn exit_codes_0_ok_1_bad_input() {
    for args in [
        &["--help"][..],
        &["--version"],
        &["eval", "--help"],
        &["help", "score"],
    ] {
        assert_eq!(run(args).status.code(), Some(0), "{args:?}");
    }
    for args in [
        &["score", "--bogus"][..],
        &["evaluate"],
        &[],
        &["score", "--split", "val_seen"],
        &["--threads", "0", "stats", "--embedded-scale", "0.03"],
        &["--config", "/nonexistent/run.toml", "stats"],
        &["-q", "-v", "stats"],
    ] {
        let out = run(args);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
        assert!(out.stdout.is_empty(), "{args:?} printed results");
    }
    // Exit 2 is a panic caught in main; no input triggers one (that would be a bug), so the
    // mapping is unit-tested in main.rs (`errors_exit_1_and_panics_exit_2`).
}

#[test]
fn quiet_and_verbose_change_stderr_only_and_no_progress_bar_off_a_terminal() {
    let dir = tempfile::tempdir().expect("tmp");
    let f = dir.path().join("r.json");
    let args = with(
        &[
            "eval",
            "--split",
            "val_seen",
            "--variant",
            "nearest-type+geometry-terminal",
            "--no-bundle",
            "--json",
            s(&f),
        ],
        &SMALL,
    );
    let normal = ok(&refs(&args));
    // stderr is a pipe here: the notes, and no progress bar (it would draw with \r or ESC).
    let err = stderr(&normal);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("using the embedded dataset"), "{err}");
    assert!(!err.contains('\r') && !err.contains('\u{1b}'), "{err:?}");
    let quiet = ok(&refs(&with(&["-q"], &refs(&args))));
    assert!(quiet.stderr.is_empty(), "{}", stderr(&quiet));
    let verbose = ok(&refs(&with(&refs(&args), &["-v"])));
    let err = stderr(&verbose);
    assert!(
        err.contains("debug: ran base and nearest-type+geometry-terminal in"),
        "{err}"
    );
    assert!(
        err.contains(&format!("debug: wrote {}", f.display())),
        "{err}"
    );
    assert_eq!(normal.stdout, quiet.stdout);
    assert_eq!(normal.stdout, verbose.stdout);
}

#[test]
fn results_are_byte_identical_at_any_thread_count() {
    let dir = tempfile::tempdir().expect("tmp");
    let mut files = Vec::new();
    for t in ["1", "3"] {
        let (j, r) = (
            dir.path().join(format!("e{t}.json")),
            dir.path().join(format!("r{t}.jsonl")),
        );
        let args = with(
            &[
                "eval",
                "--split",
                "val_unseen",
                "--bundle",
                "models/embedded",
                "--variant",
                "pre-only",
                "--threads",
                t,
                "--json",
                s(&j),
                "--runs",
                s(&r),
            ],
            &SMALL,
        );
        ok(&refs(&args));
        files.push((std::fs::read(&j).expect("j"), std::fs::read(&r).expect("r")));
    }
    assert!(files[0] == files[1], "--threads changed a result file");
}

// ---------------------------------------------------------------- config file

#[test]
fn show_config_round_trips_and_the_command_line_overrides_the_file() {
    let dir = tempfile::tempdir().expect("tmp");
    let flags = with(
        &[
            "--split",
            "val_seen",
            "--variant",
            "nearest-type+geometry-terminal",
            "--no-bundle",
            "--sim-seed",
            "4",
        ],
        &SMALL,
    );
    let shown = ok(&refs(&with(&["eval", "--show-config"], &refs(&flags))));
    let toml_text = stdout(&shown);
    assert!(toml_text.contains("[eval]\n"), "{toml_text}");
    for line in [
        "split = \"val_seen\"",
        "sim-seed = 4",
        "no-bundle = true",
        "bootstrap = 50",
        "embedded-scale = 0.03",
        "bootstrap-seed = 0",
        "perturb = \"none\"",
    ] {
        assert!(
            toml_text.lines().any(|l| l == line),
            "no `{line}` in\n{toml_text}"
        );
    }
    let cfg = dir.path().join("my.toml");
    std::fs::write(&cfg, &toml_text).expect("write");
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
    let direct = ok(&refs(&with(&["eval", "--json", s(&a)], &refs(&flags))));
    let from_file = ok(&["--config", s(&cfg), "eval", "--json", s(&b)]);
    assert_eq!(direct.stdout, from_file.stdout);
    assert_eq!(
        std::fs::read(&a).expect("a"),
        std::fs::read(&b).expect("b"),
        "the config file did not reproduce the run"
    );
    let v = read_json(&a);
    let hash = v["provenance"]["config_hash"].as_str().expect("hash");
    assert!(
        toml_text.contains(&format!("config_hash {hash} ")),
        "{toml_text}"
    );
    assert_eq!(v["provenance"]["seeds"]["sim_seed"], 4);
    // The same file shows the same configuration, and the command line wins over it.
    let again = ok(&["--config", s(&cfg), "eval", "--show-config"]);
    assert_eq!(stdout(&again), toml_text);
    let over = ok(&[
        "eval",
        "--config",
        s(&cfg),
        "--split",
        "val_unseen",
        "--format",
        "json",
    ]);
    let o: Value = serde_json::from_slice(&over.stdout).expect("json");
    assert_eq!(o["meta"]["split"], "val_unseen");
    assert_ne!(o["provenance"]["config_hash"].as_str(), Some(hash));
    // Shared top-level keys, and a table for another command, in one file.
    std::fs::write(
        &cfg,
        "embedded-scale = 0.03\nthreads = 2\n[score]\nsplit = \"val_seen\"\nmethod = \"teacher\"\nbootstrap = 50\n[eval]\nvariant = \"base\"\n",
    )
    .expect("write");
    let scored = ok(&["--config", s(&cfg), "score", "-q"]);
    let direct = ok(&refs(&with(
        &["score", "--split", "val_seen", "--method", "teacher"],
        &SMALL,
    )));
    assert_eq!(scored.stdout, direct.stdout);
}

#[test]
fn a_bad_config_file_names_file_table_and_key_and_exits_1() {
    let dir = tempfile::tempdir().expect("tmp");
    let cfg = dir.path().join("run.toml");
    for (text, want) in [
        (
            "[eval]\nsplit = \"val_sen\"\n",
            "[eval] key `split`: invalid value 'val_sen': unknown split",
        ),
        (
            "[eval]\nbootstrap = \"many\"\n",
            "[eval] key `bootstrap`: invalid value 'many'",
        ),
        (
            "[eval]\nbootstrap = 1.5\n",
            "[eval] key `bootstrap`: expected an integer, found float",
        ),
        (
            "[eval]\nno-bundle = \"yes\"\n",
            "[eval] key `no-bundle`: expected a boolean, found string",
        ),
        (
            "[eval]\nsplitt = \"val_seen\"\n",
            "[eval] key `splitt`: unknown option of `eval`",
        ),
        // A typo in another command's table is found too.
        (
            "[score]\nmethd = \"teacher\"\n",
            "[score] key `methd`: unknown option of `score`",
        ),
        (
            "[evaluate]\nsplit = \"val_seen\"\n",
            "config table [evaluate]: not a subcommand",
        ),
        (
            "spilt = \"val_seen\"\n",
            "top-level key `spilt`: not an option of any subcommand",
        ),
        ("[eval\n", "config line 1: not valid TOML"),
    ] {
        std::fs::write(&cfg, text).expect("write");
        let out = run(&["--config", s(&cfg), "eval", "--no-bundle"]);
        assert_eq!(out.status.code(), Some(1), "{text}");
        let err = stderr(&out);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(want), "{text}: {err}");
        assert!(err.trim_end().ends_with("run.toml"), "{err}");
        assert!(out.stdout.is_empty());
    }
}

// ---------------------------------------------------------------- provenance

fn check_provenance(v: &Value, command: &str, what: &str) {
    let p = &v["provenance"];
    assert_eq!(p["tool"], "raco-cli", "{what}: {v}");
    assert_eq!(p["version"], env!("CARGO_PKG_VERSION"), "{what}");
    assert_eq!(p["command"], command, "{what}");
    let rev = p["git_revision"].as_str().expect("git_revision");
    assert!(rev == "unknown" || rev.len() == 40, "{what}: {rev}");
    for k in ["config_hash", "data_hash"] {
        assert!(
            p[k].as_str().is_some_and(|h| h.len() == 64),
            "{what}: {k} {p}"
        );
    }
    assert!(p["seeds"].is_object(), "{what}");
}

#[test]
fn every_result_file_records_its_provenance() {
    let dir = tempfile::tempdir().expect("tmp");
    let d = |n: &str| dir.path().join(n);
    let data = ["--embedded-scale", "0.03"];
    ok(&refs(&with(&["build", "--out", s(&d("lguvi"))], &data)));
    check_provenance(
        &read_json(&d("lguvi").join("lguvi_build_report.json")),
        "build",
        "build report",
    );
    ok(&refs(&with(
        &["stats", "--json", s(&d("stats.json"))],
        &data,
    )));
    check_provenance(&read_json(&d("stats.json")), "stats", "stats");
    for (name, seed) in [("t1.json", "0"), ("t2.json", "1")] {
        ok(&refs(&with(
            &[
                "score",
                "--split",
                "val_seen",
                "--method",
                "teacher",
                "--bootstrap-seed",
                seed,
                "--json",
                s(&d(name)),
            ],
            &SMALL,
        )));
    }
    let t1 = read_json(&d("t1.json"));
    check_provenance(&t1, "score", "score");
    assert_eq!(t1["provenance"]["seeds"]["bootstrap_seed"], 0);
    assert_eq!(t1["provenance"]["data_hash"], t1["meta"]["data_hash"]);
    let t2 = read_json(&d("t2.json"));
    assert_ne!(
        t1["provenance"]["config_hash"],
        t2["provenance"]["config_hash"]
    );
    ok(&[
        "compare",
        s(&d("t1.json")),
        s(&d("t2.json")),
        "--json",
        s(&d("cmp.json")),
    ]);
    check_provenance(&read_json(&d("cmp.json")), "compare", "compare");
    ok(&refs(&with(
        &[
            "eval",
            "--split",
            "val_seen",
            "--no-bundle",
            "--variant",
            "nearest-type",
            "--json",
            s(&d("eval.json")),
            "--runs",
            s(&d("runs.jsonl")),
        ],
        &SMALL,
    )));
    let e = read_json(&d("eval.json"));
    check_provenance(&e, "eval", "eval");
    let runs = std::fs::read_to_string(d("runs.jsonl")).expect("runs");
    let header: Value = serde_json::from_str(runs.lines().next().expect("a line")).expect("json");
    check_provenance(&header, "eval", "runs header");
    assert_eq!(header["provenance"], e["provenance"]);
    // The header does not get in the way of scoring the runs.
    let scored = ok(&refs(&with(
        &[
            "score",
            "--split",
            "val_seen",
            "--trajectories",
            s(&d("runs.jsonl")),
            "--format",
            "json",
        ],
        &SMALL,
    )));
    let sv: Value = serde_json::from_slice(&scored.stdout).expect("json");
    assert_eq!(
        sv["aggregate"]["SR"],
        e["scores"]["variant"]["aggregate"]["SR"]
    );
    ok(&refs(&with(
        &[
            "features",
            "--split",
            "val_seen",
            "--no-bundle",
            "--out",
            s(&d("feat")),
        ],
        &data,
    )));
    check_provenance(
        &read_json(&d("feat").join("tables.json")),
        "features",
        "features",
    );
}
