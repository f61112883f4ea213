//! The user-facing extras of issue 17 with the real binary: `--version` with the git revision,
//! `completions`, `doctor`, plain progress lines off a terminal, one spelling per shared option
//! (old spellings as hidden aliases), and per-episode work (`--episodes`, `--limit`,
//! `--format csv`) on `score` and `eval`.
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

/// build.rs, compiled on its own and run where `cargo install` from a tarball runs it: in a
/// folder without git, and in a package folder inside some other repository (which must not lend
/// its revision).
#[test]
fn the_build_script_says_revision_unknown_without_our_git() {
    let dir = tempfile::tempdir().expect("tmp");
    let exe = dir.path().join("build-script");
    let built = Command::new("rustc")
        .args(["--edition", "2021", "-o", s(&exe)])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("build.rs"))
        .output()
        .expect("rustc runs");
    assert!(built.status.success(), "{}", stderr(&built));
    let emitted = |cwd: &Path| {
        let out = Command::new(&exe)
            .current_dir(cwd)
            .env("CARGO_PKG_VERSION", "9.9.9")
            .output()
            .expect("build script runs");
        assert!(out.status.success(), "{}", stderr(&out));
        stdout(&out)
    };
    let bare = dir.path().join("bare");
    std::fs::create_dir_all(&bare).expect("mkdir");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("build.rs"),
        bare.join("build.rs"),
    )
    .expect("copy");
    let foreign = dir.path().join("foreign");
    let pkg = foreign.join("pkg");
    std::fs::create_dir_all(&pkg).expect("mkdir");
    std::fs::copy(bare.join("build.rs"), pkg.join("build.rs")).expect("copy");
    let git = |args: &[&str]| {
        let ok = Command::new("git")
            .args(args)
            .current_dir(&foreign)
            .output()
            .is_ok_and(|o| o.status.success());
        assert!(ok, "git {args:?}");
    };
    git(&["init", "-q"]);
    git(&[
        "-c",
        "user.email=t@t",
        "-c",
        "user.name=t",
        "commit",
        "-q",
        "--allow-empty",
        "-m",
        "x",
    ]);
    for cwd in [&bare, &pkg] {
        let text = emitted(cwd);
        assert!(
            text.contains("cargo:rustc-env=RACO_GIT_REVISION=unknown\n"),
            "{text}"
        );
        assert!(
            text.contains("cargo:rustc-env=RACO_GIT_DIRTY=unknown\n"),
            "{text}"
        );
        assert!(
            text.contains("cargo:rustc-env=RACO_VERSION_TEXT=9.9.9 (git revision unknown)\n"),
            "{text}"
        );
    }
    // In this checkout (when it is one): the revision.
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let in_git = Command::new("git")
        .args(["ls-files", "--error-unmatch", "build.rs"])
        .current_dir(manifest)
        .output()
        .is_ok_and(|o| o.status.success());
    if in_git {
        let here = emitted(manifest);
        assert!(!here.contains("RACO_GIT_REVISION=unknown"), "{here}");
        assert!(here.contains("RACO_VERSION_TEXT=9.9.9 (git "), "{here}");
    }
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

    // Elsewhere: RACO_BUNDLE names a folder without a bundle, and ORT_DYLIB_PATH names no file.
    let dir = tempfile::tempdir().expect("tmp");
    let bad = cli(dir.path())
        .args(["doctor", "--embedded-scale", "0.03"])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .env("RACO_BUNDLE", dir.path())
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
        text.contains("FAIL  bundle       RACO_BUNDLE=") && text.contains("no manifest.json there"),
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
    // One pass that flies base and the variant together, a line at each 10% step.
    assert_eq!(lines.len(), 10, "{err}");
    let label = "progress: val_seen base+nearest-type+geometry-terminal ";
    assert!(lines.iter().all(|l| l.starts_with(label)), "{err}");
    assert!(
        lines[0].contains("(10%)") && lines[0].contains("ETA"),
        "{err}"
    );
    assert!(lines[9].contains("(100%)"), "{err}");
    assert!(!lines[9].contains("ETA"), "{err}");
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

// ---------------------------------------------------------------- per-episode work

