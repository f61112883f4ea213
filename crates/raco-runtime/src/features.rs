//! RACO's runtime features (paper Table S1) under one name, for the code that exports them for
//! training (`raco-cli features`, `raco_py`, [`crate::offline`]): one implementation for the
//! runtime and for training.
//!
//! Four groups feed the learned decision modules: the pre-stage gate (one row per episode),
//! the pre-stage ranker (one row per runtime anchor), the boundary gate (one row per episode)
//! and the terminal scorer (one row per scale action α); the candidate selector reads one
//! token per anchor. Each group has an ordered list of named features and a schema hash
//! ([`crate::bundle::schema_hash`]); a bundle trained on another list is refused.
//!
//! Each group is owned, built by name and documented by its stage in [`crate::stages`]; this
//! module only re-exports the lists and the shared types, so the older paths keep working.

pub use crate::stages::boundary::{BOUNDARY_GATE, BoundaryState};
pub use crate::stages::confirm::CONFIRM;
pub use crate::stages::context::{AnchorStats, EpisodeContext, similarity};
pub use crate::stages::pre::{PRE_GATE, PRE_RANKER};
pub use crate::stages::selector::{SELECTOR_SCALARS, selector_features};
pub use crate::stages::terminal::{ALPHAS, TERMINAL, TerminalState, m_geo};
