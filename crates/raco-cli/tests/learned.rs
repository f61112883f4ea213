//! The learned backbone (`--backbone learned:models/learned-hett`, committed weights) through the
//! real binary: it flies through ONNX Runtime with the same bytes at any thread count, finds
//! the bundle trained for it in its folder, and a bundle trained for another backbone is refused
//! with both named.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn learned() -> String {
    format!("learned:{}", repo().join("models/learned-hett").display())
}

fn run(args: &[&str], threads: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(args)
        .args(["--threads", threads])
        .current_dir(repo())
        .output()
        .expect("raco-cli runs")
}

fn eval_json(extra: &[&str], threads: &str, dir: &Path) -> Vec<u8> {
    let out = dir.join(format!("eval-{threads}.json"));
    let b = learned();
    let mut args = vec![
        "eval",
        "--embedded-scale",
        "0.03",
        "--split",
        "val_unseen",
        "--backbone",
        &b,
        "--bootstrap",
        "20",
        "--json",
    ];
    let o = out.display().to_string();
    args.push(&o);
    args.extend_from_slice(extra);
    let r = run(&args, threads);
    assert!(
        r.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&r.stderr)
    );
    std::fs::read(&out).unwrap()
}

#[test]
fn learned_backbone_gives_the_same_bytes_at_any_thread_count() {
    let tmp = tempfile::tempdir().unwrap();
    let a = eval_json(&["--variant", "base", "--no-bundle"], "1", tmp.path());
    let b = eval_json(&["--variant", "base", "--no-bundle"], "2", tmp.path());
    assert_eq!(a, b, "eval bytes differ between 1 and 2 threads");
    let v: serde_json::Value = serde_json::from_slice(&a).unwrap();
    let text = v.to_string();
    assert!(text.contains("learned-hett"), "the backbone is named");
}

#[test]
fn learned_backbone_uses_the_bundle_in_its_folder() {
    if !repo()
        .join("models/learned-hett/raco/manifest.json")
        .is_file()
    {
        panic!(
            "models/learned-hett/raco (the bundle trained for the learned backbone) is missing: make train-backbone"
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let a = eval_json(&["--variant", "full"], "2", tmp.path());
    let v: serde_json::Value = serde_json::from_slice(&a).unwrap();
    let text = v.to_string();
    assert!(
        text.contains("learned-hett/raco"),
        "the folder's bundle is used"
    );
}

#[test]
fn a_bundle_for_another_backbone_is_refused_with_both_named() {
    let b = learned();
    let bundle = repo().join("models/embedded").display().to_string();
    let r = run(
        &[
            "eval",
            "--embedded-scale",
            "0.03",
            "--split",
            "val_unseen",
            "--backbone",
            &b,
            "--bundle",
            &bundle,
        ],
        "1",
    );
    assert_eq!(r.status.code(), Some(1));
    let err = String::from_utf8_lossy(&r.stderr);
    // The embedded dataset's note goes first; the refusal is one error line.
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].contains("simulated-hett") && lines[0].contains("learned-hett"),
        "{err}"
    );
}
