"""The plain-Python LG-UVI reference, checked by hand and against `raco-cli`.

* `test_toy_*`: hand-computed cases that check the reference itself (no binary needed).
* `cli`-marked tests: the reference vs `raco-cli build` / `raco-cli score --json` on a
  `raco-cli synth --scale 0.03 --seed 5` dataset, for every split and all four profiles,
  with the teacher and with generated trajectories that sit on either side of every threshold.
"""
from __future__ import annotations

import json
import math
import random
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

import lguvi_reference as ref
from conftest import run_cli

FLOAT_TOL = 1e-9
EPISODE_FIELDS = ("episode_id", "object_type", "ne_m", "sr", "osr", "spl", "zone", "osa", "isr",
                  "fvr", "assoc_object_id", "assoc_distance_m", "zone_distance_m", "path_length_m",
                  "shortest_path_m", "final_xyz")
BOOL_FIELDS = ("sr", "osr", "zone", "osa", "isr", "fvr")
FLOAT_FIELDS = ("ne_m", "spl", "assoc_distance_m", "zone_distance_m", "path_length_m", "shortest_path_m")


# ======================================================================================
# Hand-computed toy cases: the reference itself must be right
# ======================================================================================
TOY_MAP = "birmingham_block_1"


def _obj(oid, typ, pos, dim, contour):
    return {"map_name": TOY_MAP, "id": oid, "name": "", "object_type": typ, "position": list(pos),
            "dimension": list(dim), "descriptions": ["d0", "d1"], "contour": [list(p) for p in contour]}


def _rec(obj, desc, traj, goal, marker, block="1", dist=1.0):
    return {"area": "birmingham", "block": block, "object_ids": [obj], "ann_ids": [desc],
            "descriptions": ["x"], "trajectory": traj, "marker_positions": [marker],
            "target_positions": [list(goal)], "total_score": 1, "dist_marker_to_target": dist,
            "split": "val_seen"}


def write_toy_dataset(root: Path) -> Path:
    objects = {TOY_MAP: {}}
    for o in [
        # square building 10 x 10 with a duplicated vertex and a closing point
        _obj(1, "Building", (5, 5, 10), (10, 10, 20),
             [(0, 0), (10, 0), (10, 0), (10, 10), (0, 10), (0, 0)]),
        # asymmetric bow-tie (signed area 30) -> convex hull (100,0) (110,0) (110,10) (100,4), area 70
        _obj(2, "Building", (105, 5, 5), (10, 10, 10), [(100, 0), (110, 10), (110, 0), (100, 4)]),
        # two points only -> fallback box, half sizes max(0.2, 0.5) = 0.5 and 3
        _obj(3, "Building", (200, 0, 0), (0.4, 6, 3), [(200, 0), (201, 1)]),
        _obj(10, "Car", (50, 50, 1), (4, 2, 1.5), []),
        _obj(11, "Car", (60, 50, 1), (4, 2, 1.5), []),
        _obj(12, "Car", (50, 80, 1), (4, 2, 1.5), []),
        # collinear contour -> zero area -> fallback box
        _obj(20, "Parking", (300, 300, 0), (10, 20, 0), [(295, 300), (300, 300), (305, 300)]),
    ]:
        objects[TOY_MAP][str(o["id"])] = o
    records = [
        # 0: building 1, start 105 m south of the goal
        _rec(1, 0, [[5, -100, 60, 0.0, 0.0], [5, -50, 60, 0.0, 0.0]], (5, 5, 10), (6, 5, 10)),
        # 1: car 10, 6-tuple trajectory, block in "block_1" form
        _rec(10, 0, [[50, -50, 51, 0, 1, 0], [50, 0, 51, 0, 1, 0]], (50, 50, 1), (50, 49, 1),
             block="block_1"),
        # 2: bow-tie building 2, integer block
        _rec(2, 1, [[105, -100, 50, 0, 0]], (105, 5, 5), (105, 4, 5), block=1),
        # 3: dropped by the marker filter (30.5 > 30)
        _rec(11, 0, [[0, 0, 50, 0, 0]], (60, 50, 1), (60, 19.5, 1), dist=30.5),
        # 4: kept (exactly 30)
        _rec(12, 1, [[0, 0, 50, 0, 0]], (50, 80, 1), (50, 50, 1), dist=30.0),
        # 5: fallback parking
        _rec(20, 0, [[300, 250, 50, 0, 0]], (300, 300, 0), (300, 299, 0)),
    ]
    (root / "cityrefer").mkdir(parents=True)
    (root / "citynav").mkdir(parents=True)
    (root / "cityrefer" / "objects.json").write_text(json.dumps(objects))
    for split in ref.SPLITS:
        (root / "citynav" / f"citynav_{split}.json").write_text(json.dumps(records if split == "val_seen" else []))
    return root


@pytest.fixture
def toy_data(tmp_path):
    return write_toy_dataset(tmp_path / "toy")


def _toy_score(toy_data, tmp_path, lines, profile="hett_2d"):
    path = tmp_path / f"toy_{profile}.jsonl"
    path.write_text("".join(json.dumps(l) + "\n" for l in lines))
    res = ref.score_split(toy_data, "val_seen", profile, trajectories=path)
    return {e["episode_id"]: e for e in res["episodes"]}, res


def test_toy_fnv1a64_known_vectors():
    assert ref.fnv1a64(b"") == 0xCBF29CE484222325
    assert ref.fnv1a64(b"a") == 0xAF63DC4C8601EC8C
    assert ref.fnv1a64(b"foobar") == 0x85944171F73967E8
    prefix = b"0|birmingham_block_1|10|0|"
    ids = np.array([0, 7, 12, 345, 99999, 1234567890123])
    state = ref.fnv1a64(prefix)
    vec = ref.fnv1a64_continue_many(state, ids)
    assert [int(v) for v in vec] == [ref.fnv1a64(prefix + str(i).encode()) for i in ids]


