//! The pre-stage correction (paper S1.2), before Stage 1: the gate ρ_pre (one row per
//! episode) and the ranker u_j (one row per runtime anchor) decide whether Stage 1 flies to
//! p(a*), a* = argmax u, instead of the backbone's coarse goal g0.
//!
//! Γ_pre accepts a* when ρ_pre ≥ 0.55, u(a*) ≥ 0.05, Δu = u₍₁₎ − u₍₂₎ ≥ 0 and
//! ‖p(a*) − g0‖ ≤ 80 m (the thresholds are the bundle's, [`Thresholds`]; the 80 m is
//! [`PRE_MAX_SHIFT_M`]). The model-free nearest-type heuristic takes the nearest
//! type-compatible anchor instead, accepted within the same 80 m.

use serde::{Deserialize, Serialize};

use super::context::{
    AnchorSet, AnchorStats, EpisodeContext, cue_onehot, mean_std, ranks, type_onehot,
};
use super::row::{feature_row, flag};
use crate::anchors::Anchor;
use crate::executor::xy_dist;
use crate::models::{ModelName, Models, Thresholds};
use crate::onnx::OrtError;

/// The largest move of the coarse goal the pre-stage accepts (‖p(a*) − g0‖, metres).
pub const PRE_MAX_SHIFT_M: f64 = 80.0;

feature_row! {
    /// The pre-stage gate's row: the anchor set around g0 as a whole.
    pub(crate) struct PreGateRow {
        n_anchors,
        n_type_match,
        frac_type_match,
        cue_none,
        cue_building,
        cue_car,
        cue_ground,
        cue_parking,
        d_nearest_m,
        d_nearest_match_m,
        d_mean_match_m,
        d_std_match_m,
        n_match_within_10m,
        n_match_within_20m,
        n_match_within_40m,
        d_start_goal_m,
        sim_top,
        sim_margin,
        sim_nearest_match,
        sim_rank_nearest_match,
        landmark_mentioned,
        d_goal_landmark_m,
        backbone_score_top,
        backbone_score_margin,
    }
}

feature_row! {
    /// The pre-stage ranker's row of one anchor.
    pub(crate) struct PreRankerRow {
        d_goal_m,
        d_goal_rank,
        d_goal_z,
        d_start_m,
        d_start_minus_goal_start_m,
        cos_bearing_start,
        type_match,
        cue_none,
        is_building,
        is_car,
        is_ground,
        is_parking,
        log_area_m2,
        height_m,
        n_same_type_within_20m,
        n_same_type_within_40m,
        sim,
        sim_rank,
        sim_z,
        sim_minus_top,
        n_lookalikes,
        d_landmark_m,
        d_landmark_rank,
        landmark_mentioned,
        backbone_scored,
        backbone_score,
        backbone_score_rank,
        set_n_anchors,
        set_d_nearest_m,
        set_sim_top,
        set_d_start_goal_m,
        is_nearest_match,
    }
}

/// The pre-stage gate's features, in column order.
pub const PRE_GATE: &[&str] = PreGateRow::NAMES;
/// The pre-stage ranker's features, in column order.
pub const PRE_RANKER: &[&str] = PreRankerRow::NAMES;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PreDecision {
    /// Index into the anchors of a* (argmax u, or the nearest type match for the heuristic).
    pub anchor: Option<usize>,
    pub rho: f64,
    pub u_top: f64,
    pub u_margin: f64,
    pub shift_m: f64,
    pub accepted: bool,
    pub triggered: bool,
}

impl PreDecision {
    /// a* when Stage 1 flies to it (accepted, and the variant acts on the pre-stage).
    pub fn acted(&self) -> Option<usize> {
        self.anchor.filter(|_| self.triggered)
    }
}

/// The pre-stage's decision with the rows it read (for training exports).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PreStage {
    pub decision: PreDecision,
    pub gate_row: Vec<f32>,
    /// One row per anchor, row-major.
    pub ranker_rows: Vec<f32>,
}

