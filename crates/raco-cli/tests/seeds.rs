//! `raco-cli seeds` end to end: a reduced grid (one world, two simulator seeds, the committed
//! bundle) on a small embedded dataset, byte-identical reruns, and the refusals.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn seeds(out: &Path, extra: &[&str]) -> Output {
    seeds_noted(out, &[&["-q"], extra].concat())
}

/// [`seeds`] with its notes on stderr.
fn seeds_noted(out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(["seeds", "--embedded-scale", "0.03", "--bootstrap", "100"])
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
    // Each world records the backbone it was flown with: here the compiled-in simulator, the
    // one the bundle was trained for, which the caption does not need to name.
    let trained_for = |dir: &str| -> String {
        let m: serde_json::Value = serde_json::from_slice(
            &std::fs::read(repo_root().join(dir).join("manifest.json")).unwrap(),
        )
        .unwrap();
        m["backbone"]["sha256"].as_str().unwrap().to_string()
    };
    let sha = j["worlds"][0]["backbone_identity"]["sha256"]
        .as_str()
        .unwrap();
    assert_eq!(sha, trained_for("models/embedded"));
    assert_eq!(j["worlds"][0]["backbone_identity"]["kind"], "simulated");
    assert!(!md.contains("Simulator:"), "{md}");
    // With --sim-params (the disc file and its bundle) the record and the caption name it.
    let disc = repo_root().join("crates/raco-runtime/data/sim_hett.toml");
    let disc_bundle = repo_root().join("models/disc/embedded");
    let alt = seeds(
        &d.path().join("c"),
        &[
            "--world-seeds",
            "0",
            "--sim-seeds",
            "0",
            "--bundles",
            disc_bundle.to_str().unwrap(),
            "--sim-params",
            disc.to_str().unwrap(),
        ],
    );
    assert!(
        alt.status.success(),
        "{}",
        String::from_utf8_lossy(&alt.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("c/seeds.json")).unwrap()).unwrap();
    let sha = j["worlds"][0]["backbone_identity"]["sha256"]
        .as_str()
        .unwrap();
    assert_eq!(sha, trained_for("models/disc/embedded"));
    let md = std::fs::read_to_string(d.path().join("c/seeds.md")).unwrap();
    assert!(
        md.contains(&format!(
            "Simulator: the parameter file with sha256 {}…",
            &sha[..12]
        )),
        "{md}"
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

#[test]
fn also_adds_variants_over_the_same_base_and_the_margin_over_a_heuristic() {
    let d = tempfile::tempdir().expect("tempdir");
    // Two bundles of world 0, so a heuristic flown once per bundle (or paired with the wrong
    // bundle) would show.
    let b = format!(
        "{},{}",
        repo_root().join("models/embedded").display(),
        repo_root().join("models/seeds/w0-t18").display()
    );
    let grid = [
        "--world-seeds",
        "0",
        "--sim-seeds",
        "0,1",
        "--bundles",
        b.as_str(),
    ];
    let plain = seeds(&d.path().join("plain"), &grid);
    assert!(
        plain.status.success(),
        "{}",
        String::from_utf8_lossy(&plain.stderr)
    );
    let mut args = grid.to_vec();
    args.extend(["--also", "pre-only,nearest-type"]);
    let out = seeds_noted(&d.path().join("also"), &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // pre-only asks the pre-stage the rows full asked: each bundle's memo answers some of them,
    // and its note says how many.
    let notes = String::from_utf8_lossy(&out.stderr);
    let counts: Vec<(u64, u64)> = notes
        .lines()
        .filter_map(|l| {
            let (_, rest) = l.split_once("model inputs: ")?;
            let (computed, rest) = rest.split_once(" computed, ")?;
            let (hits, _) = rest.split_once(" from the memo")?;
            Some((computed.parse().ok()?, hits.parse().ok()?))
        })
        .collect();
    assert_eq!(
        counts.len(),
        2 * 2,
        "a note per bundle and simulator seed: {notes}"
    );
    assert!(counts.iter().all(|&(c, h)| c > 0 && h > 0), "{counts:?}");
    let read = |dir: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.path().join(dir).join("seeds.json")).unwrap())
            .unwrap()
    };
    let (j, p) = (read("also"), read("plain"));
    // The --variant's cells are the same with or without --also, and carry the rule's metrics.
    assert_eq!(j["cells"], p["cells"]);
    assert!(p.get("also").is_none() && p.get("margins").is_none());
    let cells = j["cells"].as_array().unwrap();
    assert_eq!(
        cells.len(),
        2 * 2 * 3,
        "2 bundles x 2 simulator seeds x 3 splits"
    );
    for k in ["OSA[rule]", "ISR[rule]", "FVR[rule]"] {
        assert!(cells[0]["metrics"][k]["delta"].is_f64(), "{k}");
    }
    let also = j["also"].as_array().unwrap();
    assert_eq!(also.len(), 2);
    assert_eq!(also[0]["variant"], "pre-only");
    assert_eq!(also[0]["model_free"], false);
    let pre = also[0]["cells"].as_array().unwrap();
    assert_eq!(pre.len(), 2 * 2 * 3);
    assert_eq!(also[1]["variant"], "nearest-type");
    assert_eq!(also[1]["model_free"], true);
    // A heuristic is flown once per world and simulator seed, with no bundle.
    let h = also[1]["cells"].as_array().unwrap();
    assert_eq!(h.len(), 2 * 3);
    assert!(
        h.iter()
            .all(|c| c["bundle"].is_null() && c["training_seed"].is_null())
    );
    // Cells are matched by what they are, not by position.
    let key = |c: &serde_json::Value| {
        (
            c["world_seed"].as_u64().unwrap(),
            c["sim_seed"].as_u64().unwrap(),
            c["split"].as_str().unwrap().to_string(),
        )
    };
    let find = |xs: &[serde_json::Value],
                c: &serde_json::Value,
                bundle: bool|
     -> serde_json::Value {
        let hits: Vec<&serde_json::Value> = xs
            .iter()
            .filter(|x| key(x) == key(c) && (!bundle || x["training_seed"] == c["training_seed"]))
            .collect();
        assert_eq!(hits.len(), 1, "{c}");
        hits[0].clone()
    };
    for c in cells {
        let sr = |x: &serde_json::Value, side: &str| x["metrics"]["SR"][side].clone();
        // Every variant is paired with the same base flights of its world and simulator seed.
        let hc = find(h, c, false);
        let pc = find(pre, c, true);
        assert_eq!(sr(c, "base"), sr(&hc, "base"));
        assert_eq!(sr(c, "base"), sr(&pc, "base"));
        // The margin: this cell's variant minus the heuristic of its world and simulator seed.
        let m = find(j["margins"][0]["cells"].as_array().unwrap(), c, true);
        assert_eq!(sr(&m, "variant"), sr(c, "variant"));
        assert_eq!(sr(&m, "base"), sr(&hc, "variant"));
        let delta = sr(&m, "variant").as_f64().unwrap() - sr(&m, "base").as_f64().unwrap();
        assert!((sr(&m, "delta").as_f64().unwrap() - delta).abs() < 1e-12);
    }
    assert_eq!(j["margins"][0]["against"], "nearest-type");
    assert_eq!(
        j["margins"][0]["cells"].as_array().unwrap().len(),
        2 * 2 * 3
    );
    // Both bundles' cells differ somewhere (two bundles, not one counted twice).
    let by_seed = |t: u64| -> Vec<serde_json::Value> {
        cells
            .iter()
            .filter(|c| c["training_seed"] == t)
            .map(|c| c["metrics"].clone())
            .collect()
    };
    assert_ne!(by_seed(17), by_seed(18));
    let md = std::fs::read_to_string(d.path().join("also/seeds.md")).unwrap();
    assert!(
        md.contains("every variant against RACO-Base")
            && md.contains("| pre-only | test_unseen | 4 |")
            && md.contains("| nearest-type | test_unseen | 2 |")
            && md.contains("margin over each map-aware heuristic"),
        "{md}"
    );
    // Refusals: the variant itself, base, a repeat.
    for (also, msg) in [
        ("full", "it is the --variant already"),
        ("base", "base is what every variant is compared with"),
        ("pre-only,pre-only", "variant pre-only is listed twice"),
    ] {
        let mut args = grid.to_vec();
        args.extend(["--also", also]);
        let out = seeds(&d.path().join("refused"), &args);
        assert_eq!(out.status.code(), Some(1), "{also}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(msg), "{also}: {err}");
        assert!(!d.path().join("refused").exists(), "nothing written");
    }
}

/// Copies a folder tree (a learned backbone with its bundle).
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dest = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &dest);
        } else {
            std::fs::copy(&p, &dest).unwrap();
        }
    }
}

