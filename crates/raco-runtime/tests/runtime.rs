//! End-to-end properties of the runtime on a small embedded dataset: the leakage boundary
//! (scrambled ground truth, replayed backbone → identical decisions), determinism across thread
//! counts, and the recorded/replayed backbone round trip.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeMap;
use std::path::PathBuf;

mod common;

use lguvi_core::model::{Dataset, EpisodeId, Split};
use lguvi_core::rng::Rng;
use raco_runtime::backbone::{Backbone, Recorder, ReplayBackbone};
use raco_runtime::eval::{Perturbation, run_episodes, run_split, runtime_scenes};
use raco_runtime::runner::{EpisodeRun, LoadedModels, Models, RunOptions, RuntimeScene, Variant};
use raco_runtime::view::SceneView;
use raco_runtime::world::SimulatedBackbone;

struct World {
    ds: Dataset,
    views: BTreeMap<String, SceneView>,
    maps: BTreeMap<String, RuntimeScene>,
    sim: SimulatedBackbone,
    /// The generator's world files (attribute table and seed) the simulator perceives through.
    world_files: Option<(raco_runtime::world::AttributeTable, u64)>,
}

fn world() -> World {
    let common::SmallWorld {
        ds,
        views,
        files: world_files,
    } = common::small_world();
    let maps = runtime_scenes(&views, &Perturbation::default());
    assert!(
        world_files.is_some(),
        "the embedded dataset ships its world files"
    );
    let sim = SimulatedBackbone::new(&ds, world_files.clone(), 3);
    World {
        ds,
        views,
        maps,
        sim,
        world_files,
    }
}

/// The committed bundle for the embedded dataset, when the repository has one.
fn bundle() -> Option<LoadedModels> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/embedded");
    dir.join("manifest.json")
        .is_file()
        .then(|| LoadedModels::open(&dir, lguvi_core::synth::APPEARANCE_DIM, true).unwrap())
}

fn run(
    w: &World,
    ds: &Dataset,
    split: Split,
    b: &dyn Backbone,
    models: Option<&Models<'_>>,
    variant: Variant,
) -> Vec<(EpisodeId, EpisodeRun)> {
    run_split(
        ds,
        split,
        &w.views,
        &w.maps,
        b,
        models,
        &RunOptions::new(variant, false),
        &|| {},
    )
    .unwrap()
}

fn bytes(runs: &[(EpisodeId, EpisodeRun)]) -> Vec<u8> {
    runs.iter()
        .flat_map(|(_, r)| serde_json::to_vec(r).unwrap())
        .collect()
}

/// Every ground-truth field of every episode replaced: target id (another object of the map),
/// target position, markers, teacher flight after the start pose, scores.
fn scramble(ds: &Dataset) -> Dataset {
    let mut out = ds.clone();
    for (split, eps) in out.splits.iter_mut() {
        for e in eps.episodes.iter_mut() {
            let mut rng = Rng::derive(99, &format!("scramble/{split}/{}", e.record_index));
            let scene = &ds.scenes[&e.id.map_name];
            let other = rng.pick(&scene.objects).unwrap();
            e.id.object_id = other.id;
            e.target_position = [rng.range(-500.0, 500.0), rng.range(-500.0, 500.0), 3.0];
            e.marker_positions = vec![[rng.range(-50.0, 50.0), 0.0, 0.0]];
            e.dist_marker_to_target = rng.range(0.0, 30.0);
            e.dist_start_to_target = Some(rng.range(0.0, 900.0));
            e.total_score = rng.f64();
            for p in e.trajectory.iter_mut().skip(1) {
                p.xyz = [rng.range(-300.0, 300.0), rng.range(-300.0, 300.0), 70.0];
            }
        }
    }
    out
}

fn leakage_case(variant: Variant, models: Option<&Models<'_>>) {
    let w = world();
    let split = Split::ValUnseen;
    let rec = Recorder::new(&w.sim);
    let original = run(&w, &w.ds, split, &rec, models, variant);
    assert!(original.len() > 20);
    let replay = ReplayBackbone::new(rec.into_records());
    let scrambled = scramble(&w.ds);
    // The scramble really changes what ground truth says...
    let ids_a: Vec<_> = original.iter().map(|r| r.0.clone()).collect();
    let truth_b = &scrambled.splits[&split].episodes;
    assert!(
        ids_a
            .iter()
            .zip(truth_b)
            .filter(|(a, b)| **a != b.id)
            .count()
            > ids_a.len() / 2
    );
    // ...and the simulated world (which reads it), built on the same world files and seed,
    // behaves differently on it: only the ground truth differs between the two arms...
    let sim_b = SimulatedBackbone::new(&scrambled, w.world_files.clone(), 3);
    let moved = run(&w, &scrambled, split, &sim_b, models, variant);
    assert_ne!(bytes(&original), bytes(&moved));
    // ...but RACO, fed the same backbone outputs, decides and flies byte-identically.
    let replayed = run(&w, &scrambled, split, &replay, models, variant);
    assert_eq!(bytes(&original), bytes(&replayed));
    // Some corrections actually happened, so the identity covers them.
    let triggered = replayed
        .iter()
        .filter(|(_, r)| r.pre.triggered || r.boundary.triggered || r.terminal.applied)
        .count();
    assert!(triggered > 0, "no correction triggered in {variant:?}");
}

/// Only what a real backbone could not know replaced: the target's id (another object of the
/// map) and position. The rest of the episode is untouched.
fn scramble_target(ds: &Dataset) -> Dataset {
    let mut out = ds.clone();
    for (split, eps) in out.splits.iter_mut() {
        for e in eps.episodes.iter_mut() {
            let mut rng = Rng::derive(77, &format!("scramble-target/{split}/{}", e.record_index));
            let scene = &ds.scenes[&e.id.map_name];
            let other = rng.pick(&scene.objects).unwrap();
            e.id.object_id = other.id;
            e.target_position = other.position;
        }
    }
    out
}

/// The target's id and position reach RACO only through the backbone's outputs: a simulator
/// that perceives another target flies differently, and RACO fed those recorded outputs over
/// the *original* ground truth decides and flies exactly as with the scrambled world.
fn target_only_case(variant: Variant, models: Option<&Models<'_>>) {
    let w = world();
    let split = Split::ValUnseen;
    let original = run(&w, &w.ds, split, &w.sim, models, variant);
    let scrambled = scramble_target(&w.ds);
    let sim_b = SimulatedBackbone::new(&scrambled, w.world_files.clone(), 3);
    let rec = Recorder::new(&sim_b);
    let moved = run(&w, &scrambled, split, &rec, models, variant);
    assert_ne!(
        bytes(&original),
        bytes(&moved),
        "the target reaches the backbone"
    );
    let replay = ReplayBackbone::new(rec.into_records());
    let replayed = run(&w, &w.ds, split, &replay, models, variant);
    assert_eq!(bytes(&moved), bytes(&replayed), "and RACO only through it");
}

#[test]
fn the_target_reaches_raco_only_through_the_backbone_heuristic() {
    target_only_case(Variant::NearestTypeGeometryTerminal, None);
}

