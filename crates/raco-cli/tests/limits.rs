//! Cost bounds (docs/bad-input.md, "Limits", rows 72–79), with the real binary: inputs are
//! read only from regular files (a FIFO or a device is refused by its type, before it is
//! opened), each kind of input has a size cap (`RACO_MAX_<KIND>_MB`), model files are hashed
//! before they are loaded, and the thread count is capped at 4 per core.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn s(p: &Path) -> String {
    p.to_str().expect("utf-8 path").to_string()
}

/// Runs the binary, killing it after 60 s: a blocked read (a FIFO) must fail the test, not hang it.
/// With `-q`: the only line on stderr is the error.
fn run_env(args: &[String], env: &[(&str, &str)]) -> Output {
    run_with(true, args, env)
}

fn run_with(quiet: bool, args: &[String], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_raco-cli"));
    if quiet {
        c.arg("-q");
    }
    c.args(args)
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        c.env(k, v);
    }
    let mut child = c.spawn().unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            child.kill().unwrap();
            panic!("{args:?} still running after 60 s (blocked on an input?)");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// Exit 1 and one `error:` line containing every `want`.
fn refused_env(a: &[String], env: &[(&str, &str)], want: &[&str]) -> String {
    let o = run_env(a, env);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{a:?}: stderr:\n{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{a:?}: stderr must be one line:\n{err}");
    for w in want {
        assert!(lines[0].contains(w), "missing `{w}` in\n{}", lines[0]);
    }
    lines[0].to_string()
}

fn refused(a: &[String], want: &[&str]) -> String {
    refused_env(a, &[], want)
}

fn mkfifo(p: &Path) {
    let st = Command::new("mkfifo").arg(p).status().unwrap();
    assert!(st.success());
}

fn master() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let o = run_env(
            &args(&["synth", "--scale", "0.02", "--out", &s(dir.path())]),
            &[],
        );
        assert!(o.status.success());
        dir
    })
    .path()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.path().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

fn score_with(traj: &Path) -> Vec<String> {
    args(&[
        "score",
        "--embedded-scale",
        "0.02",
        "--split",
        "val_seen",
        "--trajectories",
        &s(traj),
    ])
}

#[test]
fn a_fifo_as_trajectories_is_refused_not_waited_on() {
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("runs.jsonl");
    mkfifo(&f);
    refused(
        &score_with(&f),
        &[
            "cannot read trajectories: trajectory file must be a regular file, this is a FIFO",
            &s(&f),
        ],
    );
}

#[test]
fn a_fifo_as_a_dataset_file_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    copy_dir(master(), &data);
    let split = data.join("citynav/citynav_val_seen.json");
    std::fs::remove_file(&split).unwrap();
    mkfifo(&split);
    refused(
        &args(&["stats", "--data", &s(&data)]),
        &[
            "dataset file must be a regular file, this is a FIFO",
            "citynav_val_seen.json",
        ],
    );
}

#[test]
fn devices_as_inputs_are_refused_by_type() {
    let tmp = tempfile::tempdir().unwrap();
    let b = tmp.path().join("b.json");
    std::fs::write(&b, b"{}").unwrap();
    refused(
        &args(&["compare", "/dev/zero", &s(&b)]),
        &[
            "result file must be a regular file, this is a character device",
            "/dev/zero",
        ],
    );
    refused(
        &score_with(Path::new("/dev/urandom")),
        &["trajectory file must be a regular file, this is a character device"],
    );
    refused(
        &args(&["--config", "/dev/zero", "stats"]),
        &[
            "config file must be a regular file, this is a character device",
            "/dev/zero",
        ],
    );
    refused(
        &args(&[
            "eval",
            "--embedded-scale",
            "0.02",
            "--no-bundle",
            "--variant",
            "base",
        ])
        .into_iter()
        .chain(args(&[
            "--split",
            "val_seen",
            "--backbone",
            "replay:/dev/zero",
        ]))
        .collect::<Vec<_>>(),
        &["backbone replay file must be a regular file, this is a character device"],
    );
}

