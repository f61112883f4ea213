"""`python -m raco_training sweep`: a robustness map of RACO over the simulated backbone's error
structure (docs/tasks/robustness-sweep.md).

Each cell of a grid is one simulator parameter file: the committed
``crates/raco-runtime/data/sim_hett_camera.toml`` (the simulator's compiled-in default) with only the swept values changed (each changed
parameter's ``source`` names the cell). Per cell, RACO is retrained on that simulator's Train
Seen (:func:`raco_training.fit.fit`, the pipeline of ``python -m raco_training fit``) and base
and RACO ``full`` are flown and scored on the unseen splits (``raco_py.Runtime.evaluate``:
paired deltas with the episode bootstrap ``ci95`` and the map-cluster bootstrap
``ci95_maps``). Every cell is one Ray task; a finished cell is cached under
``<out>/cells/<hash>/`` (written through a temporary folder and a rename) and never recomputed.
The report (``robustness.json``, one heat map SVG per metric, ``robustness.html`` and a
one-paragraph statement) is generated from the cells' numbers.
"""

from __future__ import annotations

import argparse
import hashlib
import html
import json
import math
import os
import pickle
import re
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from . import __version__
from .tables import REPO_ROOT

GRID_FORMAT = "raco-robustness-grid/1"
REPORT_FORMAT = "raco-robustness/1"
CELL_FORMAT = "raco-robustness-cell/1"
BASE_PARAMS = REPO_ROOT / "crates" / "raco-runtime" / "data" / "sim_hett_camera.toml"
SPLITS = ("val_unseen", "test_unseen")
METRICS = ("SR", "Zone-SR", "FVR")
LOWER_IS_BETTER = {"FVR"}
VARIANT = "full"
# The modules a cell's training runs (their bytes are part of every cell's hash; this module's
# report code is not, so a change to the figures does not retrain anything).
TRAINING_MODULES = ("__init__.py", "bundle.py", "fit.py", "hgb.py", "online.py", "selector.py", "sweeps.py", "tables.py")

# The loader's checks (crates/raco-runtime/src/world/params.rs, SimParams::check), repeated here
# so a bad grid is refused before anything runs or is written.
PROBABILITIES = {"p_far", "p_close_stop", "p_near_miss", "drift_base", "drift_per_lookalike", "drift_max"}
POSITIVE = {"camera_radius_m", "close_cap_m", "drift_distance_scale_m", "word_decay"}
BANDS = {"far_band_m", "near_miss_m", "wander_m"}

# The default grid: chosen from the simulator's design (what each parameter does and the
# committed value), before and without any val/test result of a sweep (docs/tasks/robustness-sweep.md).
# Pairs are [seen maps, unseen maps]; bands are [low, high] metres.
DEFAULT_GRID: dict[str, Any] = {
    "format": GRID_FORMAT,
    "axes": {
        # Stage 2's close-stop probability: the committed (fitted) value and about ±25 %, the
        # unseen value kept at the fitted ratio 0.7318 of the seen one. The middle level is the
        # camera file's own fit; the outer levels are those chosen around the disc file's
        # [0.608, 0.4449] (docs/tasks/robustness-grid-disc.json, that file's grid).
        "p_close_stop": {"p_close_stop": [[0.45, 0.3293], [0.6051, 0.4428], [0.75, 0.5489]]},
        # The near-miss band: the three bands of issue 15.
        "near_miss_m": {"near_miss_m": [[10.0, 30.0], [18.0, 40.0], [25.0, 50.0]]},
        # Look-alike drift: half, committed, double (base and per-look-alike together).
        "drift": {"drift_base": [0.05, 0.1, 0.2], "drift_per_lookalike": [0.035, 0.07, 0.14]},
        # Which neighbours count as look-alikes: half, committed, double the radius.
        "lookalike_radius_m": {"lookalike_radius_m": [30.0, 60.0, 120.0]},
        # The coarse goal's noise: half, committed, double.
        "goal_sigma_m": {"goal_sigma_m": [[5.0, 8.0], [10.0, 16.0], [20.0, 32.0]]},
        # Image-feature noise: half, committed, double.
        "obs_noise": {"obs_noise": [[0.125, 0.175], [0.25, 0.35], [0.5, 0.7]]},
    },
    # Every axis varied alone around the committed file...
    "one_at_a_time": ["p_close_stop", "near_miss_m", "drift", "lookalike_radius_m", "goal_sigma_m", "obs_noise"],
    # ... and the two axes expected to matter most, crossed: how often the backbone already
    # succeeds (RACO's headroom) and how often it drifts to a look-alike (what RACO corrects).
    "grids": [["p_close_stop", "drift"]],
}


class GridError(ValueError):
    """The grid cannot be swept (an unknown parameter, a value out of range, ...)."""


class CellFailed(RuntimeError):
    """A cell's task raised (the CLI: exit 2)."""


# --- the grid ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    name: str
    params: tuple[str, ...]
    levels: tuple[dict[str, Any], ...]  # one {param: value} per level
    default: int | None  # the level equal to the committed file, if any


@dataclass(frozen=True)
class Cell:
    id: str
    levels: dict[str, int]  # axis -> level index (every axis of the designs it belongs to)
    changes: dict[str, Any]  # param -> value, only those that differ from the committed file
    axis_of: dict[str, str]  # param -> axis
    text: str  # the parameter file


