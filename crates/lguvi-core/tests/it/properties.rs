//! Metric invariants (proptest): SR ≤ OSR, SPL ≤ SR, ISR ≤ min(Zone-SR, OSA), OSA + FVR ≤ 1,
//! per episode and in aggregate; invariance of the results under episode order and thread
//! count; and a `SplitScorer`'s shared records giving `score_split`'s bytes and errors.

use lguvi_core::lguvi::{BuildConfig, PreparedScene, PreparedScenes, build_record};
use lguvi_core::metrics::{Association, Profile, score_episode};
use lguvi_core::model::{Episode, EpisodeId, ObjectType, Pose, Scene, SceneObject, Split};
use lguvi_core::stats::{Bootstrap, aggregate};
use lguvi_core::trajectories::MethodTrajectory;
use proptest::prelude::*;

fn object(id: i64, t: ObjectType, x: f64, y: f64, w: f64, h: f64) -> SceneObject {
    SceneObject {
        id,
        name: String::new(),
        object_type: t,
        position: [x, y, 3.0],
        dimension: [w, h, 4.0],
        descriptions: vec![],
        contour: vec![
            [x - w / 2.0, y - h / 2.0],
            [x + w / 2.0, y - h / 2.0],
            [x + w / 2.0, y + h / 2.0],
            [x - w / 2.0, y + h / 2.0],
        ],
    }
}

fn arb_scene() -> impl Strategy<Value = Scene> {
    prop::collection::vec(
        (
            0usize..4,
            -200.0f64..200.0,
            -200.0f64..200.0,
            2.0f64..30.0,
            2.0f64..30.0,
        ),
        2..60,
    )
    .prop_map(|v| {
        let objs = v
            .into_iter()
            .enumerate()
            .map(|(i, (t, x, y, w, h))| object(i as i64, ObjectType::ALL[t], x, y, w, h))
            .collect();
        Scene::new("m".into(), objs)
    })
}

fn episode(target: &SceneObject, desc: i64, start: [f64; 3]) -> Episode {
    Episode {
        id: EpisodeId {
            map_name: "m".into(),
            object_id: target.id,
            desc_id: desc,
        },
        split: Split::ValSeen,
        area: "birmingham".into(),
        block: "1".into(),
        instruction: String::new(),
        trajectory: vec![Pose {
            xyz: start,
            yaw_rad: 0.0,
            pitch_rad: 0.0,
        }],
        marker_positions: vec![target.position],
        target_position: target.position,
        total_score: 0.0,
        dist_marker_to_target: 0.0,
        dist_start_to_target: None,
        record_index: 0,
    }
}

type Case = (Scene, Vec<(usize, Vec<[f64; 3]>, Option<usize>)>);

fn arb_case() -> impl Strategy<Value = Case> {
    arb_scene().prop_flat_map(|scene| {
        let n = scene.objects.len();
        let point =
            (-250.0f64..250.0, -250.0f64..250.0, 0.0f64..120.0).prop_map(|(x, y, z)| [x, y, z]);
        let ep = (
            0..n,
            prop::collection::vec(point, 1..12),
            prop::option::of(0..n),
        );
        (Just(scene), prop::collection::vec(ep, 1..25))
    })
}

