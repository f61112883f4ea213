//! Navigation and inspection metrics (SPEC §4, paper Supplementary S5).
//!
//! Per episode, with goal g = the target object's `position` (objects.json, as every public
//! evaluator takes it) and x_T = the last scored trajectory point:
//! - navigation (by [`Profile`], each following its peer evaluator's code): NE, SR, OSR, SPL =
//!   SR · ℓ* / max(L, ℓ*, 0.01), with ℓ* from the trajectory's first point;
//! - inspection (always 2-D): Zone-SR = 1[x_T ∈ Z(o*)], OSA = 1[ô = o*], ISR = Zone · OSA,
//!   FVR = 1[ô ∈ D_h(o*)];
//! - perception (a diagnostic beside Zone-SR, [`crate::perception`]): Visible = 1[o* is in view
//!   and unoccluded from the stop pose], VISR = Visible · OSA. The stop pose is x_T's xy at the
//!   UAV's altitude there (x_T's z; the teacher's marker keeps its last pose's z), with the yaw of
//!   [`MethodTrajectory::stop_yaw`] (the logged yaw, else the heading of the last non-zero move,
//!   else 0). Both are the same under every profile and association rule except VISR through
//!   OSA.
//!
//! **Association** of ô, by [`Association`]: under the *claim* protocol (the paper's, the
//! default) the method's explicit `predicted_object_id` when it gives one; under the *rule*, and
//! for a method that names no object, the candidate-pool object nearest to x_T by 2-D distance
//! to its geometry (centre for cars, footprint polygon for region types, 0 inside), ties to the
//! smaller id; none when the pool is empty (OSA = ISR = FVR = 0).

use serde::{Deserialize, Serialize};

use crate::lguvi::{LguviRecord, PreparedScene, Zone};
use crate::model::{EpisodeId, ObjectType, xy_distance_m, xyz_distance_m};
use crate::perception::{CameraPose, PerceptionScene};
use crate::trajectory_set::MethodTrajectory;

/// Success radius of every profile, metres.
pub const SUCCESS_RADIUS_M: f64 = 20.0;

/// CityNav's evaluators drop episodes whose teacher rollout has more steps than this.
pub const CITYNAV_MAX_TEACHER_STEPS: usize = 500;

/// Public evaluators disagree on distances; the profile is recorded in every result file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// RACO's paper and HETT (`multiagent/env.py`, `CityNavBatch._eval_item` / `eval_metrics`):
    /// all distances in xy, SR = NE ≤ 20, OSR over the path, SPL with ℓ* from the trajectory's
    /// first point; one pose per action step.
    #[default]
    #[serde(rename = "hett_2d")]
    Hett2d,
    /// CityNav's MGP evaluator (`gsamllavanav/evaluate.py::eval_goal_predictor`): xy, ≤ 20, no
    /// SPL; episodes with a teacher rollout over 500 steps dropped.
    CitynavMgp,
    /// CityNav's VLN-CE evaluator (`vlnce/evaluate.py::eval_policy`): NE and SR in 3-D with
    /// < 20 m, OSR in xy ≤ 20, no SPL; episodes with a teacher rollout over 500 steps dropped.
    CitynavVlnce,
    /// Ours, no peer: everything in 3-D with ≤ 20 m, SPL in 3-D.
    #[serde(rename = "diagnostic_3d")]
    Diagnostic3d,
}

/// How a profile turns a trajectory into numbers, written into every result file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Conventions {
    /// The evaluator the profile follows (file and function), or "ours".
    pub peer: String,
    pub goal: String,
    pub sampling: String,
    pub shortest_path: String,
    pub episode_filter: String,
}

