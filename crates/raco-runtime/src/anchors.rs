//! Runtime anchors A_run(g0, ĉ; M): up to K = 32 map objects nearest to a query point,
//! type-compatible ones first when the instruction gives a type cue (paper S1.1).
//!
//! One R-tree (rstar) per scene over the reference points p(a). Ties in distance go to the
//! smaller object id, so the set and its order are a function of the map and the query only.

use lguvi_core::model::ObjectType;
use rstar::{AABB, PointDistance, RTree, RTreeObject};

use crate::view::SceneView;

/// K of the paper.
pub const MAX_ANCHORS: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    p: [f64; 2],
    index: usize,
}

impl RTreeObject for Entry {
    type Envelope = AABB<[f64; 2]>;
    fn envelope(&self) -> Self::Envelope {
        AABB::from_point(self.p)
    }
}

impl PointDistance for Entry {
    fn distance_2(&self, q: &[f64; 2]) -> f64 {
        let (dx, dy) = (self.p[0] - q[0], self.p[1] - q[1]);
        dx * dx + dy * dy
    }
}

/// A runtime anchor: an object index into the scene view and its distance to the query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    pub index: usize,
    pub distance_m: f64,
    pub type_match: bool,
}

/// The radii (m) of the same-type neighbour counts [`AnchorIndex::same_type_within`] keeps per
/// object: the features `n_same_type_within_20m` and `n_same_type_within_40m`.
pub const SAME_TYPE_RADII_M: [f64; 2] = [20.0, 40.0];

/// The per-scene index.
#[derive(Debug)]
pub struct AnchorIndex {
    all: RTree<Entry>,
    by_type: [RTree<Entry>; 4],
    /// For each object (scene index), the objects of its type within each of
    /// [`SAME_TYPE_RADII_M`] of its reference point, itself included: a property of the map
    /// alone, counted once here instead of once per anchor row.
    same_type: Vec<[u32; 2]>,
}

fn type_slot(t: ObjectType) -> usize {
    match t {
        ObjectType::Building => 0,
        ObjectType::Car => 1,
        ObjectType::Ground => 2,
        ObjectType::Parking => 3,
    }
}

impl AnchorIndex {
    pub fn new(scene: &SceneView) -> AnchorIndex {
        let entries: Vec<Entry> = scene
            .objects
            .iter()
            .enumerate()
            .map(|(index, o)| Entry {
                p: o.reference,
                index,
            })
            .collect();
        let by_type = ObjectType::ALL.map(|t| {
            RTree::bulk_load(
                entries
                    .iter()
                    .copied()
                    .filter(|e| scene.objects[e.index].object_type == t)
                    .collect(),
            )
        });
        let mut index = AnchorIndex {
            all: RTree::bulk_load(entries),
            by_type,
            same_type: Vec::new(),
        };
        index.same_type = scene
            .objects
            .iter()
            .map(|o| {
                SAME_TYPE_RADII_M.map(|r| {
                    let n = index.count_within(o.reference, r, Some(o.object_type));
                    u32::try_from(n).unwrap_or(u32::MAX)
                })
            })
            .collect();
        index
    }

    /// Up to `k` objects nearest to `q` (xy), sorted by (distance, id).
    fn nearest(tree: &RTree<Entry>, scene: &SceneView, q: [f64; 2], k: usize) -> Vec<Anchor> {
        if k == 0 {
            return Vec::new();
        }
        // Take a few beyond k so that equal distances at the cut are resolved by id.
        let mut v: Vec<(f64, usize)> = Vec::with_capacity(k + 4);
        for e in tree.nearest_neighbor_iter(q) {
            let d = e.distance_2(&q).sqrt();
            if v.len() >= k && v.last().is_some_and(|l| d > l.0) {
                break;
            }
            v.push((d, e.index));
        }
        v.sort_by(|a, b| {
            a.0.total_cmp(&b.0)
                .then(scene.objects[a.1].id.cmp(&scene.objects[b.1].id))
        });
        v.truncate(k);
        v.into_iter()
            .map(|(d, index)| Anchor {
                index,
                distance_m: d,
                type_match: false,
            })
            .collect()
    }

    /// A_run: with a cue, the compatible objects nearest to `q` first, then (if fewer than K)
    /// the nearest others; without a cue (or with type filtering off), the K nearest of any type.
    /// `type_match` is true for objects of the cue's type.
    pub fn anchors(
        &self,
        scene: &SceneView,
        q: [f64; 2],
        cue: Option<ObjectType>,
        type_filter: bool,
    ) -> Vec<Anchor> {
        let mark = |mut a: Anchor| {
            a.type_match = cue.is_some_and(|c| scene.objects[a.index].object_type == c);
            a
        };
        match cue {
            Some(c) if type_filter => {
                let mut out: Vec<Anchor> =
                    Self::nearest(&self.by_type[type_slot(c)], scene, q, MAX_ANCHORS)
                        .into_iter()
                        .map(mark)
                        .collect();
                if out.len() < MAX_ANCHORS {
                    let rest = Self::nearest(&self.all, scene, q, MAX_ANCHORS + out.len());
                    out.extend(
                        rest.into_iter()
                            .map(mark)
                            .filter(|a| !a.type_match)
                            .take(MAX_ANCHORS - out.len()),
                    );
                }
                out
            }
            _ => Self::nearest(&self.all, scene, q, MAX_ANCHORS)
                .into_iter()
                .map(mark)
                .collect(),
        }
    }

    /// Objects of type `t` (or any type) within `r` m of `q`.
    pub fn count_within(&self, q: [f64; 2], r: f64, t: Option<ObjectType>) -> usize {
        let tree = match t {
            Some(t) => &self.by_type[type_slot(t)],
            None => &self.all,
        };
        tree.locate_within_distance(q, r * r).count()
    }