fn run(case: &Case, profile: Profile) -> Vec<lguvi_core::metrics::EpisodeMetrics> {
    let (scene, eps) = case;
    let prepared = PreparedScene::new(scene);
    eps.iter()
        .enumerate()
        .map(|(k, (ti, pts, pred))| {
            let target = &scene.objects[*ti];
            let ep = episode(target, k as i64, [0.0, 0.0, 60.0]);
            let rec = build_record(&prepared, &ep, &BuildConfig::default(), false)
                .expect("target exists");
            // Pull some terminal points onto the target so successes occur.
            let mut points = pts.clone();
            if k % 3 == 0 {
                points.push([target.position[0] + 3.0, target.position[1], 50.0]);
            }
            let traj = MethodTrajectory {
                points,
                predicted_object_id: pred.map(|i| scene.objects[i].id),
                stage_boundaries: vec![],
                action_ends: vec![],
                stop_yaw_rad: None,
                stop_camera_z: None,
            };
            score_episode(profile, Association::Claim, &rec, &prepared, &traj)
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn per_episode_and_aggregate_invariants(case in arb_case(), p in 0usize..4) {
        let profile = Profile::ALL[p];
        let eps = run(&case, profile);
        for m in &eps {
            if profile != Profile::CitynavVlnce {
                // vlnce measures SR in 3-D but OSR in xy; the others measure both the same way.
                prop_assert!(!m.sr || m.osr);
            }
            if let Some(spl) = m.spl {
                prop_assert!((0.0..=1.0).contains(&spl));
                prop_assert!(spl <= f64::from(u8::from(m.sr)));
            }
            prop_assert!(m.isr == (m.zone && m.osa));
            prop_assert!(!(m.osa && m.fvr));
        }
        let agg = aggregate(&eps, Bootstrap { samples: 50, seed: 1 });
        let g = |k: &str| agg[k].mean;
        if profile != Profile::CitynavVlnce {
            prop_assert!(g("SR") <= g("OSR"));
        }
        if profile.has_spl() {
            prop_assert!(g("SPL") <= g("SR") + 1e-12);
        }
        prop_assert!(g("ISR") <= g("Zone-SR").min(g("OSA")));
        prop_assert!(g("OSA") + g("FVR") <= 1.0 + 1e-12);
        for s in agg.values() {
            prop_assert!(s.ci95[0] <= s.ci95[1]);
        }
    }

    #[test]
    fn order_invariance(case in arb_case(), seed in 0u64..1000) {
        let eps = run(&case, Profile::Hett2d);
        let mut shuffled = eps.clone();
        let mut rng = lguvi_core::rng::Rng::new(seed);
        for i in (1..shuffled.len()).rev() {
            shuffled.swap(i, rng.below(i + 1));
        }
        let b = Bootstrap { samples: 20, seed: 3 };
        let (a1, a2) = (aggregate(&eps, b), aggregate(&shuffled, b));
        for (k, s) in &a1 {
            prop_assert!((s.mean - a2[k].mean).abs() < 1e-9, "{k}: {} vs {}", s.mean, a2[k].mean);
        }
    }
}

/// A generated split (400 objects of one map, 2,000 episodes, val_seen) with one trajectory per
/// episode stopping within 40 m of its target: large enough for rayon to split the work.
fn generated_split() -> (
    lguvi_core::model::Dataset,
    lguvi_core::trajectories::TrajectorySet,
) {
    let mut rng = lguvi_core::rng::Rng::new(11);
    let objs: Vec<SceneObject> = (0..400)
        .map(|i| {
            let t = ObjectType::ALL[rng.below(4)];
            object(
                i,
                t,
                rng.range(-300.0, 300.0),
                rng.range(-300.0, 300.0),
                rng.range(3.0, 25.0),
                rng.range(3.0, 25.0),
            )
        })
        .collect();
    let scene = Scene::new("m".into(), objs);
    let episodes: Vec<Episode> = (0..2000)
        .map(|k| {
            episode(
                &scene.objects[k % 400],
                (k / 400) as i64,
                [rng.range(-300.0, 300.0), 0.0, 60.0],
            )
        })
        .collect();
    let mut ds = lguvi_core::model::Dataset::default();
    ds.scenes.insert("m".into(), scene);
    ds.splits.insert(
        Split::ValSeen,
        lguvi_core::model::SplitEpisodes {
            records_read: episodes.len(),
            episodes: episodes.clone(),
            ..Default::default()
        },
    );
    let mut set = lguvi_core::trajectories::TrajectorySet {
        format: "native_jsonl",
        ..Default::default()
    };
    for ep in &episodes {
        let p = [
            ep.target_position[0] + rng.range(-40.0, 40.0),
            ep.target_position[1] + rng.range(-40.0, 40.0),
            50.0,
        ];
        set.by_episode.insert(
            ep.id.clone(),
            MethodTrajectory::new(vec![ep.start_pose().xyz, p], None),
        );
    }
    (ds, set)
}

#[test]
fn results_are_identical_at_any_thread_count() {
    let (ds, set) = generated_split();
    let score = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let scenes = PreparedScenes::new(&ds);
            let r = lguvi_core::score::score_split(
                &ds,
                &scenes,
                Split::ValSeen,
                &set,
                "m",
                &Default::default(),
            )
            .expect("scores");
            serde_json::to_vec(&r).expect("serialises")
        })
    };
    let one = score(1);
    assert_eq!(one, score(4));
    assert_eq!(one, score(3));
}

