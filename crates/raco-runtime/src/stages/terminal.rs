//! The terminal correction (paper S1.4), after Stage 2: with a_T the pre-stage anchor
//! (argmax u) and d_T = ‖x_T − p(a_T)‖, only in the band 20 ≤ d_T ≤ 35 m
//! ([`TERMINAL_BAND_M`]), the scorer rates each scale action α ∈ [`ALPHAS`] (one row each);
//! the argmax (ties → the smaller α) is applied when its score > 0 and α > 0, moving x_T toward
//! p(a_T) by min(α · m_geo(d_T), d_T) ([`m_geo`]: 5 / 10 / 15 m for [20, 25) / [25, 30) /
//! [30, 35]).
//!
//! The score is the scorer's log-odds against the bundle's probability threshold
//! `terminal_prob` (default 0.5): score = logit(p) − logit(τ_T), so "score > 0" is "p > τ_T".
//! The ablations ([`TerminalMode`]) swap the scorer for a constant 5 m move, for α = 1, or for
//! nothing.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::boundary::BoundaryDecision;
use super::context::{AnchorSet, AnchorStats, EpisodeContext};
use super::pre::PreDecision;
use super::row::{feature_row, flag};
use crate::anchors::Anchor;
use crate::executor::{Flight, Stage, xy_dist};
use crate::models::{ModelName, Models};
use crate::names::{UnknownName, parse_name};
use crate::onnx::OrtError;

/// The band of d_T in which the terminal refinement may move (metres, both ends included).
pub const TERMINAL_BAND_M: [f64; 2] = [20.0, 35.0];

/// The scale actions S and the geometry move of S1.4.
pub const ALPHAS: [f64; 5] = [0.0, 0.5, 0.75, 1.0, 1.25];

/// The α of the geometry-terminal heuristic (α = 1).
const GEOMETRY_ALPHA: usize = 3;

/// The constant move of the `fixed-5m` ablation (metres).
const FIXED_MOVE_M: f64 = 5.0;

/// The geometry move m_geo(d_T): 5 / 10 / 15 m in [20, 25) / [25, 30) / [30, 35], else 0.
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

/// How the terminal state is treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TerminalMode {
    None,
    /// No refinement, one more action in the budget (21).
    ActionLen21,
    /// A constant 5 m move toward p(a_T) in the band.
    Fixed5m,
    /// The learned scorer over α (full RACO).
    ScaleAdaptive,
    /// α = 1 always in the band (the geometry-terminal heuristic).
    Geometry,
}

impl TerminalMode {
    pub const ALL: [TerminalMode; 5] = [
        TerminalMode::None,
        TerminalMode::ActionLen21,
        TerminalMode::Fixed5m,
        TerminalMode::ScaleAdaptive,
        TerminalMode::Geometry,
    ];

    /// The mode's name, as serde writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            TerminalMode::None => "none",
            TerminalMode::ActionLen21 => "action-len21",
            TerminalMode::Fixed5m => "fixed5m",
            TerminalMode::ScaleAdaptive => "scale-adaptive",
            TerminalMode::Geometry => "geometry",
        }
    }
}

impl fmt::Display for TerminalMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for TerminalMode {
    type Err = UnknownName;

    fn from_str(s: &str) -> Result<TerminalMode, UnknownName> {
        parse_name("terminal mode", s, &TerminalMode::ALL, TerminalMode::as_str)
    }
}

feature_row! {
    /// The terminal scorer's row of one scale action α.
    pub(crate) struct TerminalRow {
        d_t_m,
        m_geo_m,
        alpha,
        move_m,
        d_after_m,
        band,
        u_anchor,
        u_margin,
        pre_rho,
        pre_triggered,
        boundary_prob,
        boundary_triggered,
        replan_reached,
        replan_steps,
        n_match_within_20m_anchor,
        n_match_within_20m_xt,
        d_xt_nearest_match_m,
        anchor_is_nearest_match,
        sim_anchor,
        sim_top_near_xt,
        s2_path_m,
        s2_steps,
        last_step_m,
        recent_progress_m,
        d_xt_x1_m,
        d_xt_goal_m,
        sel_anchor,
        sel_top_is_anchor,
        cue_none,
        actions_used,
        anchor_type_match,
    }
}

