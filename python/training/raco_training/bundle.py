"""The model bundle RACO's runtime loads: `manifest.json` beside the ONNX files.

The manifest format is the contract documented in `crates/raco-runtime/src/bundle.rs`; the
runtime refuses unknown keys, a feature list that differs from its own, a schema hash that does
not match its list and a file whose sha256 changed, so everything here is computed, never typed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

BUNDLE_FORMAT = "raco-bundle/1"
FEATURES_TAG = "raco-features/1"


def schema_hash(features: list[str]) -> str:
    """The runtime's `bundle::schema_hash`: sha256 of a version line and the ordered names.

    >>> schema_hash(["t0", "t1", "t2"])  # raco_runtime::bundle::schema_hash gives the same
    'd1ef8967db58904e'
    """
    return hashlib.sha256((FEATURES_TAG + "\n" + "\n".join(features)).encode()).hexdigest()[:16]


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def code_revision(repo: Path) -> str:
    """The short commit, with `-dirty` when tracked files differ from it (the bundle was then
    trained by code that commit does not hold exactly)."""
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=7", "--exclude=*"],
            cwd=repo,
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def model_entry(folder: Path, file: str, kind: str, features: list[str], max_candidates: int | None = None) -> dict:
    """One `models.<name>` entry for a file already written into `folder`."""
    entry = {
        "file": file,
        "kind": kind,
        "features": list(features),
        "schema_hash": schema_hash(features),
        "sha256": sha256_file(folder / file),
    }
    if max_candidates is not None:
        entry["max_candidates"] = int(max_candidates)
    return entry


def write_json(path: Path, doc: object) -> None:
    """Pretty JSON with a final newline, written through a temporary file and a rename."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)


def write_manifest(folder: Path, models: dict, thresholds: dict, provenance: dict, backbone: dict | None = None) -> Path:
    """``manifest.json`` of a bundle; ``backbone`` is the identity of the backbone it was
    trained for (``raco_py.Runtime.backbone_identity``), which the runtime checks every run
    against."""
    for name, value in thresholds.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ValueError(f"threshold {name} is not a number: {value!r}")
    manifest = {
        "format": BUNDLE_FORMAT,
        "models": models,
        "thresholds": {k: float(v) for k, v in thresholds.items()},
        "provenance": provenance,
    }
    if backbone is not None:
        manifest["backbone"] = {"kind": str(backbone["kind"]), "name": str(backbone["name"]), "sha256": backbone.get("sha256")}
    path = Path(folder) / "manifest.json"
    write_json(path, manifest)
    return path


def publish(staging: Path, out: Path) -> None:
    """Moves a finished bundle folder into place, so `out` never holds half a bundle."""
    staging, out = Path(staging), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    old = out.with_name(out.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if out.exists():
        os.replace(out, old)
    os.replace(staging, out)
    if old.exists():
        shutil.rmtree(old)
