#!/usr/bin/env python3
"""Plain-Python reference implementation of the LG-UVI builder and metrics.

This file is written independently of the Rust crates, from the written contract
(SPEC.md sections 2-4, docs/formats.md), so the two can check each other.  It uses only
numpy, shapely (2.x) and the standard library, and favours clarity over speed.

Usage::

    python tests/python/lguvi_reference.py --data DIR --split test_unseen \
        (--trajectories FILE.jsonl | --method teacher) [--profile hett_2d] --out OUT.json

Definitions implemented here (the contract):

* Episode: one CityNav record that survives the marker filter
  (``dist_marker_to_target <= 30``).  Map name ``{area}_block_{block}``; episode id is the
  Python tuple repr ``repr((map_name, object_id, desc_id))``.
* Candidate pool / hard distractors: ``same`` = same-type objects of the map except the
  target, sorted by (xy distance between positions, id).  ``hard = same[:15]``;
  ``pool = [target] + hard + rest`` where ``rest`` are the remaining same-type ids sorted by
  ``(fnv1a64(f"{seed}|{map}|{obj}|{desc}|{cand}"), cand)``, until the pool holds 32 ids.
* Region polygons (Building / Ground / Parking) are "repaired" (see ``repair_contour``).
* Zone of the target: Car -> xy distance to the position <= 20 m; region -> polygon
  distance (0 inside) <= 20 m.
* Metrics per profile, see ``score_episode``: the goal is the target object's ``position``
  (objects.json); ``hett_2d`` scores a trajectory that carries ``action_ends`` at its first
  point, the points ending the action steps and its last point, and takes SPL's l* from the
  trajectory's first point; ``citynav_mgp`` / ``citynav_vlnce`` have no SPL and drop episodes
  whose teacher trajectory has more than 500 steps (poses after the first);
  ``diagnostic_3d`` takes the first point at the altitude of the second for L and l*.
* Association: ``claim`` uses the method's ``predicted_object_id`` when given, ``rule``
  ignores it; otherwise the nearest candidate-pool object (ties to the smaller id).
"""
from __future__ import annotations

import argparse
import ast
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Optional

import numpy as np
import shapely
from shapely.geometry import LinearRing, MultiPoint, Point, Polygon, box

# --------------------------------------------------------------------------------------
# Constants of the contract
# --------------------------------------------------------------------------------------
SPLITS = ("train_seen", "val_seen", "val_unseen", "test_unseen")
PROFILES = ("hett_2d", "citynav_mgp", "citynav_vlnce", "diagnostic_3d")
REGION_TYPES = ("Building", "Ground", "Parking")
SUCCESS_RADIUS_M = 20.0
ZONE_RADIUS_M = 20.0
MARKER_FILTER_M = 30.0
POOL_NEAREST = 15
MAX_HARD = 15
POOL_CAP = 32
MIN_AREA = 1e-6
METRIC_KEYS = ("NE", "SR", "OSR", "SPL", "Zone-SR", "OSA", "ISR", "FVR")

FNV_OFFSET = 0xCBF29CE484222325
FNV_PRIME = 0x100000001B3
MASK64 = 0xFFFFFFFFFFFFFFFF


# --------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------

def _hypot(dx, dy):
    """sqrt(dx*dx + dy*dy): the same IEEE operations as the Rust side, so distances agree
    bit for bit (np.hypot rounds differently in the last place)."""
    return np.sqrt(np.multiply(dx, dx) + np.multiply(dy, dy))


def fnv1a64(data: bytes, state: int = FNV_OFFSET) -> int:
    """FNV-1a 64-bit: for each byte, xor then multiply, modulo 2**64."""
    h = state
    for b in data:
        h ^= b
        h = (h * FNV_PRIME) & MASK64
    return h