#[test]
fn the_target_reaches_raco_only_through_the_backbone_full() {
    let m = bundle().expect("models/embedded is part of the repository");
    target_only_case(Variant::Full, Some(&m.models()));
}

#[test]
fn scrambled_ground_truth_gives_identical_decisions_heuristic() {
    leakage_case(Variant::NearestTypeGeometryTerminal, None);
}

#[test]
fn scrambled_ground_truth_gives_identical_decisions_full() {
    let Some(m) = bundle() else {
        panic!("models/embedded is missing: the committed bundle is part of the repository");
    };
    leakage_case(Variant::Full, Some(&m.models()));
}

/// The confirmation stage reads the runtime map and RACO's own flight only: scrambled ground
/// truth gives the same confirmations, re-approaches and claims (issue 16).
#[test]
fn scrambled_ground_truth_gives_identical_decisions_full_confirm() {
    let Some(m) = bundle() else {
        panic!("models/embedded is missing: the committed bundle is part of the repository");
    };
    assert!(
        m.present().iter().any(|n| n == "confirm"),
        "models/embedded has the confirmation verifier"
    );
    leakage_case(Variant::FullConfirm, Some(&m.models()));
}

#[test]
fn the_target_reaches_raco_only_through_the_backbone_full_confirm() {
    let Some(m) = bundle() else {
        panic!("models/embedded is missing: the committed bundle is part of the repository");
    };
    target_only_case(Variant::FullConfirm, Some(&m.models()));
}

#[test]
fn same_bytes_at_any_thread_count() {
    let w = world();
    let m = bundle();
    let models = m.as_ref().map(LoadedModels::models);
    for variant in [
        Variant::Base,
        Variant::NearestTypeGeometryTerminal,
        Variant::Full,
        Variant::FullConfirm,
    ] {
        let models = if variant.needs_models() {
            models.as_ref()
        } else {
            None
        };
        if variant.needs_models() && models.is_none() {
            continue;
        }
        let at = |n: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
                .install(|| {
                    // A fresh simulator each time: an instance keeps its Stage-2 plans, and a
                    // later run would read them instead of planning at this thread count.
                    let sim = SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3);
                    bytes(&run(&w, &w.ds, Split::TestUnseen, &sim, models, variant))
                })
        };
        let one = at(1);
        assert_eq!(one, at(2), "{variant:?}");
        assert_eq!(one, at(8), "{variant:?}");
    }
}

/// A full flight whose handoff is the base flight's (nothing corrected before Stage 2) reads
/// the plan the base flight made from the simulator's memo, and flies the same bytes as a
/// simulator that never flew base; a new parameter set starts with no plans.
#[test]
fn a_memoised_stage2_plan_flies_as_a_fresh_one() {
    use raco_runtime::world::SimParams;
    let w = world();
    let m = bundle().expect("models/embedded is part of the repository");
    let models = m.models();
    let split = Split::TestUnseen;
    let n = w.ds.splits[&split].episodes.len();
    let full =
        |sim: &SimulatedBackbone| bytes(&run(&w, &w.ds, split, sim, Some(&models), Variant::Full));
    let fresh = SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3);
    let full_fresh = full(&fresh);
    let held_full = fresh.plans_held();
    let sim = SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3);
    let _ = run(&w, &w.ds, split, &sim, None, Variant::Base);
    let held_base = sim.plans_held();
    assert!(
        n > 10 && held_base > n / 2,
        "{held_base} plans for {n} episodes"
    );
    assert_eq!(full(&sim), full_fresh);
    // The full flights added only the handoffs the corrections moved.
    let held_both = sim.plans_held();
    assert!(
        held_both > held_base && held_both < held_base + held_full,
        "base {held_base}, full alone {held_full}, both {held_both}"
    );
    let sim = sim.with_params(SimParams::default(), "another file".into());
    assert_eq!(sim.plans_held(), 0);
}

/// A chunk's episodes run in lock step, each model called once per phase for all of them (the
/// selector once per group of equally many anchors): the runs, feature rows included, are the
/// same bytes at any chunk size and thread count. Over the clean maps nearly every anchor set
/// has 32 anchors (one selector call per chunk for those); over maps thinned to a tenth they
/// have many sizes, most not a multiple of 16, so a chunk mixes shared and single calls.
#[test]
fn same_bytes_at_any_chunk_size_and_thread_count() {
    let w = world();
    let Some(m) = bundle() else {
        return;
    };
    let models = m.models();
    let thinned = runtime_scenes(&w.views, &Perturbation::parse("delete=0.9", 1).unwrap());
    for (what, maps, variant) in [
        ("clean", &w.maps, Variant::Full),
        ("thinned", &thinned, Variant::Full),
        ("clean", &w.maps, Variant::FullConfirm),
    ] {
        let run_at = |chunk: usize, threads: usize| {
            let opts = RunOptions {
                chunk,
                ..RunOptions::new(variant, true)
            };
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let split = Split::TestUnseen;
                    // A fresh simulator for each run, as above.
                    let sim = SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3);
                    run_split(
                        &w.ds,
                        split,
                        &w.views,
                        maps,
                        &sim,
                        Some(&models),
                        &opts,
                        &|| {},
                    )
                    .unwrap()
                })
        };
        let text = |runs: &[(EpisodeId, EpisodeRun)]| -> String {
            runs.iter()
                .map(|(id, r)| {
                    format!(
                        "{id} {} {:?}\n",
                        serde_json::to_string(r).unwrap(),
                        r.features
                    )
                })
                .collect()
        };
        let one = run_at(1, 1);
        let sizes: std::collections::BTreeSet<usize> = one
            .iter()
            .map(|(_, r)| r.features.as_ref().unwrap().anchor_ids.len())
            .collect();
        if what == "clean" {
            // 32 anchors where the map has that many objects (a small map has fewer).
            assert!(sizes.contains(&32), "{what}: anchor-set sizes {sizes:?}");
        } else {
            assert!(
                sizes.len() > 3 && sizes.iter().any(|k| k % 16 != 0),
                "{what}: anchor-set sizes {sizes:?}"
            );
        }
        let reference = text(&one);
        for chunk in [1, 7, 64] {
            for threads in [1, 2] {
                let got = text(&run_at(chunk, threads));
                assert!(
                    got == reference,
                    "{what}: chunk {chunk}, {threads} threads differ from one episode at a time"
                );
            }
        }
    }
}

