//! RACO's runtime features (paper Table S1), one implementation for the runtime and for
//! training (through `raco-cli features` and `raco_py`).
//!
//! Four groups feed the learned decision modules: the pre-stage gate (one row per episode),
//! the pre-stage ranker (one row per runtime anchor), the boundary gate (one row per episode)
//! and the terminal scorer (one row per scale action α); the candidate selector reads one
//! token per anchor. Each group has an ordered list of named features and a schema hash
//! ([`crate::bundle::schema_hash`]); a bundle trained on another list is refused.
//!
//! Every input is runtime-observable: the instruction (type cue, target-phrase words, proper
//! names matched against map names), the start pose, the backbone's coarse goal, object scores
//! and text feature, the target-agnostic map (types, reference points, footprints, image
//! features), the executed trajectory and RACO's own earlier decisions. Distances are in
//! metres (xy). Ranks are normalised to [0, 1] within the anchor set (0 = first); z-scores are
//! within the set. Missing or invalid values are 0, as in the paper.

use lguvi_core::model::ObjectType;

use crate::anchors::{Anchor, AnchorIndex};
use crate::executor::xy_dist;
use crate::parser::ParsedInstruction;
use crate::view::SceneView;

pub const PRE_GATE: &[&str] = &[
    "n_anchors",
    "n_type_match",
    "frac_type_match",
    "cue_none",
    "cue_building",
    "cue_car",
    "cue_ground",
    "cue_parking",
    "d_nearest_m",
    "d_nearest_match_m",
    "d_mean_match_m",
    "d_std_match_m",
    "n_match_within_10m",
    "n_match_within_20m",
    "n_match_within_40m",
    "d_start_goal_m",
    "sim_top",
    "sim_margin",
    "sim_nearest_match",
    "sim_rank_nearest_match",
    "landmark_mentioned",
    "d_goal_landmark_m",
    "backbone_score_top",
    "backbone_score_margin",
];

pub const PRE_RANKER: &[&str] = &[
    "d_goal_m",
    "d_goal_rank",
    "d_goal_z",
    "d_start_m",
    "d_start_minus_goal_start_m",
    "cos_bearing_start",
    "type_match",
    "cue_none",
    "is_building",
    "is_car",
    "is_ground",
    "is_parking",
    "log_area_m2",
    "height_m",
    "n_same_type_within_20m",
    "n_same_type_within_40m",
    "sim",
    "sim_rank",
    "sim_z",
    "sim_minus_top",
    "n_lookalikes",
    "d_landmark_m",
    "d_landmark_rank",
    "landmark_mentioned",
    "backbone_scored",
    "backbone_score",
    "backbone_score_rank",
    "set_n_anchors",
    "set_d_nearest_m",
    "set_sim_top",
    "set_d_start_goal_m",
    "is_nearest_match",
];

pub const BOUNDARY_GATE: &[&str] = &[
    "s1_path_m",
    "s1_displacement_m",
    "s1_straightness",
    "s1_turns",
    "s1_steps",
    "s1_reached",
    "d_x1_goal_m",
    "d_x1_g0_m",
    "pre_triggered",
    "pre_rho",
    "pre_u_top",
    "pre_u_margin",
    "d_x1_pre_anchor_m",
    "n_match_within_20m_x1",
    "n_match_within_40m_x1",
    "n_building_40m_x1",
    "n_car_40m_x1",
    "n_ground_40m_x1",
    "n_parking_40m_x1",
    "type_entropy_anchors",
    "anchor_spread_m",
    "sel_top",
    "sel_margin",
    "sel_entropy",
    "sel_rank_nearest",
    "d_x1_sel_top_m",
    "sel_nearest",
    "d_x1_nearest_match_m",
    "sim_nearest_match_x1",
    "sim_top",
    "landmark_mentioned",
    "d_x1_landmark_m",
    "actions_used",
    "actions_left",
    "cue_none",
    "cue_building",
    "cue_car",
    "cue_ground",
    "cue_parking",
    "n_admissible",
];

