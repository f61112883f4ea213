//! Build + score of all four splits of the `--scale 1` embedded dataset (32,326 episodes),
//! against the plain-Python reference (`tests/python/lguvi_reference.py`, numpy + shapely) run on
//! the same files in the same command.
//!
//! `cargo bench -p lguvi-core --bench build_score` (or `make bench`). Environment:
//! `BENCH_SCALE` (default 1), `BENCH_REPEATS` (default 5; the median is reported),
//! `BENCH_PYTHON` (default `python3`), `BENCH_SKIP_REFERENCE=1` to time Rust alone,
//! `BENCH_JSON=FILE` to write every run's time (and min/median/max) as JSON (`make bench` reads
//! it: python/tools/bench_report.py), `BENCH_NO_VISIBLE=1` to leave the Visible diagnostic out of
//! the score phase (the Python reference does not compute it; off by default, and the header line
//! then says so).
//! Timings are wall-clock medians; the ratio is what to compare across machines. Each repeat runs
//! the Rust pass and then the reference, so that a slow drift of the machine's speed falls on
//! both alike; the JSON also gives each repeat's own ratio (`paired_reference_over_*`: median,
//! min, max).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use lguvi_core::lguvi::{BuildConfig, PreparedScenes, build_split};
use lguvi_core::loader::{LoadOptions, load_dataset};
use lguvi_core::metrics::{Association, Profile, score_episode, stop_visible};
use lguvi_core::model::{Dataset, Split};
use lguvi_core::perception::PerceptionScene;
use lguvi_core::source::DirSource;
use lguvi_core::synth::{SynthConfig, write_to_dir};
use lguvi_core::trajectories::teacher;
use rayon::prelude::*;

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

/// Min, median (the upper of two middle values) and max of a non-empty list.
fn min_median_max(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    (s[0], s[s.len() / 2], s[s.len() - 1])
}

/// Every run in seconds, with min, median and max.
fn spread(v: &[Duration]) -> serde_json::Value {
    let runs: Vec<f64> = v.iter().map(Duration::as_secs_f64).collect();
    let (min, median, max) = min_median_max(&runs);
    serde_json::json!({
        "runs_s": runs,
        "min_s": min,
        "median_s": median,
        "max_s": max,
    })
}

/// Phase times of one pass over every split.
#[derive(Default, Clone, Copy)]
struct Phases {
    prepare: Duration,
    /// The perception model of every map (once per pass, as `score_split` builds it per run).
    perception: Duration,
    build: Duration,
    trajectories: Duration,
    score: Duration,
}

impl Phases {
    fn total(&self) -> Duration {
        self.prepare + self.perception + self.build + self.trajectories + self.score
    }
}

/// LG-UVI records for every split, then teacher metrics for every episode (no bootstrap), Visible
/// and VISR included.
fn build_and_score(ds: &Dataset, visible: bool) -> (usize, Phases) {
    let mut ph = Phases::default();
    let t = Instant::now();
    let scenes = PreparedScenes::new(ds);
    ph.prepare = t.elapsed();
    let t = Instant::now();
    let maps: Vec<(&String, &lguvi_core::model::Scene)> = ds.scenes.iter().collect();
    let perception: std::collections::BTreeMap<&str, PerceptionScene> = maps
        .par_iter()
        .map(|(m, s)| (m.as_str(), PerceptionScene::new(s)))
        .collect::<Vec<_>>()
        .into_iter()
        .collect();
    ph.perception = t.elapsed();
    let cfg = BuildConfig::default();
    let mut n = 0;
    for sd in ds.splits.values() {
        let t = Instant::now();
        let recs = build_split(&scenes, &sd.episodes, &cfg, false).expect("builds");
        ph.build += t.elapsed();
        let t = Instant::now();
        let trajs = teacher(&sd.episodes);
        ph.trajectories += t.elapsed();
        let t = Instant::now();
        let m: Vec<_> = recs
            .par_iter()
            .map(|r| {
                let traj = &trajs.by_episode[&r.episode_id];
                let mut m = score_episode(
                    Profile::Hett2d,
                    Association::Claim,
                    r,
                    &scenes.scenes[&r.map_name],
                    traj,
                );
                if visible {
                    m.set_visible(stop_visible(r, &perception[r.map_name.as_str()], traj));
                }
                m
            })
            .collect();
        ph.score += t.elapsed();
        n += m.len();
    }
    (n, ph)
}

/// One pass of the plain-Python reference over the four splits: one process per split, in turn.
fn run_reference(python: &str, dir: &Path) -> Duration {
    let reference =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python/lguvi_reference.py");
    let t = Instant::now();
    for split in Split::ALL {
        let out = dir.join(format!("reference_{split}.json"));
        let status = Command::new(python)
            .arg(&reference)
            .args([
                "--data",
                dir.to_str().expect("utf-8"),
                "--split",
                split.as_str(),
                "--method",
                "teacher",
                "--out",
            ])
            .arg(&out)
            .status()
            .expect("python runs");
        assert!(status.success(), "reference failed on {split}");
    }
    t.elapsed()
}

/// Each repeat's own ratio (the reference's i-th run over the Rust side's i-th), with min,
/// median and max.
fn paired(reference: &[Duration], rust: &[Duration]) -> serde_json::Value {
    let per: Vec<f64> = reference
        .iter()
        .zip(rust)
        .map(|(r, w)| r.as_secs_f64() / w.as_secs_f64())
        .collect();
    let (min, median, max) = min_median_max(&per);
    serde_json::json!({
        "per_round": per,
        "min": min,
        "median": median,
        "max": max,
    })
}

