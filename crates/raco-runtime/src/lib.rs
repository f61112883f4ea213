//! # raco-runtime
//!
//! RACO wraps a two-stage UAV-VLN backbone and corrects its coarse goal before Stage 1, at the
//! Stage-1 → Stage-2 boundary (with a bounded replan) and at the terminal state.
//!
//! Its central promise is that it never sees ground truth. The RACO modules — [`parser`],
//! [`anchors`], the correction stages in [`stages`] and the episode flow in [`runner`] —
//! consume only a [`view::RuntimeEpisode`] (instruction, start pose, map name), the
//! target-agnostic [`view::SceneView`] and what the [`backbone::Backbone`] says. None of these
//! types can carry a target id, target position, candidate pool, distractor or label. The
//! simulated backbone in [`world`] stands for the world's perception and may read ground truth;
//! RACO sees only its outputs. [`offline`] builds training labels from runs and ground truth,
//! after the fact, and [`record`] draws targets and zones into MCAP recordings for Foxglove
//! after the runs.
//!
//! - [`stages`]: one module per correction ([`stages::pre`], [`stages::boundary`] with the
//!   candidate [`stages::selector`], [`stages::terminal`]), each with its feature rows built by
//!   name, its decision, its rule and its model call; [`features`] re-exports the feature
//!   lists for the training exports.
//! - [`runner`]: [`runner::run_episode`], the paper's algorithm calling the stages in order,
//!   and [`runner::LoadedModels`], a bundle opened against the stages' feature lists.
//! - [`models`]: model names, decision thresholds and the per-run model handle; [`variant`]:
//!   the variants of SPEC §5 and what each turns on ([`variant::Plan`]).
//! - [`executor`]: HETT's protocol (50 m AGL, forward 5 m / turn ±30°, move_iteration 10,
//!   max action length 20).
//! - [`onnx`] + [`bundle`]: ONNX Runtime (`load-dynamic`, the library from the `onnxruntime`
//!   wheel) and the model bundle folder with its manifest.
//! - [`eval`]: a whole split in parallel, scored with lguvi-core.
//! - [`session`]: one prepared runtime (world, runtime maps, backbone, models, the checks
//!   before a run: no bundle, partial bundle, a bundle trained for another backbone) that
//!   `raco-cli` and `raco_py` both use.
//!
//! Imports go one way: `stages` sit below `runner` (and `models` below `stages`), so no two
//! modules import each other.

pub mod anchors;
pub mod backbone;
pub mod bundle;
pub mod eval;
pub mod executor;
pub mod features;
#[doc(hidden)]
pub mod fuzzing;
pub mod learned;
pub mod models;
pub mod names;
pub mod offline;
pub mod onnx;
pub mod parser;
pub mod record;
pub mod runner;
pub mod session;
pub mod stages;
pub mod variant;
pub mod view;
pub mod world;

pub use view::{MapObject, RuntimeEpisode, SceneView};