pub const TERMINAL: &[&str] = &[
    "d_t_m",
    "m_geo_m",
    "alpha",
    "move_m",
    "d_after_m",
    "band",
    "u_anchor",
    "u_margin",
    "pre_rho",
    "pre_triggered",
    "boundary_prob",
    "boundary_triggered",
    "replan_reached",
    "replan_steps",
    "n_match_within_20m_anchor",
    "n_match_within_20m_xt",
    "d_xt_nearest_match_m",
    "anchor_is_nearest_match",
    "sim_anchor",
    "sim_top_near_xt",
    "s2_path_m",
    "s2_steps",
    "last_step_m",
    "recent_progress_m",
    "d_xt_x1_m",
    "d_xt_goal_m",
    "sel_anchor",
    "sel_top_is_anchor",
    "cue_none",
    "actions_used",
    "anchor_type_match",
];

/// Scalar parts of a selector token; the token is these followed by the image feature, the
/// text feature, their product and their absolute difference (4 × dim values).
pub const SELECTOR_SCALARS: &[&str] = &[
    "sim",
    "sim_rank",
    "d_query_m",
    "d_query_rank",
    "d_start_m",
    "dx_query_m",
    "dy_query_m",
    "log_area_m2",
    "height_m",
    "n_same_type_within_20m",
    "n_lookalikes",
    "type_match",
    "cue_none",
    "d_landmark_m",
    "landmark_mentioned",
    "backbone_score",
    "backbone_scored",
    "is_building",
    "is_car",
    "is_ground",
    "is_parking",
];

/// The selector's token feature names for image features of `dim` values.
pub fn selector_features(dim: usize) -> Vec<String> {
    let mut v: Vec<String> = SELECTOR_SCALARS.iter().map(|s| s.to_string()).collect();
    for part in ["img", "txt", "prod", "absdiff"] {
        for i in 0..dim {
            v.push(format!("{part}_{i}"));
        }
    }
    v
}

/// Everything about an episode the features need that does not change during it.
pub struct EpisodeContext<'a> {
    pub scene: &'a SceneView,
    pub index: &'a AnchorIndex,
    pub parsed: &'a ParsedInstruction,
    pub start: [f64; 2],
    pub g0: [f64; 2],
    /// Backbone object scores by scene index.
    pub object_scores: std::collections::HashMap<usize, f32>,
    pub text: Option<Vec<f32>>,
    /// Scene indices of map objects named in the instruction.
    pub landmarks: Vec<usize>,
    /// Image feature dimension of the map (0 without image features).
    pub image_dim: usize,
}

/// Per-anchor quantities shared by several groups.
#[derive(Debug, Clone)]
pub struct AnchorStats {
    pub sim: Vec<f64>,
    pub sim_rank: Vec<f64>,
    pub lookalikes: Vec<f64>,
    pub d_landmark: Vec<f64>,
}

fn fin(x: f64) -> f32 {
    if x.is_finite() { x as f32 } else { 0.0 }
}

fn b(x: bool) -> f64 {
    if x { 1.0 } else { 0.0 }
}

fn cue_onehot(c: Option<ObjectType>) -> [f64; 5] {
    let mut v = [0.0; 5];
    let i = match c {
        None => 0,
        Some(ObjectType::Building) => 1,
        Some(ObjectType::Car) => 2,
        Some(ObjectType::Ground) => 3,
        Some(ObjectType::Parking) => 4,
    };
    v[i] = 1.0;
    v
}

fn type_onehot(t: ObjectType) -> [f64; 4] {
    let mut v = [0.0; 4];
    v[match t {
        ObjectType::Building => 0,
        ObjectType::Car => 1,
        ObjectType::Ground => 2,
        ObjectType::Parking => 3,
    }] = 1.0;
    v
}

/// Normalised ranks (0 = largest when `descending`), ties by position.
fn ranks(v: &[f64], descending: bool) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| {
        let o = v[a].total_cmp(&v[b]);
        (if descending { o.reverse() } else { o }).then(a.cmp(&b))
    });
    let mut r = vec![0.0; v.len()];
    let denom = (v.len().max(2) - 1) as f64;
    for (k, &i) in idx.iter().enumerate() {
        r[i] = k as f64 / denom;
    }
    r
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// cos(image feature, text feature); 0 without either.
pub fn similarity(scene: &SceneView, i: usize, text: Option<&[f32]>) -> f64 {
    match (scene.objects[i].appearance.as_deref(), text) {
        (Some(a), Some(t)) if a.len() == t.len() => {
            let dot: f64 = a
                .iter()
                .zip(t)
                .map(|(x, y)| f64::from(*x) * f64::from(*y))
                .sum();
            let na: f64 = a.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
            let nt: f64 = t.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
            if na > 0.0 && nt > 0.0 {
                dot / (na * nt)
            } else {
                0.0
            }
        }
        _ => 0.0,
    }
}

