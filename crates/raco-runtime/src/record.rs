//! MCAP recordings of an evaluation for Foxglove: one file, one time window per episode.
//!
//! An output stage like the scorer: it reads the world (targets, hard distractors, zones) to
//! draw them, after the runs are over. Nothing in the runtime's decision code calls it.
//!
//! Layout (topics and schemas in [`lguvi_core::recording`]): episode `k` of the split owns
//! `[k·W, (k+1)·W)` on the log timeline, W the [`Timeline`] window; pose `i` of a flight is
//! placed at `k·W + i·STEP`. At the window's start come `/episode`, the scene (`/lguvi/scene`,
//! deleting everything of the previous episode), `/raco/anchors`, `/raco/paths` and one
//! `foxglove.PosesInFrame` per run; then, in time order, each run's `/uav/<run>/pose` and `/tf`
//! (`map` → `uav_<run>`) at every pose and the `/events` at their poses' times. Entities live
//! for W, so scrubbing to an episode shows that episode only. The `raco.episodes` metadata
//! record indexes the windows by episode id. No wall clock: the bytes depend on the inputs
//! alone (and zstd runs single-threaded).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::f64::consts::TAU;

use lguvi_core::lguvi::{BuildConfig, LguviRecord, PreparedScenes, Zone, build_split};
use lguvi_core::model::{Episode, EpisodeId, Split};
use lguvi_core::recording::{
    self as rec, EPISODE_INFO, EPISODE_INFO_SCHEMA, EVENT, EVENT_SCHEMA, FRAME_ID, FRAME_TRANSFORM,
    FRAME_TRANSFORM_SCHEMA, POSE_IN_FRAME, POSE_IN_FRAME_SCHEMA, POSES_IN_FRAME,
    POSES_IN_FRAME_SCHEMA, ROLE_KEY, SCENE_UPDATE, SCENE_UPDATE_SCHEMA,
};
use lguvi_core::score::ScoreFile;
use serde::Serialize;
use serde_json::{Value, json};

use crate::runner::{EpisodeRun, RuntimeScene};
use crate::stages::terminal::TerminalMode;
use crate::variant::Variant;
use crate::view::{MapObject, SceneView};

mod earcut;

/// Time between two poses of a flight on the log timeline.
pub const STEP_NS: u64 = 100_000_000;
pub const TOPIC_PATHS: &str = "/raco/paths";

/// One run to record (base, or the variant).
pub struct RunRecording<'a> {
    /// `base` or the variant's name; the trajectory topic is `/trajectory/<label>`.
    pub label: &'a str,
    /// Method name of its score file (`raco-base`, `raco-full`, ...).
    pub method: &'a str,
    pub variant: Variant,
    /// `base` or `variant`: the channel metadata the reader picks its default by.
    pub role: &'a str,
    pub runs: &'a [(EpisodeId, EpisodeRun)],
    pub scores: Option<&'a ScoreFile>,
}

/// Everything a recording shows.
pub struct Recording<'a> {
    pub split: Split,
    /// The split's episodes in file order.
    pub episodes: &'a [Episode],
    pub scenes: &'a PreparedScenes,
    pub build: BuildConfig,
    /// The world's maps (drawn) and RACO's runtime maps (its anchors).
    pub world: &'a BTreeMap<String, SceneView>,
    pub maps: &'a BTreeMap<String, RuntimeScene>,
    /// Base first, then the variant.
    pub runs: Vec<RunRecording<'a>>,
    /// Written as the `raco.provenance` metadata record (seeds, hashes, versions, ...).
    pub provenance: BTreeMap<String, String>,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot write the MCAP recording: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("cannot encode a message of the recording: {0}")]
    Json(#[from] serde_json::Error),
    #[error("cannot build the LG-UVI records of the recording: {0}")]
    Build(#[from] lguvi_core::lguvi::BuildError),
    #[error("episode {episode}: {what}")]
    Episode { episode: String, what: String },
    #[error("two recorded runs share the label `{0}`")]
    DuplicateRun(String),
}

/// The per-episode window: long enough for the longest flight plus a second, whole seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeline {
    pub window_ns: u64,
}

impl Timeline {
    pub fn for_runs(runs: &[RunRecording<'_>]) -> Timeline {
        let longest = runs
            .iter()
            .flat_map(|r| r.runs.iter().map(|(_, e)| e.trajectory.len() as u64))
            .max()
            .unwrap_or(0);
        let ns = longest * STEP_NS + 1_000_000_000;
        Timeline {
            window_ns: ns.div_ceil(1_000_000_000) * 1_000_000_000,
        }
    }

    pub fn start(&self, k: usize) -> u64 {
        k as u64 * self.window_ns
    }
}

fn time(ns: u64) -> Time {
    Time {
        sec: ns / 1_000_000_000,
        nsec: ns % 1_000_000_000,
    }
}

// Foxglove's message types, serialised straight to JSON (building `serde_json::Value`s for
// every point cost more than the runs themselves).
#[derive(Serialize, Clone, Copy)]
struct Time {
    sec: u64,
    nsec: u64,
}

#[derive(Serialize, Clone, Copy)]
struct Vec3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize, Clone, Copy)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize, Clone, Copy)]
struct Pose {
    position: Vec3,
    orientation: Quat,
}

#[derive(Serialize, Clone, Copy)]
struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

#[derive(Serialize, Clone)]
struct Line {
    #[serde(rename = "type")]
    kind: u8,
    pose: Pose,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<Vec3>,
    color: Color,
    colors: [Color; 0],
    indices: Vec<u32>,
}