/// The committed learned backbone and its `raco/` bundle in `to`, without any other bundle of
/// the repository's folder.
fn learned_copy(to: &Path) {
    copy_tree(&repo_root().join("models/learned-hett"), to);
    for e in std::fs::read_dir(to).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir()
            && p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("raco-")
        {
            std::fs::remove_dir_all(&p).unwrap();
        }
    }
}

/// The learned grid of the backbone in `dir` over world seed `world`.
fn learned_grid<'a>(dir: &'a str, world: &'a str) -> [&'a str; 6] {
    [
        "--backbone",
        "learned",
        "--learned",
        dir,
        "--world-seeds",
        world,
    ]
}

/// Rewrites a backbone.json or manifest.json trained on world 0 as trained on world 1.
fn move_to_world_1(file: &Path) {
    let text = std::fs::read_to_string(file)
        .unwrap()
        .replace("embedded(seed=0, scale=1)", "embedded(seed=1, scale=1)");
    std::fs::write(file, text).unwrap();
}

/// `from` (a bundle) copied to `to` with its manifest's training seed set to `seed`.
fn bundle_with_seed(from: &Path, to: &Path, seed: u64) {
    copy_tree(from, to);
    let m = to.join("manifest.json");
    let mut j: serde_json::Value = serde_json::from_slice(&std::fs::read(&m).unwrap()).unwrap();
    j["provenance"]["seed"] = seed.into();
    std::fs::write(&m, serde_json::to_vec_pretty(&j).unwrap()).unwrap();
}

