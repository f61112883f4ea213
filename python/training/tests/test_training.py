"""raco_training: the sweeps on hand-made arrays (threshold edges), the schema hash against the
Rust runtime's, and one end-to-end fit whose bundle the runtime evaluates."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# The package from this source tree, installed or not (no conftest.py: tests/python has one,
# and test modules there import it as the top-level `conftest`).
TRAINING = Path(__file__).resolve().parents[1]
if str(TRAINING) not in sys.path:
    sys.path.insert(0, str(TRAINING))

from raco_training import bundle, sweeps  # noqa: E402
from raco_training.tables import REPO_ROOT, calibration_mask, clean  # noqa: E402


# --- schema hash -----------------------------------------------------------------------------


def test_schema_hash_matches_rust():
    # raco_runtime::bundle::schema_hash(&["f0", ..., "f5"]), also in the toy bundle's manifest.
    assert bundle.schema_hash([f"f{i}" for i in range(6)]) == "2cdfe3971099de7c"
    assert bundle.schema_hash(["t0", "t1", "t2"]) == "d1ef8967db58904e"
    assert bundle.schema_hash(["f0", "f1"]) != bundle.schema_hash(["f1", "f0"])


def test_manifest_round_trip(tmp_path):
    (tmp_path / "m.onnx").write_bytes(b"model")
    entry = bundle.model_entry(tmp_path, "m.onnx", "token_scorer", ["a", "b"], max_candidates=32)
    bundle.write_manifest(tmp_path, {"selector": entry}, {"pre_gate": 0.55}, {"seed": 17})
    doc = json.loads((tmp_path / "manifest.json").read_text())
    assert set(doc) == {"format", "models", "thresholds", "provenance"}
    assert doc["format"] == "raco-bundle/1"
    assert doc["models"]["selector"]["sha256"] == bundle.sha256_file(tmp_path / "m.onnx")
    assert doc["models"]["selector"]["max_candidates"] == 32
    with pytest.raises(ValueError):
        bundle.write_manifest(tmp_path, {}, {"pre_gate": "0.5"}, {})


# --- calibration part and cleaning -----------------------------------------------------------


def test_calibration_mask_is_seeded_and_order_free():
    ids = [f"('m', {i}, 0)" for i in range(2000)]
    m = calibration_mask(ids, 17)
    assert 0.17 < m.mean() < 0.23
    assert np.array_equal(calibration_mask(ids[::-1], 17), m[::-1])
    assert not np.array_equal(calibration_mask(ids, 18), m)


def test_clean_zeroes_invalid_values():
    x = clean(np.array([[1.5, np.nan, np.inf, -np.inf]]))
    assert x.dtype == np.float32
    assert x.tolist() == [[1.5, 0.0, 0.0, 0.0]]


# --- pre-stage -------------------------------------------------------------------------------


def test_pre_summary_argmax_ties_and_margin():
    # Episode 0: tie at the top → first row, margin 0. Episode 1: one anchor → margin = u1.
    # Episode 2: no anchors.
    u = np.array([0.3, 0.7, 0.7, 0.4])
    group = np.array([0, 0, 0, 1])
    d = np.array([10.0, 20.0, 30.0, 90.0])
    ok = np.array([False, True, False, True])
    s = sweeps.pre_episode_summary(u, group, 3, d, ok)
    assert s["has"].tolist() == [True, True, False]
    assert s["top_row"].tolist() == [1, 3, -1]
    assert s["u_top"][0] == 0.7 and s["u_margin"][0] == 0.0
    assert s["u_margin"][1] == 0.4
    assert s["d_top_m"][0] == 20.0 and s["ok_top"].tolist() == [True, True, False]


def _one_anchor_summary(u, d, ok):
    n = len(u)
    return sweeps.pre_episode_summary(np.array(u), np.arange(n), n, np.array(d), np.array(ok))


def test_pre_point_thresholds_are_inclusive_and_shift_capped():
    # Each episode sits exactly on one bound; the runtime's pre_accept uses >= and <= 80 m.
    s = _one_anchor_summary([0.5, 0.5, 0.5, 0.5, 0.4999], [80.0, 80.001, 10.0, 10.0, 10.0], [True] * 5)
    rho = np.array([0.55, 0.55, 0.55, 0.5499, 0.9])
    s0 = np.zeros(5, dtype=bool)
    p = sweeps.pre_stage_point(rho, s, s0, 0.55, 0.5, 0.5)
    # accepted: episode 0 (shift exactly 80 m) and 2; not 1 (80.001 m), 3 (ρ below), 4 (u below)
    assert p["accepted"] == 2 and p["proxy_rescues"] == 2 and p["proxy_hurts"] == 0


def test_pre_sweep_picks_the_no_harm_configuration():
    # e0, e1 fail and have a good a*; e2 succeeds but its a* is wrong (accepting it hurts);
    # e3 succeeds with a good a* (accepting it changes nothing).
    s = _one_anchor_summary([0.8, 0.6, 0.5, 0.9], [10.0] * 4, [True, True, False, True])
    rho = np.array([0.9, 0.6, 0.7, 0.2])
    s0 = np.array([False, False, True, True])
    r = sweeps.pre_stage_sweep(rho, s, s0)
    assert r["fallback"] is None
    # Success 4/4 needs e0, e1 accepted and e2 not: τu in (0.5, 0.6]; τρ ≤ 0.6. Ties → fewer
    # accepted (e3 out: τρ > 0.2), then the first in grid order.
    assert r["thresholds"] == {"pre_gate": 0.25, "pre_rank": 0.55, "pre_margin": 0.0}
    c = r["chosen"]
    assert (c["accepted"], c["proxy_rescues"], c["proxy_hurts"]) == (2, 2, 0)
    assert c["proxy_success_rate"] == 1.0 and c["no_harm"] == 1.0 and c["anchor_precision"] == 1.0


def test_pre_sweep_no_harm_bound_is_inclusive_and_has_a_fallback():
    # 50 successful episodes, one with a wrong a* that every setting accepts: no-harm 0.98
    # exactly qualifies at the 0.98 bound, and nothing qualifies at 0.99.
    n = 51
    u = [0.99] * n
    ok = [True] * n
    ok[0] = False
    s = _one_anchor_summary(u, [5.0] * n, ok)
    rho = np.full(n, 0.99)
    s0 = np.ones(n, dtype=bool)
    s0[1] = False  # one failing episode to rescue
    r = sweeps.pre_stage_sweep(rho, s, s0)
    assert r["fallback"] is None and r["chosen"]["no_harm"] == pytest.approx(0.98)
    r = sweeps.pre_stage_sweep(rho, s, s0, no_harm_min=0.99)
    assert r["fallback"] is not None


# --- boundary --------------------------------------------------------------------------------


def test_boundary_sweep_edges_are_exact():
    # Top 4 by p: y = 1, 1, 1, 0 (precision 0.75 exactly), the 4th originally successful; 39 more
    # successful rows make no-harm 1 − 1/40 = 0.975 exactly; coverage 4/44 is in [0.05, 0.12].
    n = 44
    p = np.arange(1, n + 1) / 64.0
    y = np.zeros(n, dtype=bool)
    s0 = np.zeros(n, dtype=bool)
    y[[-1, -2, -3]] = True
    s0[-4] = True
    s0[1:40] = True
    r = sweeps.boundary_sweep(p, y, s0)
    assert r["fallback"] is None
    c = r["chosen"]
    # Strict `p > τ`: τ is the 5th-highest probability, which itself is not flagged.
    assert r["threshold"] == p[-5]
    assert (c["flagged"], c["precision"], c["no_harm"]) == (4, 0.75, 0.975)
    assert c["coverage"] == pytest.approx(4 / 44)


def test_boundary_sweep_prefers_largest_coverage_and_reports_fallback():
    n = 20
    p = np.arange(1, n + 1) / 32.0
    y = np.zeros(n, dtype=bool)
    y[-3:] = True
    s0 = np.zeros(n, dtype=bool)
    s0[:5] = True
    r = sweeps.boundary_sweep(p, y, s0)
    # Coverage ≤ 0.12 allows 2 of 20 flagged (3 would be 0.15): τ = 3rd-highest p.
    assert r["fallback"] is None and r["threshold"] == p[-3] and r["chosen"]["flagged"] == 2
    # No positives at all: nothing qualifies; the fallback keeps coverage closest to 0.05.
    r = sweeps.boundary_sweep(p, np.zeros(n, dtype=bool), s0)
    assert r["fallback"] is not None
    assert r["chosen"]["flagged"] == 1 and r["threshold"] == p[-2]


# --- terminal --------------------------------------------------------------------------------


def _terminal_case():
    alpha = np.tile(np.array(sweeps.ALPHAS), 3)
    group = np.repeat([4, 7, 9], 5)
    p = np.array(
        [
            [0.2, 0.6, 0.6, 0.1, 0.1],  # best α 0.5 (tie with 0.75 → smaller α): a rescue
            [0.9, 0.1, 0.1, 0.1, 0.1],  # best α 0: abstains whatever τ
            [0.1, 0.3, 0.2, 0.2, 0.2],  # best α 0.5: a hurt
        ]
    ).ravel()
    outcome = np.array([[2, 0, 0, 2, 2], [2, 2, 2, 2, 2], [3, 1, 3, 3, 3]]).ravel()
    return sweeps.terminal_choices(p, group, alpha, outcome)


def test_terminal_choice_and_strict_threshold():
    ch = _terminal_case()
    assert ch["alpha_best"].tolist() == [0.5, 0.0, 0.5]
    assert ch["group"].tolist() == [4, 7, 9]
    assert ch["orig_success"].tolist() == [False, False, True]
    assert sweeps.terminal_point(ch, 0.6)["applied"] == 0  # p = 0.6 is not > 0.6
    q = sweeps.terminal_point(ch, 0.59)
    assert (q["applied"], q["rescues"], q["hurts"]) == (1, 1, 0)
    q = sweeps.terminal_point(ch, 0.25)
    assert (q["applied"], q["rescues"], q["hurts"], q["no_harm"]) == (2, 1, 1, 0.0)


def test_terminal_sweep_constraints_and_ties():
    ch = _terminal_case()
    # Rate bound 0.34 admits one application of 3: τ in [0.30, 0.59] nets +1; ties → larger τ.
    r = sweeps.terminal_sweep(ch, max_rate=0.34)
    assert r["threshold"] == 0.59 and r["chosen"]["net_rescue"] == 1 and r["fallback"] is None
    # The paper's bound 0.321 < 1/3 rules that out: only abstaining settings remain.
    r = sweeps.terminal_sweep(ch)
    assert r["threshold"] == sweeps.TERMINAL_GRID[-1] == 0.995
    assert r["chosen"]["applied"] == 0 and r["fallback"] is None


def test_terminal_rows_must_follow_the_alpha_order():
    ch = _terminal_case()
    assert ch["p_best"].size == 3
    with pytest.raises(ValueError):
        sweeps.terminal_choices(np.zeros(5), np.zeros(5), np.array([0.0, 0.5, 1.0, 0.75, 1.25]), np.zeros(5))
    with pytest.raises(ValueError):
        sweeps.terminal_choices(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4))


# --- packaging -------------------------------------------------------------------------------

SCALE = "0.03"


def test_gradient_boosting_part_imports_without_torch():
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'onnxscript'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import raco_training.fit, raco_training.hgb, raco_training.sweeps, raco_training.tables\n"
        "assert 'torch' not in sys.modules\n"
        "assert 'torch' not in raco_training.fit.versions()\n"
    )
    env = dict(os.environ, PYTHONPATH=str(TRAINING))
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# Makes `import torch` / `import onnxscript` fail in a child process, as in an install without
# the `selector` extra (torch is installed here, so a venv without it would need a second copy
# of everything else).
BLOCK_TORCH = (
    "import sys\n"
    "class Block:\n"
    "    def find_spec(self, name, path=None, target=None):\n"
    "        if name.split('.')[0] in ('torch', 'onnxscript'):\n"
    "            raise ImportError('No module named ' + repr(name))\n"
    "sys.meta_path.insert(0, Block())\n"
)


def test_everything_but_the_selector_fits_without_torch(tmp_path):
    # The gradient-boosting models fit, export to ONNX and match scikit-learn on real tables
    # from the runtime, with torch unimportable.
    code = BLOCK_TORCH + (
        "from pathlib import Path\n"
        "from raco_training import fit\n"
        "from raco_training.bundle import model_entry, write_manifest\n"
        "from raco_training.tables import DataArgs, calibration_mask, compute_tables\n"
        "data = DataArgs(embedded_scale=0.03)\n"
        "a = compute_tables(data, None)\n"
        "cal = calibration_mask(a.episode_ids, 17)\n"
        f"out = Path({str(tmp_path)!r})\n"
        "pre = fit.fit_pre_stage(a, cal, out)\n"
        "models = {n: model_entry(out, n + '.onnx', 'classifier', a.features[n]) for n in ('pre_gate', 'pre_ranker')}\n"
        "bb = a.meta['backbone_identity']  # every manifest names the backbone it was trained for\n"
        "write_manifest(out, models, pre['thresholds'], {'seed': 17}, bb)\n"
        "b = compute_tables(data, out, 'pre-only')\n"
        "boundary = fit.fit_boundary(b, cal, out)\n"
        "models['boundary_gate'] = model_entry(out, 'boundary_gate.onnx', 'classifier', b.features['boundary_gate'])\n"
        "write_manifest(out, models, {**pre['thresholds'], 'boundary_gate': boundary['threshold']}, {'seed': 17}, bb)\n"
        "c = compute_tables(data, out, 'pre+boundary')\n"
        "terminal = fit.fit_terminal(c, cal, out)\n"
        "parity = [pre['parity']['pre_gate'], pre['parity']['pre_ranker'], boundary['parity'], terminal['parity']]\n"
        "assert all(0.0 <= d <= 1e-5 for d in parity), parity\n"
        "assert 'torch' not in sys.modules and 'onnxscript' not in sys.modules\n"
    )
    env = dict(os.environ, PYTHONPATH=str(TRAINING))
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "boundary_gate.onnx", "manifest.json", "pre_gate.onnx", "pre_ranker.onnx", "terminal.onnx"]


def test_fit_without_torch_names_the_extra_and_writes_nothing(tmp_path):
    code = BLOCK_TORCH + "from raco_training.__main__ import main\nsys.exit(main(sys.argv[1:]))\n"
    out = tmp_path / "bundle"
    env = dict(os.environ, PYTHONPATH=str(TRAINING))
    proc = subprocess.run(
        [sys.executable, "-c", code, "fit", "--out", str(out), "--embedded-scale", SCALE, "--quick"],
        env=env, capture_output=True, text=True,
    )
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == (
        "error: the candidate selector needs torch and onnxscript (missing: torch, onnxscript); "
        "install the selector extra: pip install './python/training[selector]'\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_confirm_sweep_keeps_full_outcomes_and_has_a_fallback():
    from raco_training.confirm import sweep_confirm, top_candidates

    # Three episodes: the top candidate is the target in 0 and 2 (scores 0.9, 0.3), wrong in 1 (0.6).
    score, ok = top_candidates(np.array([0.9, 0.1, 0.6, 0.3]), np.array([0, 0, 1, 2]), np.array([1, 0, 0, 1]), 3)
    assert score.tolist() == pytest.approx([0.9, 0.6, 0.3]) and ok.tolist() == [True, False, True]
    # full's claim is right in episodes 0 and 1 (OSA 2/3); the rule only in 1.
    full = {"osa": np.array([1.0, 1.0, 0.0]), "isr": np.array([1.0, 1.0, 0.0]), "zone_sr": np.array([1.0, 1.0, 1.0])}
    rule = {"osa": np.array([0.0, 1.0, 0.0])}
    s = sweep_confirm(score, ok, full, rule)
    # τ ≤ 0.3 confirms all three (OSA 2/3, as full); (0.3, 0.6] confirms 0 and 1 (1/3: harm);
    # (0.6, 0.9] confirms 0, the rule keeps 1 (2/3); above 0.9 the rule alone (1/3: harm).
    # The best no-harm OSA + ISR, 4/3, is reached twice: the tie goes to the larger τ, 0.85 (the
    # scores are float32 as the runtime reads them, and float32(0.9) < 0.9).
    assert s["fallback"] is None and s["chosen"]["tau"] == 0.85 and s["chosen"]["osa"] == pytest.approx(2 / 3)
    harmful = [r for r in s["rows"] if 0.3 < r["tau"] <= 0.6 or r["tau"] > 0.9]
    assert harmful and not any(r["no_harm"] for r in harmful)
    # Nothing passes: τ = 1 and a fallback note.
    s = sweep_confirm(score, ok, {**full, "osa": np.ones(3), "isr": np.ones(3)}, {"osa": np.zeros(3)})
    assert s["chosen"]["tau"] == 1.0 and s["fallback"]


# --- end to end ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def raco_cli() -> str:
    if os.environ.get("RACO_CLI"):
        return os.environ["RACO_CLI"]
    built = REPO_ROOT / "target" / "release" / "raco-cli"
    if not built.is_file():
        subprocess.run(["cargo", "build", "--release", "-p", "raco-cli"], cwd=REPO_ROOT, check=True)
    return str(built)


@pytest.mark.cli
def test_fit_quick_then_eval(tmp_path, raco_cli):
    out = tmp_path / "bundle"
    env = dict(os.environ, PYTHONPATH=str(TRAINING))
    proc = subprocess.run(
        [sys.executable, "-m", "raco_training", "fit", "--out", str(out), "--embedded-scale", SCALE,
         "--quick", "--work", str(tmp_path / "work")],
        env=env, capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["models"]) == ["boundary_gate", "confirm", "pre_gate", "pre_ranker", "selector", "terminal"]
    import raco_py

    ds = raco_py.Dataset.embedded(scale=float(SCALE))
    schema = raco_py.Runtime(ds).schema()
    for name, m in manifest["models"].items():
        assert m["features"] == schema["features"][name]
        assert m["schema_hash"] == schema["schema_hash"][name] == bundle.schema_hash(m["features"])
        assert m["sha256"] == bundle.sha256_file(out / m["file"])
    assert manifest["models"]["selector"]["max_candidates"] == 32
    th = manifest["thresholds"]
    assert set(th) == {"pre_gate", "pre_rank", "pre_margin", "boundary_gate", "terminal_prob", "terminal_score",
                       "confirm", "confirm_reapproach"}
    assert 0.0 <= th["confirm"] <= th["confirm_reapproach"] <= 1.0
    assert th["terminal_score"] == 0.0
    assert 0.0 < th["terminal_prob"] < 1.0 and 0.0 < th["boundary_gate"] < 1.0
    report = json.loads((out / "training_report.json").read_text())
    assert all(0.0 <= d <= 1e-5 for d in report["parity_max_abs_diff"].values())
    assert report["provenance"]["data_hash"] == manifest["provenance"]["data_hash"] == ds.data_hash
    assert manifest["provenance"]["seed"] == 17 and manifest["provenance"]["quick"] is True
    # No stray staging folders next to the bundle.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle", "work"]

    ev = subprocess.run(
        [raco_cli, "eval", "--split", "val_seen", "--variant", "full", "--bundle", str(out),
         "--embedded-scale", SCALE, "--bootstrap", "100"],
        capture_output=True, text=True,
    )
    assert ev.returncode == 0, ev.stderr[-4000:]
    assert "RACO (full)" in ev.stdout

    # The confirmation verifier (issue 16): in the report, and flown by full+confirm with a
    # decision record per episode.
    rep = report["confirm"]
    assert rep["parity"] <= 1e-5 and rep["training_rows"] > 0
    assert rep["thresholds"] == {"confirm": th["confirm"], "confirm_reapproach": th["confirm_reapproach"]}
    runs = tmp_path / "runs.jsonl"
    ev = subprocess.run(
        [raco_cli, "eval", "--split", "val_seen", "--variant", "full+confirm", "--bundle", str(out),
         "--embedded-scale", SCALE, "--bootstrap", "10", "--runs", str(runs)],
        capture_output=True, text=True,
    )
    assert ev.returncode == 0, ev.stderr[-4000:]
    assert "RACO (full+confirm)" in ev.stdout
    lines = [json.loads(x) for x in runs.read_text().splitlines()[1:]]
    decisions = [x["extra"]["confirm"] for x in lines]
    assert {d["outcome"] for d in decisions} <= {"confirmed", "reapproached", "abstained"}
    for x, d in zip(lines, decisions):
        assert x["predicted_object_id"] == d["object_id"]
        assert all(0.0 <= c["score"] <= 1.0 for c in d["candidates"])
        assert (d["object_id"] is None) == (d["outcome"] == "abstained")
        assert d["reapproach_steps"] <= 2
    (tmp_path / "runs.jsonl").unlink()


def test_fit_refuses_bad_data_and_leaves_nothing(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(TRAINING))
    out = tmp_path / "bundle"
    missing = tmp_path / "no-such-dataset"
    proc = subprocess.run(
        [sys.executable, "-m", "raco_training", "fit", "--out", str(out), "--data", str(missing)],
        env=env, capture_output=True, text=True,
    )
    assert proc.returncode == 1, proc.stderr
    assert str(missing) in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_fit_confirm_takes_the_bundles_world_and_refuses_another(tmp_path):
    """fit-confirm's data options default to the bundle's manifest; one that differs is refused
    before anything runs, naming the manifest's field, and the bundle is left as it was."""
    from raco_training.__main__ import _confirm_defaults

    src = REPO_ROOT / "models" / "disc" / "seeds" / "w1-t18"  # trained for sim_hett.toml
    b = tmp_path / "b"
    b.mkdir()
    (b / "manifest.json").write_bytes((src / "manifest.json").read_bytes())
    import argparse

    def ns(**kw):
        base = dict(bundle=b, data=None, embedded_seed=None, embedded_scale=None, sim_seed=None, backbone="simulated", seed=None)
        return argparse.Namespace(**(base | kw))

    # Without --sim-params the compiled-in (camera) file would fly: the disc bundle is refused.
    err = _confirm_defaults(ns()) or ""
    assert "field `backbone.sha256`" in err and "sim_hett_camera.toml" in err and "--sim-params" in err, err
    disc_file = REPO_ROOT / "crates" / "raco-runtime" / "data" / "sim_hett.toml"
    a = ns(sim_params=disc_file)
    assert _confirm_defaults(a) is None
    assert (a.embedded_seed, a.embedded_scale, a.sim_seed, a.seed) == (1, 1.0, 0, 18)
    for kw, field in [({"embedded_seed": 0}, "provenance.data"), ({"seed": 17}, "provenance.seed"), ({"sim_seed": 2}, "provenance.sim_seed")]:
        err = _confirm_defaults(ns(**kw))
        assert err is not None and f"field `{field}`" in err and "manifest.json" in err, (kw, err)
    # --data for an embedded bundle; a learned backbone's seed (its observation noise) too.
    assert "leave --data out" in (_confirm_defaults(ns(data="/some/citynav")) or "")
    assert "provenance.sim_seed" in (_confirm_defaults(ns(backbone="learned:x", sim_seed=1)) or "")
    a = ns(backbone="replay:r.jsonl", sim_seed=5)
    assert _confirm_defaults(a) is None and a.sim_seed == 5, "a replay ignores the seed"
    # --sim-params must be the simulator the bundle was trained for (its backbone.sha256).
    data_dir = REPO_ROOT / "crates" / "raco-runtime" / "data"
    disc, camera = data_dir / "sim_hett.toml", data_dir / "sim_hett_camera.toml"
    assert _confirm_defaults(ns(sim_params=disc)) is None
    err = _confirm_defaults(ns(sim_params=camera)) or ""
    assert "field `backbone.sha256`" in err and "sim_hett_camera.toml" in err and "manifest.json" in err, err
    assert "does not read it" in (_confirm_defaults(ns(sim_params=disc, backbone="learned:x")) or "")
    assert "cannot read it" in (_confirm_defaults(ns(sim_params=tmp_path / "none.toml")) or "")
    cam = tmp_path / "cam"
    cam.mkdir()
    (cam / "manifest.json").write_bytes((REPO_ROOT / "models" / "embedded" / "manifest.json").read_bytes())
    assert _confirm_defaults(ns(bundle=cam, sim_params=camera)) is None
    assert "field `backbone.sha256`" in (_confirm_defaults(ns(bundle=cam, sim_params=disc)) or "")
    # A manifest spelled with other spacing is still the embedded world.
    m = json.loads((b / "manifest.json").read_text())
    m["provenance"]["data"] = "embedded(seed=1,scale=1)"
    (b / "manifest.json").write_text(json.dumps(m))
    a = ns(sim_params=disc)
    assert _confirm_defaults(a) is None and (a.embedded_seed, a.embedded_scale) == (1, 1.0)
    # A bundle fitted on real data needs --data.
    m["provenance"]["data"] = "/data/citynav"
    (b / "manifest.json").write_text(json.dumps(m))
    err = _confirm_defaults(ns())
    assert err is not None and "pass --data DIR" in err and "field `provenance.data`" in err, err
    (b / "manifest.json").write_bytes((src / "manifest.json").read_bytes())
    env = dict(os.environ, PYTHONPATH=str(TRAINING))

    def fit_confirm(*extra):
        return subprocess.run(
            [sys.executable, "-m", "raco_training", "fit-confirm", "--bundle", str(b), *extra],
            env=env, capture_output=True, text=True,
        )

    proc = fit_confirm("--embedded-seed", "2")
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1, proc.stderr
    assert "--embedded-seed 2: the bundle" in proc.stderr, proc.stderr
    for extra in (("--sim-params", str(camera)), ()):  # the camera file, given or compiled in
        proc = fit_confirm(*extra)
        assert proc.returncode == 1 and proc.stderr.count("\n") == 1, proc.stderr
        assert "field `backbone.sha256`" in proc.stderr, proc.stderr
    # The dataset opened must hash to the manifest's: a tampered hash is refused before fitting.
    m = json.loads((b / "manifest.json").read_text())
    m["provenance"]["data_hash"] = "0" * 64
    (b / "manifest.json").write_text(json.dumps(m))
    proc = fit_confirm("--sim-params", str(disc))
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1, proc.stderr
    assert "field `provenance.data_hash`" in proc.stderr, proc.stderr
    assert sorted(p.name for p in b.iterdir()) == ["manifest.json"]


