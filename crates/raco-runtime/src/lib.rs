//! # raco-runtime
//!
//! RACO wraps a two-stage UAV-VLN backbone and corrects its coarse goal. Its central promise is
//! that it never sees ground truth: this crate's modules consume only a [`RuntimeEpisode`]
//! (instruction, start pose, map) and a [`SceneView`] (the target-agnostic object map). Neither
//! type can carry a target id, target position, candidate pool, distractor or label, because
//! their constructors copy only the observable fields out of the loaded data.
//!
//! This first version holds the runtime view; the parser, anchors, features, models, executor
//! and corrections arrive with the runtime issue and are written against these types only.

use lguvi_core::model::{Episode, ObjectType, Pose, Scene};

/// What the agent is told at the start of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeEpisode {
    /// `(map, object, desc)` only as an opaque key for logging and result files. The object
    /// number is not exposed: it would name the target.
    key: String,
    pub map_name: String,
    pub instruction: String,
    pub start_pose: Pose,
}

impl RuntimeEpisode {
    /// Copies the observable fields of a loaded episode. The key is a hash of the id so that it
    /// cannot be parsed back into the target's object id.
    pub fn from_episode(ep: &Episode) -> RuntimeEpisode {
        let key = format!(
            "{:016x}",
            lguvi_core::rng::fnv1a64(ep.id.to_string().as_bytes())
        );
        RuntimeEpisode {
            key,
            map_name: ep.id.map_name.clone(),
            instruction: ep.instruction.clone(),
            start_pose: *ep.start_pose(),
        }
    }

    pub fn key(&self) -> &str {
        &self.key
    }
}

/// An object as the runtime may know it: what a map of the city shows. No descriptions (they
/// are annotations of targets), no notion of which object an episode is about.
#[derive(Debug, Clone, PartialEq)]
pub struct MapObject {
    pub id: i64,
    pub object_type: ObjectType,
    pub position: [f64; 3],
    pub dimension: [f64; 3],
    pub contour: Vec<[f64; 2]>,
    pub name: String,
}

/// The target-agnostic object map of one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneView {
    pub map_name: String,
    pub objects: Vec<MapObject>,
}

impl SceneView {
    pub fn from_scene(scene: &Scene) -> SceneView {
        SceneView {
            map_name: scene.map_name.clone(),
            objects: scene
                .objects
                .iter()
                .map(|o| MapObject {
                    id: o.id,
                    object_type: o.object_type,
                    position: o.position,
                    dimension: o.dimension,
                    contour: o.contour.clone(),
                    name: o.name.clone(),
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lguvi_core::model::{EpisodeId, Split};

    fn episode(obj: i64, target: [f64; 3]) -> Episode {
        Episode {
            id: EpisodeId {
                map_name: "birmingham_block_1".into(),
                object_id: obj,
                desc_id: 0,
            },
            split: Split::ValSeen,
            area: "birmingham".into(),
            block: "1".into(),
            instruction: "the red car next to the library".into(),
            trajectory: vec![Pose {
                xyz: [1.0, 2.0, 60.0],
                yaw_rad: 0.3,
                pitch_rad: 0.0,
            }],
            marker_positions: vec![target],
            target_position: target,
            total_score: 3.0,
            dist_marker_to_target: 0.0,
            dist_start_to_target: None,
            record_index: 0,
        }
    }

    #[test]
    fn runtime_view_ignores_ground_truth() {
        let a = RuntimeEpisode::from_episode(&episode(5, [10.0, 10.0, 2.0]));
        let mut scrambled = episode(5, [-300.0, 99.0, 7.0]);
        scrambled.marker_positions = vec![[0.0, 0.0, 0.0]];
        scrambled.dist_marker_to_target = 123.0;
        let b = RuntimeEpisode::from_episode(&scrambled);
        assert_eq!(a, b);
        assert_eq!(a.key().len(), 16);
        assert!(!a.key().contains("birmingham"));
        assert_eq!(a.instruction, "the red car next to the library");
    }
}