def base_values(text: str) -> dict[str, Any]:
    """The ``value`` of every parameter of a ``sim-hett/2`` file.

    >>> v = base_values(BASE_PARAMS.read_text())
    >>> v["near_miss_m"], v["drift_base"], v["stops_from_footprint"]
    ([18.0, 40.0], 0.1, False)
    """
    doc = tomllib.loads(text)
    if doc.get("format") != "sim-hett/2":
        raise GridError(f"the base parameter file's format is {doc.get('format')!r}, not sim-hett/2")
    return {name: p["value"] for name, p in doc["params"].items()}


def _as_value(param: str, committed: Any, value: Any, axis: str) -> Any:
    where = f"grid axis `{axis}`: parameter `{param}`"
    if isinstance(committed, bool):
        if not isinstance(value, bool):
            raise GridError(f"{where}: {value!r} is not true/false")
        return value
    if isinstance(committed, list):
        if not (isinstance(value, list) and len(value) == len(committed)):
            kind = "[low, high] band" if param in BANDS else "[seen, unseen] pair"
            raise GridError(f"{where}: {value!r} is not a {kind} (the committed value is {committed})")
        out = [_number(where, x) for x in value]
    else:
        out = [_number(where, value)]
    for x in out:
        if param in PROBABILITIES and not 0.0 <= x <= 1.0:
            raise GridError(f"{where}: {x} is not a probability in [0, 1]")
        if param in POSITIVE and not x > 0.0:
            raise GridError(f"{where}: {x} is not a finite value > 0")
        if x < 0.0:
            raise GridError(f"{where}: {x} is not a finite value >= 0")
    if param in BANDS and out[0] > out[1]:
        raise GridError(f"{where}: [{out[0]}, {out[1]}] is not an ordered band")
    return out if isinstance(committed, list) else out[0]


