//! What the correction stages ask of RACO's learned models: their names ([`ModelName`]), the
//! decision thresholds ([`Thresholds`], the paper's by default, a bundle's otherwise) and the
//! handle one run calls them through ([`Models`]).
//!
//! Loading a bundle against the stages' feature lists is [`crate::runner::LoadedModels`]; this
//! module sits below the stages, so every stage can name its model and read its threshold.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;

use crate::bundle::Bundle;
use crate::names::{UnknownName, parse_name};
use crate::onnx::{ModelPool, OrtError};

pub mod memo;

use memo::{InputKey, OutputMemo, input_key};

/// The models of a RACO bundle, by the name the manifest gives them: the paper's five and the
/// optional confirmation verifier ([`ModelName::Confirm`], only `full+confirm` needs it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ModelName {
    /// The pre-stage gate ρ_pre (one row per episode).
    PreGate,
    /// The pre-stage ranker u_j (one row per anchor).
    PreRanker,
    /// The boundary gate p_B (one row per episode).
    BoundaryGate,
    /// The terminal scorer (one row per scale action α).
    Terminal,
    /// The candidate selector (one token per anchor).
    Selector,
    /// The confirmation verifier (one row per object visible from x_T; optional).
    Confirm,
}

impl ModelName {
    /// Every model, in the manifest's order.
    pub const ALL: [ModelName; 6] = [
        ModelName::PreGate,
        ModelName::PreRanker,
        ModelName::BoundaryGate,
        ModelName::Terminal,
        ModelName::Selector,
        ModelName::Confirm,
    ];

    /// Whether a complete bundle may lack the model (the confirmation verifier: a bundle
    /// without it serves every variant but `full+confirm`).
    pub const fn optional(self) -> bool {
        matches!(self, ModelName::Confirm)
    }

    /// The model's name in the bundle manifest.
    pub const fn as_str(self) -> &'static str {
        match self {
            ModelName::PreGate => "pre_gate",
            ModelName::PreRanker => "pre_ranker",
            ModelName::BoundaryGate => "boundary_gate",
            ModelName::Terminal => "terminal",
            ModelName::Selector => "selector",
            ModelName::Confirm => "confirm",
        }
    }
}

impl fmt::Display for ModelName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ModelName {
    type Err = UnknownName;

    fn from_str(s: &str) -> Result<ModelName, UnknownName> {
        parse_name("model", s, &ModelName::ALL, ModelName::as_str)
    }
}

/// The model names of a RACO bundle ([`ModelName::ALL`] as strings).
pub const MODEL_NAMES: [&str; 6] = [
    ModelName::PreGate.as_str(),
    ModelName::PreRanker.as_str(),
    ModelName::BoundaryGate.as_str(),
    ModelName::Terminal.as_str(),
    ModelName::Selector.as_str(),
    ModelName::Confirm.as_str(),
];

/// The threshold names a bundle may set (a misspelt one would silently keep the default).
pub const THRESHOLD_NAMES: [&str; 6] = [
    "pre_gate",
    "pre_rank",
    "pre_margin",
    "boundary_gate",
    "terminal_prob",
    "terminal_score",
];

/// The thresholds of the optional confirmation stage: a bundle may set them (with
/// `confirm.onnx`), and a complete bundle need not.
pub const OPTIONAL_THRESHOLD_NAMES: [&str; 2] = ["confirm", "confirm_reapproach"];

/// The thresholds compared with a model's probability (the others, `terminal_score`, with a score).
pub(crate) const PROBABILITY_THRESHOLDS: [&str; 7] = [
    "pre_gate",
    "pre_rank",
    "pre_margin",
    "boundary_gate",
    "terminal_prob",
    "confirm",
    "confirm_reapproach",
];

/// Decision thresholds; defaults are the paper's, a bundle overrides them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Thresholds {
    /// ρ_pre ≥ this (pre-stage gate, paper 0.55).
    pub pre_gate: f64,
    /// u(a*) ≥ this (pre-stage ranker, paper 0.05).
    pub pre_rank: f64,
    /// Δu = u₍₁₎ − u₍₂₎ ≥ this (paper 0).
    pub pre_margin: f64,
    /// p_B > this (boundary gate, paper 0.7934).
    pub boundary_gate: f64,
    /// τ_T: the terminal score is logit(p) − logit(τ_T) (our reading, default 0.5).
    pub terminal_prob: f64,
    /// The terminal move applies when its score > this (paper 0).
    pub terminal_score: f64,
    /// τ_confirm: the confirmation stage names its top candidate when its score ≥ this
    /// (none: the bundle has no confirmation stage; serialised only when set).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub confirm: Option<f64>,
    /// τ_reapproach: a confirmed object whose zone x_T is outside of is re-approached when its
    /// score > this (1 never re-approaches).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub confirm_reapproach: Option<f64>,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            pre_gate: 0.55,
            pre_rank: 0.05,
            pre_margin: 0.0,
            boundary_gate: 0.7934106296,
            terminal_prob: 0.5,
            terminal_score: 0.0,
            confirm: None,
            confirm_reapproach: None,
        }
    }
}

