"""Type aliases of the ``raco_py`` API, importable at runtime for annotating your own code.

>>> from raco_py.types import SplitName, TrajectoryEntry
>>> split: SplitName = "val_seen"
>>> entry: TrajectoryEntry = {"trajectory": [[0.0, 0.0, 50.0]], "predicted_object_id": 7}
>>> sorted(TrajectoryEntry.__optional_keys__)
['action_ends', 'extra', 'predicted_object_id', 'stage_boundaries', 'stop_camera_z', 'stop_yaw_rad', 'trajectory']
"""

from __future__ import annotations

import os
from typing import Any, Literal, Mapping, Optional, Sequence, Tuple, TypedDict, Union

import numpy as np
import numpy.typing as npt

SplitName = Literal["train_seen", "val_seen", "val_unseen", "test_unseen"]
ProfileName = Literal["hett_2d", "citynav_mgp", "citynav_vlnce", "diagnostic_3d"]
#: How ô is found: the method's claimed predicted_object_id (the paper's protocol) or the rule.
AssociationName = Literal["claim", "rule"]
VariantName = Literal[
    "base",
    "pre-only",
    "boundary-only",
    "pre+boundary",
    "full",
    "full-no-type-filter",
    "terminal-none",
    "action-len-21",
    "fixed-5m",
    "scale-adaptive",
    "nearest-type",
    "nearest-type+geometry-terminal",
    "full+confirm",
]
PathLike = Union[str, "os.PathLike[str]"]
Points = Union[npt.NDArray[np.floating[Any]], Sequence[Sequence[float]]]


class TrajectoryEntry(TypedDict, total=False):
    """One episode's trajectory for ``Dataset.score``: only ``trajectory`` is required (in
    practice); columns beyond x, y, z (yaw, ...) are ignored, except the last point's 4th: the
    yaw (radians) of the camera the ``Visible`` diagnostic places at the stop point (without it,
    the heading of the last move)."""

    trajectory: Points
    predicted_object_id: Optional[int]
    stage_boundaries: Sequence[int]
    #: Index of the point ending each action step (``hett_2d`` scores the trajectory sampled there).
    action_ends: Sequence[int]
    #: The camera's yaw at the stop point (radians; overrides the last point's 4th column).
    stop_yaw_rad: Optional[float]
    #: The camera's altitude at the stop point when the last point is not a UAV pose (the
    #: teacher's marker); without it, the last point's z.
    stop_camera_z: Optional[float]
    extra: Any


EpisodeKey = Union[str, Tuple[str, int, int]]
# Mapping is invariant in its key type: a dict keyed by str alone is not a Mapping[EpisodeKey, ...].
Trajectories = Union[
    Mapping[str, Union[TrajectoryEntry, Points]],
    Mapping[Tuple[str, int, int], Union[TrajectoryEntry, Points]],
    Mapping[EpisodeKey, Union[TrajectoryEntry, Points]],
    # A list of entries with "episode_id" (what Runtime.run() returns).
    Sequence[Mapping[str, Any]],
    PathLike,
]

__all__ = [
    "EpisodeKey",
    "PathLike",
    "Points",
    "ProfileName",
    "AssociationName",
    "SplitName",
    "Trajectories",
    "TrajectoryEntry",
    "VariantName",
]