impl Profile {
    pub const ALL: [Profile; 4] = [
        Profile::Hett2d,
        Profile::CitynavMgp,
        Profile::CitynavVlnce,
        Profile::Diagnostic3d,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Profile::Hett2d => "hett_2d",
            Profile::CitynavMgp => "citynav_mgp",
            Profile::CitynavVlnce => "citynav_vlnce",
            Profile::Diagnostic3d => "diagnostic_3d",
        }
    }

    pub fn parse(s: &str) -> Option<Profile> {
        Profile::ALL.into_iter().find(|p| p.as_str() == s)
    }

    /// Whether the profile's evaluator computes SPL (neither of CityNav's does).
    pub fn has_spl(self) -> bool {
        matches!(self, Profile::Hett2d | Profile::Diagnostic3d)
    }

    /// Whether the evaluator sees one pose per action step (HETT's agent logs one per step of
    /// up to `move_iteration` moves): a trajectory with `action_ends` is sampled at them.
    pub fn per_action_step(self) -> bool {
        matches!(self, Profile::Hett2d)
    }

    /// The most teacher-rollout steps an episode may have to be scored (CityNav's filter).
    pub fn teacher_step_limit(self) -> Option<usize> {
        match self {
            Profile::CitynavMgp | Profile::CitynavVlnce => Some(CITYNAV_MAX_TEACHER_STEPS),
            Profile::Hett2d | Profile::Diagnostic3d => None,
        }
    }

    fn three_d(self) -> bool {
        matches!(self, Profile::CitynavVlnce | Profile::Diagnostic3d)
    }

    pub fn conventions(self) -> Conventions {
        let peer = match self {
            Profile::Hett2d => "HETT multiagent/env.py CityNavBatch._eval_item / eval_metrics",
            Profile::CitynavMgp => "CityNav gsamllavanav/evaluate.py eval_goal_predictor",
            Profile::CitynavVlnce => "CityNav vlnce/evaluate.py eval_policy",
            Profile::Diagnostic3d => "ours (no peer)",
        };
        let sampling = if self.per_action_step() {
            "one pose per action step: the first point, the point ending each action step (action_ends), the last point; every point when the trajectory has no action_ends"
        } else {
            "every logged point"
        };
        let shortest_path = match self {
            Profile::Hett2d => "xy distance from the trajectory's first point to the goal",
            Profile::Diagnostic3d => {
                "3-D distance from the trajectory's first point, taken at the altitude of the second (the descent to flight altitude is set, not flown), to the goal"
            }
            Profile::CitynavMgp | Profile::CitynavVlnce => "none (no SPL)",
        };
        let episode_filter = match self.teacher_step_limit() {
            Some(n) => format!(
                "episodes whose teacher rollout has more than {n} actions (one per recorded human pose: a move per step between poses, then STOP) are not scored"
            ),
            None => "none".into(),
        };
        Conventions {
            peer: peer.into(),
            goal: "the target object's position (objects.json), not the record's target_positions"
                .into(),
            sampling: sampling.into(),
            shortest_path: shortest_path.into(),
            episode_filter,
        }
    }
}

/// Which object an episode's ô is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Association {
    /// The paper's protocol: the method's `predicted_object_id` when it gives one, else the rule.
    #[default]
    Claim,
    /// The post-hoc same-type rule for every episode, whatever the method claims (to compare
    /// with methods that name no object).
    Rule,
}

impl Association {
    pub const ALL: [Association; 2] = [Association::Claim, Association::Rule];

    pub fn as_str(self) -> &'static str {
        match self {
            Association::Claim => "claim",
            Association::Rule => "rule",
        }
    }

    pub fn parse(s: &str) -> Option<Association> {
        Association::ALL.into_iter().find(|a| a.as_str() == s)
    }

    /// The rule in words, for result files.
    pub fn description(self) -> &'static str {
        match self {
            Association::Claim => {
                "method's claim: predicted_object_id when given; else the candidate-pool object nearest to x_T by 2-D distance to its geometry (centre for cars, footprint polygon for region types, 0 inside), ties to the smaller id; none if the pool is empty"
            }
            Association::Rule => {
                "post-hoc rule (any predicted_object_id ignored): the candidate-pool object nearest to x_T by 2-D distance to its geometry (centre for cars, footprint polygon for region types, 0 inside), ties to the smaller id; none if the pool is empty"
            }
        }
    }
}

/// Where ô came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AssocSource {
    Predicted,
    Rule,
    None,
}

/// Everything measured on one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    pub episode_id: EpisodeId,
    pub object_type: ObjectType,
    pub ne_m: f64,
    pub sr: bool,
    pub osr: bool,
    pub spl: Option<f64>,
    pub zone: bool,
    pub osa: bool,
    pub isr: bool,
    pub fvr: bool,
    /// The target is in view and unoccluded from the stop pose ([`stop_visible`]); false
    /// until [`EpisodeMetrics::set_visible`] is called (and in result files written before
    /// the field existed).
    #[serde(default)]
    pub visible: bool,
    /// Visible · OSA.
    #[serde(default)]
    pub visr: bool,
    pub assoc_object_id: Option<i64>,
    pub assoc_distance_m: Option<f64>,
    pub assoc_source: AssocSource,
    /// 2-D distance from x_T to the target's geometry (the quantity the zone thresholds).
    pub zone_distance_m: f64,
    /// L and ℓ* of SPL, in the profile's dimension (xy for the 2-D profiles, 3-D otherwise),
    /// over the scored points.
    pub path_length_m: f64,
    pub shortest_path_m: f64,
    pub final_xyz: [f64; 3],
}