/// Base and a variant flown in one pass (`run_episodes_with_base`: each episode opened once,
/// both flights from that opening) give the bytes of the two passes, feature rows included,
/// at any chunk size and thread count: a variant that draws its anchors without the type
/// filter, the confirmation variant, maps thinned to a tenth, and the learned backbone (which
/// asks for a chunk's coarse goals at once). A recorder as the variant's backbone records what
/// it records in a run of the variant alone.
#[test]
fn base_and_a_variant_in_one_pass_give_the_bytes_of_two_passes() {
    use raco_runtime::eval::run_episodes_with_base;
    let w = world();
    let Some(m) = bundle() else {
        return;
    };
    let models = m.models();
    let thinned = runtime_scenes(&w.views, &Perturbation::parse("delete=0.9", 1).unwrap());
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/learned-hett");
    let learned = raco_runtime::learned::LearnedBackbone::open(&dir, 0)
        .expect("models/learned-hett is part of the repository")
        .without_memo();
    let text = |runs: &[(EpisodeId, EpisodeRun)]| -> String {
        runs.iter()
            .map(|(id, r)| {
                let (f, r) = (&r.features, serde_json::to_string(r).unwrap());
                format!("{id} {r} {f:?}\n")
            })
            .collect()
    };
    let split = Split::TestUnseen;
    let eps = &w.ds.splits[&split].episodes;
    for (what, maps, variant, learned_backbone) in [
        ("clean", &w.maps, Variant::Full, false),
        ("clean", &w.maps, Variant::FullNoTypeFilter, false),
        ("clean", &w.maps, Variant::FullConfirm, false),
        ("thinned", &thinned, Variant::Full, false),
        (
            "learned",
            &w.maps,
            Variant::NearestTypeGeometryTerminal,
            true,
        ),
    ] {
        let fresh = || SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3);
        let models = (!learned_backbone).then_some(&models);
        let log = !learned_backbone;
        // The variant keeps its feature rows (with the bundle); RACO-Base is a result run.
        let opts = |variant, chunk| RunOptions {
            chunk,
            ..RunOptions::new(variant, log && variant != Variant::Base)
        };
        let two_passes = {
            let sim = fresh();
            let b: &dyn Backbone = if learned_backbone { &learned } else { &sim };
            let rec = Recorder::new(b);
            let base = run_episodes(
                eps,
                &w.views,
                maps,
                b,
                None,
                &opts(Variant::Base, 64),
                &|| {},
            );
            let runs = run_episodes(
                eps,
                &w.views,
                maps,
                &rec,
                models,
                &opts(variant, 64),
                &|| {},
            );
            (
                text(&base.unwrap()),
                text(&runs.unwrap()),
                rec.into_records(),
            )
        };
        assert!(!two_passes.0.is_empty() && two_passes.0 != two_passes.1);
        for chunk in [1, 7, 64] {
            for threads in [1, 2] {
                let one_pass = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| {
                        let sim = fresh();
                        let b: &dyn Backbone = if learned_backbone { &learned } else { &sim };
                        let rec = Recorder::new(b);
                        let ticks = std::sync::atomic::AtomicUsize::new(0);
                        let tick = || {
                            ticks.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        };
                        let (base, runs) = run_episodes_with_base(
                            eps,
                            &w.views,
                            maps,
                            b,
                            &rec,
                            models,
                            &opts(variant, chunk),
                            &tick,
                        )
                        .unwrap();
                        assert_eq!(ticks.into_inner(), eps.len(), "one tick an episode");
                        (text(&base), text(&runs), rec.into_records())
                    });
                let at = format!("{what} {variant:?}: chunk {chunk}, {threads} threads");
                assert!(one_pass.0 == two_passes.0, "{at}: base differs");
                assert!(one_pass.1 == two_passes.1, "{at}: variant differs");
                assert_eq!(one_pass.2, two_passes.2, "{at}: records differ");
            }
        }
    }
}

/// An error in one pass is the first base error in episode order, whichever worker meets
/// which first: a replay that lacks two episodes' records fails on the earlier of the two at
/// every thread count and chunk size, with the message a base run of that episode alone gives.
#[test]
fn one_pass_tells_the_first_base_error_in_episode_order() {
    use raco_runtime::eval::run_episodes_with_base;
    let w = world();
    let split = Split::TestUnseen;
    let eps = &w.ds.splits[&split].episodes;
    let rec = Recorder::new(&w.sim);
    run(&w, &w.ds, split, &rec, None, Variant::Base);
    let (early, late) = (eps.len() / 4, eps.len() * 3 / 4);
    let gone = |i: usize| episode_key(&eps[i]);
    let (early_key, late_key) = (gone(early), gone(late));
    let replay = ReplayBackbone::new(
        rec.into_records()
            .into_iter()
            .filter(|r| r.key != early_key && r.key != late_key),
    );
    let alone = run_episodes(
        &eps[early..=early],
        &w.views,
        &w.maps,
        &replay,
        None,
        &RunOptions::new(Variant::Base, false),
        &|| {},
    )
    .unwrap_err()
    .to_string();
    assert!(alone.contains(&early_key), "{alone}");
    for chunk in [1, 7, 64] {
        for threads in [1, 2] {
            let e = error_on(threads, || {
                run_episodes_with_base(
                    eps,
                    &w.views,
                    &w.maps,
                    &replay,
                    &replay,
                    None,
                    &nearest_type(chunk),
                    &|| {},
                )
            });
            assert_eq!(e, alone, "chunk {chunk}, {threads} threads");
        }
    }
}

/// The key the runtime reads an episode by (what errors name).
fn episode_key(e: &lguvi_core::model::Episode) -> String {
    raco_runtime::RuntimeEpisode::from_episode(e)
        .key()
        .to_string()
}

/// The error `f` ends with on a rayon pool of its own with `threads` threads, as its message.
fn error_on<T: Send + std::fmt::Debug, E: Send + std::fmt::Display>(
    threads: usize,
    f: impl FnOnce() -> Result<T, E> + Send,
) -> String {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
        .unwrap_err()
        .to_string()
}

/// Nearest-type (a variant with no models), `chunk` episodes a chunk.
fn nearest_type(chunk: usize) -> RunOptions {
    RunOptions {
        chunk,
        ..RunOptions::new(Variant::NearestType, false)
    }
}

/// The simulated backbone, but failing the coarse goal of one episode (an opening error, so
/// the base's) and Stage 2 of others when flown as the variant's backbone (`variant` true):
/// a variant error that base never meets. It counts its coarse-goal calls.
struct Failing<'a> {
    inner: &'a SimulatedBackbone,
    variant: bool,
    coarse: Option<String>,
    stage2: Vec<String>,
    calls: std::sync::atomic::AtomicUsize,
}

impl Backbone for Failing<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn identity(&self) -> raco_runtime::backbone::BackboneIdentity {
        self.inner.identity()
    }
    fn coarse_goal(
        &self,
        ep: &raco_runtime::RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<raco_runtime::backbone::CoarseOutput, raco_runtime::backbone::BackboneError> {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if self.coarse.as_deref() == Some(ep.key()) {
            return Err(self.fail("coarse goal", ep));
        }
        self.inner.coarse_goal(ep, scene)
    }
    fn stage2_action(
        &self,
        ep: &raco_runtime::RuntimeEpisode,
        scene: &SceneView,
        ctx: &raco_runtime::backbone::Stage2Context<'_>,
    ) -> Result<raco_runtime::backbone::Stage2Action, raco_runtime::backbone::BackboneError> {
        if self.variant && self.stage2.iter().any(|k| k == ep.key()) {
            return Err(self.fail("stage 2", ep));
        }
        self.inner.stage2_action(ep, scene, ctx)
    }
    fn text_feature(&self, ep: &raco_runtime::RuntimeEpisode) -> Option<Vec<f32>> {
        self.inner.text_feature(ep)
    }
}

impl Failing<'_> {
    fn fail(
        &self,
        what: &str,
        ep: &raco_runtime::RuntimeEpisode,
    ) -> raco_runtime::backbone::BackboneError {
        raco_runtime::backbone::BackboneError {
            backbone: "failing".to_string(),
            message: format!("{what} of {} refused", ep.key()),
        }
    }
}