def _number(where: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise GridError(f"{where}: {x!r} is not a finite number")
    return float(x)


def parse_axes(grid: dict, base: dict[str, Any]) -> dict[str, Axis]:
    if not isinstance(grid, dict) or grid.get("format") != GRID_FORMAT:
        raise GridError(f"the grid's format is not {GRID_FORMAT}")
    unknown = set(grid) - {"format", "axes", "one_at_a_time", "grids", "comment"}
    if unknown:
        raise GridError(f"the grid has unknown keys: {', '.join(sorted(unknown))}")
    axes: dict[str, Axis] = {}
    for name, spec in (grid.get("axes") or {}).items():
        if not re.fullmatch(r"[a-z][a-z0-9_]*", name):
            raise GridError(f"grid axis `{name}`: an axis name is lower-case letters, digits and _")
        if not isinstance(spec, dict) or not spec:
            raise GridError(f"grid axis `{name}`: expected {{parameter: [level values]}}")
        counts = set()
        for param, values in spec.items():
            if param not in base:
                raise GridError(
                    f"grid axis `{name}`: unknown simulator parameter `{param}` "
                    f"(the base file has: {', '.join(sorted(base))})"
                )
            if not isinstance(values, list) or not values:
                raise GridError(f"grid axis `{name}`: parameter `{param}`: expected a list of level values")
            counts.add(len(values))
        if len(counts) != 1:
            raise GridError(f"grid axis `{name}`: every parameter needs the same number of levels")
        levels = []
        for i in range(counts.pop()):
            levels.append({p: _as_value(p, base[p], spec[p][i], name) for p in spec})
        default = next((i for i, lv in enumerate(levels) if all(lv[p] == base[p] for p in lv)), None)
        axes[name] = Axis(name, tuple(spec), tuple(levels), default)
    owner: dict[str, str] = {}
    for a in axes.values():
        for p in a.params:
            if p in owner:
                raise GridError(f"parameter `{p}` is on two axes: `{owner[p]}` and `{a.name}`")
            owner[p] = a.name
    return axes


def fmt_value(v: Any) -> str:
    """A value as cell ids, sources and labels show it.

    >>> fmt_value([10.0, 30.0]), fmt_value(0.45), fmt_value(True)
    ('[10, 30]', '0.45', 'true')
    """
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return f"{v:g}"


def level_label(axis: Axis, i: int) -> str:
    lv = axis.levels[i]
    return ", ".join(f"{p}={fmt_value(v)}" for p, v in lv.items())


def toml_value(v: Any) -> str:
    """TOML text of a value (floats always with a point: the loader reads f64).

    >>> toml_value([10.0, 30.0]), toml_value(0.45), toml_value(False)
    ('[10.0, 30.0]', '0.45', 'false')
    """
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(float(v))


def derive_file(base_text: str, changes: dict[str, Any], sources: dict[str, str]) -> str:
    """The base file with ``changes`` (param -> value) applied: each changed parameter's
    ``value`` and ``source`` lines replaced and its ``fit`` line (how calibrate-sim set the
    committed value, no longer true) dropped; every other byte kept.

    >>> t = derive_file(BASE_PARAMS.read_text(), {"near_miss_m": [10.0, 30.0]}, {"near_miss_m": "cell x"})
    >>> base_values(t)["near_miss_m"], tomllib.loads(t)["params"]["near_miss_m"]["source"]
    ([10.0, 30.0], 'cell x')
    """
    lines = base_text.splitlines(keepends=True)
    out: list[str] = []
    section = None
    seen: set[str] = set()
    for line in lines:
        m = re.match(r"\[params\.([a-z0-9_]+)\]\s*$", line)
        if m:
            section = m.group(1)
        elif line.startswith("["):
            section = None
        if section in changes:
            key = line.split("=", 1)[0].strip() if "=" in line else None
            if key == "value":
                out.append(f"value = {toml_value(changes[section])}\n")
                seen.add(section)
                continue
            if key == "source":
                out.append(f"source = {json.dumps(sources[section], ensure_ascii=False)}\n")
                continue
            if key == "fit":
                continue
        out.append(line)
    missing = set(changes) - seen
    if missing:
        raise GridError(f"the base parameter file has no value line for {', '.join(sorted(missing))}")
    text = "".join(out)
    values = base_values(text)
    for p, v in changes.items():
        if values[p] != v:  # the TOML written reads back as the value asked for
            raise GridError(f"parameter `{p}`: wrote {v!r}, read back {values[p]!r}")
    return text


def cells_of(grid: dict, base_text: str) -> tuple[dict[str, Axis], list[Cell]]:
    """Every distinct cell of the grid's designs, in a fixed order (one-at-a-time first).

    A cell is named by its levels that differ from the committed file, so the same simulator
    reached by two designs is one cell; the committed file itself is ``default``.

    >>> axes, cells = cells_of(DEFAULT_GRID, BASE_PARAMS.read_text())
    >>> len(cells), cells[0].id, cells[1].id
    (17, 'p_close_stop0', 'default')
    """
    base = base_values(base_text)
    axes = parse_axes(grid, base)
    designs: list[list[str]] = [[a] for a in grid.get("one_at_a_time") or []]
    for g in grid.get("grids") or []:
        if not isinstance(g, list) or len(g) != 2:
            raise GridError(f"grid design {g!r}: a grid crosses two axes")
        designs.append(list(g))
    if not designs:
        raise GridError("the grid has no designs (one_at_a_time, grids)")
    order: list[tuple[tuple[str, int], ...]] = []
    import itertools

    for d in designs:
        for a in d:
            if a not in axes:
                raise GridError(f"grid design names an unknown axis `{a}` (axes: {', '.join(axes)})")
        for combo in itertools.product(*(range(len(axes[a].levels)) for a in d)):
            key = tuple((a, i) for a, i in zip(d, combo) if i != axes[a].default)
            key = tuple(sorted(key))
            if key not in order:
                order.append(key)
    cells = []
    for key in order:
        cid = "+".join(f"{a}{i}" for a, i in key) or "default"
        changes: dict[str, Any] = {}
        axis_of: dict[str, str] = {}
        sources: dict[str, str] = {}
        for a, i in key:
            for p, v in axes[a].levels[i].items():
                axis_of[p] = a
                if v != base[p]:
                    changes[p] = v
                    sources[p] = f"robustness sweep cell {cid}: {a}={fmt_value(v) if len(axes[a].params) == 1 else level_label(axes[a], i)} (committed value {fmt_value(base[p])})"
        text = derive_file(base_text, changes, sources) if changes else base_text
        levels = {a: i for a, i in key}
        cells.append(Cell(cid, levels, changes, axis_of, text))
    return axes, cells


# --- one cell ----------------------------------------------------------------------------------


def code_version() -> dict:
    """What a cell's results depend on besides its inputs, cheaply and by content: the package
    versions, the sha256 of raco_training's training modules and of raco_py's compiled module
    (the runtime, the simulator and the scoring are in it). A commit that touches neither, a
    docs change or this module's report code, keeps every cached cell."""
    import raco_py
    import raco_py._native as native

    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in TRAINING_MODULES:
        h.update(name.encode() + b"\0" + (here / name).read_bytes() + b"\0")
    return {
        "raco_training": __version__,
        "raco_training_sources_sha256": h.hexdigest(),
        "raco_py": raco_py.__version__,
        "raco_py_native_sha256": hashlib.sha256(Path(native.__file__).read_bytes()).hexdigest(),
    }


def cell_hash(text: str, spec: dict) -> str:
    """sha256 over the parameter file's bytes and the canonical JSON of everything else the
    cell's result depends on (dataset, seeds, evaluation, code version).

    >>> spec = {"dataset": {"seed": 0, "scale": 0.03}}
    >>> cell_hash("a", spec) == cell_hash("a", dict(spec)), cell_hash("a", spec) == cell_hash("b", spec)
    (True, False)
    """
    h = hashlib.sha256()
    h.update(b"raco-robustness-cell/1\n")
    h.update(hashlib.sha256(text.encode()).digest())
    h.update(json.dumps(spec, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()


def _train_summary(report: dict) -> dict:
    online = report.get("online_check_calibration", {})
    return {
        "thresholds": report["thresholds"],
        "training_rows": report["training_rows"],
        "fallbacks": {k: report[k]["sweep"]["fallback"] for k in ("pre_stage", "boundary_gate", "terminal") if report[k]["sweep"].get("fallback")},
        "selector_calibration_top1": report["selector"]["calibration"]["top1_target_present"],
        "online_check_calibration": {
            "episodes": online.get("episodes"),
            "base_sr": online.get("base_sr"),
            "full_sr": online.get("variants", {}).get("full", {}).get("sr"),
        },
        "parity_max_abs_diff": max(report["parity_max_abs_diff"].values()),
    }


def run_cell(task: dict) -> dict:
    """Trains and evaluates one cell (a Ray task; also callable directly). Works in a temporary
    folder of its own and returns the cell's files as bytes, so the driver writes the cache
    whether or not the workers share its file system."""
    t0 = time.time()
    threads = int(task["threads"])
    os.environ["RAYON_NUM_THREADS"] = str(threads)  # before raco_py starts its pool
    import resource

    import torch

    # One torch thread whatever the worker count, so a bundle never depends on it.
    torch.set_num_threads(1)
    from .fit import fit
    from .tables import DataArgs, runtime

    spec = task["spec"]
    work = Path(tempfile.mkdtemp(prefix="raco-robustness-"))
    try:
        params = work / "sim_params.toml"
        params.write_text(task["text"])
        data = DataArgs(
            embedded_scale=spec["dataset"]["scale"],
            embedded_seed=spec["dataset"]["seed"],
            sim_seed=spec["sim_seed"],
            sim_params=params,
        )
        bundle = work / "bundle"
        report = fit(bundle, data, seed=spec["training_seed"], quick=spec["quick"])
        t_fit = time.time() - t0
        rt = runtime(data, bundle)
        identity = dict(rt.backbone_identity)
        splits = {}
        for split in spec["splits"]:
            ev = rt.evaluate(split, VARIANT, bootstrap=spec["bootstrap"], bootstrap_seed=spec["bootstrap_seed"])
            paired = ev["paired_vs_base"]
            splits[split] = {
                "episodes": len(ev["scores"]["base"]["episodes"]),
                "maps": next(iter(paired.values()))["maps"] if paired else 0,
                "metrics": {
                    m: {
                        "base": paired[m]["a"],
                        "raco": paired[m]["b"],
                        "delta": paired[m]["delta"],
                        "ci95": list(paired[m]["ci95"]),
                        "ci95_maps": list(paired[m]["ci95_maps"]),
                        **{k: paired[m][k] for k in ("a_only", "b_only", "mcnemar_p") if k in paired[m]},
                    }
                    for m in METRICS
                },
                "paired_vs_base": paired,
            }
        cell = {
            "format": CELL_FORMAT,
            "id": task["id"],
            "hash": task["hash"],
            "levels": task["levels"],
            "params": task["changes"],
            "sim_params_sha256": hashlib.sha256(task["text"].encode()).hexdigest(),
            "backbone_identity": identity,
            "spec": spec,
            "train": _train_summary(report),
            "splits": splits,
        }
        files: dict[str, bytes] = {"sim_params.toml": params.read_bytes()}
        for f in sorted(bundle.iterdir()):
            files[f"bundle/{f.name}"] = f.read_bytes()
        cost = {
            "wall_s": round(time.time() - t0, 2),
            "fit_s": round(t_fit, 2),
            "eval_s": round(time.time() - t0 - t_fit, 2),
            # A fresh worker per cell (max_calls=1): the process's peak is the cell's.
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "threads": threads,
            "task_argument_bytes": len(pickle.dumps(task)),
        }
        files_bytes = sum(len(b) for b in files.values())
        cost["files_bytes"] = files_bytes
        return {"cell": cell, "cost": cost, "files": files}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def write_cell(cells_dir: Path, result: dict) -> Path:
    """``cells/<hash>/`` through a temporary folder and a rename: a folder there is complete."""
    h = result["cell"]["hash"]
    final = cells_dir / h
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{h[:12]}-", dir=cells_dir))
    try:
        for name, data in result["files"].items():
            p = tmp / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        cell = dict(result["cell"], cost=result["cost"])
        (tmp / "cell.json").write_text(json.dumps(cell, indent=2) + "\n")
        os.chmod(tmp, 0o755)  # mkdtemp makes it private
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / "cell.json").is_file():
                raise
            shutil.rmtree(tmp)  # another sweep finished the same cell first
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


# --- the sweep ---------------------------------------------------------------------------------


def sweep(
    out: Path,
    grid: dict,
    base_file: Path = BASE_PARAMS,
    embedded_scale: float = 0.1,
    embedded_seed: int = 0,
    sim_seed: int = 0,
    training_seed: int = 17,
    quick: bool = False,
    bootstrap: int = 1000,
    bootstrap_seed: int = 0,
    splits: tuple[str, ...] = SPLITS,
    address: str | None = None,
    num_cpus: int | None = None,
    cpus_per_cell: int = 1,
    dry_run: bool = False,
) -> dict:
    base_text = Path(base_file).read_text()
    axes, cells = cells_of(grid, base_text)  # every refusal of the grid happens here
    for s in splits:
        if s not in ("val_seen", "val_unseen", "test_seen", "test_unseen"):
            raise GridError(f"split `{s}` is not an evaluation split (val_seen, val_unseen, test_seen, test_unseen)")
    spec = {
        "dataset": {"kind": "embedded", "seed": int(embedded_seed), "scale": float(embedded_scale)},
        "sim_seed": int(sim_seed),
        "training_seed": int(training_seed),
        "quick": bool(quick),
        "variant": VARIANT,
        "splits": list(splits),
        "bootstrap": int(bootstrap),
        "bootstrap_seed": int(bootstrap_seed),
        "torch_threads": 1,
        "code": code_version(),
    }
    hashes = {c.id: cell_hash(c.text, spec) for c in cells}
    if dry_run:
        for c in cells:
            print(f"{c.id}\t{hashes[c.id][:12]}\t" + ("; ".join(f"{p}={fmt_value(v)}" for p, v in c.changes.items()) or "committed file"))
        return {"cells": len(cells)}
    out = Path(out)
    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    for stale in cells_dir.glob(".tmp-*"):  # an interrupted sweep's unfinished cells
        shutil.rmtree(stale, ignore_errors=True)
    todo = [c for c in cells if not (cells_dir / hashes[c.id] / "cell.json").is_file()]
    log(f"sweep: {len(cells)} cells, {len(cells) - len(todo)} cached, {len(todo)} to compute")
    t0 = time.time()
    ray_info: dict[str, Any] = {}
    if todo:
        ray_info = _run_on_ray(todo, hashes, spec, cells_dir, address, num_cpus, cpus_per_cell)
    docs = {c.id: json.loads((cells_dir / hashes[c.id] / "cell.json").read_text()) for c in cells}
    report = build_report(grid, axes, cells, docs, spec, base_file, base_text)
    report["run"] = {
        "cells": len(cells),
        "cached": len(cells) - len(todo),
        "computed": len(todo),
        "wall_s": round(time.time() - t0, 1),
        "ray": ray_info,
        "note": "this block alone depends on the machine and the run; every other field is a function of the inputs",
    }
    write_outputs(out, report, axes, cells)
    return report


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _run_on_ray(todo: list[Cell], hashes: dict, spec: dict, cells_dir: Path, address: str | None, num_cpus: int | None, cpus_per_cell: int) -> dict:
    import ray

    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=cpus_per_cell, max_calls=1)(run_cell)
        pending = {}
        for c in todo:
            payload = {
                "id": c.id,
                "hash": hashes[c.id],
                "levels": c.levels,
                "changes": c.changes,
                "text": c.text,
                "spec": spec,
                "threads": cpus_per_cell,
            }
            pending[task.remote(payload)] = c.id
        done = 0
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                cid = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as e:
                    raise CellFailed(f"cell {cid} failed ({len(pending)} still running are abandoned; finished cells are cached): {e}") from e
                write_cell(cells_dir, result)
                done += 1
                sr = result["cell"]["splits"]
                log(
                    f"cell {cid} ({done}/{len(todo)}) in {result['cost']['wall_s']:.0f} s: "
                    + ", ".join(f"{s} ΔSR {100 * v['metrics']['SR']['delta']:+.1f} pp" for s, v in sr.items())
                )
        return {"address": address or "local", "cluster_cpus": ray.cluster_resources().get("CPU"), "cpus_per_cell": cpus_per_cell}
    finally:
        if started:
            ray.shutdown()


# --- the report --------------------------------------------------------------------------------


def verdict(ci: list[float], metric: str) -> str:
    """``helps`` / ``hurts`` / ``neutral`` from a 95 % interval of RACO − base (for FVR, lower
    is better, so an interval below 0 helps).

    >>> verdict([0.01, 0.05], "SR"), verdict([-0.02, 0.03], "SR"), verdict([-0.05, -0.01], "FVR")
    ('helps', 'neutral', 'helps')
    """
    lo, hi = ci
    if metric in LOWER_IS_BETTER:
        lo, hi = -hi, -lo
    if lo > 0:
        return "helps"
    if hi < 0:
        return "hurts"
    return "neutral"


def build_report(grid: dict, axes: dict[str, Axis], cells: list[Cell], docs: dict, spec: dict, base_file: Path, base_text: str) -> dict:
    out_cells = []
    for c in cells:
        d = docs[c.id]
        entry = {
            "id": c.id,
            "hash": d["hash"],
            "levels": {a: {"level": i, "value": level_label(axes[a], i)} for a, i in c.levels.items()},
            "params": c.changes,
            "sim_params_sha256": d["sim_params_sha256"],
            "backbone_identity": d["backbone_identity"],
            "train": d["train"],
            "splits": {s: {"episodes": v["episodes"], "maps": v["maps"], "metrics": v["metrics"]} for s, v in d["splits"].items()},
            "cost": d.get("cost"),
        }
        for s, v in entry["splits"].items():
            for m, r in v["metrics"].items():
                ep, mp = verdict(r["ci95"], m), verdict(r["ci95_maps"], m)
                # The statement's verdict needs both intervals: with a handful of maps per split
                # the map-cluster bootstrap alone can be narrower than the episode one.
                r["verdict"] = {"episodes": ep, "maps": mp, "both": ep if ep == mp else "neutral"}
        out_cells.append(entry)
    report = {
        "format": REPORT_FORMAT,
        "created_by": "python -m raco_training sweep",
        "base_params": {"file": str(base_file), "sha256": hashlib.sha256(base_text.encode()).hexdigest()},
        "seeds": {
            "embedded_seed": spec["dataset"]["seed"],
            "sim_seed": spec["sim_seed"],
            "training_seed": spec["training_seed"],
            "bootstrap_seed": spec["bootstrap_seed"],
        },
        "spec": spec,
        "code_revision": _revision(),
        "grid": grid,
        "metrics": list(METRICS),
        "splits": spec["splits"],
        "cells": out_cells,
    }
    report["statement"] = statement(report)
    return report


def _revision() -> str:
    from .bundle import code_revision

    return code_revision(REPO_ROOT)


def statement(report: dict) -> str:
    """One paragraph, from the numbers: per split, the cells where RACO full's SR gain over the
    frozen backbone has both 95 % intervals (episode and map-cluster bootstrap) above 0 (helps),
    both below 0 (hurts), or not (neutral); Zone-SR and FVR as counts."""
    cells = report["cells"]
    n = len(cells)

    def names(ids: list[str]) -> str:
        return ", ".join(ids) if ids else "none"

    parts = [
        f"Over {n} simulator cells (RACO retrained per cell on that cell's Train Seen, embedded scale "
        f"{report['spec']['dataset']['scale']:g}), RACO full against the frozen backbone, a cell counted as helped "
        "when both 95 % paired intervals (episode bootstrap and map-cluster bootstrap) lie above 0, hurt when both lie below 0, "
        "neutral otherwise."
    ]
    for s in report["splits"]:
        by: dict[str, list[str]] = {"helps": [], "neutral": [], "hurts": []}
        for c in cells:
            by[c["splits"][s]["metrics"]["SR"]["verdict"]["both"]].append(c["id"])
        others = []
        for m in report["metrics"]:
            if m == "SR":
                continue
            k = {"helps": 0, "neutral": 0, "hurts": 0}
            for c in cells:
                k[c["splits"][s]["metrics"][m]["verdict"]["both"]] += 1
            others.append(f"{m} better in {k['helps']}, neutral in {k['neutral']}, worse in {k['hurts']}")
        parts.append(
            f"On {s}, RACO helps SR in {len(by['helps'])} of {n} cells ({names(by['helps'])}), is neutral in "
            f"{len(by['neutral'])} ({names(by['neutral'])}) and hurts in {len(by['hurts'])} ({names(by['hurts'])}); "
            + "; ".join(others)
            + "."
        )
    base = report["base_params"]
    if base["sha256"] == hashlib.sha256(BASE_PARAMS.read_text().encode()).hexdigest():
        named = f"the committed {BASE_PARAMS.name}; `default` is the committed file."
    else:
        named = f"the base parameter file {Path(base['file']).name} (sha256 {base['sha256'][:12]}); `default` is that file."
    parts.append("A cell is named by the axis and level index (0 = lowest) of every value that differs from " + named)
    return " ".join(parts)


# --- SVG and HTML ------------------------------------------------------------------------------

CELL_W, CELL_H = 132, 58
HELP_RGB, HURT_RGB = (33, 102, 172), (178, 24, 43)  # blue: RACO better, red: RACO worse


def colour(benefit: float, limit: float) -> str:
    """White at 0, toward blue (RACO better) or red (worse), full at ``limit``.

    >>> colour(0.0, 1.0), colour(1.0, 1.0), colour(-2.0, 1.0)
    ('#ffffff', '#2166ac', '#b2182b')
    """
    t = max(-1.0, min(1.0, benefit / limit)) if limit > 0 else 0.0
    rgb = HELP_RGB if t >= 0 else HURT_RGB
    a = abs(t)
    return "#" + "".join(f"{round(255 + (c - 255) * a):02x}" for c in rgb)


def _pp(x: float) -> str:
    return f"{100 * x:+.1f}"


def _text(x: float, y: float, s: str, size: int = 11, anchor: str = "middle", weight: str = "normal") -> str:
    return (
        f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}" font-weight="{weight}" '
        f'font-family="sans-serif">{html.escape(s)}</text>'
    )


