"""The per-episode Python API: ``raco_py.to_pandas`` / ``to_arrow``, ``Runtime.evaluate(...,
return_runs=True)``, ``Dataset.score`` on ``Runtime.run()`` output, and the metric key scheme.

pandas and pyarrow come from python/requirements-test.txt; raco_py must not import them itself.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

try:
    import raco_py
    from raco_py.frames import METRIC_KEYS, METRIC_UNITS
except ImportError as exc:  # pragma: no cover - depends on the environment
    if os.environ.get("RACO_PY_REQUIRED"):
        raise
    pytest.skip(f"raco_py is not importable ({exc})", allow_module_level=True)

pd = pytest.importorskip("pandas")
pa = pytest.importorskip("pyarrow")

SCALE = 0.03
SPLIT = "val_seen"
BOOT = 50


@pytest.fixture(scope="module")
def ds():
    return raco_py.Dataset.embedded(seed=0, scale=SCALE)


@pytest.fixture(scope="module")
def rt(ds):
    return raco_py.Runtime(ds)


@pytest.fixture(scope="module")
def runs(rt):
    return rt.run(SPLIT, "nearest-type")


@pytest.fixture(scope="module")
def ev(rt):
    return rt.evaluate(SPLIT, "nearest-type", bootstrap=BOOT, return_runs=True)


@pytest.fixture(scope="module")
def teacher_score(ds):
    return ds.score(SPLIT, ds.teacher_trajectories(SPLIT), method="teacher", bootstrap=BOOT)


def plain(x):
    """A numpy scalar or array as the Python value it holds."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def same(a, b) -> bool:
    """A frame cell equals the dict's value (pandas' NA for None; lists element by element;
    a boolean only equals a boolean)."""
    a, b = plain(a), plain(b)
    if a is None or b is None or a is pd.NA or b is pd.NA:
        return (a is None or a is pd.NA) and (b is None or b is pd.NA)
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (
            isinstance(a, (list, tuple))
            and isinstance(b, (list, tuple))
            and len(a) == len(b)
            and all(same(x, y) for x, y in zip(a, b))
        )
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    return a == b