def id_digits(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ASCII decimal digits of each id as a zero-padded (n, width) uint64 matrix, and lengths."""
    texts = [str(int(i)).encode() for i in np.asarray(ids, dtype=np.int64)]
    lens = np.array([len(t) for t in texts], dtype=np.int64)
    mat = np.zeros((len(texts), int(lens.max()) if texts else 0), dtype=np.uint64)
    for r, t in enumerate(texts):
        mat[r, : len(t)] = np.frombuffer(t, dtype=np.uint8)
    return mat, lens


def fnv1a64_continue_many(state: int, ids: np.ndarray, digits=None) -> np.ndarray:
    """Vectorised ``fnv1a64(str(id).encode(), state)`` for an int array of ids.

    numpy's uint64 arithmetic wraps modulo 2**64, which is exactly FNV's arithmetic.
    ``digits`` may pass a precomputed ``id_digits(ids)``.
    """
    mat, lens = digits if digits is not None else id_digits(ids)
    h = np.full(len(lens), state, dtype=np.uint64)
    prime = np.uint64(FNV_PRIME)
    with np.errstate(over="ignore"):
        for j in range(mat.shape[1]):
            m = lens > j
            h[m] = (h[m] ^ mat[m, j]) * prime
    return h


def xy_dist(a, b) -> float:
    return float(_hypot(float(a[0]) - float(b[0]), float(a[1]) - float(b[1])))


def xyz_dist(a, b) -> float:
    dx = float(a[0]) - float(b[0])
    dy = float(a[1]) - float(b[1])
    dz = float(a[2]) - float(b[2])
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def episode_id_str(map_name: str, object_id: int, desc_id: int) -> str:
    return repr((map_name, int(object_id), int(desc_id)))


def normalise_episode_id(value: Any) -> str:
    """Accept "('m', 1, 0)" (any spacing) or a [map, obj, desc] list."""
    if isinstance(value, str):
        value = ast.literal_eval(value)
    m, o, d = value
    return episode_id_str(str(m), int(o), int(d))


def map_name_of(record: dict) -> str:
    block = record["block"]
    block = str(block)
    if block.startswith("block_"):
        block = block[len("block_"):]
    return f"{record['area']}_block_{block}"


def shoelace_area(pts: list) -> float:
    s = 0.0
    n = len(pts)
    for i in range(n):
        x1, y1 = pts[i]
        x2, y2 = pts[(i + 1) % n]
        s += x1 * y2 - x2 * y1
    return 0.5 * s


def fallback_box(position, dimension) -> Polygon:
    cx, cy = float(position[0]), float(position[1])
    hx = max(float(dimension[0]) / 2.0, 0.5)
    hy = max(float(dimension[1]) / 2.0, 0.5)
    return box(cx - hx, cy - hy, cx + hx, cy + hy)


def repair_contour(contour, position, dimension) -> tuple[Polygon, str]:
    """Polygon of a region object and its status: "valid", "repaired" or "fallback_box"."""
    pts: list[tuple[float, float]] = []
    for p in contour or []:
        q = (float(p[0]), float(p[1]))
        if pts and q == pts[-1]:
            continue
        pts.append(q)
    if len(pts) >= 2 and pts[-1] == pts[0]:
        pts.pop()
    if len(pts) < 3:
        return fallback_box(position, dimension), "fallback_box"
    # Simplicity before area: a bow-tie has zero signed area, yet its hull is the footprint.
    if not LinearRing(pts).is_simple:
        hull = MultiPoint(pts).convex_hull
        if not isinstance(hull, Polygon) or hull.area < MIN_AREA:
            return fallback_box(position, dimension), "fallback_box"
        return hull, "repaired"
    if abs(shoelace_area(pts)) < MIN_AREA:
        return fallback_box(position, dimension), "fallback_box"
    return Polygon(pts), "valid"


# --------------------------------------------------------------------------------------
# Data model
# --------------------------------------------------------------------------------------
@dataclass
class SceneObject:
    id: int
    object_type: str
    position: np.ndarray  # (3,)
    dimension: np.ndarray  # (3,)
    contour: list
    _polygon: Optional[Polygon] = None
    _status: Optional[str] = None

    @property
    def is_region(self) -> bool:
        return self.object_type != "Car"

    def polygon(self) -> tuple[Polygon, str]:
        if self._polygon is None:
            self._polygon, self._status = repair_contour(self.contour, self.position, self.dimension)
        return self._polygon, self._status

    def geometry_distance(self, p) -> float:
        """Car: xy distance to the position; region: polygon distance (0 inside)."""
        if not self.is_region:
            return xy_dist(p, self.position)
        poly, _ = self.polygon()
        return float(poly.distance(Point(float(p[0]), float(p[1]))))


class SceneMap:
    """The objects of one map, with per-type numpy arrays for nearest-object sorting."""

    def __init__(self, name: str, objects: dict[int, SceneObject]):
        self.name = name
        self.objects = objects
        self.by_type: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.digits: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        groups: dict[str, list[SceneObject]] = {}
        for o in objects.values():
            groups.setdefault(o.object_type, []).append(o)
        for t, objs in groups.items():
            objs.sort(key=lambda o: o.id)
            ids = np.array([o.id for o in objs], dtype=np.int64)
            xy = np.array([[o.position[0], o.position[1]] for o in objs], dtype=float).reshape(-1, 2)
            self.by_type[t] = (ids, xy)
            self.digits[t] = id_digits(ids)


@dataclass
class Episode:
    episode_id: str
    map_name: str
    object_id: int
    desc_id: int
    record: dict
    index: int  # index in the split file
    goal: np.ndarray = field(init=False)
    start: np.ndarray = field(init=False)

    def __post_init__(self):
        self.goal = np.array(self.record["target_positions"][-1][:3], dtype=float)
        self.start = np.array(self.record["trajectory"][0][:3], dtype=float)

    def teacher_trajectory(self) -> np.ndarray:
        pts = [list(map(float, p[:3])) for p in self.record["trajectory"]]
        pts.append(list(map(float, self.record["marker_positions"][-1][:3])))
        return np.array(pts, dtype=float)


def load_objects(data_dir: Path) -> dict[str, SceneMap]:
    with open(Path(data_dir) / "cityrefer" / "objects.json", "rb") as f:
        raw = json.load(f)
    maps = {}
    for map_name, objs in raw.items():
        d = {}
        for key, o in objs.items():
            oid = int(o.get("id", key))
            d[oid] = SceneObject(
                id=oid,
                object_type=o["object_type"],
                position=np.array(o["position"][:3], dtype=float),
                dimension=np.array(o["dimension"][:3], dtype=float),
                contour=o.get("contour") or [],
            )
        maps[map_name] = SceneMap(map_name, d)
    return maps


def load_split(data_dir: Path, split: str, marker_filter: bool = True) -> tuple[int, list[Episode]]:
    """Returns (records read, episodes kept), in split-file order."""
    with open(Path(data_dir) / "citynav" / f"citynav_{split}.json", "rb") as f:
        records = json.load(f)
    episodes = []
    for i, r in enumerate(records):
        if marker_filter and float(r["dist_marker_to_target"]) > MARKER_FILTER_M:
            continue
        m = map_name_of(r)
        obj = int(r["object_ids"][0])
        desc = int(r["ann_ids"][0])
        episodes.append(Episode(episode_id_str(m, obj, desc), m, obj, desc, r, i))
    return len(records), episodes


# --------------------------------------------------------------------------------------
# LG-UVI builder
# --------------------------------------------------------------------------------------
@dataclass
class LguviRecord:
    episode_id: str
    map_name: str
    object_id: int
    desc_id: int
    object_type: str
    candidate_pool: list
    hard_distractors: list
    zone_policy: str
    contour_status: Optional[str]

    def to_json(self) -> dict:
        zone = {"policy": self.zone_policy, "radius_m": ZONE_RADIUS_M}
        if self.contour_status is not None:
            zone["contour_status"] = self.contour_status
        return {
            "episode_id": self.episode_id,
            "map_name": self.map_name,
            "object_id": self.object_id,
            "desc_id": self.desc_id,
            "object_type": self.object_type,
            "candidate_pool": self.candidate_pool,
            "hard_distractors": self.hard_distractors,
            "zone": zone,
        }


def build_episode(ep: Episode, scene: SceneMap, seed: int = 0, pool_nearest: int = POOL_NEAREST,
                  max_hard: int = MAX_HARD, pool_cap: int = POOL_CAP) -> LguviRecord:
    target = scene.objects[ep.object_id]
    ids, xy = scene.by_type[target.object_type]
    mat, lens = scene.digits[target.object_type]
    keep = np.flatnonzero(ids != target.id)
    d = _hypot(xy[keep, 0] - target.position[0], xy[keep, 1] - target.position[1])
    order = keep[np.lexsort((ids[keep], d))]  # primary key: distance, then id
    same = ids[order]

    hard = [int(i) for i in same[:max_hard]]
    pool = [target.id] + [int(i) for i in same[:pool_nearest]]
    rest_rows = order[pool_nearest:]
    rest = ids[rest_rows]
    need = pool_cap - len(pool)
    if need > 0 and rest.size > 0:
        prefix = fnv1a64(f"{seed}|{ep.map_name}|{ep.object_id}|{ep.desc_id}|".encode())
        h = fnv1a64_continue_many(prefix, rest, (mat[rest_rows], lens[rest_rows]))
        rest_order = np.lexsort((rest, h))  # primary key: hash, then id
        pool += [int(i) for i in rest[rest_order[:need]]]
    pool = pool[:pool_cap]

    if target.is_region:
        _, status = target.polygon()
        policy = "contour_buffer"
    else:
        status = None
        policy = "center_radius"
    return LguviRecord(ep.episode_id, ep.map_name, ep.object_id, ep.desc_id, target.object_type,
                       pool, hard, policy, status)


def zone_contains(target: SceneObject, p) -> bool:
    return target.geometry_distance(p) <= ZONE_RADIUS_M


# --------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------
def associate(pool_objects: list[SceneObject], p) -> Optional[int]:
    """Nearest pool object to p by geometry distance; exact ties to the smaller id."""
    if not pool_objects:
        return None
    pt = Point(float(p[0]), float(p[1]))
    dists = np.empty(len(pool_objects))
    cars = [k for k, o in enumerate(pool_objects) if not o.is_region]
    regions = [k for k, o in enumerate(pool_objects) if o.is_region]
    if cars:
        xy = np.array([pool_objects[k].position[:2] for k in cars])
        dists[cars] = _hypot(xy[:, 0] - float(p[0]), xy[:, 1] - float(p[1]))
    if regions:
        polys = np.array([pool_objects[k].polygon()[0] for k in regions], dtype=object)
        dists[regions] = shapely.distance(polys, pt)
    ids = np.array([o.id for o in pool_objects], dtype=np.int64)
    return int(ids[np.lexsort((ids, dists))[0]])


def path_length(traj: np.ndarray, three_d: bool) -> float:
    if len(traj) < 2:
        return 0.0
    diff = np.diff(traj[:, :3], axis=0)
    if three_d:
        seg = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2 + diff[:, 2] ** 2)
    else:
        seg = _hypot(diff[:, 0], diff[:, 1])
    total = 0.0
    for s in seg:  # plain sequential sum
        total += float(s)
    return total


def sample_action_steps(T: np.ndarray, action_ends) -> np.ndarray:
    """The first point, the point ending each action step (repeats dropped), the last point."""
    if not action_ends:
        return T
    last = len(T) - 1
    idx = [0]
    for e in list(action_ends) + [last]:
        e = min(int(e), last)
        if idx[-1] != e:
            idx.append(e)
    return T[idx]


def score_episode(ep: Episode, rec: LguviRecord, scene: SceneMap, traj, predicted_object_id=None,
                  profile: str = "hett_2d", action_ends=None, association: str = "claim") -> dict:
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}")
    if association not in ("claim", "rule"):
        raise ValueError(f"unknown association {association!r}")
    T = np.asarray(traj, dtype=float)
    if T.ndim != 2 or T.shape[0] < 1 or T.shape[1] < 3:
        raise ValueError(f"{ep.episode_id}: trajectory needs >= 1 point of [x, y, z(, yaw)]")
    T = T[:, :3]
    if profile == "hett_2d":
        T = sample_action_steps(T, action_ends or [])
    xT = T[-1]
    target = scene.objects[ep.object_id]
    g = target.position
    r = SUCCESS_RADIUS_M

    xy_to_goal = _hypot(T[:, 0] - g[0], T[:, 1] - g[1])
    ne_xy = float(_hypot(xT[0] - g[0], xT[1] - g[1]))
    ne_3d = xyz_dist(xT, g)
    # 3-D profiles: the first point at the altitude of the second (the descent is not flown)
    T3 = T.copy()
    if len(T3) >= 2:
        T3[0, 2] = T3[1, 2]

    if profile in ("hett_2d", "citynav_mgp"):
        ne, sr = ne_xy, ne_xy <= r
        osr = bool(np.any(xy_to_goal <= r))
        L = path_length(T, three_d=False)
        l_star = xy_dist(T[0], g)
        spl = ((l_star / max(L, l_star, 0.01)) if sr else 0.0) if profile == "hett_2d" else None
    elif profile == "citynav_vlnce":
        ne, sr = ne_3d, ne_3d < r
        osr = bool(np.any(xy_to_goal <= r))
        L = path_length(T3, three_d=True)
        l_star = xyz_dist(T3[0], g)
        spl = None
    else:  # diagnostic_3d
        ne, sr = ne_3d, ne_3d <= r
        d3 = np.sqrt((T[:, 0] - g[0]) ** 2 + (T[:, 1] - g[1]) ** 2 + (T[:, 2] - g[2]) ** 2)
        osr = bool(np.any(d3 <= r))
        L = path_length(T3, three_d=True)
        l_star = xyz_dist(T3[0], g)
        spl = (l_star / max(L, l_star, 0.01)) if sr else 0.0

    zone = zone_contains(target, xT)
    if predicted_object_id is not None and association == "claim":
        assoc = int(predicted_object_id)
    else:
        assoc = associate([scene.objects[i] for i in rec.candidate_pool], xT)
    assoc_obj = scene.objects.get(assoc) if assoc is not None else None
    assoc_distance = assoc_obj.geometry_distance(xT) if assoc_obj is not None else None
    osa = assoc is not None and assoc == target.id
    fvr = assoc is not None and assoc in rec.hard_distractors

    return {
        "episode_id": ep.episode_id,
        "object_type": target.object_type,
        "ne_m": float(ne),
        "sr": bool(sr),
        "osr": bool(osr),
        "spl": None if spl is None else float(spl),
        "zone": bool(zone),
        "osa": bool(osa),
        "isr": bool(zone and osa),
        "fvr": bool(fvr),
        "assoc_object_id": assoc,
        "assoc_distance_m": assoc_distance,
        "zone_distance_m": target.geometry_distance(xT),
        # L and l* of the profile: xy for hett_2d / citynav_mgp, 3-D for the others
        "path_length_m": float(L),
        "shortest_path_m": float(l_star),
        "final_xyz": [float(v) for v in xT],
    }


EPISODE_TO_METRIC = {"NE": "ne_m", "SR": "sr", "OSR": "osr", "SPL": "spl", "Zone-SR": "zone",
                     "OSA": "osa", "ISR": "isr", "FVR": "fvr"}


def aggregate(episodes: list[dict]) -> dict:
    out = {}
    for key, field_name in EPISODE_TO_METRIC.items():
        vals = [e[field_name] for e in episodes]
        if not vals or any(v is None for v in vals):
            out[key] = {"mean": None}
        else:
            out[key] = {"mean": float(sum(float(v) for v in vals) / len(vals))}
    return out


# --------------------------------------------------------------------------------------
# Whole runs
# --------------------------------------------------------------------------------------
def read_trajectories(path: Path) -> dict[str, tuple[list, Optional[int], list]]:
    out = {}
    with open(path, "r", encoding="utf-8") as f:
        for line_no, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            rec = json.loads(line)
            if line_no == 1 and "provenance" in rec and "episode_id" not in rec:
                continue  # the header line `raco-cli eval --runs` writes
            eid = normalise_episode_id(rec["episode_id"])
            pred = rec.get("predicted_object_id")
            out[eid] = (rec["trajectory"], None if pred is None else int(pred),
                        list(rec.get("action_ends") or []))
    return out


def build_split(data_dir: Path, split: str, seed: int = 0, maps: Optional[dict] = None,
                marker_filter: bool = True):
    maps = maps if maps is not None else load_objects(data_dir)
    read, episodes = load_split(data_dir, split, marker_filter)
    records = [build_episode(ep, maps[ep.map_name], seed) for ep in episodes]
    return maps, read, episodes, records


CITYNAV_MAX_TEACHER_STEPS = 500


def score_split(data_dir: Path, split: str, profile: str = "hett_2d", trajectories: Optional[Path] = None,
                method: Optional[str] = None, seed: int = 0, maps: Optional[dict] = None,
                marker_filter: bool = True, association: str = "claim") -> dict:
    if (trajectories is None) == (method is None):
        raise ValueError("give exactly one of trajectories / method")
    if method is not None and method != "teacher":
        raise ValueError(f"unknown method {method!r} (only 'teacher')")
    maps, read, episodes, records = build_split(data_dir, split, seed, maps, marker_filter)
    given = read_trajectories(trajectories) if trajectories is not None else None
    per_episode = []
    missing = 0
    filtered = 0
    for ep, rec in zip(episodes, records):
        if profile in ("citynav_mgp", "citynav_vlnce") and \
                len(ep.record["trajectory"]) > CITYNAV_MAX_TEACHER_STEPS:
            filtered += 1
            continue
        if given is None:
            traj, pred, ends = ep.teacher_trajectory(), None, []
        elif ep.episode_id in given:
            traj, pred, ends = given[ep.episode_id]
        else:
            missing += 1
            continue
        per_episode.append(score_episode(ep, rec, maps[ep.map_name], traj, pred, profile,
                                         action_ends=ends, association=association))

    per_type = {}
    for t in sorted({e["object_type"] for e in per_episode}):
        sub = [e for e in per_episode if e["object_type"] == t]
        per_type[t] = {"episodes": len(sub),
                       "means": {k: v["mean"] for k, v in aggregate(sub).items()}}
    return {
        "meta": {
            "implementation": "lguvi_reference.py",
            "profile": profile,
            "split": split,
            "records_read": read,
            "episodes_evaluated": len(per_episode),
            "episodes_missing_trajectory": missing,
            "profile_filtered": filtered,
            "association": association,
            "seed": seed,
        },
        "aggregate": aggregate(per_episode),
        "per_type": per_type,
        "episodes": per_episode,
    }


def main(argv: Optional[Iterable[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--split", required=True, choices=SPLITS)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--trajectories", type=Path)
    src.add_argument("--method", choices=["teacher"])
    ap.add_argument("--profile", default="hett_2d", choices=PROFILES)
    ap.add_argument("--seed", type=int, default=0, help="pool hash seed (default 0)")
    ap.add_argument("--no-marker-filter", action="store_true")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--build-out", type=Path, help="also write DIR/lguvi_{split}.jsonl")
    args = ap.parse_args(list(argv) if argv is not None else None)

    t0 = time.perf_counter()
    result = score_split(args.data, args.split, args.profile, args.trajectories, args.method,
                         args.seed, marker_filter=not args.no_marker_filter)
    elapsed = time.perf_counter() - t0
    result["meta"]["elapsed_s"] = elapsed
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(result, f)
    if args.build_out is not None:
        _, _, _, records = build_split(args.data, args.split, args.seed,
                                       marker_filter=not args.no_marker_filter)
        args.build_out.mkdir(parents=True, exist_ok=True)
        with open(args.build_out / f"lguvi_{args.split}.jsonl", "w", encoding="utf-8") as f:
            for r in records:
                f.write(json.dumps(r.to_json()) + "\n")
    agg = result["aggregate"]
    print(f"{args.split} {args.profile}: {result['meta']['episodes_evaluated']} episodes "
          f"(of {result['meta']['records_read']} records) in {elapsed:.2f}s  "
          + "  ".join(f"{k}={'-' if agg[k]['mean'] is None else format(agg[k]['mean'], '.4f')}"
                      for k in METRIC_KEYS), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