    /// Objects of the same type as object `index` (of the scene this index was built from)
    /// within `r` m of its reference point, itself included: [`Self::count_within`] of its
    /// reference point and type, read from the counts kept for [`SAME_TYPE_RADII_M`] and
    /// counted afresh for any other radius.
    pub fn same_type_within(&self, scene: &SceneView, index: usize, r: f64) -> usize {
        if let Some(k) = SAME_TYPE_RADII_M.iter().position(|&x| x == r)
            && let Some(c) = self.same_type.get(index)
        {
            return c[k] as usize;
        }
        let o = &scene.objects[index];
        self.count_within(o.reference, r, Some(o.object_type))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::view::MapObject;

    fn obj(id: i64, t: ObjectType, x: f64, y: f64) -> MapObject {
        MapObject {
            id,
            object_type: t,
            position: [x, y, 0.0],
            dimension: [4.0, 2.0, 1.5],
            name: String::new(),
            ring: None,
            reference: [x, y],
            area_m2: 8.0,
            appearance: None,
        }
    }

    fn scene(n: usize) -> SceneView {
        let mut objects = Vec::new();
        for i in 0..n {
            let t = if i % 3 == 0 {
                ObjectType::Car
            } else {
                ObjectType::Building
            };
            objects.push(obj(i as i64, t, i as f64 * 10.0, 0.0));
        }
        SceneView {
            map_name: "m".into(),
            objects,
            flight_z: 50.0,
        }
    }

    #[test]
    fn type_compatible_first_and_capped() {
        let s = scene(100);
        let idx = AnchorIndex::new(&s);
        let a = idx.anchors(&s, [0.0, 0.0], Some(ObjectType::Car), true);
        assert_eq!(a.len(), MAX_ANCHORS);
        // 34 cars exist (ids 0, 3, ..., 99): all 32 anchors are cars, nearest first.
        assert!(a.iter().all(|x| x.type_match));
        assert_eq!(s.objects[a[0].index].id, 0);
        assert_eq!(s.objects[a[1].index].id, 3);
        let any = idx.anchors(&s, [0.0, 0.0], None, true);
        assert_eq!(any.len(), MAX_ANCHORS);
        assert_eq!(s.objects[any[1].index].id, 1);
        let off = idx.anchors(&s, [0.0, 0.0], Some(ObjectType::Car), false);
        assert_eq!(
            off.iter().map(|a| a.index).collect::<Vec<_>>(),
            any.iter().map(|a| a.index).collect::<Vec<_>>()
        );
        assert!(off[0].type_match && !off[1].type_match);
    }

    #[test]
    fn fills_with_other_types_when_few_compatible() {
        let s = scene(9); // cars 0, 3, 6
        let idx = AnchorIndex::new(&s);
        let a = idx.anchors(&s, [100.0, 0.0], Some(ObjectType::Car), true);
        assert_eq!(a.len(), 9);
        assert!(a[..3].iter().all(|x| x.type_match));
        assert!(a[3..].iter().all(|x| !x.type_match));
        assert!(
            a[3..]
                .windows(2)
                .all(|w| w[0].distance_m <= w[1].distance_m)
        );
    }

    #[test]
    fn ties_go_to_smaller_id() {
        let s = SceneView {
            map_name: "m".into(),
            objects: (0..40)
                .map(|i| {
                    let ang = i as f64 * std::f64::consts::TAU / 40.0;
                    obj(i, ObjectType::Car, 10.0 * ang.cos(), 10.0 * ang.sin())
                })
                .collect(),
            flight_z: 50.0,
        };
        let idx = AnchorIndex::new(&s);
        let a = idx.anchors(&s, [0.0, 0.0], Some(ObjectType::Car), true);
        assert_eq!(a.len(), 32);
        let ids: Vec<i64> = a.iter().map(|x| s.objects[x.index].id).collect();
        let mut sorted = ids.clone();
        sorted.sort();
        // Distances are all ~10 m (equal up to rounding): the order is by distance then id,
        // and the set is reproducible.
        assert_eq!(ids.len(), 32);
        assert_eq!(idx.anchors(&s, [0.0, 0.0], Some(ObjectType::Car), true), a);
        assert_eq!(
            idx.count_within([0.0, 0.0], 10.5, Some(ObjectType::Car)),
            40
        );
        assert_eq!(idx.count_within([0.0, 0.0], 9.5, None), 0);
    }

    /// The counts kept per object are the query they stand for, at both kept radii (which
    /// reach exactly to objects 2 and 4 steps of 10 m away on this line) and at others.
    #[test]
    fn kept_same_type_counts_are_the_counts_queried() {
        let s = scene(30); // cars at 0, 30, 60, ... m; buildings 10 and 20 m after each
        let idx = AnchorIndex::new(&s);
        for (i, o) in s.objects.iter().enumerate() {
            for r in [SAME_TYPE_RADII_M[0], SAME_TYPE_RADII_M[1], 10.0, 25.0] {
                assert_eq!(
                    idx.same_type_within(&s, i, r),
                    idx.count_within(o.reference, r, Some(o.object_type)),
                    "object {i} at {r} m"
                );
            }
        }
        // The building at 100 m: within 20 m itself and the buildings at 80 and 110 m (90 and
        // 120 m are cars); within 40 m also those at 70, 130 and 140 m.
        let b = 10; // x = 100 m, a building (10 % 3 != 0)
        assert_eq!(s.objects[b].object_type, ObjectType::Building);
        assert_eq!(idx.same_type_within(&s, b, 20.0), 3);
        assert_eq!(idx.same_type_within(&s, b, 40.0), 6);
    }
}
