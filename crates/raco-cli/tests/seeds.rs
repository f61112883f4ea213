//! `raco-cli seeds` end to end: a reduced grid (one world, two simulator seeds, the committed
//! bundle) on a small embedded dataset, byte-identical reruns, and the refusals.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn seeds(out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args([
            "seeds",
            "--embedded-scale",
            "0.03",
            "--bootstrap",
            "100",
            "-q",
        ])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .expect("raco-cli runs")
}

#[test]
fn a_reduced_grid_reports_every_cell_and_the_spread_and_reruns_identically() {
    let d = tempfile::tempdir().expect("tempdir");
    let bundle = repo_root().join("models/embedded");
    let b = bundle.to_str().unwrap();
    let args = ["--world-seeds", "0", "--sim-seeds", "0,1", "--bundles", b];
    let first = seeds(&d.path().join("a"), &args);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("a/seeds.json")).unwrap()).unwrap();
    let cells = j["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2 * 3, "2 simulator seeds x 3 splits");
    assert_eq!(j["bundles"][0]["training_seed"], 17);
    assert_eq!(
        j["bundles"][0]["manifest_sha256"].as_str().unwrap().len(),
        64
    );
    assert_eq!(j["worlds"][0]["world_seed"], 0);
    assert_eq!(j["worlds"][0]["data_hash"].as_str().unwrap().len(), 64);
    assert_eq!(j["bundles"][0]["world_seed"], 0);
    let summary = j["summary"].as_array().unwrap();
    assert_eq!(summary.len(), 3);
    for s in summary {
        assert_eq!(s["cells"], 2);
        let sr = &s["metrics"]["SR"];
        // The summary is the mean of the cells' deltas.
        let split = s["split"].as_str().unwrap();
        let ds: Vec<f64> = cells
            .iter()
            .filter(|c| c["split"] == split)
            .map(|c| c["metrics"]["SR"]["delta"].as_f64().unwrap())
            .collect();
        let mean = ds.iter().sum::<f64>() / ds.len() as f64;
        assert!((sr["delta"]["mean"].as_f64().unwrap() - mean).abs() < 1e-12);
        assert!(sr["delta"]["min"].as_f64().unwrap() <= sr["delta"]["max"].as_f64().unwrap());
    }
    let md = std::fs::read_to_string(d.path().join("a/seeds.md")).unwrap();
    assert!(
        md.contains("over 2 cells") && md.contains("| test_unseen | 2 |"),
        "{md}"
    );
    assert_eq!(String::from_utf8_lossy(&first.stdout).trim(), md.trim());
    // The same grid again: the same bytes (the provenance's command names the other folder).
    let again = seeds(&d.path().join("b"), &args);
    assert!(again.status.success());
    assert_eq!(
        md,
        std::fs::read_to_string(d.path().join("b/seeds.md")).unwrap()
    );
}

#[test]
fn a_world_seed_without_a_bundle_and_a_bundle_of_no_world_are_refused() {
    let d = tempfile::tempdir().expect("tempdir");
    let bundle = repo_root().join("models/embedded");
    let b = bundle.to_str().unwrap();
    let out = seeds(
        &d.path().join("o"),
        &["--world-seeds", "0,5", "--bundles", b],
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("world seed 5: no bundle trained on embedded(seed=5")
            && err.contains("make train-all"),
        "{err}"
    );
    assert!(!d.path().join("o").exists(), "nothing written");

    // A bundle whose manifest names a real-data training set.
    let copy = d.path().join("real");
    std::fs::create_dir(&copy).unwrap();
    for e in std::fs::read_dir(&bundle).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, copy.join(p.file_name().unwrap())).unwrap();
    }
    let m = copy.join("manifest.json");
    let text = std::fs::read_to_string(&m)
        .unwrap()
        .replace("embedded(seed=0, scale=1)", "data/citynav");
    std::fs::write(&m, text).unwrap();
    let out = seeds(
        &d.path().join("o"),
        &["--world-seeds", "0", "--bundles", copy.to_str().unwrap()],
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "manifest.json, field `provenance.data`: `data/citynav` is not the embedded dataset"
        ),
        "{err}"
    );
}

#[test]
fn a_cell_is_never_counted_twice_and_a_model_free_variant_is_refused() {
    let d = tempfile::tempdir().expect("tempdir");
    let bundle = repo_root().join("models/embedded");
    let b = bundle.to_str().unwrap();
    // A repeated seed: a usage error.
    let out = seeds(
        &d.path().join("o"),
        &["--world-seeds", "0,0", "--bundles", b],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("seed 0 is listed twice"));
    // The same bundle twice (another spelling of its folder).
    let twice = format!("{b},{b}/");
    let out = seeds(
        &d.path().join("o"),
        &["--world-seeds", "0", "--bundles", &twice],
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("are both trained on world seed 0 with training seed 17"),
        "{err}"
    );
    // A variant without models gives the same cell for every bundle.
    let out = seeds(
        &d.path().join("o"),
        &[
            "--world-seeds",
            "0",
            "--bundles",
            b,
            "--variant",
            "nearest-type",
        ],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--variant nearest-type: seeds compares")
    );
    assert!(!d.path().join("o").exists(), "nothing written");
}

#[test]
fn the_grid_survives_show_config_and_config() {
    let d = tempfile::tempdir().expect("tempdir");
    let bundle = repo_root().join("models/embedded");
    let shown = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args([
            "seeds",
            "--world-seeds",
            "0",
            "--sim-seeds",
            "0,1",
            "--bundles",
        ])
        .arg(&bundle)
        .args(["--out", "x", "--show-config"])
        .output()
        .unwrap();
    assert!(shown.status.success());
    let toml = String::from_utf8_lossy(&shown.stdout).to_string();
    assert!(toml.contains("sim-seeds = \"0,1\""), "{toml}");
    let cfg = d.path().join("seeds.toml");
    std::fs::write(&cfg, &toml).unwrap();
    let again = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .arg("--config")
        .arg(&cfg)
        .args(["seeds", "--show-config"])
        .output()
        .unwrap();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&again.stdout), toml);
}
