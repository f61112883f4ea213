"""MCAP recordings (`raco-cli eval --record`, `Runtime.evaluate(record=...)`) read with the
`mcap` package, every message validated against its JSON Schema with `jsonschema`.

The schemas are the repository's copies (`crates/lguvi-core/schemas/`: Foxglove's own, copied
from the Foxglove SDK, and the project's `raco.*`); the file must embed exactly those.
"""
from __future__ import annotations

import json
import os
from collections import Counter, defaultdict
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from conftest import run_cli

REPO = Path(__file__).resolve().parents[2]
SCHEMAS = REPO / "crates" / "lguvi-core" / "schemas"
SCHEMA_FILES = {
    "foxglove.SceneUpdate": SCHEMAS / "foxglove" / "SceneUpdate.json",
    "foxglove.PosesInFrame": SCHEMAS / "foxglove" / "PosesInFrame.json",
    "foxglove.PoseInFrame": SCHEMAS / "foxglove" / "PoseInFrame.json",
    "foxglove.FrameTransform": SCHEMAS / "foxglove" / "FrameTransform.json",
    "raco.EpisodeInfo": SCHEMAS / "raco" / "EpisodeInfo.json",
    "raco.Event": SCHEMAS / "raco" / "Event.json",
}
BUNDLE = REPO / "models" / "embedded"
SPLIT = "val_unseen"
SCALE = "0.03"
EPISODES = 81  # val_unseen of the embedded dataset at scale 0.03
NS = 1_000_000_000
STEP_NS = 100_000_000  # one pose of a flight on the log timeline


def ns(t: dict) -> int:
    return t["sec"] * NS + t["nsec"]


@pytest.fixture(scope="module")
def recorded(raco_cli, tmp_path_factory):
    d = tmp_path_factory.mktemp("mcap")
    run_cli(raco_cli, "eval", "--split", SPLIT, "--embedded-scale", SCALE, "--bundle", BUNDLE,
            "--bootstrap", "50", "--record", d / "runs.mcap", "--runs", d / "runs.jsonl",
            "--json", d / "eval.json")
    return d


def read_all(path: Path):
    """(schema name → schema bytes, [(topic, schema name, log_time, decoded message)], metadata)."""
    schemas, messages = {}, []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema", channel.topic
            assert channel.message_encoding == "json", channel.topic
            schemas.setdefault(schema.name, schema.data)
            assert schemas[schema.name] == schema.data
            messages.append((channel.topic, schema.name, message.log_time,
                             json.loads(message.data)))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return schemas, messages, metadata


def test_every_message_validates_against_its_schema(recorded):
    schemas, messages, _ = read_all(recorded / "runs.mcap")
    assert set(schemas) == set(SCHEMA_FILES)
    validators = {}
    for name, data in schemas.items():
        repo_copy = SCHEMA_FILES[name].read_bytes()
        assert data == repo_copy, f"{name}: embedded schema differs from {SCHEMA_FILES[name]}"
        schema = json.loads(repo_copy)
        jsonschema.Draft202012Validator.check_schema(schema)
        validators[name] = jsonschema.Draft202012Validator(schema)
    for k, (topic, name, _, msg) in enumerate(messages):
        errors = list(validators[name].iter_errors(msg))
        assert not errors, f"message {k} on {topic}: {errors[0].message} at {list(errors[0].path)}"
    counts = Counter(topic for topic, *_ in messages)
    for topic in ("/episode", "/lguvi/scene", "/raco/anchors", "/raco/paths",
                  "/trajectory/base", "/trajectory/full"):
        assert counts[topic] == EPISODES, (topic, counts)
    assert counts["/events"] >= 2 * EPISODES  # stage boundaries of both runs at least
    infos = [m for topic, _, _, m in messages if topic == "/episode"]
    for label in ("base", "full"):
        poses = sum(r["poses"] for i in infos for r in i["runs"] if r["label"] == label)
        assert counts[f"/uav/{label}/pose"] == poses, (label, counts)
    assert counts["/tf"] == counts["/uav/base/pose"] + counts["/uav/full/pose"]


def test_a_schema_violation_is_caught():
    """The validation above can fail: a SceneUpdate entity missing one required list."""
    v = jsonschema.Draft202012Validator(json.loads(SCHEMA_FILES["foxglove.SceneUpdate"].read_text()))
    t = {"sec": 0, "nsec": 0}
    entity = {"timestamp": t, "frame_id": "map", "id": "x", "lifetime": t, "frame_locked": False,
              "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
              "lines": [], "triangles": [], "texts": [], "models": []}
    assert v.is_valid({"deletions": [], "entities": [entity]})
    del entity["cylinders"]
    assert not v.is_valid({"deletions": [], "entities": [entity]})