#[derive(Serialize, Clone)]
struct TriangleList {
    pose: Pose,
    points: Vec<Vec3>,
    color: Color,
    colors: [Color; 0],
    indices: Vec<u32>,
}

#[derive(Serialize, Clone)]
struct Cube {
    pose: Pose,
    size: Vec3,
    color: Color,
}

#[derive(Serialize)]
struct Sphere {
    pose: Pose,
    size: Vec3,
    color: Color,
}

#[derive(Serialize)]
struct Text {
    pose: Pose,
    billboard: bool,
    font_size: f64,
    scale_invariant: bool,
    color: Color,
    text: String,
}

#[derive(Serialize)]
struct KeyValue {
    key: String,
    value: String,
}

#[derive(Serialize)]
struct SceneEntity<'a> {
    timestamp: Time,
    frame_id: &'static str,
    id: String,
    lifetime: Time,
    frame_locked: bool,
    metadata: Vec<KeyValue>,
    arrows: [u8; 0],
    cubes: Cow<'a, [Cube]>,
    spheres: Vec<Sphere>,
    cylinders: [u8; 0],
    lines: Cow<'a, [Line]>,
    triangles: Cow<'a, [TriangleList]>,
    texts: Vec<Text>,
    models: [u8; 0],
}

#[derive(Serialize)]
struct Deletion {
    timestamp: Time,
    #[serde(rename = "type")]
    kind: u8,
    id: &'static str,
}

#[derive(Serialize)]
struct SceneUpdate<'a> {
    deletions: [Deletion; 1],
    entities: Vec<SceneEntity<'a>>,
}

#[derive(Serialize)]
struct PosesInFrame {
    timestamp: Time,
    frame_id: &'static str,
    poses: Vec<Pose>,
}

#[derive(Serialize)]
struct PoseInFrame {
    timestamp: Time,
    frame_id: &'static str,
    pose: Pose,
}

#[derive(Serialize)]
struct FrameTransform<'a> {
    timestamp: Time,
    parent_frame_id: &'static str,
    child_frame_id: &'a str,
    translation: Vec3,
    rotation: Quat,
}

fn xyz(p: [f64; 3]) -> Vec3 {
    Vec3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn yaw_pose(p: [f64; 3], yaw_rad: f64) -> Pose {
    let (s, c) = (yaw_rad / 2.0).sin_cos();
    Pose {
        position: xyz(p),
        orientation: Quat {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        },
    }
}

fn identity() -> Pose {
    yaw_pose([0.0; 3], 0.0)
}

fn rgba(c: [f64; 4]) -> Color {
    Color {
        r: c[0],
        g: c[1],
        b: c[2],
        a: c[3],
    }
}

const LINE_STRIP: u8 = 0;
const LINE_LOOP: u8 = 1;
const LINE_LIST: u8 = 2;

/// Drawn geometry (not trajectories) is rounded to 1 cm: it is for the eye, and the file
/// shrinks by a third.
fn cm(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

fn line(kind: u8, points: impl IntoIterator<Item = [f64; 3]>, px: f64, c: [f64; 4]) -> Line {
    Line {
        kind,
        pose: identity(),
        thickness: px,
        scale_invariant: true,
        points: points.into_iter().map(xyz).collect(),
        color: rgba(c),
        colors: [],
        indices: Vec::new(),
    }
}

fn sphere(p: [f64; 3], d_m: f64, c: [f64; 4]) -> Sphere {
    Sphere {
        pose: yaw_pose(p, 0.0),
        size: Vec3 {
            x: d_m,
            y: d_m,
            z: d_m,
        },
        color: rgba(c),
    }
}

fn text(p: [f64; 3], s: &str, c: [f64; 4]) -> Text {
    Text {
        pose: yaw_pose(p, 0.0),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: rgba(c),
        text: s.to_string(),
    }
}

/// A `foxglove.SceneEntity` under construction (the schema requires every list: the unused
/// ones are written as `[]`).
#[derive(Default)]
struct Entity<'a> {
    id: String,
    metadata: Vec<(String, String)>,
    lines: Cow<'a, [Line]>,
    triangles: Cow<'a, [TriangleList]>,
    cubes: Cow<'a, [Cube]>,
    spheres: Vec<Sphere>,
    texts: Vec<Text>,
}

impl<'a> Entity<'a> {
    fn new(id: impl Into<String>) -> Entity<'a> {
        Entity {
            id: id.into(),
            ..Entity::default()
        }
    }

    fn meta(mut self, k: &str, v: impl ToString) -> Entity<'a> {
        self.metadata.push((k.to_string(), v.to_string()));
        self
    }

    fn push_line(&mut self, l: Line) {
        self.lines.to_mut().push(l);
    }

    fn finish(self, t_ns: u64, lifetime_ns: u64) -> SceneEntity<'a> {
        SceneEntity {
            timestamp: time(t_ns),
            frame_id: FRAME_ID,
            id: self.id,
            lifetime: time(lifetime_ns),
            frame_locked: false,
            metadata: self
                .metadata
                .into_iter()
                .map(|(key, value)| KeyValue { key, value })
                .collect(),
            arrows: [],
            cubes: self.cubes,
            spheres: self.spheres,
            cylinders: [],
            lines: self.lines,
            triangles: self.triangles,
            texts: self.texts,
            models: [],
        }
    }
}