def test_toy_loading_map_names_ids_and_marker_filter(toy_data):
    read, eps = ref.load_split(toy_data, "val_seen")
    assert read == 6
    assert [e.episode_id for e in eps] == [
        "('birmingham_block_1', 1, 0)", "('birmingham_block_1', 10, 0)",
        "('birmingham_block_1', 2, 1)", "('birmingham_block_1', 12, 1)",
        "('birmingham_block_1', 20, 0)"]
    assert ref.normalise_episode_id("('birmingham_block_1',10,0)") == eps[1].episode_id
    assert ref.normalise_episode_id(["birmingham_block_1", 10, 0]) == eps[1].episode_id
    # teacher: the record's (x, y, z) then the last marker
    assert eps[1].teacher_trajectory().tolist() == [[50, -50, 51], [50, 0, 51], [50, 49, 1]]
    _, all_eps = ref.load_split(toy_data, "val_seen", marker_filter=False)
    assert len(all_eps) == 6


def test_toy_contour_repair():
    poly, status = ref.repair_contour([(0, 0), (10, 0), (10, 0), (10, 10), (0, 10), (0, 0)],
                                      (5, 5, 0), (10, 10, 0))
    assert status == "valid" and poly.area == pytest.approx(100.0) and len(poly.exterior.coords) == 5
    # asymmetric bow-tie: signed area 30 (lobes 35.71 and 5.71), not simple -> convex hull
    bowtie = [(100, 0), (110, 10), (110, 0), (100, 4)]
    assert abs(ref.shoelace_area(bowtie)) == pytest.approx(30.0)
    poly, status = ref.repair_contour(bowtie, (105, 5, 0), (10, 10, 0))
    assert status == "repaired"
    assert poly.area == pytest.approx(70.0)
    assert poly.bounds == (100.0, 0.0, 110.0, 10.0)
    # the symmetric bow-tie has signed area 0, but simplicity is tested first -> its hull
    poly, status = ref.repair_contour([(100, 0), (110, 10), (110, 0), (100, 10)], (105, 5, 0), (4, 6, 0))
    assert status == "repaired" and poly.area == pytest.approx(100.0)
    # a simple ring of zero area (a collinear spike-free line) -> fallback box
    poly, status = ref.repair_contour([(100, 0), (105, 0), (110, 0)], (105, 5, 0), (4, 6, 0))
    assert status == "fallback_box" and poly.bounds == (103.0, 2.0, 107.0, 8.0)
    # two points -> fallback box with min half size 0.5
    poly, status = ref.repair_contour([(200, 0), (201, 1)], (200, 0, 0), (0.4, 6, 3))
    assert status == "fallback_box" and poly.bounds == (199.5, -3.0, 200.5, 3.0)
    # collinear -> zero area -> fallback
    poly, status = ref.repair_contour([(0, 0), (1, 0), (2, 0)], (1, 1, 0), (4, 2, 0))
    assert status == "fallback_box" and poly.bounds == (-1.0, 0.0, 3.0, 2.0)
    # empty -> fallback
    assert ref.repair_contour([], (0, 0, 0), (2, 2, 0))[1] == "fallback_box"
    # collinear and self-overlapping -> zero area -> fallback
    assert ref.repair_contour([(0, 0), (2, 0), (1, 0), (3, 0)], (0, 0, 0), (2, 2, 0))[1] == "fallback_box"


def test_toy_build_pools(toy_data):
    maps, read, eps, recs = ref.build_split(toy_data, "val_seen")
    by_id = {r.episode_id: r for r in recs}
    b1 = by_id["('birmingham_block_1', 1, 0)"]
    assert b1.candidate_pool == [1, 2, 3] and b1.hard_distractors == [2, 3]
    assert b1.zone_policy == "contour_buffer" and b1.contour_status == "valid"
    c10 = by_id["('birmingham_block_1', 10, 0)"]
    assert c10.candidate_pool == [10, 11, 12] and c10.hard_distractors == [11, 12]
    assert c10.zone_policy == "center_radius" and c10.contour_status is None
    assert by_id["('birmingham_block_1', 2, 1)"].contour_status == "repaired"
    assert by_id["('birmingham_block_1', 2, 1)"].candidate_pool == [2, 3, 1]
    assert by_id["('birmingham_block_1', 12, 1)"].candidate_pool == [12, 10, 11]
    p20 = by_id["('birmingham_block_1', 20, 0)"]
    assert p20.candidate_pool == [20] and p20.hard_distractors == [] and p20.contour_status == "fallback_box"


def test_toy_pool_hash_tail():
    """40 cars on a line: nearest 15 by distance, then 16 more ordered by the FNV hash."""
    m = "cambridge_block_2"
    objs = {i: ref.SceneObject(i, "Car", np.array([float(i) * 5.0, 0.0, 0.0]), np.ones(3), [])
            for i in range(100, 140)}
    # a Building of the same map never enters a Car pool
    objs[7] = ref.SceneObject(7, "Building", np.array([500.0, 0, 0]), np.ones(3), [])
    scene = ref.SceneMap(m, objs)
    rec = {"area": "cambridge", "block": 2, "object_ids": [120], "ann_ids": [3], "trajectory": [[0, 0, 0, 0, 0]],
           "marker_positions": [[0, 0, 0]], "target_positions": [[600.0, 0, 0]], "dist_marker_to_target": 0}
    ep = ref.Episode(ref.episode_id_str(m, 120, 3), m, 120, 3, rec, 0)
    r = ref.build_episode(ep, scene)
    # distance ties (119 and 121 both 5 m away) go to the smaller id
    assert r.hard_distractors == [119, 121, 118, 122, 117, 123, 116, 124, 115, 125, 114, 126, 113, 127, 112]
    assert r.candidate_pool[:16] == [120] + r.hard_distractors
    rest = sorted(set(range(100, 140)) - set(r.candidate_pool[:16]),
                  key=lambda c: (ref.fnv1a64(f"0|{m}|120|3|{c}".encode()), c))
    assert r.candidate_pool[16:] == rest[:16] and len(r.candidate_pool) == 32
    # another seed changes the tail only
    r7 = ref.build_episode(ep, scene, seed=7)
    assert r7.candidate_pool[:16] == r.candidate_pool[:16] and r7.candidate_pool[16:] != r.candidate_pool[16:]


