//! The bad-input catalogue of `docs/bad-input.md`: one test per row, each driving the real
//! binary on a dataset `raco-cli synth` wrote (tiny scale) with one thing broken.
//!
//! Every refusal must be: exit code 1 (never 2 or a panic's 101), exactly one line on stderr that
//! names the file, the record and the field (where the input has them), and no output file, not
//! even a temporary one, left behind.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;
use sha2::{Digest, Sha256};

fn cli() -> Command {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// One clean dataset per test process, written once by `raco-cli synth`.
fn master() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let out = cli()
            .args(["synth", "--out", s(dir.path()), "--scale", "0.02"])
            .output()
            .expect("synth runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
    .path()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// A private copy of the dataset (and, on demand, of the committed bundle) to break.
struct Case {
    tmp: tempfile::TempDir,
    data: PathBuf,
}

impl Case {
    fn new() -> Case {
        let tmp = tempfile::tempdir().unwrap();
        let data = tmp.path().join("data");
        copy_dir(master(), &data);
        Case { tmp, data }
    }

    fn file(&self, rel: &str) -> PathBuf {
        self.data.join(rel)
    }

    /// Where a command is told to write; it must not exist after a refusal.
    fn out(&self, name: &str) -> PathBuf {
        self.tmp.path().join("results").join(name)
    }

    fn json(&self, rel: &str) -> Value {
        serde_json::from_slice(&std::fs::read(self.file(rel)).unwrap()).unwrap()
    }

    fn set_json(&self, rel: &str, edit: impl FnOnce(&mut Value)) {
        let mut v = self.json(rel);
        edit(&mut v);
        std::fs::write(self.file(rel), serde_json::to_vec(&v).unwrap()).unwrap();
    }

    fn set_text(&self, rel: &str, edit: impl FnOnce(String) -> String) {
        let t = std::fs::read_to_string(self.file(rel)).unwrap();
        std::fs::write(self.file(rel), edit(t)).unwrap();
    }

    /// A copy of `models/embedded` to tamper with.
    fn bundle(&self) -> PathBuf {
        let b = self.tmp.path().join("bundle");
        if !b.exists() {
            copy_dir(&repo().join("models/embedded"), &b);
        }
        b
    }

    fn edit_manifest(&self, edit: impl FnOnce(&mut Value)) {
        let p = self.bundle().join("manifest.json");
        let mut v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    }

    /// Puts a model from `tests/data/bad_models` in place of `pre_gate.onnx`, with the manifest's
    /// sha256 updated, so only the signature check can refuse it.
    fn replace_pre_gate(&self, stem: &str) {
        self.replace_model("pre_gate", stem);
    }

    /// [`Case::replace_pre_gate`] for the bundle model `name`.
    fn replace_model(&self, name: &str, stem: &str) {
        let src = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/bad_models")
            .join(format!("{stem}.onnx"));
        let bytes = std::fs::read(src).unwrap();
        std::fs::write(self.bundle().join(format!("{name}.onnx")), &bytes).unwrap();
        let sha: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        self.edit_manifest(|m| m["models"][name]["sha256"] = Value::from(sha));
    }

    fn build(&self) -> (Vec<String>, PathBuf) {
        let out = self.out("lguvi");
        let args = vec![
            "build".into(),
            "--data".into(),
            s(&self.data).into(),
            "--out".into(),
            s(&out).into(),
        ];
        (args, out)
    }

    fn score(&self, extra: &[&str]) -> (Vec<String>, PathBuf) {
        let out = self.out("score.json");
        let mut args: Vec<String> = [
            "score",
            "--data",
            s(&self.data),
            "--split",
            "val_seen",
            "--bootstrap",
            "10",
            "--json",
            s(&out),
        ]
        .map(String::from)
        .to_vec();
        if extra.is_empty() {
            args.extend(["--method".into(), "teacher".into()]);
        }
        args.extend(extra.iter().map(|x| x.to_string()));
        (args, out)
    }

    /// `eval` with a bundle (the committed one unless the case made a copy).
    fn eval(&self, extra: &[&str]) -> (Vec<String>, PathBuf) {
        let out = self.out("eval.json");
        let bundle = if self.tmp.path().join("bundle").exists() {
            self.bundle()
        } else {
            repo().join("models/embedded")
        };
        let mut args: Vec<String> = [
            "eval",
            "--data",
            s(&self.data),
            "--split",
            "val_seen",
            "--bundle",
            s(&bundle),
            "--bootstrap",
            "10",
            "--json",
            s(&out),
        ]
        .map(String::from)
        .to_vec();
        args.extend(extra.iter().map(|x| x.to_string()));
        (args, out)
    }

    /// A complete runs file of variant base on val_seen, to corrupt.
    fn runs_file(&self) -> PathBuf {
        let runs = self.tmp.path().join("runs.jsonl");
        let o = run(&[
            "eval",
            "--data",
            s(&self.data),
            "--split",
            "val_seen",
            "--no-bundle",
            "--variant",
            "base",
            "--bootstrap",
            "10",
            "--runs",
            s(&runs),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        runs
    }

    /// The simulated backbone's outputs on val_seen in the replay format, to corrupt.
    fn replay_file(&self) -> PathBuf {
        let rec = self.tmp.path().join("backbone.jsonl");
        let o = run(&[
            "eval",
            "--data",
            s(&self.data),
            "--split",
            "val_seen",
            "--no-bundle",
            "--variant",
            "base",
            "--bootstrap",
            "10",
            "--record-backbone",
            s(&rec),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        rec
    }
}

fn run<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    cli()
        .args(args)
        .current_dir(repo())
        .output()
        .expect("raco-cli runs")
}

/// Runs a command that must be refused; checks the contract and returns the error line.
fn refused(cmd: (Vec<String>, PathBuf), want: &[&str]) -> String {
    let (args, output) = cmd;
    let out = run(&args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{args:?}: expected exit 1, stderr:\n{err}"
    );
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "stderr must be one line:\n{err}");
    let line = lines[0];
    assert!(line.starts_with("error: "), "{line}");
    for w in want {
        assert!(line.contains(w), "missing `{w}` in\n{line}");
    }
    // `RACO_BAD_INPUT_LOG=FILE` collects each test's error line (docs/bad-input.md quotes them).
    if let Ok(log) = std::env::var("RACO_BAD_INPUT_LOG") {
        let test = std::thread::current().name().unwrap_or("?").to_string();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .unwrap();
        std::io::Write::write_all(&mut f, format!("{test}\t{line}\n").as_bytes()).unwrap();
    }
    assert!(!output.exists(), "{} was written", output.display());
    if let Some(dir) = output.parent().filter(|d| d.is_dir()) {
        for e in std::fs::read_dir(dir).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.contains(".tmp"), "temporary file {name} left behind");
        }
    }
    line.to_string()
}

const VAL: &str = "citynav/citynav_val_seen.json";
const OBJECTS: &str = "cityrefer/objects.json";
const MANIFEST: &str = "lguvi_synth/manifest.json";
const APPEARANCE: &str = "lguvi_synth/object_appearance.json";

// ---- dataset files -------------------------------------------------------------------------

#[test]
fn truncated_json() {
    let c = Case::new();
    let bytes = std::fs::read(c.file(VAL)).unwrap();
    std::fs::write(c.file(VAL), &bytes[..bytes.len() / 2]).unwrap();
    refused(c.build(), &["file is truncated (element ", "at byte", VAL]);
}

#[test]
fn invalid_utf8() {
    let c = Case::new();
    let mut bytes = std::fs::read(c.file(OBJECTS)).unwrap();
    let at = bytes.windows(11).position(|w| w == b"rectangular").unwrap();
    bytes[at] = 0xff;
    std::fs::write(c.file(OBJECTS), &bytes).unwrap();
    refused(
        c.build(),
        &[
            "record 0 (`birmingham_block_0/0`), field `descriptions[0]`: invalid UTF-8",
            OBJECTS,
        ],
    );
}

#[test]
fn wrong_type() {
    let c = Case::new();
    c.set_json(VAL, |v| v[3]["object_ids"] = Value::from("108"));
    refused(
        c.build(),
        &[
            "record 3, field `object_ids`: invalid type: string \"108\", expected a sequence",
            VAL,
        ],
    );
}

#[test]
fn missing_field() {
    let c = Case::new();
    c.set_json(VAL, |v| {
        v[2].as_object_mut().unwrap().remove("trajectory");
    });
    refused(
        c.build(),
        &["record 2 (`(", "field `trajectory`: missing field", VAL],
    );
}

#[test]
fn nan_coordinate() {
    let c = Case::new();
    // Python's json writes NaN; the loader reads the token and refuses the value.
    c.set_text(VAL, |t| {
        t.replacen("\"trajectory\":[[", "\"trajectory\":[[NaN,", 1)
    });
    refused(
        c.build(),
        &[
            "record 0 (`(",
            "field `trajectory[0][0]`: coordinate is not a finite number",
            VAL,
        ],
    );
}

#[test]
fn infinite_coordinate() {
    for token in ["Infinity", "-Infinity", "1e999"] {
        let c = Case::new();
        c.set_text(VAL, |t| {
            t.replacen(
                "\"trajectory\":[[",
                &format!("\"trajectory\":[[{token},"),
                1,
            )
        });
        let line = refused(
            c.build(),
            &["record 0 (`(", "field `trajectory[0][0]`", VAL],
        );
        assert!(
            line.contains("not a finite number") || line.contains("number out of range"),
            "{token}: {line}"
        );
    }
}

#[test]
fn nonfinite_object_position() {
    let c = Case::new();
    c.set_text(OBJECTS, |t| {
        t.replacen("\"position\":[", "\"position\":[1e400,", 1)
    });
    refused(
        c.build(),
        &[
            "record 0 (`birmingham_block_0/0`), field `position[0]`",
            OBJECTS,
        ],
    );
}

/// A finite but absurd position (1e300 m) would make every distance infinite; it is refused at
/// the reader like a non-finite one (`model::MAX_COORD_M`, 1e7 m).
#[test]
fn object_position_out_of_range() {
    let c = Case::new();
    c.set_text(OBJECTS, |t| {
        t.replacen("\"position\":[", "\"position\":[1e300,", 1)
    });
    refused(
        c.build(),
        &[
            "record 0 (`birmingham_block_0/0`), field `position[0]`",
            "is beyond ±1e7 m",
            OBJECTS,
        ],
    );
}

#[test]
fn empty_trajectory() {
    let c = Case::new();
    c.set_json(VAL, |v| v[1]["trajectory"] = Value::Array(vec![]));
    refused(
        c.build(),
        &["record 1 (`(", "field `trajectory`: must not be empty", VAL],
    );
}

#[test]
fn unknown_map() {
    let c = Case::new();
    c.set_json(VAL, |v| v[4]["area"] = Value::from("atlantis"));
    refused(
        c.build(),
        &[
            "record 4 (`('atlantis_block_",
            "field `block`: unknown map `atlantis_block_",
            VAL,
        ],
    );
}

#[test]
fn target_object_missing() {
    let c = Case::new();
    c.set_json(VAL, |v| v[5]["object_ids"] = serde_json::json!([99999]));
    refused(
        c.build(),
        &[
            "record 5 (`(",
            "field `object_ids[0]`: object id 99999 not in objects.json for map",
            VAL,
        ],
    );
}

#[test]
fn duplicate_episode() {
    let c = Case::new();
    c.set_json(VAL, |v| {
        let a = v.as_array_mut().unwrap();
        let dup = a[6].clone();
        a.insert(7, dup);
    });
    refused(
        c.build(),
        &[
            "record 7 (`(",
            "field `ann_ids[0]`: duplicate episode, first at record 6",
            VAL,
        ],
    );
}

#[test]
fn duplicate_object_id() {
    let c = Case::new();
    c.set_text(OBJECTS, |t| {
        t.replacen(
            "{\"birmingham_block_0\":{\"0\":",
            "{\"birmingham_block_0\":{\"1\":{\"map_name\":\"birmingham_block_0\",\"id\":1,\"name\":\"\",\"object_type\":\"Car\",\"position\":[1,2,3],\"dimension\":[1,1,1],\"descriptions\":[\"x\"],\"contour\":[[0,0],[1,0],[1,1]]},\"0\":",
            1,
        )
    });
    refused(
        c.build(),
        &[
            "record 2 (`birmingham_block_0/1`), field `id`: duplicate object id 1, first at record 0",
            OBJECTS,
        ],
    );
}

#[test]
fn object_id_differs_from_its_key() {
    let c = Case::new();
    c.set_json(OBJECTS, |v| {
        v["birmingham_block_0"]["0"]["id"] = Value::from(5)
    });
    refused(
        c.build(),
        &[
            "record 0 (`birmingham_block_0/0`), field `id`: id 5 does not match its key `0`",
            OBJECTS,
        ],
    );
}

#[test]
fn empty_split_file() {
    let c = Case::new();
    // An empty list is a valid split file (a partial download); there is nothing to score.
    std::fs::write(c.file(VAL), "[]").unwrap();
    refused(
        c.score(&[]),
        &[
            "split val_seen has no episodes to evaluate (0 records read, 0 marker-filtered, 0 bad records skipped)",
            VAL,
        ],
    );
}

#[test]
fn missing_objects_file() {
    let c = Case::new();
    std::fs::remove_file(c.file(OBJECTS)).unwrap();
    refused(c.build(), &["required file is missing", OBJECTS]);
}

#[test]
fn empty_descriptions() {
    let c = Case::new();
    c.set_json(VAL, |v| v[1]["descriptions"] = Value::Array(vec![]));
    refused(
        c.build(),
        &[
            "record 1 (`(",
            "field `descriptions`: must not be empty",
            VAL,
        ],
    );
}

#[test]
fn no_marker_position() {
    let c = Case::new();
    c.set_json(VAL, |v| v[1]["marker_positions"] = Value::Array(vec![]));
    refused(
        c.build(),
        &[
            "record 1 (`(",
            "field `marker_positions`: must not be empty",
            VAL,
        ],
    );
}

#[test]
fn dataset_directory_missing() {
    let c = Case::new();
    let gone = c.tmp.path().join("nope");
    let out = c.out("lguvi");
    refused(
        (
            ["build", "--data", s(&gone), "--out", s(&out)]
                .map(String::from)
                .to_vec(),
            out.clone(),
        ),
        &["dataset directory does not exist", "nope"],
    );
}

/// Contours are repaired, not refused (SPEC §3): fewer than 3 points or zero area become the
/// footprint box, a self-intersecting ring its convex hull; the build report counts both.
#[test]
fn degenerate_contours_are_repaired_and_counted() {
    let c = Case::new();
    c.set_json(OBJECTS, |v| {
        let m = &mut v["birmingham_block_0"];
        let ring = m["0"]["contour"].as_array().unwrap().clone();
        m["0"]["contour"] = serde_json::json!([ring[0], ring[2], ring[1], ring[3]]);
        m["1"]["contour"] = serde_json::json!([[1.0, 2.0], [3.0, 4.0]]);
        m["2"]["contour"] = serde_json::json!([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]);
    });
    let (args, out) = c.build();
    let o = run(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let clean = run(&["build", "--data", s(master()), "--out", s(&c.out("clean"))]);
    let count = |dir: &Path| {
        let r: Value =
            serde_json::from_slice(&std::fs::read(dir.join("lguvi_build_report.json")).unwrap())
                .unwrap();
        (
            r["contours"]["repaired"].as_u64().unwrap(),
            r["contours"]["fallback_box"].as_u64().unwrap(),
        )
    };
    assert!(clean.status.success());
    let (r0, b0) = count(&c.out("clean"));
    let (r1, b1) = count(&out);
    assert_eq!(
        (r1, b1),
        (r0 + 1, b0 + 2),
        "bow-tie repaired, two degenerate rings boxed"
    );
}

// ---- evaluation inputs ---------------------------------------------------------------------

#[test]
fn split_file_missing() {
    let c = Case::new();
    std::fs::remove_file(c.file(VAL)).unwrap();
    refused(
        c.score(&[]),
        &[
            "split val_seen is not in the dataset (no such split file)",
            VAL,
        ],
    );
}

#[test]
fn split_with_zero_episodes() {
    let c = Case::new();
    let n = c.json(VAL).as_array().unwrap().len();
    // Every marker more than 30 m from its target: CityNav's filter leaves nothing.
    c.set_json(VAL, |v| {
        for r in v.as_array_mut().unwrap() {
            r["dist_marker_to_target"] = Value::from(99.0);
        }
    });
    refused(
        c.score(&[]),
        &[
            &format!(
                "split val_seen has no episodes to evaluate ({n} records read, {n} marker-filtered, 0 bad records skipped)"
            ),
            VAL,
        ],
    );
}

#[test]
fn trajectory_point_of_wrong_length() {
    let c = Case::new();
    let runs = c.runs_file();
    let t = std::fs::read_to_string(&runs).unwrap();
    let mut lines: Vec<String> = t.lines().map(String::from).collect();
    let mut v: Value = serde_json::from_str(&lines[1]).unwrap();
    v["trajectory"][0] = serde_json::json!([1.0, 2.0]);
    lines[1] = v.to_string();
    std::fs::write(&runs, lines.join("\n") + "\n").unwrap();
    refused(
        c.score(&["--trajectories", s(&runs)]),
        &["line 2, field `trajectory[0]`", "runs.jsonl"],
    );
}

#[test]
fn trajectory_file_truncated() {
    let c = Case::new();
    let runs = c.runs_file();
    let t = std::fs::read_to_string(&runs).unwrap();
    std::fs::write(&runs, &t[..t.len() - 200]).unwrap();
    let n = t.lines().count();
    refused(
        c.score(&["--trajectories", s(&runs)]),
        &[&format!("line {n}"), "runs.jsonl"],
    );
}

#[test]
fn trajectory_not_finite() {
    let c = Case::new();
    let runs = c.runs_file();
    let t = std::fs::read_to_string(&runs).unwrap();
    std::fs::write(
        &runs,
        t.replacen("\"trajectory\":[[", "\"trajectory\":[[NaN,", 1),
    )
    .unwrap();
    refused(
        c.score(&["--trajectories", s(&runs)]),
        &["line 2, field `trajectory[0]", "runs.jsonl"],
    );
}

/// Coordinates of 1e300 m used to score to `inf` NE, written as `null`, which `compare` could
/// not read back; they are refused at the reader.
#[test]
fn trajectory_out_of_range() {
    let c = Case::new();
    let runs = c.runs_file();
    let t = std::fs::read_to_string(&runs).unwrap();
    std::fs::write(
        &runs,
        t.replacen("\"trajectory\":[[", "\"trajectory\":[[1e300,", 1),
    )
    .unwrap();
    refused(
        c.score(&["--trajectories", s(&runs)]),
        &[
            "line 2, field `trajectory[0][0]`: coordinate 1e300 is beyond ±1e7 m",
            "runs.jsonl",
        ],
    );
}

#[test]
fn trajectories_missing_for_episodes() {
    let c = Case::new();
    let runs = c.runs_file();
    let t = std::fs::read_to_string(&runs).unwrap();
    // Keep the provenance header (line 1), drop the first three trajectories.
    let kept: Vec<&str> = t.lines().take(1).chain(t.lines().skip(4)).collect();
    std::fs::write(&runs, kept.join("\n") + "\n").unwrap();
    refused(
        c.score(&["--trajectories", s(&runs)]),
        &[
            "3 of ",
            "episodes of val_seen have no trajectory (first: (",
            "pass --allow-missing",
            "runs.jsonl",
        ],
    );
}

/// A trajectory for an episode the split does not have is reported and ignored (a result file
/// of the whole dataset scored split by split is normal), not refused.
#[test]
fn trajectory_for_an_unknown_episode_is_noted() {
    let c = Case::new();
    let runs = c.runs_file();
    let mut t = std::fs::read_to_string(&runs).unwrap();
    t.push_str("{\"episode_id\": \"('atlantis_block_1', 0, 0)\", \"trajectory\": [[1, 2, 3]]}\n");
    std::fs::write(&runs, t).unwrap();
    let (args, out) = c.score(&["--trajectories", s(&runs)]);
    let o = run(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("warning: 1 trajectories are for episodes not in val_seen (ignored)"),
        "{err}"
    );
    assert!(out.is_file());
}

#[test]
fn compare_with_a_file_that_is_not_a_result() {
    let c = Case::new();
    let (args, a) = c.score(&[]);
    assert!(run(&args).status.success());
    let out = c.out("cmp.json");
    refused(
        (
            ["compare", s(&a), s(&c.file(MANIFEST)), "--json", s(&out)]
                .map(String::from)
                .to_vec(),
            out.clone(),
        ),
        &["not a raco-cli result file (missing field", MANIFEST],
    );
}

// ---- runtime inputs ------------------------------------------------------------------------

#[test]
fn generator_manifest_of_another_version() {
    let c = Case::new();
    c.set_json(MANIFEST, |v| v["generator"] = Value::from("lguvi-synth/9"));
    refused(
        c.eval(&[]),
        &[
            "generator manifest, field `generator`: \"lguvi-synth/9\", this runtime reads \"lguvi-synth/1\"",
            MANIFEST,
        ],
    );
}

#[test]
fn generator_manifest_field_of_wrong_type() {
    let c = Case::new();
    c.set_json(MANIFEST, |v| v["appearance_dim"] = Value::from("32"));
    refused(
        c.eval(&[]),
        &[
            "generator manifest, field `appearance_dim`: invalid type: string \"32\"",
            MANIFEST,
        ],
    );
}

#[test]
fn appearance_vector_of_wrong_length() {
    let c = Case::new();
    c.set_json(APPEARANCE, |v| {
        v["birmingham_block_0"]["0"]["appearance"] = serde_json::json!([0.1, 0.2, 0.3, 0.4, 0.5])
    });
    refused(
        c.eval(&[]),
        &[
            "record `birmingham_block_0/0`, field `appearance`: 5 values, expected 32",
            APPEARANCE,
        ],
    );
}

#[test]
fn a_bad_split_file_is_told_before_a_bad_appearance_file() {
    // The appearance file is read beside the dataset's parse; the dataset's error still comes
    // first, as when the appearance file was read after it, and the appearance error alone
    // comes with a good split file.
    let c = Case::new();
    c.set_json(APPEARANCE, |v| {
        v["birmingham_block_0"]["0"]["appearance"] = serde_json::json!([0.1, 0.2, 0.3, 0.4, 0.5])
    });
    c.set_json(VAL, |v| v[3]["object_ids"] = Value::from("108"));
    let err = refused(
        c.eval(&[]),
        &[
            "record 3, field `object_ids`: invalid type: string \"108\", expected a sequence",
            VAL,
        ],
    );
    assert!(!err.contains(APPEARANCE), "{err}");
}

/// The simulated backbone's attributes (read beside the dataset's parse, with the image
/// features) are told when wrong, after a bad `--perturb`, as before they were read beside the
/// parse, and never read for another backbone.
#[test]
fn bad_attributes_are_told_only_for_the_simulated_backbone_and_after_the_perturbation() {
    let c = Case::new();
    // Recorded before the file goes bad: the replay needs no attributes.
    let replay = format!("replay:{}", c.replay_file().display());
    c.set_json(APPEARANCE, |v| {
        v["birmingham_block_0"]["0"]
            .as_object_mut()
            .unwrap()
            .remove("attributes");
    });
    let want = [
        "bad appearance file: missing field `attributes`",
        APPEARANCE,
    ];
    refused(c.eval(&[]), &want);
    let err = refused(
        c.eval(&["--perturb", "delete=x"]),
        &["perturbation `delete=x`: `x` is not a number"],
    );
    assert!(!err.contains("attributes"), "{err}");
    let (args, out) = c.eval(&["--backbone", &replay]);
    let o = run(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.is_file());
}

#[test]
fn appearance_value_not_finite() {
    let c = Case::new();
    c.set_text(APPEARANCE, |t| {
        t.replacen("\"appearance\":[", "\"appearance\":[1e39,", 1)
    });
    c.set_json(APPEARANCE, |v| {
        // Keep the length right so only the value is wrong.
        let a = v["birmingham_block_0"]["0"]["appearance"]
            .as_array_mut()
            .unwrap();
        a.pop();
    });
    refused(
        c.eval(&[]),
        &[
            "bad appearance file, field `birmingham_block_0.0.appearance[0]`: number out of range: ",
            APPEARANCE,
        ],
    );
}

#[test]
fn bad_perturbation_spec() {
    for (spec, want) in [
        (
            "delete=1.5",
            "perturbation `delete=1.5`: a fraction must be ≤ 1",
        ),
        ("delete=x", "perturbation `delete=x`: `x` is not a number"),
        (
            "position=inf",
            "perturbation `position=inf`: must be a finite number ≥ 0",
        ),
        (
            "colour=0.1",
            "perturbation key `colour`: expected delete, position or category",
        ),
    ] {
        let c = Case::new();
        refused(c.eval(&["--perturb", spec]), &[want]);
    }
}

/// Deleting every object of the runtime map leaves RACO no candidate (an empty pool): the run
/// goes on and every correction declines, so the flights are the backbone's own.
#[test]
fn empty_candidate_pool_keeps_the_backbone_flight() {
    let c = Case::new();
    let runs = c.tmp.path().join("full.jsonl");
    let (args, out) = c.eval(&["--perturb", "delete=1", "--runs", s(&runs)]);
    let o = run(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap();
    assert_eq!(
        v["scores"]["variant"]["aggregate"], v["scores"]["base"]["aggregate"],
        "with no candidates the full variant must equal base"
    );
    assert_eq!(v["trigger_rates"]["pre"], 0.0);
}

#[test]
fn threads_zero() {
    let c = Case::new();
    refused(
        c.eval(&["--threads", "0"]),
        &["--threads must be at least 1"],
    );
}

#[test]
fn unknown_backbone() {
    let c = Case::new();
    refused(
        c.eval(&["--backbone", "hett"]),
        &["unknown backbone `hett` (simulated, replay:FILE or learned:DIR)"],
    );
}

#[test]
fn learned_backbone_folder_without_manifest() {
    let c = Case::new();
    let dir = c.tmp.path().join("learned");
    std::fs::create_dir_all(&dir).unwrap();
    let arg = format!("learned:{}", s(&dir));
    refused(
        c.eval(&["--backbone", &arg]),
        &["cannot read", "backbone.json"],
    );
}

#[test]
fn learned_backbone_model_differs_from_its_manifest() {
    let c = Case::new();
    let dir = c.tmp.path().join("learned");
    copy_dir(&repo().join("models/learned-hett"), &dir);
    let raco = dir.join("raco");
    if raco.exists() {
        std::fs::remove_dir_all(&raco).unwrap();
    }
    let model = dir.join("stage2.onnx");
    let mut bytes = std::fs::read(&model).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&model, bytes).unwrap();
    let arg = format!("learned:{}", s(&dir));
    refused(
        c.eval(&["--backbone", &arg]),
        &["backbone.json", "field `stage2.sha256`", "stage2.onnx"],
    );
}

/// The recorded replay file's lines: line 1 (index 0) is the `recorded_backbone` header, the
/// records follow.
fn replay_lines(c: &Case) -> (PathBuf, Vec<String>) {
    let p = c.replay_file();
    let t = std::fs::read_to_string(&p).unwrap();
    let lines: Vec<String> = t.lines().map(String::from).collect();
    assert!(
        lines[0].starts_with("{\"recorded_backbone\""),
        "{}",
        lines[0]
    );
    (p, lines)
}

#[test]
fn replay_text_feature_of_wrong_length() {
    let c = Case::new();
    let (p, mut lines) = replay_lines(&c);
    let mut v: Value = serde_json::from_str(&lines[1]).unwrap();
    v["text_feature"] = serde_json::json!([0.1, 0.2, 0.3, 0.4, 0.5]);
    lines[1] = v.to_string();
    std::fs::write(&p, lines.join("\n")).unwrap();
    let spec = format!("replay:{}", p.display());
    refused(
        c.eval(&["--backbone", &spec]),
        &[
            &format!("backbone replay ({})", p.display()),
            "text feature has 5 values, the map's image features 32",
        ],
    );
}

#[test]
fn replay_record_missing() {
    let c = Case::new();
    let (p, mut lines) = replay_lines(&c);
    lines.remove(1);
    std::fs::write(&p, lines.join("\n")).unwrap();
    let spec = format!("replay:{}", p.display());
    refused(
        c.eval(&["--backbone", &spec]),
        &[
            &format!("backbone replay ({})", p.display()),
            "no record for episode key",
        ],
    );
}

#[test]
fn replay_duplicate_key() {
    let c = Case::new();
    let (p, mut lines) = replay_lines(&c);
    let n = lines.len() + 1;
    lines.push(lines[1].clone());
    std::fs::write(&p, lines.join("\n")).unwrap();
    let spec = format!("replay:{}", p.display());
    refused(
        c.eval(&["--backbone", &spec]),
        &[
            &format!("line {n}, field `key`: bad backbone record: duplicate episode key"),
            "first at line 2",
            "backbone.jsonl",
        ],
    );
}

#[test]
fn replay_value_not_finite() {
    let c = Case::new();
    let (p, mut lines) = replay_lines(&c);
    let mut v: Value = serde_json::from_str(&lines[2]).unwrap();
    v["coarse_goal"][1] = Value::from(12345.678);
    lines[2] = v.to_string().replace("12345.678", "1e999");
    assert!(lines[2].contains("1e999"));
    std::fs::write(&p, lines.join("\n")).unwrap();
    let spec = format!("replay:{}", p.display());
    refused(
        c.eval(&["--backbone", &spec]),
        &[
            "line 3, field `coarse_goal[1]`: bad backbone record: number out of range",
            "backbone.jsonl",
        ],
    );
}

#[test]
fn replay_coarse_goal_out_of_range() {
    let c = Case::new();
    let (p, mut lines) = replay_lines(&c);
    let mut v: Value = serde_json::from_str(&lines[2]).unwrap();
    v["coarse_goal"][0] = Value::from(-3.0e12);
    lines[2] = v.to_string();
    std::fs::write(&p, lines.join("\n")).unwrap();
    let spec = format!("replay:{}", p.display());
    refused(
        c.eval(&["--backbone", &spec]),
        &[
            "line 3, field `coarse_goal[0]`: bad backbone record: coordinate -3e12 is beyond ±1e7 m",
            "backbone.jsonl",
        ],
    );
}

// ---- model bundles -------------------------------------------------------------------------

#[test]
fn bundle_manifest_missing() {
    let c = Case::new();
    std::fs::remove_file(c.bundle().join("manifest.json")).unwrap();
    refused(
        c.eval(&[]),
        &["cannot read the bundle manifest", "manifest.json"],
    );
}

#[test]
fn bundle_manifest_truncated() {
    let c = Case::new();
    let p = c.bundle().join("manifest.json");
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() / 3]).unwrap();
    refused(
        c.eval(&[]),
        &[
            "bundle manifest is not valid JSON (EOF while parsing",
            "manifest.json",
        ],
    );
}

#[test]
fn bundle_format_of_another_version() {
    let c = Case::new();
    c.edit_manifest(|m| m["format"] = Value::from("raco-bundle/2"));
    refused(
        c.eval(&[]),
        &[
            "bundle format is \"raco-bundle/2\", this runtime reads \"raco-bundle/1\"",
            "manifest.json",
        ],
    );
}

#[test]
fn bundle_field_misspelt() {
    let c = Case::new();
    c.edit_manifest(|m| {
        let sel = m["models"]["selector"].as_object_mut().unwrap();
        let v = sel.remove("max_candidates").unwrap();
        sel.insert("max_candidate".into(), v);
    });
    refused(
        c.eval(&[]),
        &[
            "bundle manifest field `models.selector.max_candidate`: unknown field",
            "manifest.json",
        ],
    );
}

#[test]
fn bundle_model_missing() {
    let c = Case::new();
    c.edit_manifest(|m| {
        m["models"].as_object_mut().unwrap().remove("terminal");
    });
    refused(
        c.eval(&[]),
        &[
            "bundle has no model \"terminal\", which the runtime requires",
            "manifest.json",
        ],
    );
}

#[test]
fn bundle_feature_renamed() {
    let c = Case::new();
    c.edit_manifest(|m| m["models"]["pre_gate"]["features"][2] = Value::from("renamed"));
    refused(
        c.eval(&[]),
        &[
            "bundle model pre_gate: feature 2 is \"renamed\" in the bundle but",
            "manifest.json",
        ],
    );
}

#[test]
fn onnx_file_missing() {
    let c = Case::new();
    std::fs::remove_file(c.bundle().join("terminal.onnx")).unwrap();
    refused(
        c.eval(&[]),
        &[
            "bundle model terminal: model file is missing",
            "terminal.onnx",
        ],
    );
}

#[test]
fn onnx_file_tampered() {
    let c = Case::new();
    let p = c.bundle().join("boundary_gate.onnx");
    let mut b = std::fs::read(&p).unwrap();
    let last = b.len() - 1;
    b[last] ^= 1;
    std::fs::write(&p, b).unwrap();
    refused(
        c.eval(&[]),
        &[
            "bundle model boundary_gate: file has sha256",
            "the manifest says",
            "boundary_gate.onnx",
        ],
    );
}

#[test]
fn onnx_wrong_input_shape() {
    let c = Case::new();
    c.replace_pre_gate("wrong_width");
    refused(
        c.eval(&[]),
        &[
            "not a valid classifier: bundle model pre_gate, input \"input\" has 23 features on its last axis, expected 24",
            "pre_gate.onnx",
        ],
    );
}

#[test]
fn onnx_wrong_dtype() {
    let c = Case::new();
    c.replace_pre_gate("wrong_dtype");
    refused(
        c.eval(&[]),
        &[
            "bundle model pre_gate, input \"input\" should be float32 of rank 2, found float64 [?, 24]",
            "pre_gate.onnx",
        ],
    );
}

#[test]
fn onnx_wrong_input_name() {
    let c = Case::new();
    c.replace_pre_gate("wrong_name");
    refused(
        c.eval(&[]),
        &[
            "bundle model pre_gate, input \"features\": expected the name \"input\"",
            "pre_gate.onnx",
        ],
    );
}

#[test]
fn onnx_fixed_batch_axis() {
    let c = Case::new();
    c.replace_pre_gate("fixed_batch");
    refused(
        c.eval(&[]),
        &[
            "bundle model pre_gate, input \"input\": expected a dynamic batch axis (?), found a fixed size 1",
            "pre_gate.onnx",
        ],
    );
}

/// The first set of sessions is opened side by side (from two threads on); with two bad models
/// the error is still the first by model name (pre_gate before terminal), at one thread and at
/// four. (Which error finishes first is `onnx.rs`'s unit test.)
#[test]
fn onnx_two_bad_models_tell_the_first() {
    let c = Case::new();
    c.replace_pre_gate("wrong_width");
    c.replace_model("terminal", "wrong_dtype");
    for threads in ["1", "4"] {
        let (mut args, out) = c.eval(&[]);
        args.extend(["--threads".to_string(), threads.to_string()]);
        for _ in 0..3 {
            refused(
                (args.clone(), out.clone()),
                &[
                    "bundle model pre_gate, input \"input\" has 23 features",
                    "pre_gate.onnx",
                ],
            );
        }
    }
}

#[test]
fn onnx_good_replacement_is_accepted() {
    // The control for the four above: the same kind of file with the right signature runs.
    let c = Case::new();
    c.replace_pre_gate("good");
    let (args, out) = c.eval(&[]);
    let o = run(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.is_file());
}

#[test]
fn threshold_misspelt() {
    let c = Case::new();
    c.edit_manifest(|m| m["thresholds"]["pre_gates"] = Value::from(0.5));
    refused(
        c.eval(&[]),
        &[
            "bundle threshold `pre_gates` is not one the runtime reads",
            "manifest.json",
        ],
    );
}

#[test]
fn threshold_out_of_range() {
    let c = Case::new();
    c.edit_manifest(|m| m["thresholds"]["terminal_prob"] = Value::from(1.5));
    refused(
        c.eval(&[]),
        &[
            "bundle manifest field `thresholds.terminal_prob`: 1.5 is outside [0, 1]",
            "manifest.json",
        ],
    );
}

#[test]
fn threshold_not_finite() {
    let c = Case::new();
    let p = c.bundle().join("manifest.json");
    let t = std::fs::read_to_string(&p).unwrap();
    // The first `"pre_gate": <number>` is the thresholds block's (whatever the bundle's value).
    let m: Value = serde_json::from_str(&t).unwrap();
    let v = m["thresholds"]["pre_gate"].to_string();
    let t = t.replacen(&format!("\"pre_gate\": {v}"), "\"pre_gate\": 1e999", 1);
    assert!(t.contains("1e999"));
    std::fs::write(&p, t).unwrap();
    refused(
        c.eval(&[]),
        &[
            "bundle manifest is not valid JSON (number out of range",
            "manifest.json",
        ],
    );
}

// ---- outputs -------------------------------------------------------------------------------

#[test]
fn output_folder_is_a_file() {
    let c = Case::new();
    let blocker = c.tmp.path().join("blocker");
    std::fs::write(&blocker, "x").unwrap();
    let out = blocker.join("score.json");
    let (mut args, _) = c.score(&[]);
    let i = args.iter().position(|a| a == "--json").unwrap();
    args[i + 1] = s(&out).into();
    refused(
        (args, out.clone()),
        &[
            "cannot write",
            "blocker/score.json: ",
            "blocker is a file, not a folder",
        ],
    );
    assert_eq!(std::fs::read(&blocker).unwrap(), b"x");
}

#[test]
fn output_is_a_directory() {
    let c = Case::new();
    let dir = c.tmp.path().join("a_dir");
    std::fs::create_dir(&dir).unwrap();
    let (mut args, _) = c.score(&[]);
    let i = args.iter().position(|a| a == "--json").unwrap();
    args[i + 1] = s(&dir).into();
    let o = run(&args);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("cannot write") && err.contains("is a directory") && err.contains("a_dir"),
        "{err}"
    );
    assert!(std::fs::read_dir(&dir).unwrap().next().is_none());
    assert!(
        std::fs::read_dir(c.tmp.path()).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains(".tmp"))
    );
}

/// `/dev/full` fails every write with ENOSPC: the error is reported (it used to be renamed over,
/// replacing the device with a plain file) and the device stays a device.
#[test]
fn output_disk_full() {
    let full = Path::new("/dev/full");
    if !std::fs::metadata(full).is_ok_and(|m| !m.is_file()) {
        eprintln!("no /dev/full device here; skipped");
        return;
    }
    let c = Case::new();
    let (mut args, _) = c.score(&[]);
    let i = args.iter().position(|a| a == "--json").unwrap();
    args[i + 1] = "/dev/full".into();
    let o = run(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("cannot write /dev/full: No space left on device"),
        "{err}"
    );
    assert!(
        !std::fs::metadata(full).unwrap().is_file(),
        "/dev/full was replaced"
    );
}
