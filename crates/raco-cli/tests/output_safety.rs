//! Output safety (docs/cli.md, "Output safety"; docs/bad-input.md rows 64–71), with the real
//! binary: an output path that is an input, or another output, of the same run is refused
//! before anything is read or written, naming both options; the input keeps its bytes.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run_in<S: AsRef<std::ffi::OsStr>>(dir: &Path, args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("raco-cli runs")
}

fn run<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    run_in(&repo(), args)
}

fn s(p: &Path) -> String {
    p.to_str().expect("utf-8 path").to_string()
}

/// One dataset per test process, written by `raco-cli synth`.
fn master() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let o = run(&["synth", "--scale", "0.02", "--out", &s(dir.path())]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir
    })
    .path()
}

/// Exit 1, one `error:` line containing every `want`, and every file in `kept` unchanged.
fn refused(args: &[String], want: &[&str], kept: &[&Path]) -> String {
    let before: Vec<Option<Vec<u8>>> = kept.iter().map(|p| std::fs::read(p).ok()).collect();
    let o = run(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{args:?}: stderr:\n{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: stderr must be one line:\n{err}");
    assert!(lines[0].starts_with("error: "), "{}", lines[0]);
    for w in want {
        assert!(lines[0].contains(w), "missing `{w}` in\n{}", lines[0]);
    }
    for (p, b) in kept.iter().zip(before) {
        assert_eq!(std::fs::read(p).ok(), b, "{} changed", p.display());
    }
    lines[0].to_string()
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

#[test]
fn json_naming_a_split_file_is_refused() {
    let split = master().join("citynav/citynav_val_seen.json");
    let a = args(&[
        "score",
        "--data",
        &s(master()),
        "--split",
        "val_seen",
        "--method",
        "teacher",
        "--json",
        &s(&split),
    ]);
    refused(
        &a,
        &[
            "--json",
            "is the same file as the input --data file citynav/citynav_val_seen.json",
        ],
        &[&split],
    );
    // `stats --json` too.
    let a = args(&["stats", "--data", &s(master()), "--json", &s(&split)]);
    refused(&a, &["--json", "citynav_val_seen.json"], &[&split]);
}

#[test]
fn json_naming_the_bundle_manifest_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let b = tmp.path().join("bundle");
    std::fs::create_dir(&b).unwrap();
    for e in std::fs::read_dir(repo().join("models/embedded")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), b.join(e.file_name())).unwrap();
    }
    let m = b.join("manifest.json");
    let a = args(&[
        "eval",
        "--embedded-scale",
        "0.02",
        "--split",
        "val_seen",
        "--bundle",
        &s(&b),
        "--json",
        &s(&m),
    ]);
    refused(
        &a,
        &[
            "--json",
            "same file as the input --bundle file manifest.json",
        ],
        &[&m],
    );
}

#[test]
fn json_naming_the_trajectories_file_is_refused_also_through_a_hard_link() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path().join("runs.jsonl");
    std::fs::write(&t, b"{\"episode_id\": 1}\n").unwrap();
    let h = tmp.path().join("hard.json");
    std::fs::hard_link(&t, &h).unwrap();
    for out in [&t, &h] {
        let a = args(&[
            "score",
            "--embedded-scale",
            "0.02",
            "--split",
            "val_seen",
            "--trajectories",
            &s(&t),
            "--json",
            &s(out),
        ]);
        refused(
            &a,
            &["--json", "same file as the input --trajectories"],
            &[&t],
        );
    }
}

#[test]
fn json_naming_a_compare_input_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let (a_, b_) = (tmp.path().join("a.json"), tmp.path().join("b.json"));
    std::fs::write(&a_, b"{}").unwrap();
    std::fs::write(&b_, b"{}").unwrap();
    let a = args(&["compare", &s(&a_), &s(&b_), "--json", &s(&b_)]);
    refused(
        &a,
        &["--json", "same file as the input compare input B"],
        &[&b_],
    );
}

#[test]
fn json_naming_the_config_file_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let c = tmp.path().join("run.toml");
    std::fs::write(&c, "threads = 1\n").unwrap();
    let a = args(&[
        "--config",
        &s(&c),
        "stats",
        "--embedded-scale",
        "0.02",
        "--json",
        &s(&c),
    ]);
    refused(&a, &["--json", "same file as the input --config"], &[&c]);
}

/// The five output options of `eval`.
const EVAL_OUTPUTS: [&str; 5] = [
    "--json",
    "--runs",
    "--record",
    "--record-backbone",
    "--checkpoint",
];

