"""The Python bindings (`import raco_py`): every function, against the CLI where both exist.

Install the bindings first: `pip install .` at the repository root (`make setup` does). Without them this module is skipped, unless RACO_PY_REQUIRED is set
(CI sets it), which turns the missing module into an error.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

try:
    import raco_py
    from raco_py.examples import Failing, StraightToGoal
except ImportError as exc:  # pragma: no cover - depends on the environment
    if os.environ.get("RACO_PY_REQUIRED"):
        raise
    pytest.skip(
        f"raco_py is not importable ({exc}); install it with `pip install .` at the repository "
        "root (set RACO_PY_REQUIRED=1 to make this an error)",
        allow_module_level=True,
    )

from conftest import run_cli

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "fixtures"
BUNDLE = REPO / "models" / "embedded"
SCALE = 0.03
SPLIT = "val_seen"
HEURISTIC = "nearest-type+geometry-terminal"
TOLERANCE_M = 5.0  # the executor's goal tolerance


def xy_dist(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def schema_hash(names: list[str]) -> str:
    return hashlib.sha256(("raco-features/1\n" + "\n".join(names)).encode()).hexdigest()[:16]


@pytest.fixture(scope="module")
def ds():
    return raco_py.Dataset.embedded(seed=0, scale=SCALE)


@pytest.fixture(scope="module")
def rt(ds):
    return raco_py.Runtime(ds)


@pytest.fixture(scope="module")
def bundle_rt(ds):
    if not (BUNDLE / "manifest.json").is_file():
        pytest.skip(f"no committed bundle at {BUNDLE} yet (being trained); full-variant tests need it")
    return raco_py.Runtime(ds, bundle=BUNDLE)


@pytest.fixture(scope="module")
def cli_eval(raco_cli, tmp_path_factory):
    """`raco-cli eval` of the heuristic on the same data: its JSON, runs and backbone records."""
    out = tmp_path_factory.mktemp("cli_eval")
    run_cli(raco_cli, "eval", "--embedded-scale", SCALE, "--split", SPLIT, "--variant", HEURISTIC,
            "--no-bundle", "--json", out / "eval.json", "--runs", out / "runs.jsonl",
            "--record-backbone", out / "backbone.jsonl")
    return out


# ---------------------------------------------------------------------------------------------
# Dataset


def test_embedded_dataset_properties(ds):
    assert ds.source == f"embedded(seed=0, scale={SCALE})"
    assert len(ds.data_hash) == 64 and int(ds.data_hash, 16) >= 0
    assert ds.splits == ["train_seen", "val_seen", "val_unseen", "test_unseen"]
    assert len(ds.maps) > 0 and ds.maps == sorted(ds.maps)
    assert ds.issues == []
    acc = ds.accounting()
    for split in ds.splits:
        a = acc[split]
        assert a["episodes"] == len(ds.episodes(split)) > 0
        assert a["records_read"] == a["episodes"] + a["marker_filtered"] + a["bad_records_skipped"]
    assert "val_seen=74" in repr(ds)
    # Same seed and scale: the same bytes.
    assert raco_py.Dataset.embedded(seed=0, scale=SCALE).data_hash == ds.data_hash
    assert raco_py.Dataset.embedded(seed=1, scale=SCALE).data_hash != ds.data_hash


def test_default_sim_params_sha256_is_the_committed_file_and_the_bundles_backbone():
    """The compiled-in simulator's identity, as raco_py reports it, is the sha256 of the
    committed sim_hett_camera.toml and the backbone.sha256 the embedded bundle records."""
    committed = REPO / "crates" / "raco-runtime" / "data" / "sim_hett_camera.toml"
    assert raco_py.DEFAULT_SIM_PARAMS_SHA256 == hashlib.sha256(committed.read_bytes()).hexdigest()
    disc = REPO / "crates" / "raco-runtime" / "data" / "sim_hett.toml"
    assert raco_py.DEFAULT_SIM_PARAMS_SHA256 != hashlib.sha256(disc.read_bytes()).hexdigest()
    manifest = json.loads((BUNDLE / "manifest.json").read_text())
    assert manifest["backbone"]["sha256"] == raco_py.DEFAULT_SIM_PARAMS_SHA256


def test_embedded_refuses_bad_scale():
    with pytest.raises(raco_py.InputError, match="scale must be > 0"):
        raco_py.Dataset.embedded(scale=0.0)
    assert issubclass(raco_py.InputError, ValueError)
    assert issubclass(raco_py.RacoError, RuntimeError)


def test_episodes_fields(ds):
    eps = ds.episodes(SPLIT)
    e = eps[0]
    assert set(e) == {"episode_id", "key", "split", "map_name", "object_id", "desc_id", "record_index",
                      "instruction", "start_xyz", "start_yaw_rad", "target_xyz",
                      "dist_marker_to_target_m"}
    assert e["episode_id"] == f"('{e['map_name']}', {e['object_id']}, {e['desc_id']})"
    assert [x["record_index"] for x in eps] == sorted(x["record_index"] for x in eps)
    assert len({x["key"] for x in eps}) == len(eps)
    assert all(len(x["start_xyz"]) == 3 and len(x["target_xyz"]) == 3 for x in eps)
    assert all(x["dist_marker_to_target_m"] <= 30.0 for x in eps)  # CityNav's marker filter


def test_load_clean_fixture_and_marker_filter():
    root = FIXTURES / "citynav_clean"
    d = raco_py.Dataset.load(root)
    assert d.source == str(root)
    assert d.accounting()["val_seen"] == {"records_read": 5, "marker_filtered": 1,
                                          "bad_records_skipped": 0, "episodes": 4}
    assert len(d.episodes("val_unseen")) == 3
    assert len(raco_py.Dataset.load(root, marker_filter=False).episodes("val_seen")) == 5
    legacy = raco_py.Dataset.load(root, legacy_instruction=True).episodes("val_seen")
    assert [e["instruction"] for e in legacy] != [e["instruction"] for e in d.episodes("val_seen")]


def test_load_dirty_fixture_refuses_or_skips():
    root = FIXTURES / "citynav_dirty"
    with pytest.raises(raco_py.InputError, match=r"unknown object type `Tree`.*objects\.json"):
        raco_py.Dataset.load(root)
    d = raco_py.Dataset.load(root, skip_bad_records=True)
    assert d.splits == ["val_seen"]  # only the split files present
    assert len(d.episodes("val_seen")) == 5
    assert len(d.issues) == 11  # 10 episode records + 1 object
    assert any("trajectory[1][2]" in i and "not a finite number" in i for i in d.issues)
    with pytest.raises(raco_py.InputError, match="not in the dataset"):
        d.episodes("train_seen")


def test_load_refuses_missing_dir(tmp_path):
    with pytest.raises(raco_py.InputError, match="does not exist"):
        raco_py.Dataset.load(tmp_path / "nope")
    with pytest.raises(raco_py.InputError, match="no split file"):
        raco_py.Dataset.load(tmp_path)


def test_bad_split_is_input_error(ds):
    for call in (lambda: ds.episodes("val"), lambda: ds.lguvi_records("test"),
                 lambda: ds.score("nope", {}), lambda: ds.teacher_trajectories("x")):
        with pytest.raises(raco_py.InputError, match="unknown split"):
            call()


def test_table1_matches_cli_stats(ds, raco_cli, tmp_path):
    rows = ds.table1()
    assert [r["split"] for r in rows] == ds.splits
    for r in rows:
        assert r["episodes"] == sum(r["by_type"].values()) == len(ds.episodes(r["split"]))
        assert 0 < r["avg_hard_distractors"] < r["avg_candidates"] <= 32
        assert r["zone_policy"] == "center / contour"
    out = tmp_path / "stats.json"
    proc = run_cli(raco_cli, "stats", "--embedded-scale", SCALE, "--json", out)
    assert json.loads(out.read_text())["table1"] == rows
    text = ds.table1(text=True)
    assert text.splitlines()[0].startswith("Split") and text in proc.stdout


def test_lguvi_records_match_cli_build(ds, raco_cli, tmp_path):
    recs = ds.lguvi_records(SPLIT)
    eps = ds.episodes(SPLIT)
    assert [r["episode_id"] for r in recs] == [e["episode_id"] for e in eps]
    r = recs[0]
    assert r["object_id"] in r["candidate_pool"] and r["object_id"] not in r["hard_distractors"]
    assert set(r["hard_distractors"]) <= set(r["candidate_pool"])
    run_cli(raco_cli, "build", "--embedded-scale", SCALE, "--out", tmp_path)
    cli = [json.loads(line) for line in (tmp_path / f"lguvi_{SPLIT}.jsonl").read_text().splitlines()]
    assert recs == cli
    # Builder parameters pass through.
    capped = ds.lguvi_records(SPLIT, max_hard_distractors=3, zone_geometry=False)
    assert max(len(x["hard_distractors"]) for x in capped) <= 3
    assert all("buffer" not in x["zone"] for x in capped)
    assert ds.lguvi_records(SPLIT, pool_seed=7) != recs


# ---------------------------------------------------------------------------------------------
# Scoring


@pytest.fixture(scope="module")
def cli_teacher(raco_cli, tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "teacher.json"
    run_cli(raco_cli, "score", "--embedded-scale", SCALE, "--split", SPLIT, "--method", "teacher",
            "--json", out)
    return json.loads(out.read_text())


def assert_same_scores(a: dict, b: dict) -> None:
    assert a["aggregate"] == b["aggregate"]
    assert a["per_type"] == b["per_type"]
    assert a["episodes"] == b["episodes"]


def test_score_dict_of_numpy_matches_cli_teacher(ds, cli_teacher):
    teacher = ds.teacher_trajectories(SPLIT)
    assert len(teacher) == len(ds.episodes(SPLIT))
    t = next(iter(teacher.values()))["trajectory"]
    assert isinstance(t, np.ndarray) and t.dtype == np.float64 and t.shape[1] == 3
    res = ds.score(SPLIT, teacher, method="teacher")
    assert set(res) == {"meta", "aggregate", "per_type", "episodes"}
    assert res["meta"]["tool"] == "raco_py"
    assert res["meta"]["method"] == "teacher" and res["meta"]["data_hash"] == ds.data_hash
    assert res["meta"]["episodes_evaluated"] == len(teacher)
    assert_same_scores(res, cli_teacher)
    assert 0.8 < res["aggregate"]["SR"]["mean"] <= 1.0


def test_score_dict_of_lists_and_orders(ds):
    teacher = ds.teacher_trajectories(SPLIT)
    # The points alone: the stop camera at x_T's z, yawed along the last move.
    bare = {k: v["trajectory"] for k, v in teacher.items()}
    ref = ds.score(SPLIT, bare, bootstrap=50)
    lists = {k: {"trajectory": v["trajectory"].tolist(), "predicted_object_id": None}
             for k, v in teacher.items()}
    assert_same_scores(ds.score(SPLIT, lists, bootstrap=50), ref)
    fortran = {k: np.asfortranarray(v) for k, v in bare.items()}
    assert not next(iter(fortran.values())).flags.c_contiguous
    assert_same_scores(ds.score(SPLIT, fortran, bootstrap=50), ref)
    f32 = {k: v.astype(np.float32) for k, v in bare.items()}
    r32 = ds.score(SPLIT, f32, bootstrap=50)
    assert abs(r32["aggregate"]["NE"]["mean"] - ref["aggregate"]["NE"]["mean"]) < 1e-3
    # Strided views and extra columns are read through the strided view; the last point's 4th
    # column is the stop camera's yaw, the same as the entry's `stop_yaw_rad`.
    yawed = {k: {"trajectory": v["trajectory"], "stop_yaw_rad": v["stop_yaw_rad"]} for k, v in teacher.items()}
    wide = {k: np.hstack([v["trajectory"], np.full((len(v["trajectory"]), 2), v["stop_yaw_rad"])])[:, :4]
            for k, v in teacher.items()}
    assert_same_scores(ds.score(SPLIT, wide, bootstrap=50), ds.score(SPLIT, yawed, bootstrap=50))
    # The teacher's own entries (stop camera above the marker) under tuple keys.
    tuples = {eval(k): v for k, v in teacher.items()}  # ('map', obj, desc) tuple keys
    assert_same_scores(ds.score(SPLIT, tuples, bootstrap=50), ds.score(SPLIT, teacher, bootstrap=50))
    # The camera matters: above the marker the teacher sees its target in every episode.
    full = ds.score(SPLIT, teacher, bootstrap=50)["aggregate"]
    assert full["Visible"]["mean"] == 1.0 > ref["aggregate"]["Visible"]["mean"]
    with pytest.raises(raco_py.InputError, match="field `stop_camera_z`: expected a finite number"):
        k = next(iter(teacher))
        ds.score(SPLIT, {**teacher, k: {**teacher[k], "stop_camera_z": float("nan")}}, bootstrap=50)


def test_score_predicted_object_id_binds_the_choice(ds):
    teacher = ds.teacher_trajectories(SPLIT)
    eps = ds.episodes(SPLIT)
    chosen = {e["episode_id"]: {"trajectory": teacher[e["episode_id"]]["trajectory"],
                                "predicted_object_id": e["object_id"]} for e in eps}
    res = ds.score(SPLIT, chosen, bootstrap=50)
    assert res["aggregate"]["OSA"]["mean"] == 1.0 and res["aggregate"]["FVR"]["mean"] == 0.0


def test_score_jsonl_path(ds, tmp_path):
    teacher = ds.teacher_trajectories(SPLIT)
    path = tmp_path / "mine.jsonl"
    with path.open("w") as f:
        for k, v in teacher.items():
            f.write(json.dumps({"episode_id": k, "trajectory": v["trajectory"].tolist()}) + "\n")
    from_file = ds.score(SPLIT, path, bootstrap=50)
    assert from_file["meta"]["method"] == "mine"
    assert from_file["meta"]["trajectory_format"] == "native_jsonl"
    # The file carries the points only (no stop camera above the marker): as the bare points.
    bare = {k: v["trajectory"] for k, v in teacher.items()}
    assert_same_scores(from_file, ds.score(SPLIT, bare, bootstrap=50))
    assert ds.score(SPLIT, str(path), method="x", bootstrap=50)["meta"]["method"] == "x"


def test_score_errors(ds, tmp_path):
    teacher = ds.teacher_trajectories(SPLIT)
    some = dict(list(teacher.items())[:10])
    with pytest.raises(raco_py.InputError, match="allow_missing=True"):
        ds.score(SPLIT, some)
    part = ds.score(SPLIT, some, allow_missing=True, bootstrap=50)
    assert part["meta"]["episodes_evaluated"] == 10
    assert part["meta"]["missing_trajectories"] == len(teacher) - 10
    k = next(iter(teacher))
    with pytest.raises(raco_py.InputError, match=r"trajectory\[1\]\[2\]`: coordinate is not a finite"):
        ds.score(SPLIT, {k: [[0, 0, 0], [1, 1, float("nan")]]}, allow_missing=True)
    with pytest.raises(raco_py.InputError, match=r"trajectory\[1\]\[0\]`: coordinate 1e300 is beyond"):
        ds.score(SPLIT, {k: [[0, 0, 0], [1e300, 1, 0]]}, allow_missing=True)
    with pytest.raises(raco_py.InputError, match="a point needs x, y, z"):
        ds.score(SPLIT, {k: [[0, 0]]}, allow_missing=True)
    with pytest.raises(raco_py.InputError, match="empty trajectory"):
        ds.score(SPLIT, {k: []}, allow_missing=True)
    with pytest.raises(raco_py.InputError, match="not an episode tuple repr"):
        ds.score(SPLIT, {"nope": [[0, 0, 0]]}, allow_missing=True)
    with pytest.raises(raco_py.InputError, match="unknown field `trajectroy`"):
        ds.score(SPLIT, {k: {"trajectroy": [[0, 0, 0]]}}, allow_missing=True)
    with pytest.raises(raco_py.InputError, match="unknown profile"):
        ds.score(SPLIT, teacher, profile="hett")
    with pytest.raises(raco_py.InputError, match="cannot read trajectories"):
        ds.score(SPLIT, tmp_path / "missing.jsonl")
    with pytest.raises(raco_py.InputError, match="expected a dict"):
        ds.score(SPLIT, 42)


def test_score_profiles_differ(ds):
    teacher = ds.teacher_trajectories(SPLIT)
    a = ds.score(SPLIT, teacher, profile="hett_2d", bootstrap=50)
    b = ds.score(SPLIT, teacher, profile="citynav_mgp", bootstrap=50)
    assert b["meta"]["profile"] == "citynav_mgp" and "SPL" in a["aggregate"]
    assert "SPL" not in b["aggregate"]


# ---------------------------------------------------------------------------------------------
# Runtime


def test_runtime_properties_and_schema(ds, rt):
    assert rt.backbone == "simulated-hett (seed 0)"
    assert rt.bundle is None and rt.models == [] and rt.bundle_provenance is None
    assert rt.thresholds["pre_gate"] == 0.55 and rt.perturb == "none"
    assert rt.image_dim == 32 and rt.backbone_object is None
    assert rt.dataset.data_hash == ds.data_hash
    assert HEURISTIC in raco_py.Runtime.variants() and "full" in raco_py.Runtime.variants()
    s = rt.schema()
    assert set(s["features"]) == {"pre_gate", "pre_ranker", "boundary_gate", "terminal", "selector", "confirm"}
    assert [len(s["features"][k]) for k in ("pre_gate", "pre_ranker", "boundary_gate", "terminal", "confirm")] \
        == [24, 32, 40, 31, 36]
    assert "full+confirm" in raco_py.Runtime.variants()
    assert len(s["features"]["selector"]) == 21 + 4 * rt.image_dim
    for name, feats in s["features"].items():
        assert len(set(feats)) == len(feats)
        assert s["schema_hash"][name] == schema_hash(feats)
    assert s["image_dim"] == 32


def test_runtime_input_errors(ds, tmp_path):
    with pytest.raises(raco_py.InputError, match=r"manifest\.json"):
        raco_py.Runtime(ds, bundle=tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(raco_py.InputError, match=r"not valid JSON.*manifest\.json"):
        raco_py.Runtime(ds, bundle=tmp_path)
    with pytest.raises(raco_py.InputError, match="unknown backbone `hett`"):
        raco_py.Runtime(ds, backbone="hett")
    with pytest.raises(raco_py.InputError, match="cannot read backbone records"):
        raco_py.Runtime(ds, backbone=f"replay:{tmp_path / 'none.jsonl'}")
    with pytest.raises(raco_py.InputError, match="perturbation key `shift`"):
        raco_py.Runtime(ds, perturb="shift=3")
    with pytest.raises(raco_py.InputError, match="has no method `coarse_goal`"):
        raco_py.Runtime(ds, backbone=object())

    class HalfBackbone:
        def coarse_goal(self, episode, scene):
            return [0.0, 0.0]

    with pytest.raises(raco_py.InputError, match="HalfBackbone: has no method `stage2_action`"):
        raco_py.Runtime(ds, backbone=HalfBackbone())
    with pytest.raises(raco_py.InputError, match="threads must be at least 1"):
        raco_py.Runtime(ds, threads=0)
    rt = raco_py.Runtime(ds)
    with pytest.raises(raco_py.InputError, match="unknown variant `fulll`"):
        rt.run(SPLIT, "fulll")
    with pytest.raises(raco_py.InputError, match="needs a model bundle"):
        rt.run(SPLIT, "full")
    with pytest.raises(raco_py.InputError, match="unknown split"):
        rt.run("valseen", "base")
    with pytest.raises(raco_py.InputError, match="unknown profile"):
        rt.evaluate(SPLIT, "base", profile="x")


def test_run_base_and_heuristic(ds, rt):
    eps = ds.episodes(SPLIT)
    base = rt.run(SPLIT, "base")
    assert [r["episode_id"] for r in base] == [e["episode_id"] for e in eps]
    assert [r["key"] for r in base] == [e["key"] for e in eps]
    r = base[0]
    for k in ("cue", "g0", "stage1_goal", "pre", "boundary", "terminal", "handoff", "trajectory",
              "stage_boundaries", "actions_used", "path_length_m"):
        assert k in r
    assert all(1 <= x["actions_used"] <= 20 for x in base)
    assert all(x["trajectory"][0] == e["start_xyz"] for x, e in zip(base, eps))
    assert not any(x["pre"]["triggered"] or x["terminal"]["applied"] for x in base)
    heur = rt.run(SPLIT, HEURISTIC)
    assert any(x["pre"]["triggered"] for x in heur)
    assert any(x["terminal"]["applied"] for x in heur)
    # The coarse goal is the backbone's in both; only RACO's corrections differ.
    assert [x["g0"] for x in heur] == [x["g0"] for x in base]


def test_run_matches_cli_eval_runs(rt, cli_eval):
    ours = rt.run(SPLIT, HEURISTIC)
    header, *lines = [json.loads(x) for x in (cli_eval / "runs.jsonl").read_text().splitlines()]
    # The first line is the run's provenance (the trajectory loader skips it).
    assert header["provenance"]["command"] == "eval" and "episode_id" not in header
    assert [x["episode_id"] for x in lines] == [r["episode_id"] for r in ours]
    for line, r in zip(lines, ours):
        assert line["trajectory"] == r["trajectory"]
        assert line["extra"] == {k: v for k, v in r.items() if k != "episode_id"}


def test_evaluate_matches_cli_eval(ds, rt, cli_eval):
    ev = rt.evaluate(SPLIT, HEURISTIC)
    cli = json.loads((cli_eval / "eval.json").read_text())
    assert set(ev) == {"meta", "scores", "paired_vs_base", "paired_vs_base_rule", "claims",
                       "trigger_rates", "path_change_vs_base", "diagnosis_base", "diagnosis_variant"}
    assert ev["meta"]["variant"] == HEURISTIC and ev["meta"]["data_hash"] == ds.data_hash
    assert ev["scores"]["variant"]["meta"]["method"] == f"raco-{HEURISTIC}"
    assert ev["scores"]["variant"]["meta"]["association"] == "claim"
    assert ev["scores"]["variant_rule"]["meta"]["association"] == "rule"
    for k in ("base", "variant", "variant_rule"):
        assert_same_scores(ev["scores"][k], cli["scores"][k])
    for k in ("paired_vs_base", "paired_vs_base_rule", "claims", "trigger_rates",
              "path_change_vs_base", "diagnosis_base", "diagnosis_variant"):
        assert ev[k] == cli[k], k
    assert ev["trigger_rates"]["episodes"] == len(ds.episodes(SPLIT))
    # evaluate = run + score: the runs carry RACO's claimed object and the action-step ends.
    runs = rt.run(SPLIT, HEURISTIC)
    assert sum(r["predicted_object_id"] is not None for r in runs) == ev["claims"]["named"] > 0
    entries = {r["episode_id"]: {"trajectory": r["trajectory"], "action_ends": r["action_ends"],
                                 "predicted_object_id": r["predicted_object_id"]} for r in runs}
    mine = ds.score(SPLIT, entries, method=f"raco-{HEURISTIC}")
    assert_same_scores(mine, ev["scores"]["variant"])
    mine_rule = ds.score(SPLIT, entries, method=f"raco-{HEURISTIC}", association="rule")
    assert_same_scores(mine_rule, ev["scores"]["variant_rule"])


def test_replay_backbone_reproduces_the_recorded_run(ds, rt, cli_eval):
    replay = raco_py.Runtime(ds, backbone=f"replay:{cli_eval / 'backbone.jsonl'}")
    assert replay.backbone.startswith("replay (")
    assert replay.run(SPLIT, HEURISTIC) == rt.run(SPLIT, HEURISTIC)


def test_runs_are_deterministic_across_calls_and_threads(ds, rt):
    a = rt.run(SPLIT, HEURISTIC)
    assert rt.run(SPLIT, HEURISTIC) == a
    one = raco_py.Runtime(ds, threads=1)
    assert one.run(SPLIT, HEURISTIC) == a
    assert raco_py.Runtime(ds, threads=3).run(SPLIT, HEURISTIC) == a
    other_seed = raco_py.Runtime(ds, sim_seed=1)
    assert other_seed.backbone == "simulated-hett (seed 1)"
    assert other_seed.run(SPLIT, "base") != rt.run(SPLIT, "base")


def test_perturbation_changes_only_the_runtime_map(ds, rt):
    p = raco_py.Runtime(ds, perturb="delete=0.5", perturb_seed=3)
    m = ds.maps[0]
    assert len(p.scene(m, runtime=True)) < len(p.scene(m)) == len(rt.scene(m))
    base = rt.run(SPLIT, "base")
    pb = p.run(SPLIT, "base")
    # The backbone sees the clean world: its coarse goals are unchanged.
    assert [x["g0"] for x in pb] == [x["g0"] for x in base]
    assert p.run(SPLIT, HEURISTIC) != rt.run(SPLIT, HEURISTIC)


def test_scene_info(ds, rt):
    m = ds.maps[0]
    s = rt.scene(m)
    n = len(s)
    assert s.map_name == m and n > 0 and s.flight_z > 40.0
    assert s.ids.dtype == np.int64 and s.ids.shape == (n,) and np.all(np.diff(s.ids) > 0)
    assert s.positions.shape == (n, 3) and s.dimensions.shape == (n, 3)
    assert s.references.shape == (n, 2) and s.positions.dtype == np.float64
    assert s.appearance.shape == (n, 32) and s.appearance.dtype == np.float32
    assert set(s.categories) <= {"Building", "Car", "Ground", "Parking"} and len(s.names) == n
    objs = s.objects()
    assert [o["id"] for o in objs] == s.ids.tolist()
    assert s.index_of(int(s.ids[3])) == 3 and s.index_of(-12345) is None
    for o in objs:
        assert (o["footprint"] is None) == (o["category"] == "Car")
    assert "objects" in repr(s)
    with pytest.raises(raco_py.InputError, match="not in the dataset"):
        rt.scene("atlantis_block_1")


def test_runtime_on_real_layout_without_appearance():
    d = raco_py.Dataset.load(FIXTURES / "citynav_clean")
    r = raco_py.Runtime(d)
    assert r.image_dim == 0 and r.scene(d.maps[0]).appearance is None
    runs = r.run("val_seen", HEURISTIC)
    assert len(runs) == 4
    assert len(r.schema()["features"]["selector"]) == 21


# ---------------------------------------------------------------------------------------------
# Feature tables


ARRAYS_F32 = ("pre_gate", "pre_ranker", "boundary_gate", "terminal", "selector_tokens", "ne")
ARRAYS_I64 = ("selector_mask", "selector_target", "s0", "c0", "teacher_class", "y_boundary",
              "ranker_group", "ranker_class", "terminal_group", "terminal_outcome")


def check_tables(t: dict, schema: dict, n: int) -> None:
    for k in ARRAYS_F32:
        assert t[k].dtype == np.float32 and t[k].flags.c_contiguous, k
    for k in ARRAYS_I64:
        assert t[k].dtype == np.int64, k
    assert len(t["episode_ids"]) == n
    for name in ("pre_gate", "pre_ranker", "boundary_gate", "terminal"):
        assert t[name].ndim == 2 and t[name].shape[1] == len(schema["features"][name]), name
    assert t["pre_gate"].shape[0] == t["boundary_gate"].shape[0] == n
    assert t["selector_tokens"].shape == (n, 32, len(schema["features"]["selector"]))
    assert t["selector_mask"].shape == (n, 32)
    assert t["pre_ranker"].shape[0] == t["ranker_group"].shape[0] == t["ranker_class"].shape[0]
    assert t["pre_ranker"].shape[0] == int(t["selector_mask"].sum())
    assert t["terminal"].shape[0] == t["terminal_group"].shape[0] == t["terminal_outcome"].shape[0]
    for k in ("ne", "s0", "c0", "teacher_class", "y_boundary", "selector_target"):
        assert t[k].shape == (n,), k
    # schema() also lists the confirmation verifier's rows, which come from confirm_table().
    tables = {k: v for k, v in schema["features"].items() if k != "confirm"}
    hashes = {k: v for k, v in schema["schema_hash"].items() if k != "confirm"}
    assert t["features"] == tables and t["schema_hash"] == hashes
    # Labels are consistent with each other.
    assert np.array_equal(t["s0"], (t["ne"] <= 20.0).astype(np.int64))
    assert np.array_equal(t["y_boundary"], (t["ne"] > 25.0).astype(np.int64))
    assert set(np.unique(t["teacher_class"])) <= {0, 1, 2}


def compare_with_cli(t: dict, out: Path) -> None:
    meta = json.loads((out / "tables.json").read_text())
    assert meta["episode_ids"] == t["episode_ids"]
    for name, m in meta["tables"].items():
        assert m["features"] == t["features"][name] and m["schema_hash"] == t["schema_hash"][name]
    for k in ARRAYS_F32 + ARRAYS_I64:
        cli = np.load(out / f"{k}.npy")
        assert cli.dtype == t[k].dtype and cli.shape == t[k].shape, k
        assert np.array_equal(cli, t[k]), k
        assert cli.tobytes() == t[k].tobytes(), k


def test_feature_tables_match_cli_features(ds, rt, raco_cli, tmp_path):
    t = rt.feature_tables(SPLIT)
    check_tables(t, rt.schema(), len(ds.episodes(SPLIT)))
    assert t["meta"]["split"] == SPLIT and t["meta"]["shadow_models"] == []
    assert t["meta"]["data_hash"] == ds.data_hash
    run_cli(raco_cli, "features", "--embedded-scale", SCALE, "--split", SPLIT, "--no-bundle",
            "--out", tmp_path)
    compare_with_cli(t, tmp_path)
    assert rt.feature_tables(SPLIT)["pre_ranker"].tobytes() == t["pre_ranker"].tobytes()


def test_feature_tables_default_split_is_train_seen(ds, rt):
    t = rt.feature_tables()
    assert t["meta"]["split"] == "train_seen"
    assert len(t["episode_ids"]) == len(ds.episodes("train_seen"))


def test_bundle_full_variant_and_shadow_features(ds, bundle_rt, raco_cli, tmp_path):
    assert bundle_rt.models and bundle_rt.bundle_provenance is not None
    full = bundle_rt.run(SPLIT, "full")
    assert len(full) == len(ds.episodes(SPLIT))
    ev = bundle_rt.evaluate(SPLIT, "full", bootstrap=100)
    assert ev["meta"]["bundle_provenance"] == bundle_rt.bundle_provenance
    assert 0.0 <= ev["scores"]["variant"]["aggregate"]["SR"]["mean"] <= 1.0
    t = bundle_rt.feature_tables(SPLIT)
    check_tables(t, bundle_rt.schema(), len(ds.episodes(SPLIT)))
    run_cli(raco_cli, "features", "--embedded-scale", SCALE, "--split", SPLIT, "--bundle", BUNDLE,
            "--out", tmp_path)
    compare_with_cli(t, tmp_path)


# ---------------------------------------------------------------------------------------------
# Python backbones


EPISODE_KEYS = {"key", "map_name", "instruction", "start_xyz", "start_yaw_rad"}
STATE_KEYS = {
    "position",
    "yaw_rad",
    "handoff",
    "handoff_yaw_rad",
    "coarse_goal",
    "step",
    "actions_left",
    "trajectory",
}


class Recording(StraightToGoal):
    """Records what the runtime passes; Stage 2 steps 20 m ahead once, then stops."""

    name = "recording"

    def __init__(self, goals):
        super().__init__(goals)
        self.episode_keys: set[frozenset] = set()
        self.states: list[dict] = []
        self.order: list[str] = []

    def coarse_goal(self, episode, scene):
        self.episode_keys.add(frozenset(episode))
        self.order.append(episode["key"])
        assert isinstance(scene, raco_py.SceneInfo) and scene.map_name == episode["map_name"]
        return np.array(super().coarse_goal(episode, scene)["coarse_goal"][:2])  # a bare point

    def stage2_action(self, episode, state):
        self.episode_keys.add(frozenset(episode))
        self.states.append(state)
        if state["step"] > 0:
            return None
        x, y, _ = state["position"]
        return [x + 20.0 * math.cos(state["yaw_rad"]), y + 20.0 * math.sin(state["yaw_rad"])]


def test_python_backbone_drives_the_executor(ds):
    eps = ds.episodes(SPLIT)
    goals = {e["key"]: e["target_xyz"][:2] for e in eps}
    b = StraightToGoal(goals)
    r = raco_py.Runtime(ds, backbone=b)
    assert r.backbone == "python (straight-to-goal)" and r.backbone_object is b
    runs = r.run(SPLIT, "base")
    assert b.calls["coarse_goal"] == len(eps)
    assert b.calls["stage2_action"] == sum(x["actions_used"] < 20 for x in runs) > 0
    for x in runs:
        assert x["g0"][:2] == goals[x["key"]]
        assert xy_dist(x["trajectory"][-1], goals[x["key"]]) <= TOLERANCE_M + 1e-9
    # Flying to the target: every episode succeeds.
    res = ds.score(SPLIT, {x["episode_id"]: {"trajectory": x["trajectory"]} for x in runs})
    assert res["aggregate"]["SR"]["mean"] == 1.0
    # Serial and deterministic.
    assert r.run(SPLIT, "base") == runs
    ev = r.evaluate(SPLIT, HEURISTIC, bootstrap=50)
    assert ev["meta"]["backbone"] == "python (straight-to-goal)"


def test_python_backbone_sees_only_runtime_fields_and_moves_in_stage2(ds):
    eps = ds.episodes(SPLIT)
    b = Recording({e["key"]: e["target_xyz"][:2] for e in eps})
    runs = raco_py.Runtime(ds, backbone=b).run(SPLIT, "base")
    assert b.episode_keys == {frozenset(EPISODE_KEYS)}  # no ground truth crosses
    assert b.order == [e["key"] for e in eps]  # one at a time, in episode order
    assert b.states and all(set(s) == STATE_KEYS for s in b.states)
    s0 = b.states[0]
    assert s0["step"] == 0 and s0["trajectory"].shape[1] == 3 and s0["trajectory"].dtype == np.float64
    assert s0["position"][:2] == s0["handoff"] and 0 < s0["actions_left"] < 20
    moved = [x for x in runs if len(x["stage_boundaries"]) >= 2 and x["actions_used"] < 20]
    assert moved
    for x in moved:
        h = x["handoff"]
        assert 15.0 - 1e-9 <= xy_dist(x["trajectory"][-1], h) <= 20.0 + 1e-9


def test_python_backbone_runs_from_two_threads_stay_serial(ds):
    eps = ds.episodes(SPLIT)
    b = Recording({e["key"]: e["target_xyz"][:2] for e in eps})
    r = raco_py.Runtime(ds, backbone=b)
    ref = r.run(SPLIT, "base")
    b.order.clear()
    results = [None, None]

    def go(i):
        results[i] = r.run(SPLIT, "base")

    threads = [threading.Thread(target=go, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert results == [ref, ref]
    keys = [e["key"] for e in eps]
    assert b.order == keys + keys  # one whole run after the other, never interleaved


def test_python_backbone_object_scores_and_text_feature(ds):
    eps = ds.episodes(SPLIT)

    class WithText(StraightToGoal):
        def text_feature(self, episode):
            return [1.0] * 32

    goals = {e["key"]: e["target_xyz"][:2] for e in eps}
    scores = {e["key"]: [(e["object_id"], 0.9)] for e in eps}
    runs = raco_py.Runtime(ds, backbone=WithText(goals, scores)).run(SPLIT, HEURISTIC)
    assert len(runs) == len(eps)

    class BadText(StraightToGoal):
        def text_feature(self, episode):
            return [1.0, 2.0]

    with pytest.raises(raco_py.RacoError, match="text_feature returned 2 values.*have 32"):
        raco_py.Runtime(ds, backbone=BadText(goals)).run(SPLIT, "base")


class BatchedRecording(Recording):
    """Recording with the batch methods: each loops over the single-episode method, so the runs
    must equal Recording's; it keeps the batch sizes it was called with."""

    def __init__(self, goals):
        super().__init__(goals)
        self.batch_sizes = {"coarse_goal_batch": [], "stage2_action_batch": []}

    def coarse_goal_batch(self, episodes, scenes):
        self.batch_sizes["coarse_goal_batch"].append(len(episodes))
        return [self.coarse_goal(e, s) for e, s in zip(episodes, scenes)]

    def stage2_action_batch(self, episodes, states):
        self.batch_sizes["stage2_action_batch"].append(len(episodes))
        return [self.stage2_action(e, s) for e, s in zip(episodes, states)]


