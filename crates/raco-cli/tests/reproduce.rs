//! `raco-cli reproduce` end to end: the real binary on a small embedded dataset with the
//! committed bundle, the cache, byte-identical reruns, the HTML in headless Chromium, the
//! figures' PNG and PDF, `raco-cli plot`, and the figures measured in headless Chromium (tick
//! labels, legend entries, text size at one-column width).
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

/// The figure SVGs of a report, sorted.
fn svgs(out: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(out.join("figures"))
        .expect("figures/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
        .collect();
    v.sort();
    v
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
    // The variants of a split share the models' outputs (the pre-stage's rows at least).
    let count = |k: &str| timing[k].as_u64().unwrap_or(0);
    assert!(
        count("model_inputs_from_memo") > 0 && count("model_inputs_computed") > 0,
        "{timing}"
    );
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
    // Random, teacher, base, full and full+confirm (models/embedded has the verifier).
    assert_eq!(main.len(), 5);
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
    let figs = svgs(out);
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
    assert_eq!(
        n, 30,
        "one cache entry per run (27, and full+confirm on the 3 main splits)"
    );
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
        60
    );
}

#[test]
fn reproduce_reads_a_dataset_folder_despite_its_paper_scale_default() {
    // reproduce's --embedded-scale defaults to 1, the other commands' to 0.1; with --data the
    // scale is not used, and the default must not count as a scale given beside it.
    let d = tempfile::tempdir().expect("tempdir");
    let data = d.path().join("data");
    let synth = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(["-q", "synth", "--embedded-scale", "0.03", "--out"])
        .arg(&data)
        .output()
        .expect("raco-cli runs");
    assert!(synth.status.success());
    let out = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(["-q", "reproduce", "--bootstrap", "20", "--data"])
        .arg(&data)
        .arg("--bundle")
        .arg(repo_root().join("models/embedded"))
        .arg("--out")
        .arg(d.path().join("rep"))
        .output()
        .expect("raco-cli runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(d.path().join("rep/report.json").is_file());
    // A scale other than reproduce's default beside --data is still refused.
    let out = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args(["reproduce", "--embedded-scale", "0.5", "--data"])
        .arg(&data)
        .arg("--out")
        .arg(d.path().join("rep2"))
        .output()
        .expect("raco-cli runs");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("are not used with --data"));
}

#[test]
fn reproduce_seeds_adds_the_grid_as_a_section_and_seeds_json() {
    let d = tempfile::tempdir().expect("tempdir");
    let out = d.path().join("rep");
    let run = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args([
            "-q",
            "reproduce",
            "--embedded-scale",
            "0.03",
            "--bootstrap",
            "20",
            "--seeds",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("raco-cli runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(md.contains("## Over seeds (world × simulator × training seeds)"));
    assert!(
        md.contains("RACO-Base vs raco-full over 18 cells"),
        "the default grid"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        report["tables"]["seeds"]["rows"].as_array().unwrap().len(),
        3
    );
    assert_eq!(
        report["tables"]["seeds_cells"]["rows"]
            .as_array()
            .unwrap()
            .len(),
        18 * 3
    );
    let seeds: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("seeds.json")).unwrap()).unwrap();
    assert_eq!(seeds["cells"].as_array().unwrap().len(), 18 * 3);
    // Not with another backbone or real data.
    let refused = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .args([
            "reproduce",
            "--seeds",
            "--backbone",
            "learned:models/learned-hett",
            "--out",
        ])
        .arg(d.path().join("other"))
        .current_dir(repo_root())
        .output()
        .expect("raco-cli runs");
    assert_eq!(refused.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&refused.stderr)
            .contains("--seeds runs the grid of embedded worlds")
    );
}

/// Whether headless Chromium can run here; without it a Chromium test is skipped, unless
/// RACO_REQUIRE_CHROMIUM=1 makes that a failure.
fn have_chromium() -> bool {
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
    }
    have
}

