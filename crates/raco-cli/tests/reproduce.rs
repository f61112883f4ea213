//! `raco-cli reproduce` end to end: the real binary on a small embedded dataset with the
//! committed bundle, the cache, byte-identical reruns, and the HTML in headless Chromium.
#![allow(clippy::expect_used, clippy::unwrap_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SECTIONS: [&str; 11] = [
    "table1",
    "main",
    "inspection",
    "ablation",
    "terminal",
    "heuristics",
    "perturbations",
    "triggers",
    "fig1",
    "fig3",
    "main_deltas",
];

const HEADINGS: [&str; 10] = [
    "### Table 1: LG-UVI statistics",
    "### Table 2: main results",
    "### Paired differences RACO (full) − RACO-Base [95% CI]",
    "### Table 3: inspection diagnostics",
    "### Table 5: module ablation",
    "### Table S2: terminal-refinement ablation",
    "### Table S3: map-aware heuristics (test_unseen)",
    "### Table S4: map perturbations (val_unseen, full RACO)",
    "### Table S5: trigger rates and path-length change (full RACO)",
    "### Fig. 1: failure symptoms",
];

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn reproduce(out: &Path) -> Output {
    reproduce_with(out, "100")
}

fn reproduce_with(out: &Path, bootstrap: &str) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .current_dir(repo_root())
        .args([
            "reproduce",
            "--embedded-scale",
            "0.03",
            "--bootstrap",
            bootstrap,
            "--bundle",
        ])
        .arg(repo_root().join("models/embedded"))
        .arg("--out")
        .arg(out)
        .output()
        .expect("raco-cli runs");
    assert!(
        out.status.success(),
        "reproduce failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
}

/// One shared run for both tests (the second call reuses the cache).
fn report_dir() -> &'static PathBuf {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().expect("tempdir").keep();
        let out = d.join("rep");
        let first = reproduce(&out);
        let err = String::from_utf8_lossy(&first.stderr);
        assert!(err.contains("total time"), "no total time on stderr: {err}");
        assert!(
            !err.contains(": cached"),
            "a fresh folder hit the cache: {err}"
        );
        out
    })
}

#[test]
fn reproduce_writes_every_table_and_reruns_from_the_cache_identically() {
    let out = report_dir();
    let md = String::from_utf8(read(&out.join("report.md"))).expect("utf-8");
    for h in HEADINGS {
        assert!(md.contains(h), "report.md lacks `{h}`");
    }
    // Timings are in timing.json only: the reports are byte-identical across fresh runs.
    assert!(
        !md.contains("Total time"),
        "report.md holds a measured time"
    );
    let timing: serde_json::Value =
        serde_json::from_slice(&read(&out.join("timing.json"))).expect("timing.json parses");
    assert!(timing["compute_seconds"].as_f64().is_some(), "{timing}");
    assert!(md.contains("data hash"), "report.md lacks the provenance");
    // Every delta to base carries its interval.
    assert!(md.matches(" [").count() > 50, "too few paired intervals");
    let json: serde_json::Value =
        serde_json::from_slice(&read(&out.join("report.json"))).expect("report.json parses");
    let prov = &json["provenance"];
    assert_eq!(prov["command"], "reproduce");
    assert_eq!(prov["data_hash"], json["meta"]["data_hash"]);
    assert!(prov["config_hash"].as_str().is_some_and(|h| h.len() == 64));
    for id in SECTIONS.iter().filter(|s| !s.starts_with("fig")) {
        let rows = json["tables"][id]["rows"].as_array();
        assert!(
            rows.is_some_and(|r| !r.is_empty()),
            "report.json table {id} empty"
        );
    }
    // Table 2 has four rows of 12 numbers, rates within [0, 100].
    let main = json["tables"]["main"]["rows"].as_array().expect("rows");
    assert_eq!(main.len(), 4);
    for row in main {
        let row = row.as_array().expect("row");
        assert_eq!(row.len(), 13);
        for (i, c) in row.iter().enumerate().skip(1) {
            let v: f64 = c.as_str().expect("cell").parse().expect("number");
            assert!(v.is_finite() && v >= 0.0, "bad cell {v}");
            if i % 4 != 1 {
                assert!(v <= 100.0, "rate above 100: {v}");
            }
        }
    }
    let html = String::from_utf8(read(&out.join("report.html"))).expect("utf-8");
    let figs: Vec<PathBuf> = std::fs::read_dir(out.join("figures"))
        .expect("figures/")
        .map(|e| e.expect("entry").path())
        .collect();
    assert!(
        figs.len() >= 4,
        "expected Fig. 1 and Fig. 3 SVGs, got {figs:?}"
    );
    for f in &figs {
        let svg = String::from_utf8(read(f)).expect("utf-8");
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(
            html.contains(&svg),
            "{} not embedded in report.html",
            f.display()
        );
    }
    assert!(figs.iter().any(|f| f.to_string_lossy().contains("fig3_")));
    let external = html.replace("http://www.w3.org/2000/svg", "");
    assert!(
        !external.contains("http://")
            && !external.contains("https://")
            && !html.contains("<script"),
        "report.html is not self-contained"
    );
    for id in SECTIONS {
        assert!(
            html.contains(&format!("id=\"{id}\"")),
            "report.html lacks #{id}"
        );
    }

    let before: Vec<Vec<u8>> = ["report.md", "report.json", "report.html"]
        .iter()
        .map(|f| read(&out.join(f)))
        .collect();
    let second = reproduce(out);
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(
        err.contains(": cached"),
        "the rerun did not hit the cache: {err}"
    );
    assert!(!err.contains(": ran "), "the rerun recomputed a run: {err}");
    for (f, b) in ["report.md", "report.json", "report.html"]
        .iter()
        .zip(before)
    {
        assert!(read(&out.join(f)) == b, "{f} differs on the cached rerun");
    }
}