def test_python_backbone_batch_methods_give_the_same_runs_in_fewer_calls(ds):
    eps = ds.episodes(SPLIT)
    goals = {e["key"]: e["target_xyz"][:2] for e in eps}
    for variant in ("base", HEURISTIC):
        one = raco_py.Runtime(ds, backbone=Recording(goals)).run(SPLIT, variant)
        b = BatchedRecording(goals)
        batched = raco_py.Runtime(ds, backbone=b).run(SPLIT, variant)
        assert batched == one
        cg, s2 = b.batch_sizes["coarse_goal_batch"], b.batch_sizes["stage2_action_batch"]
        assert sum(cg) == len(eps) and 1 < max(cg) <= 32  # a batch's coarse goals in one call
        assert sum(s2) == len(b.states) and max(s2) > 1 and len(s2) < len(b.states)
    assert b.episode_keys == {frozenset(EPISODE_KEYS)}  # the batch path passes the same fields
    assert all(set(st) == STATE_KEYS for st in b.states)

    class OnlyStage2(Recording):
        def stage2_action_batch(self, episodes, states):
            return [self.stage2_action(e, s) for e, s in zip(episodes, states)]

    # Only one batch method: the other is called per episode, in lock-step order; same runs.
    assert raco_py.Runtime(ds, backbone=OnlyStage2(goals)).run(SPLIT, HEURISTIC) == one
    # batch_size sets the episodes per call (default 32), and the runs stay the same.
    for size in (5, 100):
        b = BatchedRecording(goals)
        b.batch_size = size
        assert raco_py.Runtime(ds, backbone=b).run(SPLIT, HEURISTIC) == one
        cg = b.batch_sizes["coarse_goal_batch"]
        assert max(cg) == min(size, len(eps)) and sum(cg) == len(eps)


