//! The confirmation stage (issue 16), after the terminal step, before the stop is final.
//!
//! At the terminal state x_T the candidates are the runtime-map objects the camera sees there:
//! in view and unoccluded from the stop pose (x_T at the UAV's altitude and its yaw) under the
//! shared perception model ([`lguvi_core::perception`]: frustum, occlusion by extruded
//! footprints), built from RACO's runtime map ([`crate::view::SceneView`]) — never from ground
//! truth. Each candidate gets one feature row ([`CONFIRM`]): its type compatibility with the
//! parsed type cue, its distance and bearing from x_T, whether x_T is inside its type-aware
//! inspection zone (LG-UVI's rule applied to the map object: a car's 20 m disc about its
//! centre, a region's footprint buffered by 20 m), the similarity of its image feature to the
//! instruction's text feature and to the anchor `full` would name, its rank among the
//! visible objects, and, when it is an anchor, the selector's score for it. The learned
//! verifier ([`crate::models::ModelName::Confirm`], `confirm.onnx`) gives each row P(target).
//!
//! Decision ([`decide`]): with s the top candidate's score,
//! - **confirm** when s ≥ τ_confirm: its id becomes `predicted_object_id`;
//! - **re-approach** when confirmed, x_T is outside its zone and s > τ_reapproach: up to
//!   [`REAPPROACH_MAX_STEPS`] coarse steps (executor actions, within the budget) toward its
//!   reference point p(a), ending as soon as the UAV is inside its zone;
//! - **abstain** otherwise: RACO names no object (`predicted_object_id` none; ô then follows
//!   the post-hoc rule), whatever `full` would have claimed. *Decided before any number was
//!   seen*: abstaining drops full's claim, as issue 16 asks ("no id: the post-hoc rule applies").
//!
//! The stage reads only what [`ConfirmState`] holds: the runtime map and its perception
//! scene, RACO's anchors and decisions, and its own flight. None of these holds a target id,
//! position or label.

use lguvi_core::perception::{CameraPose, PerceptionScene};
use serde::{Deserialize, Serialize};

use super::boundary::BoundaryDecision;
use super::context::{AnchorSet, mean_std, ranks, similarity, type_onehot};
use super::pre::PreDecision;
use super::row::{feature_row, flag};
use super::terminal::TerminalDecision;
use crate::executor::{Flight, Stage, xy_dist};
use crate::models::{ModelName, Models};
use crate::onnx::OrtError;
use crate::view::MapObject;

/// The inspection zone's radius (LG-UVI's 20 m: `lguvi_core::lguvi::BuildConfig::zone_radius_m`).
pub const ZONE_RADIUS_M: f64 = 20.0;

/// The most coarse steps a re-approach flies.
pub const REAPPROACH_MAX_STEPS: usize = 2;

feature_row! {
    /// The verifier's row of one candidate (an object visible from x_T).
    pub(crate) struct ConfirmRow {
        type_match,
        cue_none,
        type_building,
        type_car,
        type_ground,
        type_parking,
        d_xt_m,
        d_zone_m,
        in_zone,
        bearing_cos,
        bearing_sin,
        d_rank,
        zone_rank,
        unoccluded_fraction,
        n_visible,
        n_visible_match,
        sim_text,
        sim_rank,
        sim_z,
        sim_gap,
        lookalikes_visible,
        sim_claim,
        is_claim,
        claim_any,
        is_pre_anchor,
        is_boundary_anchor,
        is_anchor,
        sel_score,
        sel_is_top,
        backbone_score,
        d_g0_m,
        d_landmark_m,
        terminal_applied,
        boundary_triggered,
        pre_triggered,
        actions_left,
    }
}

/// The verifier's features, in column order.
pub const CONFIRM: &[&str] = ConfirmRow::NAMES;

/// What the confirmation stage reads at x_T.
pub struct ConfirmState<'a> {
    pub flight: &'a Flight,
    pub percept: &'a PerceptionScene,
    pub pre: &'a PreDecision,
    pub boundary: &'a BoundaryDecision,
    pub terminal: &'a TerminalDecision,
    /// The selector's scores over the anchors (empty without a selector).
    pub sel: &'a [f64],
    /// The anchor `full` names ([`crate::runner::ClaimSource`]), an index into the anchors.
    pub claim: Option<usize>,
}

