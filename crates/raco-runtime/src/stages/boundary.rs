//! The boundary correction (paper S1.3), at the Stage-1 → Stage-2 handoff: the boundary gate
//! p_B reads the Stage-1 trajectory, the endpoint x1, the anchor composition around it and the
//! selector's score distribution ([`super::selector`]). When p_B > τ_B (paper 0.7934, the
//! bundle's [`crate::models::Thresholds::boundary_gate`]) the `top_score` picker takes the best-scoring anchor
//! at most [`BOUNDARY_ADMISSIBLE_M`] from the UAV and RACO replans toward it, until within
//! [`REPLAN_TOLERANCE_M`] or after [`REPLAN_MAX_STEPS`] extra coarse steps (within the action
//! budget). Otherwise Stage 2 starts from the original handoff.

use lguvi_core::model::ObjectType;
use serde::{Deserialize, Serialize};

use super::context::{
    AnchorSet, AnchorStats, EpisodeContext, cue_onehot, mean_std, ranks, type_onehot,
};
use super::pre::PreDecision;
use super::row::{feature_row, flag};
use crate::anchors::Anchor;
use crate::executor::{Flight, Stage, xy_dist};
use crate::models::{ModelName, Models};
use crate::onnx::OrtError;

/// The `top_score` picker only takes anchors this close to the UAV (metres).
pub const BOUNDARY_ADMISSIBLE_M: f64 = 80.0;
/// The replan ends once this close to p(a_B*) (metres)…
pub const REPLAN_TOLERANCE_M: f64 = 8.0;
/// … or after this many extra coarse steps.
pub const REPLAN_MAX_STEPS: usize = 8;

feature_row! {
    /// The boundary gate's row.
    pub(crate) struct BoundaryGateRow {
        s1_path_m,
        s1_displacement_m,
        s1_straightness,
        s1_turns,
        s1_steps,
        s1_reached,
        d_x1_goal_m,
        d_x1_g0_m,
        pre_triggered,
        pre_rho,
        pre_u_top,
        pre_u_margin,
        d_x1_pre_anchor_m,
        n_match_within_20m_x1,
        n_match_within_40m_x1,
        n_building_40m_x1,
        n_car_40m_x1,
        n_ground_40m_x1,
        n_parking_40m_x1,
        type_entropy_anchors,
        anchor_spread_m,
        sel_top,
        sel_margin,
        sel_entropy,
        sel_rank_nearest,
        d_x1_sel_top_m,
        sel_nearest,
        d_x1_nearest_match_m,
        sim_nearest_match_x1,
        sim_top,
        landmark_mentioned,
        d_x1_landmark_m,
        actions_used,
        actions_left,
        cue_none,
        cue_building,
        cue_car,
        cue_ground,
        cue_parking,
        n_admissible,
    }
}

/// The boundary gate's features, in column order.
pub const BOUNDARY_GATE: &[&str] = BoundaryGateRow::NAMES;

/// State at the Stage-1 → Stage-2 boundary that the boundary gate reads.
pub struct BoundaryState<'a> {
    pub flight: &'a Flight,
    pub stage1_from: usize,
    pub stage1_goal: [f64; 2],
    pub stage1_steps: usize,
    pub stage1_reached: bool,
    pub pre: &'a PreDecision,
    /// Selector scores per anchor (empty without a selector).
    pub sel: &'a [f64],
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct BoundaryDecision {
    pub prob: f64,
    pub fired: bool,
    pub anchor: Option<usize>,
    pub triggered: bool,
    pub steps: usize,
    pub reached: bool,
}

impl BoundaryDecision {
    /// a_B* when the replan flew toward it.
    pub fn acted(&self) -> Option<usize> {
        self.anchor.filter(|_| self.triggered)
    }

    /// The bounded replan toward `target(a_B*)`, when the gate fired and the picker found an
    /// admissible anchor (the caller calls it only when the variant acts on the boundary).
    pub fn replan(&mut self, flight: &mut Flight, target: impl Fn(usize) -> [f64; 2]) {
        if let (true, Some(k)) = (self.fired, self.anchor) {
            self.triggered = true;
            flight.begin(Stage::Replan);
            let r = flight.fly_to(target(k), REPLAN_TOLERANCE_M, REPLAN_MAX_STEPS);
            self.steps = r.steps;
            self.reached = r.reached;
        }
    }
}

/// The boundary's decision with the row it read (for training exports).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BoundaryStage {
    pub decision: BoundaryDecision,
    pub row: Vec<f32>,
}