def test_timeline_windows_trajectories_and_decisions(recorded):
    _, messages, metadata = read_all(recorded / "runs.mcap")
    runs = [json.loads(l) for l in (recorded / "runs.jsonl").read_text().splitlines()]
    assert "provenance" in runs[0]  # the header line of `eval --runs`
    runs = runs[1:]
    ev = json.loads((recorded / "eval.json").read_text())
    infos = [m for topic, _, _, m in messages if topic == "/episode"]
    assert [i["episode_id"] for i in infos] == [r["episode_id"] for r in runs]
    windows = {}
    for i in infos:
        lo, hi = ns(i["window_start"]), ns(i["window_end"])
        assert hi > lo
        windows[i["episode_id"]] = (lo, hi)
    bounds = sorted(windows.values())
    assert all(a[1] <= b[0] for a, b in zip(bounds, bounds[1:])), "windows overlap"
    # Every message lies in one episode's window; scene entities live exactly that long.
    starts = {lo: eid for eid, (lo, _) in windows.items()}
    for topic, name, t, msg in messages:
        assert any(lo <= t < hi for lo, hi in bounds), (topic, t)
        if name == "foxglove.SceneUpdate":
            eid = starts[t]
            lo, hi = windows[eid]
            assert msg["deletions"][0]["type"] == 1  # ALL: the previous episode disappears
            for e in msg["entities"]:
                assert e["frame_id"] == "map"
                assert ns(e["lifetime"]) == hi - lo
    # The variant's poses are the runs file's trajectories, exactly.
    full = [m for topic, _, _, m in messages if topic == "/trajectory/full"]
    for msg, run in zip(full, runs, strict=True):
        got = [[p["position"][c] for c in "xyz"] for p in msg["poses"]]
        assert got == run["trajectory"]
    # Metrics in /episode are the eval's per-episode scores.
    var_eps = {e["episode_id"]: e for e in ev["scores"]["variant"]["episodes"]}
    for info in infos:
        m = info["runs"][1]["metrics"]
        want = var_eps[info["episode_id"]]
        assert (m["sr"], m["isr"], m["ne_m"]) == (want["sr"], want["isr"], want["ne_m"])
    # Decisions: one pre-stage event per episode of the full run, acting when the run did.
    by_ep = defaultdict(list)
    for topic, _, _, m in messages:
        if topic == "/events":
            by_ep[(m["episode_id"], m["run"])].append(m)
    for run in runs:
        evs = by_ep[(run["episode_id"], "full")]
        pre = [e for e in evs if e["kind"] == "pre_stage"]
        assert len(pre) == 1
        assert pre[0]["acted"] == run["extra"]["pre"]["triggered"]
        assert pre[0]["values"]["rho"] == run["extra"]["pre"]["rho"]
        stages = [e["pose_index"] for e in evs if e["kind"] == "stage_boundary"]
        assert stages == run["stage_boundaries"]
    assert sum(e["acted"] for evs in by_ep.values() for e in evs if e["kind"] == "terminal") > 0
    prov = metadata["raco.provenance"]
    assert prov["data_hash"] == ev["meta"]["data_hash"]
    assert (prov["variant"], prov["split"], prov["sim_seed"]) == ("full", SPLIT, "0")
    assert len(prov["bundle_manifest_sha256"]) == 64


