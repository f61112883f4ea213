//! Conformance with the public evaluators' documented conventions (docs/lguvi.md, the notes on
//! HETT's `multiagent/env.py` and CityNav's `evaluate.py` in shared/notes): hand-made
//! trajectories at the decision boundaries, with the value each peer convention gives.

use lguvi_core::lguvi::{BuildConfig, PreparedScene, PreparedScenes, build_record};
use lguvi_core::metrics::{AssocSource, Association, EpisodeMetrics, Profile, score_episode};
use lguvi_core::model::{
    Dataset, Episode, EpisodeId, ObjectType, Pose, Scene, SceneObject, Split, SplitEpisodes,
};
use lguvi_core::score::{ScoreOptions, score_split};
use lguvi_core::stats::Bootstrap;
use lguvi_core::trajectories::{MethodTrajectory, TrajectorySet};

const START: [f64; 3] = [100.0, 0.0, 145.0];

fn car(id: i64, x: f64) -> SceneObject {
    SceneObject {
        id,
        name: String::new(),
        object_type: ObjectType::Car,
        position: [x, 0.0, 2.0],
        dimension: [4.0, 2.0, 1.5],
        descriptions: vec![],
        contour: vec![],
    }
}

fn scene() -> Scene {
    Scene::new("m".into(), vec![car(1, 0.0), car(2, 12.0), car(3, 300.0)])
}

/// An episode for car 1 with `poses` recorded human poses from START; the record's target
/// position is the object's shifted by `shift` metres in x.
fn episode(desc: i64, poses: usize, shift: f64) -> Episode {
    let pose = Pose {
        xyz: START,
        yaw_rad: 0.0,
        pitch_rad: 0.0,
    };
    Episode {
        id: EpisodeId {
            map_name: "m".into(),
            object_id: 1,
            desc_id: desc,
        },
        split: Split::ValSeen,
        area: "birmingham".into(),
        block: "1".into(),
        instruction: String::new(),
        trajectory: vec![pose; poses],
        marker_positions: vec![[0.0, 0.0, 2.0]],
        target_position: [shift, 0.0, 2.0],
        total_score: 0.0,
        dist_marker_to_target: 0.0,
        dist_start_to_target: None,
        record_index: desc as usize,
    }
}

fn score(profile: Profile, points: Vec<[f64; 3]>, ends: Vec<usize>) -> EpisodeMetrics {
    score_with(
        profile,
        Association::Claim,
        &episode(0, 1, 0.0),
        points,
        ends,
        None,
    )
}