#[test]
fn the_learned_backbone_grid_flies_each_worlds_backbone_with_its_own_bundles() {
    let d = tempfile::tempdir().expect("tempdir");
    // The backbone with two bundles: raco/ (training seed 17) and raco-t99/, the same models
    // with another training seed in its manifest, so its cells must equal raco/'s.
    let lb = d.path().join("learned-hett");
    learned_copy(&lb);
    bundle_with_seed(&lb.join("raco"), &lb.join("raco-t99"), 99);
    // A `fit` still writing is not a bundle of the grid.
    bundle_with_seed(&lb.join("raco"), &lb.join("raco-t5.partial"), 5);
    let l = lb.to_str().unwrap();
    let args = [
        "--backbone",
        "learned",
        "--learned",
        l,
        "--world-seeds",
        "0",
        "--sim-seeds",
        "0,1",
    ];
    let out = seeds(&d.path().join("a"), &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("a/seeds.json")).unwrap()).unwrap();
    assert_eq!(j["backbone"], "learned");
    assert_eq!(j["cells"].as_array().unwrap().len(), 2 * 3 * 2);
    assert_eq!(j["bundles"].as_array().unwrap().len(), 2);
    for (b, (label, seed)) in j["bundles"]
        .as_array()
        .unwrap()
        .iter()
        .zip([("learned-hett/raco", 17), ("learned-hett/raco-t99", 99)])
    {
        assert_eq!(b["backbone"].as_str().unwrap(), l);
        assert_eq!(b["backbone_json_sha256"].as_str().unwrap().len(), 64);
        assert!(b["label"].as_str().unwrap().ends_with(label), "{b}");
        assert_eq!(b["training_seed"], seed);
    }
    let md = std::fs::read_to_string(d.path().join("a/seeds.md")).unwrap();
    assert!(
        md.contains("observation-noise seeds [0, 1]")
            && md.contains("| World | Noise seed |")
            && md.contains("with the RACO bundles trained for it (training seeds {17, 99})"),
        "{md}"
    );
    // Each bundle's cells: the same base flights, and the same models give the same results.
    let cells = j["cells"].as_array().unwrap();
    let of = |seed: u64| -> Vec<&serde_json::Value> {
        cells
            .iter()
            .filter(|c| c["training_seed"] == seed)
            .map(|c| &c["metrics"])
            .collect()
    };
    assert_eq!(of(17).len(), 6);
    assert_eq!(of(17), of(99));
    // The base of each cell is the learned backbone's own: eval with it and no bundle gives
    // the same SR on that split and noise seed.
    for sim in ["0", "1"] {
        let e = d.path().join(format!("e{sim}.json"));
        let out = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
            .args([
                "-q",
                "eval",
                "--embedded-scale",
                "0.03",
                "--split",
                "test_unseen",
            ])
            .args([
                "--variant",
                "base",
                "--no-bundle",
                "--bootstrap",
                "100",
                "--sim-seed",
                sim,
            ])
            .arg("--backbone")
            .arg(format!("learned:{l}"))
            .arg("--json")
            .arg(&e)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ej: serde_json::Value = serde_json::from_slice(&std::fs::read(&e).unwrap()).unwrap();
        let cell = cells
            .iter()
            .find(|c| c["split"] == "test_unseen" && c["sim_seed"].as_u64() == sim.parse().ok())
            .unwrap();
        assert_eq!(
            cell["metrics"]["SR"]["base"], ej["scores"]["variant"]["aggregate"]["SR"]["mean"],
            "noise seed {sim}"
        );
    }
    // The two noise seeds fly different base flights (the noise reaches the policy).
    let base = |sim: u64| -> Vec<f64> {
        cells
            .iter()
            .filter(|c| c["sim_seed"] == sim)
            .map(|c| c["metrics"]["NE"]["base"].as_f64().unwrap())
            .collect()
    };
    assert_ne!(base(0), base(1));
    // The same grid again gives the same bytes.
    let again = seeds(&d.path().join("b"), &args);
    assert!(again.status.success());
    assert_eq!(
        md,
        std::fs::read_to_string(d.path().join("b/seeds.md")).unwrap()
    );
}