def _cell_svg(x: float, y: float, r: dict | None, metric: str, limit: float, label: str | None = None) -> list[str]:
    if r is None:
        return [f'<rect x="{x}" y="{y}" width="{CELL_W}" height="{CELL_H}" fill="#eeeeee" stroke="#999"/>']
    sign = -1.0 if metric in LOWER_IS_BETTER else 1.0
    v = r["verdict"]["both"]
    stroke = {"helps": ' stroke="#08306b" stroke-width="3"', "hurts": ' stroke="#67000d" stroke-width="3"'}.get(v, ' stroke="#999"')
    tip = (
        f"{metric}: base {100 * r['base']:.1f}, RACO {100 * r['raco']:.1f}, Δ {_pp(r['delta'])} pp; "
        f"episode CI [{_pp(r['ci95'][0])}, {_pp(r['ci95'][1])}], map CI [{_pp(r['ci95_maps'][0])}, {_pp(r['ci95_maps'][1])}]; {v}"
    )
    out = [
        f'<g><title>{html.escape(tip)}</title><rect x="{x}" y="{y}" width="{CELL_W}" height="{CELL_H}" '
        f'fill="{colour(sign * r["delta"], limit)}"{stroke}/>'
    ]
    cx = x + CELL_W / 2
    top = y + 14
    if label:
        out.append(_text(cx, top, label, 9))
        top += 12
    out.append(_text(cx, top + 2, f"{_pp(r['delta'])} pp", 13, weight="bold"))
    out.append(_text(cx, top + 15, f"ep [{_pp(r['ci95'][0])}, {_pp(r['ci95'][1])}]", 9))
    out.append(_text(cx, top + 26, f"map [{_pp(r['ci95_maps'][0])}, {_pp(r['ci95_maps'][1])}]", 9))
    out.append("</g>")
    return out