#[test]
fn report_renders_in_headless_chromium() {
    if !have_chromium() {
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

/// `raco-cli plot` of the episode of Fig. 3's first typical win, as SVG, into the report
/// folder (shared by the tests below): (the plot, the Fig. 3 SVG it matches).
fn plotted() -> &'static (PathBuf, PathBuf) {
    static P: std::sync::OnceLock<(PathBuf, PathBuf)> = std::sync::OnceLock::new();
    P.get_or_init(|| {
        let out = report_dir();
        let json: serde_json::Value =
            serde_json::from_slice(&read(&out.join("report.json"))).expect("report.json parses");
        let fig = json["figures"]
            .as_array()
            .expect("figures")
            .iter()
            .find(|f| f["file"].as_str().is_some_and(|n| n.ends_with("_win.svg")))
            .expect("a Fig. 3 typical win");
        let id = fig["episode_id"].as_str().expect("episode_id");
        let plot = out.join("plot.svg");
        plot_to(id, &plot).expect("plot runs");
        (plot, out.join(fig["file"].as_str().expect("file")))
    })
}

/// Runs `raco-cli plot` on the report's dataset; Err(stderr) when it fails.
fn plot_to(id: &str, to: &Path) -> Result<Output, Output> {
    let o = Command::new(env!("CARGO_BIN_EXE_raco-cli"))
        .current_dir(repo_root())
        .args([
            "-q",
            "plot",
            "--embedded-scale",
            "0.03",
            "--split",
            "val_unseen",
            "--episode",
            id,
            "--bundle",
        ])
        .arg(repo_root().join("models/embedded"))
        .arg("--out")
        .arg(to)
        .output()
        .expect("raco-cli runs");
    if o.status.success() { Ok(o) } else { Err(o) }
}

/// The SVG without its title (the only line `plot` words differently from Fig. 3) and with
/// the clip-path id (made from the title) blanked.
fn without_title(svg: &str) -> String {
    let mut out = String::new();
    for l in svg.lines() {
        if l.contains("class=\"title\"") {
            continue;
        }
        let l = match l.find("aria-label=\"") {
            Some(i) => &l[..i],
            None => l,
        };
        let mut l = l.to_string();
        while let Some(i) = l.find("map") {
            let hex = &l[i + 3..];
            if hex.len() >= 16 && hex[..16].chars().all(|c| c.is_ascii_hexdigit()) {
                l.replace_range(i..i + 19, "MAP");
            } else {
                break;
            }
        }
        out.push_str(&l);
        out.push('\n');
    }
    out
}

/// Width and height of a PNG, decoded.
fn png_size(p: &Path) -> (u32, u32) {
    let bytes = read(p);
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{}: no PNG signature",
        p.display()
    );
    let mut r = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r
        .next_frame(&mut buf)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    (info.width, info.height)
}

/// The height in points an SVG declares (`height="Hpt"`).
fn svg_height_pt(svg: &str) -> f64 {
    let i = svg.find("height=\"").expect("height") + 8;
    let j = svg[i..].find("pt\"").expect("pt");
    svg[i..i + j].parse().expect("number")
}

fn check_png_pdf(svg: &Path) {
    let text = String::from_utf8(read(svg)).expect("utf-8");
    assert!(text.contains("width=\"252pt\""), "{}", svg.display());
    let h = svg_height_pt(&text);
    // 300 dpi: 252 pt = 3.5 in = 1050 px.
    let (pw, ph) = png_size(&svg.with_extension("png"));
    assert_eq!(pw, 1050, "{}", svg.display());
    assert_eq!(ph, (h / 72.0 * 300.0).ceil() as u32, "{}", svg.display());
    let pdf = read(&svg.with_extension("pdf"));
    let s = String::from_utf8_lossy(&pdf);
    assert!(s.starts_with("%PDF-1."), "{}: no PDF header", svg.display());
    assert!(
        s.trim_end().ends_with("%%EOF") && s.contains("startxref") && s.contains("trailer"),
        "{}: no PDF trailer",
        svg.display()
    );
    assert!(
        s.contains("/MediaBox [0 0 252 "),
        "{}: page not one column wide",
        svg.display()
    );
    assert!(
        s.contains("/FontFile"),
        "{}: no embedded font",
        svg.display()
    );
}

#[test]
fn every_figure_has_a_valid_png_and_pdf_and_plot_draws_like_fig3() {
    let out = report_dir();
    let figs = svgs(out);
    assert!(figs.len() >= 4);
    for f in &figs {
        check_png_pdf(f);
    }
    let json: serde_json::Value =
        serde_json::from_slice(&read(&out.join("report.json"))).expect("report.json parses");
    for f in json["figures"].as_array().expect("figures") {
        for k in ["png", "pdf"] {
            let p = out.join(f[k].as_str().expect("path"));
            assert!(
                p.is_file(),
                "report.json names {} but it is missing",
                p.display()
            );
        }
    }
    // plot: the same drawing as Fig. 3 for the same episode, in every format.
    let (plot, fig3) = plotted();
    let a = String::from_utf8(read(plot)).expect("utf-8");
    let b = String::from_utf8(read(fig3)).expect("utf-8");
    assert_eq!(
        without_title(&a),
        without_title(&b),
        "plot differs from Fig. 3"
    );
    let json: serde_json::Value =
        serde_json::from_slice(&read(&out.join("report.json"))).expect("report.json parses");
    let id = json["figures"]
        .as_array()
        .expect("figures")
        .iter()
        .find_map(|f| f["episode_id"].as_str())
        .expect("an episode id");
    for ext in ["png", "pdf"] {
        let p = out.join(format!("plot.{ext}"));
        plot_to(id, &p).expect("plot runs");
    }
    check_png_pdf(&out.join("plot.svg"));
    // An unknown episode: one error line, exit 1, nothing written.
    let bad = out.join("bad.svg");
    let e = plot_to("('no_such_map', 1, 1)", &bad).expect_err("an unknown id fails");
    assert_eq!(e.status.code(), Some(1));
    let err = String::from_utf8_lossy(&e.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: --episode ('no_such_map', 1, 1): not an episode of val_unseen"),
        "{err}"
    );
    assert!(!bad.exists());
    let e = plot_to(id, &out.join("plot.jpg")).expect_err("a .jpg is refused");
    assert!(String::from_utf8_lossy(&e.stderr).contains(".svg, .png or .pdf"));
}

