//! Hand-built scenes on a map without metadata: ground level = the lowest object bottom (0 here).

use super::*;
use crate::model::SceneObject;

fn boxed(id: i64, ty: ObjectType, c: [f64; 2], size: [f64; 2], height: f64) -> SceneObject {
    let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
    SceneObject {
        id,
        name: String::new(),
        object_type: ty,
        position: [c[0], c[1], height / 2.0],
        dimension: [size[0], size[1], height],
        descriptions: vec![],
        contour: vec![
            [c[0] - hx, c[1] - hy],
            [c[0] + hx, c[1] - hy],
            [c[0] + hx, c[1] + hy],
            [c[0] - hx, c[1] + hy],
        ],
    }
}

fn scene(objects: Vec<SceneObject>) -> PerceptionScene {
    PerceptionScene::new(&Scene::new("hand_built".into(), objects))
}

fn car(id: i64, c: [f64; 2]) -> SceneObject {
    boxed(id, ObjectType::Car, c, [2.0, 4.0], 1.5)
}

const CAM: [f64; 3] = [0.0, 0.0, 50.0];

#[test]
fn an_object_directly_below_is_visible() {
    let s = scene(vec![car(1, [0.0, 0.0])]);
    assert_eq!(s.ground_z(), 0.0);
    let seen = s.view(CameraPose::new(CAM, 0.0));
    assert_eq!(seen.len(), 1);
    assert!(seen[0].visible());
    assert_eq!(seen[0].unoccluded_fraction, 1.0);
}

#[test]
fn yaw_rotates_the_footprint_square() {
    // Half-size 50 (altitude 50): a car at (40, 40) is inside at yaw 0 (|40| ≤ 50 on both
    // axes) but outside at yaw 45° (its offset along the rotated x axis is 56.6 m).
    let s = scene(vec![car(1, [40.0, 40.0]), car(2, [60.0, 0.0])]);
    let ids = |yaw_deg: f64| -> Vec<i64> {
        s.view(CameraPose::new(CAM, yaw_deg.to_radians()))
            .iter()
            .map(|x| x.object_id)
            .collect()
    };
    assert_eq!(ids(0.0), vec![1]);
    // (60, 0) is past the half-size along x at yaw 0; at 45° it lies on the square's diagonal
    // direction, whose half-length is 70.7 m.
    assert_eq!(ids(45.0), vec![2]);
    assert_eq!(ids(90.0), vec![1]);
    // Exactly the CityNav footprint: corners at ±50 rotated by the yaw.
    let c = CameraPose::new(CAM, 45f64.to_radians())
        .footprint_corners(0.0)
        .expect("above ground");
    assert!((c[0][0] - 0.0).abs() < 1e-9 && (c[0][1] + 70.710678).abs() < 1e-5);
}

#[test]
fn the_frustum_narrows_with_height() {
    // A roof sample 45 m up is in view only within 5 m of the nadir axis.
    let pose = CameraPose::new(CAM, 0.0);
    assert!(pose.sees_point([4.9, 0.0, 45.0]));
    assert!(!pose.sees_point([5.1, 0.0, 45.0]));
    assert!(pose.sees_point([49.9, -49.9, 0.0]));
    assert!(!pose.sees_point([0.0, 0.0, 50.0]));
}

/// A car 20 m east of a 40 m tower (10 m × 10 m at the origin), the camera 25 m west of the
/// tower's centre at 50 m: the segment to the car's roof (1.5 m) meets the tower's west wall
/// (x = −5) at z = 50 − 48.5 · 20/45 ≈ 28.4 m, below the tower's top.
fn slanted() -> (Vec<SceneObject>, CameraPose) {
    let tower = boxed(1, ObjectType::Building, [0.0, 0.0], [10.0, 10.0], 40.0);
    let low = car(2, [20.0, 0.0]);
    (vec![tower, low], CameraPose::new([-25.0, 0.0, 50.0], 0.0))
}