/// The property: for **every** pair of `eval`'s output options and every way of spelling one
/// file twice (the same path, a relative path, `..`, a symlinked folder, a dangling symlink, a
/// hard link or a symlink to an existing file), the run is refused naming both options, and
/// nothing is written. Exhaustive over the pairs and spellings rather than sampled.
#[test]
fn any_two_output_flags_naming_one_file_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::create_dir(d.join("sub")).unwrap();
    std::os::unix::fs::symlink(d.join("sub"), d.join("link")).unwrap();
    std::fs::write(d.join("existing.json"), b"keep me").unwrap();
    std::fs::hard_link(d.join("existing.json"), d.join("hard.json")).unwrap();
    std::os::unix::fs::symlink(d.join("existing.json"), d.join("soft.json")).unwrap();
    std::os::unix::fs::symlink(d.join("sub/target.json"), d.join("dangling.json")).unwrap();
    // (first spelling, second spelling, run in this folder)
    let spellings: Vec<(String, String, PathBuf)> = vec![
        (s(&d.join("x.json")), s(&d.join("x.json")), repo()),
        (s(&d.join("x.json")), "x.json".into(), d.to_path_buf()),
        (s(&d.join("x.json")), s(&d.join("sub/../x.json")), repo()),
        (s(&d.join("sub/x.json")), s(&d.join("link/x.json")), repo()),
        (
            s(&d.join("sub/target.json")),
            s(&d.join("dangling.json")),
            repo(),
        ),
        (s(&d.join("existing.json")), s(&d.join("hard.json")), repo()),
        (s(&d.join("existing.json")), s(&d.join("soft.json")), repo()),
    ];
    let mut cases = 0;
    for (i, f1) in EVAL_OUTPUTS.iter().enumerate() {
        for f2 in &EVAL_OUTPUTS[i + 1..] {
            for (p1, p2, cwd) in &spellings {
                let mut a = args(&[
                    "eval",
                    "--embedded-scale",
                    "0.02",
                    "--split",
                    "val_seen",
                    "--no-bundle",
                    "--variant",
                    "base",
                ]);
                a.extend([f1.to_string(), p1.clone(), f2.to_string(), p2.clone()]);
                let o = run_in(cwd, &a);
                let err = String::from_utf8_lossy(&o.stderr);
                assert_eq!(o.status.code(), Some(1), "{a:?}: {err}");
                assert_eq!(err.lines().count(), 1, "{a:?}: {err}");
                assert!(
                    err.contains(&format!("{f1} ")) && err.contains(&format!("{f2} ")),
                    "{a:?}: {err}"
                );
                assert!(err.contains("are the same file"), "{err}");
                cases += 1;
            }
        }
    }
    assert_eq!(cases, 10 * spellings.len());
    // Nothing was written: only the files the test made.
    let mut names: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "dangling.json",
            "existing.json",
            "hard.json",
            "link",
            "soft.json",
            "sub"
        ]
    );
    assert!(std::fs::read_dir(d.join("sub")).unwrap().next().is_none());
    assert_eq!(std::fs::read(d.join("existing.json")).unwrap(), b"keep me");
}

#[test]
fn distinct_outputs_and_devices_are_accepted() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let mut a = args(&[
        "eval",
        "--embedded-scale",
        "0.02",
        "--split",
        "val_seen",
        "--no-bundle",
        "--variant",
        "base",
        "--bootstrap",
        "10",
        "--runs",
        "/dev/null",
        "--record-backbone",
        "/dev/null",
    ]);
    for (f, n) in [
        ("--json", "e.json"),
        ("--record", "r.mcap"),
        ("--checkpoint", "cp.jsonl"),
    ] {
        a.extend([f.to_string(), s(&d.join(n))]);
    }
    let o = run(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.join("e.json").is_file() && d.join("r.mcap").is_file());
    assert!(
        !d.join("cp.jsonl").exists(),
        "the journal is removed at the end"
    );
}

#[test]
fn synth_into_a_folder_that_is_not_empty_needs_force() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let o = run(&["synth", "--scale", "0.02", "--out", &s(&data)]);
    assert!(o.status.success());
    let objects = data.join("cityrefer/objects.json");
    std::fs::write(&objects, b"[] edited by hand").unwrap();
    refused(
        &args(&["synth", "--scale", "0.02", "--out", &s(&data)]),
        &["synth --out: the folder is not empty", "--force", &s(&data)],
        &[&objects],
    );
    let o = run(&["synth", "--scale", "0.02", "--force", "--out", &s(&data)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_ne!(std::fs::read(&objects).unwrap(), b"[] edited by hand");
}
