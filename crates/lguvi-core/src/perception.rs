//! What a nadir camera sees at a pose: the perception model the evaluator's `Visible`
//! diagnostic uses, shared with the runtime's backbones: the learned backbone's Stage 2, RACO's
//! confirmation stage, and the simulated backbone's Stage 2 when its parameter file says
//! `[stage2_view] value = "camera"` (the compiled-in `sim_hett_camera.toml` does; `sim_hett.toml`
//! keeps the 50 m disc).
//!
//! # Sources
//! - The camera footprint is CityNav's `space.view_area_corners`: a square centred below the UAV
//!   with half-size equal to its altitude above ground, rotated by yaw — a nadir camera with a
//!   90° field of view (`shared/notes/PUBLISHED-FIGURES.md`). HETT flies at `--altitude 50`
//!   ([`crate::maps::FLIGHT_ALTITUDE_AGL_M`]), a 100 m × 100 m footprint.
//! - Objects are CityRefer's `objects.json` entries: the footprint is the `contour` (open ring,
//!   metres) repaired exactly as the builder repairs it ([`crate::geometry::repair_contour`]:
//!   convex hull of a non-simple ring, the `position`/`dimension` box for a degenerate one). The
//!   builder keeps a ring for region types only; here every type has one (a car's contour is its
//!   rotated box).
//!
//! # Model
//! - **Ground level** g of a map: CityNav's `ground_level_m` (`mapdata.py`, [`crate::maps`]). In
//!   the data every object's bottom, `position[2] − dimension[2]/2`, lies on it (the embedded
//!   dataset: all 7,282 objects of the 40 maps within 1 mm), and the flights' z is 30–150 m above
//!   it. A scene of a map without metadata (hand-built scenes) takes the lowest object bottom.
//! - **Prism** of an object: its footprint extruded from g to its top, `position[2] +
//!   dimension[2]/2`; a top less than [`MIN_PRISM_HEIGHT_M`] above g (or not above it at all) is
//!   raised to that height ([`PrismStatus::HeightFloor`]). Extruding from g, not from the
//!   object's own bottom, leaves no gap under an object on a slope to see through. An object
//!   whose `position` or `dimension` is not finite has no prism ([`PrismStatus::Excluded`]): it
//!   is never reported and occludes nothing; non-finite contour points are dropped before the
//!   repair.
//! - **Camera** ([`CameraPose`]): a nalgebra isometry, the UAV's position and a rotation by yaw
//!   about +z; the camera looks along −z. The view **frustum** is the square pyramid from the
//!   camera through the footprint square at ground level: a point p is in it when its depth
//!   d = z_c − p_z is positive and its offsets along the camera's x and y axes are both ≤ d.
//!   A camera not above g sees nothing.
//! - **In view** (`in_frustum`): some part of the object's prism lies in the frustum. Both the
//!   prism and the pyramid stand on the ground plane and the pyramid's cross-section shrinks with
//!   height, so this is exactly: the footprint polygon meets the ground footprint square (closed
//!   sets; tested in the camera's frame as vertex-in-square, nadir-in-polygon or edge-crossing).
//! - **Samples** of an object: on its roof, the centroid (area centroid of the footprint) and the
//!   footprint vertices (at most [`MAX_VERTEX_SAMPLES`], evenly strided); and the footprint point
//!   nearest to the camera's xy (the nadir itself when it is over the footprint) at roof height,
//!   half height and the ground — so a tall building seen from the side is seen by its wall. A
//!   sample counts when it is in the frustum. Self-occlusion is not modelled.
//! - **Occluders** are the solid types, Building and Car. Ground and Parking regions are
//!   surfaces: their box height is the spread of the points labelled with them (a car park's up
//!   to 3.7 m in the embedded data, with its cars standing on it), so they are seen like the
//!   others but hide nothing.
//! - **Occlusion**: a counting sample is unoccluded when the segment from the camera to it meets
//!   no *other* object's prism (parry ray casts against each prism's walls, with a BVH over the
//!   prisms; a segment whose camera end or sample end lies inside another prism is occluded — with
//!   both ends outside, a segment meets a prism standing on the ground iff it crosses a wall).
//!   Touching a wall within 1e-9 of the sample end does not count.
//! - **Visible** ([`Seen::visible`]): in view and at least one counting sample unoccluded.
//!   [`Seen::unoccluded_fraction`] = unoccluded / counting samples (0 when none counts).
//!
//! Results are deterministic: no randomness, [`PerceptionScene::view`] sorted by object id.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::Vector;
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::TriMesh;