/// Whether the pre-stage correction is accepted (Γ_pre of S1.2).
pub fn pre_accept(rho: f64, u_top: f64, u_margin: f64, shift_m: f64, th: &Thresholds) -> bool {
    rho >= th.pre_gate
        && u_top >= th.pre_rank
        && u_margin >= th.pre_margin
        && shift_m <= PRE_MAX_SHIFT_M
}

/// The pre-stage of every episode of a chunk: the rows, then the heuristic's or the models' a*
/// and Γ_pre (with the bundle's thresholds). The models run whenever the bundle has both
/// (shadow mode when the variant does not act), one gate call and one ranker call for the whole
/// chunk; `acts` says whether an accepted a* becomes Stage 1's goal.
pub fn decide_chunk(
    sets: &[&AnchorSet<'_>],
    models: Option<&Models<'_>>,
    heuristic: bool,
    acts: bool,
    log_rows: bool,
) -> Result<Vec<PreStage>, OrtError> {
    let learned =
        models.filter(|m| !heuristic && m.has(ModelName::PreGate) && m.has(ModelName::PreRanker));
    // The rows are built only for the models that read them or for the feature log: without
    // either (RACO-Base, a heuristic) they would be thrown away.
    let rows = learned.is_some() || log_rows;
    let mut stages: Vec<PreStage> = sets
        .iter()
        .map(|set| PreStage {
            decision: PreDecision::default(),
            gate_row: if rows {
                set.ctx.pre_gate(&set.anchors, &set.stats)
            } else {
                Vec::new()
            },
            ranker_rows: if rows {
                set.ctx.pre_ranker(&set.anchors, &set.stats)
            } else {
                Vec::new()
            },
        })
        .collect();
    if let Some(m) = learned {
        // An episode without anchors asks nothing (no rows).
        let asks = |set: &&AnchorSet<'_>| !set.anchors.is_empty();
        let pick = |row: fn(&PreStage) -> &[f32]| -> Vec<&[f32]> {
            sets.iter()
                .zip(&stages)
                .map(|(set, st)| if asks(set) { row(st) } else { &[] })
                .collect()
        };
        let rho = m.predict_chunk(ModelName::PreGate, &pick(|s| &s.gate_row), PRE_GATE.len())?;
        let u = m.predict_chunk(
            ModelName::PreRanker,
            &pick(|s| &s.ranker_rows),
            PRE_RANKER.len(),
        )?;
        for ((st, set), (rho, u)) in stages.iter_mut().zip(sets).zip(rho.iter().zip(&u)) {
            if asks(set) {
                st.decision = learned_decision(set, rho, u, m);
            }
        }
    }
    for (st, set) in stages.iter_mut().zip(sets) {
        if heuristic {
            st.decision = nearest_type(&set.ctx, &set.anchors);
        }
        st.decision.triggered = st.decision.accepted && acts;
    }
    Ok(stages)
}

/// a* = argmax u and Γ_pre from the gate's ρ_pre and the ranker's u of one episode.
fn learned_decision(set: &AnchorSet<'_>, rho: &[f32], u: &[f32], m: &Models<'_>) -> PreDecision {
    let u: Vec<f64> = u.iter().copied().map(f64::from).collect();
    let mut decision = PreDecision {
        rho: rho.first().copied().map_or(0.0, f64::from),
        ..PreDecision::default()
    };
    if let Some((k, top, margin)) = argmax_margin(&u) {
        decision.anchor = Some(k);
        decision.u_top = top;
        decision.u_margin = margin;
        decision.shift_m = set.anchors[k].distance_m;
        decision.accepted = pre_accept(decision.rho, top, margin, decision.shift_m, &m.thresholds);
    }
    decision
}

/// The nearest-type heuristic: the nearest type-compatible anchor to g0 (ties → first),
/// accepted within [`PRE_MAX_SHIFT_M`].
fn nearest_type(ctx: &EpisodeContext<'_>, anchors: &[Anchor]) -> PreDecision {
    let mut pre = PreDecision::default();
    let nearest = anchors
        .iter()
        .enumerate()
        .filter(|(_, a)| a.type_match || ctx.cue().is_none())
        .min_by(|x, y| {
            x.1.distance_m
                .total_cmp(&y.1.distance_m)
                .then(x.0.cmp(&y.0))
        });
    if let Some((k, a)) = nearest {
        pre.anchor = Some(k);
        pre.shift_m = a.distance_m;
        pre.accepted = a.distance_m <= PRE_MAX_SHIFT_M;
    }
    pre
}

/// argmax u (ties → first), u(a*) and the margin to the runner-up (u(a*) itself when alone).
fn argmax_margin(u: &[f64]) -> Option<(usize, f64, f64)> {
    let mut best: Option<usize> = None;
    for (k, &x) in u.iter().enumerate() {
        if best.is_none_or(|b| x > u[b]) {
            best = Some(k);
        }
    }
    let b = best?;
    let second = u
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != b)
        .map(|(_, &x)| x)
        .fold(f64::NEG_INFINITY, f64::max);
    let margin = if second.is_finite() {
        u[b] - second
    } else {
        u[b]
    };
    Some((b, u[b], margin))
}