impl EpisodeMetrics {
    /// Sets Visible, and VISR = Visible · OSA.
    pub fn set_visible(&mut self, visible: bool) {
        self.visible = visible;
        self.visr = visible && self.osa;
    }

    /// The first figure that is not a finite number, by its field name. Inputs are finite and
    /// within `model::MAX_COORD_M`, so none should be; a result file cannot carry one (JSON
    /// has no NaN or infinity, and `null` is not a number a reader can compare).
    pub fn first_non_finite(&self) -> Option<&'static str> {
        let [x, y, z] = self.final_xyz;
        [
            ("ne_m", Some(self.ne_m)),
            ("spl", self.spl),
            ("assoc_distance_m", self.assoc_distance_m),
            ("zone_distance_m", Some(self.zone_distance_m)),
            ("path_length_m", Some(self.path_length_m)),
            ("shortest_path_m", Some(self.shortest_path_m)),
            ("final_xyz[0]", Some(x)),
            ("final_xyz[1]", Some(y)),
            ("final_xyz[2]", Some(z)),
        ]
        .into_iter()
        .find_map(|(name, v)| v.filter(|v| !v.is_finite()).map(|_| name))
    }
}

/// Length of the polyline; 0 (never −0) for fewer than two points.
fn path_length(points: &[[f64; 3]], three_d: bool) -> f64 {
    let total: f64 = points
        .windows(2)
        .map(|w| {
            if three_d {
                xyz_distance_m(w[0], w[1])
            } else {
                xy_distance_m([w[0][0], w[0][1]], [w[1][0], w[1][1]])
            }
        })
        .sum();
    // An empty f64 sum is −0.0.
    total + 0.0
}

fn xy(p: [f64; 3]) -> [f64; 2] {
    [p[0], p[1]]
}

/// The candidate-pool object nearest to `p` (ties to the smaller id), with its distance.
fn nearest_in_pool(rec: &LguviRecord, scene: &PreparedScene, p: [f64; 2]) -> Option<(f64, i64)> {
    let mut best: Option<(f64, i64)> = None;
    for &id in &rec.candidate_pool {
        if let Some(o) = scene.get(id) {
            let d = o.geometry_distance_m(p);
            if best.is_none_or(|(bd, bid)| d < bd || (d == bd && id < bid)) {
                best = Some((d, id));
            }
        }
    }
    best
}

