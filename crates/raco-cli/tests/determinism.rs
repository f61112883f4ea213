//! Same inputs, same bytes: every command's outputs at 1, 2 and 8 worker threads, across two
//! runs, and after an interrupted run is resumed (SIGKILL, then the same command again).
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn cli() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_raco-cli"));
    c.current_dir(repo());
    c
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn bundle() -> String {
    repo().join("models/embedded").display().to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn ok(args: &[&str], threads: Option<&str>) -> Output {
    let mut c = cli();
    c.args(args);
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t);
    }
    let out = c.output().expect("raco-cli runs");
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Every file under `dir` with its bytes, sorted by relative path.
fn files_under(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

fn assert_same(what: &str, a: &[(PathBuf, Vec<u8>)], b: &[(PathBuf, Vec<u8>)]) {
    let names = |v: &[(PathBuf, Vec<u8>)]| v.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(a), names(b), "{what}: not the same files");
    for ((p, x), (_, y)) in a.iter().zip(b) {
        assert!(x == y, "{what}: {} differs", p.display());
    }
}

fn synth(dir: &Path) {
    ok(&["synth", "--out", s(dir), "--scale", "0.02"], None);
}

#[test]
fn build_is_the_same_at_any_thread_count_and_across_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    synth(&data);
    let mut outs = Vec::new();
    for (i, t) in ["1", "2", "8", "8"].iter().enumerate() {
        let out = tmp.path().join(format!("lguvi{i}"));
        ok(&["build", "--data", s(&data), "--out", s(&out)], Some(t));
        outs.push(files_under(&out));
    }
    assert_eq!(outs[0].len(), 5, "four split files and the report");
    for o in &outs[1..] {
        assert_same("build", &outs[0], o);
    }
}

#[test]
fn score_is_the_same_at_any_thread_count_and_across_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let mut outs = Vec::new();
    for (i, t) in ["1", "2", "8", "8"].iter().enumerate() {
        let json = tmp.path().join(format!("s{i}.json"));
        let o = ok(
            &[
                "score",
                "--embedded-scale",
                "0.03",
                "--split",
                "val_unseen",
                "--method",
                "teacher",
                "--bootstrap",
                "300",
                "--json",
                s(&json),
            ],
            Some(t),
        );
        outs.push((o.stdout, std::fs::read(&json).unwrap()));
    }
    for o in &outs[1..] {
        assert!(
            o == &outs[0],
            "score output differs between thread counts or runs"
        );
    }
}

fn eval_args<'a>(dir: &'a Path, tag: &str, extra: &[&'a str]) -> (Vec<String>, [PathBuf; 3]) {
    let files = [
        dir.join(format!("{tag}.json")),
        dir.join(format!("{tag}.runs.jsonl")),
        dir.join(format!("{tag}.backbone.jsonl")),
    ];
    let mut args: Vec<String> = [
        "eval",
        "--embedded-scale",
        "0.05",
        "--split",
        "train_seen",
        "--variant",
        "full",
        "--bundle",
        &bundle(),
        "--bootstrap",
        "100",
        "--json",
        s(&files[0]),
        "--runs",
        s(&files[1]),
        "--record-backbone",
        s(&files[2]),
    ]
    .map(String::from)
    .to_vec();
    args.extend(extra.iter().map(|x| x.to_string()));
    (args, files)
}

fn read_all(files: &[PathBuf]) -> Vec<Vec<u8>> {
    files.iter().map(|f| std::fs::read(f).unwrap()).collect()
}

#[test]
fn eval_is_the_same_at_any_thread_count_and_across_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let mut outs = Vec::new();
    for (i, t) in ["1", "2", "8", "8"].iter().enumerate() {
        let (args, files) = eval_args(tmp.path(), &format!("e{i}"), &["--threads", t]);
        let o = ok(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
        let mut got = read_all(&files);
        got.push(o.stdout);
        outs.push(got);
    }
    for o in &outs[1..] {
        for (k, (x, y)) in outs[0].iter().zip(o).enumerate() {
            assert!(
                x == y,
                "eval output {k} (json, runs, backbone, stdout) differs"
            );
        }
    }
}