fn main() {
    let scale: f64 = std::env::var("BENCH_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    let repeats: usize = std::env::var("BENCH_REPEATS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5)
        .max(1);
    let python = std::env::var("BENCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let visible = !std::env::var("BENCH_NO_VISIBLE").is_ok_and(|v| v == "1");
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let t = Instant::now();
    write_to_dir(&SynthConfig { seed: 0, scale }, dir).expect("synth");
    eprintln!("synth --scale {scale}: {:.2} s", t.elapsed().as_secs_f64());

    let src = DirSource::new(dir);
    let skip_reference = std::env::var("BENCH_SKIP_REFERENCE").is_ok_and(|v| v == "1");
    let mut parse = Vec::new();
    let mut work = Vec::new();
    let mut reference_runs = Vec::new();
    let mut episodes = 0;
    for _ in 0..repeats {
        let t = Instant::now();
        let ds = load_dataset(&src, &LoadOptions::default()).expect("loads");
        parse.push(t.elapsed());
        let (n, ph) = build_and_score(&ds, visible);
        episodes = n;
        work.push(ph);
        drop(ds);
        if !skip_reference {
            reference_runs.push(run_reference(&python, dir));
        }
    }
    let totals: Vec<Duration> = work.iter().map(Phases::total).collect();
    let with_parse: Vec<Duration> = parse.iter().zip(&totals).map(|(p, w)| *p + *w).collect();
    let mut report = serde_json::json!({
        "scale": scale,
        "episodes": 0,
        "threads": rayon::current_num_threads(),
        "repeats": repeats,
        "visible": visible,
        "parse": spread(&parse),
        "build_score": spread(&totals),
        "parse_build_score": spread(&with_parse),
    });
    let mut sorted = work.clone();
    sorted.sort_by_key(Phases::total);
    let phases = sorted[sorted.len() / 2];
    let (parse, work) = (median(parse), phases.total());
    let eps = episodes as f64 / work.as_secs_f64();
    println!(
        "episodes: {episodes} (4 splits), threads: {}",
        rayon::current_num_threads()
    );
    println!(
        "rust parse (load + validate):        {:>9.3} s",
        parse.as_secs_f64()
    );
    println!(
        "rust build + score (all splits):     {:>9.3} s  ({:.0} episodes/s)",
        work.as_secs_f64(),
        eps
    );
    println!(
        "  of which: prepare scenes {:.3} s, perception scenes {:.3} s, build {:.3} s, teacher trajectories {:.3} s, score ({}) {:.3} s",
        phases.prepare.as_secs_f64(),
        phases.perception.as_secs_f64(),
        phases.build.as_secs_f64(),
        phases.trajectories.as_secs_f64(),
        if visible {
            "Visible included"
        } else {
            "without Visible: BENCH_NO_VISIBLE=1"
        },
        phases.score.as_secs_f64()
    );
    // The median of each pass's sum, which the ratio divides by (not the sum of the two
    // medians above, which can come from different passes).
    let total = median(with_parse.clone());
    println!(
        "rust total (median of each pass):    {:>9.3} s",
        total.as_secs_f64()
    );

    report["episodes"] = episodes.into();
    report["phases_median_s"] = serde_json::json!({
        "prepare": phases.prepare.as_secs_f64(),
        "perception": phases.perception.as_secs_f64(),
        "build": phases.build.as_secs_f64(),
        "trajectories": phases.trajectories.as_secs_f64(),
        "score": phases.score.as_secs_f64(),
    });
    let write_report = |report: &serde_json::Value| {
        if let Ok(path) = std::env::var("BENCH_JSON") {
            let text = serde_json::to_string_pretty(report).expect("serialises");
            std::fs::write(&path, text + "\n").expect("writes BENCH_JSON");
        }
    };
    if skip_reference {
        write_report(&report);
        return;
    }
    report["python_reference"] = spread(&reference_runs);
    report["paired_reference_over_parse_build_score"] = paired(&reference_runs, &with_parse);
    report["paired_reference_over_build_score"] = paired(&reference_runs, &totals);
    let py = median(reference_runs);
    report["ratio_reference_over_parse_build_score"] =
        (py.as_secs_f64() / total.as_secs_f64()).into();
    report["ratio_reference_over_build_score"] = (py.as_secs_f64() / work.as_secs_f64()).into();
    write_report(&report);
    println!(
        "python reference (parse + build + score, 4 processes, median of {repeats}): {:>9.3} s",
        py.as_secs_f64()
    );
    println!(
        "ratio reference / rust total:        {:>9.1}x",
        py.as_secs_f64() / total.as_secs_f64()
    );
    println!(
        "ratio reference / rust build+score:  {:>9.1}x",
        py.as_secs_f64() / work.as_secs_f64()
    );
    for (what, key) in [
        ("total", "paired_reference_over_parse_build_score"),
        ("build+score", "paired_reference_over_build_score"),
    ] {
        let p = &report[key];
        println!(
            "each repeat's own ratio, {what}: median {:.1}x ({:.1} - {:.1})",
            p["median"].as_f64().unwrap_or(f64::NAN),
            p["min"].as_f64().unwrap_or(f64::NAN),
            p["max"].as_f64().unwrap_or(f64::NAN)
        );
    }
}
