"""Feature tables from the runtime through `raco_py`, and the calibration part of Train Seen.

The rows are the runtime's own feature code (Rust), returned with offline labels built from
ground truth after the runs (`crates/raco-runtime/src/offline.rs` defines every table and
label; `raco-cli features` writes the same arrays as .npy). Nothing here recomputes a feature.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .bundle import schema_hash

REPO_ROOT = Path(__file__).resolve().parents[3]

# Per-episode arrays and per-row arrays written by `offline::write_tables`.
EPISODE_ARRAYS = ("ne", "s0", "c0", "teacher_class", "y_boundary", "selector_mask", "selector_target")
ROW_ARRAYS = ("ranker_group", "ranker_class", "terminal_group", "terminal_outcome")
FEATURE_TABLES = ("pre_gate", "pre_ranker", "boundary_gate", "terminal", "selector")


@dataclass(frozen=True)
class DataArgs:
    """Which dataset and backbone the runtime runs on. ``backbone`` is what ``raco_py.Runtime``
    takes: ``"simulated"`` (seeded by ``sim_seed``), ``"replay:FILE"`` (recorded outputs of
    Train Seen flights) or a Python object following ``raco_py.Backbone``; the bundle is
    trained for, and bound to, that backbone. ``sim_params`` is the simulated backbone's
    parameter file (``sim-hett/2``; None: the compiled-in ``sim_hett_camera.toml``): the backbone's
    identity, and so the bundle's binding, is the sha256 of that file's bytes.

    >>> DataArgs(embedded_scale=0.03).cli_args()  # the same data for raco-cli
    ['--embedded-scale', '0.03', '--sim-seed', '0']
    >>> DataArgs(data="citynav", sim_seed=3, backbone="replay:bb.jsonl").cli_args()
    ['--data', 'citynav', '--sim-seed', '3', '--backbone', 'replay:bb.jsonl']
    >>> DataArgs(embedded_scale=0.03, sim_params="cell.toml").cli_args()
    ['--embedded-scale', '0.03', '--sim-seed', '0', '--sim-params', 'cell.toml']
    """

    data: str | None = None
    embedded_scale: float | None = None
    embedded_seed: int | None = None
    sim_seed: int = 0
    backbone: Any = "simulated"
    sim_params: str | Path | None = None

    def cli_args(self) -> list[str]:
        args: list[str] = []
        if self.data is not None:
            args += ["--data", str(self.data)]
        if self.embedded_scale is not None:
            args += ["--embedded-scale", repr(float(self.embedded_scale))]
        if self.embedded_seed is not None:
            args += ["--embedded-seed", str(int(self.embedded_seed))]
        args += ["--sim-seed", str(int(self.sim_seed))]
        if isinstance(self.backbone, str) and self.backbone != "simulated":
            args += ["--backbone", self.backbone]
        if self.sim_params is not None:
            args += ["--sim-params", str(self.sim_params)]
        return args


@dataclass
class Tables:
    """One set of training tables (from `raco_py`, or a `raco-cli features` folder): feature
    matrices, labels and their metadata."""

    folder: Path
    meta: dict
    episode_ids: list[str]
    features: dict[str, list[str]]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ids)


_DATASETS: dict = {}


def open_dataset(data: DataArgs):
    """The `raco_py` dataset of `data`, loaded once per process."""
    import raco_py

    key = (data.data, data.embedded_scale, data.embedded_seed)
    if key not in _DATASETS:
        if data.data is not None:
            _DATASETS[key] = raco_py.Dataset.load(str(data.data))
        else:
            kw = {}
            if data.embedded_scale is not None:
                kw["scale"] = float(data.embedded_scale)
            if data.embedded_seed is not None:
                kw["seed"] = int(data.embedded_seed)
            _DATASETS[key] = raco_py.Dataset.embedded(**kw)
    return _DATASETS[key]


def compute_tables(data: DataArgs, bundle: Path | None, variant: str = "base") -> Tables:
    """Train Seen feature tables and offline labels straight from the runtime (`raco_py`): runs of
    `variant` with the (possibly partial) `bundle`, the same arrays `raco-cli features` writes.

    >>> t = compute_tables(DataArgs(embedded_scale=0.03), None)
    >>> t.n_episodes, t["pre_gate"].shape == (t.n_episodes, len(t.features["pre_gate"]))
    (656, True)
    """
    import raco_py

    rt = runtime(data, bundle)
    d = rt.feature_tables("train_seen", variant)
    features = {name: list(d["features"][name]) for name in FEATURE_TABLES}
    for name, feats in features.items():
        if schema_hash(feats) != d["schema_hash"][name]:
            raise ValueError(
                f"raco_py: schema hash of table {name} is {d['schema_hash'][name]}, this package computes {schema_hash(feats)}"
            )
    arrays = {name: d["selector_tokens"] if name == "selector" else d[name] for name in FEATURE_TABLES}
    for name in EPISODE_ARRAYS + ROW_ARRAYS:
        arrays[name] = d[name]
    label = f"raco_py:{variant}" + ("" if bundle is None else f":{bundle}")
    return Tables(folder=Path(label), meta=dict(d["meta"]), episode_ids=list(d["episode_ids"]), features=features, arrays=arrays)


def runtime(data: DataArgs, bundle: Path | None):
    """The ``raco_py.Runtime`` of ``data``'s dataset and backbone, with ``bundle`` (or none)."""
    import raco_py

    return raco_py.Runtime(
        open_dataset(data),
        bundle=None if bundle is None else str(bundle),
        backbone=data.backbone,
        sim_seed=int(data.sim_seed),
        sim_params=None if data.sim_params is None else str(data.sim_params),
    )


def calibration_mask(episode_ids: list[str], seed: int, fraction: float = 0.2) -> np.ndarray:
    """A deterministic ~`fraction` of episodes: sha256 of the seed and the episode id → uniform.

    Hashing the id (not the row order) keeps an episode's part the same whatever else the
    dataset holds or how it is ordered.

    >>> ids = [f"('m', {i}, 0)" for i in range(1000)]
    >>> cal = calibration_mask(ids, seed=17)
    >>> int(cal.sum()), bool(calibration_mask(ids[::-1], seed=17)[::-1].tolist() == cal.tolist())
    (199, True)
    """
    u = np.empty(len(episode_ids))
    for i, eid in enumerate(episode_ids):
        h = hashlib.sha256(f"raco-calibration/{seed}/{eid}".encode()).digest()
        u[i] = int.from_bytes(h[:8], "big") / 2.0**64
    return u < fraction


def clean(x: np.ndarray) -> np.ndarray:
    """float32 with NaN and ±inf replaced by 0 (paper S1.2: invalid values are zero).

    >>> clean(np.array([1.5, np.nan, -np.inf]))
    array([1.5, 0. , 0. ], dtype=float32)
    """
    x = np.asarray(x, dtype=np.float32)
    return np.where(np.isfinite(x), x, np.float32(0.0)).astype(np.float32)