def test_python_backbone_batch_errors_name_the_method(ds):
    goals = {e["key"]: e["target_xyz"][:2] for e in ds.episodes(SPLIT)}

    class Short(StraightToGoal):
        def coarse_goal_batch(self, episodes, scenes):
            return [self.coarse_goal(e, s) for e, s in zip(episodes, scenes)][:-1]

    with pytest.raises(raco_py.RacoError, match=r"coarse_goal_batch: returned \d+ results for \d+ inputs"):
        raco_py.Runtime(ds, backbone=Short(goals)).run(SPLIT, "base")

    class NotAList(StraightToGoal):
        def stage2_action_batch(self, episodes, states):
            return 3

    with pytest.raises(raco_py.RacoError, match="stage2_action_batch: expected a list with one result per input"):
        raco_py.Runtime(ds, backbone=NotAList(goals)).run(SPLIT, "base")

    class BadItem(StraightToGoal):
        def coarse_goal_batch(self, episodes, scenes):
            out = [self.coarse_goal(e, s) for e, s in zip(episodes, scenes)]
            out[3] = [float("nan"), 0.0]
            return out

    with pytest.raises(
        raco_py.RacoError, match=r"coarse_goal_batch\[3\] \(episode .+\): coarse_goal: expected 2 or 3 finite numbers"
    ):
        raco_py.Runtime(ds, backbone=BadItem(goals)).run(SPLIT, "base")

    class BadSize(StraightToGoal):
        batch_size = 0

        def coarse_goal_batch(self, episodes, scenes):
            return [self.coarse_goal(e, s) for e, s in zip(episodes, scenes)]

    with pytest.raises(raco_py.InputError, match="`batch_size` must be a whole number of at least 1"):
        raco_py.Runtime(ds, backbone=BadSize(goals))

    class Raises(StraightToGoal):
        def stage2_action_batch(self, episodes, states):
            raise RuntimeError("the GPU fell over")

    with pytest.raises(raco_py.RacoError, match="backbone straight-to-goal: RuntimeError: the GPU fell over") as ei:
        raco_py.Runtime(ds, backbone=Raises(goals)).run(SPLIT, "base")
    assert isinstance(ei.value.__cause__, RuntimeError)