impl EpisodeContext<'_> {
    fn cue(&self) -> Option<ObjectType> {
        self.parsed.cue
    }

    fn d_landmark(&self, p: [f64; 2]) -> f64 {
        self.landmarks
            .iter()
            .map(|&j| xy_dist(self.scene.objects[j].reference, p))
            .fold(f64::INFINITY, f64::min)
    }

    pub fn anchor_stats(&self, anchors: &[Anchor]) -> AnchorStats {
        let text = self.text.as_deref();
        let sim: Vec<f64> = anchors
            .iter()
            .map(|a| similarity(self.scene, a.index, text))
            .collect();
        let sim_rank = ranks(&sim, true);
        let lookalikes = anchors
            .iter()
            .enumerate()
            .map(|(k, a)| {
                let t = self.scene.objects[a.index].object_type;
                anchors
                    .iter()
                    .enumerate()
                    .filter(|(m, x)| {
                        *m != k
                            && self.scene.objects[x.index].object_type == t
                            && (sim[*m] - sim[k]).abs() < 0.05
                    })
                    .count() as f64
            })
            .collect();
        let d_landmark = anchors
            .iter()
            .map(|a| self.d_landmark(self.scene.objects[a.index].reference))
            .collect();
        AnchorStats {
            sim,
            sim_rank,
            lookalikes,
            d_landmark,
        }
    }

    fn nearest_match(&self, anchors: &[Anchor], p: [f64; 2]) -> Option<(usize, f64)> {
        anchors
            .iter()
            .enumerate()
            .filter(|(_, a)| a.type_match || self.cue().is_none())
            .map(|(k, a)| (k, xy_dist(self.scene.objects[a.index].reference, p)))
            .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
    }

    fn count_match(&self, p: [f64; 2], r: f64) -> f64 {
        self.index.count_within(p, r, self.cue()) as f64
    }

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
        let lm = !self.landmarks.is_empty();
        let v = [
            n,
            matched.len() as f64,
            if n > 0.0 {
                matched.len() as f64 / n
            } else {
                0.0
            },
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            anchors.first().map_or(0.0, |a| a.distance_m),
            matched.first().copied().unwrap_or(0.0),
            dm,
            ds,
            self.count_match(g0, 10.0),
            self.count_match(g0, 20.0),
            self.count_match(g0, 40.0),
            xy_dist(self.start, g0),
            sims.first().copied().unwrap_or(0.0),
            match sims.as_slice() {
                [a, b, ..] => a - b,
                _ => 0.0,
            },
            nm.map_or(0.0, |(k, _)| st.sim[k]),
            nm.map_or(0.0, |(k, _)| st.sim_rank[k]),
            b(lm),
            if lm { self.d_landmark(g0) } else { 0.0 },
            bs.first().copied().unwrap_or(0.0),
            match bs.as_slice() {
                [a, b, ..] => a - b,
                _ => 0.0,
            },
        ];
        v.iter().map(|&x| fin(x)).collect()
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
        let lm = !self.landmarks.is_empty();
        let sg = xy_dist(self.start, g0);
        let bearing = |p: [f64; 2]| (p[1] - self.start[1]).atan2(p[0] - self.start[0]);
        let mut out = Vec::with_capacity(anchors.len() * PRE_RANKER.len());
        for (k, a) in anchors.iter().enumerate() {
            let o = &self.scene.objects[a.index];
            let t = type_onehot(o.object_type);
            let ds_a = xy_dist(self.start, o.reference);
            let row = [
                a.distance_m,
                d_rank[k],
                if ds > 0.0 {
                    (a.distance_m - dm) / ds
                } else {
                    0.0
                },
                ds_a,
                ds_a - sg,
                (bearing(o.reference) - bearing(g0)).cos(),
                b(a.type_match),
                b(self.cue().is_none()),
                t[0],
                t[1],
                t[2],
                t[3],
                o.area_m2.max(1e-3).ln(),
                o.dimension[2],
                self.index
                    .count_within(o.reference, 20.0, Some(o.object_type)) as f64
                    - 1.0,
                self.index
                    .count_within(o.reference, 40.0, Some(o.object_type)) as f64
                    - 1.0,
                st.sim[k],
                st.sim_rank[k],
                if ss > 0.0 { (st.sim[k] - sm) / ss } else { 0.0 },
                st.sim[k] - sim_top,
                st.lookalikes[k],
                if lm { st.d_landmark[k] } else { 0.0 },
                if lm { dl_rank[k] } else { 0.0 },
                b(lm),
                b(bsv[k].is_finite()),
                if bsv[k].is_finite() { bsv[k] } else { 0.0 },
                if bsv[k].is_finite() { bs_rank[k] } else { 1.0 },
                anchors.len() as f64,
                d.first().copied().unwrap_or(0.0),
                sim_top,
                sg,
                b(nm == Some(k)),
            ];
            out.extend(row.iter().map(|&x| fin(x)));
        }
        out
    }

    /// One selector token per anchor around `query` (the current position), row-major, and
    /// the token length.
    pub fn selector_tokens(
        &self,
        anchors: &[Anchor],
        st: &AnchorStats,
        query: [f64; 2],
    ) -> Vec<f32> {
        let dim = self.image_dim;
        let dq: Vec<f64> = anchors
            .iter()
            .map(|a| xy_dist(self.scene.objects[a.index].reference, query))
            .collect();
        let dq_rank = ranks(&dq, false);
        let lm = !self.landmarks.is_empty();
        let text = self.text.as_deref();
        let mut out = Vec::new();
        for (k, a) in anchors.iter().enumerate() {
            let o = &self.scene.objects[a.index];
            let t = type_onehot(o.object_type);
            let bs = self.object_scores.get(&a.index);
            let scal = [
                st.sim[k],
                st.sim_rank[k],
                dq[k],
                dq_rank[k],
                xy_dist(self.start, o.reference),
                o.reference[0] - query[0],
                o.reference[1] - query[1],
                o.area_m2.max(1e-3).ln(),
                o.dimension[2],
                self.index
                    .count_within(o.reference, 20.0, Some(o.object_type)) as f64
                    - 1.0,
                st.lookalikes[k],
                b(a.type_match),
                b(self.cue().is_none()),
                if lm { st.d_landmark[k] } else { 0.0 },
                b(lm),
                bs.map_or(0.0, |&x| f64::from(x)),
                b(bs.is_some()),
                t[0],
                t[1],
                t[2],
                t[3],
            ];
            out.extend(scal.iter().map(|&x| fin(x)));
            let img = o.appearance.as_deref().filter(|v| v.len() == dim);
            let txt = text.filter(|v| v.len() == dim);
            let at = |v: Option<&[f32]>, i: usize| v.map_or(0.0, |v| v[i]);
            for i in 0..dim {
                out.push(at(img, i));
            }
            for i in 0..dim {
                out.push(at(txt, i));
            }
            for i in 0..dim {
                out.push(at(img, i) * at(txt, i));
            }
            for i in 0..dim {
                out.push((at(img, i) - at(txt, i)).abs());
            }
        }
        out
    }
}

