//! Values the tool used to accept silently although it could not use them as given
//! (docs/bad-input.md rows 80–89), with the real binary on a dataset `raco-cli synth` wrote:
//! each is now exit 1 with one line naming the file, record and field, and no output file.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn s(p: &Path) -> String {
    p.to_str().expect("utf-8 path").to_string()
}

fn run(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("raco-cli runs")
}

fn master() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let o = run(&args(&[
            "synth",
            "--scale",
            "0.02",
            "--out",
            &s(dir.path()),
        ]));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir
    })
    .path()
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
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

struct Case {
    tmp: tempfile::TempDir,
    data: PathBuf,
}

const VAL: &str = "citynav/citynav_val_seen.json";
const OBJECTS: &str = "cityrefer/objects.json";

impl Case {
    fn new() -> Case {
        let tmp = tempfile::tempdir().unwrap();
        let data = tmp.path().join("data");
        copy_dir(master(), &data);
        Case { tmp, data }
    }

    fn set_json(&self, rel: &str, edit: impl FnOnce(&mut Value)) {
        let p = self.data.join(rel);
        let mut v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    }

    fn out(&self) -> PathBuf {
        self.tmp.path().join("results").join("out")
    }

    /// `build --data DATA --out OUT`.
    fn build(&self) -> Vec<String> {
        args(&["build", "--data", &s(&self.data), "--out", &s(&self.out())])
    }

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

    fn eval(&self) -> Vec<String> {
        args(&[
            "eval",
            "--data",
            &s(&self.data),
            "--split",
            "val_seen",
            "--bundle",
            &s(&self.bundle()),
            "--bootstrap",
            "10",
            "--json",
            &s(&self.out()),
        ])
    }

    /// Exit 1, one `error:` line with every `want`, and no output written.
    fn refused(&self, a: &[String], want: &[&str]) -> String {
        let o = run(a);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(1), "{a:?}: stderr:\n{err}");
        // clap's usage errors add their `For more information, try '--help'.` hint.
        let lines: Vec<&str> = err
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with("For more information"))
            .collect();
        assert_eq!(lines.len(), 1, "stderr must be one line:\n{err}");
        assert!(lines[0].starts_with("error: "), "{}", lines[0]);
        for w in want {
            assert!(lines[0].contains(w), "missing `{w}` in\n{}", lines[0]);
        }
        assert!(!self.out().exists(), "{} was written", self.out().display());
        lines[0].to_string()
    }
}

/// The first map of objects.json and its first object key.
fn first_object(v: &Value) -> (String, String) {
    let (map, objs) = v.as_object().unwrap().iter().next().unwrap();
    let key = objs.as_object().unwrap().keys().next().unwrap().clone();
    (map.clone(), key)
}

#[test]
fn object_keys_that_parse_only_leniently_are_refused() {
    for bad in ["00", "0 ", " 0", "+0"] {
        let c = Case::new();
        let mut map = String::new();
        c.set_json(OBJECTS, |v| {
            let (m, key) = first_object(v);
            assert_eq!(key, "0");
            let objs = v[&m].as_object_mut().unwrap();
            let o = objs.remove(&key).unwrap();
            objs.insert(bad.to_string(), o);
            map = m;
        });
        c.refused(
            &c.build(),
            &[
                &format!("`{map}/{bad}`), field `id`: key `{bad}` is not an integer object id written plainly"),
                OBJECTS,
            ],
        );
    }
}

#[test]
fn objects_of_an_unknown_map_are_refused() {
    let c = Case::new();
    c.set_json(OBJECTS, |v| {
        let (m, key) = first_object(v);
        let mut o = v[&m][&key].clone();
        o["map_name"] = Value::from("atlantis_block_1");
        v["atlantis_block_1"] = serde_json::json!({ key: o });
    });
    c.refused(
        &c.build(),
        &[
            "(`atlantis_block_1/0`), field `map_name`: unknown map `atlantis_block_1` (not one of the CityNav maps)",
            OBJECTS,
        ],
    );
}