/// Scores one episode. `traj.points` is non-empty (the trajectory parsers guarantee it).
pub fn score_episode(
    profile: Profile,
    association: Association,
    rec: &LguviRecord,
    scene: &PreparedScene,
    traj: &MethodTrajectory,
) -> EpisodeMetrics {
    let target = &scene.objects[rec.target_index];
    let g = [target.xy[0], target.xy[1], target.z];
    let sampled = traj.scored_points(profile.per_action_step());
    let points: &[[f64; 3]] = &sampled;
    let x_t = points.last().copied().unwrap_or(rec.start_xyz);
    let d2 = |p: [f64; 3]| xy_distance_m(xy(p), xy(g));
    let d3 = |p: [f64; 3]| xyz_distance_m(p, g);
    let r = SUCCESS_RADIUS_M;
    let three_d = profile.three_d();
    // ℓ* and L from the trajectory's first point; in 3-D that point is taken at the altitude
    // of the second (every peer sets the flight altitude at the start instead of flying to it).
    let first = match points {
        [p0, p1, ..] if three_d => [p0[0], p0[1], p1[2]],
        [p0, ..] => *p0,
        [] => rec.start_xyz,
    };
    let (l_star, path_len) = if three_d {
        let rest = points.get(1..).unwrap_or(&[]);
        let first_leg = rest.first().map_or(0.0, |&p1| xyz_distance_m(first, p1));
        (
            xyz_distance_m(first, g),
            first_leg + path_length(rest, true),
        )
    } else {
        (xy_distance_m(xy(first), xy(g)), path_length(points, false))
    };
    let (ne_m, sr, osr) = match profile {
        Profile::Hett2d | Profile::CitynavMgp => {
            let ne = d2(x_t);
            (ne, ne <= r, points.iter().any(|&p| d2(p) <= r))
        }
        Profile::CitynavVlnce => {
            let ne = d3(x_t);
            (ne, ne < r, points.iter().any(|&p| d2(p) <= r))
        }
        Profile::Diagnostic3d => {
            let ne = d3(x_t);
            (ne, ne <= r, points.iter().any(|&p| d3(p) <= r))
        }
    };
    let spl = profile
        .has_spl()
        .then(|| f64::from(u8::from(sr)) * l_star / path_len.max(l_star).max(0.01));

    let p = xy(x_t);
    let zone_distance_m = match &rec.zone {
        Zone::CenterRadius { center_xy, .. } => xy_distance_m(*center_xy, p),
        Zone::ContourBuffer { .. } => target.geometry_distance_m(p),
    };
    let zone_radius = match &rec.zone {
        Zone::CenterRadius { radius_m, .. } | Zone::ContourBuffer { radius_m, .. } => *radius_m,
    };
    let zone = zone_distance_m <= zone_radius;

    let claim = match association {
        Association::Claim => traj.predicted_object_id,
        Association::Rule => None,
    };
    let (assoc_object_id, assoc_distance_m, assoc_source) = match claim {
        Some(id) => (
            Some(id),
            scene.get(id).map(|o| o.geometry_distance_m(p)),
            AssocSource::Predicted,
        ),
        None => match nearest_in_pool(rec, scene, p) {
            Some((d, id)) => (Some(id), Some(d), AssocSource::Rule),
            None => (None, None, AssocSource::None),
        },
    };
    let osa = assoc_object_id == Some(rec.object_id);
    let fvr = assoc_object_id.is_some_and(|id| rec.hard_distractors.contains(&id));
    EpisodeMetrics {
        episode_id: rec.episode_id.clone(),
        object_type: rec.object_type,
        ne_m,
        sr,
        osr,
        spl,
        zone,
        osa,
        isr: zone && osa,
        fvr,
        visible: false,
        visr: false,
        assoc_object_id,
        assoc_distance_m,
        assoc_source,
        zone_distance_m,
        path_length_m: path_len,
        shortest_path_m: l_star,
        final_xyz: x_t,
    }
}

/// The camera at the stop pose: x_T's xy (the last logged point, which every profile scores),
/// at [`MethodTrajectory::stop_camera_z`] or x_T's z, yawed by [`MethodTrajectory::stop_yaw`].
pub fn stop_camera(traj: &MethodTrajectory) -> Option<CameraPose> {
    let x_t = traj.points.last()?;
    let z = traj
        .stop_camera_z
        .filter(|z| z.is_finite())
        .unwrap_or(x_t[2]);
    Some(CameraPose::new([x_t[0], x_t[1], z], traj.stop_yaw()))
}

/// Whether the episode's target is visible from the stop pose (false for an empty trajectory).
pub fn stop_visible(
    rec: &LguviRecord,
    perception: &PerceptionScene,
    traj: &MethodTrajectory,
) -> bool {
    stop_camera(traj)
        .and_then(|pose| perception.object_visible(pose, rec.object_id))
        .unwrap_or(false)
}

/// How a metric is shown: a rate in [0, 1] as a percentage (×100), or metres as they are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    Percent,
    Metres,
}

impl Scale {
    /// What a value is multiplied by to be shown.
    pub const fn factor(self) -> f64 {
        match self {
            Scale::Percent => 100.0,
            Scale::Metres => 1.0,
        }
    }

    pub const fn unit(self) -> &'static str {
        match self {
            Scale::Percent => "%",
            Scale::Metres => "m",
        }
    }
}

/// Which way a metric improves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    HigherIsBetter,
    LowerIsBetter,
}

/// One metric of the vocabulary: its name (the key in every result file), how it is shown,
/// which way it improves, and whether it is a per-episode 0/1 indicator (McNemar applies).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Metric {
    pub name: &'static str,
    pub scale: Scale,
    pub direction: Direction,
    pub binary: bool,
}

impl Metric {
    const fn new(name: &'static str, scale: Scale, direction: Direction, binary: bool) -> Metric {
        Metric {
            name,
            scale,
            direction,
            binary,
        }
    }