#[test]
fn a_low_object_behind_a_tall_building_is_occluded() {
    let (objs, pose) = slanted();
    let s = scene(objs);
    let seen = s.view(pose);
    let ids: Vec<i64> = seen.iter().map(|x| x.object_id).collect();
    assert_eq!(ids, vec![1, 2], "both in view");
    let low = seen[1];
    assert!(low.in_frustum && low.samples_in_frustum > 0);
    assert_eq!(low.samples_unoccluded, 0);
    assert!(!low.visible());
    // The occluder itself is visible: its roof is out of the narrow frustum at 40 m, but its
    // west wall (the nearest footprint point at half height, 20 m up) is in view.
    assert!(seen[0].visible());
}

#[test]
fn the_same_object_without_the_building_is_visible() {
    let (mut objs, pose) = slanted();
    objs.remove(0);
    let s = scene(objs);
    let low = s.view_object(pose, 2).expect("in the scene");
    assert!(low.visible());
    assert_eq!(low.unoccluded_fraction, 1.0);
}

#[test]
fn a_low_building_does_not_hide_and_a_car_park_never_does() {
    // The same geometry with a 5 m shed: the segment passes above it.
    let (mut objs, pose) = slanted();
    objs[0].dimension[2] = 5.0;
    objs[0].position[2] = 2.5;
    assert!(
        scene(objs.clone())
            .view_object(pose, 2)
            .expect("there")
            .visible()
    );
    // A 40 m "car park" (not an occluder) in the tower's place hides nothing.
    objs[0].object_type = ObjectType::Parking;
    objs[0].dimension[2] = 40.0;
    objs[0].position[2] = 20.0;
    assert!(scene(objs).view_object(pose, 2).expect("there").visible());
}

#[test]
fn partial_occlusion_gives_a_fraction() {
    // A wall along the car's west half: some roof samples hidden, some not.
    let low = boxed(2, ObjectType::Building, [20.0, 0.0], [20.0, 20.0], 1.0);
    let wall = boxed(1, ObjectType::Building, [8.0, -5.0], [1.0, 10.0], 30.0);
    let s = scene(vec![wall, low]);
    let seen = s
        .view_object(CameraPose::new([-25.0, 0.0, 50.0], 0.0), 2)
        .expect("there");
    assert!(seen.visible());
    assert!(
        seen.unoccluded_fraction > 0.0 && seen.unoccluded_fraction < 1.0,
        "{seen:?}"
    );
}

#[test]
fn deterministic_and_sorted() {
    let mut objs: Vec<SceneObject> = (0..60)
        .map(|i| {
            let (x, y) = ((i % 8) as f64 * 12.0 - 40.0, (i / 8) as f64 * 12.0 - 40.0);
            let h = 2.0 + (i * 7 % 23) as f64;
            boxed(100 - i, ObjectType::Building, [x, y], [6.0, 5.0], h)
        })
        .collect();
    objs.push(car(500, [1.0, 1.0]));
    let a = scene(objs.clone());
    objs.reverse();
    let b = scene(objs);
    let pose = CameraPose::new([3.0, -7.0, 50.0], 0.3);
    let (va, vb) = (a.view(pose), b.view(pose));
    assert_eq!(va, vb);
    assert!(va.len() > 10);
    assert!(va.windows(2).all(|w| w[0].object_id < w[1].object_id));
    assert_eq!(va, a.view(pose));
    // Some are hidden at this density, not all.
    assert!(va.iter().any(|s| s.visible()) && va.iter().any(|s| s.unoccluded_fraction < 1.0));
}

