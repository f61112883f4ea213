"""LG-UVI and the RACO runtime from Python.

``Dataset`` loads CityNav/CityRefer data (a directory in the real layout, or the embedded
synthetic dataset), builds LG-UVI records and Table 1, and scores trajectories. ``Runtime``
flies a split online with a backbone (the simulated one, recorded outputs, or any Python
object following the backbone protocol) and an optional model bundle, scores the runs, and
exports the runtime's feature tables and offline labels as numpy arrays.

Bad input raises ``InputError`` (a ``ValueError``) with one line naming the file, record and
field; failures while running raise ``RacoError`` (a ``RuntimeError``). The GIL is released
around parallel work.

``to_pandas`` / ``to_arrow`` (``raco_py.frames``) turn a score or evaluate result, or a list of
``Runtime.run()`` dicts, into a table with one row per episode; pandas and pyarrow are optional
and imported only when called. Rates in every result are fractions in [0, 1]; NE and ``*_m``
are metres.
"""

from raco_py.backbone import Backbone
from raco_py._native import (
    DEFAULT_SIM_PARAMS_SHA256,
    Dataset,
    InputError,
    RacoError,
    Runtime,
    SceneInfo,
    __version__,
    learned_encode_text,
    learned_stage1_table,
    learned_stage2_table,
)
from raco_py.frames import to_arrow, to_pandas

__all__ = [
    "Backbone",
    "DEFAULT_SIM_PARAMS_SHA256",
    "Dataset",
    "InputError",
    "RacoError",
    "Runtime",
    "SceneInfo",
    "__version__",
    "learned_encode_text",
    "learned_stage1_table",
    "learned_stage2_table",
    "to_arrow",
    "to_pandas",
]
