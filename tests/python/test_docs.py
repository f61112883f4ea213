"""The task pages (`docs/tasks/*.md`) run as tests, so a page that goes stale fails.

Every ```sh / ```python block of a page runs, in page order, in one fresh temporary folder that
holds a copy of `models/` (the pages say "from the repository root", where `models/embedded`
is). `raco-cli` on PATH is $RACO_CLI (else the release build), `python` is this interpreter,
and `raco_training` is importable from the source tree (as in `make test-python`). Markers, in
HTML comments on the lines just before a block:

- `<!-- doc-test: expect TEXT -->`: TEXT must appear in the block's stdout or stderr (every
  block that runs needs at least one);
- `<!-- doc-test: exit N -->`: the block must exit with N (default 0);
- `<!-- doc-test: skip REASON -->`: the block is not run (installs into the user's Python,
  downloads); at most two per page.

Blocks in other languages (text, json) are not commands and are not run.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from conftest import REPO

DOCS = REPO / "docs"
PAGES = sorted((DOCS / "tasks").glob("*.md"))
RUNNABLE = {"sh": "sh", "bash": "sh", "python": "python"}
MARKER = re.compile(r"^<!--\s*doc-test:\s*(expect|exit|skip)\b\s*(.*?)\s*-->$")
MAX_SKIPPED = 2
BLOCK_TIMEOUT_S = 900


@dataclass
class Block:
    page: str
    line: int
    lang: str
    code: str
    expect: list[str] = field(default_factory=list)
    exit: int = 0
    skip: str | None = None


def parse(page: Path) -> list[Block]:
    """The fenced blocks of a page with the markers just above them."""
    lines = page.read_text(encoding="utf-8").splitlines()
    blocks: list[Block] = []
    pending: list[tuple[str, str]] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        m = MARKER.match(line.strip())
        if m:
            pending.append((m.group(1), m.group(2)))
            i += 1
            continue
        fence = re.match(r"^```\s*([\w+-]*)\s*$", line)
        if fence:
            lang = fence.group(1)
            start = i + 1
            j = start
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            assert j < len(lines), f"{page.name}:{i + 1}: unclosed code block"
            b = Block(page.name, i + 1, lang, "\n".join(lines[start:j]) + "\n")
            for kind, value in pending:
                if kind == "expect":
                    assert value, f"{page.name}:{i + 1}: empty expect marker"
                    b.expect.append(value)
                elif kind == "exit":
                    b.exit = int(value)
                else:
                    b.skip = value or "unspecified"
            if pending:
                assert lang in RUNNABLE, f"{page.name}:{i + 1}: doc-test markers on a ```{lang} block"
            blocks.append(b)
            pending = []
            i = j + 1
            continue
        if line.strip():
            assert not pending, f"{page.name}:{i + 1}: doc-test marker not directly above a code block"
        i += 1
    return blocks


def _cli() -> Path:
    env = os.environ.get("RACO_CLI")
    p = Path(env) if env else REPO / "target" / "release" / "raco-cli"
    if not p.is_file():
        pytest.fail(f"raco-cli not found at {p}: build it (cargo build --release -p raco-cli) or set RACO_CLI")
    return p


def _environment(tmp: Path) -> dict[str, str]:
    bin_dir = tmp / ".bin"
    bin_dir.mkdir()
    (bin_dir / "raco-cli").symlink_to(_cli().resolve())
    (bin_dir / "python").symlink_to(sys.executable)
    (bin_dir / "python3").symlink_to(sys.executable)
    env = dict(os.environ)
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    training = str(REPO / "python" / "training")
    env["PYTHONPATH"] = training + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("RACO_CLI", None)
    return env


def test_every_page_is_in_the_index():
    index = (DOCS / "README.md").read_text(encoding="utf-8")
    assert PAGES, "no task pages"
    for page in PAGES:
        assert f"tasks/{page.name}" in index, f"docs/README.md does not link tasks/{page.name}"


def test_the_markers_are_read():
    # The parser on a page written here: a marker it missed would leave a block unchecked.
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        page = Path(d) / "p.md"
        page.write_text(
            "x\n<!-- doc-test: expect ok -->\n<!-- doc-test: exit 1 -->\n```sh\necho ok; exit 1\n```\n"
            "```text\nnot run\n```\n<!-- doc-test: skip installs -->\n```sh\npip install x\n```\n"
        )
        a, b, c = parse(page)
    assert (a.lang, a.expect, a.exit, a.skip, a.code) == ("sh", ["ok"], 1, None, "echo ok; exit 1\n")
    assert (b.lang, b.expect, b.skip) == ("text", [], None)
    assert (c.skip, c.expect) == ("installs", [])


@pytest.mark.cli
@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.stem)
def test_task_page_runs(page, tmp_path):
    blocks = [b for b in parse(page) if b.lang in RUNNABLE]
    runnable = [b for b in blocks if b.skip is None]
    assert runnable, f"{page.name}: no block runs"
    assert len(blocks) - len(runnable) <= MAX_SKIPPED, f"{page.name}: too many skipped blocks"
    for b in runnable:
        assert b.expect, f"{page.name}:{b.line}: a block that runs needs a `doc-test: expect` marker"
    work = tmp_path / "repo"
    work.mkdir()
    shutil.copytree(REPO / "models", work / "models")
    env = _environment(tmp_path)
    for n, b in enumerate(runnable):
        if RUNNABLE[b.lang] == "sh":
            cmd = ["bash", "-c", "set -euo pipefail\n" + b.code]
        else:
            script = tmp_path / f"block_{n}.py"
            script.write_text(b.code, encoding="utf-8")
            cmd = [sys.executable, str(script)]
        proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)
        output = proc.stdout + proc.stderr
        where = f"{page.name}:{b.line} (```{b.lang})"
        assert proc.returncode == b.exit, (
            f"{where} exited {proc.returncode}, expected {b.exit}\n--- block\n{b.code}--- output\n{output[-4000:]}"
        )
        for text in b.expect:
            assert text in output, f"{where}: {text!r} not in the output\n--- output\n{output[-4000:]}"
