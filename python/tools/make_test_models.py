"""Writes the tiny model bundle that raco-runtime's ONNX parity tests load.

    python3 python/tools/make_test_models.py crates/raco-runtime/tests/data/toy_bundle

OUTDIR receives a complete `raco-bundle/1` folder (format: `crates/raco-runtime/src/bundle.rs`)
and the reference outputs the Rust tests compare against:

- `clf.onnx`: a HistGradientBoostingClassifier (6 float features, some NaN) converted by skl2onnx
  with zipmap off; `clf_rows.json` holds 30 held-out rows (float32-rounded, NaN as null) and
  `clf_expected.json` scikit-learn's predict_proba[:, 1] on exactly those float32 rows.
- `scorer.onnx`: a token scorer built node by node with `onnx.helper` (torch is not needed):
  scores = Where(mask, squeeze(tokens @ W), -1e9); `scorer_cases.json` holds inputs and the
  numpy result.
- `manifest.json`: the bundle around both, with schema hashes and sha256 computed exactly as the
  Rust runtime computes them.

Everything is seeded and the graph names fixed, so a rerun writes the same bytes (a different
skl2onnx version may change the .onnx bytes; the manifest's sha256 always matches the file).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime
import sklearn
import skl2onnx
from onnx import TensorProto, helper
from skl2onnx.common.data_types import FloatTensorType
from sklearn.ensemble import HistGradientBoostingClassifier

SEED = 17
N_FEATURES = 6
N_TRAIN = 400
N_HELD_OUT = 30
TOKEN_DIM = 3
MAX_CANDIDATES = 8
MASKED_SCORE = -1e9


def schema_hash(features: list[str]) -> str:
    """The runtime's `bundle::schema_hash`: sha256 of a version tag and the ordered names."""
    return hashlib.sha256(("raco-features/1\n" + "\n".join(features)).encode()).hexdigest()[:16]


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def code_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def nan_to_null(rows: np.ndarray) -> list[list[float | None]]:
    # float(np.float32) is the exact binary value, so parsing it back into f32 gives the same bits.
    return [[None if np.isnan(v) else float(v) for v in row] for row in rows]