impl Thresholds {
    pub fn from_bundle(b: &Bundle) -> Thresholds {
        let d = Thresholds::default();
        let g = |k: &str, v: f64| b.threshold(k).unwrap_or(v);
        Thresholds {
            pre_gate: g("pre_gate", d.pre_gate),
            pre_rank: g("pre_rank", d.pre_rank),
            pre_margin: g("pre_margin", d.pre_margin),
            boundary_gate: g("boundary_gate", d.boundary_gate),
            terminal_prob: g("terminal_prob", d.terminal_prob),
            terminal_score: g("terminal_score", d.terminal_score),
            confirm: b.threshold("confirm"),
            confirm_reapproach: b.threshold("confirm_reapproach"),
        }
    }
}

/// The models a run may use, with their thresholds.
pub struct Models<'a> {
    pub pool: &'a ModelPool,
    pub thresholds: Thresholds,
    /// The names of the models present ([`MODEL_NAMES`] that the bundle has).
    pub names: Vec<String>,
    /// Outputs kept by input across the runs of a session, when it keeps them
    /// ([`memo`]); `None` calls the models for every input. It belongs to the bundle whose
    /// `pool` this is, so only `LoadedModels::models` pairs them.
    pub(crate) memo: Option<&'a OutputMemo>,
}

/// The selector scores the episodes of a chunk whose anchor sets have the same size `k` in
/// one call when `k` is a multiple of this; any other episode alone. ONNX Runtime's output for
/// an episode is then bit-identical to a call of its own (measured on the committed selector at
/// graph optimisation `Level3` for every `k` and batch size, and at `Level1`, the level the
/// runtime uses, for k = 1 to 48, 64, 80 and 96 and batches of 2, 3, 5 and 9:
/// `docs/performance.md`): its reductions over the `k` axis (the
/// scores' centring) vectorise by the alignment of each episode's row, which is that of a
/// call of its own only when `k` floats fill whole 64-byte lines. Padding a batch to one `k`
/// changes the softmax and the centring sums, so episodes of different `k` never share a call.
pub const SELECTOR_BATCH_MULTIPLE: usize = 16;

