"""pytest.ini turns warnings raised from the project's own code into errors, and the selector's
exporter silences only the exporter's own warnings (by module), not ours."""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

import pytest

TRAINING = Path(__file__).resolve().parents[1]
if str(TRAINING) not in sys.path:
    sys.path.insert(0, str(TRAINING))


def warn_from(module: str, category: type[Warning] = DeprecationWarning) -> None:
    """A warning attributed to `module`, as if that module's code had raised it."""
    warnings.warn_explicit("a test warning", category, f"{module.replace('.', '/')}.py", 1, module=module)


@pytest.mark.parametrize("module", ["raco_training.fit", "raco_py", "test_something", "conftest"])
def test_a_warning_from_our_code_is_an_error(module):
    with pytest.raises(DeprecationWarning, match="a test warning"):
        warn_from(module)
    with pytest.raises(UserWarning, match="a test warning"):
        warn_from(module, UserWarning)


def test_a_warning_from_another_package_stays_a_warning():
    with pytest.warns(DeprecationWarning, match="a test warning"):
        warn_from("sklearn.utils")


def test_the_pinned_skl2onnx_warning_is_ignored_and_only_that_one():
    with warnings.catch_warnings(record=True) as seen:
        # Keep pytest's filters (catch_warnings copies them) but record instead of printing.
        warnings.warn_explicit(
            "Field onnx.AttributeProto.ints: Expected an int, got a boolean. This will be rejected in 7.34.0",
            DeprecationWarning,
            "onnx/helper.py",
            177,
            module="onnx.helper",
        )
        warnings.warn_explicit("something else", DeprecationWarning, "onnx/helper.py", 1, module="onnx.helper")
    assert [str(w.message) for w in seen] == ["something else"]


def test_the_exporter_silences_its_own_warnings_but_not_ours():
    pytest.importorskip("torch")
    from raco_training.selector import _quiet_exporter

    with _quiet_exporter():
        warn_from("torch.onnx._internal.exporter._onnx_program", UserWarning)
        warn_from("onnxscript.optimizer", UserWarning)
        with pytest.raises(UserWarning, match="a test warning"):
            warn_from("raco_training.selector", UserWarning)
