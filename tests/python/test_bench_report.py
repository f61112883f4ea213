"""python/tools/bench_report.py records which machine and which code a `make bench` run timed."""
from __future__ import annotations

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
