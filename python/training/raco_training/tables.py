"""Feature tables from `raco-cli features`, and the calibration part of Train Seen.

The rows are the runtime's own feature code (Rust), exported with offline labels built from
ground truth after the frozen-backbone runs (`crates/raco-runtime/src/offline.rs` defines every
file and label). Nothing here recomputes a feature.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bundle import schema_hash

REPO_ROOT = Path(__file__).resolve().parents[3]

# Per-episode arrays and per-row arrays written by `offline::write_tables`.
EPISODE_ARRAYS = ("ne", "s0", "c0", "teacher_class", "y_boundary", "selector_mask", "selector_target")
ROW_ARRAYS = ("ranker_group", "ranker_class", "terminal_group", "terminal_outcome")
FEATURE_TABLES = ("pre_gate", "pre_ranker", "boundary_gate", "terminal", "selector")


class CliError(RuntimeError):
    pass


def find_cli(explicit: str | None = None) -> str:
    """`--cli`, else `$RACO_CLI`, else the release build of this checkout, else `raco-cli` on PATH."""
    if explicit:
        return explicit
    env = os.environ.get("RACO_CLI")
    if env:
        return env
    built = REPO_ROOT / "target" / "release" / "raco-cli"
    if built.is_file():
        return str(built)
    on_path = shutil.which("raco-cli")
    if on_path:
        return on_path
    raise CliError(
        "raco-cli not found: pass --cli PATH, set RACO_CLI, or build it with "
        "`cargo build --release -p raco-cli`"
    )


@dataclass(frozen=True)
class DataArgs:
    """Which dataset and backbone noise `raco-cli` runs on (passed through unchanged)."""

    data: str | None = None
    embedded_scale: float | None = None
    embedded_seed: int | None = None
    sim_seed: int = 0

    def cli_args(self) -> list[str]:
        args: list[str] = []
        if self.data is not None:
            args += ["--data", str(self.data)]
        if self.embedded_scale is not None:
            args += ["--embedded-scale", repr(float(self.embedded_scale))]
        if self.embedded_seed is not None:
            args += ["--embedded-seed", str(int(self.embedded_seed))]
        args += ["--sim-seed", str(int(self.sim_seed))]
        return args


def run_features(cli: str, out: Path, data: DataArgs, bundle: Path | None, variant: str = "base") -> None:
    """`raco-cli features --split train_seen --variant V` into `out`, without a bundle or with a
    partial one (whose models then act as the variant says, or run in shadow mode)."""
    cmd = [cli, "features", "--split", "train_seen", "--variant", variant, "--out", str(out)]
    cmd += ["--no-bundle"] if bundle is None else ["--bundle", str(bundle)]
    cmd += data.cli_args()
    print("$ " + " ".join(cmd), file=sys.stderr)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        raise CliError(f"cannot run {cli}: {e}") from e
    if proc.returncode != 0:
        raise CliError(
            f"`{' '.join(cmd)}` failed with exit code {proc.returncode}:\n{proc.stderr.strip()}"
        )
    if proc.stdout.strip():
        print(proc.stdout.strip(), file=sys.stderr)


@dataclass
class Tables:
    """One `raco-cli features` export: feature matrices, labels and `tables.json`."""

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


def load_tables(folder: Path) -> Tables:
    folder = Path(folder)
    meta = json.loads((folder / "tables.json").read_text())
    features: dict[str, list[str]] = {}
    arrays: dict[str, np.ndarray] = {}
    for name in FEATURE_TABLES:
        t = meta["tables"][name]
        feats = list(t["features"])
        # The hash the runtime wrote must be the one this package writes into manifests.
        if schema_hash(feats) != t["schema_hash"]:
            raise ValueError(
                f"{folder / 'tables.json'}: schema hash of table {name} is {t['schema_hash']}, "
                f"this package computes {schema_hash(feats)}"
            )
        features[name] = feats
        a = np.load(folder / t["file"])
        if list(a.shape) != list(t["shape"]):
            raise ValueError(f"{folder / t['file']}: shape {a.shape}, tables.json says {t['shape']}")
        arrays[name] = a
    for name in EPISODE_ARRAYS + ROW_ARRAYS:
        arrays[name] = np.load(folder / f"{name}.npy")
    ids = list(meta["episode_ids"])
    n = len(ids)
    for name in EPISODE_ARRAYS:
        if arrays[name].shape[0] != n:
            raise ValueError(f"{folder / (name + '.npy')}: {arrays[name].shape[0]} rows for {n} episodes")
    if arrays["ranker_group"].shape[0] != arrays["pre_ranker"].shape[0]:
        raise ValueError(f"{folder}: ranker_group and pre_ranker differ in length")
    if arrays["terminal_group"].shape[0] != arrays["terminal"].shape[0]:
        raise ValueError(f"{folder}: terminal_group and terminal differ in length")
    return Tables(folder=folder, meta=meta, episode_ids=ids, features=features, arrays=arrays)


def calibration_mask(episode_ids: list[str], seed: int, fraction: float = 0.2) -> np.ndarray:
    """A deterministic ~`fraction` of episodes: sha256 of the seed and the episode id → uniform.

    Hashing the id (not the row order) keeps an episode's part the same whatever else the
    dataset holds or how it is ordered.
    """
    u = np.empty(len(episode_ids))
    for i, eid in enumerate(episode_ids):
        h = hashlib.sha256(f"raco-calibration/{seed}/{eid}".encode()).digest()
        u[i] = int.from_bytes(h[:8], "big") / 2.0**64
    return u < fraction


def clean(x: np.ndarray) -> np.ndarray:
    """float32 with NaN and ±inf replaced by 0 (paper S1.2: invalid values are zero)."""
    x = np.asarray(x, dtype=np.float32)
    return np.where(np.isfinite(x), x, np.float32(0.0)).astype(np.float32)
