"""RACO training: fits the gates, rankers, scorers and candidate selector of the RACO runtime
on the runtime's own feature tables (`raco-cli features`), calibrates their thresholds under
no-harm constraints and writes the ONNX model bundle the runtime loads.

`python -m raco_training fit --out DIR` runs everything; see `raco_training.fit`.
The gradient-boosting part imports without torch; only the selector needs it.
"""

__version__ = "0.1.0"

from .bundle import schema_hash  # noqa: E402

__all__ = ["__version__", "schema_hash"]