/// The variant's errors in one pass: the first in episode order is told, a base error anywhere
/// comes before any of them, and once one is known the chunks after it are not flown (counted
/// on one thread, where the chunks go in order).
#[test]
fn one_pass_tells_a_variant_error_after_any_base_error() {
    use raco_runtime::eval::run_episodes_with_base;
    let w = world();
    let split = Split::TestUnseen;
    let eps = &w.ds.splits[&split].episodes;
    let key = |i: usize| episode_key(&eps[i]);
    let (early, late) = (eps.len() / 4, eps.len() * 3 / 4);
    let failing = |variant: bool, coarse: Option<String>| Failing {
        inner: &w.sim,
        variant,
        coarse,
        stage2: vec![key(early), key(late)],
        calls: Default::default(),
    };
    let fly = |chunk: usize, threads: usize, base: &Failing<'_>, variant: &Failing<'_>| {
        error_on(threads, || {
            run_episodes_with_base(
                eps,
                &w.views,
                &w.maps,
                base,
                variant,
                None,
                &nearest_type(chunk),
                &|| {},
            )
        })
    };
    for chunk in [1, 7, 64] {
        for threads in [1, 2] {
            let at = format!("chunk {chunk}, {threads} threads");
            // Stage 2 fails in the variant's flights only: the earlier episode's error.
            let e = fly(chunk, threads, &failing(false, None), &failing(true, None));
            assert_eq!(
                e,
                format!("backbone failing: stage 2 of {} refused", key(early)),
                "{at}"
            );
            // A base error later in the split comes first.
            let e = fly(
                chunk,
                threads,
                &failing(false, None),
                &failing(true, Some(key(late))),
            );
            assert_eq!(
                e,
                format!("backbone failing: coarse goal of {} refused", key(late)),
                "{at}"
            );
        }
    }
    // On one thread at one episode a chunk, nothing after the first base error is opened.
    let variant = failing(true, Some(key(early)));
    fly(1, 1, &failing(false, None), &variant);
    assert_eq!(variant.calls.into_inner(), early + 1);
}

/// One variant's run tells the first failing chunk's error in episode order at any chunk size
/// and thread count (rayon's collect told whichever it met first), and on one thread nothing
/// after that chunk is opened.
#[test]
fn a_run_tells_the_first_error_in_episode_order() {
    let w = world();
    let split = Split::TestUnseen;
    let eps = &w.ds.splits[&split].episodes;
    let key = |i: usize| episode_key(&eps[i]);
    let (early, late) = (eps.len() / 4, eps.len() * 3 / 4);
    let failing = || Failing {
        inner: &w.sim,
        variant: true,
        coarse: Some(key(late)),
        stage2: vec![key(early)],
        calls: Default::default(),
    };
    let fly = |chunk: usize, threads: usize, backbone: &Failing<'_>| {
        error_on(threads, || {
            run_episodes(
                eps,
                &w.views,
                &w.maps,
                backbone,
                None,
                &nearest_type(chunk),
                &|| {},
            )
        })
    };
    // The later episode fails at its opening, the earlier one in Stage 2: the earlier is told,
    // whichever a worker meets first.
    let want = format!("backbone failing: stage 2 of {} refused", key(early));
    for chunk in [1, 7, 64] {
        for threads in [1, 2, 4] {
            for _ in 0..3 {
                let e = fly(chunk, threads, &failing());
                assert_eq!(e, want, "chunk {chunk}, {threads} threads");
            }
        }
    }
    let backbone = failing();
    fly(1, 1, &backbone);
    assert_eq!(backbone.calls.into_inner(), early + 1);
}

#[test]
fn replay_round_trips_through_jsonl() {
    let w = world();
    let rec = Recorder::new(&w.sim);
    let a = run(&w, &w.ds, Split::ValSeen, &rec, None, Variant::Base);
    let records = rec.into_records();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bb.jsonl");
    let id = w.sim.identity();
    std::fs::write(&p, ReplayBackbone::to_jsonl(Some(&id), &records).unwrap()).unwrap();
    let replay = ReplayBackbone::from_jsonl(&p).unwrap();
    let b = run(&w, &w.ds, Split::ValSeen, &replay, None, Variant::Base);
    assert_eq!(bytes(&a), bytes(&b));
    // The header names the recorded backbone: the replay is that backbone for a bundle.
    assert_eq!(replay.identity(), id);
    assert!(replay.identity().same_backbone(&w.sim.identity()));
    // Without the header the recording is anonymous, identified by its own bytes.
    std::fs::write(&p, ReplayBackbone::to_jsonl(None, &records).unwrap()).unwrap();
    let anon = ReplayBackbone::from_jsonl(&p).unwrap();
    assert_eq!(anon.identity().kind, "replay");
    assert!(!anon.identity().same_backbone(&id));
    std::fs::write(&p, "{\"recorded_backbone\": {\"kind\": \"x\"}}\n").unwrap();
    let e = ReplayBackbone::from_jsonl(&p).unwrap_err().to_string();
    assert!(
        e.contains("line 1") && e.contains("bad replay header"),
        "{e}"
    );
    std::fs::write(&p, "{\"key\": 3}\n").unwrap();
    let e = ReplayBackbone::from_jsonl(&p).unwrap_err().to_string();
    assert!(e.contains("line 1") && e.contains("bb.jsonl"), "{e}");
}

#[test]
fn perturbations_change_only_the_runtime_map() {
    let w = world();
    let v = &w.views.values().next().unwrap();
    let p = Perturbation::parse("delete=0.3,position=5,category=0.2", 1).unwrap();
    let a = p.apply(v);
    assert_eq!(a, p.apply(v), "seeded");
    let n = v.objects.len() as f64;
    assert!((a.objects.len() as f64) < n * 0.9 && (a.objects.len() as f64) > n * 0.5);
    assert!(Perturbation::parse("delete=2", 0).is_err());
    assert!(Perturbation::parse("size=2", 0).is_err());
    assert!(Perturbation::parse("none", 0).unwrap().is_none());
}

#[test]
fn a_misspelt_threshold_is_refused() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/embedded");
    let dir = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.path().join(p.file_name().unwrap())).unwrap();
    }
    let m = dir.path().join("manifest.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&m).unwrap()).unwrap();
    v["thresholds"]["pre_gte"] = serde_json::json!(0.35);
    std::fs::write(&m, serde_json::to_vec(&v).unwrap()).unwrap();
    let e = match LoadedModels::open(dir.path(), lguvi_core::synth::APPEARANCE_DIM, true) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a bundle with an unknown threshold loaded"),
    };
    assert!(
        e.contains("`pre_gte`") && e.contains("manifest.json"),
        "{e}"
    );
}

#[test]
fn a_text_feature_of_the_wrong_length_is_an_error() {
    let w = world();
    let rec = Recorder::new(&w.sim);
    run(&w, &w.ds, Split::ValSeen, &rec, None, Variant::Base);
    let mut records = rec.into_records();
    records[0].text_feature = Some(vec![0.0; 3]);
    let replay = ReplayBackbone::new(records);
    let e = run_split(
        &w.ds,
        Split::ValSeen,
        &w.views,
        &w.maps,
        &replay,
        None,
        &RunOptions::new(Variant::Base, false),
        &|| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("text feature has 3 values"), "{e}");
}