/// The `top_score` picker: the best-scoring anchor at most 80 m from the UAV (ties → first).
pub fn boundary_pick(scores: &[f64], distances_m: &[f64]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (k, (&s, &d)) in scores.iter().zip(distances_m).enumerate() {
        if d <= BOUNDARY_ADMISSIBLE_M && s.is_finite() && best.is_none_or(|b| s > scores[b]) {
            best = Some(k);
        }
    }
    best
}

/// The boundary gate p_B of every episode of a chunk, in one call (whenever the bundle has it:
/// shadow mode in variants that do not act) and, with selector scores, the picker's a_B*.
pub fn decide_chunk(
    states: &[(&AnchorSet<'_>, BoundaryState<'_>)],
    models: Option<&Models<'_>>,
) -> Result<Vec<BoundaryStage>, OrtError> {
    let rows: Vec<Vec<f32>> = states
        .iter()
        .map(|(set, s)| set.ctx.boundary_gate(&set.anchors, &set.stats, s))
        .collect();
    let gate = match models.filter(|m| m.has(ModelName::BoundaryGate)) {
        Some(m) => {
            let rows: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
            let p = m.predict_chunk(ModelName::BoundaryGate, &rows, BOUNDARY_GATE.len())?;
            Some((m.thresholds.boundary_gate, p))
        }
        None => None,
    };
    Ok(rows
        .into_iter()
        .enumerate()
        .map(|(i, row)| {
            let mut decision = BoundaryDecision::default();
            if let Some((threshold, p)) = &gate {
                let (set, s) = &states[i];
                decision.prob = p[i].first().copied().map_or(0.0, f64::from);
                decision.fired = decision.prob > *threshold;
                decision.anchor = pick(set, s);
            }
            BoundaryStage { decision, row }
        })
        .collect())
}

/// The `top_score` picker's a_B* around x1 (none without selector scores).
fn pick(set: &AnchorSet<'_>, s: &BoundaryState<'_>) -> Option<usize> {
    if s.sel.is_empty() {
        return None;
    }
    let x1 = s.flight.xy();
    let d: Vec<f64> = (0..set.anchors.len())
        .map(|k| xy_dist(set.reference(k), x1))
        .collect();
    boundary_pick(s.sel, &d)
}

fn softmax_entropy(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = v.iter().map(|x| (x - m).exp()).collect();
    let s: f64 = e.iter().sum();
    -e.iter()
        .map(|x| x / s)
        .filter(|p| *p > 0.0)
        .map(|p| p * p.ln())
        .sum::<f64>()
}

/// Entropy of the anchors' type distribution.
fn type_entropy(ctx: &EpisodeContext<'_>, anchors: &[Anchor]) -> f64 {
    let mut counts = [0.0f64; 4];
    for a in anchors {
        counts[type_onehot(ctx.scene.objects[a.index].object_type)
            .iter()
            .position(|&x| x > 0.0)
            .unwrap_or(0)] += 1.0;
    }
    let n = anchors.len().max(1) as f64;
    -counts
        .iter()
        .map(|c| c / n)
        .filter(|p| *p > 0.0)
        .map(|p| p * p.ln())
        .sum::<f64>()
}

/// √(σ_x² + σ_y²) of the anchors' reference points.
fn spread(ctx: &EpisodeContext<'_>, anchors: &[Anchor]) -> f64 {
    let axis = |i: usize| {
        mean_std(
            &anchors
                .iter()
                .map(|a| ctx.scene.objects[a.index].reference[i])
                .collect::<Vec<_>>(),
        )
        .1
    };
    let (sx, sy) = (axis(0), axis(1));
    (sx * sx + sy * sy).sqrt()
}

/// The selector's score distribution as the gate reads it; all 0 without scores.
#[derive(Default)]
struct SelectorSummary {
    top: f64,
    margin: f64,
    entropy: f64,
    rank_nearest: f64,
    d_top_m: f64,
    nearest: f64,
}

/// `dq`: each anchor's distance to x1.
fn selector_summary(sel: &[f64], dq: &[f64]) -> SelectorSummary {
    let n = dq.len();
    if sel.len() != n || n == 0 {
        return SelectorSummary::default();
    }
    let nearest = (0..n).min_by(|&a, &b| dq[a].total_cmp(&dq[b]).then(a.cmp(&b)));
    let r = ranks(sel, true);
    let top = (0..n)
        .max_by(|&a, &b| sel[a].total_cmp(&sel[b]).then(b.cmp(&a)))
        .unwrap_or(0);
    let mut sorted = sel.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    SelectorSummary {
        top: sorted[0],
        margin: sorted.get(1).map_or(0.0, |x| sorted[0] - x),
        entropy: softmax_entropy(sel),
        rank_nearest: nearest.map_or(0.0, |k| r[k]),
        d_top_m: dq[top],
        nearest: nearest.map_or(0.0, |k| sel[k]),
    }
}