def heatmap_svg(report: dict, axes: dict[str, Axis], cells: list[Cell], metric: str) -> str:
    """One metric's heat map: per split, the one-at-a-time rows (an axis per row, its levels
    across) and each crossed grid (rows × columns), every cell Δ = RACO full − base in points
    with its episode and map-cluster 95 % intervals, and a colour legend."""
    by_id = {c["id"]: c for c in report["cells"]}
    key_of = {tuple(sorted(c.levels.items())): c.id for c in cells}

    def cell_for(assign: dict[str, int]) -> str | None:
        key = tuple(sorted((a, i) for a, i in assign.items() if i != axes[a].default))
        return key_of.get(key)

    vals = [abs(by_id[c.id]["splits"][s]["metrics"][metric]["delta"]) for c in cells for s in report["splits"]]
    limit = max(vals + [0.01])
    grid = report["grid"]
    ofat = list(grid.get("one_at_a_time") or [])
    crossed = [g for g in grid.get("grids") or []]
    left = 190
    ncol = max([len(axes[a].levels) for a in ofat] + [len(axes[g[1]].levels) for g in crossed] + [1])
    width = max(left + ncol * CELL_W + 40, 820)  # the legend's line needs about 800
    body: list[str] = []
    y = 70
    better = "lower" if metric in LOWER_IS_BETTER else "higher"
    for s in report["splits"]:
        body.append(_text(10, y, f"{s}: Δ{metric} (RACO full − base, points; {better} is better)", 14, "start", "bold"))
        y += 14
        if ofat:
            body.append(_text(10, y + 10, "one factor at a time (others at the committed value)", 10, "start"))
            y += 18
            for a in ofat:
                ax = axes[a]
                body.append(_text(left - 8, y + CELL_H / 2 + 4, a, 11, "end"))
                for i in range(len(ax.levels)):
                    cid = cell_for({a: i})
                    r = by_id[cid]["splits"][s]["metrics"][metric] if cid else None
                    lab = level_label(ax, i) if len(ax.params) == 1 else ", ".join(fmt_value(v) for v in ax.levels[i].values())
                    lab = lab.split("=", 1)[-1] if len(ax.params) == 1 else lab
                    body += _cell_svg(left + i * CELL_W, y, r, metric, limit, lab + (" (committed)" if i == ax.default else ""))
                y += CELL_H + 4
            y += 10
        for ra, ca in crossed:
            rx, cx_ = axes[ra], axes[ca]
            body.append(_text(10, y + 10, f"{ra} (rows) × {ca} (columns)", 10, "start"))
            y += 18
            for j in range(len(cx_.levels)):
                lab = ", ".join(fmt_value(v) for v in cx_.levels[j].values())
                body.append(_text(left + j * CELL_W + CELL_W / 2, y + 8, lab + (" *" if j == cx_.default else ""), 9))
            y += 14
            for i in range(len(rx.levels)):
                lab = ", ".join(fmt_value(v) for v in rx.levels[i].values())
                body.append(_text(left - 8, y + CELL_H / 2 + 4, lab + (" *" if i == rx.default else ""), 9, "end"))
                for j in range(len(cx_.levels)):
                    cid = cell_for({ra: i, ca: j})
                    r = by_id[cid]["splits"][s]["metrics"][metric] if cid else None
                    body += _cell_svg(left + j * CELL_W, y, r, metric, limit)
                y += CELL_H + 4
            body.append(_text(10, y + 10, "* committed value", 9, "start"))
            y += 24
        y += 16
    # Legend: a colour bar from −limit to +limit in benefit, labelled in Δ.
    legend = [_text(10, 20, f"Δ{metric}: RACO full − base on the unseen splits, with 95 % paired intervals", 14, "start", "bold")]
    lx, ly, lw = 10, 34, 300
    steps = 20
    for k in range(steps):
        b = -limit + (k + 0.5) * 2 * limit / steps
        legend.append(f'<rect x="{lx + k * lw / steps:.1f}" y="{ly}" width="{lw / steps + 0.5:.1f}" height="12" fill="{colour(b, limit)}"/>')
    sign = -1 if metric in LOWER_IS_BETTER else 1
    for b, anchor in ((-limit, "start"), (0.0, "middle"), (limit, "end")):
        legend.append(_text(lx + (b + limit) / (2 * limit) * lw, ly + 24, f"{_pp(sign * b)} pp", 9, anchor))
    legend.append(
        _text(lx + lw + 10, ly + 10, "blue: RACO better, red: worse; thick border: both CIs exclude 0", 10, "start")
    )
    height = y + 10
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}">\n'
        f'<rect width="{width}" height="{height}" fill="white"/>\n' + "\n".join(legend + body) + "\n</svg>\n"
    )