def test_toy_square_building_10m_and_25m(toy_data, tmp_path):
    eid = "('birmingham_block_1', 1, 0)"
    lines = [{"episode_id": eid, "trajectory": [[5, -100, 60], [20, 5, 10]]}]
    eps, _ = _toy_score(toy_data, tmp_path, lines)
    e = eps[eid]
    assert e["zone"] is True and e["assoc_object_id"] == 1 and e["assoc_distance_m"] == pytest.approx(10.0)
    assert e["zone_distance_m"] == pytest.approx(10.0) and e["final_xyz"] == [20.0, 5.0, 10.0]
    assert e["ne_m"] == pytest.approx(15.0) and e["sr"] is True and e["osr"] is True
    assert e["shortest_path_m"] == pytest.approx(105.0)
    assert e["osa"] is True and e["isr"] is True and e["fvr"] is False
    assert e["path_length_m"] == pytest.approx(math.sqrt(15 ** 2 + 105 ** 2))
    assert e["spl"] == pytest.approx(105.0 / math.sqrt(15 ** 2 + 105 ** 2))

    lines = [{"episode_id": eid, "trajectory": [[35, 5, 10]]}]
    e = _toy_score(toy_data, tmp_path, lines)[0][eid]
    assert e["zone"] is False and e["assoc_object_id"] == 1 and e["assoc_distance_m"] == pytest.approx(25.0)
    assert e["ne_m"] == pytest.approx(30.0) and e["sr"] is False and e["spl"] == 0.0
    assert e["osa"] is True and e["isr"] is False and e["path_length_m"] == 0.0
    # inside the polygon: distance 0
    lines = [{"episode_id": eid, "trajectory": [[2, 3, 10]]}]
    e = _toy_score(toy_data, tmp_path, lines)[0][eid]
    assert e["assoc_distance_m"] == 0.0 and e["zone"] is True


def test_toy_car_19_99_and_20_01(toy_data, tmp_path):
    eid = "('birmingham_block_1', 10, 0)"
    e = _toy_score(toy_data, tmp_path, [{"episode_id": eid, "trajectory": [[50 - 19.99, 50, 1]]}])[0][eid]
    assert e["ne_m"] == pytest.approx(19.99) and e["sr"] is True and e["zone"] is True
    assert e["assoc_object_id"] == 10 and e["osa"] is True and e["isr"] is True and e["fvr"] is False
    # the single-point trajectory: L = 0, l* from that point = 19.99 -> SPL = 19.99 / 19.99 = 1
    assert e["spl"] == pytest.approx(1.0)
    e = _toy_score(toy_data, tmp_path, [{"episode_id": eid, "trajectory": [[50 - 20.01, 50, 1]]}])[0][eid]
    assert e["sr"] is False and e["zone"] is False and e["osr"] is False and e["osa"] is True
    assert e["isr"] is False and e["spl"] == 0.0
    # nearest is the hard distractor 11 at (60, 50): FVR
    e = _toy_score(toy_data, tmp_path, [{"episode_id": eid, "trajectory": [[50, 30, 9], [59, 50, 1]]}])[0][eid]
    assert e["assoc_object_id"] == 11 and e["fvr"] is True and e["osa"] is False and e["zone"] is True
    assert e["osr"] is True and e["isr"] is False
    # explicit predictions: a hard distractor, an id not in the map, explicit null
    lines = [{"episode_id": eid, "trajectory": [[50 - 19.99, 50, 1]], "predicted_object_id": 11}]
    e = _toy_score(toy_data, tmp_path, lines)[0][eid]
    assert e["assoc_object_id"] == 11 and e["fvr"] is True and e["osa"] is False
    assert e["assoc_distance_m"] == pytest.approx(29.99)
    lines[0]["predicted_object_id"] = 999
    e = _toy_score(toy_data, tmp_path, lines)[0][eid]
    assert e["assoc_object_id"] == 999 and e["assoc_distance_m"] is None and not e["fvr"] and not e["osa"]
    assert e["zone_distance_m"] == pytest.approx(19.99)
    lines[0]["predicted_object_id"] = None
    e = _toy_score(toy_data, tmp_path, lines)[0][eid]
    assert e["assoc_object_id"] == 10 and e["osa"] is True
    # a region object predicted for a car target: its polygon distance is reported
    lines[0]["predicted_object_id"] = 1
    e = _toy_score(toy_data, tmp_path, lines)[0][eid]
    assert e["assoc_distance_m"] == pytest.approx(Point(30.01, 50).distance(ref.fallback_box((5, 5), (10, 10))))


def test_toy_bowtie_convex_hull(toy_data, tmp_path):
    eid = "('birmingham_block_1', 2, 1)"
    # (105, 1) lies in the hull but in neither triangle of the bow-tie
    bowtie = Polygon([(100, 0), (110, 10), (110, 0), (100, 4)]).buffer(0)
    assert bowtie.distance(Point(105, 1)) > 0.5
    e = _toy_score(toy_data, tmp_path, [{"episode_id": eid, "trajectory": [[105, 1, 5]]}])[0][eid]
    assert e["assoc_object_id"] == 2 and e["assoc_distance_m"] == 0.0 and e["zone"] is True
    e = _toy_score(toy_data, tmp_path, [{"episode_id": eid, "trajectory": [[105, -15, 5]]}])[0][eid]
    assert e["assoc_distance_m"] == pytest.approx(15.0) and e["zone"] is True and e["ne_m"] == pytest.approx(20.0)
    assert e["sr"] is True
    e = _toy_score(toy_data, tmp_path, [{"episode_id": eid, "trajectory": [[85, 2, 5]]}])[0][eid]
    # 15 m from the hull (x = 100) but 75 m from building 1 (x = 10)
    assert e["assoc_distance_m"] == pytest.approx(15.0) and e["assoc_object_id"] == 2


