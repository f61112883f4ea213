"""Type stubs of the native module ``raco_py._native`` (re-exported by ``raco_py``)."""

from __future__ import annotations

from typing import Any, Final, Literal, Optional, Union, final, overload

import numpy as np
import numpy.typing as npt

from raco_py.backbone import Backbone
from raco_py.types import (
    AssociationName,
    PathLike,
    ProfileName,
    SplitName,
    Trajectories,
    VariantName,
)

__all__ = [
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
]

__version__: str
#: The sha256 of the compiled-in simulator parameter file (``sim_hett_camera.toml``): the
#: ``backbone.sha256`` of a bundle trained for the default simulated backbone.
DEFAULT_SIM_PARAMS_SHA256: Final[str]

class InputError(ValueError):
    """Bad input: a dataset, bundle, trajectory or name the library refuses.

    The message is one line naming the file, record and field (e.g. a bundle folder without
    ``manifest.json``, an unknown split or variant, a trajectory point with a NaN).
    """

class RacoError(RuntimeError):
    """Running failed: ONNX Runtime, a backbone, or an internal error.

    When a Python backbone raised, the message is ``backbone NAME: ExcType: message`` and the
    original exception is ``__cause__``.
    """

@final
class Dataset:
    """A loaded CityNav/CityRefer dataset (the evaluation side: ground truth included)."""

    @staticmethod
    def embedded(seed: int = 0, scale: float = 0.1) -> Dataset:
        """The embedded synthetic dataset, generated in memory in the real layout."""

    @staticmethod
    def load(
        path: PathLike,
        skip_bad_records: bool = False,
        marker_filter: bool = True,
        legacy_instruction: bool = False,
    ) -> Dataset:
        """A directory in the CityNav/CityRefer layout (only the split files present are
        loaded). A malformed record raises ``InputError`` unless ``skip_bad_records``, which
        lists it in ``issues``. ``marker_filter`` is CityNav's (drop markers > 30 m off)."""

    @property
    def source(self) -> str:
        """The directory, or ``embedded(seed=…, scale=…)``."""
    @property
    def data_hash(self) -> str:
        """sha256 of the files read (recorded in every result)."""
    @property
    def splits(self) -> list[str]: ...
    @property
    def maps(self) -> list[str]: ...
    @property
    def issues(self) -> list[str]:
        """Skipped bad records, one line each (file, record, field)."""
    def accounting(self) -> dict[str, dict[str, int]]:
        """Per split: ``records_read``, ``marker_filtered``, ``bad_records_skipped``,
        ``episodes``."""
    def episodes(self, split: SplitName) -> list[dict[str, Any]]:
        """Episodes in split-file order: ``episode_id`` (tuple repr), ``key`` (the runtime's
        opaque key), ``split``, ``map_name``, ``object_id``, ``desc_id``, ``record_index``,
        ``instruction``, ``start_xyz``, ``start_yaw_rad``, ``target_xyz``,
        ``dist_marker_to_target_m``."""
    @overload
    def table1(
        self, pool_seed: int = 0, max_hard_distractors: int = 15, text: Literal[False] = False
    ) -> list[dict[str, Any]]: ...
    @overload
    def table1(
        self, pool_seed: int = 0, max_hard_distractors: int = 15, *, text: Literal[True]
    ) -> str: ...
    def lguvi_records(
        self,
        split: SplitName,
        pool_seed: int = 0,
        max_hard_distractors: int = 15,
        zone_geometry: bool = True,
    ) -> list[dict[str, Any]]:
        """The LG-UVI records (lines of ``lguvi_{split}.jsonl``): candidate pool, hard
        distractors, zone."""
    def teacher_trajectories(self, split: SplitName) -> dict[str, dict[str, Any]]:
        """The human flights (marker appended) in the form ``score`` takes, with the stop
        camera's ``stop_yaw_rad`` and ``stop_camera_z`` (the last recorded pose's)."""
    def score(
        self,
        split: SplitName,
        trajectories: Trajectories,
        method: Optional[str] = None,
        profile: ProfileName = "hett_2d",
        bootstrap: int = 1000,
        bootstrap_seed: int = 0,
        allow_missing: bool = False,
        pool_seed: int = 0,
        max_hard_distractors: int = 15,
        association: AssociationName = "claim",
    ) -> dict[str, Any]:
        """Scores trajectories: a dict keyed by episode id (tuple repr or tuple), a list of
        entries with ``episode_id`` (``Runtime.run()`` output as it is: scores as
        ``Runtime.evaluate`` does), or a path to a native JSONL / CityNav result JSON.
        ``association``: ``"claim"`` uses the method's predicted_object_id where it gives one,
        ``"rule"`` the post-hoc rule for every episode. Returns the result file as a dict:
        ``meta``, ``aggregate`` {metric: {mean, ci95}} (NE, SR, OSR, SPL, Zone-SR, OSA, ISR,
        FVR, Visible, VISR; rates as fractions in [0, 1], NE in metres), ``per_type``,
        ``episodes`` (per-episode records in split order under lower-case keys: ``ne_m``,
        the booleans ``sr``, ``osr``, ``zone`` (Zone-SR), ``osa``, ``isr``, ``fvr``,
        ``visible``, ``visr``, and ``spl``; ``raco_py.frames.METRIC_KEYS``)."""