/// What the stage did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ConfirmOutcome {
    Confirmed,
    Reapproached,
    #[default]
    Abstained,
}

/// One candidate and the verifier's score for it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConfirmCandidate {
    pub object_id: i64,
    pub score: f64,
}

/// The per-episode decision record of the confirmation stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ConfirmDecision {
    pub outcome: ConfirmOutcome,
    /// The confirmed object (none when abstaining).
    pub object_id: Option<i64>,
    /// The top candidate's score (0 without candidates).
    pub score: f64,
    /// Every candidate visible from x_T with its score, in the order of the object ids.
    pub candidates: Vec<ConfirmCandidate>,
    /// Whether x_T (before any re-approach) is inside the confirmed object's zone.
    pub in_zone: bool,
    /// Coarse steps of the re-approach (0 unless re-approached).
    pub reapproach_steps: usize,
}

/// The stage's rows at x_T: one per candidate, with the candidates' map indices.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ConfirmRows {
    /// Index into the scene's objects of each candidate, by ascending id.
    pub objects: Vec<usize>,
    /// The candidates' object ids (ascending).
    pub object_ids: Vec<i64>,
    /// One row per candidate, row-major ([`CONFIRM`]).
    pub rows: Vec<f32>,
}

/// The distance from `p` to the object's inspection zone's core: 0 inside a region's
/// footprint, else to its contour; to a car's centre (LG-UVI's membership rule is this ≤ 20 m).
pub fn zone_distance(o: &MapObject, p: [f64; 2]) -> f64 {
    match &o.ring {
        Some(r) => r.distance_m(p),
        None => xy_dist([o.position[0], o.position[1]], p),
    }
}

/// Whether `p` lies in the object's inspection zone.
pub fn in_zone(o: &MapObject, p: [f64; 2]) -> bool {
    zone_distance(o, p) <= ZONE_RADIUS_M
}