use crate::geometry::{Ring, repair_contour};
use crate::model::{ObjectType, Scene};

/// The lowest a prism stands above the ground, metres (flat Ground and Parking regions are a
/// few decimetres thick in the data).
pub const MIN_PRISM_HEIGHT_M: f64 = 0.1;

/// The most footprint vertices sampled per object (beside its centroid and nearest point).
pub const MAX_VERTEX_SAMPLES: usize = 16;

/// A sample end closer to a wall hit than this share of the segment is not occluded by it.
const END_TOLERANCE: f64 = 1e-9;

/// The camera: position (metres, the map's frame) and yaw (radians, counter-clockwise from +x)
/// as an isometry; a nadir camera looking along −z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    pub iso: Isometry3<f64>,
}

impl CameraPose {
    pub fn new(position: [f64; 3], yaw_rad: f64) -> CameraPose {
        CameraPose {
            iso: Isometry3::new(
                Vector3::new(position[0], position[1], position[2]),
                Vector3::z() * yaw_rad,
            ),
        }
    }

    pub fn position(&self) -> [f64; 3] {
        let t = self.iso.translation.vector;
        [t.x, t.y, t.z]
    }

    /// `p` in the camera's frame (x, y along the footprint's axes; z up, the camera at 0).
    fn local(&self, p: [f64; 3]) -> Point3<f64> {
        self.iso
            .inverse_transform_point(&Point3::new(p[0], p[1], p[2]))
    }

    /// Whether `p` is in the view frustum (closed; the apex excluded).
    pub fn sees_point(&self, p: [f64; 3]) -> bool {
        let l = self.local(p);
        let d = -l.z;
        d > 0.0 && l.x.abs() <= d && l.y.abs() <= d
    }

    /// The footprint square's corners on the plane `ground_z` (CityNav's `view_area_corners`),
    /// counter-clockwise; `None` when the camera is not above that plane.
    pub fn footprint_corners(&self, ground_z: f64) -> Option<[[f64; 2]; 4]> {
        let h = self.position()[2] - ground_z;
        if h.is_nan() || h <= 0.0 {
            return None;
        }
        let c = |x: f64, y: f64| {
            let p = self.iso * Point3::new(x, y, -h);
            [p.x, p.y]
        };
        Some([c(-h, -h), c(h, -h), c(h, h), c(-h, h)])
    }
}

/// What happened to an object's prism.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PrismStatus {
    /// From the ground to the object's top.
    Full,
    /// The top was less than [`MIN_PRISM_HEIGHT_M`] above the ground: raised to it.
    HeightFloor,
    /// `position` or `dimension` not finite: no prism, never seen, occludes nothing.
    Excluded,
}

/// What the camera makes of one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen {
    pub object_id: i64,
    /// Some part of the object's prism is inside the view frustum.
    pub in_frustum: bool,
    /// Samples inside the frustum.
    pub samples_in_frustum: u32,
    /// Of those, the ones whose segment from the camera no other object's prism blocks.
    pub samples_unoccluded: u32,
    /// `samples_unoccluded / samples_in_frustum`, 0 when no sample is in the frustum.
    pub unoccluded_fraction: f64,
}

impl Seen {
    /// In view and at least one sample in the frustum unoccluded.
    pub fn visible(&self) -> bool {
        self.in_frustum && self.samples_unoccluded > 0
    }
}

struct Prism {
    id: i64,
    status: PrismStatus,
    ring: Option<Ring>,
    top: f64,
    /// Building or Car (see the module docs).
    occludes: bool,
    walls: Option<TriMesh>,
    aabb: Aabb,
}

/// A map's objects as prisms, built once per map, queried per pose.
pub struct PerceptionScene {
    ground_z: f64,
    /// Sorted by id (as the scene's objects are).
    prisms: Vec<Prism>,
    /// Over the prisms that are not excluded; leaf = index into `prisms`.
    bvh: Bvh,
}

