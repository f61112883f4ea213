//! The JSON records the generator writes, in the real CityNav/CityRefer layout (SPEC §2.1) plus
//! the two generator-only files. Field order is fixed by the structs and keyed maps are written
//! in an explicit order, so the same seed always gives the same bytes.

use std::collections::BTreeMap;

use serde::Serialize;
use serde::ser::{SerializeMap, Serializer};

/// A JSON object whose entries are written in the given order.
pub struct Ordered<V>(pub Vec<(String, V)>);

impl<V: Serialize> Serialize for Ordered<V> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// One object of `cityrefer/objects.json`.
#[derive(Serialize)]
pub struct ObjectOut<'a> {
    pub map_name: &'a str,
    pub id: i64,
    pub name: &'a str,
    pub object_type: &'static str,
    pub position: [f64; 3],
    pub dimension: [f64; 3],
    pub descriptions: Vec<&'a str>,
    pub contour: &'a [[f64; 2]],
}

/// One entry of `cityrefer/processed_descriptions.json`.
#[derive(Serialize)]
pub struct ProcessedOut<'a> {
    pub target: &'a str,
    pub landmarks: &'a [String],
    pub surroundings: &'a [String],
}

/// One object of `lguvi_synth/object_appearance.json`.
#[derive(Serialize)]
pub struct AppearanceOut<'a> {
    pub attributes: &'a BTreeMap<&'static str, &'static str>,
    pub appearance: &'a [f32],
}

/// `block` is a string in most real records and an int in some.
#[derive(Serialize)]
#[serde(untagged)]
pub enum BlockOut<'a> {
    Str(&'a str),
    Int(i64),
}

/// `[x,y,z,yaw,pitch]` poses, or `[x,y,z,dx,dy,dz]` ones.
#[derive(Serialize)]
#[serde(untagged)]
pub enum TrajectoryOut<'a> {
    Five(&'a [[f64; 5]]),
    Six(Vec<[f64; 6]>),
}

/// One record of `citynav/citynav_{split}.json`.
#[derive(Serialize)]
pub struct RecordOut<'a> {
    pub area: &'a str,
    pub block: BlockOut<'a>,
    pub object_ids: [i64; 1],
    pub ann_ids: [i64; 1],
    pub descriptions: [&'a str; 1],
    pub trajectory: TrajectoryOut<'a>,
    pub marker_positions: [[f64; 3]; 1],
    pub target_positions: Vec<[f64; 3]>,
    pub total_score: f64,
    pub dist_marker_to_target: f64,
    pub split: &'static str,
    pub dist_start_to_target: f64,
}

/// `lguvi_synth/manifest.json`.
#[derive(Serialize)]
pub struct ManifestOut {
    pub generator: &'static str,
    pub seed: u64,
    pub scale: f64,
    pub appearance_dim: usize,
    pub maps: usize,
    pub objects: Ordered<usize>,
    pub records: Ordered<usize>,
    pub episodes_after_marker_filter: Ordered<usize>,
}