impl EpisodeContext<'_> {
    /// The boundary gate row.
    pub fn boundary_gate(
        &self,
        anchors: &[Anchor],
        st: &AnchorStats,
        s: &BoundaryState<'_>,
    ) -> Vec<f32> {
        let f = s.flight;
        let x1 = f.xy();
        let from = s.stage1_from.min(f.poses.len().saturating_sub(1));
        let p0 = f.poses.get(from.saturating_sub(1)).map_or(x1, |p| p.xy());
        let path = f.path_length_from(from);
        let disp = xy_dist(p0, x1);
        let c = cue_onehot(self.cue());
        let by_type = |t| self.index.count_within(x1, 40.0, Some(t)) as f64;
        let dq: Vec<f64> = (0..anchors.len())
            .map(|k| xy_dist(self.reference(anchors, k), x1))
            .collect();
        let sel = selector_summary(s.sel, &dq);
        let nm = self.nearest_match(anchors, x1);
        let lm = self.landmark_mentioned();
        let pre = s.pre;
        let row = BoundaryGateRow {
            s1_path_m: path,
            s1_displacement_m: disp,
            s1_straightness: if path > 0.0 { disp / path } else { 0.0 },
            s1_turns: f.turns as f64,
            s1_steps: s.stage1_steps as f64,
            s1_reached: flag(s.stage1_reached),
            d_x1_goal_m: xy_dist(x1, s.stage1_goal),
            d_x1_g0_m: xy_dist(x1, self.g0),
            pre_triggered: flag(pre.triggered),
            pre_rho: pre.rho,
            pre_u_top: pre.u_top,
            pre_u_margin: pre.u_margin,
            d_x1_pre_anchor_m: pre
                .anchor
                .map_or(0.0, |k| xy_dist(self.reference(anchors, k), x1)),
            n_match_within_20m_x1: self.count_match(x1, 20.0),
            n_match_within_40m_x1: self.count_match(x1, 40.0),
            n_building_40m_x1: by_type(ObjectType::Building),
            n_car_40m_x1: by_type(ObjectType::Car),
            n_ground_40m_x1: by_type(ObjectType::Ground),
            n_parking_40m_x1: by_type(ObjectType::Parking),
            type_entropy_anchors: type_entropy(self, anchors),
            anchor_spread_m: spread(self, anchors),
            sel_top: sel.top,
            sel_margin: sel.margin,
            sel_entropy: sel.entropy,
            sel_rank_nearest: sel.rank_nearest,
            d_x1_sel_top_m: sel.d_top_m,
            sel_nearest: sel.nearest,
            d_x1_nearest_match_m: nm.map_or(0.0, |x| x.1),
            sim_nearest_match_x1: nm.map_or(0.0, |(k, _)| st.sim[k]),
            sim_top: st.sim.iter().copied().fold(0.0, f64::max),
            landmark_mentioned: flag(lm),
            d_x1_landmark_m: if lm { self.d_landmark(x1) } else { 0.0 },
            actions_used: f.actions_used as f64,
            actions_left: f.actions_left() as f64,
            cue_none: c[0],
            cue_building: c[1],
            cue_car: c[2],
            cue_ground: c[3],
            cue_parking: c[4],
            n_admissible: dq.iter().filter(|d| **d <= BOUNDARY_ADMISSIBLE_M).count() as f64,
        };
        let mut out = Vec::with_capacity(BOUNDARY_GATE.len());
        row.push_to(&mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundary_picker_respects_80m() {
        assert_eq!(
            boundary_pick(&[0.9, 0.5, 0.7], &[80.01, 10.0, 80.0]),
            Some(2)
        );
        assert_eq!(boundary_pick(&[0.9], &[81.0]), None);
        assert_eq!(boundary_pick(&[0.5, 0.5], &[1.0, 1.0]), Some(0));
        assert_eq!(boundary_pick(&[], &[]), None);
    }

    #[test]
    fn selector_summary_is_zero_without_scores() {
        let s = selector_summary(&[], &[3.0, 4.0]);
        assert_eq!(
            (s.top, s.margin, s.entropy, s.d_top_m),
            (0.0, 0.0, 0.0, 0.0)
        );
        let s = selector_summary(&[0.1, 0.9], &[3.0, 4.0]);
        assert_eq!((s.top, s.d_top_m, s.nearest), (0.9, 4.0, 0.1));
        assert!((s.margin - 0.8).abs() < 1e-12);
    }
}