@final
class SceneInfo:
    """The target-agnostic map of one scene (what a backbone sees)."""

    @property
    def map_name(self) -> str: ...
    @property
    def flight_z(self) -> float:
        """Ground level + 50 m."""
    @property
    def image_dim(self) -> int: ...
    def __len__(self) -> int: ...
    @property
    def ids(self) -> npt.NDArray[np.int64]: ...
    @property
    def categories(self) -> list[str]: ...
    @property
    def names(self) -> list[str]: ...
    @property
    def positions(self) -> npt.NDArray[np.float64]:
        """(n, 3) centres."""
    @property
    def dimensions(self) -> npt.NDArray[np.float64]: ...
    @property
    def references(self) -> npt.NDArray[np.float64]:
        """(n, 2) reference points p(a)."""
    @property
    def appearance(self) -> Optional[npt.NDArray[np.float32]]:
        """(n, image_dim) image features, or None."""
    def index_of(self, object_id: int) -> Optional[int]: ...
    def objects(self) -> list[dict[str, Any]]: ...

@final
class Runtime:
    """The RACO runtime on a dataset with a backbone and an optional model bundle."""

    def __new__(
        cls,
        dataset: Dataset,
        bundle: Optional[PathLike] = None,
        backbone: Union[str, Backbone, None] = None,
        sim_seed: int = 0,
        perturb: str = "none",
        perturb_seed: int = 0,
        require_all_models: bool = False,
        threads: Optional[int] = None,
        allow_backbone_mismatch: bool = False,
        sim_params: Optional[PathLike] = None,
    ) -> Runtime:
        """``backbone``: ``"simulated"`` (default), ``"replay:FILE"`` or a Python object
        (``Backbone``). ``bundle``: a model-bundle folder (``manifest.json`` + ONNX); partial
        bundles load unless ``require_all_models``. ``perturb``: RACO's runtime map only
        (``delete=0.1``, ``position=5``, ``category=0.2``). ``threads``: a pool of its own
        (results do not depend on it). A bundle runs only with the backbone it was trained for
        (its manifest's ``backbone``); ``allow_backbone_mismatch`` runs it anyway and records
        the mismatch in every result's ``meta``. ``sim_params``: the simulated backbone's
        parameter file (``sim-hett/2``, default the compiled-in ``sim_hett_camera.toml``); the
        backbone's identity is the sha256 of its bytes; refused with any other backbone."""
    @property
    def dataset(self) -> Dataset: ...
    @property
    def backbone(self) -> str:
        """Label, e.g. ``simulated-hett (seed 0)`` or ``python (NAME)``."""
    @property
    def backbone_object(self) -> Optional[Backbone]: ...
    @property
    def backbone_identity(self) -> dict[str, Optional[str]]:
        """``{"kind", "name", "sha256"}``: what a bundle is checked against and records."""
    @property
    def backbone_mismatch(self) -> Optional[dict[str, Any]]:
        """``{"trained_for", "flown"}`` when ``allow_backbone_mismatch`` let a mismatch run."""
    @property
    def bundle(self) -> Optional[str]: ...
    @property
    def models(self) -> list[str]:
        """Models of the bundle the runtime uses."""
    @property
    def thresholds(self) -> dict[str, float]: ...
    @property
    def bundle_provenance(self) -> Optional[dict[str, Any]]: ...
    @property
    def image_dim(self) -> int: ...
    @property
    def perturb(self) -> str: ...
    @staticmethod
    def variants() -> list[str]: ...
    def scene(self, map_name: str, runtime: bool = False) -> SceneInfo:
        """The clean map the backbone sees, or RACO's (perturbed) map with ``runtime=True``."""
    def run(self, split: SplitName, variant: VariantName = "full") -> list[dict[str, Any]]:
        """One dict per episode in split order: ``episode_id``, ``key``, ``cue``, ``g0``,
        ``stage1_goal``, ``pre``/``boundary``/``terminal`` decisions, ``handoff``,
        ``trajectory``, ``stage_boundaries``, ``actions_used``, ``path_length_m``."""
    def evaluate(
        self,
        split: SplitName,
        variant: VariantName = "full",
        profile: ProfileName = "hett_2d",
        bootstrap: int = 1000,
        bootstrap_seed: int = 0,
        record: Optional[PathLike] = None,
        return_runs: bool = False,
    ) -> dict[str, Any]:
        """Base and ``variant`` scored: ``scores`` {base, variant, variant_rule},
        ``paired_vs_base``, ``paired_vs_base_rule``, ``claims``, ``trigger_rates``,
        ``path_change_vs_base``, ``diagnosis_base``, ``diagnosis_variant``, ``meta`` (rates
        as fractions in [0, 1], NE in metres). With ``record``, both runs are also written
        there as an MCAP recording for Foxglove (the file of ``raco-cli eval --record``).
        With ``return_runs``, also ``runs`` {base, variant}: the scored runs as ``run()``
        returns them."""
    def confirm_table(self, split: SplitName = "train_seen", variant: str = "full") -> dict[str, Any]:
        """The confirmation verifier's training table from runs of ``variant``: float32 ``confirm``
        [rows, features] (one row per object visible from x_T), int64 ``confirm_group``,
        ``confirm_object_id``, ``confirm_label`` [rows] and ``target_visible`` [E], plus
        ``episode_ids``, ``features``, ``schema_hash`` and ``meta``."""
        ...
    def feature_tables(self, split: SplitName = "train_seen", variant: str = "base") -> dict[str, Any]:
        """Training tables from runs of ``variant`` (``raco-cli features --variant``; models of the
        bundle the variant does not act on run in shadow mode): float32 ``pre_gate``,
        ``pre_ranker``, ``boundary_gate``, ``terminal`` [rows, features],
        ``selector_tokens`` [E, 32, T], ``ne`` [E]; int64 ``selector_mask`` [E, 32],
        ``selector_target``, ``s0``, ``c0``, ``teacher_class``, ``y_boundary`` [E],
        ``ranker_group``, ``ranker_class``, ``terminal_group``, ``terminal_outcome``;
        ``episode_ids``; ``features`` and ``schema_hash`` {pre_gate, pre_ranker,
        boundary_gate, terminal, selector}; ``meta``."""
    def schema(self) -> dict[str, Any]:
        """``{"features": {table: [names]}, "schema_hash": {table: hash}, "image_dim": d}``."""


def learned_stage1_table(
    dataset: Dataset, split: str, appearance_dim: int = 32
) -> dict[str, Any]: ...
def learned_stage2_table(
    dataset: Dataset,
    split: str,
    states: npt.NDArray[np.float64],
    appearance_dim: int = 32,
    max_visible: int = 40,
    obs_noise: float = 0.25,
    seed: int = 0,
) -> dict[str, Any]: ...
def learned_encode_text(instruction: str) -> list[float]: ...