impl EpisodeContext<'_> {
    /// The pre-stage gate row.
    pub fn pre_gate(&self, anchors: &[Anchor], st: &AnchorStats) -> Vec<f32> {
        let g0 = self.g0;
        let matched: Vec<f64> = anchors
            .iter()
            .filter(|a| a.type_match)
            .map(|a| a.distance_m)
            .collect();
        let (dm, ds) = mean_std(&matched);
        let mut sims: Vec<f64> = st.sim.clone();
        sims.sort_by(|a, b| b.total_cmp(a));
        let nm = self.nearest_match(anchors, g0);
        let mut bs: Vec<f64> = self.object_scores.values().map(|&x| f64::from(x)).collect();
        bs.sort_by(|a, b| b.total_cmp(a));
        let n = anchors.len() as f64;
        let c = cue_onehot(self.cue());
        let lm = self.landmark_mentioned();
        let top_margin = |v: &[f64]| match v {
            [a, b, ..] => a - b,
            _ => 0.0,
        };
        let row = PreGateRow {
            n_anchors: n,
            n_type_match: matched.len() as f64,
            frac_type_match: if n > 0.0 {
                matched.len() as f64 / n
            } else {
                0.0
            },
            cue_none: c[0],
            cue_building: c[1],
            cue_car: c[2],
            cue_ground: c[3],
            cue_parking: c[4],
            d_nearest_m: anchors.first().map_or(0.0, |a| a.distance_m),
            d_nearest_match_m: matched.first().copied().unwrap_or(0.0),
            d_mean_match_m: dm,
            d_std_match_m: ds,
            n_match_within_10m: self.count_match(g0, 10.0),
            n_match_within_20m: self.count_match(g0, 20.0),
            n_match_within_40m: self.count_match(g0, 40.0),
            d_start_goal_m: xy_dist(self.start, g0),
            sim_top: sims.first().copied().unwrap_or(0.0),
            sim_margin: top_margin(&sims),
            sim_nearest_match: nm.map_or(0.0, |(k, _)| st.sim[k]),
            sim_rank_nearest_match: nm.map_or(0.0, |(k, _)| st.sim_rank[k]),
            landmark_mentioned: flag(lm),
            d_goal_landmark_m: if lm { self.d_landmark(g0) } else { 0.0 },
            backbone_score_top: bs.first().copied().unwrap_or(0.0),
            backbone_score_margin: top_margin(&bs),
        };
        let mut out = Vec::with_capacity(PRE_GATE.len());
        row.push_to(&mut out);
        out
    }

    /// The pre-stage ranker rows, one per anchor, row-major.
    pub fn pre_ranker(&self, anchors: &[Anchor], st: &AnchorStats) -> Vec<f32> {
        let g0 = self.g0;
        let d: Vec<f64> = anchors.iter().map(|a| a.distance_m).collect();
        let d_rank = ranks(&d, false);
        let (dm, ds) = mean_std(&d);
        let (sm, ss) = mean_std(&st.sim);
        let sim_top = st.sim.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let dl_rank = ranks(&st.d_landmark, false);
        let bsv: Vec<f64> = anchors
            .iter()
            .map(|a| {
                self.object_scores
                    .get(&a.index)
                    .map_or(f64::NEG_INFINITY, |&x| f64::from(x))
            })
            .collect();
        let bs_rank = ranks(&bsv, true);
        let nm = self.nearest_match(anchors, g0).map(|x| x.0);
        let lm = self.landmark_mentioned();
        let sg = xy_dist(self.start, g0);
        let bearing = |p: [f64; 2]| (p[1] - self.start[1]).atan2(p[0] - self.start[0]);
        let mut out = Vec::with_capacity(anchors.len() * PRE_RANKER.len());
        for (k, a) in anchors.iter().enumerate() {
            let o = &self.scene.objects[a.index];
            let t = type_onehot(o.object_type);
            let ds_a = xy_dist(self.start, o.reference);
            let scored = bsv[k].is_finite();
            PreRankerRow {
                d_goal_m: a.distance_m,
                d_goal_rank: d_rank[k],
                d_goal_z: if ds > 0.0 {
                    (a.distance_m - dm) / ds
                } else {
                    0.0
                },
                d_start_m: ds_a,
                d_start_minus_goal_start_m: ds_a - sg,
                cos_bearing_start: (bearing(o.reference) - bearing(g0)).cos(),
                type_match: flag(a.type_match),
                cue_none: flag(self.cue().is_none()),
                is_building: t[0],
                is_car: t[1],
                is_ground: t[2],
                is_parking: t[3],
                log_area_m2: o.area_m2.max(1e-3).ln(),
                height_m: o.dimension[2],
                n_same_type_within_20m: self.same_type_within(a.index, 20.0),
                n_same_type_within_40m: self.same_type_within(a.index, 40.0),
                sim: st.sim[k],
                sim_rank: st.sim_rank[k],
                sim_z: if ss > 0.0 { (st.sim[k] - sm) / ss } else { 0.0 },
                sim_minus_top: st.sim[k] - sim_top,
                n_lookalikes: st.lookalikes[k],
                d_landmark_m: if lm { st.d_landmark[k] } else { 0.0 },
                d_landmark_rank: if lm { dl_rank[k] } else { 0.0 },
                landmark_mentioned: flag(lm),
                backbone_scored: flag(scored),
                backbone_score: if scored { bsv[k] } else { 0.0 },
                backbone_score_rank: if scored { bs_rank[k] } else { 1.0 },
                set_n_anchors: anchors.len() as f64,
                set_d_nearest_m: d.first().copied().unwrap_or(0.0),
                set_sim_top: sim_top,
                set_d_start_goal_m: sg,
                is_nearest_match: flag(nm == Some(k)),
            }
            .push_to(&mut out);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pre_stage_rule_boundaries() {
        let th = Thresholds::default();
        assert!(pre_accept(0.55, 0.05, 0.0, 80.0, &th));
        assert!(!pre_accept(0.5499, 0.05, 0.0, 80.0, &th));
        assert!(!pre_accept(0.55, 0.0499, 0.0, 80.0, &th));
        assert!(!pre_accept(0.55, 0.05, -1e-9, 80.0, &th));
        assert!(!pre_accept(0.55, 0.05, 0.0, 80.001, &th));
    }

    #[test]
    fn argmax_takes_the_first_of_ties_and_a_lone_anchor_is_its_own_margin() {
        assert_eq!(argmax_margin(&[0.2, 0.7, 0.7]), Some((1, 0.7, 0.0)));
        assert_eq!(argmax_margin(&[0.4]), Some((0, 0.4, 0.4)));
        assert_eq!(argmax_margin(&[]), None);
    }
}