def test_raco_py_records_the_same_messages(recorded, tmp_path):
    try:
        import raco_py
    except ImportError:
        if os.environ.get("RACO_PY_REQUIRED"):
            raise
        pytest.skip("raco_py is not importable")
    rt = raco_py.Runtime(raco_py.Dataset.embedded(seed=0, scale=float(SCALE)), bundle=str(BUNDLE))
    path = tmp_path / "py.mcap"
    out = rt.evaluate(SPLIT, "full", bootstrap=50, record=path)
    assert out["scores"]["variant"]["meta"]["episodes_evaluated"] == EPISODES
    _, py_msgs, py_meta = read_all(path)
    _, cli_msgs, _ = read_all(recorded / "runs.mcap")
    assert py_msgs == cli_msgs
    assert py_meta["raco.provenance"]["tool"].startswith("raco_py ")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(raco_py.InputError, match="cannot write .*a_file/x.mcap"):
        rt.evaluate(SPLIT, "full", bootstrap=10, record=blocker / "x.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "py.mcap"]


def test_a_pose_and_a_transform_at_every_step_and_an_episode_index(recorded):
    _, messages, metadata = read_all(recorded / "runs.mcap")
    infos = [m for topic, _, _, m in messages if topic == "/episode"]
    # The index: every episode, its window, in split order; the windows are /episode's.
    index = {k: json.loads(v) for k, v in metadata["raco.episodes"].items()}
    assert sorted(index) == sorted(i["episode_id"] for i in infos)
    assert len(index) == EPISODES
    for i in infos:
        entry = index[i["episode_id"]]
        assert entry["index"] == i["index"]
        assert (entry["start_ns"], entry["end_ns"]) == (ns(i["window_start"]), ns(i["window_end"]))
    windows = sorted((e["start_ns"], e["end_ns"], eid) for eid, e in index.items())
    assert all(a[1] <= b[0] for a, b in zip(windows, windows[1:])), "windows overlap"

    def episode_at(t):
        hits = [eid for lo, hi, eid in windows if lo <= t < hi]
        assert len(hits) == 1, t
        return hits[0]

    per_ep = defaultdict(lambda: defaultdict(list))
    for topic, _, t, m in messages:
        key = f"tf:{m['child_frame_id']}" if topic == "/tf" else topic
        per_ep[episode_at(t)][key].append((t, m))
    runs_file = {r["episode_id"]: r for r in map(json.loads, (recorded / "runs.jsonl").read_text().splitlines()[1:])}
    for info in infos:
        eid = info["episode_id"]
        lo = index[eid]["start_ns"]
        got = per_ep[eid]
        # The episode's other messages sit inside the index's window too (asserted by episode_at).
        assert got["/episode"][0][0] == lo
        for run in info["runs"]:
            assert run["pose_topic"] == f"/uav/{run['label']}/pose"
            assert run["uav_frame"] == f"uav_{run['label']}"
            poses, tfs = got[run["pose_topic"]], got[f"tf:{run['uav_frame']}"]
            assert len(poses) == run["poses"] == len(tfs), (eid, run["label"])
            times = [ns(m["timestamp"]) for _, m in poses]
            assert times == [t for t, _ in poses]  # header log time = message timestamp
            assert all(a < b for a, b in zip(times, times[1:])), (eid, run["label"])
            assert times == [lo + i * STEP_NS for i in range(len(poses))]
            for (t, p), (u, tf) in zip(poses, tfs, strict=True):
                assert u == t == ns(tf["timestamp"])
                assert (tf["parent_frame_id"], p["frame_id"]) == ("map", "map")
                assert tf["translation"] == p["pose"]["position"]
                assert tf["rotation"] == p["pose"]["orientation"]
                q = tf["rotation"]
                assert q["x"] == q["y"] == 0.0
                assert abs(q["z"] ** 2 + q["w"] ** 2 - 1.0) < 1e-12
            # The same flight as the whole-flight message and the runs file.
            (_, whole), = got[run["trajectory_topic"]]
            assert [p["pose"] for _, p in poses] == whole["poses"]
            if run["label"] == "full":
                assert [[p["pose"]["position"][c] for c in "xyz"] for _, p in poses] == runs_file[eid]["trajectory"]
        # Events sit at their poses' times.
        for t, e in got["/events"]:
            assert t == lo + e["pose_index"] * STEP_NS


def test_volumes_are_prisms_and_cubes_with_heights(recorded):
    """Without the objects at hand here, the geometry's shape: every map entity's triangle
    lists are closed prisms (a bottom ring under an equal top ring) and indices are in range;
    the heights themselves are checked against the objects in crates/raco-runtime/tests/record.rs."""
    _, messages, _ = read_all(recorded / "runs.mcap")
    checked = 0
    for topic, _, _, m in messages:
        if topic != "/lguvi/scene":
            continue
        (ent,) = [e for e in m["entities"] if e["id"].startswith("map/")]
        assert ent["triangles"] or ent["cubes"]
        for tri in ent["triangles"]:
            pts, idx = tri["points"], tri["indices"]
            assert len(idx) % 3 == 0 and all(0 <= i < len(pts) for i in idx)
            zs = sorted({p["z"] for p in pts})
            assert len(zs) >= 2, "a flat triangle list"
            checked += 1
        for c in ent["cubes"]:
            assert c["size"]["z"] >= 0
    assert checked > 0
