//! The candidate selector (paper S1.3, `lg_uvi_choice_scores`): one token per runtime anchor
//! around the UAV's position at the Stage-1 → Stage-2 boundary, scored by the bundle's token
//! scorer. The boundary gate reads the score distribution and the `top_score` picker its best
//! admissible anchor ([`super::boundary`]); the terminal scorer reads a_T's score.
//!
//! A token is the scalars of `SelectorScalars` followed by the image feature, the text
//! feature, their product and their absolute difference ([`TokenPart`], `dim` values each).
//! [`selector_features`] and the tokens both walk [`TokenPart::ALL`], so names and values
//! share one order.

use super::context::{AnchorSet, AnchorStats, EpisodeContext, ranks, type_onehot};
use super::row::{feature_row, flag};
use crate::anchors::Anchor;
use crate::executor::xy_dist;
use crate::models::{ModelName, Models};
use crate::onnx::OrtError;

feature_row! {
    /// The scalar part of one anchor's selector token.
    pub(crate) struct SelectorScalars {
        sim,
        sim_rank,
        d_query_m,
        d_query_rank,
        d_start_m,
        dx_query_m,
        dy_query_m,
        log_area_m2,
        height_m,
        n_same_type_within_20m,
        n_lookalikes,
        type_match,
        cue_none,
        d_landmark_m,
        landmark_mentioned,
        backbone_score,
        backbone_scored,
        is_building,
        is_car,
        is_ground,
        is_parking,
    }
}

/// Scalar parts of a selector token; the token is these followed by the image feature, the
/// text feature, their product and their absolute difference (4 × dim values).
pub const SELECTOR_SCALARS: &[&str] = SelectorScalars::NAMES;

/// The vector parts of a selector token, after the scalars, `dim` values each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TokenPart {
    /// The anchor's image feature.
    Img,
    /// The backbone's text feature.
    Txt,
    /// Their elementwise product.
    Prod,
    /// Their elementwise absolute difference.
    AbsDiff,
}

impl TokenPart {
    /// The parts in token order.
    pub const ALL: [TokenPart; 4] = [
        TokenPart::Img,
        TokenPart::Txt,
        TokenPart::Prod,
        TokenPart::AbsDiff,
    ];

    /// The prefix of the part's feature names (`img_0`, `img_1`, …).
    pub fn prefix(self) -> &'static str {
        match self {
            TokenPart::Img => "img",
            TokenPart::Txt => "txt",
            TokenPart::Prod => "prod",
            TokenPart::AbsDiff => "absdiff",
        }
    }

    fn value(self, img: f32, txt: f32) -> f32 {
        match self {
            TokenPart::Img => img,
            TokenPart::Txt => txt,
            TokenPart::Prod => img * txt,
            TokenPart::AbsDiff => (img - txt).abs(),
        }
    }
}

/// The selector's token feature names for image features of `dim` values.
pub fn selector_features(dim: usize) -> Vec<String> {
    let mut v: Vec<String> = SELECTOR_SCALARS.iter().map(|s| s.to_string()).collect();
    for part in TokenPart::ALL {
        for i in 0..dim {
            v.push(format!("{}_{i}", part.prefix()));
        }
    }
    v
}

/// The selector's scores per anchor (empty without a selector model or without anchors) and
/// the tokens it read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SelectorScores {
    pub scores: Vec<f64>,
    /// One token per anchor, row-major.
    pub tokens: Vec<f32>,
}

/// Scores the anchors of every episode of a chunk around its `query` (x1, the Stage-1
/// endpoint): one selector call per group of episodes with equally many anchors
/// ([`Models::score_chunk`]). Without a selector model the tokens are built only for the
/// feature log (`log_tokens`); otherwise nothing reads them.
pub fn score_chunk(
    queries: &[(&AnchorSet<'_>, [f64; 2])],
    models: Option<&Models<'_>>,
    log_tokens: bool,
) -> Result<Vec<SelectorScores>, OrtError> {
    let selector = models.filter(|m| m.has(ModelName::Selector));
    if selector.is_none() && !log_tokens {
        return Ok(vec![SelectorScores::default(); queries.len()]);
    }
    let tokens: Vec<Vec<f32>> = queries
        .iter()
        .map(|(set, q)| set.ctx.selector_tokens(&set.anchors, &set.stats, *q))
        .collect();
    let scores = match selector {
        Some(m) => {
            let sets: Vec<(&[f32], usize)> = tokens
                .iter()
                .zip(queries)
                .map(|(t, (set, _))| (t.as_slice(), set.anchors.len()))
                .collect();
            m.score_chunk(&sets)?
        }
        None => vec![Vec::new(); queries.len()],
    };
    Ok(tokens
        .into_iter()
        .zip(scores)
        .map(|(tokens, s)| SelectorScores {
            scores: s.into_iter().map(f64::from).collect(),
            tokens,
        })
        .collect())
}

/// The values of one token for image features of `dim` values.
fn token_len(dim: usize) -> usize {
    SELECTOR_SCALARS.len() + TokenPart::ALL.len() * dim
}

impl EpisodeContext<'_> {
    /// One selector token per anchor around `query` (the current position), row-major.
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
        let lm = self.landmark_mentioned();
        let text = self.text.as_deref();
        let mut out = Vec::with_capacity(anchors.len() * token_len(dim));
        for (k, a) in anchors.iter().enumerate() {
            let o = &self.scene.objects[a.index];
            let t = type_onehot(o.object_type);
            let bs = self.object_scores.get(&a.index);
            SelectorScalars {
                sim: st.sim[k],
                sim_rank: st.sim_rank[k],
                d_query_m: dq[k],
                d_query_rank: dq_rank[k],
                d_start_m: xy_dist(self.start, o.reference),
                dx_query_m: o.reference[0] - query[0],
                dy_query_m: o.reference[1] - query[1],
                log_area_m2: o.area_m2.max(1e-3).ln(),
                height_m: o.dimension[2],
                n_same_type_within_20m: self.same_type_within(a.index, 20.0),
                n_lookalikes: st.lookalikes[k],
                type_match: flag(a.type_match),
                cue_none: flag(self.cue().is_none()),
                d_landmark_m: if lm { st.d_landmark[k] } else { 0.0 },
                landmark_mentioned: flag(lm),
                backbone_score: bs.map_or(0.0, |&x| f64::from(x)),
                backbone_scored: flag(bs.is_some()),
                is_building: t[0],
                is_car: t[1],
                is_ground: t[2],
                is_parking: t[3],
            }
            .push_to(&mut out);
            let img = o.appearance.as_deref().filter(|v| v.len() == dim);
            let txt = text.filter(|v| v.len() == dim);
            let at = |v: Option<&[f32]>, i: usize| v.map_or(0.0, |v| v[i]);
            for part in TokenPart::ALL {
                for i in 0..dim {
                    out.push(part.value(at(img, i), at(txt, i)));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_names_are_the_scalars_then_four_parts() {
        let names = selector_features(2);
        assert_eq!(names.len(), SELECTOR_SCALARS.len() + 8);
        assert_eq!(
            names[SELECTOR_SCALARS.len()..],
            [
                "img_0",
                "img_1",
                "txt_0",
                "txt_1",
                "prod_0",
                "prod_1",
                "absdiff_0",
                "absdiff_1"
            ]
        );
    }
}