def test_python_backbone_exception_is_raco_error(ds):
    r = raco_py.Runtime(ds, backbone=Failing("the policy fell over"))
    with pytest.raises(raco_py.RacoError, match="backbone failing: ValueError: the policy fell over") as ei:
        r.run(SPLIT, "base")
    assert isinstance(ei.value.__cause__, ValueError)
    assert str(ei.value.__cause__) == "the policy fell over"
    with pytest.raises(raco_py.RacoError, match="the policy fell over"):
        r.feature_tables(SPLIT)

    class BadGoal(StraightToGoal):
        def coarse_goal(self, episode, scene):
            return {"coarse_goal": [1.0, float("inf")]}

    with pytest.raises(raco_py.RacoError, match="coarse_goal: expected 2 or 3 finite numbers"):
        raco_py.Runtime(ds, backbone=BadGoal({})).run(SPLIT, "base")

    class Interrupt(StraightToGoal):
        def stage2_action(self, episode, state):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        raco_py.Runtime(ds, backbone=Interrupt({})).run(SPLIT, "base")


def test_backbone_protocol_is_runtime_checkable():
    assert isinstance(StraightToGoal({}), raco_py.Backbone)
    assert not isinstance(object(), raco_py.Backbone)


# ---------------------------------------------------------------------------------------------
# The GIL