/// A `foxglove.SceneUpdate` that first deletes everything the topic showed before.
fn scene_update(t_ns: u64, lifetime_ns: u64, entities: Vec<Entity<'_>>) -> SceneUpdate<'_> {
    SceneUpdate {
        deletions: [Deletion {
            timestamp: time(t_ns),
            kind: 1,
            id: "",
        }],
        entities: entities
            .into_iter()
            .map(|e| e.finish(t_ns, lifetime_ns))
            .collect(),
    }
}

const GREY: [f64; 4] = [0.6, 0.6, 0.6, 0.8];
const TARGET: [f64; 4] = [0.9, 0.1, 0.1, 1.0];
const DISTRACTOR: [f64; 4] = [1.0, 0.55, 0.0, 1.0];
const ZONE: [f64; 4] = [0.85, 0.2, 0.85, 1.0];
const START: [f64; 4] = [0.1, 0.8, 0.2, 1.0];
const BASE_PATH: [f64; 4] = [0.3, 0.6, 1.0, 1.0];
const VARIANT_PATH: [f64; 4] = [1.0, 0.85, 0.1, 1.0];

fn type_colour(t: lguvi_core::model::ObjectType) -> [f64; 4] {
    use lguvi_core::model::ObjectType as T;
    match t {
        T::Building => GREY,
        T::Car => [0.4, 0.55, 0.9, 0.8],
        T::Ground => [0.45, 0.7, 0.4, 0.8],
        T::Parking => [0.8, 0.75, 0.4, 0.8],
    }
}

fn footprint_of(view: &SceneView, id: i64) -> Option<Vec<[f64; 2]>> {
    let o = &view.objects[view.index_of(id)?];
    Some(match &o.ring {
        Some(r) => r.points.clone(),
        None => lguvi_core::geometry::footprint_box([o.position[0], o.position[1]], o.dimension),
    })
}

fn at_z(pts: &[[f64; 2]], z: f64) -> impl Iterator<Item = [f64; 3]> + '_ {
    pts.iter().map(move |p| [cm(p[0]), cm(p[1]), cm(z)])
}

/// Every footprint of a map, one `LINE_LIST` per object type (indexed points: far smaller
/// than a primitive per object). Built once per map, shared by its episodes.
fn map_lines(view: &SceneView, ground_z: f64) -> Vec<Line> {
    lguvi_core::model::ObjectType::ALL
        .iter()
        .filter_map(|&t| {
            let mut l = line(LINE_LIST, [], 1.0, type_colour(t));
            for o in view.objects.iter().filter(|o| o.object_type == t) {
                let Some(pts) = footprint_of(view, o.id) else {
                    continue;
                };
                let first = l.points.len() as u32;
                let n = pts.len() as u32;
                l.points.extend(at_z(&pts, ground_z).map(xyz));
                for i in 0..n {
                    l.indices.extend([first + i, first + (i + 1) % n]);
                }
            }
            (!l.points.is_empty()).then_some(l)
        })
        .collect()
}

/// What a map draws in every episode, built once per map: the footprints as line lists, and
/// the objects as volumes: per object type one indexed triangle list of prisms (the footprint
/// extruded over the object's box height) and a cube for each object without a footprint ring
/// (cars) or whose ring does not triangulate.
#[derive(Default)]
struct MapGeometry {
    lines: Vec<Line>,
    triangles: Vec<TriangleList>,
    cubes: Vec<Cube>,
}

/// Bottom and top of an object's box (`position` is the box centre), to 1 cm.
fn z_range(o: &MapObject) -> (f64, f64) {
    let h = o.dimension[2].max(0.0);
    (cm(o.position[2] - h / 2.0), cm(o.position[2] + h / 2.0))
}

/// Adds the prism of `ring` between `z0` and `z1` to `t`: the ring's points (counter-clockwise)
/// at `z0`, then at `z1`; two wall triangles per edge, facing out; the roof by ear clipping.
/// False, and `t` untouched, when the ring does not triangulate.
fn push_prism(t: &mut TriangleList, ring: &[[f64; 2]], z0: f64, z1: f64) -> bool {
    let mut ring = ring.to_vec();
    if earcut::area2(&ring) < 0.0 {
        ring.reverse();
    }
    let Some(roof) = earcut::triangulate(&ring) else {
        return false;
    };
    let first = t.points.len() as u32;
    let n = ring.len() as u32;
    t.points.extend(at_z(&ring, z0).map(xyz));
    t.points.extend(at_z(&ring, z1).map(xyz));
    for i in 0..n {
        let j = (i + 1) % n;
        let (b0, b1, t0, t1) = (first + i, first + j, first + n + i, first + n + j);
        t.indices.extend([b0, b1, t1, b0, t1, t0]);
    }
    for tri in roof {
        t.indices.extend(tri.map(|k| first + n + k));
    }
    true
}

/// An object's box as a cube (footprint at least 1 m × 1 m, as [`footprint_of`] draws it).
fn cube(o: &MapObject, c: [f64; 4]) -> Cube {
    let (z0, z1) = z_range(o);
    let centre = [cm(o.position[0]), cm(o.position[1]), (z0 + z1) / 2.0];
    Cube {
        pose: yaw_pose(centre, 0.0),
        size: Vec3 {
            x: cm(o.dimension[0].max(1.0)),
            y: cm(o.dimension[1].max(1.0)),
            z: z1 - z0,
        },
        color: rgba(c),
    }
}