/// The candidates and their rows at the flight's end.
pub fn rows(set: &AnchorSet<'_>, s: &ConfirmState<'_>) -> ConfirmRows {
    let ctx = &set.ctx;
    let scene = ctx.scene;
    let f = s.flight;
    let xt = f.xy();
    let seen: Vec<(usize, f64)> = s
        .percept
        .view(CameraPose::new(f.pos, f.yaw_rad))
        .into_iter()
        .filter(|v| v.visible())
        .filter_map(|v| {
            scene
                .index_of(v.object_id)
                .map(|i| (i, v.unoccluded_fraction))
        })
        .collect();
    let n = seen.len();
    if n == 0 {
        return ConfirmRows::default();
    }
    let text = ctx.text.as_deref();
    let sim: Vec<f64> = seen
        .iter()
        .map(|&(i, _)| similarity(scene, i, text))
        .collect();
    let claim_obj = s.claim.map(|k| set.anchors[k].index);
    let claim_app = claim_obj.and_then(|i| scene.objects[i].appearance.as_deref());
    let d_xt: Vec<f64> = seen
        .iter()
        .map(|&(i, _)| xy_dist(scene.objects[i].reference, xt))
        .collect();
    let d_zone: Vec<f64> = seen
        .iter()
        .map(|&(i, _)| zone_distance(&scene.objects[i], xt))
        .collect();
    let (sim_rank, d_rank, zone_rank) = (
        ranks(&sim, true),
        ranks(&d_xt, false),
        ranks(&d_zone, false),
    );
    let (sim_m, sim_sd) = mean_std(&sim);
    let cue = ctx.parsed.cue;
    let matches = |i: usize| cue.is_some_and(|c| scene.objects[i].object_type == c);
    let n_match = seen.iter().filter(|&&(i, _)| matches(i)).count();
    let sel_ok = s.sel.len() == set.anchors.len();
    let sel_top = if sel_ok {
        (0..s.sel.len()).max_by(|&x, &y| s.sel[x].total_cmp(&s.sel[y]).then(y.cmp(&x)))
    } else {
        None
    };
    let anchor_of = |i: usize| set.anchors.iter().position(|a| a.index == i);
    let is_anchor_obj = |k: Option<usize>, i: usize| k.is_some_and(|k| set.anchors[k].index == i);
    let mut out = ConfirmRows {
        objects: seen.iter().map(|s| s.0).collect(),
        object_ids: seen.iter().map(|s| scene.objects[s.0].id).collect(),
        rows: Vec::with_capacity(n * CONFIRM.len()),
    };
    for (c, &(i, unocc)) in seen.iter().enumerate() {
        let o = &scene.objects[i];
        let t = type_onehot(o.object_type);
        let (dx, dy) = (o.reference[0] - xt[0], o.reference[1] - xt[1]);
        let bearing = dy.atan2(dx) - f.yaw_rad;
        let (sim_gap, lookalikes) = gap_and_lookalikes(set, &seen, &sim, c);
        let k = anchor_of(i);
        ConfirmRow {
            type_match: flag(matches(i)),
            cue_none: flag(cue.is_none()),
            type_building: t[0],
            type_car: t[1],
            type_ground: t[2],
            type_parking: t[3],
            d_xt_m: d_xt[c],
            d_zone_m: d_zone[c],
            in_zone: flag(d_zone[c] <= ZONE_RADIUS_M),
            bearing_cos: bearing.cos(),
            bearing_sin: bearing.sin(),
            d_rank: d_rank[c],
            zone_rank: zone_rank[c],
            unoccluded_fraction: unocc,
            n_visible: n as f64,
            n_visible_match: n_match as f64,
            sim_text: sim[c],
            sim_rank: sim_rank[c],
            sim_z: if sim_sd > 0.0 {
                (sim[c] - sim_m) / sim_sd
            } else {
                0.0
            },
            sim_gap: if n > 1 { sim_gap } else { 0.0 },
            lookalikes_visible: lookalikes as f64,
            sim_claim: claim_app.map_or(0.0, |a| similarity(scene, i, Some(a))),
            is_claim: flag(claim_obj == Some(i)),
            claim_any: flag(claim_obj.is_some()),
            is_pre_anchor: flag(is_anchor_obj(s.pre.anchor, i)),
            is_boundary_anchor: flag(is_anchor_obj(s.boundary.anchor, i)),
            is_anchor: flag(k.is_some()),
            sel_score: match k {
                Some(k) if sel_ok => s.sel[k],
                _ => 0.0,
            },
            sel_is_top: flag(k.is_some() && k == sel_top),
            backbone_score: ctx.object_scores.get(&i).map_or(0.0, |&x| f64::from(x)),
            d_g0_m: xy_dist(o.reference, ctx.g0),
            d_landmark_m: ctx.d_landmark(o.reference),
            terminal_applied: flag(s.terminal.applied),
            boundary_triggered: flag(s.boundary.triggered),
            pre_triggered: flag(s.pre.triggered),
            actions_left: f.actions_left() as f64,
        }
        .push_to(&mut out.rows);
    }
    out
}

/// Candidate `c`'s similarity minus the best other visible object's, and its visible
/// look-alikes (same type, similarity within 0.05).
fn gap_and_lookalikes(
    set: &AnchorSet<'_>,
    seen: &[(usize, f64)],
    sim: &[f64],
    c: usize,
) -> (f64, usize) {
    let n = seen.len();
    let objects = &set.ctx.scene.objects;
    let gap = sim[c]
        - (0..n)
            .filter(|&m| m != c)
            .map(|m| sim[m])
            .fold(f64::NEG_INFINITY, f64::max);
    let lookalikes = (0..n)
        .filter(|&m| {
            m != c
                && objects[seen[m].0].object_type == objects[seen[c].0].object_type
                && (sim[m] - sim[c]).abs() < 0.05
        })
        .count();
    (gap, lookalikes)
}

/// The verifier's probabilities for the candidates of every episode of a chunk (one call).
pub fn score_chunk(rows: &[&ConfirmRows], models: &Models<'_>) -> Result<Vec<Vec<f32>>, OrtError> {
    let r: Vec<&[f32]> = rows.iter().map(|x| x.rows.as_slice()).collect();
    models.predict_chunk(ModelName::Confirm, &r, CONFIRM.len())
}