/// The learned backbone reads no ground truth: over the scrambled dataset (every target id,
/// position, marker and teacher flight replaced) it flies, and RACO with it decides,
/// byte-identically; at 1 and 2 threads alike.
#[test]
fn the_learned_backbone_reads_no_ground_truth() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/learned-hett");
    // Without its memo: each run must call the models, not read the first run's outputs.
    let learned = raco_runtime::learned::LearnedBackbone::open(&dir, 0)
        .expect("models/learned-hett is part of the repository")
        .without_memo();
    let w = world();
    let scrambled = scramble(&w.ds);
    let at = |n: usize, ds: &Dataset| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| {
                bytes(&run(
                    &w,
                    ds,
                    Split::ValUnseen,
                    &learned,
                    None,
                    Variant::NearestTypeGeometryTerminal,
                ))
            })
    };
    let original = at(1, &w.ds);
    assert!(!original.is_empty());
    assert_eq!(original, at(2, &w.ds), "thread count changed the flights");
    assert_eq!(
        original,
        at(2, &scrambled),
        "ground truth reached the learned backbone"
    );
}

/// The learned backbone batches a chunk's ONNX calls (one per group of equal token count, no
/// padding): the runs are the same bytes whatever the chunk size, thread count or variant, so a
/// batch gives each episode what a call of its own gives it.
#[test]
fn the_learned_backbone_gives_the_same_bytes_at_any_chunk_size() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/learned-hett");
    // Without its memo: each run must call the models, not read the first run's outputs.
    let learned = raco_runtime::learned::LearnedBackbone::open(&dir, 0)
        .expect("models/learned-hett is part of the repository")
        .without_memo();
    let w = world();
    for variant in [Variant::Base, Variant::NearestTypeGeometryTerminal] {
        let at = |chunk: usize, threads: usize| {
            let opts = RunOptions {
                chunk,
                ..RunOptions::new(variant, false)
            };
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    bytes(
                        &run_split(
                            &w.ds,
                            Split::TestUnseen,
                            &w.views,
                            &w.maps,
                            &learned,
                            None,
                            &opts,
                            &|| {},
                        )
                        .unwrap(),
                    )
                })
        };
        let one = at(1, 1);
        assert!(!one.is_empty());
        assert_eq!(one, at(64, 2), "{variant:?}: chunk 64 differs from chunk 1");
        assert_eq!(one, at(7, 2), "{variant:?}: chunk 7 differs from chunk 1");
    }
}

/// The learned backbone's calls give an episode the same bytes alone and beside others: ONNX
/// Runtime gives a batch of one other last bits than a batch of two or more (the scores and
/// offsets for k ≥ 6 tokens), so a lone episode is run twice in one call. Stage 1
/// on every test_unseen episode, all in one batch (grouped by map) and each alone; Stage 2 at
/// each episode's coarse goal (where many objects are in view), each alone and in a batch that
/// holds it twice, so every group has at least two rows.
#[test]
fn a_lone_episode_gets_the_bytes_it_gets_in_a_batch() {
    use raco_runtime::RuntimeEpisode;
    use raco_runtime::backbone::Stage2Context;
    use raco_runtime::executor::Flight;
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/learned-hett");
    // Without its memo: each run must call the models, not read the first run's outputs.
    let learned = raco_runtime::learned::LearnedBackbone::open(&dir, 0)
        .expect("models/learned-hett is part of the repository")
        .without_memo();
    let w = world();
    let eps: Vec<RuntimeEpisode> = w.ds.splits[&Split::TestUnseen]
        .episodes
        .iter()
        .map(RuntimeEpisode::from_episode)
        .collect();
    let items: Vec<(&RuntimeEpisode, &SceneView)> =
        eps.iter().map(|e| (e, &w.maps[&e.map_name].view)).collect();
    let together = learned.coarse_goal_batch(&items);
    let goals: Vec<[f64; 3]> = items
        .iter()
        .zip(&together)
        .map(|(item, out)| {
            let alone = learned.coarse_goal_batch(std::slice::from_ref(item));
            let (alone, out) = (alone[0].as_ref().unwrap(), out.as_ref().unwrap());
            assert_eq!(
                serde_json::to_vec(alone).unwrap(),
                serde_json::to_vec(out).unwrap(),
                "{}: Stage 1 alone differs from Stage 1 in a batch",
                item.0.key()
            );
            out.coarse_goal
        })
        .collect();
    let flights: Vec<Flight> = items
        .iter()
        .zip(&goals)
        .map(|((e, v), g)| {
            let mut f = Flight::new(e.start_pose, v.flight_z, 40);
            f.displace([g[0], g[1]]);
            f
        })
        .collect();
    let ctx = |i: usize| Stage2Context {
        flight: &flights[i],
        handoff: [goals[i][0], goals[i][1]],
        handoff_yaw: flights[i].yaw_rad,
        coarse_goal: goals[i],
        step: 0,
    };
    let twice: Vec<_> = (0..items.len())
        .flat_map(|i| [i, i])
        .map(|i| (items[i].0, items[i].1, ctx(i)))
        .collect();
    let batched = learned.stage2_action_batch(&twice);
    let mut moves = 0;
    for i in 0..items.len() {
        let alone = learned.stage2_action_batch(&[(items[i].0, items[i].1, ctx(i))]);
        let (alone, inside) = (alone[0].as_ref().unwrap(), batched[2 * i].as_ref().unwrap());
        assert_eq!(
            format!("{alone:?}"),
            format!("{inside:?}"),
            "{}: Stage 2 alone differs from Stage 2 in a batch",
            items[i].0.key()
        );
        moves += usize::from(matches!(
            alone,
            raco_runtime::backbone::Stage2Action::MoveTo(_)
        ));
    }
    // The comparison must cover offsets, which only a move carries.
    assert!(moves > 0, "no Stage-2 move among {} episodes", items.len());
}