/// Each episode is scored with its own trajectory, in the split's order (here not id order:
/// episode k is (m, k % 400, k / 400), the trajectories' map is in id order), whatever lacks a
/// trajectory or has no episode; checked against `build_record` and `score_episode` called on
/// each episode alone.
#[test]
fn each_episode_is_scored_with_its_own_trajectory() {
    use lguvi_core::metrics::stop_visible;
    use lguvi_core::perception::PerceptionScene;
    use lguvi_core::score::{ScoreOptions, score_split};
    let (ds, mut set) = generated_split();
    let eps = &ds.splits[&Split::ValSeen].episodes;
    assert!(eps.windows(2).any(|w| w[0].id > w[1].id), "not in id order");
    let dropped: Vec<EpisodeId> = eps.iter().step_by(7).map(|e| e.id.clone()).collect();
    for id in &dropped {
        set.by_episode.remove(id);
    }
    // Trajectories of no episode, before, among ((m, 200, 7) lies between (m, 200, 4) and
    // (m, 201, 0)) and after the split's ids.
    for (map, object_id, desc_id) in [("a", 1, 0), ("m", 200, 7), ("z", 2, 0)] {
        let id = EpisodeId {
            map_name: map.into(),
            object_id,
            desc_id,
        };
        set.by_episode
            .insert(id, MethodTrajectory::new(vec![[0.0, 0.0, 50.0]], None));
    }
    let opts = ScoreOptions {
        allow_missing: true,
        bootstrap: Bootstrap {
            samples: 5,
            seed: 1,
        },
        ..ScoreOptions::default()
    };
    let scenes = PreparedScenes::new(&ds);
    let file = score_split(&ds, &scenes, Split::ValSeen, &set, "m", &opts).expect("scores");
    assert_eq!(
        (file.meta.missing_trajectories, file.meta.extra_trajectories),
        (dropped.len(), 3)
    );
    let scene = &scenes.scenes["m"];
    let perception = PerceptionScene::new(&ds.scenes["m"]);
    let want: Vec<_> = eps
        .iter()
        .filter(|e| !dropped.contains(&e.id))
        .map(|e| {
            let rec = build_record(scene, e, &opts.build, false).expect("builds");
            let traj = &set.by_episode[&e.id];
            let mut m = score_episode(opts.profile, opts.association, &rec, scene, traj);
            m.set_visible(stop_visible(&rec, &perception, traj));
            m
        })
        .collect();
    assert_eq!(
        serde_json::to_string(&file.episodes).expect("serialises"),
        serde_json::to_string(&want).expect("serialises")
    );
}