impl std::fmt::Debug for PerceptionScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PerceptionScene")
            .field("ground_z", &self.ground_z)
            .field("objects", &self.prisms.len())
            .finish()
    }
}

fn v3(p: [f64; 3]) -> Vector {
    Vector::new(p[0], p[1], p[2])
}

/// The walls of a prism as a triangle mesh (two triangles per footprint edge).
fn walls(ring: &Ring, ground_z: f64, top: f64) -> Option<TriMesh> {
    let n = ring.points.len();
    let mut vertices = Vec::with_capacity(2 * n);
    for p in &ring.points {
        vertices.push(Vector::new(p[0], p[1], ground_z));
        vertices.push(Vector::new(p[0], p[1], top));
    }
    let idx = |i: usize| u32::try_from(i).ok();
    let mut indices = Vec::with_capacity(2 * n);
    for i in 0..n {
        let j = (i + 1) % n;
        let (b0, t0, b1, t1) = (idx(2 * i)?, idx(2 * i + 1)?, idx(2 * j)?, idx(2 * j + 1)?);
        indices.push([b0, b1, t1]);
        indices.push([b0, t1, t0]);
    }
    TriMesh::new(vertices, indices).ok()
}

fn finite3(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The map's ground level, or the lowest finite object bottom when the map has no metadata.
fn ground_level(scene: &Scene) -> f64 {
    if let Some(m) = crate::maps::meta(&scene.map_name) {
        return m.ground_level_m;
    }
    scene
        .objects
        .iter()
        .filter(|o| finite3(o.position) && finite3(o.dimension))
        .map(|o| o.position[2] - o.dimension[2] / 2.0)
        .fold(None, |acc: Option<f64>, b| {
            Some(acc.map_or(b, |a| a.min(b)))
        })
        .unwrap_or(0.0)
}

fn prism(o: &crate::model::SceneObject, ground_z: f64) -> Prism {
    let excluded = || Prism {
        id: o.id,
        status: PrismStatus::Excluded,
        ring: None,
        top: ground_z,
        occludes: false,
        walls: None,
        aabb: Aabb::new_invalid(),
    };
    if !finite3(o.position) || !finite3(o.dimension) {
        return excluded();
    }
    let contour: Vec<[f64; 2]> = o
        .contour
        .iter()
        .copied()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    let (ring, _) = repair_contour(&contour, [o.position[0], o.position[1]], o.dimension);
    let raw_top = o.position[2] + o.dimension[2] / 2.0;
    let (top, status) = if raw_top - ground_z >= MIN_PRISM_HEIGHT_M {
        (raw_top, PrismStatus::Full)
    } else {
        (ground_z + MIN_PRISM_HEIGHT_M, PrismStatus::HeightFloor)
    };
    let Some(walls) = walls(&ring, ground_z, top) else {
        return excluded();
    };
    let b = ring.bounds;
    Prism {
        id: o.id,
        status,
        aabb: Aabb::new(
            Vector::new(b[0], b[1], ground_z),
            Vector::new(b[2], b[3], top),
        ),
        ring: Some(ring),
        top,
        occludes: matches!(o.object_type, ObjectType::Building | ObjectType::Car),
        walls: Some(walls),
    }
}

/// Liang–Barsky: whether the segment a→b meets the square [−h, h]².
fn segment_meets_square(a: [f64; 2], b: [f64; 2], h: f64) -> bool {
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    let d = [b[0] - a[0], b[1] - a[1]];
    for k in 0..2 {
        for (p, q) in [(-d[k], a[k] + h), (d[k], h - a[k])] {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return false;
                }
            }
        }
    }
    true
}

/// Area centroid of a ring (vertex mean when the area is ~0).
fn centroid(points: &[[f64; 2]]) -> [f64; 2] {
    let n = points.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    // Relative to the first vertex: large coordinates lose no precision.
    let o = points[0];
    for i in 0..n {
        let p = [points[i][0] - o[0], points[i][1] - o[1]];
        let q = [points[(i + 1) % n][0] - o[0], points[(i + 1) % n][1] - o[1]];
        let cross = p[0] * q[1] - q[0] * p[1];
        a += cross;
        cx += (p[0] + q[0]) * cross;
        cy += (p[1] + q[1]) * cross;
    }
    if a.abs() < 1e-12 {
        let (sx, sy) = points
            .iter()
            .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
        return [sx / n as f64, sy / n as f64];
    }
    [o[0] + cx / (3.0 * a), o[1] + cy / (3.0 * a)]
}