#[test]
fn the_learned_grid_refuses_what_would_mix_backbones_or_worlds() {
    let d = tempfile::tempdir().expect("tempdir");
    let lb = repo_root().join("models/learned-hett");
    let l = lb.to_str().unwrap();
    let refused = |extra: &[&str], says: &[&str]| {
        let out = seeds(&d.path().join("o"), extra);
        assert_eq!(out.status.code(), Some(1), "{extra:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        for s in says {
            assert!(err.contains(s), "{extra:?}: {err}");
        }
        assert!(!d.path().join("o").exists(), "nothing written");
    };
    let embedded = repo_root().join("models/embedded");
    refused(
        &[
            "--backbone",
            "learned",
            "--learned",
            l,
            "--bundles",
            embedded.to_str().unwrap(),
        ],
        &["--bundles: with --backbone learned each backbone flies the bundles trained for it"],
    );
    refused(
        &["--learned", l],
        &["--learned names learned backbones: add --backbone learned"],
    );
    refused(
        &[
            "--backbone",
            "learned",
            "--learned",
            l,
            "--world-seeds",
            "0,1",
        ],
        &[
            "world seed 1: no learned backbone trained on embedded(seed=1",
            "train-backbone --embedded-seed 1",
        ],
    );
    refused(
        &[
            "--backbone",
            "learned",
            "--learned",
            &format!("{l},{l}"),
            "--world-seeds",
            "0",
        ],
        &["is listed twice"],
    );
    refused(
        &["--backbone", "replay:x.jsonl"],
        &["--backbone `replay:x.jsonl`: seeds flies `simulated`, `learned`"],
    );
    refused(
        &[
            "--backbone",
            "learned",
            "--learned",
            l,
            "--sim-params",
            "x.toml",
        ],
        &["--sim-params sets the simulated backbone; --backbone learned does not use it"],
    );
    refused(
        &[
            "--backbone",
            "learned",
            "--learned",
            l,
            "--allow-backbone-mismatch",
        ],
        &[
            "--allow-backbone-mismatch: with --backbone learned every backbone flies the bundle trained for it",
        ],
    );
    refused(
        &["--backbone", &format!("learned:{l}"), "--learned", l],
        &["and --learned both name learned backbones"],
    );
    // A backbone without its bundle is named with the command that fits one, and a backbone
    // of a world outside the grid is not opened beyond its backbone.json.
    let bare = d.path().join("bare");
    std::fs::create_dir(&bare).unwrap();
    std::fs::copy(lb.join("backbone.json"), bare.join("backbone.json")).unwrap();
    let b = bare.to_str().unwrap();
    refused(
        &[
            "--backbone",
            "learned",
            "--learned",
            b,
            "--world-seeds",
            "0",
        ],
        &[
            "raco/manifest.json is missing; fit one with `python -m raco_training fit --backbone learned:",
        ],
    );
    refused(
        &[
            "--backbone",
            "learned",
            "--learned",
            &format!("{b},{l}"),
            "--world-seeds",
            "1",
        ],
        &["world seed 1: no learned backbone trained on embedded(seed=1"],
    );
    // A backbone trained on world 1 with a bundle trained on world 0.
    let other = d.path().join("w1");
    copy_tree(&lb, &other);
    move_to_world_1(&other.join("backbone.json"));
    refused(
        &learned_grid(other.to_str().unwrap(), "1"),
        &[
            "raco/manifest.json, field `provenance.data`: the bundle is trained on world seed 0",
            "on world seed 1",
        ],
    );
    // A second bundle with the first one's training seed, and one of another world.
    let two = d.path().join("two");
    learned_copy(&two);
    bundle_with_seed(&two.join("raco"), &two.join("raco-again"), 17);
    let t = two.to_str().unwrap();
    refused(
        &learned_grid(t, "0"),
        &[
            "/raco and ",
            "/raco-again of learned backbone ",
            "are both trained with training seed 17: a cell would count twice",
        ],
    );
    std::fs::remove_dir_all(two.join("raco-again")).unwrap();
    bundle_with_seed(&two.join("raco"), &two.join("raco-w1"), 18);
    move_to_world_1(&two.join("raco-w1/manifest.json"));
    refused(
        &learned_grid(t, "0"),
        &[
            "raco-w1/manifest.json, field `provenance.data`: the bundle is trained on world seed 1",
            "on world seed 0",
        ],
    );
}

