//! The user-facing extras of issue 17 with the real binary: `--version` with the git revision,
//! `completions`, `doctor`, plain progress lines off a terminal, one spelling per shared option
//! (old spellings as hidden aliases).
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

/// The small embedded dataset every test here runs on.
const SMALL: [&str; 4] = ["--embedded-scale", "0.03", "--bootstrap", "20"];

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn cli(dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_raco-cli"));
    c.current_dir(dir)
        .env_remove("RAYON_NUM_THREADS")
        .env_remove(PROGRESS_ENV);
    c
}

const PROGRESS_ENV: &str = "RACO_PROGRESS_SECS";

fn run_in(dir: &Path, args: &[&str]) -> Output {
    cli(dir).args(args).output().expect("raco-cli runs")
}

fn run(args: &[&str]) -> Output {
    run_in(&repo(), args)
}

fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "{args:?} failed ({:?}): {}",
        out.status.code(),
        stderr(&out)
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

/// Exit 1 with exactly one line on stderr, the error, containing `want`.
fn one_error_line(out: &Output, want: &str) {
    assert_eq!(out.status.code(), Some(1), "{}", stderr(out));
    let err = stderr(out);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains(want), "want {want:?} in {err}");
}

// ---------------------------------------------------------------- --version

#[test]
fn version_names_the_git_revision_the_binary_was_built_from() {
    let v = stdout(&ok(&["--version"]));
    let head = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(repo())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    let prefix = format!("raco-cli {} (git ", env!("CARGO_PKG_VERSION"));
    match head {
        // Built in this checkout: the short revision of the commit the build saw (build.rs
        // reruns on a commit, so it is HEAD's).
        Some(h) => {
            assert!(v.starts_with(&format!("{prefix}{}", &h[..12])), "{v}");
            assert!(v.ends_with(")\n"), "{v}");
        }
        None => assert_eq!(v, format!("{prefix}revision unknown)\n")),
    }
    assert_eq!(stdout(&ok(&["-V"])), v);
}

// ---------------------------------------------------------------- completions

#[test]
fn completion_scripts_load_in_their_shell_and_offer_the_current_spellings() {
    let bash = stdout(&ok(&["completions", "bash"]));
    assert!(
        bash.contains("--embedded-scale"),
        "bash script lacks the option"
    );
    assert!(bash.contains("doctor"), "bash script lacks the subcommand");
    // The old spellings are hidden aliases: accepted, not offered.
    assert!(!bash.contains(" --scale "), "the hidden alias is offered");
    // bash really loads it and registers the completion function.
    let dir = tempfile::tempdir().expect("tmp");
    let script = dir.path().join("raco-cli.bash");
    std::fs::write(&script, &bash).expect("write");
    let loaded = Command::new("bash")
        .args([
            "-c",
            &format!("source {} && complete -p raco-cli", s(&script)),
        ])
        .output()
        .expect("bash runs");
    assert!(
        loaded.status.success() && stdout(&loaded).contains("raco-cli"),
        "bash could not load the script: {}",
        stderr(&loaded)
    );
    let zsh = stdout(&ok(&["completions", "zsh"]));
    assert!(zsh.starts_with("#compdef raco-cli"), "{}", &zsh[..40]);
    let fish = stdout(&ok(&["completions", "fish"]));
    assert!(fish.contains("complete -c raco-cli"), "fish script");
    assert!(fish.contains("eval"), "fish script lacks eval");
    one_error_line_or_usage(&run(&["completions", "tcsh"]), "tcsh");
}

/// A usage error: exit 1 and clap's message naming the bad value.
fn one_error_line_or_usage(out: &Output, want: &str) {
    assert_eq!(out.status.code(), Some(1), "{}", stderr(out));
    assert!(stderr(out).contains(want), "{}", stderr(out));
    assert!(out.stdout.is_empty());
}

// ---------------------------------------------------------------- doctor