/// The learned backbone's memo: a variant flown after the base by one instance (eval's two
/// passes) gets the bytes a fresh instance without a memo gives it, Stage 1 answered from the
/// memo for every episode and Stage 2 for some states; so does the base flown again.
#[test]
fn a_memo_gives_the_bytes_of_a_fresh_backbone() {
    use raco_runtime::learned::LearnedBackbone;
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/learned-hett");
    let open =
        || LearnedBackbone::open(&dir, 0).expect("models/learned-hett is part of the repository");
    let w = world();
    let split = Split::TestUnseen;
    let n = w.ds.splits[&split].episodes.len();
    let variant = Variant::NearestTypeGeometryTerminal;
    let memo = open();
    let base = bytes(&run(&w, &w.ds, split, &memo, None, Variant::Base));
    let after_base = memo.memo_stats();
    assert_eq!(after_base.episodes, n, "one slot per episode");
    assert_eq!((after_base.stage1_hits, after_base.stage2_hits), (0, 0));
    assert!(after_base.stage2_actions > n, "{after_base:?}");
    let flown = bytes(&run(&w, &w.ds, split, &memo, None, variant));
    let after = memo.memo_stats();
    assert_eq!(after.episodes, n, "{after:?}");
    assert_eq!(after.stage1_hits, n, "{after:?}");
    assert!(after.stage2_hits > 0, "{after:?}");
    assert!(
        after.stage2_actions > after_base.stage2_actions,
        "some of the variant's Stage 2 is new: {after:?}"
    );
    let fresh = open().without_memo();
    assert_eq!(
        flown,
        bytes(&run(&w, &w.ds, split, &fresh, None, variant)),
        "the memo changed the variant's flights"
    );
    assert_eq!(
        fresh.memo_stats(),
        Default::default(),
        "an instance without a memo keeps none"
    );
    assert_eq!(
        base,
        bytes(&run(&w, &w.ds, split, &fresh, None, Variant::Base)),
        "the base flown without a memo differs"
    );
    let again = bytes(&run(&w, &w.ds, split, &memo, None, Variant::Base));
    assert_eq!(base, again, "the base flown again from the memo differs");
    let last = memo.memo_stats();
    assert_eq!(
        last.stage2_actions, after.stage2_actions,
        "nothing new: {last:?}"
    );
    assert_eq!(last.stage1_hits, 2 * n, "{last:?}");
}

/// The simulator behind a batching interface that counts its batch calls.
struct Batching<'a> {
    inner: &'a SimulatedBackbone,
    batch_calls: std::sync::atomic::AtomicUsize,
}

impl Backbone for Batching<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn identity(&self) -> raco_runtime::backbone::BackboneIdentity {
        self.inner.identity()
    }
    fn coarse_goal(
        &self,
        ep: &raco_runtime::RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<raco_runtime::backbone::CoarseOutput, raco_runtime::backbone::BackboneError> {
        self.inner.coarse_goal(ep, scene)
    }
    fn stage2_action(
        &self,
        ep: &raco_runtime::RuntimeEpisode,
        scene: &SceneView,
        ctx: &raco_runtime::backbone::Stage2Context<'_>,
    ) -> Result<raco_runtime::backbone::Stage2Action, raco_runtime::backbone::BackboneError> {
        self.inner.stage2_action(ep, scene, ctx)
    }
    fn text_feature(&self, ep: &raco_runtime::RuntimeEpisode) -> Option<Vec<f32>> {
        self.inner.text_feature(ep)
    }
    fn batches(&self) -> bool {
        true
    }
    fn coarse_goal_batch(
        &self,
        items: &[(&raco_runtime::RuntimeEpisode, &SceneView)],
    ) -> Vec<Result<raco_runtime::backbone::CoarseOutput, raco_runtime::backbone::BackboneError>>
    {
        self.batch_calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        items
            .iter()
            .map(|(ep, scene)| self.coarse_goal(ep, scene))
            .collect()
    }
    fn stage2_action_batch(
        &self,
        items: &[(
            &raco_runtime::RuntimeEpisode,
            &SceneView,
            raco_runtime::backbone::Stage2Context<'_>,
        )],
    ) -> Vec<Result<raco_runtime::backbone::Stage2Action, raco_runtime::backbone::BackboneError>>
    {
        self.batch_calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        items
            .iter()
            .map(|(ep, scene, ctx)| self.stage2_action(ep, scene, ctx))
            .collect()
    }
}

#[test]
fn recording_a_batching_backbone_keeps_it_batched_and_records_the_same() {
    let w = world();
    let split = Split::ValUnseen;
    let plain = Recorder::new(&w.sim);
    let a = run(&w, &w.ds, split, &plain, None, Variant::Base);
    let batching = Batching {
        inner: &w.sim,
        batch_calls: Default::default(),
    };
    let rec = Recorder::new(&batching);
    assert!(rec.batches(), "the recorder passes batching on");
    let b = run(&w, &w.ds, split, &rec, None, Variant::Base);
    assert!(
        batching
            .batch_calls
            .load(std::sync::atomic::Ordering::Relaxed)
            > 0,
        "the runner called the batch methods through the recorder"
    );
    assert_eq!(bytes(&a), bytes(&b));
    let (ra, rb) = (plain.into_records(), rec.into_records());
    assert!(!ra.is_empty() && ra.iter().any(|r| !r.stage2.is_empty()));
    assert_eq!(ra, rb, "batched calls are recorded as single ones are");
}

/// The pre-stage rows and selector tokens are built only for a model or the feature log; a run
/// that does not log them decides and flies exactly as one that does, with and without models.
#[test]
fn runs_are_the_same_with_and_without_the_feature_log() {
    let w = world();
    let m = bundle().expect("the committed bundle models/embedded");
    let models = m.models();
    for (variant, with_models) in [
        (Variant::Base, false),
        (Variant::NearestType, false),
        (Variant::NearestTypeGeometryTerminal, false),
        (Variant::Full, true),
    ] {
        let models = with_models.then_some(&models);
        let at = |log: bool| {
            run_split(
                &w.ds,
                Split::ValUnseen,
                &w.views,
                &w.maps,
                &w.sim,
                models,
                &RunOptions::new(variant, log),
                &|| {},
            )
            .unwrap()
        };
        let (plain, logged) = (at(false), at(true));
        assert!(logged.iter().all(|(_, r)| r.features.is_some()));
        assert!(plain.iter().all(|(_, r)| r.features.is_none()));
        assert_eq!(bytes(&plain), bytes(&logged), "{variant:?}");
    }
}