/// The measuring page: every figure inline, and a script that writes what Chromium laid out
/// (text sizes, tick labels, legend entries and glyphs) as JSON into `<pre id="result">`.
const MEASURE: &str = r#"<script>
const res = [];
for (const fig of document.querySelectorAll('div.fig')) {
  const svg = fig.querySelector('svg');
  const box = svg.getBoundingClientRect();
  let minPt = 1e9;
  for (const t of svg.querySelectorAll('text')) {
    const m = t.getScreenCTM();
    const px = parseFloat(getComputedStyle(t).fontSize) * Math.hypot(m.a, m.b);
    minPt = Math.min(minPt, px * 0.75);
  }
  const ticks = (sel) => [...svg.querySelectorAll(sel)].map(t => {
    const r = t.getBoundingClientRect();
    return {text: t.textContent, x: r.left + r.width / 2, y: r.top + r.height / 2};
  });
  const legend = [...svg.querySelectorAll('.legend-item')].map(g => {
    const glyph = g.querySelector('.legend-glyph');
    const gr = glyph.getBoundingClientRect();
    const tr = g.querySelector('.legend-entry').getBoundingClientRect();
    return {kind: g.dataset.kind, text: g.querySelector('.legend-entry').textContent,
      glyph: glyph.tagName, gw: gr.width, gh: gr.height,
      box: [tr.left, tr.top, tr.right, tr.bottom]};
  });
  const count = (sel) => svg.querySelectorAll(sel).length;
  res.push({name: fig.id, width_px: box.width, left: box.left, right: box.right,
    min_pt: minPt, texts: count('text'), yticks: ticks('.tick-label.y'),
    xticks: ticks('.tick-label.x'), grid: count('.grid'), legend: legend,
    scale_bar: count('.scale-bar'), north: count('.north-arrow'),
    markers: ['g0', 'corrected-goal', 'handoff', 'start', 'stop-base', 'stop-raco']
      .filter(m => count('.marker-' + m) >= 2)});
}
document.getElementById('result').textContent = JSON.stringify(res);
</script>"#;