#[test]
fn a_negative_object_dimension_is_refused() {
    let c = Case::new();
    c.set_json(OBJECTS, |v| {
        let (m, key) = first_object(v);
        v[&m][&key]["dimension"][1] = Value::from(-3.0);
    });
    c.refused(
        &c.build(),
        &["field `dimension[1]`: -3 is negative (a size)", OBJECTS],
    );
}

#[test]
fn a_block_with_spaces_is_refused() {
    let c = Case::new();
    c.set_json(VAL, |v| {
        let b = &v[0]["block"];
        let text = match b {
            Value::String(t) => t.clone(),
            other => other.to_string(),
        };
        v[0]["block"] = Value::from(format!("{text} "));
    });
    c.refused(
        &c.build(),
        &[
            "record 0",
            "field `block`",
            "has leading or trailing spaces",
            VAL,
        ],
    );
}

#[test]
fn data_with_an_embedded_dataset_option_is_refused() {
    for opt in [["--embedded-seed", "3"], ["--embedded-scale", "0.5"]] {
        let c = Case::new();
        let mut a = args(&["stats", "--data", &s(&c.data), "--json", &s(&c.out())]);
        a.extend(opt.map(String::from));
        c.refused(
            &a,
            &["--embedded-seed and --embedded-scale describe the embedded dataset and are not used with --data"],
        );
    }
}

#[test]
fn a_bootstrap_count_of_zero_or_too_many_is_refused() {
    for n in ["0", "100001", "-1", "many"] {
        let c = Case::new();
        let a = args(&[
            "score",
            "--data",
            &s(&c.data),
            "--split",
            "val_seen",
            "--method",
            "teacher",
            &format!("--bootstrap={n}"),
            "--json",
            &s(&c.out()),
        ]);
        c.refused(&a, &["invalid value", "--bootstrap"]);
    }
}

#[test]
fn a_bundle_with_missing_or_partial_thresholds_is_refused() {
    let c = Case::new();
    c.edit_manifest(|m| {
        m["thresholds"]
            .as_object_mut()
            .unwrap()
            .remove("terminal_score");
    });
    c.refused(
        &c.eval(),
        &[
            "bundle manifest has no threshold `terminal_score` (it has: ",
            "manifest.json",
        ],
    );
    let c = Case::new();
    c.edit_manifest(|m| {
        m.as_object_mut().unwrap().remove("thresholds");
    });
    c.refused(
        &c.eval(),
        &[
            "bundle manifest has no threshold `pre_gate` (it has: none)",
            "manifest.json",
        ],
    );
}

/// `full+confirm` needs the confirmation verifier: a bundle without `confirm.onnx` serves every
/// other variant and refuses this one naming the bundle and the model; a malformed `confirm`
/// entry (a feature list of the wrong length) is refused naming the manifest's field.
#[test]
fn full_confirm_needs_the_verifier_and_a_bad_confirm_entry_is_named() {
    let c = Case::new();
    c.edit_manifest(|m| {
        m["models"].as_object_mut().unwrap().remove("confirm");
        let t = m["thresholds"].as_object_mut().unwrap();
        t.remove("confirm");
        t.remove("confirm_reapproach");
    });
    let mut a = c.eval();
    a.extend(args(&["--variant", "full+confirm"]));
    let line = c.refused(&a, &["variant full+confirm", "models confirm", "lacks"]);
    assert!(line.contains(&s(&c.bundle())), "{line}");
    let o = run(&c.eval());
    assert_eq!(o.status.code(), Some(0), "full runs without the verifier");
    let c = Case::new();
    c.edit_manifest(|m| {
        m["models"]["confirm"]["features"]
            .as_array_mut()
            .unwrap()
            .pop();
    });
    c.refused(&c.eval(), &["confirm", "manifest.json"]);
}