def flat(record: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in record.items():
        if isinstance(v, dict):
            out.update(flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


# --- to_pandas / to_arrow of a score result -----------------------------------------------------


def test_score_frame_has_one_row_per_episode_with_the_records_values(teacher_score):
    eps = teacher_score["episodes"]
    df = raco_py.to_pandas(teacher_score)
    assert df.shape == (len(eps), len(eps[0]))
    assert list(df.columns) == ["episode_id"] + [k for k in eps[0] if k != "episode_id"]
    assert list(df["episode_id"]) == [e["episode_id"] for e in eps]
    for i, e in enumerate(eps):
        for k, v in e.items():
            assert same(df[k].iloc[i], v), (i, k, df[k].iloc[i], v)
    # Booleans stay booleans; metres stay floats.
    assert df["sr"].dtype == bool and df["ne_m"].dtype == "float64"
    assert df.attrs["aggregate"] == teacher_score["aggregate"]
    assert df.attrs["meta"] == teacher_score["meta"]


def test_score_table_has_one_row_per_episode_with_the_records_values(teacher_score):
    eps = teacher_score["episodes"]
    t = raco_py.to_arrow(teacher_score)
    assert t.num_rows == len(eps) and t.column_names == ["episode_id"] + [k for k in eps[0] if k != "episode_id"]
    assert t.to_pylist() == eps
    assert t.schema.field("sr").type == pa.bool_()
    assert t.schema.field("final_xyz").type == pa.list_(pa.float64())
    md = t.schema.metadata
    assert json.loads(md[b"raco_py.aggregate"]) == teacher_score["aggregate"]
    assert json.loads(md[b"raco_py.meta"]) == teacher_score["meta"]


def test_metric_keys_name_each_aggregate_metric_in_the_episode_records(teacher_score):
    agg, eps = teacher_score["aggregate"], teacher_score["episodes"]
    assert set(METRIC_KEYS) == set(agg)
    df = raco_py.to_pandas(teacher_score)
    for name, key in METRIC_KEYS.items():
        # The aggregate's mean is the plain mean of the per-episode column (a fraction for a
        # rate: 0/1 booleans averaged, never ×100).
        assert float(df[key].astype(float).mean()) == pytest.approx(agg[name]["mean"], abs=1e-12), name
        if METRIC_UNITS[name] == "fraction":
            assert 0.0 <= agg[name]["mean"] <= 1.0
    assert METRIC_UNITS["NE"] == "m" and {METRIC_UNITS[m] for m in METRIC_KEYS if m != "NE"} == {"fraction"}
    # Each per_type entry uses the aggregate names too.
    for entry in teacher_score["per_type"].values():
        assert set(entry["means"]) == set(agg)
    assert all(set(METRIC_KEYS.values()) <= set(e) for e in eps)


def test_evaluate_rates_and_deltas_are_fractions_under_the_aggregate_names(ev):
    base, var = ev["scores"]["base"]["aggregate"], ev["scores"]["variant"]["aggregate"]
    assert set(ev["paired_vs_base"]) == set(METRIC_KEYS)
    for name, d in ev["paired_vs_base"].items():
        assert d["a"] == pytest.approx(base[name]["mean"]) and d["b"] == pytest.approx(var[name]["mean"])
        assert d["delta"] == pytest.approx(d["b"] - d["a"])
    rates = {k: v for k, v in ev["trigger_rates"].items() if k != "episodes"}
    assert rates and all(0.0 <= v <= 1.0 for v in rates.values())
    assert any(0.0 < v < 1.0 for v in rates.values())


def test_nulls_stay_nulls(ds):
    # assoc_object_id / assoc_distance_m are None where the candidate pool is empty; set one.
    teacher = ds.teacher_trajectories(SPLIT)
    ids = list(teacher)
    r = ds.score(SPLIT, {ids[0]: teacher[ids[0]], ids[1]: teacher[ids[1]]}, allow_missing=True, bootstrap=10)
    r["episodes"][0]["assoc_object_id"] = None  # as a result with no pool gives
    r["episodes"][0]["assoc_distance_m"] = None
    df = raco_py.to_pandas(r)
    assert str(df["assoc_object_id"].dtype) == "Int64" and df["assoc_object_id"].iloc[0] is pd.NA
    assert df["assoc_object_id"].iloc[1] == r["episodes"][1]["assoc_object_id"]
    assert str(df["assoc_distance_m"].dtype) == "Float64"
    t = raco_py.to_arrow(r)
    assert t.column("assoc_object_id").to_pylist() == [None, r["episodes"][1]["assoc_object_id"]]
    assert t.schema.field("assoc_object_id").type == pa.int64()


# --- evaluate results and run() lists -----------------------------------------------------------


def test_evaluate_frame_has_one_row_per_episode_and_a_column_per_score_field(ev):
    scores = ev["scores"]
    n = len(scores["base"]["episodes"])
    df = raco_py.to_pandas(ev)
    t = raco_py.to_arrow(ev)
    assert len(df) == n == t.num_rows
    assert list(df.columns) == t.column_names
    assert df.columns[0] == "episode_id"
    assert list(df["episode_id"]) == [e["episode_id"] for e in scores["variant"]["episodes"]]
    for name in ("base", "variant", "variant_rule"):
        for i, e in enumerate(scores[name]["episodes"]):
            for k, v in e.items():
                if k != "episode_id":
                    assert same(t.column(f"{name}.{k}")[i].as_py(), v), (name, i, k)
        assert float(df[f"{name}.sr"].mean()) == pytest.approx(scores[name]["aggregate"]["SR"]["mean"])
    for name in ("base", "variant"):
        for i, r in enumerate(ev["runs"][name]):
            for k, v in flat(r).items():
                if k != "episode_id":
                    assert same(t.column(f"{name}.run.{k}")[i].as_py(), v), (name, i, k)
    assert df.attrs["aggregate"] == {k: s["aggregate"] for k, s in scores.items()}
    assert json.loads(t.schema.metadata[b"raco_py.meta"]) == ev["meta"]
    # Without runs: only the score columns.
    no_runs = {k: v for k, v in ev.items() if k != "runs"}
    assert not any(".run." in c for c in raco_py.to_pandas(no_runs).columns)


def test_run_list_frame_flattens_decisions_and_keeps_trajectories(runs):
    df = raco_py.to_pandas(runs)
    t = raco_py.to_arrow(runs)
    assert len(df) == len(runs) == t.num_rows
    rows = [flat(r) for r in runs]
    assert list(df.columns) == ["episode_id"] + [k for k in rows[0] if k != "episode_id"] == t.column_names
    assert {"pre.triggered", "boundary.fired", "terminal.applied", "trajectory"} <= set(df.columns)
    assert "pre" not in df.columns
    assert t.to_pylist() == rows
    for i, row in enumerate(rows):
        assert same(df["trajectory"].iloc[i], row["trajectory"])
        assert same(df["pre.rho"].iloc[i], row["pre.rho"])
    assert t.schema.field("trajectory").type == pa.list_(pa.list_(pa.float64()))


def test_frames_refuse_what_is_not_a_result():
    with pytest.raises(TypeError, match="expected a Dataset.score or Runtime.evaluate result"):
        raco_py.to_pandas({"aggregate": {}})
    with pytest.raises(TypeError, match="got int"):
        raco_py.to_arrow(3)
    with pytest.raises(TypeError, match=r"runs\[1\]: expected a dict, got str"):
        raco_py.to_pandas([{"episode_id": "a"}, "b"])


def test_evaluate_frames_refuse_scores_of_different_episodes(ev):
    broken = dict(ev, scores=dict(ev["scores"], base=dict(ev["scores"]["base"])))
    broken["scores"]["base"]["episodes"] = list(reversed(ev["scores"]["base"]["episodes"]))
    with pytest.raises(ValueError, match="not those of"):
        raco_py.to_arrow(broken)


# --- optional dependencies ----------------------------------------------------------------------


def test_importing_raco_py_imports_neither_pandas_nor_pyarrow():
    code = (
        "import sys, raco_py; "
        "ds = raco_py.Dataset.embedded(scale=0.03); "
        "print(sorted(m for m in ('pandas', 'pyarrow') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    # The check can fail: calling to_pandas does import pandas.
    code2 = code.replace("print(", "raco_py.to_pandas([{'a': 1}]); print(")
    out2 = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True, check=True)
    assert "'pandas'" in out2.stdout


@pytest.mark.parametrize("func, module", [("to_pandas", "pandas"), ("to_arrow", "pyarrow")])
def test_a_missing_optional_package_is_one_clear_import_error(monkeypatch, teacher_score, func, module):
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ImportError) as info:
        getattr(raco_py, func)(teacher_score)
    msg = str(info.value)
    assert "\n" not in msg and f"pip install {module}" in msg and f"raco_py.{func}" in msg


# --- evaluate(return_runs=True) and score(run() output) -----------------------------------------


def test_evaluate_return_runs_equals_run(rt, ev, runs):
    assert ev["runs"]["variant"] == runs
    assert ev["runs"]["base"] == rt.run(SPLIT, "base")
    plain = rt.evaluate(SPLIT, "nearest-type", bootstrap=BOOT)
    assert "runs" not in plain
    assert plain == {k: v for k, v in ev.items() if k != "runs"}


def test_score_of_run_output_equals_evaluate_and_the_dict_form(ds, ev, runs):
    a = ds.score(SPLIT, runs, method="raco-nearest-type", bootstrap=BOOT)
    as_dict = {
        r["episode_id"]: {k: r[k] for k in ("trajectory", "predicted_object_id", "stage_boundaries", "action_ends")}
        for r in runs
    }
    b = ds.score(SPLIT, as_dict, method="raco-nearest-type", bootstrap=BOOT)
    assert a["episodes"] == b["episodes"] and a["aggregate"] == b["aggregate"]
    assert a["per_type"] == b["per_type"]
    assert a["meta"]["trajectories"] == "python list" and b["meta"]["trajectories"] == "python dict"
    # The same numbers as evaluate's score of those runs.
    v = ev["scores"]["variant"]
    assert a["episodes"] == v["episodes"] and a["aggregate"] == v["aggregate"]
    # The runs name objects, so the claims (predicted_object_id) reached the scorer.
    assert any(r["predicted_object_id"] is not None for r in runs)
    assert any(e["assoc_source"] != "rule" for e in a["episodes"])


def test_score_list_form_reads_the_stop_camera_and_tuple_ids(ds):
    teacher = ds.teacher_trajectories(SPLIT)
    as_list = [dict(entry, episode_id=k) for k, entry in teacher.items()]
    a = ds.score(SPLIT, as_list, bootstrap=BOOT)
    b = ds.score(SPLIT, teacher, bootstrap=BOOT)
    assert a["episodes"] == b["episodes"]
    # Without the stop camera, Visible changes for some episode: the list form read it.
    bare = [{"episode_id": k, "trajectory": e["trajectory"]} for k, e in teacher.items()]
    c = ds.score(SPLIT, bare, bootstrap=BOOT)
    assert [e["visible"] for e in c["episodes"]] != [e["visible"] for e in a["episodes"]]
    ep = ds.episodes(SPLIT)[0]
    tup = (ep["map_name"], ep["object_id"], ep["desc_id"])
    one = ds.score(SPLIT, [{"episode_id": tup, "trajectory": [ep["start_xyz"], ep["target_xyz"]]}],
                   allow_missing=True, bootstrap=10)
    assert one["episodes"][0]["episode_id"] == ep["episode_id"] and one["episodes"][0]["sr"] is True


def test_score_list_form_errors_name_the_entry_and_field(ds, runs):
    good = [dict(r) for r in runs[:3]]
    k = good[1]["episode_id"]

    def score(entries):
        return ds.score(SPLIT, entries, allow_missing=True, bootstrap=10)

    cases = [
        ([good[0], 7], r"^trajectories\[1\]: expected a dict with `episode_id` and `trajectory` \(a Runtime.run\(\) entry\), got int$"),
        ([good[0], {"trajectory": [[0, 0, 0]]}], r"^trajectories\[1\]: missing field `episode_id`$"),
        ([good[0], dict(good[1], episode_id="nope")], r"^trajectories\[1\], field `episode_id`: not an episode tuple repr"),
        ([good[0], dict(good[1], episode_id=5)], r"^trajectories\[1\], field `episode_id`: .*expected an episode tuple repr"),
        ([good[0], {"episode_id": k}], "^" + re.escape(f"trajectories[1] (episode {k}): missing field `trajectory`") + "$"),
        ([good[0], dict(good[1], trajectroy=[])], r"^trajectories\[1\] \(episode .*\): unknown field `trajectroy` \(trajectory, .*, or a field of a Runtime.run\(\) dict\)$"),
        ([good[0], dict(good[1], trajectory=[[0, 0, float("nan")]])], r"^trajectories\[1\] \(episode .*\), field `trajectory\[0\]\[2\]`: coordinate is not a finite number$"),
        ([good[0], dict(good[1], predicted_object_id="x")], r"^trajectories\[1\] \(episode .*\), field `predicted_object_id`: expected an integer or None$"),
        ([good[0], dict(good[1], action_ends=[10_000])], r"^trajectories\[1\] \(episode .*\), field `action_ends\[0\]`"),
        ([good[0], dict(good[1], stop_camera_z="high")], r"^trajectories\[1\] \(episode .*\), field `stop_camera_z`: expected a finite number or None$"),
        ([good[0], good[1], dict(good[0])], r"^trajectories\[2\] \(episode .*\): duplicate trajectory for episode .* \(also trajectories\[0\]\)$"),
    ]
    for entries, pattern in cases:
        with pytest.raises(raco_py.InputError, match=pattern):
            score(entries)
    assert score(good)["meta"]["episodes_evaluated"] == 3
    with pytest.raises(raco_py.InputError, match="a list of Runtime.run"):
        ds.score(SPLIT, 42)
