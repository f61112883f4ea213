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
    """One intra-op thread and the basic graph optimisations, as the Rust runtime opens its
    sessions, so probabilities are the runtime's to the last bit (tree sums reorder across thread
    counts)."""
    opts = onnxruntime.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_BASIC
    return onnxruntime.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def onnx_proba(path: Path, x: np.ndarray) -> np.ndarray:
    """P(class 1) from the ONNX file, float32 as the runtime reads it."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    if x.shape[0] == 0:
        return np.zeros(0, dtype=np.float32)
    return session(path).run(["probabilities"], {"input": x})[0][:, 1]


def exact_thresholds(model, path: Path) -> int:
    """Rewrites the ONNX file at `path` so that every split decides as scikit-learn does on
    every float32 input; returns how many thresholds moved.

    scikit-learn compares a float32 feature (widened to float64) with a float64 threshold;
    skl2onnx stores the threshold rounded to the nearest float32. Where that rounding goes *up*
    (to r > t), the one float32 input r goes left in ONNX and right in scikit-learn. A split
    between two values one float32 apart (a threshold exactly halfway, rounded to the upper
    value) does that to real rows. The largest float32 not above t decides exactly as t does for
    every float32 x (x <= t iff x <= that float), so each threshold that went up is set to it.
    """
    import onnx

    est = model.steps[-1][1] if isinstance(model, Pipeline) else model
    m = onnx.load(str(path))
    nodes = [n for n in m.graph.node if n.op_type == "TreeEnsembleClassifier"]
    if len(nodes) != 1:
        raise ValueError(f"{path}: expected one TreeEnsembleClassifier, found {len(nodes)}")
    attrs = {a.name: a for a in nodes[0].attribute}
    trees, ids, modes = attrs["nodes_treeids"].ints, attrs["nodes_nodeids"].ints, attrs["nodes_modes"].strings
    values = attrs["nodes_values"].floats
    moved = 0
    for i, (tree, node, mode) in enumerate(zip(trees, ids, modes)):
        if mode != b"BRANCH_LEQ":
            continue
        (pred,) = est._predictors[tree]  # one tree per iteration: a binary classifier
        t = float(pred.nodes[node]["num_threshold"])
        r = np.float32(t)
        if np.float32(values[i]) != r:
            raise ValueError(f"{path}: tree {tree} node {node}: threshold {values[i]} is not scikit-learn's {t} rounded")
        if float(r) > t:
            values[i] = float(np.nextafter(r, np.float32(-np.inf)))
            moved += 1
    path.write_bytes(m.SerializeToString())
    return moved


def parity(model, path: Path, x: np.ndarray, name: str) -> float:
    """Max |ONNX Runtime − scikit-learn| of P(class 1) on the same float32 rows; fails loudly.

    When it differs, the file's thresholds are made exact ([`exact_thresholds`]) and the check
    runs again: a model that agrees as exported is left byte for byte as skl2onnx wrote it.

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
    if not diff <= PARITY_TOL and isinstance(model, (HistGradientBoostingClassifier, Pipeline)):
        moved = exact_thresholds(model, path)
        got = onnx_proba(path, x).astype(np.float64)
        print(f"{name}: ONNX differed from scikit-learn by {diff:.3g}; {moved} thresholds rounded down to the float32 below, now {float(np.max(np.abs(got - ref))):.3g}", flush=True)
        diff = float(np.max(np.abs(got - ref)))
    if not diff <= PARITY_TOL:
        raise AssertionError(f"{name}: ONNX Runtime differs from scikit-learn by {diff:.3g} (> {PARITY_TOL}): {path}")
    return diff
