"""`python -m raco_training sweep`: the grid's refusals (no Ray, nothing written), the derived
parameter files, and one 2-cell sweep on a local Ray instance at a tiny scale: the report is
well-formed, a re-run computes nothing, a cell computed without Ray (one worker) is the cell
Ray computed, and the cell's bundle is bound to the cell's simulator."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

TRAINING = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(TRAINING))

from raco_training import robustness as rb  # noqa: E402

SCALE = "0.03"
ENV = dict(os.environ, PYTHONPATH=str(TRAINING) + os.pathsep + os.environ.get("PYTHONPATH", ""))
GRID = {
    "format": rb.GRID_FORMAT,
    "axes": {"near_miss_m": {"near_miss_m": [[10, 30], [18, 40]]}},
    "one_at_a_time": ["near_miss_m"],
}


def sweep_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "raco_training", "sweep", *args], env=ENV, capture_output=True, text=True)


def with_axis(axis: str, spec: dict) -> dict:
    return {"format": rb.GRID_FORMAT, "axes": {axis: spec}, "one_at_a_time": [axis]}


@pytest.mark.parametrize(
    "grid, names",
    [
        (with_axis("x", {"p_close": [0.5]}), "unknown simulator parameter `p_close`"),
        (with_axis("x", {"p_close_stop": [[1.2, 0.4]]}), "`p_close_stop`: 1.2 is not a probability"),
        (with_axis("x", {"near_miss_m": [[40, 18]]}), "`near_miss_m`: [40.0, 18.0] is not an ordered band"),
        (with_axis("x", {"goal_sigma_m": [10.0]}), "`goal_sigma_m`: 10.0 is not a [seen, unseen] pair"),
        (with_axis("x", {"lookalike_radius_m": [-1.0]}), "`lookalike_radius_m`: -1.0 is not a finite value >= 0"),
        ({"format": rb.GRID_FORMAT, "axes": {}, "one_at_a_time": ["nope"]}, "unknown axis `nope`"),
    ],
)
def test_a_bad_grid_is_one_error_naming_it_and_writes_nothing(tmp_path, grid, names):
    g = tmp_path / "grid.json"
    g.write_text(json.dumps(grid))
    out = tmp_path / "out"
    proc = sweep_cli("--out", str(out), "--grid", str(g))
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1, proc.stderr
    assert names in proc.stderr, proc.stderr
    assert not out.exists()


def test_a_cell_file_changes_only_the_swept_lines_and_the_loader_reads_it(tmp_path):
    base = rb.BASE_PARAMS.read_text()
    axes, cells = rb.cells_of(rb.DEFAULT_GRID, base)
    assert len({c.id for c in cells}) == len(cells) == len({c.text for c in cells})
    default = [c for c in cells if c.id == "default"]
    assert len(default) == 1 and default[0].text == base  # the committed file, byte for byte
    cell = next(c for c in cells if c.id == "drift2+p_close_stop0")
    old, new = base.splitlines(), cell.text.splitlines()
    changed = [(a, b) for a, b in zip(old, new) if a != b]
    # value + source of drift_base, drift_per_lookalike, p_close_stop; p_close_stop's fit line dropped.
    assert len(new) == len(old) - 1 and len(changed) >= 6
    values = rb.base_values(cell.text)
    assert values["drift_base"] == 0.2 and values["p_close_stop"] == [0.45, 0.3293]
    import tomllib

    params = tomllib.loads(cell.text)["params"]
    assert params["drift_base"]["source"].startswith("robustness sweep cell drift2+p_close_stop0: drift=")
    assert "fit" not in params["p_close_stop"]
    raco_py = pytest.importorskip("raco_py")
    f = tmp_path / "cell.toml"
    f.write_text(cell.text)
    rt = raco_py.Runtime(raco_py.Dataset.embedded(scale=float(SCALE)), sim_params=str(f))
    assert rt.backbone_identity["sha256"] == hashlib.sha256(cell.text.encode()).hexdigest()


def test_the_statement_follows_the_intervals():
    assert rb.verdict([0.001, 0.02], "SR") == "helps" and rb.verdict([-0.02, -0.001], "SR") == "hurts"
    assert rb.verdict([0.0, 0.02], "SR") == "neutral" and rb.verdict([0.01, 0.02], "FVR") == "hurts"


def test_the_statement_names_the_base_parameter_file_it_was_swept_around():
    def report(base: Path) -> dict:
        sha = hashlib.sha256(base.read_text().encode()).hexdigest()
        return {"cells": [], "splits": [], "metrics": [], "spec": {"dataset": {"scale": 0.1}},
                "base_params": {"file": str(base), "sha256": sha}}

    committed = rb.statement(report(rb.BASE_PARAMS))
    assert committed.endswith("differs from the committed sim_hett_camera.toml; `default` is the committed file.")
    disc = rb.BASE_PARAMS.with_name("sim_hett.toml")
    other = rb.statement(report(disc))
    sha = hashlib.sha256(disc.read_text().encode()).hexdigest()
    assert f"the base parameter file sim_hett.toml (sha256 {sha[:12]})" in other and "committed" not in other


@pytest.mark.cli
def test_two_cell_sweep_on_local_ray_then_cached(tmp_path):
    pytest.importorskip("ray")
    raco_py = pytest.importorskip("raco_py")
    g = tmp_path / "grid.json"
    g.write_text(json.dumps(GRID))
    out = tmp_path / "out"
    args = ["--out", str(out), "--grid", str(g), "--embedded-scale", SCALE, "--quick", "--bootstrap", "200", "--num-cpus", "2"]
    proc = sweep_cli(*args)
    assert proc.returncode == 0, proc.stderr[-4000:]
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["format"] == rb.REPORT_FORMAT and doc["run"]["computed"] == 2 and doc["run"]["cached"] == 0
    assert [c["id"] for c in doc["cells"]] == ["near_miss_m0", "default"]
    assert doc["seeds"] == {"embedded_seed": 0, "sim_seed": 0, "training_seed": 17, "bootstrap_seed": 0}
    for c in doc["cells"]:
        cell_dir = out / "cells" / c["hash"]
        assert (cell_dir / "cell.json").is_file() and (cell_dir / "bundle" / "manifest.json").is_file()
        text = (cell_dir / "sim_params.toml").read_bytes()
        assert c["sim_params_sha256"] == hashlib.sha256(text).hexdigest() == c["backbone_identity"]["sha256"]
        manifest = json.loads((cell_dir / "bundle" / "manifest.json").read_text())
        assert manifest["backbone"]["sha256"] == c["sim_params_sha256"]
        for s in ("val_unseen", "test_unseen"):
            for m in ("SR", "Zone-SR", "FVR"):
                r = c["splits"][s]["metrics"][m]
                assert r["ci95"][0] <= r["delta"] <= r["ci95"][1] and r["ci95_maps"][0] <= r["ci95_maps"][1]
                assert abs(r["raco"] - r["base"] - r["delta"]) < 1e-12
    assert doc["cells"][0]["params"] == {"near_miss_m": [10.0, 30.0]} and doc["cells"][1]["params"] == {}
    assert doc["statement"] in proc.stdout and "On val_unseen" in doc["statement"]
    for m in doc["metrics"]:
        svg = ET.parse(out / rb.metric_file(m)).getroot()
        assert svg.tag.endswith("svg")
        texts = " ".join(t.text or "" for t in svg.iter("{http://www.w3.org/2000/svg}text"))
        assert f"Δ{m}" in texts and "near_miss_m" in texts and "map [" in texts
    page = (out / "robustness.html").read_text()
    assert page.count("<svg") == 3 and doc["statement"].split(" On ")[0][:40] in page

    # Re-run: every cell from the cache, nothing retrained, no cell file touched.
    stamps = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*")}
    again = sweep_cli(*args)
    assert again.returncode == 0, again.stderr[-4000:]
    assert "2 cached, 0 to compute" in again.stderr
    doc2 = json.loads((out / "robustness.json").read_text())
    assert doc2["run"]["computed"] == 0
    assert {k: v for k, v in doc2.items() if k != "run"} == {k: v for k, v in doc.items() if k != "run"}
    assert stamps == {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*")}

    # The cell's bundle flies with its own simulator and is refused with the committed one.
    near = doc["cells"][0]
    cell_dir = out / "cells" / near["hash"]
    ds = raco_py.Dataset.embedded(scale=float(SCALE))
    raco_py.Runtime(ds, bundle=str(cell_dir / "bundle"), sim_params=str(cell_dir / "sim_params.toml"))
    with pytest.raises(ValueError, match="backbone"):
        raco_py.Runtime(ds, bundle=str(cell_dir / "bundle"))

    # One worker (this process, no Ray) computes the same cell.
    cell = json.loads((cell_dir / "cell.json").read_text())
    task = {
        "id": cell["id"], "hash": cell["hash"], "levels": cell["levels"], "changes": cell["params"],
        "text": (cell_dir / "sim_params.toml").read_text(), "spec": cell["spec"], "threads": 1,
    }
    mine = rb.run_cell(task)
    assert mine["cell"] == {k: v for k, v in cell.items() if k != "cost"}
    assert mine["files"]["bundle/manifest.json"] == (cell_dir / "bundle" / "manifest.json").read_bytes()
