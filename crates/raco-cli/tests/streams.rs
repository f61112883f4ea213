//! Closed and full output streams (docs/cli.md, "Closed and full output streams";
//! docs/bad-input.md rows 61–63), on every subcommand with the real binary:
//! - stdout a pipe whose reader is gone (`raco-cli stats | head -1`): no message, exit 0;
//! - stdout `/dev/full`: one line `error: cannot write to stdout: No space left on device`, exit 1;
//! - stderr `/dev/full` on an error path: still exit 1 (it used to be 101, a panic while panicking).
//!
//! The pipe's read end is closed before the child starts, so every write of the child fails
//! with EPIPE: the test does not depend on timing.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

fn cli() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_raco-cli"));
    c.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."));
    c
}

fn s(p: &Path) -> String {
    p.to_str().expect("utf-8 path").to_string()
}

/// Two result files for `compare`, written once.
fn results() -> &'static (tempfile::TempDir, PathBuf, PathBuf) {
    static R: OnceLock<(tempfile::TempDir, PathBuf, PathBuf)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
        for (p, seed) in [(&a, "0"), (&b, "1")] {
            let o = cli()
                .args([
                    "-q",
                    "score",
                    "--embedded-scale",
                    "0.02",
                    "--split",
                    "val_seen",
                ])
                .args([
                    "--method",
                    "teacher",
                    "--bootstrap",
                    "10",
                    "--bootstrap-seed",
                    seed,
                ])
                .arg("--json")
                .arg(p)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        }
        (dir, a, b)
    })
}

/// Every subcommand with arguments that make it print something, writing its files into `tmp`.
fn every_subcommand(tmp: &Path) -> Vec<(&'static str, Vec<String>)> {
    let small = ["--embedded-scale", "0.02"].map(String::from);
    let with = |name: &'static str, extra: &[&str]| {
        let mut v = vec![name.to_string()];
        v.extend(small.iter().cloned());
        v.extend(extra.iter().map(|x| x.to_string()));
        (name, v)
    };
    let (_, a, b) = results();
    vec![
        (
            "synth",
            vec![
                "synth".into(),
                "--scale".into(),
                "0.02".into(),
                "--out".into(),
                s(&tmp.join("synth")),
            ],
        ),
        with("build", &["--out", &s(&tmp.join("build"))]),
        with("stats", &[]),
        with(
            "score",
            &[
                "--split",
                "val_seen",
                "--method",
                "teacher",
                "--bootstrap",
                "10",
            ],
        ),
        (
            "compare",
            vec![
                "compare".into(),
                s(a),
                s(b),
                "--bootstrap".into(),
                "10".into(),
            ],
        ),
        with(
            "eval",
            &[
                "--split",
                "val_seen",
                "--no-bundle",
                "--variant",
                "base",
                "--bootstrap",
                "10",
            ],
        ),
        with(
            "features",
            &[
                "--split",
                "val_seen",
                "--no-bundle",
                "--out",
                &s(&tmp.join("features")),
            ],
        ),
        with(
            "reproduce",
            &["--bootstrap", "10", "--out", &s(&tmp.join("reproduce"))],
        ),
        ("--help", vec!["stats".into(), "--help".into()]),
        ("--show-config", vec!["eval".into(), "--show-config".into()]),
    ]
}

fn run_with_stdout(args: &[String], stdout: Stdio) -> Output {
    cli()
        .arg("-q")
        .args(args)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

fn dev_full() -> std::fs::File {
    std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full")
}

#[test]
fn a_closed_stdout_ends_every_subcommand_quietly_with_0() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, args) in every_subcommand(tmp.path()) {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let o = run_with_stdout(&args, Stdio::from(writer));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "{name}: stderr:\n{err}");
        assert!(err.is_empty(), "{name}: expected no message, got:\n{err}");
    }
}

#[test]
fn a_full_stdout_is_one_error_line_and_exit_1_on_every_subcommand() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, args) in every_subcommand(tmp.path()) {
        let o = run_with_stdout(&args, Stdio::from(dev_full()));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{name}: stderr:\n{err}");
        assert_eq!(
            err.lines().collect::<Vec<_>>(),
            ["error: cannot write to stdout: No space left on device (os error 28)"],
            "{name}"
        );
    }
}

#[test]
fn a_full_stderr_on_an_error_path_still_exits_1() {
    // A usage error (clap prints it) and a run-time error (main prints it).
    for args in [
        vec!["score", "--split", "val_sen", "--method", "teacher"],
        vec!["stats", "--data", "/nonexistent/raco-dataset"],
    ] {
        let o = cli()
            .args(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::from(dev_full()))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
    }
}

#[test]
fn a_closed_stderr_on_an_error_path_still_exits_1() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = cli()
        .args(["stats", "--data", "/nonexistent/raco-dataset"])
        .stdout(Stdio::null())
        .stderr(Stdio::from(writer))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
}