#[test]
fn an_input_over_its_size_cap_is_refused_and_the_cap_can_be_raised() {
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("runs.jsonl");
    std::fs::write(&f, b"\n").unwrap();
    refused_env(
        &score_with(&f),
        &[("RACO_MAX_TRAJECTORIES_MB", "0")],
        &[
            "trajectory file of 1 bytes is over the 0 MB limit (set RACO_MAX_TRAJECTORIES_MB to raise it)",
            &s(&f),
        ],
    );
    // Raised, the same file is read (and found empty of trajectories, a different error).
    let line = refused_env(&score_with(&f), &[("RACO_MAX_TRAJECTORIES_MB", "5")], &[]);
    assert!(!line.contains("limit"), "{line}");
    refused_env(
        &score_with(&f),
        &[("RACO_MAX_TRAJECTORIES_MB", "lots")],
        &["RACO_MAX_TRAJECTORIES_MB=\"lots\" is not a whole number of megabytes"],
    );
    // The dataset's files have a cap of their own.
    refused_env(
        &args(&["stats", "--data", &s(master())]),
        &[("RACO_MAX_DATASET_FILE_MB", "0")],
        &[
            "dataset file of ",
            "over the 0 MB limit",
            "RACO_MAX_DATASET_FILE_MB",
        ],
    );
}

fn bundle_copy(tmp: &Path) -> PathBuf {
    let b = tmp.join("bundle");
    copy_dir(&repo().join("models/embedded"), &b);
    b
}

fn eval_with(bundle: &Path) -> Vec<String> {
    args(&[
        "eval",
        "--embedded-scale",
        "0.02",
        "--split",
        "val_seen",
        "--bootstrap",
        "10",
        "--bundle",
        &s(bundle),
    ])
}

#[test]
fn a_model_over_its_cap_or_not_a_file_is_refused_before_it_is_loaded() {
    let tmp = tempfile::tempdir().unwrap();
    let b = bundle_copy(tmp.path());
    refused_env(
        &eval_with(&b),
        &[("RACO_MAX_MODEL_MB", "0")],
        &[
            "model file of ",
            "over the 0 MB limit (set RACO_MAX_MODEL_MB",
            ".onnx",
        ],
    );
    let m = b.join("pre_gate.onnx");
    std::fs::remove_file(&m).unwrap();
    mkfifo(&m);
    refused(
        &eval_with(&b),
        &[
            "model file must be a regular file, this is a FIFO",
            "pre_gate.onnx",
        ],
    );
}

#[test]
fn a_thread_count_over_the_cap_is_lowered_with_a_warning() {
    let cores = std::thread::available_parallelism().unwrap().get();
    let cap = 4 * cores;
    let stats = args(&["stats", "--embedded-scale", "0.02"]);
    let mut with_flag = stats.clone();
    with_flag.extend(args(&["--threads", "10000"]));
    for (a, env, what) in [
        (with_flag, vec![], "--threads 10000"),
        (
            stats.clone(),
            vec![("RAYON_NUM_THREADS", "5000")],
            "RAYON_NUM_THREADS 5000",
        ),
    ] {
        let o = run_with(false, &a, &env);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(
            err.contains(&format!(
                "warning: {what} lowered to {cap} threads (4 per core, {cores} cores)"
            )),
            "{err}"
        );
    }
    refused_env(
        &stats,
        &[("RAYON_NUM_THREADS", "many")],
        &["RAYON_NUM_THREADS=\"many\" is not a whole number of threads"],
    );
}

#[test]
fn a_contour_over_the_vertex_cap_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    copy_dir(master(), &data);
    let p = data.join("cityrefer/objects.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    let map = v.as_object().unwrap().keys().next().unwrap().clone();
    let key = v[&map].as_object().unwrap().keys().next().unwrap().clone();
    let n = 20_001;
    let ring: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * f64::from(i) / f64::from(n);
            [10.0 * t.cos(), 10.0 * t.sin()]
        })
        .collect();
    v[&map][&key]["contour"] = serde_json::json!(ring);
    std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    refused(
        &args(&["stats", "--data", &s(&data)]),
        &[
            &format!(
                "(`{map}/{key}`), field `contour`: 20001 vertices, over the cap of 20000 per contour"
            ),
            "objects.json",
        ],
    );
}
