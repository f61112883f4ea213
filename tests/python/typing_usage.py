"""Typed use of raco_py, checked by ``mypy --strict`` against the shipped stubs (``make
test-types``) and run by ``test_raco_py_doctests.py::test_typing_usage_runs``.

The ``# type: ignore[...]`` lines are the negative checks: ``--strict`` includes
``--warn-unused-ignores``, so if the stubs stopped rejecting those calls, mypy would fail.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import numpy.typing as npt

import raco_py
from raco_py.frames import METRIC_KEYS
from raco_py.types import SplitName, TrajectoryEntry


class ToTarget:
    """A backbone in the protocol: fly to the highest-similarity object; Stage 2 stops."""

    name = "to-first-object"

    def coarse_goal(self, episode: dict[str, Any], scene: raco_py.SceneInfo) -> dict[str, Any]:
        refs: npt.NDArray[np.float64] = scene.references
        return {"coarse_goal": [float(refs[0, 0]), float(refs[0, 1]), scene.flight_z]}

    def stage2_action(self, episode: dict[str, Any], state: dict[str, Any]) -> Optional[Sequence[float]]:
        return None


def main() -> dict[str, float]:
    ds: raco_py.Dataset = raco_py.Dataset.embedded(seed=0, scale=0.03)
    split: SplitName = "val_seen"
    mine: dict[str, TrajectoryEntry] = {}
    for e in ds.episodes(split):
        mine[e["episode_id"]] = {"trajectory": np.array([e["start_xyz"], e["target_xyz"]])}
    result = ds.score(split, mine, method="straight", bootstrap=10)
    table: str = ds.table1(text=True)
    assert table.startswith("Split")
    backbone: raco_py.Backbone = ToTarget()
    rt = raco_py.Runtime(ds, backbone=backbone)
    runs = rt.run(split, "base")
    assert len(runs) == len(mine)
    # run() output scores as it is, and evaluate(return_runs=True) gives both.
    again = ds.score(split, runs, bootstrap=10)
    ev = rt.evaluate(split, "base", bootstrap=10, return_runs=True)
    assert ev["runs"]["base"] == runs
    frame = raco_py.to_pandas(again)
    table_rows: int = raco_py.to_arrow(ev).num_rows
    assert len(frame) == table_rows == len(runs)
    assert METRIC_KEYS["Zone-SR"] == "zone"
    params = Path(__file__).resolve().parents[2] / "crates" / "raco-runtime" / "data" / "sim_hett_camera.toml"
    assert raco_py.Runtime(ds, sim_params=params).backbone_identity["sha256"] is not None
    try:
        ds.episodes("val-seen")  # type: ignore[arg-type]
    except raco_py.InputError:
        pass
    try:
        rt.run(split, "everything")  # type: ignore[arg-type]
    except raco_py.InputError:
        pass
    return {"SR": float(result["aggregate"]["SR"]["mean"]), "runs": float(len(runs))}


if __name__ == "__main__":
    print(main())