    /// The metric called `name`, if it is one.
    pub fn by_name(name: &str) -> Option<&'static Metric> {
        ALL_METRICS.iter().find(|m| m.name == name)
    }

    pub const fn unit(&self) -> &'static str {
        self.scale.unit()
    }

    /// `value` as shown: ×100 for a rate, metres as they are.
    pub fn shown(&self, value: f64) -> f64 {
        value * self.scale.factor()
    }

    /// The name with its unit: `NE (m)`, `SR (%)`.
    pub fn label(&self) -> String {
        format!("{} ({})", self.name, self.unit())
    }

    /// The name with the arrow of its better direction: `NE↓`, `SR↑`.
    pub fn arrow(&self) -> String {
        let a = match self.direction {
            Direction::HigherIsBetter => "↑",
            Direction::LowerIsBetter => "↓",
        };
        format!("{}{a}", self.name)
    }
}

pub const NE: Metric = Metric::new("NE", Scale::Metres, Direction::LowerIsBetter, false);
pub const SR: Metric = Metric::new("SR", Scale::Percent, Direction::HigherIsBetter, true);
pub const OSR: Metric = Metric::new("OSR", Scale::Percent, Direction::HigherIsBetter, true);
pub const SPL: Metric = Metric::new("SPL", Scale::Percent, Direction::HigherIsBetter, false);
pub const ZONE_SR: Metric = Metric::new("Zone-SR", Scale::Percent, Direction::HigherIsBetter, true);
pub const OSA: Metric = Metric::new("OSA", Scale::Percent, Direction::HigherIsBetter, true);
pub const ISR: Metric = Metric::new("ISR", Scale::Percent, Direction::HigherIsBetter, true);
pub const FVR: Metric = Metric::new("FVR", Scale::Percent, Direction::LowerIsBetter, true);
pub const VISIBLE: Metric = Metric::new("Visible", Scale::Percent, Direction::HigherIsBetter, true);
pub const VISR: Metric = Metric::new("VISR", Scale::Percent, Direction::HigherIsBetter, true);

/// Every metric, in the order of every table and comparison: navigation, then inspection, then
/// the perception diagnostics.
pub const ALL_METRICS: [Metric; 10] = [NE, SR, OSR, SPL, ZONE_SR, OSA, ISR, FVR, VISIBLE, VISR];

/// The names of [`ALL_METRICS`], in order (the keys of result files).
pub const METRICS: [&str; 10] = {
    let mut names = [""; 10];
    let mut i = 0;
    while i < names.len() {
        names[i] = ALL_METRICS[i].name;
        i += 1;
    }
    names
};

/// How a metric named `name` is shown (×100 for a rate; a name outside the vocabulary as a
/// rate).
pub fn shown(name: &str, value: f64) -> f64 {
    Metric::by_name(name).map_or(value * Scale::Percent.factor(), |m| m.shown(value))
}

/// Whether a metric is a per-episode 0/1 indicator (McNemar applies); a name outside the
/// vocabulary counts as one.
pub fn is_binary(metric: &str) -> bool {
    Metric::by_name(metric).is_none_or(|m| m.binary)
}