#[test]
fn a_split_scorer_gives_the_bytes_and_errors_of_score_split() {
    use lguvi_core::score::{ScoreError, ScoreFile, ScoreOptions, SplitScorer, score_split};
    use lguvi_core::trajectories::TrajectorySet;
    let (mut ds, mut set) = generated_split();
    // Every count of the result file takes a value: 40 episodes have a teacher rollout over
    // CityNav's 500 steps (the VLN-CE profile drops them), 25 a recorded target position 5 m
    // off their object's (goal-position mismatches).
    if let Some(sd) = ds.splits.get_mut(&Split::ValSeen) {
        for e in sd.episodes.iter_mut().take(40) {
            e.trajectory = vec![e.trajectory[0]; 501];
        }
        for e in sd.episodes.iter_mut().skip(100).take(25) {
            e.target_position[0] += 5.0;
        }
    }
    let scenes = PreparedScenes::new(&ds);
    let bytes = |r: Result<ScoreFile, ScoreError>| {
        r.map(|f| serde_json::to_vec(&f).expect("serialises"))
            .map_err(|e| e.to_string())
    };
    let base = ScoreOptions {
        bootstrap: Bootstrap {
            samples: 20,
            seed: 1,
        },
        ..ScoreOptions::default()
    };
    let scorer = SplitScorer::new(&ds, &scenes, Split::ValSeen, &base)
        .expect("split loaded")
        .with_records();
    assert!(scorer.has_records());
    let fresh = |set: &TrajectorySet, o: &ScoreOptions| {
        bytes(score_split(&ds, &scenes, Split::ValSeen, set, "m", o))
    };
    let shared = |set: &TrajectorySet, o: &ScoreOptions| bytes(scorer.score(set, "m", o));
    let radius = |zone_radius_m| ScoreOptions {
        build: BuildConfig {
            zone_radius_m,
            ..BuildConfig::default()
        },
        ..base
    };
    let vlnce = ScoreOptions {
        profile: Profile::CitynavVlnce,
        ..base
    };
    let options = [
        base,
        ScoreOptions {
            association: Association::Rule,
            ..base
        },
        ScoreOptions {
            bootstrap: Bootstrap {
                samples: 7,
                seed: 9,
            },
            ..base
        },
        // Another profile or build: scored afresh, not from the records made for `base`.
        vlnce,
        radius(35.0),
    ];
    for o in &options {
        let want = fresh(&set, o);
        assert!(want.is_ok(), "{want:?}");
        assert_eq!(shared(&set, o), want, "{o:?}");
    }
    // A NaN radius is scored afresh too (and returns), as score_split does.
    assert_eq!(
        shared(&set, &radius(f64::NAN)),
        fresh(&set, &radius(f64::NAN))
    );
    // The cases differ where it matters: the counts, and a radius in the metrics themselves.
    let file =
        |o: &ScoreOptions| score_split(&ds, &scenes, Split::ValSeen, &set, "m", o).expect("scores");
    assert_eq!(file(&base).meta.goal_position_mismatches, 25);
    assert_eq!(file(&vlnce).meta.profile_filtered, 40);
    assert_ne!(
        serde_json::to_vec(&file(&base).episodes).expect("serialises"),
        serde_json::to_vec(&file(&radius(35.0)).episodes).expect("serialises")
    );
    // Side by side, in order.
    let each: Vec<_> = scorer
        .score_each(&[(&set, "m", options[1]), (&set, "m", options[0])])
        .expect("scores")
        .into_iter()
        .map(|f| bytes(Ok(f)))
        .collect();
    assert_eq!(
        each,
        vec![fresh(&set, &options[1]), fresh(&set, &options[0])]
    );
    // An extra trajectory is counted; missing ones are refused, or scored without them.
    let full = set.clone();
    let extra = EpisodeId {
        map_name: "elsewhere".into(),
        object_id: 1,
        desc_id: 0,
    };
    set.by_episode
        .insert(extra, MethodTrajectory::new(vec![[0.0, 0.0, 50.0]], None));
    assert_eq!(shared(&set, &base), fresh(&set, &base));
    let ids: Vec<EpisodeId> = set
        .by_episode
        .keys()
        .filter(|k| k.map_name == "m")
        .take(300)
        .cloned()
        .collect();
    for id in &ids {
        set.by_episode.remove(id);
    }
    // The same error from both, and the one named.
    let same_error = |set: &TrajectorySet, o: &ScoreOptions, what: &str| {
        let want = fresh(set, o);
        assert!(want.as_ref().is_err_and(|e| e.contains(what)), "{want:?}");
        assert_eq!(shared(set, o), want);
    };
    same_error(&set, &base, "have no trajectory");
    let allow = ScoreOptions {
        allow_missing: true,
        ..base
    };
    let allowed = fresh(&set, &allow);
    assert!(allowed.is_ok());
    assert_eq!(shared(&set, &allow), allowed);
    let counts = score_split(&ds, &scenes, Split::ValSeen, &set, "m", &allow).expect("scores");
    assert_eq!(
        (
            counts.meta.missing_trajectories,
            counts.meta.extra_trajectories
        ),
        (300, 1)
    );
    // No trajectory at all, and a figure that is not finite: the same errors.
    let none = TrajectorySet {
        format: "native_jsonl",
        ..Default::default()
    };
    same_error(&none, &allow, "no episode");
    let mut bad = full.clone();
    if let Some(t) = bad.by_episode.values_mut().nth(5) {
        t.points[1][0] = f64::INFINITY;
    }
    same_error(&bad, &base, "not a finite");
    // An episode whose target is not on its map: the records cannot be made once, and each
    // score gives score_split's error (the build's, or the missing trajectory's first).
    let mut broken = ds.clone();
    let mut with_it = full.clone();
    if let Some(sd) = broken.splits.get_mut(&Split::ValSeen) {
        sd.episodes[7].id.object_id = 999_999;
        let traj = MethodTrajectory::new(vec![[0.0, 0.0, 50.0]], None);
        with_it.by_episode.insert(sd.episodes[7].id.clone(), traj);
    }
    let broken_scorer = SplitScorer::new(&broken, &scenes, Split::ValSeen, &base)
        .expect("split loaded")
        .with_records();
    assert!(!broken_scorer.has_records());
    for (t, what) in [(&with_it, "not in map"), (&full, "have no trajectory")] {
        let want = bytes(score_split(&broken, &scenes, Split::ValSeen, t, "m", &base));
        assert!(want.as_ref().is_err_and(|e| e.contains(what)), "{want:?}");
        assert_eq!(bytes(broken_scorer.score(t, "m", &base)), want);
    }
}
