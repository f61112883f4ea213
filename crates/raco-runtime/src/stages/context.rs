//! What every stage reads about an episode: the fixed [`EpisodeContext`] (instruction, start,
//! g0, backbone outputs, map), the per-anchor [`AnchorStats`] and the small statistics the
//! feature rows share (ranks, z-scores, one-hots, image–text similarity).
//!
//! Every input is runtime-observable: the instruction (type cue, target-phrase words, proper
//! names matched against map names), the start pose, the backbone's coarse goal, object scores
//! and text feature, the target-agnostic map (types, reference points, footprints, image
//! features). Distances are in metres (xy). Ranks are normalised to [0, 1] within the anchor set
//! (0 = first); z-scores are within the set.

use std::collections::HashMap;

use lguvi_core::model::ObjectType;

use crate::anchors::{Anchor, AnchorIndex};
use crate::executor::xy_dist;
use crate::parser::ParsedInstruction;
use crate::view::SceneView;

/// Everything about an episode the features need that does not change during it.
#[derive(Clone)]
pub struct EpisodeContext<'a> {
    pub scene: &'a SceneView,
    pub index: &'a AnchorIndex,
    pub parsed: &'a ParsedInstruction,
    pub start: [f64; 2],
    pub g0: [f64; 2],
    /// Backbone object scores by scene index.
    pub object_scores: HashMap<usize, f32>,
    pub text: Option<Vec<f32>>,
    /// Scene indices of map objects named in the instruction.
    pub landmarks: Vec<usize>,
    /// Image feature dimension of the map (0 without image features).
    pub image_dim: usize,
}

/// The episode's runtime anchors A_run(g0, ĉ) with the context they were drawn in and the
/// per-anchor statistics every stage shares: what each stage's `decide` reads.
#[derive(Clone)]
pub struct AnchorSet<'a> {
    pub ctx: EpisodeContext<'a>,
    pub anchors: Vec<Anchor>,
    pub stats: AnchorStats,
}

impl<'a> AnchorSet<'a> {
    /// The K = 32 anchors nearest to g0, type-compatible ones first when `type_filter` and a
    /// cue exist ([`AnchorIndex::anchors`]).
    pub fn new(ctx: EpisodeContext<'a>, type_filter: bool) -> AnchorSet<'a> {
        let anchors = ctx.index.anchors(ctx.scene, ctx.g0, ctx.cue(), type_filter);
        let stats = ctx.anchor_stats(&anchors);
        AnchorSet {
            ctx,
            anchors,
            stats,
        }
    }

    /// p(a) of the anchor `k`.
    pub fn reference(&self, k: usize) -> [f64; 2] {
        self.ctx.reference(&self.anchors, k)
    }
}

/// Per-anchor quantities shared by several groups.
#[derive(Debug, Clone)]
pub struct AnchorStats {
    pub sim: Vec<f64>,
    pub sim_rank: Vec<f64>,
    pub lookalikes: Vec<f64>,
    pub d_landmark: Vec<f64>,
}

/// The type cue as a one-hot over (none, building, car, ground, parking).
pub(crate) fn cue_onehot(c: Option<ObjectType>) -> [f64; 5] {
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

/// The object type as a one-hot over (building, car, ground, parking).
pub(crate) fn type_onehot(t: ObjectType) -> [f64; 4] {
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
pub(crate) fn ranks(v: &[f64], descending: bool) -> Vec<f64> {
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

/// Mean and (population) standard deviation; (0, 0) when empty.
pub(crate) fn mean_std(v: &[f64]) -> (f64, f64) {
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

/// Scene indices of the map objects whose name the instruction mentions.
pub fn landmarks(scene: &SceneView, parsed: &ParsedInstruction) -> Vec<usize> {
    if parsed.proper_names.is_empty() {
        return Vec::new();
    }
    let names: Vec<String> = parsed
        .proper_names
        .iter()
        .map(|n| n.to_lowercase())
        .collect();
    scene
        .objects
        .iter()
        .enumerate()
        .filter(|(_, o)| !o.name.is_empty() && names.iter().any(|n| *n == o.name.to_lowercase()))
        .map(|(j, _)| j)
        .collect()
}

impl EpisodeContext<'_> {
    pub(crate) fn cue(&self) -> Option<ObjectType> {
        self.parsed.cue
    }

    /// p(a) of the anchor `k`.
    pub fn reference(&self, anchors: &[Anchor], k: usize) -> [f64; 2] {
        self.scene.objects[anchors[k].index].reference
    }

    /// Whether the instruction names a map object.
    pub(crate) fn landmark_mentioned(&self) -> bool {
        !self.landmarks.is_empty()
    }

    /// Distance from `p` to the nearest named landmark (∞ without one).
    pub(crate) fn d_landmark(&self, p: [f64; 2]) -> f64 {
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

    /// The type-compatible anchor nearest to `p` (any anchor without a cue), with its distance.
    pub(crate) fn nearest_match(&self, anchors: &[Anchor], p: [f64; 2]) -> Option<(usize, f64)> {
        anchors
            .iter()
            .enumerate()
            .filter(|(_, a)| a.type_match || self.cue().is_none())
            .map(|(k, a)| (k, xy_dist(self.scene.objects[a.index].reference, p)))
            .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
    }

    /// Map objects of the cue's type (any type without a cue) within `r` of `p`.
    pub(crate) fn count_match(&self, p: [f64; 2], r: f64) -> f64 {
        self.index.count_within(p, r, self.cue()) as f64
    }

    /// Objects of the same type as scene object `index` within `r` of its reference point,
    /// itself left out.
    pub(crate) fn same_type_within(&self, index: usize, r: f64) -> f64 {
        self.index.same_type_within(self.scene, index, r) as f64 - 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_are_normalised() {
        assert_eq!(ranks(&[3.0, 1.0, 2.0], false), vec![1.0, 0.0, 0.5]);
        assert_eq!(ranks(&[3.0, 1.0, 2.0], true), vec![0.0, 1.0, 0.5]);
        assert_eq!(ranks(&[7.0], true), vec![0.0]);
        assert_eq!(mean_std(&[]), (0.0, 0.0));
        assert_eq!(mean_std(&[1.0, 3.0]), (2.0, 1.0));
    }
}
