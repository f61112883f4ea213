"""The learned two-stage backbone at a small scale: training is deterministic (same bytes twice),
the export matches torch (parity recorded and bounded), the runtime flies it through ONNX
Runtime with the goal the exported model predicts from the Python tables, and a bundle fitted
for it is bound to it. (That it reads no ground truth is tested in crates/raco-runtime/tests/runtime.rs.)"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

TRAINING = Path(__file__).resolve().parents[1]
if str(TRAINING) not in sys.path:
    sys.path.insert(0, str(TRAINING))

raco_py = pytest.importorskip("raco_py")
pytest.importorskip("torch")
pytest.importorskip("onnxruntime")

from raco_training import learned_backbone as lb  # noqa: E402

SCALE = 0.03


@pytest.fixture(scope="module")
def ds():
    return raco_py.Dataset.embedded(seed=0, scale=SCALE)


@pytest.fixture(scope="module")
def trained(ds, tmp_path_factory):
    a = tmp_path_factory.mktemp("lb-a")
    b = tmp_path_factory.mktemp("lb-b")
    lb.train(a, ds, quick=True)
    lb.train(b, ds, quick=True)
    return a, b


def test_training_is_deterministic(trained):
    a, b = trained
    for f in ("stage1.onnx", "stage2.onnx", "backbone.json"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_manifest_and_parity(trained):
    a, _ = trained
    cfg = json.loads((a / "backbone.json").read_text())
    assert cfg["format"] == lb.FORMAT
    assert cfg["training"]["split"] == "train_seen"
    par = cfg["training"]["onnx_parity_max_abs_diff"]
    assert 0.0 <= par["stage1"] < 1e-3 and 0.0 <= par["stage2"] < 1e-3
    assert cfg["stage1"]["sha256"] == lb._sha256(a / "stage1.onnx")
    s1 = cfg["training"]["stage1"]
    assert 1 <= s1["epoch_kept"] <= s1["epochs_run"]


def test_runtime_flies_the_goal_torch_predicts(trained, ds):
    """The coarse goal the Rust runtime computes is the centre of the object the exported model
    (ONNX Runtime from Python, on raco_py's tables) scores highest plus its offset."""
    import onnxruntime

    a, _ = trained
    rt = raco_py.Runtime(ds, backbone=f"learned:{a}")
    assert rt.backbone.startswith("learned-hett")
    runs = {r["episode_id"]: r for r in rt.run("val_unseen", "base")}
    eps = ds.episodes("val_unseen")
    t = raco_py.learned_stage1_table(ds, "val_unseen")
    sess = onnxruntime.InferenceSession(str(a / "stage1.onnx"), providers=["CPUExecutionProvider"])
    checked = 0
    for i, e in enumerate(eps[:12]):
        lo, hi = t["offsets"][i], t["offsets"][i + 1]
        tokens = np.concatenate([t["objects"][lo:hi], np.repeat(t["text"][i : i + 1], hi - lo, axis=0)], axis=1)
        s, off = sess.run(["scores", "offsets"], {"tokens": tokens[None].astype(np.float32), "mask": np.ones((1, hi - lo), bool)})
        j = int(np.argmax(s[0]))
        g = t["centres"][lo + j] + off[0, j] * lb.OFFSET_SCALE_M
        run = runs[e["episode_id"]]
        assert np.allclose(run["g0"][:2], g, atol=1e-3), (e["episode_id"], run["g0"], g)
        checked += 1
    assert checked == 12


def test_stage2_table_is_deterministic_and_checks_its_input(ds):
    """The same state gives the same tokens (the observation noise is seeded by episode key, step
    and object); a malformed state table is refused with the row named."""
    eps = ds.episodes("val_unseen")
    e = eps[0]
    x, y = e["start_xyz"][:2]
    states = np.array([[0, x, y, 0.3, x + 40.0, y, 0, 10]], dtype=np.float64)
    t1 = raco_py.learned_stage2_table(ds, "val_unseen", states)
    t2 = raco_py.learned_stage2_table(ds, "val_unseen", states)
    assert np.array_equal(t1["tokens"], t2["tokens"])
    # STOP and MOVE first, then only visible objects (ids of the map).
    assert list(t1["object_ids"][:2]) == [-1, -1]
    assert t1["tokens"].shape[1] == lb.S2_FIXED + 32
    with pytest.raises(raco_py.InputError, match="expected 8"):
        raco_py.learned_stage2_table(ds, "val_unseen", np.zeros((1, 9)))
    with pytest.raises(raco_py.InputError, match="episode index"):
        raco_py.learned_stage2_table(ds, "val_unseen", np.array([[1e6, x, y, 0, x, y, 0, 1]]))


def test_text_encoding_matches_the_runtime():
    v = np.asarray(raco_py.learned_encode_text("Fly to the red car, near the tall building."))
    assert v.shape == (lb.TEXT_DIM,)
    assert math.isclose(float((v * v).sum()), 1.0, rel_tol=1e-5)
    assert np.array_equal(v, np.asarray(raco_py.learned_encode_text("fly to the RED car near the tall building")))


def test_fit_a_bundle_for_the_learned_backbone_and_eval_it(trained, tmp_path):
    """`python -m raco_training fit --backbone learned:DIR` binds the bundle to that backbone;
    raco-cli finds it as DIR/raco and flies both; the committed simulated bundle is refused."""
    import os
    import subprocess

    from raco_training.tables import REPO_ROOT

    a, _ = trained
    lb_dir = tmp_path / "lb"
    lb_dir.mkdir()
    for f in ("backbone.json", "stage1.onnx", "stage2.onnx"):
        (lb_dir / f).write_bytes((a / f).read_bytes())
    env = dict(os.environ, PYTHONPATH=str(TRAINING))
    fit = subprocess.run(
        [sys.executable, "-m", "raco_training", "fit", "--backbone", f"learned:{lb_dir}", "--embedded-scale", str(SCALE),
         "--quick", "--out", str(lb_dir / "raco")],
        env=env, capture_output=True, text=True,
    )
    assert fit.returncode == 0, fit.stderr[-4000:]
    manifest = json.loads((lb_dir / "raco" / "manifest.json").read_text())
    cfg_sha = __import__("hashlib").sha256((lb_dir / "backbone.json").read_bytes()).hexdigest()
    assert manifest["backbone"] == {"kind": "learned", "name": "learned-hett", "sha256": cfg_sha}
    cli = os.environ.get("RACO_CLI") or str(REPO_ROOT / "target" / "release" / "raco-cli")
    ev = subprocess.run(
        [cli, "eval", "--backbone", f"learned:{lb_dir}", "--embedded-scale", str(SCALE), "--split", "val_unseen",
         "--bootstrap", "50"],
        capture_output=True, text=True,
    )
    assert ev.returncode == 0, ev.stderr[-4000:]
    assert "RACO (full)" in ev.stdout and str(lb_dir / "raco") in ev.stdout + ev.stderr
    bad = subprocess.run(
        [cli, "eval", "--backbone", f"learned:{lb_dir}", "--embedded-scale", str(SCALE), "--split", "val_unseen",
         "--bundle", str(REPO_ROOT / "models" / "embedded")],
        capture_output=True, text=True,
    )
    assert bad.returncode == 1 and "was trained for backbone simulated-hett" in bad.stderr