def max_main_thread_gap(work) -> tuple[float, float]:
    """Runs `work` on a thread; returns (its duration, the longest pause of this thread)."""
    done = threading.Event()
    spans = {}

    def target():
        t0 = time.perf_counter()
        work()
        spans["work"] = time.perf_counter() - t0
        done.set()

    th = threading.Thread(target=target)
    last = time.perf_counter()
    gap = 0.0
    th.start()
    while not done.is_set():
        now = time.perf_counter()
        gap = max(gap, now - last)
        last = now
        time.sleep(0.0005)
    th.join()
    return spans["work"], gap


def test_gil_is_released_around_parallel_work():
    big = raco_py.Dataset.embedded(seed=0, scale=0.1)
    rt_big = raco_py.Runtime(big, bundle=str(REPO / "models" / "embedded"))
    teacher = big.teacher_trajectories("train_seen")
    # Only the conversions of inputs and results hold the GIL; the work itself does not. The
    # run is `full` (the models' work), not `base`: base got fast enough that converting its
    # 2,188 runs to Python (0.1-0.25 s, GIL held, as it must be) came near half its duration.
    for work in (lambda: raco_py.Dataset.embedded(seed=2, scale=0.1),
                 lambda: rt_big.run("train_seen", "full"),
                 lambda: rt_big.feature_tables("train_seen"),
                 lambda: big.score("train_seen", teacher, bootstrap=10000)):
        duration, gap = max_main_thread_gap(work)
        assert duration > 0.05
        assert gap < 0.5 * duration, (duration, gap)