fn map_geometry(view: &SceneView, ground_z: f64) -> MapGeometry {
    let mut g = MapGeometry {
        lines: map_lines(view, ground_z),
        ..MapGeometry::default()
    };
    for &t in lguvi_core::model::ObjectType::ALL.iter() {
        let [r, gr, b, _] = type_colour(t);
        let c = [r, gr, b, VOLUME_ALPHA];
        let mut tris = TriangleList {
            pose: identity(),
            points: Vec::new(),
            color: rgba(c),
            colors: [],
            indices: Vec::new(),
        };
        for o in view.objects.iter().filter(|o| o.object_type == t) {
            let (z0, z1) = z_range(o);
            let prism = o
                .ring
                .as_ref()
                .is_some_and(|ring| push_prism(&mut tris, &ring.points, z0, z1));
            if !prism {
                g.cubes.push(cube(o, c));
            }
        }
        if !tris.points.is_empty() {
            g.triangles.push(tris);
        }
    }
    g
}

/// The objects' volumes are see-through: the flights, anchors and target stay visible.
const VOLUME_ALPHA: f64 = 0.35;

/// The LG-UVI scene of an episode: footprints and volumes, target, hard distractors, zone,
/// start.
fn scene_entities<'a>(
    view: &SceneView,
    geometry: &'a MapGeometry,
    r: &LguviRecord,
    ground_z: f64,
) -> Vec<Entity<'a>> {
    let mut map = Entity::new(format!("map/{}", view.map_name))
        .meta("map_name", &view.map_name)
        .meta("objects", view.objects.len());
    map.lines = Cow::Borrowed(&geometry.lines);
    map.triangles = Cow::Borrowed(&geometry.triangles);
    map.cubes = Cow::Borrowed(&geometry.cubes);
    let mut target = Entity::new("target")
        .meta("object_id", r.object_id)
        .meta("object_type", r.object_type.as_str());
    if let Some(pts) = footprint_of(view, r.object_id) {
        target.push_line(line(LINE_LOOP, at_z(&pts, ground_z + 0.5), 4.0, TARGET));
    }
    let t = r.target_xyz;
    target.texts.push(text(
        [t[0], t[1], ground_z + 5.0],
        &format!("target {} ({})", r.object_id, r.object_type.as_str()),
        TARGET,
    ));
    let mut hard = Entity::new("hard_distractors").meta(
        "object_ids",
        r.hard_distractors
            .iter()
            .map(i64::to_string)
            .collect::<Vec<_>>()
            .join(","),
    );
    for &d in &r.hard_distractors {
        if let Some(pts) = footprint_of(view, d) {
            hard.push_line(line(LINE_LOOP, at_z(&pts, ground_z + 0.3), 2.5, DISTRACTOR));
        }
    }
    let mut zone = Entity::new("zone");
    match &r.zone {
        Zone::CenterRadius {
            radius_m,
            center_xy,
        } => {
            let n = 64;
            let circle: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let a = TAU * i as f64 / n as f64;
                    [
                        center_xy[0] + radius_m * a.cos(),
                        center_xy[1] + radius_m * a.sin(),
                    ]
                })
                .collect();
            zone = zone
                .meta("policy", "center_radius")
                .meta("radius_m", radius_m);
            zone.push_line(line(LINE_LOOP, at_z(&circle, ground_z + 0.5), 3.0, ZONE));
        }
        Zone::ContourBuffer {
            radius_m, buffer, ..
        } => {
            zone = zone
                .meta("policy", "contour_buffer")
                .meta("radius_m", radius_m);
            for ring in buffer.iter().flatten() {
                zone.push_line(line(LINE_LOOP, at_z(ring, ground_z + 0.5), 3.0, ZONE));
            }
        }
    }
    let mut start = Entity::new("start");
    start.spheres.push(sphere(r.start_xyz, 4.0, START));
    start.texts.push(text(r.start_xyz, "start", START));
    vec![map, target, hard, zone, start]
}

/// RACO's view of an episode for one run: A_run(g0, ĉ), g0, the goals and chosen anchors.
fn anchor_entity(
    label: &str,
    run: &EpisodeRun,
    map: &RuntimeScene,
    variant: Variant,
) -> Entity<'static> {
    let z = map.view.flight_z;
    let type_filter = variant.plan().type_filter;
    let anchors = map
        .index
        .anchors(&map.view, [run.g0[0], run.g0[1]], run.cue, type_filter);
    let mut e = Entity::new(format!("anchors/{label}"))
        .meta("run", label)
        .meta("anchors", anchors.len());
    for a in &anchors {
        let o = &map.view.objects[a.index];
        let c = if a.type_match {
            [0.2, 0.85, 0.9, 0.9]
        } else {
            [0.7, 0.7, 0.7, 0.6]
        };
        e.spheres
            .push(sphere([o.reference[0], o.reference[1], z], 3.0, c));
    }
    let mut mark = |p: [f64; 2], d: f64, c: [f64; 4], s: String| {
        e.spheres.push(sphere([p[0], p[1], z], d, c));
        e.texts.push(text([p[0], p[1], z + 4.0], &s, c));
    };
    mark(
        [run.g0[0], run.g0[1]],
        5.0,
        [1.0, 0.3, 0.3, 1.0],
        "g0".into(),
    );
    if run.stage1_goal != [run.g0[0], run.g0[1]] {
        mark(
            run.stage1_goal,
            5.0,
            [1.0, 1.0, 0.3, 1.0],
            format!("{label}: stage-1 goal"),
        );
    }
    let find = |id: Option<i64>| {
        id.and_then(|id| map.view.index_of(id))
            .map(|i| map.view.objects[i].reference)
    };
    // Only the decisions the run's variant takes (shadow outputs of the others are not drawn).
    let plan = variant.plan();
    let taken = |t: bool| if t { "" } else { " (not taken)" };
    if let Some(p) = find(run.pre_anchor_id).filter(|_| plan.pre_acts()) {
        mark(
            p,
            7.0,
            [0.2, 1.0, 0.4, 0.8],
            format!("{label}: a* (pre-stage){}", taken(run.pre.triggered)),
        );
    }
    if let Some(p) = find(run.boundary_anchor_id).filter(|_| plan.boundary) {
        mark(
            p,
            7.0,
            [0.7, 0.4, 1.0, 0.8],
            format!("{label}: boundary anchor{}", taken(run.boundary.triggered)),
        );
    }
    mark(
        run.handoff,
        3.0,
        [1.0, 1.0, 1.0, 1.0],
        format!("{label}: x1"),
    );
    e
}