# --- a bundle for any backbone ---------------------------------------------------------------

class ReplayInPython:
    """A Python backbone (the ``raco_py.Backbone`` protocol) that replays recorded outputs: it
    reads only the episode's key and its own state, like any backbone a user brings."""

    name = "python-replay"

    def __init__(self, path: Path) -> None:
        import hashlib

        lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        self.records = {r["key"]: r for r in lines if "key" in r}
        self.fingerprint = hashlib.sha256(path.read_bytes()).hexdigest()

    def coarse_goal(self, episode, scene):
        r = self.records[episode["key"]]
        return {"coarse_goal": r["coarse_goal"], "object_scores": [tuple(x) for x in r["object_scores"]]}

    def text_feature(self, episode):
        return self.records[episode["key"]]["text_feature"]

    def stage2_action(self, episode, state):
        r = self.records[episode["key"]]
        k = state["step"]
        if r["handoff"] is None or k >= len(r["stage2"]) or r["stage2"][k] is None:
            return None
        # Relative to where Stage 2 began, as the Rust replay does.
        dx = state["handoff"][0] - r["handoff"][0]
        dy = state["handoff"][1] - r["handoff"][1]
        x, y = r["stage2"][k]
        return [x + dx, y + dy]


def _record(raco_cli, split: str, path: Path) -> None:
    proc = subprocess.run(
        [raco_cli, "eval", "--split", split, "--variant", "base", "--no-bundle", "--embedded-scale", SCALE,
         "--bootstrap", "1", "--record-backbone", str(path)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]


def test_fit_for_a_replay_and_a_python_backbone_binds_each_bundle_to_its_backbone(tmp_path, raco_cli):
    """`fit --backbone replay:FILE` trains on the recorded backbone's flights; the manifest names
    the recorded backbone (the header), so the bundle flies the simulator and replays of it. A
    Python backbone gets a bundle of its own (`fit(..., backbone=obj)`), bound to its name and
    fingerprint: the runtime refuses it with the simulator, and the simulator's with it."""
    import raco_py
    from raco_training.fit import fit
    from raco_training.tables import DataArgs

    rec = tmp_path / "train_seen.jsonl"
    _record(raco_cli, "train_seen", rec)
    env = dict(os.environ, PYTHONPATH=str(TRAINING))
    out = tmp_path / "replay-bundle"
    proc = subprocess.run(
        [sys.executable, "-m", "raco_training", "fit", "--out", str(out), "--embedded-scale", SCALE, "--quick",
         "--backbone", f"replay:{rec}"],
        env=env, capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    manifest = json.loads((out / "manifest.json").read_text())
    ds = raco_py.Dataset.embedded(scale=float(SCALE))
    sim = raco_py.Runtime(ds).backbone_identity
    assert manifest["backbone"] == sim and sim["kind"] == "simulated" and len(sim["sha256"]) == 64
    assert manifest["provenance"]["backbone"] == f"replay ({rec})"
    val = tmp_path / "val_seen.jsonl"
    _record(raco_cli, "val_seen", val)
    ev = raco_py.Runtime(ds, bundle=str(out), backbone=f"replay:{val}").evaluate("val_seen", "full", bootstrap=20)
    assert ev["meta"]["backbone_mismatch"] is None and len(ev["scores"]["variant"]["episodes"]) == 74

    # A Python backbone: its own bundle, bound to it.
    py_bundle = tmp_path / "python-bundle"
    both = tmp_path / "both.jsonl"
    both.write_text(rec.read_text() + val.read_text())
    backbone = ReplayInPython(both)
    fit(py_bundle, DataArgs(embedded_scale=float(SCALE)), quick=True, backbone=backbone)
    m = json.loads((py_bundle / "manifest.json").read_text())
    assert m["backbone"]["kind"] == "python" and m["backbone"]["name"] == "python-replay"
    import hashlib

    assert m["backbone"]["sha256"] == hashlib.sha256(backbone.fingerprint.encode()).hexdigest()
    rt = raco_py.Runtime(ds, bundle=str(py_bundle), backbone=backbone)
    ev = rt.evaluate("val_seen", "full", bootstrap=20)
    assert ev["meta"]["backbone"] == "python (python-replay)" and ev["meta"]["backbone_mismatch"] is None
    with pytest.raises(raco_py.InputError, match=r"trained for backbone python-replay \(python, sha256 .*this run flies simulated-hett"):
        raco_py.Runtime(ds, bundle=str(py_bundle))
    with pytest.raises(raco_py.InputError, match=r"trained for backbone simulated-hett .*this run flies python-replay"):
        raco_py.Runtime(ds, bundle=str(REPO_ROOT / "models" / "embedded"), backbone=backbone)
    allowed = raco_py.Runtime(ds, bundle=str(py_bundle), allow_backbone_mismatch=True)
    assert allowed.backbone_mismatch["trained_for"]["name"] == "python-replay"
    assert allowed.evaluate("val_seen", "full", bootstrap=20)["meta"]["backbone_mismatch"]["flown"]["name"] == "simulated-hett"


def test_a_split_between_neighbouring_floats_is_exported_exactly(tmp_path):
    """skl2onnx rounds a threshold halfway between two neighbouring float32 values to the upper
    one, which sends that value the other way in ONNX; the parity check repairs such a file
    (world seed 2's pre-ranker hit it) and leaves one that agrees byte for byte as exported."""
    import numpy as np

    from raco_training import hgb

    a = np.float32(1.0) + np.float32(2.0**-23)  # odd last mantissa bit: the tie rounds up to b
    b = np.nextafter(a, np.float32(np.inf))
    rng = np.random.default_rng(0)
    x = np.concatenate([np.full(300, a), np.full(300, b)]).astype(np.float32)[:, None]
    x = np.hstack([x, rng.normal(size=(600, 1)).astype(np.float32)])
    y = np.r_[np.zeros(300), np.ones(300)].astype(np.int64)
    model = hgb.fit(hgb.pre_gate_model(), x, y, np.ones(600))
    path = hgb.export(model, 2, tmp_path / "m.onnx", "m")
    plain = hgb.onnx_proba(path, x)
    ref = model.predict_proba(x)[:, 1]
    assert np.max(np.abs(plain - ref)) > 0.1, "the export as skl2onnx writes it sends b left"
    assert hgb.parity(model, path, x, "m") <= hgb.PARITY_TOL
    assert np.max(np.abs(hgb.onnx_proba(path, x) - ref)) <= hgb.PARITY_TOL
    # A model that agrees is not rewritten.
    x2 = rng.normal(size=(600, 2)).astype(np.float32)
    ok = hgb.fit(hgb.pre_gate_model(), x2, (x2[:, 1] > 0).astype(np.int64), np.ones(600))
    p2 = hgb.export(ok, 2, tmp_path / "ok.onnx", "ok")
    before = p2.read_bytes()
    hgb.parity(ok, p2, x2, "ok")
    assert p2.read_bytes() == before