/// The terminal scorer's features, in column order.
pub const TERMINAL: &[&str] = TerminalRow::NAMES;

/// The terminal scorer's view of the end of Stage 2.
pub struct TerminalState<'a> {
    pub flight: &'a Flight,
    pub stage2_from: usize,
    pub stage2_steps: usize,
    pub x1: [f64; 2],
    pub stage1_goal: [f64; 2],
    pub pre: &'a PreDecision,
    pub boundary: &'a BoundaryDecision,
    pub sel: &'a [f64],
    /// Index (into the anchors) of a_T.
    pub anchor: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct TerminalDecision {
    pub d_t_m: f64,
    pub eligible: bool,
    pub alpha: f64,
    pub score: f64,
    pub move_m: f64,
    pub applied: bool,
}

/// The terminal decision with the rows it read and where it moves x_T.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TerminalStage {
    pub decision: TerminalDecision,
    /// One row per α; empty unless d_T is in the band.
    pub rows: Vec<f32>,
    /// The counterfactual endpoint of each α row (only when asked for).
    pub endpoints: Vec<[f64; 2]>,
    /// The refined x_T, when the move is applied.
    pub target: Option<[f64; 2]>,
}

impl TerminalStage {
    /// Flies the terminal move, if any.
    pub fn apply(&self, flight: &mut Flight) {
        if let Some(p) = self.target {
            flight.begin(Stage::Terminal);
            flight.displace(p);
        }
    }
}

/// Is d_T in the terminal band [20, 35] m?
pub fn terminal_eligible(d_t: f64) -> bool {
    (TERMINAL_BAND_M[0]..=TERMINAL_BAND_M[1]).contains(&d_t)
}

/// The move of scale α at residual d_T, capped by d_T.
pub fn terminal_move(d_t: f64, alpha: f64) -> f64 {
    (alpha * m_geo(d_t)).min(d_t).max(0.0)
}

/// Argmax over the α scores (ties → smaller α); applied when its score > threshold and α > 0.
pub fn terminal_choose(scores: &[f64], threshold: f64) -> (usize, bool) {
    let mut best = 0;
    for (k, &s) in scores.iter().enumerate() {
        if s > scores[best] {
            best = k;
        }
    }
    let apply = scores.get(best).is_some_and(|&s| s > threshold) && ALPHAS[best] > 0.0;
    (best, apply)
}

fn logit(p: f64) -> f64 {
    let p = p.clamp(1e-7, 1.0 - 1e-7);
    (p / (1.0 - p)).ln()
}

/// The terminal refinement of every episode of a chunk at the end of Stage 2 (nothing outside
/// the band): `states[i]` is `None` for an episode without a_T. The scorer runs once for the
/// rows of every episode in the band. With `log_endpoints` the counterfactual endpoint of
/// every α is kept for training.
pub fn decide_chunk(
    states: &[Option<(&AnchorSet<'_>, TerminalState<'_>)>],
    mode: TerminalMode,
    models: Option<&Models<'_>>,
    log_endpoints: bool,
) -> Result<Vec<TerminalStage>, OrtError> {
    let mut out: Vec<(TerminalStage, Toward)> = states
        .iter()
        .map(|st| match st {
            Some((set, s)) => prepare(set, s, log_endpoints),
            None => (TerminalStage::default(), Toward::default()),
        })
        .collect();
    // The scorer runs only for the scale-adaptive mode (and only when the bundle has it).
    let scorer =
        models.filter(|m| mode == TerminalMode::ScaleAdaptive && m.has(ModelName::Terminal));
    let p = match scorer {
        Some(m) => {
            let rows: Vec<&[f32]> = out.iter().map(|(st, _)| st.rows.as_slice()).collect();
            m.predict_chunk(ModelName::Terminal, &rows, TERMINAL.len())?
        }
        None => vec![Vec::new(); out.len()],
    };
    for ((st, toward), p) in out.iter_mut().zip(&p) {
        if st.decision.eligible {
            act(&mut st.decision, mode, choose(mode, p, scorer));
            st.target = st.decision.applied.then(|| toward.at(st.decision.move_m));
        }
    }
    Ok(out.into_iter().map(|(st, _)| st).collect())
}