fn yaw_at(points: &[[f64; 3]], i: usize) -> f64 {
    let (a, b) = match (points.get(i), points.get(i + 1)) {
        (Some(a), Some(b)) => (*a, *b),
        _ if i > 0 => (points[i - 1], points[i]),
        _ => return 0.0,
    };
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    if dx == 0.0 && dy == 0.0 {
        0.0
    } else {
        dy.atan2(dx)
    }
}

/// A flight step by step: at pose `i`'s time `t0 + i·STEP`, its `foxglove.PoseInFrame` and the
/// `map` → `frame` transform to the same pose (as (time, channel, bytes)).
fn steps(
    t0: u64,
    points: &[[f64; 3]],
    frame: &str,
    pose_ch: u16,
    tf_ch: u16,
) -> Result<Vec<(u64, u16, Vec<u8>)>, RecordError> {
    let mut out = Vec::with_capacity(2 * points.len());
    for (i, &p) in points.iter().enumerate() {
        let t = t0 + i as u64 * STEP_NS;
        let pose = yaw_pose(p, yaw_at(points, i));
        let msg = PoseInFrame {
            timestamp: time(t),
            frame_id: FRAME_ID,
            pose,
        };
        out.push((t, pose_ch, enc(&msg)?));
        let tf = FrameTransform {
            timestamp: time(t),
            parent_frame_id: FRAME_ID,
            child_frame_id: frame,
            translation: pose.position,
            rotation: pose.orientation,
        };
        out.push((t, tf_ch, enc(&tf)?));
    }
    Ok(out)
}

fn poses_in_frame(t_ns: u64, points: &[[f64; 3]]) -> PosesInFrame {
    PosesInFrame {
        timestamp: time(t_ns),
        frame_id: FRAME_ID,
        poses: (0..points.len())
            .map(|i| yaw_pose(points[i], yaw_at(points, i)))
            .collect(),
    }
}

/// Names of the stages the boundaries open, when they can be told from the decisions.
fn stage_names(run: &EpisodeRun) -> Vec<String> {
    let mut names = vec!["stage1".to_string()];
    if run.boundary.triggered {
        names.push("replan".into());
    }
    names.push("stage2".into());
    if run.terminal.applied {
        names.push("terminal".into());
    }
    if reapproached(run) {
        names.push("confirm".into());
    }
    if names.len() == run.stage_boundaries.len() {
        names
    } else {
        (0..run.stage_boundaries.len())
            .map(|k| format!("stage {k}"))
            .collect()
    }
}

