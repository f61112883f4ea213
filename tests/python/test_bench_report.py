"""python/tools/bench_report.py records which machine and which code a `make bench` run timed."""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

from conftest import REPO

sys.path.insert(0, str(REPO / "python" / "tools"))
import bench_report  # noqa: E402


def test_the_machine_names_its_cpu_isa_and_load() -> None:
    m = bench_report.machine()
    assert m["cpus"] and m["cpus"] >= 1
    cpuinfo = Path("/proc/cpuinfo").read_text()
    model = re.search(r"^model name\s*:\s*(.*)$", cpuinfo, re.M)
    assert m["cpu_model"] == (model.group(1).strip() if model else "")
    # The ISA list is the listed flags this CPU has, in the listed order (none without a flags line).
    line = re.search(r"^flags\s*:(.*)$", cpuinfo, re.M)
    flags = set(line.group(1).split()) if line else set()
    assert m["isa"] == [f for f in bench_report.ISA_FLAGS if f in flags]
    assert len(m["load_average_at_start"]) == 3 and all(x >= 0 for x in m["load_average_at_start"])
    assert m["onnxruntime"] and re.fullmatch(r"\d+\.\d+\.\d+.*", m["onnxruntime"])


def test_the_code_is_the_checkouts_commit_and_the_clis_version(raco_cli) -> None:
    c = bench_report.code(str(raco_cli))
    if c["commit"] is None:
        pytest.skip("not a git checkout git can read: the commit cannot be recorded")
    assert re.fullmatch(r"[0-9a-f]{40}", c["commit"])
    assert isinstance(c["uncommitted_changes"], bool)
    assert c["cli_version"].startswith("raco-cli ")
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", c["date_utc"])
    # A CLI that is not there gives no version rather than an error.
    assert bench_report.code("/nonexistent/raco-cli")["cli_version"] is None


def test_commands_run_in_rounds(tmp_path: Path) -> None:
    # Each command appends its letter to one file: the order they ran in.
    log = tmp_path / "order"
    commands = {
        name: [sys.executable, "-c", f"open({str(log)!r}, 'a').write({name!r})"] for name in ("a", "b", "c")
    }
    rows = bench_report.in_rounds(commands, 3, dict(os.environ))
    assert log.read_text() == "abcabcabc"  # not aaabbbccc
    assert list(rows) == ["a", "b", "c"]
    for row in rows.values():
        assert len(row["runs_s"]) == 3 and row["min_s"] <= row["median_s"] <= row["max_s"]
        assert row["peak_rss_mib"] > 0


def test_paired_ratios_are_each_rounds_own() -> None:
    p = bench_report.paired([2.0, 9.0, 3.0], [1.0, 3.0, 2.0])
    assert p["per_round"] == [2.0, 3.0, 1.5]
    assert (p["min"], p["median"], p["max"]) == (1.5, 2.0, 3.0)
    # The ratio of the medians (3.0 / 2.0) is not what this gives.
    # With an even count, the median is the mean of the two middle ratios (statistics.median).
    assert bench_report.paired([1.0, 4.0], [1.0, 1.0])["median"] == 2.5
    with pytest.raises(ValueError, match=r"as many runs on each side \(2 against 1\)"):
        bench_report.paired([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="at least one run"):
        bench_report.paired([], [])
