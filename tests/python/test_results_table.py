"""python/tools/results_table.py copies seeds.md's every-variant tables into the README unchanged."""
from __future__ import annotations

import sys
from pathlib import Path

from conftest import REPO, run_cli

sys.path.insert(0, str(REPO / "python" / "tools"))
import results_table  # noqa: E402


def test_the_every_variant_tables_of_seeds_md_are_copied_cell_for_cell(raco_cli, tmp_path: Path) -> None:
    out = tmp_path / "s"
    run_cli(raco_cli, "-q", "seeds", "--embedded-scale", "0.03", "--bootstrap", "50", "--world-seeds", "0",
            "--sim-seeds", "0", "--bundles", REPO / "models" / "embedded", "--also", "pre-only,nearest-type",
            "--out", out)
    md = (out / "seeds.md").read_text()
    body = results_table.render_seeds_all(md)
    assert body is not None
    # Every table row of the two sections is seeds.md's own line.
    rows = [line for line in body.splitlines() if line.startswith("|")]
    assert rows and all(line in md.splitlines() for line in rows)
    assert any(line.startswith("| nearest-type | test_unseen | 1 |") for line in rows)
    assert "**Over seeds: raco-full's margin over each map-aware heuristic**" in body
    # Only the every-variant and margin sections: not the per-cell table.
    assert "every cell" not in body
    readme = f"a\n{results_table.SEEDS_ALL_BEGIN}\nold\n{results_table.SEEDS_ALL_END}\nb\n"
    new = results_table.replace_between(readme, results_table.SEEDS_ALL_BEGIN, results_table.SEEDS_ALL_END, body)
    assert new.startswith("a\n") and new.endswith("\nb\n") and "old" not in new
    # A seeds.md without --also has no such tables.
    assert results_table.render_seeds_all(md.split("### Over seeds: every variant")[0]) is None


def test_the_learned_grid_is_copied_with_its_summary_and_a_simulated_grid_is_not_taken_for_it(raco_cli, tmp_path: Path) -> None:
    out = tmp_path / "l"
    run_cli(raco_cli, "-q", "seeds", "--backbone", "learned", "--learned", REPO / "models" / "learned-hett",
            "--embedded-scale", "0.03", "--bootstrap", "50", "--world-seeds", "0", "--sim-seeds", "0",
            "--also", "nearest-type+geometry-terminal", "--out", out)
    md = (out / "seeds.md").read_text()
    body = results_table.render_seeds_learned(md)
    assert body is not None
    rows = [line for line in body.splitlines() if line.startswith("|")]
    assert rows and all(line in md.splitlines() for line in rows)
    assert body.startswith(f"**{results_table.SEEDS_SUMMARY}**")
    # One cell per bundle of the committed folder (raco/ and raco-t18/, training seeds 17 and 18).
    assert any(line.startswith("| test_unseen | 2 |") for line in rows)
    assert "**Over seeds: raco-full's margin over each map-aware heuristic**" in body
    assert "every cell" not in body
    # The simulated grid's seeds.md is not a learned one.
    sim = tmp_path / "s"
    run_cli(raco_cli, "-q", "seeds", "--embedded-scale", "0.03", "--bootstrap", "50", "--world-seeds", "0",
            "--sim-seeds", "0", "--bundles", REPO / "models" / "embedded", "--out", sim)
    assert results_table.render_seeds_learned((sim / "seeds.md").read_text()) is None


def test_a_grid_whose_bundle_changed_since_it_ran_is_not_copied(raco_cli, tmp_path: Path) -> None:
    import shutil
    bundle = tmp_path / "b"
    shutil.copytree(REPO / "models" / "embedded", bundle)
    out = tmp_path / "s"
    run_cli(raco_cli, "-q", "seeds", "--embedded-scale", "0.03", "--bootstrap", "50", "--world-seeds", "0",
            "--sim-seeds", "0", "--bundles", bundle, "--also", "nearest-type", "--out", out)
    assert results_table.stale(out / "seeds.md") is None
    m = bundle / "manifest.json"
    m.write_text(m.read_text().replace('"format"', '"format" ', 1))
    why = results_table.stale(out / "seeds.md")
    assert why is not None and "manifest.json changed since the grid ran" in why
    m.unlink()
    assert "is gone" in results_table.stale(out / "seeds.md")
    (out / "seeds.json").unlink()
    assert "missing" in results_table.stale(out / "seeds.md")
