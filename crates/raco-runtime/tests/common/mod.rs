//! The small embedded world the runtime's integration tests fly: the generator at seed 5 and
//! scale 0.02 (a few hundred episodes over every map), loaded as a user's folder would be.

use std::collections::BTreeMap;

use lguvi_core::loader::{LoadOptions, load_dataset};
use lguvi_core::model::Dataset;
use lguvi_core::synth::{SynthConfig, generate};
use raco_runtime::view::{AppearanceTable, SceneView, load_appearance, scene_views};
use raco_runtime::world::{AttributeTable, load_world_files};

pub struct SmallWorld {
    pub ds: Dataset,
    pub views: BTreeMap<String, SceneView>,
    /// The generator's world files (attribute table and seed) the simulator perceives through.
    pub files: Option<(AttributeTable, u64)>,
}

pub fn small_world() -> SmallWorld {
    small_world_and_appearance().0
}

/// [`small_world`] and its image features, as a session reads them.
pub fn small_world_and_appearance() -> (SmallWorld, Option<AppearanceTable>) {
    let src = generate(&SynthConfig {
        seed: 5,
        scale: 0.02,
    })
    .unwrap();
    let ds = load_dataset(&src, &LoadOptions::default()).unwrap();
    let app = load_appearance(&src).unwrap();
    let views = scene_views(&ds, app.as_ref());
    let files = load_world_files(&src).unwrap();
    (SmallWorld { ds, views, files }, app)
}