/// The events of one run: stage boundaries, then the decisions its variant takes.
fn events(
    id: &str,
    label: &str,
    variant: Variant,
    run: &EpisodeRun,
    start: u64,
) -> Vec<(u64, Value)> {
    let plan = variant.plan();
    let last = run.trajectory.len().saturating_sub(1);
    let ev = |kind: &str, pose: usize, acted: bool, summary: String, values: Value| {
        let t = start + pose as u64 * STEP_NS;
        (
            t,
            json!({"timestamp": time(t), "episode_id": id, "run": label, "kind": kind,
                   "pose_index": pose, "acted": acted, "summary": summary, "values": values}),
        )
    };
    let mut out = Vec::new();
    let names = stage_names(run);
    for (k, (&b, name)) in run.stage_boundaries.iter().zip(&names).enumerate() {
        out.push(ev(
            "stage_boundary",
            b,
            true,
            format!("{label}: {name} begins at pose {b}"),
            json!({"stage": name, "ordinal": k}),
        ));
    }
    if plan.pre_acts() {
        let p = &run.pre;
        out.push(ev(
            "pre_stage",
            0,
            p.triggered,
            format!(
                "{label}: pre-stage {} (rho {:.3}, u {:.3}, margin {:.3}, shift {:.1} m)",
                if p.triggered { "moved g0" } else { "kept g0" },
                p.rho,
                p.u_top,
                p.u_margin,
                p.shift_m
            ),
            json!({"rho": p.rho, "u_top": p.u_top, "u_margin": p.u_margin, "shift_m": p.shift_m,
                   "accepted": p.accepted, "anchor_object_id": run.pre_anchor_id,
                   "g0_x": run.g0[0], "g0_y": run.g0[1],
                   "stage1_goal_x": run.stage1_goal[0], "stage1_goal_y": run.stage1_goal[1]}),
        ));
    }
    if plan.boundary {
        let b = &run.boundary;
        let pose = run.stage_boundaries.get(1).copied().unwrap_or(last);
        out.push(ev(
            "boundary",
            pose,
            b.triggered,
            format!(
                "{label}: boundary gate p_B {:.3} {}",
                b.prob,
                if b.triggered {
                    format!("replanned {} steps", b.steps)
                } else {
                    "kept the handoff".into()
                }
            ),
            json!({"prob": b.prob, "fired": b.fired, "anchor_object_id": run.boundary_anchor_id,
                   "steps": b.steps, "reached": b.reached,
                   "handoff_x": run.handoff[0], "handoff_y": run.handoff[1]}),
        ));
    }
    if !matches!(
        plan.terminal,
        TerminalMode::None | TerminalMode::ActionLen21
    ) {
        let t = &run.terminal;
        // A confirmation re-approach opens the last stage; the terminal's is then the one before.
        let after = usize::from(reapproached(run));
        let pose = if t.applied {
            run.stage_boundaries
                .iter()
                .rev()
                .nth(after)
                .copied()
                .unwrap_or(last)
        } else {
            last
        };
        out.push(ev(
            "terminal",
            pose,
            t.applied,
            format!(
                "{label}: terminal d_T {:.1} m, alpha {}, moved {:.1} m",
                t.d_t_m, t.alpha, t.move_m
            ),
            json!({"d_t_m": t.d_t_m, "eligible": t.eligible, "alpha": t.alpha,
                   "score": t.score, "move_m": t.move_m}),
        ));
    }
    if let Some(c) = &run.confirm {
        let pose = if reapproached(run) {
            run.stage_boundaries.last().copied().unwrap_or(last)
        } else {
            last
        };
        let outcome = serde_json::to_value(c.outcome).unwrap_or(Value::Null);
        out.push(ev(
            "confirm",
            pose,
            c.object_id.is_some(),
            format!(
                "{label}: confirmation {} (top score {:.3}, {} candidates{})",
                outcome.as_str().unwrap_or(""),
                c.score,
                c.candidates.len(),
                c.object_id
                    .map_or(String::new(), |id| format!(", object {id}"))
            ),
            // Values are scalars (raco.Event): the candidates as `id:score` pairs in one string.
            json!({"outcome": outcome, "object_id": c.object_id, "score": c.score,
                   "in_zone": c.in_zone, "reapproach_steps": c.reapproach_steps,
                   "n_candidates": c.candidates.len(),
                   "candidates": c.candidates.iter()
                       .map(|x| format!("{}:{:.4}", x.object_id, x.score))
                       .collect::<Vec<_>>().join(" ")}),
        ));
    }
    out
}

/// Whether the confirmation stage flew a re-approach.
fn reapproached(run: &EpisodeRun) -> bool {
    run.confirm.as_ref().is_some_and(|c| c.reapproach_steps > 0)
}

fn enc<T: Serialize>(v: &T) -> Result<Vec<u8>, RecordError> {
    Ok(serde_json::to_vec(v)?)
}

/// Provenance entries of a model bundle: the sha256 of its manifest (which names every model
/// file by its own sha256, so it identifies the bundle) and the manifest's `provenance`.
pub fn bundle_provenance(b: &crate::bundle::Bundle) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    out.insert(
        "bundle_manifest_sha256".to_string(),
        b.manifest_sha256().to_string(),
    );
    out.insert("bundle_provenance".to_string(), b.provenance().to_string());
    out
}

/// The MCAP writer with the recording's channels and the message sequence counter.
struct Sink {
    w: mcap::Writer<std::io::Cursor<Vec<u8>>>,
    seq: u32,
    info: u16,
    scene: u16,
    anchors: u16,
    paths: u16,
    events: u16,
    /// One trajectory channel per run, in run order.
    traj: Vec<u16>,
    /// One per-pose channel per run, in run order.
    pose: Vec<u16>,
    tf: u16,
}

impl Sink {
    /// Opens the writer and adds the schemas and channels, in the order the bytes depend on.
    fn open(runs: &[RunRecording<'_>]) -> Result<Sink, RecordError> {
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("");
        let mut w = opts.create(std::io::Cursor::new(Vec::new()))?;
        let none = BTreeMap::new();
        let s_scene = w.add_schema(SCENE_UPDATE, "jsonschema", SCENE_UPDATE_SCHEMA.as_bytes())?;
        let s_poses = w.add_schema(
            POSES_IN_FRAME,
            "jsonschema",
            POSES_IN_FRAME_SCHEMA.as_bytes(),
        )?;
        let s_info = w.add_schema(EPISODE_INFO, "jsonschema", EPISODE_INFO_SCHEMA.as_bytes())?;
        let s_event = w.add_schema(EVENT, "jsonschema", EVENT_SCHEMA.as_bytes())?;
        let s_pose = w.add_schema(POSE_IN_FRAME, "jsonschema", POSE_IN_FRAME_SCHEMA.as_bytes())?;
        let s_tf = w.add_schema(
            FRAME_TRANSFORM,
            "jsonschema",
            FRAME_TRANSFORM_SCHEMA.as_bytes(),
        )?;
        let info = w.add_channel(s_info, rec::TOPIC_EPISODE, "json", &none)?;
        let scene = w.add_channel(s_scene, rec::TOPIC_SCENE, "json", &none)?;
        let anchors = w.add_channel(s_scene, rec::TOPIC_ANCHORS, "json", &none)?;
        let paths = w.add_channel(s_scene, TOPIC_PATHS, "json", &none)?;
        let events = w.add_channel(s_event, rec::TOPIC_EVENTS, "json", &none)?;
        let mut traj = Vec::new();
        for run in runs {
            let md = BTreeMap::from([
                (ROLE_KEY.to_string(), run.role.to_string()),
                ("variant".to_string(), run.variant.as_str().to_string()),
                ("method".to_string(), run.method.to_string()),
            ]);
            traj.push(w.add_channel(s_poses, &rec::trajectory_topic(run.label), "json", &md)?);
        }
        let tf = w.add_channel(s_tf, rec::TOPIC_TF, "json", &none)?;
        let mut pose = Vec::new();
        for run in runs {
            // No `role` key: the trajectory reader picks among the `/trajectory/*` channels.
            let md = BTreeMap::from([
                ("run".to_string(), run.label.to_string()),
                ("frame".to_string(), rec::uav_frame(run.label)),
            ]);
            pose.push(w.add_channel(s_pose, &rec::pose_topic(run.label), "json", &md)?);
        }
        Ok(Sink {
            w,
            seq: 0,
            info,
            scene,
            anchors,
            paths,
            events,
            traj,
            pose,
            tf,
        })
    }

    fn put(&mut self, ch: u16, t: u64, data: &[u8]) -> Result<(), RecordError> {
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: self.seq,
            log_time: t,
            publish_time: t,
        };
        self.w
            .write_to_known_channel(&header, data)
            .map_err(RecordError::from)
    }