def test_toy_profiles_exact_20(toy_data, tmp_path):
    eid = "('birmingham_block_1', 10, 0)"
    # xy 0, 3-D exactly 20
    line = [{"episode_id": eid, "trajectory": [[50, 50, 21]]}]
    hett = _toy_score(toy_data, tmp_path, line, "hett_2d")[0][eid]
    mgp = _toy_score(toy_data, tmp_path, line, "citynav_mgp")[0][eid]
    vln = _toy_score(toy_data, tmp_path, line, "citynav_vlnce")[0][eid]
    d3 = _toy_score(toy_data, tmp_path, line, "diagnostic_3d")[0][eid]
    assert hett["ne_m"] == 0.0 and hett["sr"] is True and mgp["sr"] is True and mgp["spl"] is None
    assert vln["ne_m"] == 20.0 and vln["sr"] is False and vln["osr"] is True and vln["spl"] is None
    assert d3["ne_m"] == 20.0 and d3["sr"] is True and d3["osr"] is True
    # xy exactly 20 (12, 16): <= passes, vlnce's strict < fails
    line = [{"episode_id": eid, "trajectory": [[50, -50, 51], [80, 0, 51], [62, 66, 1]]}]
    hett = _toy_score(toy_data, tmp_path, line, "hett_2d")[0][eid]
    vln = _toy_score(toy_data, tmp_path, line, "citynav_vlnce")[0][eid]
    d3 = _toy_score(toy_data, tmp_path, line, "diagnostic_3d")[0][eid]
    assert hett["ne_m"] == 20.0 and hett["sr"] is True and hett["zone"] is True
    assert vln["sr"] is False and d3["sr"] is True
    Lxy = math.hypot(30, 50) + math.hypot(18, 66)
    assert hett["path_length_m"] == pytest.approx(Lxy) and hett["spl"] == pytest.approx(100.0 / Lxy)
    L3 = math.sqrt(30 ** 2 + 50 ** 2) + math.sqrt(18 ** 2 + 66 ** 2 + 50 ** 2)
    l3 = math.sqrt(100 ** 2 + 50 ** 2)
    assert d3["path_length_m"] == pytest.approx(L3) and d3["spl"] == pytest.approx(l3 / max(L3, l3))
    assert d3["shortest_path_m"] == pytest.approx(l3) and hett["shortest_path_m"] == pytest.approx(100.0)
    # OSR in 3-D differs from xy: the first point is 50 m up over the goal
    line = [{"episode_id": eid, "trajectory": [[50, 50, 51], [50, 90, 1]]}]
    assert _toy_score(toy_data, tmp_path, line, "citynav_vlnce")[0][eid]["osr"] is True
    assert _toy_score(toy_data, tmp_path, line, "diagnostic_3d")[0][eid]["osr"] is False


def test_toy_aggregate_and_teacher(toy_data):
    res = ref.score_split(toy_data, "val_seen", "hett_2d", method="teacher")
    assert res["meta"]["records_read"] == 6 and res["meta"]["episodes_evaluated"] == 5
    eps = res["episodes"]
    # teacher ends at the marker: 1 m from each goal except episode 4 (30 m)
    assert [round(e["ne_m"], 9) for e in eps] == [1.0, 1.0, 1.0, 30.0, 1.0]
    assert res["aggregate"]["SR"]["mean"] == pytest.approx(0.8)
    assert res["aggregate"]["NE"]["mean"] == pytest.approx(34.0 / 5)
    assert res["aggregate"]["SPL"]["mean"] == pytest.approx(sum(e["spl"] for e in eps) / 5)
    mgp = ref.score_split(toy_data, "val_seen", "citynav_mgp", method="teacher")
    assert mgp["aggregate"]["SPL"]["mean"] is None
    assert res["per_type"]["Car"]["episodes"] == 2