fn score_with(
    profile: Profile,
    assoc: Association,
    ep: &Episode,
    points: Vec<[f64; 3]>,
    ends: Vec<usize>,
    pred: Option<i64>,
) -> EpisodeMetrics {
    let s = PreparedScene::new(&scene());
    let rec = build_record(&s, ep, &BuildConfig::default(), false).expect("builds");
    let traj = MethodTrajectory {
        action_ends: ends,
        ..MethodTrajectory::new(points, pred)
    };
    score_episode(profile, assoc, &rec, &s, &traj)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

#[test]
fn exactly_20_m_in_xy() {
    // x_T at the goal's altitude, 20 m away in xy (and so in 3-D).
    let t = vec![START, [20.0, 0.0, 2.0]];
    let hett = score(Profile::Hett2d, t.clone(), vec![]);
    let mgp = score(Profile::CitynavMgp, t.clone(), vec![]);
    let vlnce = score(Profile::CitynavVlnce, t.clone(), vec![]);
    let d3 = score(Profile::Diagnostic3d, t, vec![]);
    assert!(
        close(hett.ne_m, 20.0) && hett.sr && hett.osr,
        "HETT: ≤ 20 in xy"
    );
    assert!(mgp.sr && mgp.osr, "MGP: ≤ 20 in xy");
    assert!(
        close(vlnce.ne_m, 20.0) && !vlnce.sr && vlnce.osr,
        "VLN-CE: NE < 20 in 3-D, OSR ≤ 20 xy"
    );
    assert!(d3.sr && d3.osr, "diagnostic_3d: ≤ 20 in 3-D");
    // At flight altitude (50 m) the same xy point is 52 m away in 3-D.
    let t = vec![START, [20.0, 0.0, 50.0]];
    assert!(score(Profile::Hett2d, t.clone(), vec![]).sr);
    assert!(score(Profile::CitynavMgp, t.clone(), vec![]).sr);
    let vlnce = score(Profile::CitynavVlnce, t.clone(), vec![]);
    assert!(close(vlnce.ne_m, 52.0) && !vlnce.sr && vlnce.osr);
    let d3 = score(Profile::Diagnostic3d, t, vec![]);
    assert!(!d3.sr && !d3.osr);
}

#[test]
fn exactly_20_m_in_3d() {
    // 12 m in xy, 16 m below the UAV: 20 m in 3-D.
    let t = vec![START, [12.0, 0.0, 18.0]];
    let vlnce = score(Profile::CitynavVlnce, t.clone(), vec![]);
    assert!(
        close(vlnce.ne_m, 20.0) && !vlnce.sr,
        "VLN-CE: strictly below 20"
    );
    let d3 = score(Profile::Diagnostic3d, t.clone(), vec![]);
    assert!(
        close(d3.ne_m, 20.0) && d3.sr && d3.osr,
        "diagnostic_3d: ≤ 20"
    );
    let hett = score(Profile::Hett2d, t, vec![]);
    assert!(close(hett.ne_m, 12.0) && hett.sr);
}

#[test]
fn oracle_only_pass_and_per_action_step_sampling() {
    // Two action steps: the first ends 50 m from the goal; the second passes it at 10 m on a
    // 5 m pose inside the step and ends 60 m away.
    let t = vec![
        START,
        [50.0, 0.0, 50.0],
        [10.0, 0.0, 50.0],
        [60.0, 0.0, 50.0],
    ];
    let ends = vec![1, 3];
    // HETT logs one pose per action step: it never sees the 10 m pose.
    let hett = score(Profile::Hett2d, t.clone(), ends.clone());
    assert!(!hett.sr && !hett.osr);
    assert!(
        close(hett.path_length_m, 50.0 + 10.0),
        "{}",
        hett.path_length_m
    );
    assert_eq!(hett.final_xyz, [60.0, 0.0, 50.0]);
    // Without action_ends HETT's profile scores every point: an oracle-only pass.
    let hett_all = score(Profile::Hett2d, t.clone(), vec![]);
    assert!(!hett_all.sr && hett_all.osr);
    assert!(close(hett_all.path_length_m, 50.0 + 40.0 + 50.0));
    // CityNav's evaluators see every logged pose.
    let mgp = score(Profile::CitynavMgp, t.clone(), ends.clone());
    assert!(!mgp.sr && mgp.osr);
    let vlnce = score(Profile::CitynavVlnce, t.clone(), ends.clone());
    assert!(!vlnce.sr && vlnce.osr, "VLN-CE's OSR is in xy");
    // In 3-D the 10 m pose is 49 m away: no oracle success.
    let d3 = score(Profile::Diagnostic3d, t, ends);
    assert!(!d3.sr && !d3.osr);
}

#[test]
fn spl_from_the_trajectorys_first_point() {
    // A one-point trajectory at the target: HETT's ℓ* is 0 (from that point), so SPL is 0/0.01.
    let one = score(Profile::Hett2d, vec![[0.0, 0.0, 50.0]], vec![]);
    assert!(one.sr && one.spl == Some(0.0));
    assert_eq!(one.shortest_path_m, 0.0);
    assert!(
        one.path_length_m == 0.0 && one.path_length_m.is_sign_positive(),
        "never -0"
    );
    // An off-start trajectory with a detour: ℓ* = 50 (first point), L = 80 + 50.
    let off = score(
        Profile::Hett2d,
        vec![[30.0, 40.0, 50.0], [30.0, -40.0, 50.0], [0.0, 0.0, 50.0]],
        vec![],
    );
    assert!(close(off.shortest_path_m, 50.0));
    assert!(close(off.spl.expect("hett has SPL"), 50.0 / 130.0));
    // Neither CityNav evaluator computes SPL.
    for p in [Profile::CitynavMgp, Profile::CitynavVlnce] {
        assert_eq!(
            score(p, vec![START, [0.0, 0.0, 2.0]], vec![]).spl,
            None,
            "{p:?}"
        );
    }
}

#[test]
fn three_d_path_does_not_count_the_descent() {
    // From the recorded start altitude (145 m) to 50 m: the descent is set, not flown.
    let t = vec![START, [50.0, 0.0, 50.0], [0.0, 0.0, 15.0]];
    let d3 = score(Profile::Diagnostic3d, t.clone(), vec![]);
    let first = [100.0, 0.0, 50.0];
    let dist = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    let l = 50.0 + dist([50.0, 0.0, 50.0], [0.0, 0.0, 15.0]);
    let l_star = dist(first, [0.0, 0.0, 2.0]);
    assert!(d3.sr);
    assert!(close(d3.path_length_m, l), "{} vs {l}", d3.path_length_m);
    assert!(close(d3.shortest_path_m, l_star));
    assert!(close(d3.spl.expect("3-D SPL"), l_star / l.max(l_star)));
    let vlnce = score(Profile::CitynavVlnce, t, vec![]);
    assert!(close(vlnce.path_length_m, l));
}

#[test]
fn goal_is_the_objects_position_not_the_records() {
    // The record's target position is shifted 15 m; every profile measures from the object.
    let ep = episode(0, 1, 15.0);
    for p in Profile::ALL {
        let m = score_with(
            p,
            Association::Claim,
            &ep,
            vec![START, [0.0, 0.0, 2.0]],
            vec![],
            None,
        );
        assert_eq!(m.ne_m, 0.0, "{p:?}");
        assert!(m.sr, "{p:?}");
    }
}

#[test]
fn claim_versus_rule() {
    // x_T on the target; the method claims the look-alike 12 m away.
    let ep = episode(0, 1, 0.0);
    let t = vec![START, [0.0, 0.0, 50.0]];
    let claim = score_with(
        Profile::Hett2d,
        Association::Claim,
        &ep,
        t.clone(),
        vec![],
        Some(2),
    );
    assert_eq!(claim.assoc_object_id, Some(2));
    assert_eq!(claim.assoc_source, AssocSource::Predicted);
    assert!(!claim.osa && claim.fvr && !claim.isr);
    let rule = score_with(Profile::Hett2d, Association::Rule, &ep, t, vec![], Some(2));
    assert_eq!(rule.assoc_object_id, Some(1));
    assert_eq!(rule.assoc_source, AssocSource::Rule);
    assert!(rule.osa && !rule.fvr && rule.isr);
}

fn dataset(eps: Vec<Episode>) -> Dataset {
    let s = scene();
    let mut splits = std::collections::BTreeMap::new();
    let n = eps.len();
    splits.insert(
        Split::ValSeen,
        SplitEpisodes {
            episodes: eps,
            records_read: n,
            ..SplitEpisodes::default()
        },
    );
    Dataset {
        scenes: [(s.map_name.clone(), s)].into_iter().collect(),
        splits,
        processed_descriptions: None,
        data_hash: "test".into(),
        source: "conformance".into(),
        object_issues: vec![],
    }
}

#[test]
fn citynav_500_step_filter_and_goal_mismatch_count() {
    // Episode 0: 500 poses = 500 teacher actions with STOP (kept); episode 1: 501 (dropped by
    // CityNav's evaluators only); episode 2: its record's target position is 15 m off.
    let eps = vec![
        episode(0, 500, 0.0),
        episode(1, 501, 0.0),
        episode(2, 1, 15.0),
    ];
    let ds = dataset(eps.clone());
    let scenes = PreparedScenes::new(&ds);
    // Only episodes 0 and 2 have trajectories: the CityNav profiles need no other.
    let mut set = TrajectorySet::default();
    for e in [&eps[0], &eps[2]] {
        set.by_episode.insert(
            e.id.clone(),
            MethodTrajectory::new(vec![START, [0.0, 0.0, 50.0]], None),
        );
    }
    for p in [Profile::CitynavMgp, Profile::CitynavVlnce] {
        let opts = ScoreOptions {
            profile: p,
            bootstrap: Bootstrap {
                samples: 10,
                seed: 0,
            },
            ..ScoreOptions::default()
        };
        let f = score_split(&ds, &scenes, Split::ValSeen, &set, "m", &opts).expect("scores");
        assert_eq!(f.meta.profile_filtered, 1, "{p:?}");
        assert_eq!(f.episodes.len(), 2);
        assert_eq!(f.meta.goal_position_mismatches, 1);
        assert_eq!(f.meta.association, Association::Claim);
    }
    // HETT filters nothing, so episode 1's missing trajectory is an error there.
    let opts = ScoreOptions {
        bootstrap: Bootstrap {
            samples: 10,
            seed: 0,
        },
        ..ScoreOptions::default()
    };
    let err = score_split(&ds, &scenes, Split::ValSeen, &set, "m", &opts).expect_err("missing");
    assert!(err.to_string().contains("1 of 3 episodes"), "{err}");
}

/// Points past `model::MAX_COORD_M` never reach the scorer through a reader; if one did, its
/// figures would be infinite, and `first_non_finite` (which `score_split` refuses on) names the
/// field rather than let a `null` into a result file.
#[test]
fn an_infinite_figure_is_named() {
    let fine = score(
        Profile::Hett2d,
        vec![[0.0, 0.0, 50.0], [5.0, 0.0, 50.0]],
        vec![],
    );
    assert_eq!(fine.first_non_finite(), None);
    let wild = score(
        Profile::Hett2d,
        vec![[0.0, 0.0, 50.0], [1e300, -1e300, 50.0]],
        vec![],
    );
    assert_eq!(wild.first_non_finite(), Some("ne_m"));
}

/// Visible and VISR from the stop pose (docs/lguvi.md): the camera's footprint is a square of
/// half-size = altitude above ground (50 m here; the map has no metadata, so the ground is the
/// lowest object bottom, 1.25 m), rotated by the stop yaw — the logged one, else the heading of the
/// last non-zero move.
#[test]
fn visible_follows_the_stop_pose_and_visr_needs_osa() {
    let z = 51.25;
    let east = [60.0, 0.0, z];
    let cases: Vec<(MethodTrajectory, bool, bool)> = vec![
        // Right above the target, ô by the rule = car 1: visible, VISR.
        (
            MethodTrajectory::new(vec![START, [5.0, 0.0, z]], None),
            true,
            true,
        ),
        // The same stop claiming car 2: visible, OSA false, so no VISR.
        (
            MethodTrajectory::new(vec![START, [5.0, 0.0, z]], Some(2)),
            true,
            false,
        ),
        // 60 m east, flown due west (heading π): the target is 60 m along the square's axis.
        (MethodTrajectory::new(vec![START, east], None), false, false),
        // The same stop, logged yaw 45°: the target lies along the square's diagonal (70.7 m).
        (
            MethodTrajectory {
                stop_yaw_rad: Some(std::f64::consts::FRAC_PI_4),
                ..MethodTrajectory::new(vec![START, east], None)
            },
            true,
            false,
        ),
        // No yaw logged: the heading of the last non-zero move (45°, the hover after it ignored).
        (
            MethodTrajectory::new(vec![[50.0, -10.0, z], east, east], None),
            true,
            false,
        ),
        // Stopped 30 m off at 2 m (a marker, not a pose): a 0.75 m footprint misses the target…
        (
            MethodTrajectory::new(vec![START, [30.0, 0.0, 2.0]], None),
            false,
            false,
        ),
        // …unless the camera keeps the UAV's altitude (the teacher's case); ô = car 2 (nearer).
        (
            MethodTrajectory {
                stop_camera_z: Some(z),
                ..MethodTrajectory::new(vec![START, [30.0, 0.0, 2.0]], None)
            },
            true,
            false,
        ),
    ];
    let eps: Vec<Episode> = (0..cases.len() as i64)
        .map(|d| episode(d, 2, 0.0))
        .collect();
    let ds = dataset(eps.clone());
    let scenes = PreparedScenes::new(&ds);
    let mut set = TrajectorySet::default();
    for (e, (t, _, _)) in eps.iter().zip(&cases) {
        set.by_episode.insert(e.id.clone(), t.clone());
    }
    let opts = ScoreOptions {
        bootstrap: Bootstrap {
            samples: 10,
            seed: 0,
        },
        ..ScoreOptions::default()
    };
    let f = score_split(&ds, &scenes, Split::ValSeen, &set, "m", &opts).expect("scores");
    for (i, (m, (_, visible, visr))) in f.episodes.iter().zip(&cases).enumerate() {
        assert_eq!((m.visible, m.visr), (*visible, *visr), "case {i}");
        assert_eq!(m.visr, m.visible && m.osa, "case {i}");
    }
    let n = cases.len() as f64;
    let share = |k: usize| {
        cases
            .iter()
            .filter(|c| if k == 0 { c.1 } else { c.2 })
            .count() as f64
            / n
    };
    assert_eq!(f.aggregate["Visible"].mean, share(0));
    assert_eq!(f.aggregate["VISR"].mean, share(1));
}