/// State at the Stage-1 → Stage-2 boundary that the boundary gate reads.
pub struct BoundaryState<'a> {
    pub flight: &'a crate::executor::Flight,
    pub stage1_from: usize,
    pub stage1_goal: [f64; 2],
    pub stage1_steps: usize,
    pub stage1_reached: bool,
    pub pre: &'a crate::runner::PreDecision,
    /// Selector scores per anchor (empty without a selector).
    pub sel: &'a [f64],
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

impl EpisodeContext<'_> {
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
        let mut counts = [0.0f64; 4];
        for a in anchors {
            counts[type_onehot(self.scene.objects[a.index].object_type)
                .iter()
                .position(|&x| x > 0.0)
                .unwrap_or(0)] += 1.0;
        }
        let n = anchors.len().max(1) as f64;
        let ent = -counts
            .iter()
            .map(|c| c / n)
            .filter(|p| *p > 0.0)
            .map(|p| p * p.ln())
            .sum::<f64>();
        let (mx, sx) = mean_std(
            &anchors
                .iter()
                .map(|a| self.scene.objects[a.index].reference[0])
                .collect::<Vec<_>>(),
        );
        let (_, sy) = mean_std(
            &anchors
                .iter()
                .map(|a| self.scene.objects[a.index].reference[1])
                .collect::<Vec<_>>(),
        );
        let _ = mx;
        let dq: Vec<f64> = anchors
            .iter()
            .map(|a| xy_dist(self.scene.objects[a.index].reference, x1))
            .collect();
        let nearest = (0..anchors.len()).min_by(|&a, &b| dq[a].total_cmp(&dq[b]).then(a.cmp(&b)));
        let (sel_top, sel_margin, sel_ent, sel_rank_nearest, d_sel_top, sel_nearest) =
            if s.sel.len() == anchors.len() && !anchors.is_empty() {
                let r = ranks(s.sel, true);
                let top = (0..anchors.len())
                    .max_by(|&a, &b| s.sel[a].total_cmp(&s.sel[b]).then(b.cmp(&a)))
                    .unwrap_or(0);
                let mut sorted = s.sel.to_vec();
                sorted.sort_by(|a, b| b.total_cmp(a));
                (
                    sorted[0],
                    sorted.get(1).map_or(0.0, |x| sorted[0] - x),
                    softmax_entropy(s.sel),
                    nearest.map_or(0.0, |k| r[k]),
                    dq[top],
                    nearest.map_or(0.0, |k| s.sel[k]),
                )
            } else {
                (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            };
        let nm = self.nearest_match(anchors, x1);
        let lm = !self.landmarks.is_empty();
        let pre = s.pre;
        let v = [
            path,
            disp,
            if path > 0.0 { disp / path } else { 0.0 },
            f.turns as f64,
            s.stage1_steps as f64,
            b(s.stage1_reached),
            xy_dist(x1, s.stage1_goal),
            xy_dist(x1, self.g0),
            b(pre.triggered),
            pre.rho,
            pre.u_top,
            pre.u_margin,
            pre.anchor.map_or(0.0, |k| {
                xy_dist(self.scene.objects[anchors[k].index].reference, x1)
            }),
            self.count_match(x1, 20.0),
            self.count_match(x1, 40.0),
            by_type(ObjectType::Building),
            by_type(ObjectType::Car),
            by_type(ObjectType::Ground),
            by_type(ObjectType::Parking),
            ent,
            (sx * sx + sy * sy).sqrt(),
            sel_top,
            sel_margin,
            sel_ent,
            sel_rank_nearest,
            d_sel_top,
            sel_nearest,
            nm.map_or(0.0, |x| x.1),
            nm.map_or(0.0, |(k, _)| st.sim[k]),
            st.sim.iter().copied().fold(0.0, f64::max),
            b(lm),
            if lm { self.d_landmark(x1) } else { 0.0 },
            f.actions_used as f64,
            f.actions_left() as f64,
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            dq.iter().filter(|d| **d <= 80.0).count() as f64,
        ];
        v.iter().map(|&x| fin(x)).collect()
    }
}