def metric_file(metric: str) -> str:
    """The heat map's file name.

    >>> metric_file("Zone-SR")
    'heatmap_delta_zone_sr.svg'
    """
    return "heatmap_delta_" + metric.lower().replace("-", "_") + ".svg"


def html_page(report: dict, svgs: dict[str, str]) -> str:
    rows = []
    for c in report["cells"]:
        tds = [html.escape(c["id"]), html.escape("; ".join(f"{p}={fmt_value(v)}" for p, v in c["params"].items()) or "committed file")]
        for s in report["splits"]:
            r = c["splits"][s]["metrics"]["SR"]
            tds.append(
                f"{_pp(r['delta'])} ep [{_pp(r['ci95'][0])}, {_pp(r['ci95'][1])}] "
                f"map [{_pp(r['ci95_maps'][0])}, {_pp(r['ci95_maps'][1])}] {r['verdict']['both']}"
            )
        tds.append(c["hash"][:12])
        rows.append("<tr>" + "".join(f"<td>{t}</td>" for t in tds) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in ["cell", "changed parameters"] + [f"ΔSR {s}, pp (95 % CIs)" for s in report["splits"]] + ["hash"])
    figs = "\n".join(f"<figure>{svg}<figcaption>{html.escape(m)}</figcaption></figure>" for m, svg in svgs.items())
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>RACO robustness map</title>
<style>body{{font-family:sans-serif;max-width:1400px;margin:1em auto}}td,th{{border:1px solid #ccc;padding:2px 6px;font-size:12px}}table{{border-collapse:collapse}}</style>
</head><body>
<h1>RACO robustness map</h1>
<p>{html.escape(report['statement'])}</p>
<p>Seeds: {html.escape(json.dumps(report['seeds']))}; code {html.escape(json.dumps(report['spec']['code']))};
base parameter file sha256 {report['base_params']['sha256']}. Numbers in robustness.json.</p>
{figs}
<h2>Cells</h2>
<table><tr>{head}</tr>
{chr(10).join(rows)}
</table>
</body></html>
"""


def write_outputs(out: Path, report: dict, axes: dict[str, Axis], cells: list[Cell]) -> None:
    svgs = {m: heatmap_svg(report, axes, cells, m) for m in report["metrics"]}
    files = {metric_file(m): svg for m, svg in svgs.items()}
    report["figures"] = {m: metric_file(m) for m in report["metrics"]}
    files["robustness.json"] = json.dumps(report, indent=2) + "\n"
    files["robustness.html"] = html_page(report, svgs)
    files["statement.txt"] = report["statement"] + "\n"
    for name, text in files.items():
        tmp = out / (name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, out / name)


# --- the command -------------------------------------------------------------------------------


def add_parser(sub: Any) -> None:
    s = sub.add_parser("sweep", help="robustness map: retrain and evaluate RACO per simulator cell, one Ray task a cell")
    s.add_argument("--out", required=True, type=Path, metavar="DIR", help="report folder; cells are cached in DIR/cells/<hash>/")
    s.add_argument("--grid", type=Path, metavar="FILE", help=f"grid JSON ({GRID_FORMAT}; default: the built-in grid, --print-grid)")
    s.add_argument("--print-grid", action="store_true", help="print the default grid as JSON and exit")
    s.add_argument("--dry-run", action="store_true", help="check the grid and list its cells (id, hash, changes) without running")
    s.add_argument("--base-params", type=Path, default=BASE_PARAMS, metavar="FILE", help="the parameter file cells derive from (default: the committed sim_hett_camera.toml, the compiled-in default)")
    s.add_argument("--embedded-scale", type=float, default=0.1, metavar="S", help="scale of the embedded dataset (default 0.1)")
    s.add_argument("--embedded-seed", type=int, default=0, metavar="N", help="seed of the embedded dataset (default 0)")
    s.add_argument("--sim-seed", type=int, default=0, metavar="N", help="seed of the simulated backbone (default 0)")
    s.add_argument("--seed", type=int, default=17, metavar="N", help="training seed (default 17, as fit)")
    s.add_argument("--quick", action="store_true", help="2 selector epochs instead of 8 (as fit --quick)")
    s.add_argument("--bootstrap", type=int, default=1000, metavar="N", help="bootstrap samples of the paired intervals (default 1000)")
    s.add_argument("--bootstrap-seed", type=int, default=0, metavar="N")
    s.add_argument("--splits", default=",".join(SPLITS), metavar="A,B", help="evaluation splits (default val_unseen,test_unseen)")
    s.add_argument("--address", metavar="ADDR", help="an existing Ray cluster: auto or ray://HOST:PORT (default: a local instance)")
    s.add_argument("--num-cpus", type=int, metavar="N", help="CPUs of the local Ray instance (default: this machine's cores)")
    s.add_argument("--cpus-per-cell", type=int, default=1, metavar="N", help="CPUs a cell's task asks for (default 1; results do not depend on it)")


def main(args: argparse.Namespace) -> int:
    if args.print_grid:
        print(json.dumps(DEFAULT_GRID, indent=2))
        return 0
    try:
        if args.grid is not None:
            try:
                grid = json.loads(args.grid.read_text())
            except json.JSONDecodeError as e:
                raise GridError(f"{args.grid}: not JSON: {e}") from None
        else:
            grid = DEFAULT_GRID
        if args.cpus_per_cell < 1 or (args.num_cpus is not None and args.num_cpus < 1):
            raise GridError("--cpus-per-cell and --num-cpus must be at least 1")
        if not args.embedded_scale > 0:
            raise GridError(f"--embedded-scale {args.embedded_scale} is not > 0")
        sweep(
            args.out,
            grid,
            base_file=args.base_params,
            embedded_scale=args.embedded_scale,
            embedded_seed=args.embedded_seed,
            sim_seed=args.sim_seed,
            training_seed=args.seed,
            quick=args.quick,
            bootstrap=args.bootstrap,
            bootstrap_seed=args.bootstrap_seed,
            splits=tuple(s for s in args.splits.split(",") if s),
            address=args.address,
            num_cpus=args.num_cpus,
            cpus_per_cell=args.cpus_per_cell,
            dry_run=args.dry_run,
        )
    except (GridError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except CellFailed as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not args.dry_run:
        print((Path(args.out) / "statement.txt").read_text(), end="")
    return 0
