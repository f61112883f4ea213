//! # lguvi-core
//!
//! The ground LG-UVI stands on, with no knowledge of RACO or Python:
//!
//! - [`model`]: validated CityNav/CityRefer types (scenes, objects, episodes, splits).
//! - [`maps`]: the 40 SensatUrban maps (bounds, ground levels) and CityNav's seen/unseen lists.
//! - [`source`] + [`jsonscan`] + [`loader`]: reading the real layout, dirty records included,
//!   with per-record errors naming file, record and field.
//! - [`synth`]: the embedded synthetic dataset, written in exactly the real layout.
//! - [`geometry`]: the one 2-D geometry kit (contours and zone buffers, the generator's shapes).
//! - [`lguvi`]: candidate pools, hard distractors, type-aware inspection zones.
//! - [`hash`]: sha256 as hex, the one hash helper of the workspace.
//! - [`trajectories`] + [`metrics`] + [`score`]: scoring any method's trajectories under a
//!   named profile; [`stats`]: bootstrap intervals and paired comparisons; [`summary`]: Table 1.
//!
//! Parallel work uses rayon; every result is byte-identical at any thread count because
//! per-episode results are collected in episode order before any reduction.

#[doc(hidden)]
pub mod fuzzing;
pub mod geometry;
pub mod hash;
pub mod jsonscan;
pub mod lguvi;
pub mod loader;
pub mod maps;
pub mod metrics;
pub mod model;
pub mod perception;
pub mod recording;
pub mod rng;
pub mod score;
pub mod source;
pub mod stats;
pub mod summary;
pub mod synth;
pub mod trajectories;
mod trajectory_set;

pub use model::*;
