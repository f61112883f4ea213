//! RACO's three corrections, one module each, in the order of the paper's algorithm:
//!
//! - [`pre`]: before Stage 1, the gate ρ_pre and the ranker u_j, Γ_pre (S1.2);
//! - [`boundary`]: at the Stage-1 → Stage-2 handoff, the boundary gate p_B, the `top_score`
//!   picker and the bounded replan (S1.3), reading the candidate [`selector`]'s scores;
//! - [`terminal`]: after Stage 2, the scale-adaptive move toward p(a_T) in the 20–35 m band
//!   and its ablations (S1.4).
//!
//! Each stage module owns its feature row(s) (paper Table S1) and their published name list
//! ([`PRE_GATE`], [`PRE_RANKER`], [`BOUNDARY_GATE`], [`TERMINAL`], [`selector_features`]), its
//! decision type, its rule with the paper's constants, and its model call. A row is a struct
//! declared with `row::feature_row!`: the name list is generated from its fields and the row
//! is filled by field name, so names and values cannot drift apart (see `row`). The bundle's
//! schema hash ([`crate::bundle::schema_hash`]) is computed from those name lists; a bundle
//! trained on another list is refused.
//!
//! [`context`] holds what every stage reads ([`EpisodeContext`], [`AnchorStats`]). Every input
//! is runtime-observable: the instruction, the start pose, the backbone's outputs, the
//! target-agnostic map, the executed trajectory and RACO's own earlier decisions. Missing or
//! invalid values are 0, as in the paper.
//!
//! The stages sit below [`crate::runner`], which calls them in order; they import only
//! [`crate::models`] (names, thresholds, the per-run handle) and the runtime's lower modules.

pub mod boundary;
pub mod confirm;
pub mod context;
pub mod pre;
pub(crate) mod row;
pub mod selector;
pub mod terminal;

pub use boundary::{BOUNDARY_GATE, BoundaryDecision, BoundaryState};
pub use confirm::{CONFIRM, ConfirmDecision, ConfirmOutcome, ConfirmState};
pub use context::{AnchorSet, AnchorStats, EpisodeContext};
pub use pre::{PRE_GATE, PRE_RANKER, PreDecision};
pub use selector::{SELECTOR_SCALARS, selector_features};
pub use terminal::{ALPHAS, TERMINAL, TerminalDecision, TerminalMode, TerminalState};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::schema_hash;

    #[test]
    fn names_are_unique() {
        for names in [
            PRE_GATE,
            PRE_RANKER,
            BOUNDARY_GATE,
            TERMINAL,
            SELECTOR_SCALARS,
            CONFIRM,
        ] {
            let set: std::collections::BTreeSet<_> = names.iter().collect();
            assert_eq!(set.len(), names.len());
        }
        assert_eq!(PRE_GATE.len(), 24);
        assert_eq!(PRE_RANKER.len(), 32);
        assert_eq!(BOUNDARY_GATE.len(), 40);
        assert_eq!(TERMINAL.len(), 31);
        assert_eq!(SELECTOR_SCALARS.len(), 21);
        assert_eq!(CONFIRM.len(), 36);
    }

    /// The schema hashes of the committed bundle (`models/embedded/manifest.json`): the name
    /// lists, and so the order of every row's fields, are those it was trained on.
    #[test]
    fn schema_hashes_are_the_committed_bundles() {
        assert_eq!(schema_hash(PRE_GATE), "ac3d548f63a14691");
        assert_eq!(schema_hash(PRE_RANKER), "47029d5800f0cd08");
        assert_eq!(schema_hash(BOUNDARY_GATE), "96c07c8e3809be73");
        assert_eq!(schema_hash(TERMINAL), "1461a9213823475d");
        assert_eq!(schema_hash(CONFIRM), "12df3b852896e2f3");
        let sel = selector_features(lguvi_core::synth::APPEARANCE_DIM);
        let sel: Vec<&str> = sel.iter().map(String::as_str).collect();
        assert_eq!(schema_hash(&sel), "eafc2557664f2bc6");
    }
}