/// The decision from the candidates' scores `p` against τ_confirm and τ_reapproach; the
/// re-approach target is the confirmed object's reference point when it is to fly.
pub fn decide(
    set: &AnchorSet<'_>,
    cands: &ConfirmRows,
    p: &[f32],
    xt: [f64; 2],
    tau_confirm: f64,
    tau_reapproach: f64,
) -> (ConfirmDecision, Option<usize>) {
    let scene = set.ctx.scene;
    let candidates: Vec<ConfirmCandidate> = cands
        .objects
        .iter()
        .zip(p)
        .map(|(&i, &s)| ConfirmCandidate {
            object_id: scene.objects[i].id,
            score: f64::from(s),
        })
        .collect();
    // The top candidate: the highest score, ties to the smaller id (the candidates' order).
    let mut top: Option<usize> = None;
    for (c, x) in candidates.iter().enumerate() {
        if top.is_none_or(|t| x.score > candidates[t].score) {
            top = Some(c);
        }
    }
    let mut d = ConfirmDecision {
        score: top.map_or(0.0, |t| candidates[t].score),
        candidates,
        ..ConfirmDecision::default()
    };
    let Some(t) = top.filter(|&t| d.candidates[t].score >= tau_confirm) else {
        return (d, None);
    };
    let obj = cands.objects[t];
    d.outcome = ConfirmOutcome::Confirmed;
    d.object_id = Some(scene.objects[obj].id);
    d.in_zone = in_zone(&scene.objects[obj], xt);
    let fly = (!d.in_zone && d.score > tau_reapproach).then_some(obj);
    (d, fly)
}