fn score_json(extra: &[&str]) -> Value {
    let args = with(
        &[
            "score", "--split", "val_seen", "--method", "teacher", "--format", "json",
        ],
        &with(&SMALL, extra)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    serde_json::from_slice(&ok(&refs(&args)).stdout).expect("json")
}

fn ids(v: &Value) -> Vec<String> {
    v["episodes"]
        .as_array()
        .expect("episodes")
        .iter()
        .map(|e| e["episode_id"].as_str().expect("id").to_string())
        .collect()
}

#[test]
fn score_limit_and_episodes_select_records_and_meta() {
    let full = score_json(&[]);
    assert!(full["meta"].get("selection").is_none());
    let all = ids(&full);
    assert!(all.len() > 10);

    let first5 = score_json(&["--limit", "5"]);
    assert_eq!(ids(&first5), all[..5].to_vec());
    // The same per-episode records as in the full run.
    assert_eq!(
        first5["episodes"].as_array().unwrap()[..],
        full["episodes"].as_array().unwrap()[..5]
    );
    let sel = &first5["meta"]["selection"];
    assert_eq!(sel["limit"], 5);
    assert_eq!(sel["selected"], 5);
    assert_eq!(sel["of"], all.len());
    assert_eq!(first5["meta"]["episodes_evaluated"], 5);

    // A list (commas inside the ids belong to them), given out of order: dataset order kept.
    let list = format!("{},{}", all[7], all[2]);
    let two = score_json(&["--episodes", &list]);
    assert_eq!(ids(&two), vec![all[2].clone(), all[7].clone()]);
    assert_eq!(two["meta"]["selection"]["episodes_named"], 2);

    // A file, with a comment, a blank line and a JSON line; then --limit on top.
    let dir = tempfile::tempdir().expect("tmp");
    let f = dir.path().join("ids.txt");
    std::fs::write(
        &f,
        format!(
            "# chosen\n{}\n\n{{\"episode_id\": \"{}\"}}\n{}\n",
            all[3], all[9], all[4]
        ),
    )
    .expect("write");
    let three = score_json(&["--episodes", s(&f)]);
    assert_eq!(
        ids(&three),
        vec![all[3].clone(), all[4].clone(), all[9].clone()]
    );
    let limited = score_json(&["--episodes", s(&f), "--limit", "2"]);
    assert_eq!(ids(&limited), vec![all[3].clone(), all[4].clone()]);
    assert_eq!(limited["meta"]["selection"]["of"], all.len());
}

#[test]
fn bad_selections_are_one_error_line_naming_the_id_or_line() {
    let out_dir = tempfile::tempdir().expect("tmp");
    let result = out_dir.path().join("r.json");
    let base = with(
        &[
            "score",
            "--split",
            "val_seen",
            "--method",
            "teacher",
            "--json",
            s(&result),
        ],
        &SMALL,
    );
    // Each refusal leaves no result file.
    let go = |extra: &[&str]| {
        let out = run(&refs(&with(&refs(&base), extra)));
        assert!(!result.exists(), "{extra:?} wrote the result file");
        out
    };
    one_error_line(
        &go(&["--episodes", "('birmingham_block_5', 999, 9)"]),
        "--episodes list: episode ('birmingham_block_5', 999, 9) is not in val_seen (",
    );
    one_error_line(
        &go(&["--episodes", "ids-that-do-not-exist.txt"]),
        "--episodes: no such file, and not a list of episode ids",
    );
    one_error_line(&go(&["--limit", "0"]), "--limit must be at least 1");
    let dir = tempfile::tempdir().expect("tmp");
    let f = dir.path().join("ids.txt");
    std::fs::write(&f, "('birmingham_block_5', 999, 9)\n").expect("write");
    one_error_line(
        &go(&["--episodes", s(&f)]),
        &format!(
            "--episodes {} line 1: episode ('birmingham_block_5', 999, 9) is not in val_seen",
            f.display()
        ),
    );
    std::fs::write(&f, "# x\nnot an id\n").expect("write");
    one_error_line(
        &go(&["--episodes", s(&f)]),
        &format!("--episodes {} line 2: not an episode id", f.display()),
    );
    std::fs::write(&f, "{\"episode_id\": 3}\n").expect("write");
    one_error_line(
        &go(&["--episodes", s(&f)]),
        &format!(
            "--episodes {} line 1, field `episode_id`: not a string",
            f.display()
        ),
    );
    std::fs::write(&f, "# only a comment\n").expect("write");
    one_error_line(&go(&["--episodes", s(&f)]), "names no episode");
}

/// Parses simple RFC 4180 CSV (quoted fields, doubled quotes; no line breaks in fields).
fn parse_csv(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .map(|line| {
            let mut out = Vec::new();
            let mut cur = String::new();
            let mut quoted = false;
            let mut chars = line.chars().peekable();
            while let Some(c) = chars.next() {
                match (c, quoted) {
                    ('"', true) if chars.peek() == Some(&'"') => {
                        cur.push('"');
                        chars.next();
                    }
                    ('"', _) => quoted = !quoted,
                    (',', false) => out.push(std::mem::take(&mut cur)),
                    _ => cur.push(c),
                }
            }
            out.push(cur);
            out
        })
        .collect()
}

#[test]
fn csv_rows_match_the_json_records() {
    let json = score_json(&["--limit", "4"]);
    let args = with(
        &[
            "score", "--split", "val_seen", "--method", "teacher", "--limit", "4", "--format",
            "csv",
        ],
        &SMALL,
    );
    let rows = parse_csv(&stdout(&ok(&refs(&args))));
    let header = &rows[0];
    assert_eq!(
        header[..2],
        ["method".to_string(), "episode_id".to_string()]
    );
    assert_eq!(rows.len(), 5);
    let col = |name: &str| header.iter().position(|h| h == name).expect(name);
    for (row, rec) in rows[1..].iter().zip(json["episodes"].as_array().unwrap()) {
        assert_eq!(row.len(), header.len());
        assert_eq!(row[0], "teacher");
        assert_eq!(row[1], rec["episode_id"].as_str().unwrap());
        assert_eq!(row[col("sr")], rec["sr"].to_string());
        assert_eq!(row[col("ne_m")], rec["ne_m"].to_string());
        assert_eq!(row[col("final_xyz.2")], rec["final_xyz"][2].to_string());
    }
}

#[test]
fn eval_selection_flies_only_the_selected_episodes() {
    let dir = tempfile::tempdir().expect("tmp");
    let (j, runs) = (dir.path().join("e.json"), dir.path().join("runs.jsonl"));
    let args = with(
        &[
            "eval",
            "--split",
            "val_seen",
            "--limit",
            "6",
            "--json",
            s(&j),
            "--runs",
            s(&runs),
            "--format",
            "csv",
        ],
        &SMALL,
    );
    let out = ok(&refs(&args));
    let rows = parse_csv(&stdout(&out));
    // Random, teacher, base and the variant, six episodes each.
    assert_eq!(rows.len(), 1 + 4 * 6);
    let methods: Vec<&str> = rows[1..].iter().map(|r| r[0].as_str()).collect();
    assert_eq!(methods.iter().filter(|m| **m == "raco-full").count(), 6);
    assert_eq!(methods.iter().filter(|m| **m == "random").count(), 6);
    let v: Value = serde_json::from_slice(&std::fs::read(&j).expect("json")).expect("json");
    assert_eq!(v["meta"]["selection"]["selected"], 6);
    assert_eq!(v["meta"]["selection"]["limit"], 6);
    assert_eq!(
        v["scores"]["variant"]["episodes"].as_array().unwrap().len(),
        6
    );
    // The selected episodes fly as they do in the full run (per-episode seeds, not a stream).
    let full: Value = serde_json::from_slice(
        &ok(&refs(&with(
            &["eval", "--split", "val_seen", "--format", "json"],
            &SMALL,
        )))
        .stdout,
    )
    .expect("json");
    for m in ["random", "base", "variant"] {
        assert_eq!(
            v["scores"][m]["episodes"].as_array().unwrap()[..],
            full["scores"][m]["episodes"].as_array().unwrap()[..6],
            "{m}"
        );
    }
    // The runs file selects the same episodes again, and score reads it.
    let again = ok(&refs(&with(
        &[
            "score",
            "--split",
            "val_seen",
            "--trajectories",
            s(&runs),
            "--episodes",
            s(&runs),
            "--format",
            "json",
        ],
        &SMALL,
    )));
    let sv: Value = serde_json::from_slice(&again.stdout).expect("json");
    assert_eq!(sv["meta"]["episodes_evaluated"], 6);
    assert_eq!(sv["meta"]["extra_trajectories"], 0);
    assert_eq!(sv["aggregate"], v["scores"]["variant"]["aggregate"]);
}

/// RACO-Base with the default bundle never calls a model, so it neither looks for ONNX Runtime
/// nor starts it (issue 18: that was a Python subprocess and six sessions per eval); a variant
/// that calls the models still fails before any flight, with one error naming what was tried.
#[test]
fn the_base_needs_no_onnx_runtime_but_a_model_variant_does() {
    let d = tempfile::tempdir().unwrap();
    let json = d.path().join("base.json");
    let eval = |variant: &str, more: &[&str]| {
        let head = ["-q", "eval", "--split", "val_unseen", "--variant", variant];
        let args = with(
            &with(&head, &SMALL)
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
            more,
        );
        cli(&repo())
            .args(refs(&args))
            .env("PYTHON", "/nonexistent/python")
            .env_remove("ORT_DYLIB_PATH")
            .output()
            .unwrap()
    };
    let out = eval("base", &["--json", s(&json)]);
    assert!(out.status.success(), "base eval: {}", stderr(&out));
    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert!(
        v["meta"]["bundle"]
            .as_str()
            .is_some_and(|b| b.contains("models/embedded")),
        "the bundle is still named: {}",
        v["meta"]["bundle"]
    );
    assert!(v["meta"]["bundle_manifest_sha256"].is_string());
    let out = eval("full", &[]);
    one_error_line(&out, "/nonexistent/python");
    assert!(stderr(&out).contains("ORT_DYLIB_PATH"), "{}", stderr(&out));
    // reproduce always calls the models: it fails at its start, before any flight is cached.
    let rep = d.path().join("rep");
    let out = cli(&repo())
        .args([
            "-q",
            "reproduce",
            "--embedded-scale",
            "0.03",
            "--out",
            s(&rep),
        ])
        .env("PYTHON", "/nonexistent/python")
        .env_remove("ORT_DYLIB_PATH")
        .output()
        .unwrap();
    one_error_line(&out, "/nonexistent/python");
    let cached = std::fs::read_dir(rep.join("cache")).map_or(0, |d| d.count());
    assert_eq!(cached, 0, "no run was flown");
}
