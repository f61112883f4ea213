from raco_py.backbone import Backbone as Backbone
from raco_py._native import (
    DEFAULT_SIM_PARAMS_SHA256 as DEFAULT_SIM_PARAMS_SHA256,
    Dataset as Dataset,
    InputError as InputError,
    RacoError as RacoError,
    Runtime as Runtime,
    SceneInfo as SceneInfo,
    __version__ as __version__,
    learned_encode_text as learned_encode_text,
    learned_stage1_table as learned_stage1_table,
    learned_stage2_table as learned_stage2_table,
)
from raco_py.frames import to_arrow as to_arrow, to_pandas as to_pandas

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
