//! Online evaluation of test_unseen at paper scale (`--scale 1`: 5,281 episodes) with all
//! models, and where the time goes.
//!
//! `cargo bench -p raco-runtime --bench online_eval` (or `make bench`). Environment:
//! `BENCH_SCALE` (default 1), `BENCH_REPEATS` (default 5; medians), `BENCH_BUNDLE` (default
//! `models/embedded`), `BENCH_JSON=FILE` (every run, min/median/max, as JSON; `make bench`
//! reads it). Phases, each over the whole split on all cores:
//! - backbone: the simulated backbone's coarse goal and Stage-2 decision alone;
//! - runtime without models: backbone + executor + every feature group (variant base);
//! - full: the same with all five ONNX models evaluated and acting (variant full).
//!
//! Features + executor ≈ (runtime without models − backbone); ONNX ≈ (full − runtime without
//! models). Figures are ratios of runs in this same process. Every timed run flies with a
//! simulator built for it before its clock starts: an instance keeps the Stage-2 plans it made
//! (a second flight from a handoff reads them), so a run after another with the same instance
//! would time flights without their planning.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use lguvi_core::loader::{LoadOptions, load_dataset};
use lguvi_core::model::Split;
use lguvi_core::synth::{SynthConfig, generate};
use raco_runtime::eval::{Perturbation, run_split, runtime_scenes};
use raco_runtime::runner::{LoadedModels, RunOptions, Variant};
use raco_runtime::view::{RuntimeEpisode, load_appearance, scene_views};
use raco_runtime::world::{SimulatedBackbone, load_world_files};
use rayon::prelude::*;

fn median(v: &[Duration]) -> Duration {
    let mut v = v.to_vec();
    v.sort();
    v[v.len() / 2]
}

/// Every run in seconds, with min, median and max.
fn spread(v: &[Duration]) -> serde_json::Value {
    let mut s: Vec<f64> = v.iter().map(Duration::as_secs_f64).collect();
    let runs = s.clone();
    s.sort_by(f64::total_cmp);
    serde_json::json!({
        "runs_s": runs,
        "min_s": s[0],
        "median_s": s[s.len() / 2],
        "max_s": s[s.len() - 1],
    })
}

fn main() -> Result<(), String> {
    let scale: f64 = std::env::var("BENCH_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    let repeats: usize = std::env::var("BENCH_REPEATS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5)
        .max(1);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let bundle = std::env::var("BENCH_BUNDLE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root.join("models/embedded"));
    let t = Instant::now();
    let src = generate(&SynthConfig { seed: 0, scale }).map_err(|e| e.to_string())?;
    let ds = load_dataset(&src, &LoadOptions::default()).map_err(|e| e.to_string())?;
    let app = load_appearance(&src).map_err(|e| e.to_string())?;
    let views = scene_views(&ds, app.as_ref());
    let maps = runtime_scenes(&views, &Perturbation::default());
    let world_files = load_world_files(&src).map_err(|e| e.to_string())?;
    // A fresh simulator for every timed run (the module doc says why).
    let fresh = || SimulatedBackbone::new(&ds, world_files.clone(), 0);
    let models = LoadedModels::open(&bundle, lguvi_core::synth::APPEARANCE_DIM, true)
        .map_err(|e| e.to_string())?;
    let split = Split::TestUnseen;
    let eps = &ds.splits[&split].episodes;
    println!(
        "online eval bench: test_unseen, {} episodes (scale {scale}), {} threads, bundle {}; setup {:.2} s",
        eps.len(),
        rayon::current_num_threads(),
        bundle.display(),
        t.elapsed().as_secs_f64()
    );
    let time =
        |f: &dyn Fn(&SimulatedBackbone) -> Result<(), String>| -> Result<Vec<Duration>, String> {
            let mut v = Vec::new();
            for _ in 0..repeats {
                let sim = fresh();
                let t = Instant::now();
                f(&sim)?;
                v.push(t.elapsed());
            }
            Ok(v)
        };
    let backbone_runs = time(&|sim| {
        eps.par_iter().try_for_each(|e| {
            let ep = RuntimeEpisode::from_episode(e);
            let v = &views[&e.id.map_name];
            let (_, g) = sim.coarse(&ep, v).map_err(|e| e.to_string())?;
            sim.stage2_plan(&ep, v, g, 0.0).map_err(|e| e.to_string())?;
            Ok(())
        })
    })?;
    let run =
        |sim: &SimulatedBackbone, variant: Variant, with_models: bool| -> Result<(), String> {
            let m = models.models();
            run_split(
                &ds,
                split,
                &views,
                &maps,
                sim,
                with_models.then_some(&m),
                &RunOptions {
                    variant,
                    log_features: false,
                    chunk: raco_runtime::eval::DEFAULT_CHUNK,
                },
                &|| {},
            )
            .map(|_| ())
            .map_err(|e| e.to_string())
        };
    let plain_runs = time(&|sim| run(sim, Variant::Base, false))?;
    let full_runs = time(&|sim| run(sim, Variant::Full, true))?;
    let (backbone, plain, full) = (
        median(&backbone_runs),
        median(&plain_runs),
        median(&full_runs),
    );
    let n = eps.len() as f64;
    if let Ok(path) = std::env::var("BENCH_JSON") {
        let report = serde_json::json!({
            "split": "test_unseen",
            "episodes": eps.len(),
            "scale": scale,
            "threads": rayon::current_num_threads(),
            "repeats": repeats,
            "backbone": spread(&backbone_runs),
            "runtime_without_models": spread(&plain_runs),
            "full": spread(&full_runs),
            "full_episodes_per_s": n / full.as_secs_f64().max(1e-12),
        });
        let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
        std::fs::write(&path, text + "\n").map_err(|e| format!("{path}: {e}"))?;
    }
    let per = |d: Duration| d.as_secs_f64() * 1e6 / n;
    println!(
        "{:<38} {:>9} {:>12} {:>9}",
        "phase", "total s", "µs/episode", "share"
    );
    let rows = [
        ("backbone (coarse goal + Stage 2)", backbone),
        ("executor + features", plain.saturating_sub(backbone)),
        ("ONNX models (5) + corrections", full.saturating_sub(plain)),
    ];
    for (name, d) in rows {
        println!(
            "{name:<38} {:>9.3} {:>12.1} {:>8.1}%",
            d.as_secs_f64(),
            per(d),
            100.0 * d.as_secs_f64() / full.as_secs_f64().max(1e-12)
        );
    }
    println!(
        "{:<38} {:>9.3} {:>12.1}  ({:.0} episodes/s; runtime without models {:.3} s = {:.2}x of full)",
        "full RACO online eval",
        full.as_secs_f64(),
        per(full),
        n / full.as_secs_f64().max(1e-12),
        plain.as_secs_f64(),
        plain.as_secs_f64() / full.as_secs_f64().max(1e-12)
    );
    Ok(())
}
