"""Shared fixtures: the raco-cli binary, a small synthetic dataset, the reference module."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import lguvi_reference as ref  # noqa: E402

# Imported by test_raco_py_doctests.py (which skips without raco_py), not by --doctest-modules.
collect_ignore = ["typing_usage.py"]

SYNTH_SEED = 5
SYNTH_SCALE = "0.03"


def _find_binary() -> Path | None:
    env = os.environ.get("RACO_CLI")
    if env:
        return Path(env)
    for profile in ("release", "debug"):
        p = REPO / "target" / profile / "raco-cli"
        if p.exists():
            return p
    return None


@pytest.fixture(scope="session")
def raco_cli() -> Path:
    """Path of the raco-cli binary: $RACO_CLI, target/release, target/debug, else build it once."""
    p = _find_binary()
    if p is None:
        subprocess.run(["cargo", "build", "--release", "-p", "raco-cli"], cwd=REPO, check=True)
        p = REPO / "target" / "release" / "raco-cli"
    if not p.exists():
        pytest.fail(f"raco-cli binary not found at {p}")
    return p


def run_cli(binary: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [str(binary), *map(str, args)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\n"
                    f"stderr:\n{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="session")
def synth_data(raco_cli, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "data"
    run_cli(raco_cli, "synth", "--out", out, "--seed", SYNTH_SEED, "--scale", SYNTH_SCALE)
    assert (out / "cityrefer" / "objects.json").exists()
    return out


@pytest.fixture(scope="session")
def ref_maps(synth_data):
    return ref.load_objects(synth_data)


@pytest.fixture(scope="session")
def ref_splits(synth_data, ref_maps):
    """split -> (records_read, episodes, lguvi records) from the reference builder."""
    out = {}
    for split in ref.SPLITS:
        _, read, episodes, records = ref.build_split(synth_data, split, maps=ref_maps)
        out[split] = (read, episodes, records)
    return out