#[test]
fn figures_read_at_one_column_in_headless_chromium() {
    if !have_chromium() {
        return;
    }
    let out = report_dir();
    let (plot, _) = plotted();
    let mut page = String::from(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><style>body{margin:0}div.fig{margin:8px}</style></head><body>\n",
    );
    let mut figs = svgs(out);
    figs.retain(|f| {
        f.file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("fig"))
    });
    figs.push(plot.clone());
    for f in &figs {
        let name = f.file_stem().expect("name").to_string_lossy().into_owned();
        page.push_str(&format!(
            "<div class=\"fig\" id=\"{name}\">{}</div>\n",
            String::from_utf8(read(f)).expect("utf-8")
        ));
    }
    page.push_str("<pre id=\"result\"></pre>\n");
    page.push_str(MEASURE);
    page.push_str("</body></html>\n");
    let html = out.join("measure.html");
    std::fs::write(&html, page).expect("write the page");
    let o = Command::new("chromium")
        .args(["--headless", "--no-sandbox", "--disable-gpu"])
        .arg(format!(
            "--user-data-dir={}",
            out.join("chromium-measure").display()
        ))
        .args(["--window-size=1200,2000", "--dump-dom"])
        .arg(format!(
            "file://{}",
            html.canonicalize().expect("path").display()
        ))
        .output()
        .expect("chromium runs");
    assert!(o.status.success(), "chromium --dump-dom failed");
    let dom = String::from_utf8_lossy(&o.stdout);
    let i = dom.find("<pre id=\"result\">").expect("result element") + 17;
    let j = dom[i..].find("</pre>").expect("end of result");
    let raw = dom[i..i + j]
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&");
    let res: Vec<serde_json::Value> = serde_json::from_str(&raw).expect("the script's JSON");
    assert_eq!(res.len(), figs.len(), "not every figure was measured");
    let f64_of = |v: &serde_json::Value| v.as_f64().expect("number");
    for r in &res {
        let name = r["name"].as_str().expect("name");
        // 252 pt = 3.5 in = 336 CSS px: one column, and no text below 8 pt there.
        assert!((f64_of(&r["width_px"]) - 336.0).abs() < 0.5, "{name}: {r}");
        assert!(f64_of(&r["min_pt"]) >= 7.99, "{name}: text below 8 pt: {r}");
        let legend = r["legend"].as_array().expect("legend");
        let (left, right) = (f64_of(&r["left"]), f64_of(&r["right"]));
        for (a, e) in legend.iter().enumerate() {
            let b: Vec<f64> = e["box"]
                .as_array()
                .expect("box")
                .iter()
                .map(f64_of)
                .collect();
            assert!(
                b[0] >= left - 0.5 && b[2] <= right + 0.5,
                "{name}: legend entry outside: {e}"
            );
            for o in legend.iter().skip(a + 1) {
                let c: Vec<f64> = o["box"]
                    .as_array()
                    .expect("box")
                    .iter()
                    .map(f64_of)
                    .collect();
                let apart = b[2] <= c[0] || c[2] <= b[0] || b[3] <= c[1] || c[3] <= b[1];
                assert!(apart, "{name}: legend entries overlap: {e} {o}");
            }
            let (kind, glyph) = (e["kind"].as_str(), e["glyph"].as_str());
            match kind {
                Some("area") => {
                    assert_eq!(glyph, Some("rect"), "{name}: {e}");
                    assert!(
                        (f64_of(&e["gw"]) - f64_of(&e["gh"])).abs() < 1.0,
                        "{name}: not a square: {e}"
                    );
                }
                Some("line") => assert_eq!(glyph, Some("line"), "{name}: {e}"),
                Some("marker") => assert!(
                    matches!(glyph, Some("rect" | "circle" | "path")),
                    "{name}: {e}"
                ),
                _ => panic!("{name}: legend item without a kind: {e}"),
            }
        }
        let texts: Vec<&str> = legend.iter().filter_map(|e| e["text"].as_str()).collect();
        if name.starts_with("fig1_") {
            assert_eq!(
                texts,
                ["RACO-Base", "RACO (full)", "20–35 m band"],
                "{name}"
            );
            let y = r["yticks"].as_array().expect("yticks");
            assert!(y.len() >= 2, "{name}: too few y ticks: {r}");
            let vals: Vec<f64> = y
                .iter()
                .map(|t| t["text"].as_str().expect("text").parse().expect("a number"))
                .collect();
            assert_eq!(vals[0], 0.0, "{name}: the y-axis starts at 0");
            for w in y.windows(2) {
                let (a, b) = (&w[0], &w[1]);
                let va: f64 = a["text"].as_str().expect("t").parse().expect("n");
                let vb: f64 = b["text"].as_str().expect("t").parse().expect("n");
                assert!(
                    vb > va && f64_of(&b["y"]) < f64_of(&a["y"]),
                    "{name}: y ticks out of order: {r}"
                );
            }
            assert_eq!(
                r["grid"].as_u64(),
                Some(y.len() as u64),
                "{name}: a grid line per tick"
            );
            let x: Vec<&str> = r["xticks"]
                .as_array()
                .expect("x")
                .iter()
                .filter_map(|t| t["text"].as_str())
                .collect();
            assert_eq!(x, ["0", "20", "40", "60", "80", "≥100"], "{name}");
        } else {
            assert_eq!(texts.len(), 13, "{name}: {texts:?}");
            for want in [
                "target footprint",
                "hard distractor",
                "RACO anchor",
                "inspection zone",
                "base flight",
                "RACO flight",
                "coarse goal g0",
                "corrected goal",
                "handoff",
                "stop, base",
                "stop, RACO",
            ] {
                assert!(
                    texts.contains(&want),
                    "{name}: legend lacks {want}: {texts:?}"
                );
            }
            assert_eq!(r["scale_bar"].as_u64(), Some(1), "{name}: no scale bar");
            assert_eq!(r["north"].as_u64(), Some(1), "{name}: no north arrow");
            assert_eq!(
                r["markers"].as_array().map(Vec::len),
                Some(6),
                "{name}: markers: {r}"
            );
        }
    }
}