impl Models<'_> {
    /// Whether the bundle has the model `name`.
    pub fn has(&self, name: ModelName) -> bool {
        self.names.iter().any(|n| n == name.as_str())
    }

    /// P(class 1) of the classifier `name` for the rows of every episode of a chunk, in one
    /// call: `rows[i]` holds episode i's rows (row-major, `d` values each; empty when it asks
    /// for none) and the result its probabilities. A tree ensemble scores each row on its own
    /// (one intra-op thread), so the values are those of one call per episode.
    /// With a memo, only the episodes whose rows it has not kept are in the call.
    pub fn predict_chunk(
        &self,
        name: ModelName,
        rows: &[&[f32]],
        d: usize,
    ) -> Result<Vec<Vec<f32>>, OrtError> {
        debug_assert!(
            rows.iter().all(|r| r.len() % d.max(1) == 0),
            "whole rows only"
        );
        self.through_memo(
            rows,
            |r| (!r.is_empty()).then(|| input_key(name.as_str(), &[d], r)),
            |asked| self.predict_rows(name, asked, d),
        )
    }

    /// The outputs of `inputs`, in their order. Without a memo, `compute` of them all. With
    /// one, the kept outputs, and `compute` of the inputs not kept; an input without a key is
    /// not computed and gets an empty output, so `key` gives `None` only for an input that
    /// `compute` answers with nothing (one that asks for no row).
    fn through_memo<T: Copy>(
        &self,
        inputs: &[T],
        key: impl Fn(T) -> Option<InputKey>,
        compute: impl FnOnce(&[T]) -> Result<Vec<Vec<f32>>, OrtError>,
    ) -> Result<Vec<Vec<f32>>, OrtError> {
        let Some(memo) = self.memo else {
            return compute(inputs);
        };
        let keys: Vec<Option<InputKey>> = inputs.iter().map(|&x| key(x)).collect();
        let mut out = memo.get_all(&keys);
        // (input, its key) of every input with a key and no kept output.
        let missing: Vec<(usize, InputKey)> = keys
            .iter()
            .zip(&out)
            .enumerate()
            .filter_map(|(i, (k, kept))| k.filter(|_| kept.is_none()).map(|k| (i, k)))
            .collect();
        if !missing.is_empty() {
            let asked: Vec<T> = missing.iter().map(|&(i, _)| inputs[i]).collect();
            let got = compute(&asked)?;
            debug_assert_eq!(got.len(), asked.len(), "one output per input");
            memo.keep_all(
                missing
                    .iter()
                    .zip(&got)
                    .map(|(&(_, k), v)| (k, v.as_slice())),
            );
            for (&(i, _), v) in missing.iter().zip(got) {
                out[i] = Some(v);
            }
        }
        Ok(out.into_iter().map(Option::unwrap_or_default).collect())
    }

    /// [`Models::predict_chunk`] without the memo: one call for every row.
    fn predict_rows(
        &self,
        name: ModelName,
        rows: &[&[f32]],
        d: usize,
    ) -> Result<Vec<Vec<f32>>, OrtError> {
        let all = rows.concat();
        let p = self
            .pool
            .with(|w| w.predict_proba(name.as_str(), &all, d))?;
        let mut rest = p.as_slice();
        Ok(rows
            .iter()
            .map(|r| {
                let (mine, tail) = rest.split_at((r.len() / d.max(1)).min(rest.len()));
                rest = tail;
                mine.to_vec()
            })
            .collect())
    }

    /// The selector's scores for every episode of a chunk: `sets[i]` is episode i's tokens
    /// (`k` tokens, row-major) and `k` (0: no call). Episodes of one `k` that is a multiple of
    /// [`SELECTOR_BATCH_MULTIPLE`] (and one token width) share a call; the others are scored
    /// alone.
    /// With a memo, only the episodes whose tokens it has not kept are scored.
    pub fn score_chunk(&self, sets: &[(&[f32], usize)]) -> Result<Vec<Vec<f32>>, OrtError> {
        let name = ModelName::Selector;
        // Every token is unmasked (`score_sets`), so the tokens and their shape are the input.
        self.through_memo(
            sets,
            |(tokens, k)| (k > 0).then(|| input_key(name.as_str(), &[k, tokens.len() / k], tokens)),
            |asked| self.score_sets(asked),
        )
    }

    /// [`Models::score_chunk`] without the memo.
    fn score_sets(&self, sets: &[(&[f32], usize)]) -> Result<Vec<Vec<f32>>, OrtError> {
        let mut out = vec![Vec::new(); sets.len()];
        // Calls in the order of their first episode: ((k, t), the episodes it scores).
        let mut calls: Vec<((usize, usize), Vec<usize>)> = Vec::new();
        for (i, &(tokens, k)) in sets.iter().enumerate() {
            if k == 0 {
                continue;
            }
            let shape = (k, tokens.len() / k);
            let shared = k.is_multiple_of(SELECTOR_BATCH_MULTIPLE);
            match calls.iter_mut().find(|(s, _)| shared && *s == shape) {
                Some((_, eps)) => eps.push(i),
                None => calls.push((shape, vec![i])),
            }
        }
        let name = ModelName::Selector.as_str();
        self.pool.with(|w| {
            for ((k, t), eps) in &calls {
                let tokens: Vec<f32> = eps.iter().flat_map(|&i| sets[i].0).copied().collect();
                let mask = vec![true; eps.len() * k];
                let scores = w.score_tokens(name, &tokens, &mask, eps.len(), *k, *t)?;
                for (&i, s) in eps.iter().zip(scores.chunks_exact(*k)) {
                    out[i] = s.to_vec();
                }
            }
            Ok(())
        })?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_names_round_trip_and_list_the_valid_ones() {
        for m in ModelName::ALL {
            assert_eq!(m.to_string().parse::<ModelName>(), Ok(m));
        }
        assert_eq!(MODEL_NAMES, ModelName::ALL.map(ModelName::as_str));
        let e = "selektor".parse::<ModelName>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown model `selektor` (pre_gate, pre_ranker, boundary_gate, terminal, selector, confirm)"
        );
    }

    #[test]
    fn every_threshold_is_named_once() {
        let set: std::collections::BTreeSet<_> = THRESHOLD_NAMES
            .iter()
            .chain(&OPTIONAL_THRESHOLD_NAMES)
            .collect();
        assert_eq!(
            set.len(),
            THRESHOLD_NAMES.len() + OPTIONAL_THRESHOLD_NAMES.len()
        );
        assert!(
            PROBABILITY_THRESHOLDS
                .iter()
                .all(|n| THRESHOLD_NAMES.contains(n) || OPTIONAL_THRESHOLD_NAMES.contains(n))
        );
    }
}