#[test]
fn the_cache_key_covers_the_settings() {
    let d = tempfile::tempdir().expect("tempdir");
    let out = d.path().join("rep");
    let first = reproduce_with(&out, "50");
    assert!(!String::from_utf8_lossy(&first.stderr).contains(": cached"));
    let n = std::fs::read_dir(out.join("cache"))
        .expect("cache/")
        .count();
    assert_eq!(n, 27, "one cache entry per run");
    // Other bootstrap settings change the scored files: nothing may come from the cache.
    let other = reproduce_with(&out, "60");
    let err = String::from_utf8_lossy(&other.stderr);
    assert!(
        !err.contains(": cached"),
        "stale cache entries reused: {err}"
    );
    assert_eq!(
        std::fs::read_dir(out.join("cache"))
            .expect("cache/")
            .count(),
        54
    );
}

#[test]
fn report_renders_in_headless_chromium() {
    let have = Command::new("chromium")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        if std::env::var("RACO_REQUIRE_CHROMIUM").as_deref() == Ok("1") {
            panic!(
                "RACO_REQUIRE_CHROMIUM=1 but `chromium` is not on PATH (apt-get install -y chromium)"
            );
        }
        eprintln!(
            "skipped: `chromium` is not on PATH (apt-get install -y chromium; RACO_REQUIRE_CHROMIUM=1 makes this a failure)"
        );
        return;
    }
    let out = report_dir();
    let page = out.join("report.html").canonicalize().expect("path");
    let url = format!("file://{}", page.display());
    let shot = out.join("shot.png");
    let base = ["--headless", "--no-sandbox", "--disable-gpu"];
    let profile = format!("--user-data-dir={}", out.join("chromium-profile").display());
    let o = Command::new("chromium")
        .args(base)
        .arg(&profile)
        .arg(format!("--screenshot={}", shot.display()))
        .args(["--window-size=1280,4000", &url])
        .output()
        .expect("chromium runs");
    assert!(
        o.status.success(),
        "chromium screenshot failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let png = read(&shot);
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
    assert!(
        png.len() > 10_000,
        "screenshot is trivial ({} bytes)",
        png.len()
    );
    let o = Command::new("chromium")
        .args(base)
        .arg(&profile)
        .args(["--dump-dom", &url])
        .output()
        .expect("chromium runs");
    assert!(o.status.success(), "chromium --dump-dom failed");
    let dom = String::from_utf8_lossy(&o.stdout);
    for id in SECTIONS {
        assert!(
            dom.contains(&format!("id=\"{id}\"")),
            "rendered DOM lacks #{id}"
        );
    }
    assert!(
        dom.matches("<svg").count() >= 4,
        "rendered DOM lacks the figures"
    );
    assert!(
        dom.contains("<polyline"),
        "rendered DOM lacks the trajectories"
    );
}