#[test]
fn a_config_files_top_level_backbone_serves_eval_and_seeds() {
    let d = tempfile::tempdir().expect("tempdir");
    let lb = d.path().join("learned-hett");
    learned_copy(&lb);
    let cfg = d.path().join("c.toml");
    std::fs::write(&cfg, format!("backbone = \"learned:{}\"\n", lb.display())).unwrap();
    let eval = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .arg("--config")
        .arg(&cfg)
        .args([
            "-q",
            "eval",
            "--embedded-scale",
            "0.03",
            "--split",
            "val_unseen",
        ])
        .args([
            "--variant",
            "base",
            "--no-bundle",
            "--bootstrap",
            "50",
            "--json",
        ])
        .arg(d.path().join("e.json"))
        .output()
        .unwrap();
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let out = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .arg("--config")
        .arg(&cfg)
        .args([
            "seeds",
            "--embedded-scale",
            "0.03",
            "--bootstrap",
            "50",
            "-q",
        ])
        .args(["--world-seeds", "0", "--sim-seeds", "0", "--out"])
        .arg(d.path().join("s"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("s/seeds.json")).unwrap()).unwrap();
    assert_eq!(j["backbone"], "learned");
    assert!(
        j["bundles"][0]["label"]
            .as_str()
            .unwrap()
            .ends_with("learned-hett/raco")
    );
}