#[test]
fn doctor_passes_in_the_repository_and_names_what_is_missing_elsewhere() {
    let good = ok(&["doctor", "--embedded-scale", "0.03"]);
    let text = stdout(&good);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    for (line, check) in
        lines
            .iter()
            .zip(["raco-cli", "dataset", "onnxruntime", "bundle", "threads"])
    {
        assert!(line.starts_with("ok    "), "{text}");
        assert_eq!(line.split_whitespace().nth(1), Some(check), "{text}");
    }
    assert!(text.contains("libonnxruntime"), "{text}");
    assert!(text.contains("models/embedded ("), "{text}");

    // Elsewhere: no bundle in the current directory, and ORT_DYLIB_PATH names no file.
    let dir = tempfile::tempdir().expect("tmp");
    let bad = cli(dir.path())
        .args(["doctor", "--embedded-scale", "0.03"])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .expect("runs");
    one_error_line(&bad, "2 of 5 checks failed: onnxruntime, bundle");
    let text = stdout(&bad);
    assert!(
        text.contains(
            "FAIL  onnxruntime  ONNX Runtime not found: ORT_DYLIB_PATH names no file: /nonexistent/libonnxruntime.so"
        ),
        "{text}"
    );
    assert!(
        text.contains("FAIL  bundle       no models/embedded/manifest.json"),
        "{text}"
    );
    assert!(text.contains("ok    dataset"), "{text}");

    // A bundle named explicitly is opened from anywhere; a missing dataset is a failed check.
    let bundle = repo().join("models/embedded");
    let moved = cli(dir.path())
        .args(["doctor", "--bundle", s(&bundle), "--data", "no-such-dir"])
        .output()
        .expect("runs");
    one_error_line(&moved, "checks failed: dataset, bundle");
    let text = stdout(&moved);
    assert!(
        text.contains("FAIL  dataset      dataset directory does not exist: no-such-dir"),
        "{text}"
    );
    assert!(text.contains("ok    onnxruntime"), "{text}");
}

// ---------------------------------------------------------------- progress

fn progress_lines(err: &str) -> Vec<&str> {
    err.lines()
        .filter(|l| l.starts_with("progress: "))
        .collect()
}

#[test]
fn progress_off_a_terminal_is_plain_lines_with_label_count_and_eta() {
    let args = with(
        &[
            "eval",
            "--split",
            "val_seen",
            "--variant",
            "nearest-type+geometry-terminal",
            "--no-bundle",
            "--threads",
            "1",
        ],
        &SMALL,
    );
    let out = cli(&repo())
        .args(refs(&args))
        .env(PROGRESS_ENV, "0")
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(!err.contains('\r') && !err.contains('\u{1b}'), "{err:?}");
    let lines = progress_lines(&err);
    // Two runs (base, the variant), a line at each 10% step of each.
    assert_eq!(lines.len(), 20, "{err}");
    for (i, label) in [
        (0, "val_seen base "),
        (10, "val_seen nearest-type+geometry-terminal "),
    ] {
        assert!(lines[i].starts_with(&format!("progress: {label}")), "{err}");
        assert!(
            lines[i].contains("(10%)") && lines[i].contains("ETA"),
            "{err}"
        );
        assert!(lines[i + 9].contains("(100%)"), "{err}");
        assert!(!lines[i + 9].contains("ETA"), "{err}");
    }
    // The default interval (5 s) is longer than this run: no line; -q: none either.
    let default = ok(&refs(&args));
    assert!(progress_lines(&stderr(&default)).is_empty());
    let quiet = cli(&repo())
        .args(refs(&with(&["-q"], &refs(&args))))
        .env(PROGRESS_ENV, "0")
        .output()
        .expect("runs");
    assert!(quiet.stderr.is_empty(), "{}", stderr(&quiet));
    assert_eq!(quiet.stdout, out.stdout);
}

// ---------------------------------------------------------------- one name per option

#[test]
fn synth_takes_the_shared_spelling_and_its_old_one_as_a_hidden_alias() {
    let dir = tempfile::tempdir().expect("tmp");
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    ok(&[
        "synth",
        "--out",
        s(&a),
        "--embedded-scale",
        "0.02",
        "--embedded-seed",
        "3",
    ]);
    ok(&["synth", "--out", s(&b), "--scale", "0.02", "--seed", "3"]);
    let cfg = dir.path().join("old.toml");
    std::fs::write(&cfg, "[synth]\nscale = 0.02\nseed = 3\n").expect("write");
    ok(&["--config", s(&cfg), "synth", "--out", s(&c)]);
    for f in ["cityrefer/objects.json", "citynav/citynav_val_seen.json"] {
        let x = std::fs::read(a.join(f)).expect("a");
        assert_eq!(x, std::fs::read(b.join(f)).expect("b"), "{f}");
        assert_eq!(x, std::fs::read(c.join(f)).expect("c"), "{f}");
    }
    // The data written is the one score generates in memory from the same options.
    let from_dir = ok(&[
        "score",
        "--data",
        s(&a),
        "--split",
        "val_seen",
        "--method",
        "teacher",
        "--format",
        "json",
        "--bootstrap",
        "10",
    ]);
    let v: Value = serde_json::from_slice(&from_dir.stdout).expect("json");
    assert!(v["meta"]["episodes_evaluated"].as_u64().unwrap() > 0);
    let help = stdout(&ok(&["synth", "--help"]));
    assert!(help.contains("--embedded-scale <S>"), "{help}");
    assert!(!help.contains("--scale <"), "{help}");
    let shown = stdout(&ok(&[
        "synth",
        "--out",
        "x",
        "--scale",
        "0.5",
        "--show-config",
    ]));
    assert!(shown.contains("embedded-scale = 0.5"), "{shown}");
}