def synthetic_data(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = N_TRAIN + N_HELD_OUT
    x = rng.normal(size=(n, N_FEATURES))
    logit = 1.5 * x[:, 0] - 1.0 * x[:, 1] + 0.8 * x[:, 2] * x[:, 3] + 0.5 * np.sin(3.0 * x[:, 4])
    y = (logit + rng.normal(scale=0.7, size=n) > 0.0).astype(np.int64)
    # Missing values in two features, so the parity test covers NaN routing.
    x[rng.random(n) < 0.15, 1] = np.nan
    x[rng.random(n) < 0.10, 4] = np.nan
    return x.astype(np.float32), y


def make_classifier(out: Path, rng: np.random.Generator) -> dict:
    x, y = synthetic_data(rng)
    x_train, y_train = x[:N_TRAIN], y[:N_TRAIN]
    x_test = x[N_TRAIN:]
    # Make sure the held-out rows include a row with both NaN columns and a row with none.
    x_test[0, 1] = np.nan
    x_test[0, 4] = np.nan

    clf = HistGradientBoostingClassifier(max_iter=20, max_leaf_nodes=8, random_state=0)
    clf.fit(x_train.astype(np.float64), y_train)
    onx = skl2onnx.convert_sklearn(
        clf,
        initial_types=[("input", FloatTensorType([None, N_FEATURES]))],
        options={id(clf): {"zipmap": False}},
        target_opset={"": 17, "ai.onnx.ml": 3},
    )
    onx.graph.name = "toy_gate"  # skl2onnx names the graph with a random uuid
    path = out / "clf.onnx"
    path.write_bytes(onx.SerializeToString())

    expected = clf.predict_proba(x_test.astype(np.float64))[:, 1]
    # Check ONNX Runtime agrees here too, so a broken conversion fails at generation time.
    sess = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(["probabilities"], {"input": x_test})[0][:, 1]
    max_diff = float(np.max(np.abs(got - expected)))
    if max_diff > 1e-5:
        sys.exit(f"onnxruntime differs from scikit-learn by {max_diff}")

    (out / "clf_rows.json").write_text(
        json.dumps({"n_features": N_FEATURES, "rows": nan_to_null(x_test)}) + "\n"
    )
    (out / "clf_expected.json").write_text(
        json.dumps({"p_class1": [float(v) for v in expected]}) + "\n"
    )
    features = [f"f{i}" for i in range(N_FEATURES)]
    train_hash = hashlib.sha256(x_train.tobytes() + y_train.tobytes()).hexdigest()
    return {
        "spec": {
            "file": path.name,
            "kind": "classifier",
            "features": features,
            "schema_hash": schema_hash(features),
            "sha256": sha256_file(path),
        },
        "data_hash": train_hash,
    }


def make_token_scorer(out: Path, rng: np.random.Generator) -> dict:
    w = np.array([[0.5], [-1.25], [2.0]], dtype=np.float32)
    graph = helper.make_graph(
        nodes=[
            helper.make_node("MatMul", ["tokens", "W"], ["raw"]),
            helper.make_node("Squeeze", ["raw", "squeeze_axes"], ["raw_scores"]),
            helper.make_node("Where", ["mask", "raw_scores", "masked_score"], ["scores"]),
        ],
        name="toy_token_scorer",
        inputs=[
            helper.make_tensor_value_info("tokens", TensorProto.FLOAT, ["b", "k", TOKEN_DIM]),
            helper.make_tensor_value_info("mask", TensorProto.BOOL, ["b", "k"]),
        ],
        outputs=[helper.make_tensor_value_info("scores", TensorProto.FLOAT, ["b", "k"])],
        initializer=[
            helper.make_tensor("W", TensorProto.FLOAT, [TOKEN_DIM, 1], w.ravel().tolist()),
            helper.make_tensor("squeeze_axes", TensorProto.INT64, [1], [2]),
            helper.make_tensor("masked_score", TensorProto.FLOAT, [], [MASKED_SCORE]),
        ],
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="make_test_models.py"
    )
    model.ir_version = 8
    onnx.checker.check_model(model, full_check=True)
    path = out / "scorer.onnx"
    path.write_bytes(model.SerializeToString())

    b, k = 3, 5
    tokens = rng.normal(size=(b, k, TOKEN_DIM)).astype(np.float32)
    mask = np.array(
        [[True, True, True, True, True], [True, True, False, False, False], [False] * 5]
    )
    expected = np.where(mask, (tokens @ w)[..., 0], np.float32(MASKED_SCORE)).astype(np.float32)

    sess = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(["scores"], {"tokens": tokens, "mask": mask})[0]
    max_diff = float(np.max(np.abs(got - expected)))
    if max_diff > 1e-5:
        sys.exit(f"onnxruntime differs from numpy by {max_diff}")

    (out / "scorer_cases.json").write_text(
        json.dumps(
            {
                "b": b,
                "k": k,
                "t": TOKEN_DIM,
                "tokens": [float(v) for v in tokens.ravel()],
                "mask": [bool(v) for v in mask.ravel()],
                "scores": [float(v) for v in expected.ravel()],
            }
        )
        + "\n"
    )
    features = [f"t{i}" for i in range(TOKEN_DIM)]
    return {
        "file": path.name,
        "kind": "token_scorer",
        "features": features,
        "schema_hash": schema_hash(features),
        "sha256": sha256_file(path),
        "max_candidates": MAX_CANDIDATES,
    }


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit("usage: make_test_models.py OUTDIR")
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    clf = make_classifier(out, rng)
    scorer = make_token_scorer(out, rng)
    manifest = {
        "format": "raco-bundle/1",
        "models": {"toy_gate": clf["spec"], "toy_scorer": scorer},
        "thresholds": {"toy_gate": 0.55},
        "provenance": {
            "data_hash": clf["data_hash"],
            "seed": SEED,
            "code_revision": code_revision(),
            "created_by": "python/tools/make_test_models.py",
            "sklearn": sklearn.__version__,
            "skl2onnx": skl2onnx.__version__,
            "onnx": onnx.__version__,
        },
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    total = sum(p.stat().st_size for p in out.iterdir())
    print(f"wrote {out} ({total} bytes)")


if __name__ == "__main__":
    main()