/// Moves from x_T toward p(a_T).
#[derive(Default)]
struct Toward {
    xt: [f64; 2],
    pa: [f64; 2],
    d_t: f64,
}

impl Toward {
    /// The point `mv` metres from x_T toward p(a_T) (x_T itself when they coincide).
    fn at(&self, mv: f64) -> [f64; 2] {
        let (xt, pa, d_t) = (self.xt, self.pa, self.d_t);
        if d_t > 0.0 {
            [
                xt[0] + mv * (pa[0] - xt[0]) / d_t,
                xt[1] + mv * (pa[1] - xt[1]) / d_t,
            ]
        } else {
            xt
        }
    }
}

/// d_T and the band; in the band, the rows (and with `log_endpoints` the endpoint of each α).
fn prepare(
    set: &AnchorSet<'_>,
    s: &TerminalState<'_>,
    log_endpoints: bool,
) -> (TerminalStage, Toward) {
    let pa = set.reference(s.anchor);
    let xt = s.flight.xy();
    let toward = Toward {
        xt,
        pa,
        d_t: xy_dist(xt, pa),
    };
    let d_t = toward.d_t;
    let mut out = TerminalStage::default();
    out.decision.d_t_m = d_t;
    out.decision.eligible = terminal_eligible(d_t);
    if out.decision.eligible {
        out.rows = set.ctx.terminal(&set.anchors, &set.stats, s);
        if log_endpoints {
            out.endpoints = ALPHAS
                .iter()
                .map(|&a| toward.at(terminal_move(d_t, a)))
                .collect();
        }
    }
    (out, toward)
}

/// The α the mode picks: (index into [`ALPHAS`], score, whether to apply it), from the
/// scorer's probabilities `p` (one per α) against the bundle's `terminal_prob` and
/// `terminal_score` for the scale-adaptive mode.
fn choose(
    mode: TerminalMode,
    p: &[f32],
    scorer: Option<&Models<'_>>,
) -> Option<(usize, f64, bool)> {
    match mode {
        TerminalMode::ScaleAdaptive => scorer.map(|m| {
            let th = &m.thresholds;
            let scores: Vec<f64> = p
                .iter()
                .map(|&x| logit(f64::from(x)) - logit(th.terminal_prob))
                .collect();
            let (b, apply) = terminal_choose(&scores, th.terminal_score);
            (b, scores.get(b).copied().unwrap_or(0.0), apply)
        }),
        TerminalMode::Geometry => Some((GEOMETRY_ALPHA, 0.0, true)),
        _ => None,
    }
}

