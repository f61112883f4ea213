"""The ``>>>`` examples in raco_py's docstrings, run as tests.

The native classes' docstrings are the Rust doc comments of ``crates/raco-py/src`` (PyO3 makes
them ``__doc__``; the ``.pyi`` docstrings are for editors only and are not run); the Python
modules' docstrings are run too. Examples run from the repository root (they name
``models/embedded``) and use the embedded dataset at scale 0.03, so all of them take seconds.
"""
from __future__ import annotations

import doctest
import importlib
import os

import pytest

try:
    import raco_py
except ImportError as exc:  # pragma: no cover - depends on the environment
    if os.environ.get("RACO_PY_REQUIRED"):
        raise
    pytest.skip(f"raco_py is not importable ({exc})", allow_module_level=True)

from conftest import REPO

NATIVE_CLASSES = (raco_py.Dataset, raco_py.Runtime, raco_py.SceneInfo)
PYTHON_MODULES = ("raco_py", "raco_py.backbone", "raco_py.examples", "raco_py.frames", "raco_py.types")
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _native_doctests() -> list[doctest.DocTest]:
    parser = doctest.DocTestParser()
    tests = []
    for cls in NATIVE_CLASSES:
        members = [("", cls)] + [(name, getattr(cls, name)) for name in sorted(vars(cls))]
        for name, obj in members:
            doc = getattr(obj, "__doc__", None) if name == "" or not name.startswith("_") else None
            if not isinstance(doc, str) or ">>>" not in doc:
                continue
            qual = f"raco_py.{cls.__name__}" + (f".{name}" if name else "")
            tests.append(parser.get_doctest(doc, {"raco_py": raco_py}, qual, None, 0))
    return tests


def _module_doctests() -> list[doctest.DocTest]:
    finder = doctest.DocTestFinder()
    tests = []
    for mod in PYTHON_MODULES:
        tests += [t for t in finder.find(importlib.import_module(mod)) if t.examples]
    # The finder also reaches the native classes (their __module__ is raco_py): run them once.
    native = {t.name for t in _native_doctests()}
    return [t for t in tests if t.name not in native]


NATIVE = _native_doctests()
MODULES = _module_doctests()


def test_the_public_api_has_examples():
    # Every native class and its main entry points carry a runnable example.
    names = {t.name for t in NATIVE}
    for required in ("raco_py.Dataset", "raco_py.Dataset.embedded", "raco_py.Dataset.load",
                     "raco_py.Dataset.score", "raco_py.Runtime", "raco_py.Runtime.run",
                     "raco_py.Runtime.feature_tables", "raco_py.SceneInfo"):
        assert required in names, sorted(names)
    assert sum(len(t.examples) for t in NATIVE) >= 30
    assert "raco_py.types" in {t.name for t in MODULES}


@pytest.mark.parametrize("test", NATIVE + MODULES, ids=lambda t: t.name)
def test_docstring_examples(test, monkeypatch):
    monkeypatch.chdir(REPO)
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    out: list[str] = []
    result = runner.run(test, out=out.append, clear_globs=False)
    assert result.failed == 0, "".join(out)
    assert result.attempted == len(test.examples) > 0


def test_typing_usage_runs():
    # The file mypy --strict checks (make test-types) is real code: it runs and scores.
    import typing_usage

    got = typing_usage.main()
    assert got == {"SR": 1.0, "runs": 74.0}