#[test]
fn visible_ids_are_the_visible_entries_of_the_view() {
    // A dense block seen from poses around it, and the occlusion scenes above: the short cut
    // (samples stop at the first clear one) names exactly the objects the full view calls
    // visible, at every pose, including the hidden and the partly hidden.
    let objs: Vec<SceneObject> = (0..60)
        .map(|i| {
            let (x, y) = ((i % 8) as f64 * 12.0 - 40.0, (i / 8) as f64 * 12.0 - 40.0);
            let h = 2.0 + (i * 7 % 23) as f64;
            boxed(i, ObjectType::Building, [x, y], [6.0, 5.0], h)
        })
        .chain([car(500, [1.0, 1.0]), car(501, [-46.0, 5.0])])
        .collect();
    let (slant, slant_pose) = slanted();
    let low = boxed(2, ObjectType::Building, [20.0, 0.0], [20.0, 20.0], 1.0);
    let wall = boxed(1, ObjectType::Building, [8.0, -5.0], [1.0, 10.0], 30.0);
    let mut cases = vec![
        (scene(slant), vec![slant_pose]),
        (
            scene(vec![wall, low]),
            vec![CameraPose::new([-25.0, 0.0, 50.0], 0.0)],
        ),
    ];
    let dense = scene(objs);
    let poses: Vec<CameraPose> = (0..40)
        .map(|i| {
            let a = f64::from(i) * 0.37;
            let r = f64::from(i % 7) * 9.0;
            CameraPose::new(
                [r * a.cos(), r * a.sin(), 20.0 + f64::from(i % 5) * 12.0],
                a * 1.7,
            )
        })
        .collect();
    cases.push((dense, poses));
    let (mut some_hidden, mut some_partly, mut some_seen) = (false, false, false);
    for (s, poses) in &cases {
        for &pose in poses {
            let view = s.view(pose);
            let want: Vec<i64> = view
                .iter()
                .filter(|v| v.visible())
                .map(|v| v.object_id)
                .collect();
            some_hidden |= view.iter().any(|v| !v.visible());
            // Seen, but not from every sample: where the short cut skips samples it would count.
            some_partly |= view
                .iter()
                .any(|v| v.visible() && v.samples_unoccluded < v.samples_in_frustum);
            some_seen |= !want.is_empty();
            assert_eq!(s.visible_ids(pose), want, "{pose:?}");
        }
    }
    assert!(some_hidden && some_partly && some_seen);
}

#[test]
fn bad_input_never_panics() {
    let mut line = car(1, [0.0, 0.0]);
    line.contour = vec![[0.0, 0.0], [1.0, 1.0]];
    let mut flat = car(2, [3.0, 0.0]);
    flat.dimension[2] = 0.0;
    flat.position[2] = -5.0;
    let mut nan = car(3, [6.0, 0.0]);
    nan.position[0] = f64::NAN;
    let mut nan_contour = car(4, [9.0, 0.0]);
    nan_contour.contour[1] = [f64::INFINITY, 0.0];
    let mut zero_area = car(5, [-6.0, 0.0]);
    zero_area.contour = vec![[-6.0, 0.0], [-5.0, 0.0], [-4.0, 0.0]];
    zero_area.dimension = [0.0, 0.0, -1.0];
    zero_area.position[2] = 0.0;
    let s = PerceptionScene::with_ground(
        &Scene::new(
            "hand_built".into(),
            vec![line, flat, nan, nan_contour, zero_area],
        ),
        0.0,
    );
    assert_eq!(s.status(1), Some(PrismStatus::Full));
    assert_eq!(s.status(2), Some(PrismStatus::HeightFloor));
    assert_eq!(s.status(3), Some(PrismStatus::Excluded));
    assert_eq!(s.status(5), Some(PrismStatus::HeightFloor));
    assert_eq!(s.status(9), None);
    let ids: Vec<i64> = s
        .view(CameraPose::new(CAM, 0.0))
        .iter()
        .map(|x| x.object_id)
        .collect();
    assert_eq!(ids, vec![1, 2, 4, 5]);
    assert!(
        !s.view_object(CameraPose::new(CAM, 0.0), 3)
            .expect("listed")
            .in_frustum
    );
    // A camera at or below the ground, or not finite, sees nothing.
    assert!(s.view(CameraPose::new([0.0, 0.0, 0.0], 0.0)).is_empty());
    assert!(
        s.view(CameraPose::new([0.0, 0.0, f64::NAN], 0.0))
            .is_empty()
    );
    assert!(
        s.view(CameraPose::new([f64::NAN, 0.0, 50.0], 0.0))
            .is_empty()
    );
    let _ = PerceptionScene::new(&Scene::new("hand_built".into(), vec![]));
}