/// The terminal scorer's view of the end of Stage 2.
pub struct TerminalState<'a> {
    pub flight: &'a crate::executor::Flight,
    pub stage2_from: usize,
    pub stage2_steps: usize,
    pub x1: [f64; 2],
    pub stage1_goal: [f64; 2],
    pub pre: &'a crate::runner::PreDecision,
    pub boundary: &'a crate::runner::BoundaryDecision,
    pub sel: &'a [f64],
    /// Index (into the anchors) of a_T.
    pub anchor: usize,
}

/// The scale actions S and the geometry move of S1.4.
pub const ALPHAS: [f64; 5] = [0.0, 0.5, 0.75, 1.0, 1.25];

pub fn m_geo(d_t: f64) -> f64 {
    if (20.0..25.0).contains(&d_t) {
        5.0
    } else if (25.0..30.0).contains(&d_t) {
        10.0
    } else if (30.0..=35.0).contains(&d_t) {
        15.0
    } else {
        0.0
    }
}

impl EpisodeContext<'_> {
    /// One row per α in [`ALPHAS`], row-major.
    pub fn terminal(
        &self,
        anchors: &[Anchor],
        st: &AnchorStats,
        s: &TerminalState<'_>,
    ) -> Vec<f32> {
        let f = s.flight;
        let xt = f.xy();
        let a = &anchors[s.anchor];
        let pa = self.scene.objects[a.index].reference;
        let d_t = xy_dist(xt, pa);
        let mg = m_geo(d_t);
        let band = if mg == 5.0 {
            0.0
        } else if mg == 10.0 {
            1.0
        } else {
            2.0
        };
        let nm = self.nearest_match(anchors, xt);
        let sim_near = anchors
            .iter()
            .enumerate()
            .filter(|(_, x)| xy_dist(self.scene.objects[x.index].reference, xt) <= 40.0)
            .map(|(k, _)| st.sim[k])
            .fold(0.0, f64::max);
        let n = f.poses.len();
        let last = if n >= 2 {
            xy_dist(f.poses[n - 2].xy(), f.poses[n - 1].xy())
        } else {
            0.0
        };
        // Progress toward the anchor over the last 10 logged poses (one coarse step).
        let back = f.poses[n.saturating_sub(11).max(s.stage2_from.saturating_sub(1))..]
            .first()
            .map_or(xt, |p| p.xy());
        let progress = xy_dist(back, pa) - d_t;
        let sel_ok = s.sel.len() == anchors.len();
        let sel_top_k = if sel_ok {
            (0..anchors.len()).max_by(|&x, &y| s.sel[x].total_cmp(&s.sel[y]).then(y.cmp(&x)))
        } else {
            None
        };
        let mut out = Vec::with_capacity(ALPHAS.len() * TERMINAL.len());
        for alpha in ALPHAS {
            let mv = (alpha * mg).min(d_t);
            let row = [
                d_t,
                mg,
                alpha,
                mv,
                d_t - mv,
                band,
                s.pre.u_top,
                s.pre.u_margin,
                s.pre.rho,
                b(s.pre.triggered),
                s.boundary.prob,
                b(s.boundary.triggered),
                b(s.boundary.reached),
                s.boundary.steps as f64,
                self.count_match(pa, 20.0),
                self.count_match(xt, 20.0),
                nm.map_or(0.0, |x| x.1),
                b(nm.map(|x| x.0) == Some(s.anchor)),
                st.sim[s.anchor],
                sim_near,
                f.path_length_from(s.stage2_from),
                s.stage2_steps as f64,
                last,
                progress,
                xy_dist(xt, s.x1),
                xy_dist(xt, s.stage1_goal),
                if sel_ok { s.sel[s.anchor] } else { 0.0 },
                b(sel_top_k == Some(s.anchor)),
                b(self.cue().is_none()),
                f.actions_used as f64,
                b(a.type_match),
            ];
            out.extend(row.iter().map(|&x| fin(x)));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_ranks_normalised() {
        for names in [
            PRE_GATE,
            PRE_RANKER,
            BOUNDARY_GATE,
            TERMINAL,
            SELECTOR_SCALARS,
        ] {
            let set: std::collections::BTreeSet<_> = names.iter().collect();
            assert_eq!(set.len(), names.len());
        }
        assert_eq!(PRE_GATE.len(), 24);
        assert_eq!(ranks(&[3.0, 1.0, 2.0], false), vec![1.0, 0.0, 0.5]);
        assert_eq!(ranks(&[3.0, 1.0, 2.0], true), vec![0.0, 1.0, 0.5]);
        assert_eq!(selector_features(2).len(), SELECTOR_SCALARS.len() + 8);
    }

    #[test]
    fn m_geo_bands() {
        assert_eq!(m_geo(19.99), 0.0);
        assert_eq!(m_geo(20.0), 5.0);
        assert_eq!(m_geo(24.999), 5.0);
        assert_eq!(m_geo(25.0), 10.0);
        assert_eq!(m_geo(30.0), 15.0);
        assert_eq!(m_geo(35.0), 15.0);
        assert_eq!(m_geo(35.01), 0.0);
    }
}