#[test]
fn a_simulator_with_a_camera_chooses_only_what_it_sees_at_the_handoff() {
    use lguvi_core::perception::CameraPose;
    use raco_runtime::view::{RuntimeEpisode, perception_scene};
    use raco_runtime::world::Stage2View;
    let w = world();
    let cam = SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3).with_view(Stage2View::Camera);
    let disc_sim =
        SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3).with_view(Stage2View::Disc);
    // The backbone of the compiled-in file flies that file's view (the camera).
    assert_eq!(
        w.sim.view(),
        raco_runtime::world::params::SimParamFile::default_file().view()
    );
    assert_eq!(w.sim.view(), Stage2View::Camera);
    // Plans made; episodes whose plan turns with the camera's yaw; whose camera plan differs
    // from the disc's; objects the camera sees beyond the disc's 50 m.
    let (mut planned, mut yaw_matters, mut differ, mut beyond) = (0, 0, 0, 0);
    let yaws = [0.0, std::f64::consts::FRAC_PI_4];
    for e in &w.ds.splits[&Split::ValUnseen].episodes {
        let ep = RuntimeEpisode::from_episode(e);
        let v = &w.views[&e.id.map_name];
        let percept = perception_scene(v);
        let (_, g) = cam.coarse(&ep, v).unwrap();
        let pose = |yaw: f64| CameraPose::new([g[0], g[1], v.flight_z], yaw);
        let sees = |yaw: f64, id: i64| percept.object_visible(pose(yaw), id).unwrap_or(false);
        beyond += v
            .objects
            .iter()
            .filter(|o| (o.position[0] - g[0]).hypot(o.position[1] - g[1]) > 50.0)
            .filter(|o| sees(0.0, o.id))
            .count();
        let plans: Vec<_> = yaws
            .iter()
            .map(|&yaw| {
                let plan = cam.stage2_plan(&ep, v, g, yaw).unwrap();
                if let Some((_, j)) = plan {
                    planned += 1;
                    let id = v.objects[j].id;
                    assert!(
                        sees(yaw, id),
                        "{}: chose object {id}, which it cannot see",
                        e.id
                    );
                }
                plan
            })
            .collect();
        yaw_matters += usize::from(plans[0] != plans[1]);
        // The disc perceives by distance alone, whatever the yaw.
        let disc = disc_sim.stage2_plan(&ep, v, g, 0.0).unwrap();
        assert_eq!(disc, disc_sim.stage2_plan(&ep, v, g, 1.0).unwrap());
        differ += usize::from(disc != plans[0]);
    }
    assert!(planned > 20, "{planned} plans");
    assert!(
        yaw_matters > 0 && differ > 0 && beyond > 0,
        "yaw changes {yaw_matters} plans, the camera {differ}; {beyond} objects seen beyond 50 m"
    );
    // The camera changes the flights, and they are the same on every run and at any thread
    // count (each map's perception scene is built once, by whichever thread comes first).
    let split = Split::ValUnseen;
    let a = bytes(&run(&w, &w.ds, split, &cam, None, Variant::Base));
    assert_ne!(
        a,
        bytes(&run(&w, &w.ds, split, &disc_sim, None, Variant::Base))
    );
    // The default backbone flies the camera's flights.
    assert_eq!(
        a,
        bytes(&run(&w, &w.ds, split, &w.sim, None, Variant::Base))
    );
    for n in [1, 2, 8] {
        let again =
            SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3).with_view(Stage2View::Camera);
        let b = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| bytes(&run(&w, &w.ds, split, &again, None, Variant::Base)));
        assert_eq!(a, b, "{n} threads");
    }
}

/// Stage 2 looks with the heading at the handoff, whatever the UAV does afterwards: a plan
/// computed again at a later step, after turns, is the first step's.
#[test]
fn the_cameras_plan_is_the_handoffs_at_every_step() {
    use raco_runtime::backbone::{Stage2Action, Stage2Context};
    use raco_runtime::executor::{Flight, GOAL_TOLERANCE_M, Stage};
    use raco_runtime::view::RuntimeEpisode;
    use raco_runtime::world::Stage2View;
    let w = world();
    let cam = SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3).with_view(Stage2View::Camera);
    // Asked only after the turn, so it plans each episode there from nothing (no memo entry).
    let late =
        SimulatedBackbone::new(&w.ds, w.world_files.clone(), 3).with_view(Stage2View::Camera);
    let eps = &w.ds.splits[&Split::ValUnseen].episodes;
    // Episodes checked; of those, how many would plan otherwise with the heading after the turn.
    let (mut checked, mut turn_matters, mut moved) = (0, 0, 0);
    for (k, e) in eps.iter().enumerate() {
        let ep = RuntimeEpisode::from_episode(e);
        let v = &w.views[&e.id.map_name];
        let (_, g) = cam.coarse(&ep, v).unwrap();
        let mut flight = Flight::new(*e.start_pose(), v.flight_z, 20);
        flight.fly_to(g, GOAL_TOLERANCE_M, 10);
        flight.begin(Stage::Stage2);
        let (handoff, handoff_yaw) = (flight.xy(), flight.yaw_rad);
        let act = |b: &SimulatedBackbone, ep: &RuntimeEpisode, flight: &Flight, step: usize| {
            let c = Stage2Context {
                flight,
                handoff,
                handoff_yaw,
                coarse_goal: [g[0], g[1], v.flight_z],
                step,
            };
            b.stage2_action(ep, v, &c).unwrap()
        };
        let Stage2Action::MoveTo(p) = act(&cam, &ep, &flight, 0) else {
            continue;
        };
        // Turn away, then let another episode take the plan cache, and ask again: the same
        // instance (its memo) and one that plans only now, after the turn.
        flight.fly_to([handoff[0] - 30.0, handoff[1] + 40.0], GOAL_TOLERANCE_M, 3);
        let other = RuntimeEpisode::from_episode(&eps[(k + 1) % eps.len()]);
        let _ = act(&cam, &other, &flight, 0);
        for b in [&cam, &late] {
            if let Stage2Action::MoveTo(q) = act(b, &ep, &flight, 1) {
                assert_eq!(q, p, "{}", e.id);
                moved += 1;
            }
        }
        let after = cam.stage2_plan(&ep, v, handoff, flight.yaw_rad).unwrap();
        turn_matters += usize::from(after.map(|x| x.0) != Some(p));
        checked += 1;
    }
    assert!(
        checked > 10 && turn_matters > 0 && moved > checked,
        "{checked} checked, {turn_matters} would differ; {moved} of {} asks after the turn moved",
        2 * checked
    );
}

/// A bundle folder of the repository (`rel` from its root), which must be there.
fn committed_bundle(rel: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel);
    assert!(
        d.join("manifest.json").is_file(),
        "{} is part of the repository",
        d.display()
    );
    d
}

/// A session over a small world (its dataset, appearance table and world files) that requires
/// every model of `bundle`, with the paper's runtime maps (no perturbation).
fn open_session(
    (ds, app, files): (
        &Dataset,
        Option<&raco_runtime::view::AppearanceTable>,
        &raco_runtime::session::WorldFiles,
    ),
    backbone: &raco_runtime::session::BackboneSpec,
    bundle: Option<raco_runtime::session::BundleSource>,
    allow_backbone_mismatch: bool,
    chunk: usize,
) -> raco_runtime::session::Session {
    raco_runtime::session::Session::open(
        ds,
        app,
        || Ok(files.clone()),
        raco_runtime::session::SessionOptions {
            backbone: backbone.clone(),
            perturb: "none".into(),
            perturb_seed: 0,
            bundle,
            require_all_models: true,
            allow_backbone_mismatch,
            chunk,
        },
    )
    .unwrap()
}