    /// Writes the provenance and episode index metadata records and closes the file.
    fn finish(
        mut self,
        r: &Recording<'_>,
        w_ns: u64,
        index: BTreeMap<String, String>,
    ) -> Result<Vec<u8>, RecordError> {
        let mut provenance = r.provenance.clone();
        provenance
            .entry("writer".into())
            .or_insert_with(|| format!("raco-runtime {}", env!("CARGO_PKG_VERSION")));
        provenance.insert("split".into(), r.split.as_str().into());
        provenance.insert("episodes".into(), r.episodes.len().to_string());
        provenance.insert("episode_window_ns".into(), w_ns.to_string());
        provenance.insert("pose_step_ns".into(), STEP_NS.to_string());
        self.w.write_metadata(&mcap::records::Metadata {
            name: rec::PROVENANCE.into(),
            metadata: provenance,
        })?;
        self.w.write_metadata(&mcap::records::Metadata {
            name: rec::EPISODE_INDEX.into(),
            metadata: index,
        })?;
        self.w.finish()?;
        Ok(self.w.into_inner().into_inner())
    }
}

/// Each run's per-episode metrics (with its score file's profile); empty without scores.
fn run_metrics<'a>(runs: &[RunRecording<'a>]) -> Vec<BTreeMap<&'a EpisodeId, Value>> {
    runs.iter()
        .map(|run| {
            run.scores
                .map(|f| {
                    f.episodes
                        .iter()
                        .map(|m| {
                            let mut v = serde_json::to_value(m).unwrap_or(Value::Null);
                            if let Some(o) = v.as_object_mut() {
                                o.insert("profile".into(), json!(f.meta.profile));
                            }
                            (&m.episode_id, v)
                        })
                        .collect()
                })
                .unwrap_or_default()
        })
        .collect()
}

/// What every episode's messages read: the recording, each run's episodes by id and metrics,
/// the timeline, and each map's footprints and volumes (built once per map).
struct Episodes<'a> {
    r: &'a Recording<'a>,
    by_id: Vec<BTreeMap<&'a EpisodeId, &'a EpisodeRun>>,
    metrics: Vec<BTreeMap<&'a EpisodeId, Value>>,
    timeline: Timeline,
    geometry: BTreeMap<&'a str, MapGeometry>,
}

/// One episode of the recording with its world view, runtime map and every run's flight.
struct EpisodeAt<'a> {
    k: usize,
    ep: &'a Episode,
    lr: &'a LguviRecord,
    view: &'a SceneView,
    map: &'a RuntimeScene,
    runs: Vec<&'a EpisodeRun>,
}