def test_a_partial_bundle_runs_only_the_variants_whose_models_it_has(ds, tmp_path):
    """No variant is flown with one of its modules silently missing: a bundle without the
    terminal scorer runs pre-only and pre+boundary, and refuses full, naming what is missing."""
    import shutil

    partial = tmp_path / "partial"
    shutil.copytree(BUNDLE, partial)
    manifest = json.loads((partial / "manifest.json").read_text())
    del manifest["models"]["terminal"]
    (partial / "terminal.onnx").unlink()
    (partial / "manifest.json").write_text(json.dumps(manifest))
    rt = raco_py.Runtime(ds, bundle=str(partial))
    assert "terminal" not in rt.models
    assert len(rt.run(SPLIT, "pre+boundary")) == len(ds.episodes(SPLIT))
    with pytest.raises(raco_py.InputError, match="variant full acts on the models terminal"):
        rt.run(SPLIT, "full")
    with pytest.raises(raco_py.InputError, match="partial bundle"):
        rt.evaluate(SPLIT, "scale-adaptive")


# --- sim_params: the simulated backbone's parameter file -------------------------------------

SIM_PARAMS = REPO / "crates" / "raco-runtime" / "data" / "sim_hett_camera.toml"  # the compiled-in default


def _changed_sim_params(tmp_path: Path, old: str, new: str) -> Path:
    text = SIM_PARAMS.read_text()
    assert text.count(old) == 1
    f = tmp_path / "changed.toml"
    f.write_text(text.replace(old, new))
    return f