def test_toy_reference_cli(toy_data, tmp_path):
    out = tmp_path / "ref.json"
    script = Path(ref.__file__)
    subprocess.run([sys.executable, str(script), "--data", str(toy_data), "--split", "val_seen",
                    "--method", "teacher", "--profile", "diagnostic_3d", "--out", str(out),
                    "--build-out", str(tmp_path / "b")], check=True, capture_output=True)
    res = json.loads(out.read_text())
    assert res["meta"]["profile"] == "diagnostic_3d" and len(res["episodes"]) == 5
    assert set(res["episodes"][0]) == set(EPISODE_FIELDS)
    lines = (tmp_path / "b" / "lguvi_val_seen.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["candidate_pool"] == [1, 2, 3]


# ======================================================================================
# Trajectory generator for the comparison against raco-cli
# ======================================================================================
def _polar(g, r, rng, dz=0.0):
    a = rng.uniform(0, 2 * math.pi)
    return [float(g[0]) + r * math.cos(a), float(g[1]) + r * math.sin(a), float(g[2]) + dz]


def _sphere(g, r, rng):
    v = np.array([rng.gauss(0, 1) for _ in range(3)])
    v = v / np.linalg.norm(v)
    return [float(g[i]) + r * float(v[i]) for i in range(3)]


def _at_geometry_distance(obj: ref.SceneObject, d: float, rng, z: float):
    """A point whose geometry distance to obj is d (up to ~1e-12), in a random direction."""
    if not obj.is_region:
        return _polar([obj.position[0], obj.position[1], z], d, rng)
    poly, _ = obj.polygon()
    c = poly.representative_point()
    a = rng.uniform(0, 2 * math.pi)
    ux, uy = math.cos(a), math.sin(a)
    minx, miny, maxx, maxy = poly.bounds
    lo, hi = 0.0, d + math.hypot(maxx - minx, maxy - miny) + 10.0
    f = lambda t: poly.distance(Point(c.x + t * ux, c.y + t * uy)) - d  # noqa: E731
    assert f(lo) < 0 < f(hi)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if f(mid) < 0:
            lo = mid
        else:
            hi = mid
    return [c.x + hi * ux, c.y + hi * uy, z]


def _inside(obj: ref.SceneObject, z: float):
    if not obj.is_region:
        return [float(obj.position[0]), float(obj.position[1]), z]
    c = obj.polygon()[0].representative_point()
    return [c.x, c.y, z]


SCENARIOS = ("goal_in_xy", "goal_out_xy", "goal_in_xy_high", "goal_in_3d", "goal_out_3d", "osr_only",
             "osr_miss", "zone_in", "zone_out", "inside", "far", "at_hard", "at_pool_tail",
             "midpoint", "start_only", "zone_in_up")
PREDICTIONS = ("absent", "null", "target", "hard", "foreign", "other_type", "absent", "absent")


def make_mixed_trajectories(episodes, records, maps, seed):
    rng = random.Random(seed)
    lines = []
    for i, (ep, rec) in enumerate(zip(episodes, records)):
        scene = maps[ep.map_name]
        target = scene.objects[ep.object_id]
        g = [float(v) for v in ep.goal]
        s = [float(v) for v in ep.start]
        scen = SCENARIOS[i % len(SCENARIOS)]
        mid = [0.5 * (s[0] + g[0]) + rng.uniform(-30, 30), 0.5 * (s[1] + g[1]) + rng.uniform(-30, 30),
               0.5 * (s[2] + g[2])]
        if scen == "goal_in_xy":
            traj = [_polar(g, 19.99, rng)]
        elif scen == "goal_out_xy":
            traj = [_polar(g, 20.01, rng)]
        elif scen == "goal_in_xy_high":
            traj = [s, mid, _polar(g, 19.99, rng, dz=5.0)]
        elif scen == "goal_in_3d":
            traj = [s, mid, _sphere(g, 19.99, rng)]
        elif scen == "goal_out_3d":
            traj = [s, _sphere(g, 20.01, rng)]
        elif scen == "osr_only":
            traj = [s, mid, _polar(g, 10.0, rng), _polar(g, 100.0, rng)]
        elif scen == "osr_miss":
            traj = [s, _polar(g, 20.01, rng), _polar(g, 60.0, rng)]
        elif scen == "zone_in":
            traj = [s, _at_geometry_distance(target, 19.99, rng, g[2])]
        elif scen == "zone_out":
            traj = [_at_geometry_distance(target, 20.01, rng, g[2])]
        elif scen == "zone_in_up":
            traj = [s, mid, _at_geometry_distance(target, 19.99, rng, g[2] + 15.0)]
        elif scen == "inside":
            traj = [s, mid, _inside(target, g[2] + 30.0)]
        elif scen == "far":
            traj = [_polar(g, 500.0, rng)]
        elif scen == "at_hard":
            h = rec.hard_distractors[rng.randrange(len(rec.hard_distractors))] if rec.hard_distractors else target.id
            traj = [s, mid, _inside(scene.objects[h], g[2])]
        elif scen == "at_pool_tail":
            tail = rec.candidate_pool[16:] or rec.candidate_pool[-1:]
            traj = [s, _inside(scene.objects[tail[rng.randrange(len(tail))]], g[2])]
        elif scen == "midpoint":
            other = scene.objects[rec.hard_distractors[0]] if rec.hard_distractors else target
            a, b = _inside(target, g[2]), _inside(other, g[2])
            traj = [s, [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), g[2]]]
        else:  # start_only
            traj = [s]
        if rng.random() < 0.25:  # some points carry a yaw
            traj = [p + [rng.uniform(-math.pi, math.pi)] for p in traj]
        line = {"episode_id": ep.episode_id, "trajectory": traj}
        if len(traj) >= 3 and i % 3 == 0:
            # logged finer than its action steps: hett_2d scores it sampled at these points
            line["action_ends"] = sorted(rng.sample(range(1, len(traj)), rng.randrange(1, len(traj))))
        pred = PREDICTIONS[(i // len(SCENARIOS) + i) % len(PREDICTIONS)]
        if pred == "null":
            line["predicted_object_id"] = None
        elif pred == "target":
            line["predicted_object_id"] = target.id
        elif pred == "hard":
            line["predicted_object_id"] = rec.hard_distractors[0] if rec.hard_distractors else target.id
        elif pred == "foreign":
            line["predicted_object_id"] = max(scene.objects) + 1_000_000
        elif pred == "other_type":
            others = sorted(o.id for o in scene.objects.values() if o.object_type != target.object_type)
            if others:
                line["predicted_object_id"] = others[rng.randrange(len(others))]
        lines.append(line)
    return lines


BOUNDARY_OFFSETS = ((12.0, 16.0, 0.0), (0.0, 0.0, 20.0), (-16.0, 12.0, 0.0), (0.0, 0.0, -20.0),
                    (20.0, 0.0, 0.0), (0.0, -20.0, 0.0))


def make_boundary_trajectories(episodes, records, maps):
    """Final points at exactly 20 m (xy or 3-D) from the goal, where the float subtraction is exact."""
    lines = []
    for i, ep in enumerate(episodes):
        g = [float(v) for v in ep.goal]
        final = g
        for k in range(len(BOUNDARY_OFFSETS)):
            off = BOUNDARY_OFFSETS[(i + k) % len(BOUNDARY_OFFSETS)]
            p = [g[j] + off[j] for j in range(3)]
            if all(p[j] - g[j] == off[j] for j in range(3)):
                final = p
                break
        traj = [final] if i % 2 else [[float(v) for v in ep.start], final]
        lines.append({"episode_id": ep.episode_id, "trajectory": traj})
    return lines


# ======================================================================================
# Comparison helpers
# ======================================================================================
def _mismatches(ref_res: dict, cli_res: dict) -> list[str]:
    out = []
    meta = cli_res.get("meta", {})
    for k in ("profile", "split", "episodes_evaluated", "records_read"):
        if meta.get(k) != ref_res["meta"][k]:
            out.append(f"meta.{k}: ref={ref_res['meta'][k]!r} cli={meta.get(k)!r}")
    cli_eps = cli_res.get("episodes", [])
    if len(cli_eps) != len(ref_res["episodes"]):
        out.append(f"episode count: ref={len(ref_res['episodes'])} cli={len(cli_eps)}")
    for r, c in zip(ref_res["episodes"], cli_eps):
        eid = r["episode_id"]
        for f in EPISODE_FIELDS:
            if f not in c:
                out.append(f"{eid} {f}: missing in cli")
                continue
            rv, cv = r[f], c[f]
            if f in BOOL_FIELDS:
                ok = type(cv) is bool and cv == rv
            elif f in FLOAT_FIELDS:
                if rv is None or cv is None:
                    ok = rv is None and cv is None
                else:
                    ok = isinstance(cv, (int, float)) and not isinstance(cv, bool) and abs(cv - rv) <= FLOAT_TOL
            elif f == "final_xyz":
                ok = (isinstance(cv, list) and len(cv) == len(rv)
                      and all(abs(a - b) <= FLOAT_TOL for a, b in zip(rv, cv)))
            elif f == "assoc_object_id":
                ok = (rv is None and cv is None) or (type(cv) is int and cv == rv)
            else:
                ok = cv == rv
            if not ok:
                out.append(f"{eid} {f}: ref={rv!r} cli={cv!r}")
        # Visible needs the occlusion model the reference does not have (docs/lguvi.md): its value
        # is not compared, but VISR = Visible · OSA is, on the reference's OSA.
        vis, visr = c.get("visible"), c.get("visr")
        if type(vis) is not bool or type(visr) is not bool or visr != (vis and r["osa"]):
            out.append(f"{eid} visr: cli visible={vis!r} visr={visr!r}, ref osa={r['osa']!r}")
    agg = cli_res.get("aggregate", {})
    for k in ref.METRIC_KEYS:
        rv = ref_res["aggregate"][k]["mean"]
        entry = agg.get(k)
        cv = entry.get("mean") if isinstance(entry, dict) else entry
        if rv is None:
            if cv is not None:
                out.append(f"aggregate.{k}.mean: ref=None cli={cv!r}")
        elif cv is None or abs(cv - rv) > FLOAT_TOL:
            out.append(f"aggregate.{k}.mean: ref={rv!r} cli={cv!r}")
    cli_types = cli_res.get("per_type", {})
    if sorted(cli_types) != sorted(ref_res["per_type"]):
        out.append(f"per_type keys: ref={sorted(ref_res['per_type'])} cli={sorted(cli_types)}")
    for t, rt in ref_res["per_type"].items():
        ct = cli_types.get(t, {})
        if ct.get("episodes") != rt["episodes"]:
            out.append(f"per_type.{t}.episodes: ref={rt['episodes']} cli={ct.get('episodes')!r}")
        for k, rv in rt["means"].items():
            cv = (ct.get("means") or {}).get(k)
            if (rv is None) != (cv is None) or (rv is not None and abs(cv - rv) > FLOAT_TOL):
                out.append(f"per_type.{t}.{k}: ref={rv!r} cli={cv!r}")
    return out


def _assert_no_mismatch(problems: list[str], what: str):
    if problems:
        shown = "\n".join(problems[:40])
        pytest.fail(f"{what}: {len(problems)} disagreement(s) between reference and raco-cli\n{shown}")


def _score_both(raco_cli, synth_data, ref_maps, split, profile, tmp_path, traj_lines=None,
                association="claim"):
    cli_out = tmp_path / f"cli_{split}_{profile}.json"
    args = ["score", "--data", synth_data, "--split", split, "--profile", profile, "--json", cli_out,
            "--association", association]
    if traj_lines is None:
        args += ["--method", "teacher"]
        ref_res = ref.score_split(synth_data, split, profile, method="teacher", maps=ref_maps)
    else:
        tpath = tmp_path / f"traj_{split}.jsonl"
        tpath.write_text("".join(json.dumps(l) + "\n" for l in traj_lines))
        args += ["--trajectories", tpath]
        ref_res = ref.score_split(synth_data, split, profile, trajectories=tpath, maps=ref_maps,
                                  association=association)
    run_cli(raco_cli, *args)
    return ref_res, json.loads(cli_out.read_text())


# ======================================================================================
# Reference vs raco-cli
# ======================================================================================
@pytest.fixture(scope="session")
def cli_build(raco_cli, synth_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    run_cli(raco_cli, "build", "--data", synth_data, "--out", out)
    return out


@pytest.mark.cli
def test_cli_synth_has_every_split(ref_splits):
    for split in ref.SPLITS:
        read, eps, _ = ref_splits[split]
        assert len(eps) > 0, f"{split}: no episodes"
        assert read >= len(eps)


BUFFER_VERTEX_TOL_M = 0.01  # the buffer ring is a polygonal arc approximation (~2.5 mm chords seen)


def _build_mismatches(cli_dir: Path, split: str, ref_recs, maps) -> list[str]:
    """raco-cli build output vs the reference builder: ids, pools, distractors, zone, repaired polygon."""
    path = cli_dir / f"lguvi_{split}.jsonl"
    if not path.exists():
        return [f"raco-cli build wrote no {path.name}"]
    cli_recs = [json.loads(l) for l in path.read_text().splitlines() if l.strip()]
    problems = []
    if [r["episode_id"] for r in cli_recs] != [r.episode_id for r in ref_recs]:
        problems.append(f"episode ids/order differ: ref {len(ref_recs)} records, cli {len(cli_recs)}; "
                        f"first ref {[r.episode_id for r in ref_recs[:3]]}, "
                        f"first cli {[r['episode_id'] for r in cli_recs[:3]]}")
    cli_by_id = {r["episode_id"]: r for r in cli_recs}
    for r in ref_recs:
        c = cli_by_id.get(r.episode_id)
        if c is None:
            problems.append(f"{r.episode_id}: missing in cli")
            continue
        expect = r.to_json()
        for f in ("map_name", "object_id", "desc_id", "object_type", "candidate_pool", "hard_distractors"):
            if c.get(f) != expect[f]:
                problems.append(f"{r.episode_id} {f}: ref={expect[f]!r} cli={c.get(f)!r}")
        cz = c.get("zone") or {}
        for f in ("policy", "radius_m", "contour_status"):
            if f in expect["zone"] and cz.get(f) != expect["zone"][f]:
                problems.append(f"{r.episode_id} zone.{f}: ref={expect['zone'][f]!r} cli={cz.get(f)!r}")
        target = maps[r.map_name].objects[r.object_id]
        if not target.is_region:
            if "center_xy" in cz and cz["center_xy"] != [float(v) for v in target.position[:2]]:
                problems.append(f"{r.episode_id} zone.center_xy: ref={target.position[:2].tolist()} "
                                f"cli={cz['center_xy']}")
            continue
        poly, _ = target.polygon()
        if "contour" in cz:
            cpoly = Polygon(cz["contour"])
            diff = cpoly.symmetric_difference(poly).area if cpoly.is_valid else float("inf")
            if diff > 1e-6:
                problems.append(f"{r.episode_id} zone.contour: symmetric difference {diff:.3g} m^2 "
                                f"(ref {list(poly.exterior.coords)[:6]}..., cli {cz['contour'][:6]}...)")
        if "buffer" in cz:
            rings = cz["buffer"]
            verts = np.array([p for ring in rings for p in ring], dtype=float)
            d = np.asarray([poly.distance(Point(x, y)) for x, y in verts])
            dev = float(np.max(np.abs(d - ref.ZONE_RADIUS_M))) if len(d) else float("inf")
            if dev > BUFFER_VERTEX_TOL_M:
                problems.append(f"{r.episode_id} zone.buffer: a vertex is {dev:.3g} m off the 20 m offset curve")
            if not Polygon(rings[0], rings[1:]).buffer(1e-6).contains(poly):
                problems.append(f"{r.episode_id} zone.buffer does not contain the footprint polygon")
    return problems


@pytest.mark.cli
@pytest.mark.parametrize("split", ref.SPLITS)
def test_cli_build_matches_reference(split, cli_build, ref_splits, ref_maps):
    _, _, ref_recs = ref_splits[split]
    _assert_no_mismatch(_build_mismatches(cli_build, split, ref_recs, ref_maps), f"build {split}")


@pytest.mark.cli
@pytest.mark.parametrize("profile", ref.PROFILES)
@pytest.mark.parametrize("split", ref.SPLITS)
def test_cli_score_teacher(split, profile, raco_cli, synth_data, ref_maps, tmp_path):
    ref_res, cli_res = _score_both(raco_cli, synth_data, ref_maps, split, profile, tmp_path)
    _assert_no_mismatch(_mismatches(ref_res, cli_res), f"teacher {split} {profile}")


@pytest.fixture(scope="session")
def mixed_trajectories(ref_splits, ref_maps):
    return {split: make_mixed_trajectories(eps, recs, ref_maps, seed=1000 + k)
            for k, (split, (_, eps, recs)) in enumerate(ref_splits.items())}


@pytest.mark.cli
@pytest.mark.parametrize("profile", ref.PROFILES)
@pytest.mark.parametrize("split", ref.SPLITS)
def test_cli_score_generated(split, profile, raco_cli, synth_data, ref_maps, mixed_trajectories, tmp_path):
    ref_res, cli_res = _score_both(raco_cli, synth_data, ref_maps, split, profile, tmp_path,
                                   mixed_trajectories[split])
    _assert_no_mismatch(_mismatches(ref_res, cli_res), f"generated {split} {profile}")


@pytest.mark.cli
@pytest.mark.parametrize("profile", ref.PROFILES)
@pytest.mark.parametrize("split", ref.SPLITS)
def test_cli_score_exact_boundary(split, profile, raco_cli, synth_data, ref_maps, ref_splits, tmp_path):
    _, eps, recs = ref_splits[split]
    lines = make_boundary_trajectories(eps, recs, ref_maps)
    ref_res, cli_res = _score_both(raco_cli, synth_data, ref_maps, split, profile, tmp_path, lines)
    _assert_no_mismatch(_mismatches(ref_res, cli_res), f"exact-20 boundary {split} {profile}")


@pytest.mark.cli
def test_cli_generated_trajectories_cover_every_branch(ref_splits, ref_maps, mixed_trajectories, synth_data, tmp_path):
    """The generated set really exercises both sides of every boolean, on the reference."""
    seen = {}
    for split, lines in mixed_trajectories.items():
        path = tmp_path / f"{split}.jsonl"
        path.write_text("".join(json.dumps(l) + "\n" for l in lines))
        for profile in ref.PROFILES:
            res = ref.score_split(synth_data, split, profile, trajectories=path, maps=ref_maps)
            for e in res["episodes"]:
                for f in BOOL_FIELDS:
                    seen.setdefault((profile, f), set()).add(e[f])
                seen.setdefault(("any", "assoc_none"), set()).add(e["assoc_distance_m"] is None)
                seen.setdefault(("any", "region_zone"), set()).add(
                    (e["object_type"] != "Car", e["zone"]))
    missing = [k for k, v in seen.items() if len(v) < 2 and k[1] != "region_zone"]
    assert not missing, f"branches never taken both ways: {missing}"
    assert {(True, True), (True, False), (False, True), (False, False)} <= seen[("any", "region_zone")]


# ======================================================================================
# Dirty contours: every repair branch, through raco-cli
# ======================================================================================
def _dirty_contour(c: list, oid: int) -> list:
    """A deterministic corruption of a contour, chosen by id (11 kinds, one left as is)."""
    pts = [list(map(float, p[:2])) for p in c]
    k = oid % 11
    if len(pts) < 4 or k == 10:
        return pts
    if k == 0:  # consecutive duplicate vertex -> valid
        return [pts[0]] + pts
    if k == 1:  # explicit closing point -> valid
        return pts + [pts[0]]
    if k == 2:  # swap two vertices: a bow-tie (a rectangle's is symmetric, area 0 -> fallback)
        return [pts[0], pts[2], pts[1]] + pts[3:]
    if k == 3:  # asymmetric bow-tie -> repaired
        cx, cy = np.mean(pts, axis=0)
        p3 = [cx + 1.5 * (pts[3][0] - cx), cy + 1.5 * (pts[3][1] - cy)]
        return [pts[0], pts[2], pts[1], p3] + pts[4:]
    if k == 4:  # two points -> fallback
        return pts[:2]
    if k == 5:  # collinear -> fallback
        return [pts[0], [(pts[0][0] + pts[1][0]) / 2, (pts[0][1] + pts[1][1]) / 2], pts[1]]
    if k == 6:  # empty -> fallback
        return []
    if k == 7:  # reversed orientation -> valid
        return pts[::-1]
    if k == 8:  # a sliver under 1e-6 m^2 -> fallback
        x, y = pts[0]
        return [[x, y], [x + 1e-4, y], [x, y + 1e-4]]
    # k == 9: back-tracking spike (p1 revisited) -> not simple -> repaired
    return pts[:3] + [pts[1]] + pts[3:]


@pytest.fixture(scope="session")
def dirty_data(synth_data, tmp_path_factory):
    root = tmp_path_factory.mktemp("dirty") / "data"
    (root / "cityrefer").mkdir(parents=True)
    shutil.copytree(synth_data / "citynav", root / "citynav")
    objects = json.loads((synth_data / "cityrefer" / "objects.json").read_text())
    for objs in objects.values():
        for o in objs.values():
            if o["object_type"] != "Car":
                o["contour"] = _dirty_contour(o["contour"], int(o["id"]))
    (root / "cityrefer" / "objects.json").write_text(json.dumps(objects))
    return root


@pytest.fixture(scope="session")
def dirty_ref(dirty_data):
    maps = ref.load_objects(dirty_data)
    out = {}
    for split in ref.SPLITS:
        _, read, eps, recs = ref.build_split(dirty_data, split, maps=maps)
        out[split] = (read, eps, recs)
    return maps, out


@pytest.fixture(scope="session")
def dirty_build(raco_cli, dirty_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("dirty_build")
    run_cli(raco_cli, "build", "--data", dirty_data, "--out", out)
    return out


@pytest.mark.cli
def test_cli_dirty_dataset_hits_every_contour_status(dirty_ref):
    maps, splits = dirty_ref
    statuses = {r.contour_status for _, _, recs in splits.values() for r in recs}
    assert {"valid", "repaired", "fallback_box"} <= statuses


@pytest.mark.cli
@pytest.mark.parametrize("split", ref.SPLITS)
def test_cli_dirty_build_matches_reference(split, dirty_build, dirty_ref):
    maps, splits = dirty_ref
    _, _, recs = splits[split]
    _assert_no_mismatch(_build_mismatches(dirty_build, split, recs, maps), f"dirty build {split}")


@pytest.mark.cli
@pytest.mark.parametrize("split", ref.SPLITS)
def test_cli_dirty_score_matches_reference(split, raco_cli, dirty_data, dirty_ref, tmp_path):
    maps, splits = dirty_ref
    _, eps, recs = splits[split]
    lines = make_mixed_trajectories(eps, recs, maps, seed=2000 + ref.SPLITS.index(split))
    ref_res, cli_res = _score_both(raco_cli, dirty_data, maps, split, "hett_2d", tmp_path, lines)
    _assert_no_mismatch(_mismatches(ref_res, cli_res), f"dirty generated {split} hett_2d")


@pytest.mark.cli
@pytest.mark.parametrize("profile", ref.PROFILES)
def test_cli_toy_matches_reference(profile, raco_cli, tmp_path):
    """The hand-checked toy dataset (bow-tie, fallback boxes, marker filter) through raco-cli."""
    root = write_toy_dataset(tmp_path / "toy")
    maps = ref.load_objects(root)
    _, _, eps, recs = ref.build_split(root, "val_seen", maps=maps)
    out = tmp_path / "build"
    run_cli(raco_cli, "build", "--data", root, "--out", out)
    _assert_no_mismatch(_build_mismatches(out, "val_seen", recs, maps), "toy build")
    ref_res, cli_res = _score_both(raco_cli, root, maps, "val_seen", profile, tmp_path)
    _assert_no_mismatch(_mismatches(ref_res, cli_res), f"toy teacher {profile}")
    lines = make_mixed_trajectories(eps, recs, maps, seed=3000)
    ref_res, cli_res = _score_both(raco_cli, root, maps, "val_seen", profile, tmp_path, lines)
    _assert_no_mismatch(_mismatches(ref_res, cli_res), f"toy generated {profile}")


@pytest.mark.cli
@pytest.mark.parametrize("profile", ("hett_2d", "citynav_vlnce"))
def test_cli_score_generated_rule(profile, raco_cli, synth_data, ref_maps, mixed_trajectories, tmp_path):
    """The post-hoc rule ignores every predicted_object_id, in the reference and in raco-cli."""
    split = "val_seen"
    ref_res, cli_res = _score_both(raco_cli, synth_data, ref_maps, split, profile, tmp_path,
                                   mixed_trajectories[split], association="rule")
    assert cli_res["meta"]["association"] == "rule"
    assert all(e["assoc_source"] != "predicted" for e in cli_res["episodes"])
    _assert_no_mismatch(_mismatches(ref_res, cli_res), f"generated {split} {profile} rule")


def test_toy_action_step_sampling_and_spl_start(toy_data, tmp_path):
    eid = "('birmingham_block_1', 10, 0)"
    # the pose 10 m from the car lies inside the second action step: HETT never logs it
    traj = [[50, -50, 51], [50, 0, 51], [60, 40, 51], [50, 100, 51]]
    line = [{"episode_id": eid, "trajectory": traj, "action_ends": [1, 3]}]
    hett = _toy_score(toy_data, tmp_path, line, "hett_2d")[0][eid]
    mgp = _toy_score(toy_data, tmp_path, line, "citynav_mgp")[0][eid]
    assert hett["osr"] is False and hett["path_length_m"] == pytest.approx(50.0 + 100.0)
    assert mgp["osr"] is True
    assert mgp["path_length_m"] == pytest.approx(50.0 + math.hypot(10, 40) + math.hypot(10, 60))
    # a one-point trajectory at the goal: l* from that point is 0, SPL 0 (HETT's value)
    one = _toy_score(toy_data, tmp_path, [{"episode_id": eid, "trajectory": [[50, 50, 51]]}])[0][eid]
    assert one["sr"] is True and one["spl"] == 0.0 and one["shortest_path_m"] == 0.0