/// The bounded re-approach toward object `obj`'s reference point: coarse steps (each one
/// action of the budget) until the UAV is in its zone, [`REAPPROACH_MAX_STEPS`] steps or the
/// budget; returns the steps flown.
pub fn reapproach(flight: &mut Flight, o: &MapObject) -> usize {
    if flight.actions_left() == 0 || in_zone(o, flight.xy()) {
        return 0;
    }
    flight.begin(Stage::Confirm);
    let mut steps = 0;
    while steps < REAPPROACH_MAX_STEPS && !in_zone(o, flight.xy()) {
        if !flight.coarse_step(o.reference) {
            break;
        }
        steps += 1;
    }
    steps
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use lguvi_core::model::{ObjectType, Pose, Scene, SceneObject};

    use super::*;
    use crate::anchors::AnchorIndex;
    use crate::stages::context::EpisodeContext;
    use crate::view::SceneView;

    fn object(id: i64, t: ObjectType, at: [f64; 2], size: [f64; 3]) -> SceneObject {
        let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
        let contour = if t.is_region() {
            vec![
                [at[0] - hx, at[1] - hy],
                [at[0] + hx, at[1] - hy],
                [at[0] + hx, at[1] + hy],
                [at[0] - hx, at[1] + hy],
            ]
        } else {
            Vec::new()
        };
        SceneObject {
            id,
            name: String::new(),
            object_type: t,
            position: [at[0], at[1], size[2] / 2.0],
            dimension: size,
            descriptions: Vec::new(),
            contour,
        }
    }

    /// A hand-built map (ground at 0, flights at 50 m): cars 1 and 2 in view, a 40 m building
    /// 3 in view, car 4 behind that building (occluded from x_T = the origin), car 5 outside
    /// the 100 m footprint.
    fn scene() -> SceneView {
        let car = [4.0, 2.0, 1.5];
        let objects = vec![
            object(1, ObjectType::Car, [10.0, 0.0], car),
            object(2, ObjectType::Car, [30.0, 5.0], car),
            object(3, ObjectType::Building, [-20.0, 0.0], [10.0, 10.0, 40.0]),
            object(4, ObjectType::Car, [-32.0, 0.0], car),
            object(5, ObjectType::Car, [200.0, 0.0], car),
        ];
        SceneView::from_scene(&Scene::new("hand_built".into(), objects), None)
    }

    #[test]
    fn candidates_are_the_visible_objects_and_the_decision_follows_the_thresholds() {
        let view = scene();
        assert_eq!(view.flight_z, 50.0);
        let index = AnchorIndex::new(&view);
        let parsed = crate::parser::parse("the white car near the tall building");
        assert_eq!(parsed.cue, Some(ObjectType::Car));
        let ctx = EpisodeContext {
            scene: &view,
            index: &index,
            parsed: &parsed,
            start: [0.0, 0.0],
            g0: [0.0, 0.0],
            object_scores: HashMap::new(),
            text: None,
            landmarks: Vec::new(),
            image_dim: 0,
        };
        let set = AnchorSet::new(ctx, true);
        let start = Pose {
            xyz: [0.0, 0.0, 50.0],
            yaw_rad: 0.0,
            pitch_rad: 0.0,
        };
        let mut flight = Flight::new(start, 50.0, 20);
        let percept = crate::view::perception_scene(&view);
        let (pre, boundary, terminal) = Default::default();
        let state = ConfirmState {
            flight: &flight,
            percept: &percept,
            pre: &pre,
            boundary: &boundary,
            terminal: &terminal,
            sel: &[],
            claim: None,
        };
        let c = rows(&set, &state);
        assert_eq!(
            c.object_ids,
            vec![1, 2, 3],
            "occluded car 4, out-of-view car 5"
        );
        assert_eq!(c.rows.len(), 3 * CONFIRM.len());
        let col = |name: &str, k: usize| {
            c.rows[k * CONFIRM.len() + CONFIRM.iter().position(|n| *n == name).unwrap()]
        };
        assert_eq!((col("type_match", 0), col("type_match", 2)), (1.0, 0.0));
        assert_eq!(
            (col("in_zone", 0), col("in_zone", 1), col("in_zone", 2)),
            (1.0, 0.0, 1.0)
        );
        assert_eq!(col("n_visible", 0), 3.0);

        // Abstain below τ_confirm: no id, nothing flown.
        let (d, fly) = decide(&set, &c, &[0.2, 0.6, 0.1], flight.xy(), 0.7, 0.5);
        assert_eq!(
            (d.outcome, d.object_id, fly),
            (ConfirmOutcome::Abstained, None, None)
        );
        assert_eq!(d.candidates.len(), 3);
        assert!((d.score - 0.6).abs() < 1e-6);
        // Confirm car 2 (outside its zone) without re-approach at τ_reapproach 1.
        let (d, fly) = decide(&set, &c, &[0.2, 0.6, 0.1], flight.xy(), 0.5, 1.0);
        assert_eq!(
            (d.outcome, d.object_id, d.in_zone, fly),
            (ConfirmOutcome::Confirmed, Some(2), false, None)
        );
        // ... and with it: at most two coarse steps, ending inside car 2's 20 m disc.
        let (d, fly) = decide(&set, &c, &[0.2, 0.6, 0.1], flight.xy(), 0.5, 0.5);
        assert_eq!(d.object_id, Some(2));
        let obj = fly.expect("a re-approach");
        let used = flight.actions_used;
        let steps = reapproach(&mut flight, &view.objects[obj]);
        assert!((1..=REAPPROACH_MAX_STEPS).contains(&steps));
        assert_eq!(flight.actions_used, used + steps);
        assert!(in_zone(&view.objects[obj], flight.xy()));
        // Already in the zone, or no budget: nothing flown.
        assert_eq!(reapproach(&mut flight, &view.objects[obj]), 0);
        // A tie goes to the smaller id.
        let (d, _) = decide(&set, &c, &[0.6, 0.6, 0.1], [0.0, 0.0], 0.5, 1.0);
        assert_eq!(d.object_id, Some(1));
        // Zones: a region's footprint buffered by 20 m (0 inside), a car's disc about its centre.
        let b = &view.objects[2];
        assert_eq!(zone_distance(b, [-20.0, 0.0]), 0.0);
        assert!(in_zone(b, [-5.0, 0.0]) && !in_zone(b, [5.1, 0.0]));
        assert!(in_zone(&view.objects[0], [29.9, 0.0]) && !in_zone(&view.objects[0], [30.1, 0.0]));
    }
}