/// The move of the mode's choice at d_T (`d.d_t_m`).
fn act(d: &mut TerminalDecision, mode: TerminalMode, choice: Option<(usize, f64, bool)>) {
    let d_t = d.d_t_m;
    match (mode, choice) {
        (TerminalMode::Fixed5m, _) => {
            // Reported as the equivalent scale of the geometry move (5 m = α · m_geo).
            d.alpha = FIXED_MOVE_M / m_geo(d_t);
            d.move_m = FIXED_MOVE_M.min(d_t);
            d.applied = true;
        }
        (_, Some((b, score, apply))) => {
            d.alpha = ALPHAS[b];
            d.score = score;
            if apply {
                d.move_m = terminal_move(d_t, ALPHAS[b]);
                d.applied = d.move_m > 0.0;
            }
        }
        _ => {}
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
            TerminalRow {
                d_t_m: d_t,
                m_geo_m: mg,
                alpha,
                move_m: mv,
                d_after_m: d_t - mv,
                band,
                u_anchor: s.pre.u_top,
                u_margin: s.pre.u_margin,
                pre_rho: s.pre.rho,
                pre_triggered: flag(s.pre.triggered),
                boundary_prob: s.boundary.prob,
                boundary_triggered: flag(s.boundary.triggered),
                replan_reached: flag(s.boundary.reached),
                replan_steps: s.boundary.steps as f64,
                n_match_within_20m_anchor: self.count_match(pa, 20.0),
                n_match_within_20m_xt: self.count_match(xt, 20.0),
                d_xt_nearest_match_m: nm.map_or(0.0, |x| x.1),
                anchor_is_nearest_match: flag(nm.map(|x| x.0) == Some(s.anchor)),
                sim_anchor: st.sim[s.anchor],
                sim_top_near_xt: sim_near,
                s2_path_m: f.path_length_from(s.stage2_from),
                s2_steps: s.stage2_steps as f64,
                last_step_m: last,
                recent_progress_m: progress,
                d_xt_x1_m: xy_dist(xt, s.x1),
                d_xt_goal_m: xy_dist(xt, s.stage1_goal),
                sel_anchor: if sel_ok { s.sel[s.anchor] } else { 0.0 },
                sel_top_is_anchor: flag(sel_top_k == Some(s.anchor)),
                cue_none: flag(self.cue().is_none()),
                actions_used: f.actions_used as f64,
                anchor_type_match: flag(a.type_match),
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
    fn terminal_band_and_moves() {
        assert!(!terminal_eligible(19.99));
        assert!(terminal_eligible(20.0));
        assert!(terminal_eligible(35.0));
        assert!(!terminal_eligible(35.01));
        assert_eq!(terminal_move(20.0, 1.0), 5.0);
        assert_eq!(terminal_move(27.0, 1.25), 12.5);
        assert_eq!(terminal_move(34.0, 1.25), 18.75);
        assert_eq!(terminal_move(35.0, 0.0), 0.0);
        assert_eq!(terminal_move(19.0, 1.0), 0.0);
        // Capped by d_T (cannot overshoot the anchor).
        assert!(terminal_move(30.0, 1.25) <= 30.0);
        assert_eq!(terminal_choose(&[0.1, 0.3, 0.3, -1.0, 0.0], 0.0), (1, true));
        assert_eq!(terminal_choose(&[0.4, 0.3, 0.1, 0.2, 0.0], 0.0), (0, false));
        assert_eq!(
            terminal_choose(&[-0.4, -0.3, -0.1, -0.2, -0.5], 0.0),
            (2, false)
        );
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

    #[test]
    fn the_heuristics_move_as_documented() {
        assert_eq!(ALPHAS[GEOMETRY_ALPHA], 1.0);
        let mut d = TerminalDecision {
            d_t_m: 27.0,
            eligible: true,
            ..TerminalDecision::default()
        };
        act(&mut d, TerminalMode::Fixed5m, None);
        assert_eq!((d.alpha, d.move_m, d.applied), (0.5, 5.0, true));
        let mut d = TerminalDecision {
            d_t_m: 27.0,
            eligible: true,
            ..TerminalDecision::default()
        };
        act(
            &mut d,
            TerminalMode::Geometry,
            Some((GEOMETRY_ALPHA, 0.0, true)),
        );
        assert_eq!((d.alpha, d.move_m, d.applied), (1.0, 10.0, true));
    }

    #[test]
    fn terminal_modes_round_trip_as_serde_names_them() {
        for m in TerminalMode::ALL {
            assert_eq!(m.to_string().parse::<TerminalMode>(), Ok(m));
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{m}\""));
        }
        assert_eq!(
            "fixed-5m".parse::<TerminalMode>().unwrap_err().to_string(),
            "unknown terminal mode `fixed-5m` (none, action-len21, fixed5m, scale-adaptive, geometry)"
        );
    }
}