/// A session under another bundle (`Session::set_bundle`, as `seeds` flies each bundle of a
/// world): the variant flies the bytes a session opened with that bundle flies, with the same
/// backbone instance (the simulator's plans are kept), for the simulated and the learned
/// backbone; a bundle trained for another backbone is refused as `open` refuses it, leaving the
/// session as it was, or, where the mismatch is allowed, marked, and the mark goes with the
/// bundle; without a bundle a model variant is refused again.
#[test]
fn a_session_takes_another_bundle_and_keeps_its_backbone() {
    use raco_runtime::session::{BackboneSpec, BundleSource, RunRequest, Session, SessionError};
    let embedded = committed_bundle("models/embedded");
    let learned_raco = committed_bundle("models/learned-hett/raco");
    let learned_dir = learned_raco.parent().unwrap().to_path_buf();
    let (common::SmallWorld { ds, files, .. }, app) = common::small_world_and_appearance();
    let source = |dir: &std::path::Path| {
        Some(BundleSource {
            dir: dir.to_path_buf(),
            label: dir.display().to_string(),
        })
    };
    let simulated = BackboneSpec::Simulated {
        seed: 3,
        params: None,
    };
    let learned = BackboneSpec::Learned {
        dir: learned_dir.clone(),
        seed: 0,
    };
    let world = (&ds, app.as_ref(), &files);
    let open = |backbone: &BackboneSpec, bundle: Option<BundleSource>, allow: bool| {
        open_session(
            world,
            backbone,
            bundle,
            allow,
            raco_runtime::eval::DEFAULT_CHUNK,
        )
    };
    let eps = &ds.splits[&Split::ValUnseen].episodes;
    let fly = |s: &Session, v: Variant| {
        bytes(&s.run_episodes(eps, &RunRequest::result(v), &|| {}).unwrap())
    };
    let note = |d: &std::path::Path| Some(format!("bundle {}", d.display()));
    // The variant flown in `s` after its base, against a session opened with the bundle; and
    // the base flown there against `s`'s base.
    let as_fresh = |s: &Session, backbone: &BackboneSpec, dir: &std::path::Path, base: &[u8]| {
        let fresh = open(backbone, source(dir), false);
        let full = fly(s, Variant::Full);
        assert_eq!(
            full,
            fly(&fresh, Variant::Full),
            "{}: full differs from a fresh session's",
            dir.display()
        );
        assert_eq!(
            base,
            fly(&fresh, Variant::Base),
            "{}: base differs",
            dir.display()
        );
        full
    };

    let mut s = open(&simulated, None, false);
    let base = fly(&s, Variant::Base);
    assert!(matches!(
        s.check(Variant::Full, false),
        Err(SessionError::NeedsBundle { .. })
    ));
    let plans = s.simulated().unwrap().plans_held();
    assert!(plans > 0);
    s.set_bundle(source(&embedded)).unwrap();
    assert_eq!(s.bundle_note(), note(&embedded));
    assert_eq!(
        s.simulated().unwrap().plans_held(),
        plans,
        "the backbone and its plans are kept"
    );
    let full = as_fresh(&s, &simulated, &embedded, &base);
    let e = s.set_bundle(source(&learned_raco)).unwrap_err();
    assert!(matches!(e, SessionError::BackboneMismatch { .. }), "{e}");
    assert_eq!(
        s.bundle_note(),
        note(&embedded),
        "a refused bundle leaves the session as it was"
    );
    assert_eq!(full, fly(&s, Variant::Full));
    s.set_bundle(None).unwrap();
    assert_eq!(s.bundle_note(), None);
    assert!(matches!(
        s.check(Variant::Full, false),
        Err(SessionError::NeedsBundle { .. })
    ));

    // Where the mismatch is allowed, it is marked for the bundle that has it only.
    let mut s = open(&simulated, None, true);
    s.set_bundle(source(&learned_raco)).unwrap();
    assert!(s.backbone_mismatch.is_some());
    s.set_bundle(source(&embedded)).unwrap();
    assert_eq!(s.backbone_mismatch, None);

    // The learned backbone: the same bytes as a fresh session's (its memo kept from the base
    // flights is what `seeds` gains; only the bytes are checked here).
    let mut s = open(&learned, None, false);
    let base = fly(&s, Variant::Base);
    s.set_bundle(source(&learned_raco)).unwrap();
    as_fresh(&s, &learned, &learned_raco, &base);
}

/// A session that keeps its models' outputs (`Session::keep_model_outputs`, what `reproduce`
/// and `seeds` do) flies every variant, one after another, to the bytes of a fresh session that
/// keeps none: at another chunk size, in shadow mode, over perturbed maps and after a bundle
/// swap; the later variants read most of their inputs from the memo.
#[test]
fn kept_model_outputs_give_the_bytes_of_a_fresh_session() {
    use raco_runtime::models::memo::OutputMemoStats;
    use raco_runtime::session::{BackboneSpec, BundleSource, ModelUse, RunRequest, Session};
    let embedded = committed_bundle("models/embedded");
    // A bundle trained for another backbone: other models under the same names.
    let other = committed_bundle("models/learned-hett/raco");
    let source = |dir: &std::path::Path| BundleSource {
        dir: dir.to_path_buf(),
        label: dir.display().to_string(),
    };
    let (common::SmallWorld { ds, files, .. }, app) = common::small_world_and_appearance();
    let simulated = BackboneSpec::Simulated {
        seed: 5,
        params: None,
    };
    let open = |bundle: &std::path::Path, keep: bool, chunk: usize| {
        let world = (&ds, app.as_ref(), &files);
        let mut s = open_session(world, &simulated, Some(source(bundle)), true, chunk);
        if keep {
            s.keep_model_outputs();
        }
        s
    };
    let fresh = open(&embedded, false, raco_runtime::eval::DEFAULT_CHUNK);
    assert_eq!(fresh.output_memo_stats(), None, "off by default");
    let perturbed = runtime_scenes(
        &fresh.world,
        &Perturbation::parse("delete=0.3,position=5", 2).unwrap(),
    );
    let requests: Vec<(String, RunRequest<'_>)> = Variant::ALL
        .iter()
        .map(|&v| (v.to_string(), RunRequest::result(v)))
        .chain([
            (
                "base in shadow mode".to_string(),
                RunRequest {
                    models: ModelUse::Shadow,
                    ..RunRequest::result(Variant::Base)
                },
            ),
            (
                "full over perturbed maps".to_string(),
                RunRequest {
                    maps: Some(&perturbed),
                    ..RunRequest::result(Variant::Full)
                },
            ),
            ("full again".to_string(), RunRequest::result(Variant::Full)),
        ])
        .collect();
    // The memo filled at one chunk size, read at another.
    let mut kept = open(&embedded, true, 3);
    for sp in [Split::ValSeen, Split::ValUnseen] {
        let eps = &ds.splits[&sp].episodes;
        for (what, req) in &requests {
            let fly = |s: &Session| bytes(&s.run_episodes(eps, req, &|| {}).unwrap());
            assert_eq!(
                fly(&kept),
                fly(&fresh),
                "{sp:?}, {what}: differs from a fresh session"
            );
        }
    }
    let m = kept.output_memo_stats().unwrap();
    assert!(m.misses > 0 && m.held > 0, "{m:?}");
    // 13 of the 16 requests fly the models, 12 over the clean maps; only a split's first
    // model flight, the type filter's absence and the perturbed maps ask many inputs anew.
    assert!(m.hits > 2 * m.misses, "most inputs are asked again: {m:?}");
    // Another bundle keeps its own outputs, from none, and flies as a fresh session with it.
    kept.set_bundle(Some(source(&other))).unwrap();
    assert_eq!(kept.output_memo_stats(), Some(OutputMemoStats::default()));
    let other_fresh = open(&other, false, raco_runtime::eval::DEFAULT_CHUNK);
    let eps = &ds.splits[&Split::ValSeen].episodes;
    for v in [Variant::Full, Variant::PreOnly] {
        let req = RunRequest::result(v);
        assert_eq!(
            bytes(&kept.run_episodes(eps, &req, &|| {}).unwrap()),
            bytes(&other_fresh.run_episodes(eps, &req, &|| {}).unwrap()),
            "{v} with the other bundle"
        );
    }
    let after = kept.output_memo_stats().unwrap();
    assert!(after.held > 0 && after.hits > 0, "{after:?}");
}
