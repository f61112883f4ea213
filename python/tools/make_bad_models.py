"""Writes small ONNX models whose signature is wrong in exactly one way, for the model-trust tests.

    python3 python/tools/make_bad_models.py

Each file is a working classifier (probabilities = Softmax(X @ W), label = ArgMax) that ONNX
Runtime opens and runs, so the runtime can refuse it only by checking its signature against
what the bundle and the runtime expect (`crates/raco-runtime/src/onnx.rs`, `check_signature`):

- `wrong_width.onnx`: float32 [?, d-1] (one feature short of the bundle's list)
- `wrong_dtype.onnx`: float64 [?, d]
- `wrong_name.onnx`: the input is named "features" instead of "input"
- `fixed_batch.onnx`: float32 [1, d] (the runtime batches rows)
- `dynamic_width.onnx`: float32 [?, ?] (no feature count to check)
- `good.onnx`: float32 [?, d], named "input": the control, which must load

Two sets are written: d = 6 for raco-runtime's toy bundle (`toy_gate`) and d = 24 for the CLI's
tests, which put them in place of the committed bundle's `pre_gate` (24 features). The weights are
fixed, the graph names constant, so a rerun writes the same bytes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime
from onnx import TensorProto, helper

OPSET = 17
SETS = {
    "crates/raco-runtime/tests/data/bad_models": 6,
    "crates/raco-cli/tests/data/bad_models": 24,
}


def classifier(
    d_declared: int | str, d_weights: int, *, name: str = "input", batch: int | str = "n",
    dtype: int = TensorProto.FLOAT,
) -> onnx.ModelProto:
    w = (np.arange(d_weights * 2, dtype=np.float64).reshape(d_weights, 2) % 5 - 2) / 10.0
    nodes = []
    x = name
    if dtype != TensorProto.FLOAT:
        nodes.append(helper.make_node("Cast", [name], ["x32"], to=TensorProto.FLOAT))
        x = "x32"
    nodes += [
        helper.make_node("MatMul", [x, "W"], ["logits"]),
        helper.make_node("Softmax", ["logits"], ["probabilities"], axis=1),
        helper.make_node("ArgMax", ["probabilities"], ["label"], axis=1, keepdims=0),
    ]
    graph = helper.make_graph(
        nodes,
        "bad_model",
        [helper.make_tensor_value_info(name, dtype, [batch, d_declared])],
        [
            helper.make_tensor_value_info("label", TensorProto.INT64, [batch]),
            helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, [batch, 2]),
        ],
        initializer=[
            helper.make_tensor("W", TensorProto.FLOAT, [d_weights, 2], w.astype(np.float32).ravel())
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    model.producer_name = "make_bad_models"
    onnx.checker.check_model(model)
    return model


def variants(d: int) -> dict[str, onnx.ModelProto]:
    return {
        "good": classifier(d, d),
        "wrong_width": classifier(d - 1, d - 1),
        "wrong_dtype": classifier(d, d, dtype=TensorProto.DOUBLE),
        "wrong_name": classifier(d, d, name="features"),
        "fixed_batch": classifier(d, d, batch=1),
        "dynamic_width": classifier("d", d),
    }


def main() -> None:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(".")
    for rel, d in SETS.items():
        out = root / rel
        out.mkdir(parents=True, exist_ok=True)
        for stem, model in variants(d).items():
            path = out / f"{stem}.onnx"
            path.write_bytes(model.SerializeToString())
            # Each must be a model ONNX Runtime runs: only the signature is wrong.
            sess = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
            inp = sess.get_inputs()[0]
            width = d - 1 if stem == "wrong_width" else d
            x = np.zeros((1, width), np.float64 if stem == "wrong_dtype" else np.float32)
            p = sess.run(["probabilities"], {inp.name: x})[0]
            if p.shape != (1, 2):
                sys.exit(f"{path}: unexpected output shape {p.shape}")
        print(f"wrote {len(variants(d))} models (d = {d}) to {out}")


if __name__ == "__main__":
    main()