def test_sim_params_sets_the_backbone_identity_and_runs(ds, tmp_path):
    default = raco_py.Runtime(ds).backbone_identity
    assert default["sha256"] == hashlib.sha256(SIM_PARAMS.read_bytes()).hexdigest()
    same = tmp_path / "same.toml"
    same.write_bytes(SIM_PARAMS.read_bytes())
    assert raco_py.Runtime(ds, sim_params=same).backbone_identity == default
    f = _changed_sim_params(tmp_path, "value = [18.0, 40.0]", "value = [10.0, 30.0]")
    rt = raco_py.Runtime(ds, sim_params=f)
    assert rt.backbone_identity["sha256"] == hashlib.sha256(f.read_bytes()).hexdigest() != default["sha256"]
    # Another simulator flies other Stage-2 stops: the base runs differ somewhere.
    a = [r["trajectory"][-1] for r in raco_py.Runtime(ds).run(SPLIT, "base")]
    b = [r["trajectory"][-1] for r in rt.run(SPLIT, "base")]
    assert len(a) == len(b) and a != b


def test_sim_params_binds_the_bundle(ds, tmp_path):
    """models/embedded was trained for the committed file: the same bytes under another name
    pass the backbone check, a changed file is refused unless allow_backbone_mismatch."""
    same = tmp_path / "same.toml"
    same.write_bytes(SIM_PARAMS.read_bytes())
    raco_py.Runtime(ds, bundle=BUNDLE, sim_params=same)
    f = _changed_sim_params(tmp_path, "value = [18.0, 40.0]", "value = [10.0, 30.0]")
    with pytest.raises(ValueError, match="backbone"):
        raco_py.Runtime(ds, bundle=BUNDLE, sim_params=f)
    rt = raco_py.Runtime(ds, bundle=BUNDLE, sim_params=f, allow_backbone_mismatch=True)
    assert rt.backbone_mismatch is not None


def test_sim_params_refusals_name_the_problem(ds, tmp_path):
    f = _changed_sim_params(tmp_path, "value = [0.6051, 0.4428]", "value = [1.6051, 0.4428]")
    with pytest.raises(ValueError, match="p_close_stop.*not a probability"):
        raco_py.Runtime(ds, sim_params=f)
    with pytest.raises(ValueError, match="cannot read"):
        raco_py.Runtime(ds, sim_params=tmp_path / "missing.toml")
    with pytest.raises(ValueError, match="sim_params"):
        raco_py.Runtime(ds, backbone="replay:whatever.jsonl", sim_params=SIM_PARAMS)