/// Spawns `args`, waits until `ready()` holds, kills the process (SIGKILL) and returns whether
/// it was still running when killed.
fn kill_when(args: &[String], ready: impl Fn() -> bool) -> bool {
    let mut child = cli()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("finished ({status}) before it could be interrupted");
        }
        if ready() {
            child.kill().unwrap();
            child.wait().unwrap();
            return true;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "never became ready"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn lines(p: &Path) -> usize {
    std::fs::read(p).map_or(0, |b| b.iter().filter(|c| **c == b'\n').count())
}

#[test]
fn eval_resumed_after_sigkill_gives_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let cp = tmp.path().join("eval.checkpoint");
    let cp_s = cp.display().to_string();
    // The reference: no checkpoint, 8 threads.
    let (args, ref_files) = eval_args(tmp.path(), "ref", &["--threads", "8"]);
    let r = ok(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
    let reference = read_all(&ref_files);

    // Interrupted at one thread once the journal holds the header and two chunks...
    let (args, files) = eval_args(tmp.path(), "cp", &["--threads", "1", "--checkpoint", &cp_s]);
    assert!(kill_when(&args, || lines(&cp) >= 3));
    let journalled = lines(&cp);
    assert!(journalled >= 3);
    for f in &files {
        assert!(!f.exists(), "an interrupted eval left {}", f.display());
    }
    // ...a torn last line, as a kill mid-write leaves it...
    let mut j = std::fs::OpenOptions::new().append(true).open(&cp).unwrap();
    std::io::Write::write_all(&mut j, b"{\"chunk\": 99, \"episodes\": [\"(").unwrap();
    drop(j);
    // ...and resumed at two threads: the finished chunks are read back, not run again.
    let (args, files) = eval_args(tmp.path(), "cp", &["--threads", "2", "--checkpoint", &cp_s]);
    let o = ok(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
    let err = String::from_utf8_lossy(&o.stderr);
    let done = journalled - 1;
    assert!(
        err.contains(&format!("resuming from {cp_s}: {done} of ")),
        "{err}"
    );
    assert!(o.stdout == r.stdout, "stdout differs after the resume");
    for (k, (x, y)) in reference.iter().zip(read_all(&files)).enumerate() {
        assert!(*x == y, "eval output {k} differs after the resume");
    }
    assert!(!cp.exists(), "the journal is removed when eval finishes");
}

#[test]
fn eval_checkpoint_of_another_configuration_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cp = tmp.path().join("eval.checkpoint");
    let cp_s = cp.display().to_string();
    let (args, _) = eval_args(tmp.path(), "a", &["--threads", "1", "--checkpoint", &cp_s]);
    assert!(kill_when(&args, || lines(&cp) >= 2));
    let before = std::fs::read(&cp).unwrap();
    let (args, files) = eval_args(tmp.path(), "b", &["--sim-seed", "1", "--checkpoint", &cp_s]);
    let o = cli().args(&args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    // The embedded dataset's note, then the one error line.
    let errors: Vec<&str> = err
        .lines()
        .filter(|l| !l.starts_with("using the embedded"))
        .collect();
    assert_eq!(errors.len(), 1, "{err}");
    assert!(
        err.contains("checkpoint was written by another configuration (`backbone` is simulated-hett (seed 0) there, simulated-hett (seed 1) here)")
            && err.trim_end().ends_with(&cp_s),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&cp).unwrap(),
        before,
        "a refused journal is left as it was"
    );
    for f in &files {
        assert!(!f.exists());
    }
    // A damaged line in the middle is refused with its number, not silently recomputed.
    let mut text = before.clone();
    text.extend_from_slice(b"not json\n{\"chunk\": 1}\n");
    std::fs::write(&cp, &text).unwrap();
    let (args, _) = eval_args(tmp.path(), "c", &["--checkpoint", &cp_s]);
    let o = cli().args(&args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let n = lines(&cp) - 1;
    assert!(
        err.contains(&format!("checkpoint line {n}: damaged chunk")),
        "{err}"
    );
}

/// `--checkpoint` naming a file that is not a journal (a result file given by mistake, with no
/// newline) is refused and left as it was, not taken for a torn header and overwritten.
#[test]
fn eval_checkpoint_that_is_not_a_journal_is_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let cp = tmp.path().join("score.json");
    std::fs::write(&cp, b"{\"aggregate\":{}}").unwrap();
    let cp_s = cp.display().to_string();
    let (args, files) = eval_args(tmp.path(), "d", &["--checkpoint", &cp_s]);
    let o = cli().args(&args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("checkpoint line 1: not a checkpoint journal (refusing to overwrite it)")
            && err.trim_end().ends_with(&cp_s),
        "{err}"
    );
    assert_eq!(std::fs::read(&cp).unwrap(), b"{\"aggregate\":{}}");
    for f in &files {
        assert!(!f.exists());
    }
}

#[test]
fn features_are_the_same_at_any_thread_count_and_across_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let mut outs = Vec::new();
    for (i, t) in ["1", "2", "8", "8"].iter().enumerate() {
        let out = tmp.path().join(format!("f{i}"));
        ok(
            &[
                "features",
                "--embedded-scale",
                "0.03",
                "--split",
                "train_seen",
                "--variant",
                "pre-only",
                "--bundle",
                &bundle(),
                "--threads",
                t,
                "--out",
                s(&out),
            ],
            None,
        );
        outs.push(files_under(&out));
    }
    assert!(
        outs[0].len() > 5,
        "{:?}",
        outs[0].iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for o in &outs[1..] {
        assert_same("features", &outs[0], o);
    }
}

/// The reports, unmasked: every byte must match across fresh runs. Only `timing.json` (the
/// measured times) and the cache (each run's own compute seconds) are left out.
fn reports(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    files_under(dir)
        .into_iter()
        .filter(|(p, _)| !p.starts_with("cache") && p != Path::new("timing.json"))
        .collect()
}

fn reproduce_args(out: &Path, threads: &str) -> Vec<String> {
    [
        "reproduce",
        "--embedded-scale",
        "0.03",
        "--bootstrap",
        "100",
        "--bundle",
        &bundle(),
        "--threads",
        threads,
        "--out",
        s(out),
    ]
    .map(String::from)
    .to_vec()
}

#[test]
fn reproduce_is_the_same_at_any_thread_count_and_after_a_kill() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    ok(
        &reproduce_args(&a, "1")
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
        None,
    );
    let b = tmp.path().join("b");
    ok(
        &reproduce_args(&b, "8")
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
        None,
    );
    assert_same("reproduce at 1 and 8 threads", &reports(&a), &reports(&b));

    // Killed once three runs are cached, then run again: the cached runs are reused and the
    // reports are those of an uninterrupted run.
    let c = tmp.path().join("c");
    let cache = c.join("cache");
    let cached = || std::fs::read_dir(&cache).map_or(0, |d| d.count());
    assert!(kill_when(&reproduce_args(&c, "2"), || cached() >= 3));
    assert!(
        !c.join("report.md").exists(),
        "a killed reproduce wrote its report"
    );
    let left = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .count();
    let o = ok(
        &reproduce_args(&c, "2")
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
        None,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(": cached"),
        "the resumed run reused nothing: {err}"
    );
    assert!(err.contains(": ran "), "{err}");
    assert_same("reproduce after a kill", &reports(&a), &reports(&c));
    // A temporary file of the killed write may stay in the cache; it is never read as an entry.
    assert!(left <= 1, "{left} temporary files in the cache");
}