/// The point of the ring's polygon nearest to `p` (`p` itself inside).
fn nearest_point(ring: &Ring, p: [f64; 2]) -> [f64; 2] {
    if ring.contains(p) {
        return p;
    }
    let pts = &ring.points;
    let mut best = (f64::INFINITY, pts[0]);
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
        let ab = [b[0] - a[0], b[1] - a[1]];
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = if len2 > 0.0 {
            (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
        let d = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
        if d < best.0 {
            best = (d, q);
        }
    }
    best.1
}

impl PerceptionScene {
    /// Builds the prisms of a map's objects (see the module docs for every rule).
    pub fn new(scene: &Scene) -> PerceptionScene {
        PerceptionScene::with_ground(scene, ground_level(scene))
    }

    /// Like [`PerceptionScene::new`] with the ground level given; a non-finite one is taken as 0.
    pub fn with_ground(scene: &Scene, ground_z: f64) -> PerceptionScene {
        let ground_z = if ground_z.is_finite() { ground_z } else { 0.0 };
        let mut prisms: Vec<Prism> = scene.objects.iter().map(|o| prism(o, ground_z)).collect();
        prisms.sort_by_key(|p| p.id);
        let bvh = Bvh::from_iter(
            BvhBuildStrategy::Binned,
            prisms
                .iter()
                .enumerate()
                .filter(|(_, p)| p.walls.is_some())
                .map(|(i, p)| (i, p.aabb)),
        );
        PerceptionScene {
            ground_z,
            prisms,
            bvh,
        }
    }

    pub fn ground_z(&self) -> f64 {
        self.ground_z
    }

    /// The prism status of object `id`, `None` for an id not in the scene.
    pub fn status(&self, id: i64) -> Option<PrismStatus> {
        self.index(id).map(|i| self.prisms[i].status)
    }

    fn index(&self, id: i64) -> Option<usize> {
        self.prisms.binary_search_by_key(&id, |p| p.id).ok()
    }

    /// Every object in view from `pose`, sorted by id.
    pub fn view(&self, pose: CameraPose) -> Vec<Seen> {
        self.candidates(pose)
            .into_iter()
            .filter_map(|i| {
                let s = self.seen(pose, i);
                s.in_frustum.then_some(s)
            })
            .collect()
    }

    /// The ids of the objects `pose` sees ([`Seen::visible`]), sorted: the ids of
    /// [`PerceptionScene::view`]'s visible entries, each object's samples stopping at its first
    /// unoccluded one (the fraction is not computed).
    pub fn visible_ids(&self, pose: CameraPose) -> Vec<i64> {
        self.candidates(pose)
            .into_iter()
            .filter_map(|i| {
                let s = self.seen_until(pose, i, true);
                s.visible().then_some(s.object_id)
            })
            .collect()
    }

    /// The prisms whose bounding boxes meet the box over the camera's ground footprint, by
    /// index (the prisms' id order), once each.
    fn candidates(&self, pose: CameraPose) -> Vec<usize> {
        let Some(corners) = pose.footprint_corners(self.ground_z) else {
            return Vec::new();
        };
        let (mut lo, mut hi) = (corners[0], corners[0]);
        for c in &corners[1..] {
            lo = [lo[0].min(c[0]), lo[1].min(c[1])];
            hi = [hi[0].max(c[0]), hi[1].max(c[1])];
        }
        let z = pose.position()[2];
        let query = Aabb::new(
            Vector::new(lo[0], lo[1], self.ground_z),
            Vector::new(hi[0], hi[1], z),
        );
        let mut candidates: Vec<usize> = self
            .bvh
            .intersect_aabb(&query)
            .map(|i| i as usize)
            .collect();
        candidates.sort_unstable();
        candidates.dedup();
        candidates
    }

    /// What `pose` makes of object `id`; `None` for an id not in the scene. An excluded object
    /// is never in view.
    pub fn view_object(&self, pose: CameraPose, id: i64) -> Option<Seen> {
        self.index(id).map(|i| self.seen(pose, i))
    }

    /// Whether `pose` sees object `id` ([`Seen::visible`] of [`PerceptionScene::view_object`]);
    /// `None` for an id not in the scene. Stops at the first unoccluded sample.
    pub fn object_visible(&self, pose: CameraPose, id: i64) -> Option<bool> {
        self.index(id)
            .map(|i| self.seen_until(pose, i, true).visible())
    }

    fn seen(&self, pose: CameraPose, i: usize) -> Seen {
        self.seen_until(pose, i, false)
    }

    /// [`PerceptionScene::seen`]; with `first_clear`, the sample counts stop at the first
    /// unoccluded sample (enough for [`Seen::visible`], not for the fraction).
    fn seen_until(&self, pose: CameraPose, i: usize, first_clear: bool) -> Seen {
        let p = &self.prisms[i];
        let out = Seen {
            object_id: p.id,
            in_frustum: false,
            samples_in_frustum: 0,
            samples_unoccluded: 0,
            unoccluded_fraction: 0.0,
        };
        let Some(ring) = &p.ring else {
            return out;
        };
        if !self.footprint_meets(pose, ring) {
            return out;
        }
        let cam = pose.position();
        let n = ring.points.len();
        let k = n.min(MAX_VERTEX_SAMPLES);
        let c = centroid(&ring.points);
        let near = nearest_point(ring, [cam[0], cam[1]]);
        // The samples in order: the roof centroid, the nearest point at roof, half height and
        // ground, then `k` strided footprint vertices at roof height.
        let fixed = [
            [c[0], c[1], p.top],
            [near[0], near[1], p.top],
            [near[0], near[1], (p.top + self.ground_z) / 2.0],
            [near[0], near[1], self.ground_z],
        ];
        let vertices = (0..k).map(|j| {
            let v = ring.points[j * n / k];
            [v[0], v[1], p.top]
        });
        let (mut counted, mut clear) = (0_u32, 0_u32);
        for s3 in fixed.into_iter().chain(vertices) {
            if !pose.sees_point(s3) {
                continue;
            }
            counted += 1;
            if !self.blocked(cam, s3, i) {
                clear += 1;
                if first_clear {
                    break;
                }
            }
        }
        Seen {
            in_frustum: true,
            samples_in_frustum: counted,
            samples_unoccluded: clear,
            unoccluded_fraction: if counted > 0 {
                f64::from(clear) / f64::from(counted)
            } else {
                0.0
            },
            ..out
        }
    }

    /// Whether the object's footprint meets the camera's ground footprint square.
    fn footprint_meets(&self, pose: CameraPose, ring: &Ring) -> bool {
        let cam = pose.position();
        let h = cam[2] - self.ground_z;
        if h.is_nan() || h <= 0.0 {
            return false;
        }
        if ring.contains([cam[0], cam[1]]) {
            return true;
        }
        let local = |q: &[f64; 2]| {
            let l = pose.local([q[0], q[1], cam[2]]);
            [l.x, l.y]
        };
        let Some(first) = ring.points.first().map(local) else {
            return false;
        };
        let mut prev = first;
        for q in ring.points.iter().skip(1) {
            let cur = local(q);
            if segment_meets_square(prev, cur, h) {
                return true;
            }
            prev = cur;
        }
        segment_meets_square(prev, first, h)
    }

    /// Whether another object's prism than `own` blocks the segment `from` → `to`.
    fn blocked(&self, from: [f64; 3], to: [f64; 3], own: usize) -> bool {
        let dir = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
        let ray = Ray::new(v3(from), v3(dir));
        let max_toi = 1.0 - END_TOLERANCE;
        self.bvh
            .leaves(|node| node.cast_ray(&ray, 1.0) < f64::MAX)
            .map(|leaf| leaf as usize)
            .filter(|&j| j != own && self.prisms[j].occludes)
            .any(|j| {
                let q = &self.prisms[j];
                let inside = |p: [f64; 3]| {
                    p[2] >= self.ground_z
                        && p[2] <= q.top
                        && q.ring.as_ref().is_some_and(|r| r.contains([p[0], p[1]]))
                };
                inside(from)
                    || inside(to)
                    || q.walls
                        .as_ref()
                        .is_some_and(|w| w.cast_local_ray(&ray, max_toi, false).is_some())
            })
    }
}

#[cfg(test)]
mod tests;