/// The per-episode value of a metric column, `None` when the profile does not define it.
pub fn value(m: &EpisodeMetrics, metric: &str) -> Option<f64> {
    let b = |x: bool| Some(f64::from(u8::from(x)));
    match metric {
        "NE" => Some(m.ne_m),
        "SR" => b(m.sr),
        "OSR" => b(m.osr),
        "SPL" => m.spl,
        "Zone-SR" => b(m.zone),
        "OSA" => b(m.osa),
        "ISR" => b(m.isr),
        "FVR" => b(m.fvr),
        "Visible" => b(m.visible),
        "VISR" => b(m.visr),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vocabulary_shows_ne_in_metres_and_rates_in_percent() {
        assert_eq!(
            METRICS,
            [
                "NE", "SR", "OSR", "SPL", "Zone-SR", "OSA", "ISR", "FVR", "Visible", "VISR"
            ]
        );
        assert_eq!(NE.label(), "NE (m)");
        assert_eq!(ZONE_SR.label(), "Zone-SR (%)");
        assert_eq!(shown("NE", 7.5), 7.5);
        assert_eq!(shown("SPL", 0.25), 25.0);
        assert_eq!(
            [NE.arrow(), FVR.arrow(), SR.arrow()],
            ["NE↓", "FVR↓", "SR↑"]
        );
        let binary: Vec<&str> = METRICS.into_iter().filter(|m| is_binary(m)).collect();
        assert_eq!(
            binary,
            [
                "SR", "OSR", "Zone-SR", "OSA", "ISR", "FVR", "Visible", "VISR"
            ]
        );
    }
    use crate::lguvi::{BuildConfig, PreparedScene, build_record};
    use crate::model::{Episode, Pose, Scene, SceneObject, Split};

    fn scene() -> PreparedScene {
        let car = |id: i64, x: f64| SceneObject {
            id,
            name: String::new(),
            object_type: ObjectType::Car,
            position: [x, 0.0, 2.0],
            dimension: [4.0, 2.0, 1.5],
            descriptions: vec![],
            contour: vec![],
        };
        PreparedScene::new(&Scene::new(
            "m".into(),
            vec![car(1, 0.0), car(2, 12.0), car(3, 40.0)],
        ))
    }

    fn record(scene: &PreparedScene) -> LguviRecord {
        let ep = Episode {
            id: EpisodeId {
                map_name: "m".into(),
                object_id: 1,
                desc_id: 0,
            },
            split: Split::ValSeen,
            area: "birmingham".into(),
            block: "1".into(),
            instruction: String::new(),
            trajectory: vec![Pose {
                xyz: [100.0, 0.0, 60.0],
                yaw_rad: 0.0,
                pitch_rad: 0.0,
            }],
            marker_positions: vec![[0.0, 0.0, 2.0]],
            target_position: [0.0, 0.0, 2.0],
            total_score: 0.0,
            dist_marker_to_target: 0.0,
            dist_start_to_target: None,
            record_index: 0,
        };
        build_record(scene, &ep, &BuildConfig::default(), false).expect("builds")
    }

    fn traj(points: Vec<[f64; 3]>, pred: Option<i64>) -> MethodTrajectory {
        MethodTrajectory {
            points,
            predicted_object_id: pred,
            stage_boundaries: vec![],
            action_ends: vec![],
            stop_yaw_rad: None,
            stop_camera_z: None,
        }
    }

    #[test]
    fn hett_2d_values() {
        let s = scene();
        let rec = record(&s);
        // Straight flight from the start to 8 m past the neighbour: 80 m of path.
        let m = score_episode(
            Profile::Hett2d,
            Association::Claim,
            &rec,
            &s,
            &traj(vec![[100.0, 0.0, 60.0], [20.0, 0.0, 50.0]], None),
        );
        assert_eq!((m.ne_m, m.sr, m.osr), (20.0, true, true));
        assert!((m.spl.expect("spl") - 100.0 / 100.0_f64.max(80.0)).abs() < 1e-12);
        // x_T = (20, 0): nearest pool object is car 2 (8 m away), a hard distractor.
        assert_eq!(
            (m.assoc_object_id, m.osa, m.fvr, m.zone, m.isr),
            (Some(2), false, true, true, false)
        );
        let m = score_episode(
            Profile::Hett2d,
            Association::Claim,
            &rec,
            &s,
            &traj(vec![[20.01, 0.0, 50.0]], Some(1)),
        );
        assert_eq!(
            (m.sr, m.zone, m.osa, m.isr, m.fvr),
            (false, false, true, false, false)
        );
        assert_eq!(m.assoc_source, AssocSource::Predicted);
        assert_eq!(m.spl, Some(0.0));
        // Tie at 6 m between cars 1 and 2: the smaller id wins.
        let m = score_episode(
            Profile::Hett2d,
            Association::Claim,
            &rec,
            &s,
            &traj(vec![[6.0, 0.0, 50.0]], None),
        );
        assert_eq!(m.assoc_object_id, Some(1));
    }

    #[test]
    fn profile_names_round_trip() {
        for p in Profile::ALL {
            let json = serde_json::to_string(&p).expect("serialises");
            assert_eq!(json, format!("\"{}\"", p.as_str()));
            assert_eq!(Profile::parse(p.as_str()), Some(p));
        }
    }

    #[test]
    fn three_d_profiles() {
        let s = scene();
        let rec = record(&s);
        let t = traj(vec![[0.0, 0.0, 22.0]], None);
        let vl = score_episode(Profile::CitynavVlnce, Association::Claim, &rec, &s, &t);
        assert_eq!((vl.ne_m, vl.sr, vl.osr), (20.0, false, true));
        let d3 = score_episode(Profile::Diagnostic3d, Association::Claim, &rec, &s, &t);
        assert_eq!((d3.sr, d3.osr), (true, true));
        assert_eq!(
            score_episode(Profile::CitynavMgp, Association::Claim, &rec, &s, &t).spl,
            None
        );
    }
}
