from raco_py.backbone import Backbone as Backbone
from raco_py._native import (
    Dataset as Dataset,
    InputError as InputError,
    RacoError as RacoError,
    Runtime as Runtime,
    SceneInfo as SceneInfo,
    __version__ as __version__,
)

__all__ = ["Backbone", "Dataset", "InputError", "RacoError", "Runtime", "SceneInfo", "__version__"]
