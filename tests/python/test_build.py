"""The workspace's three builds enable the same features of every shared dependency.

`make run` builds `raco-cli` alone, `make setup` builds `raco-py` through maturin, `make test` runs
`cargo test --workspace`. Cargo resolves features per build; where one build enables a feature of a
dependency that another does not, that dependency and everything above it get another unit hash
and are compiled again, so the three builds stop sharing `target/`. `crates/workspace-hack` enables
the union in every build. This test asks `cargo tree` for each build's packages and features and
names every package whose features differ, with the builds and features to add to
`crates/workspace-hack/Cargo.toml`.
"""
from __future__ import annotations

import shutil
import subprocess

import pytest

from conftest import REPO

BUILDS = {
    "raco-cli (make run)": ["-p", "raco-cli", "-e", "normal,build"],
    "raco-py (maturin, make setup)": ["-p", "raco-py", "-e", "normal,build"],
    "cargo test --workspace (make test)": ["--workspace", "-e", "normal,build,dev"],
}


def features(args: list[str]) -> dict[str, frozenset[str]]:
    """`package version` -> its enabled features, for one build's dependency graph (the
    workspace's own crates left out)."""
    out = subprocess.run(
        ["cargo", "tree", "--locked", "--offline", "--prefix", "none", "-f", "{p} [{f}]", *args],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    found: dict[str, frozenset[str]] = {}
    for line in out.splitlines():
        line = line.replace(" (*)", "").replace(" (proc-macro)", "").strip()
        if not line or f"({REPO}" in line:
            continue
        package, _, rest = line.partition(" [")
        feats = frozenset(f for f in rest.rstrip("]").split(",") if f)
        # One package at one version may appear twice (host and target): keep the union, as
        # the difference between builds is what matters here.
        found[package] = found.get(package, frozenset()) | feats
    return found


@pytest.mark.skipif(shutil.which("cargo") is None, reason="cargo is not on PATH")
def test_every_build_enables_the_same_features_of_each_shared_dependency() -> None:
    graphs = {name: features(args) for name, args in BUILDS.items()}
    shared = set.intersection(*(set(g) for g in graphs.values()))
    # The check must see the big shared tree, not an empty one (cargo tree's output format).
    assert {"serde_json", "rayon", "geo", "parry3d-f64"} <= {p.split(" ")[0] for p in shared}
    drift = []
    for package in sorted(set.union(*(set(g) for g in graphs.values()))):
        seen = {name: g[package] for name, g in graphs.items() if package in g}
        if len(set(seen.values())) > 1:
            union = frozenset().union(*seen.values())
            drift.append(
                f"{package}: "
                + "; ".join(f"{name} lacks {sorted(union - f)}" for name, f in seen.items() if f != union)
            )
    assert not drift, (
        "the builds enable different features (add them to crates/workspace-hack/Cargo.toml):\n  "
        + "\n  ".join(drift)
    )
