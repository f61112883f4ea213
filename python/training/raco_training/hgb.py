"""The gradient-boosted gates and scorers (paper S1.2–S1.4) and their ONNX export.

All four are binary `HistGradientBoostingClassifier`s with the paper's settings. Early stopping
is off: scikit-learn turns it on by itself above 10,000 rows ("auto"), which would hold out a
random tenth of the ranker's rows and stop before the paper's iteration count.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime
import skl2onnx
from skl2onnx.common.data_types import FloatTensorType
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.impute import SimpleImputer
from sklearn.pipeline import Pipeline

TARGET_OPSET = {"": 17, "ai.onnx.ml": 3}
PARITY_TOL = 1e-5


def pre_gate_model() -> HistGradientBoostingClassifier:
    return HistGradientBoostingClassifier(
        max_iter=160, learning_rate=0.06, l2_regularization=0.02, min_samples_leaf=25,
        random_state=17, early_stopping=False,
    )


def pre_ranker_model() -> HistGradientBoostingClassifier:
    return pre_gate_model()


def boundary_gate_model() -> Pipeline:
    return Pipeline(
        [
            ("impute", SimpleImputer(strategy="median")),
            (
                "hgb",
                HistGradientBoostingClassifier(
                    max_iter=160, learning_rate=0.05, max_leaf_nodes=31, l2_regularization=0.02,
                    random_state=17, early_stopping=False,
                ),
            ),
        ]
    )


def terminal_model() -> HistGradientBoostingClassifier:
    return HistGradientBoostingClassifier(
        max_iter=180, learning_rate=0.04, l2_regularization=0.05, min_samples_leaf=25,
        random_state=23, early_stopping=False,
    )


def fit(model, x: np.ndarray, y: np.ndarray, w: np.ndarray):
    """Fits on float32 rows (as ONNX Runtime will see them), weighted log-loss."""
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y).astype(np.int64)
    if np.unique(y).size < 2:
        raise ValueError(f"cannot fit a binary classifier: all {y.size} labels are {y[:1]}")
    w = np.asarray(w, dtype=np.float64)
    if isinstance(model, Pipeline):
        model.fit(x, y, hgb__sample_weight=w)
    else:
        model.fit(x, y, sample_weight=w)
    return model


def export(model, n_features: int, path: Path, graph_name: str) -> Path:
    """skl2onnx with zipmap off: input `input` float32 [n, d]; outputs `label`, `probabilities`."""
    est = model.steps[-1][1] if isinstance(model, Pipeline) else model
    onx = skl2onnx.convert_sklearn(
        model,
        initial_types=[("input", FloatTensorType([None, n_features]))],
        options={id(est): {"zipmap": False}},
        target_opset=TARGET_OPSET,
    )
    onx.graph.name = graph_name  # skl2onnx names the graph with a random uuid
    path = Path(path)
    path.write_bytes(onx.SerializeToString())
    return path


def session(path: Path) -> onnxruntime.InferenceSession:
    """One intra-op thread, as the Rust runtime opens its sessions, so probabilities are the
    runtime's to the last bit (tree sums reorder across thread counts)."""
    opts = onnxruntime.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return onnxruntime.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def onnx_proba(path: Path, x: np.ndarray) -> np.ndarray:
    """P(class 1) from the ONNX file, float32 as the runtime reads it."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    if x.shape[0] == 0:
        return np.zeros(0, dtype=np.float32)
    return session(path).run(["probabilities"], {"input": x})[0][:, 1]


def parity(model, path: Path, x: np.ndarray, name: str) -> float:
    """Max |ONNX Runtime − scikit-learn| of P(class 1) on the same float32 rows; fails loudly.

    >>> import tempfile
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(400, 3)).astype(np.float32)
    >>> y = (x[:, 0] + 0.3 * rng.normal(size=400) > 0).astype(np.int64)
    >>> model = fit(pre_gate_model(), x, y, np.ones(400))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = export(model, 3, Path(d) / "gate.onnx", "gate")
    ...     print(parity(model, path, x, "gate") <= PARITY_TOL)
    True
    """
    x = np.asarray(x, dtype=np.float32)
    if x.shape[0] == 0:
        return 0.0
    ref = model.predict_proba(x)[:, 1]
    got = onnx_proba(path, x).astype(np.float64)
    diff = float(np.max(np.abs(got - ref)))
    if not diff <= PARITY_TOL:
        raise AssertionError(f"{name}: ONNX Runtime differs from scikit-learn by {diff:.3g} (> {PARITY_TOL}): {path}")
    return diff