impl<'a> Episodes<'a> {
    fn new(r: &'a Recording<'a>) -> Episodes<'a> {
        Episodes {
            r,
            by_id: r
                .runs
                .iter()
                .map(|run| run.runs.iter().map(|(id, e)| (id, e)).collect())
                .collect(),
            metrics: run_metrics(&r.runs),
            timeline: Timeline::for_runs(&r.runs),
            geometry: BTreeMap::new(),
        }
    }

    /// Episode `k` with what it is drawn from, or which part is missing.
    fn at(
        &self,
        k: usize,
        ep: &'a Episode,
        lr: &'a LguviRecord,
    ) -> Result<EpisodeAt<'a>, RecordError> {
        let missing = |what: String| RecordError::Episode {
            episode: ep.id.to_string(),
            what,
        };
        let name = &ep.id.map_name;
        let view = self
            .r
            .world
            .get(name)
            .ok_or_else(|| missing(format!("map `{name}` has no world view")))?;
        let map = self
            .r
            .maps
            .get(name)
            .ok_or_else(|| missing(format!("map `{name}` has no runtime map")))?;
        let runs = self
            .by_id
            .iter()
            .zip(&self.r.runs)
            .map(|(m, run)| {
                m.get(&ep.id)
                    .copied()
                    .ok_or_else(|| missing(format!("no run of {}", run.label)))
            })
            .collect::<Result<_, _>>()?;
        Ok(EpisodeAt {
            k,
            ep,
            lr,
            view,
            map,
            runs,
        })
    }

    /// The episode's messages: `/episode`, the scene, the anchors, the paths, one trajectory
    /// per run, then the events in time order.
    fn write(&mut self, sink: &mut Sink, e: &EpisodeAt<'a>) -> Result<(), RecordError> {
        let (t0, w_ns) = (self.timeline.start(e.k), self.timeline.window_ns);
        sink.put(sink.info, t0, &enc(&self.info(e, t0))?)?;
        let ground_z = e.view.flight_z - lguvi_core::maps::FLIGHT_ALTITUDE_AGL_M;
        let geometry = self
            .geometry
            .entry(e.ep.id.map_name.as_str())
            .or_insert_with(|| map_geometry(e.view, ground_z));
        let scene = scene_update(t0, w_ns, scene_entities(e.view, geometry, e.lr, ground_z));
        sink.put(sink.scene, t0, &enc(&scene)?)?;
        let runs = || self.r.runs.iter().zip(&e.runs);
        let anchors: Vec<Entity> = runs()
            .map(|(run, x)| anchor_entity(run.label, x, e.map, run.variant))
            .collect();
        sink.put(sink.anchors, t0, &enc(&scene_update(t0, w_ns, anchors))?)?;
        let paths: Vec<Entity> = runs().map(|(run, x)| path_entity(run, x)).collect();
        sink.put(sink.paths, t0, &enc(&scene_update(t0, w_ns, paths))?)?;
        for (k, x) in e.runs.iter().enumerate() {
            sink.put(sink.traj[k], t0, &enc(&poses_in_frame(t0, &x.trajectory))?)?;
        }
        let mut timed = Vec::new();
        for (k, (run, x)) in runs().enumerate() {
            let frame = rec::uav_frame(run.label);
            timed.extend(steps(t0, &x.trajectory, &frame, sink.pose[k], sink.tf)?);
        }
        let id = e.ep.id.to_string();
        for (run, x) in runs() {
            for (t, v) in events(&id, run.label, run.variant, x, t0) {
                timed.push((t, sink.events, enc(&v)?));
            }
        }
        // Stable: equal times keep run order (poses and transforms first), then event order.
        timed.sort_by_key(|(t, _, _)| *t);
        for (t, ch, data) in &timed {
            sink.put(*ch, *t, data)?;
        }
        Ok(())
    }

    /// The `/episode` message: the episode, its LG-UVI record and every run's summary.
    fn info(&self, e: &EpisodeAt<'_>, t0: u64) -> Value {
        let (ep, lr) = (e.ep, e.lr);
        let run_infos: Vec<Value> = self
            .r
            .runs
            .iter()
            .zip(&e.runs)
            .zip(&self.metrics)
            .map(|((run, x), m)| {
                json!({"label": run.label, "method": run.method,
                       "trajectory_topic": rec::trajectory_topic(run.label),
                       "pose_topic": rec::pose_topic(run.label),
                       "uav_frame": rec::uav_frame(run.label),
                       "poses": x.trajectory.len(), "stage_boundaries": x.stage_boundaries,
                       "action_ends": x.action_ends,
                       "predicted_object_id": x.predicted_object_id, "claim": x.claim,
                       "association": "claim",
                       "actions_used": x.actions_used, "path_length_m": x.path_length_m,
                       "metrics": m.get(&ep.id).cloned().unwrap_or(Value::Null)})
            })
            .collect();
        json!({"timestamp": time(t0), "episode_id": ep.id.to_string(), "index": e.k,
            "split": self.r.split.as_str(), "map_name": ep.id.map_name, "instruction": ep.instruction,
            "object_type": lr.object_type.as_str(), "target_object_id": lr.object_id,
            "target_xyz": lr.target_xyz, "start_xyz": lr.start_xyz,
            "hard_distractors": lr.hard_distractors, "window_start": time(t0),
            "window_end": time(t0 + self.timeline.window_ns), "runs": run_infos})
    }
}

/// A run's flown path (the base's in blue, the variant's in yellow).
fn path_entity(run: &RunRecording<'_>, e: &EpisodeRun) -> Entity<'static> {
    let c = if run.role == "base" {
        BASE_PATH
    } else {
        VARIANT_PATH
    };
    let mut p = Entity::new(format!("path/{}", run.label)).meta("run", run.label);
    p.push_line(line(LINE_STRIP, e.trajectory.iter().copied(), 3.0, c));
    p
}

/// Writes the recording and returns the MCAP bytes.
pub fn record_mcap(r: &Recording<'_>) -> Result<Vec<u8>, RecordError> {
    for (i, a) in r.runs.iter().enumerate() {
        if r.runs[..i].iter().any(|b| b.label == a.label) {
            return Err(RecordError::DuplicateRun(a.label.to_string()));
        }
    }
    let records = build_split(r.scenes, r.episodes, &r.build, true)?;
    let mut episodes = Episodes::new(r);
    let mut sink = Sink::open(&r.runs)?;
    let mut index = BTreeMap::new();
    let w_ns = episodes.timeline.window_ns;
    for (k, (ep, lr)) in r.episodes.iter().zip(&records).enumerate() {
        let e = episodes.at(k, ep, lr)?;
        episodes.write(&mut sink, &e)?;
        let start = episodes.timeline.start(k);
        let entry = json!({"index": k, "start_ns": start, "end_ns": start + w_ns}).to_string();
        if index.insert(ep.id.to_string(), entry).is_some() {
            return Err(RecordError::Episode {
                episode: ep.id.to_string(),
                what: "appears twice in the split (the episode index needs unique ids)".into(),
            });
        }
    }
    sink.finish(r, w_ns, index)
}
